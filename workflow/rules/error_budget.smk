# The error budget of simulated datasets: one error source at a time towards the paper's.
# With error_budget.full, the paper-like tracking is rendered as its own session
# (data/<dataset>__paper_tracking, same seed and probe motion) and run through the
# tracking, segmentation and wire rules. Input functions: common.smk.


rule acquire_paper_tracking:
    output:
        "data/{dataset}__paper_tracking/dataset.yaml",
    params:
        seed=lambda wc: SIMULATED[wc.dataset]["seed"],
        config=lambda wc: SIMULATED[wc.dataset]["config"],
        overrides=EB.paper_tracking,
    wildcard_constraints:
        dataset="|".join(SIMULATED) if SIMULATED else "^$",
    log:
        "logs/{dataset}__paper_tracking/acquire.log",
    threads: 2
    resources:
        mem_mb=1500,
        runtime=10,
    script:
        "../../scripts/acquire_paper_tracking.py"


rule error_budget_base_trials:
    input:
        dataset="data/{dataset}/dataset.yaml",
        measurements="results/{dataset}/measurements.json",
        main=budget_main_trials,
    output:
        "results/{dataset}/error_budget/trials.csv",
    params:
        calibration=calibration_config(),
        trials=config["trials"],
        budget=config["error_budget"],
    log:
        "logs/{dataset}/error_budget_base_trials.log",
    threads: 1
    resources:
        mem_mb=800,
        runtime=20,
    script:
        "../../scripts/error_budget_trials.py"


rule error_budget:
    input:
        unpack(error_budget_inputs),
    output:
        csv="reports/{dataset}/error_budget.csv",
        fig=report(
            "reports/{dataset}/fig_error_budget.png",
            caption="../report/fig_error_budget.rst",
            category="{dataset}",
            labels={"figure": "error budget"},
        ),
    params:
        budget=config["error_budget"],
        trials=config["trials"],
        calibration=calibration_config(),
        evaluation=config["evaluation"],
        paper=lambda wc: plan(wc).paper,
    log:
        "logs/{dataset}/error_budget.log",
    benchmark:
        "benchmarks/{dataset}/error_budget.tsv"
    threads: 1
    resources:
        mem_mb=1000,
        runtime=30,
    script:
        "../../scripts/error_budget.py"
