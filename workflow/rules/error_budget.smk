# The error budget of simulated datasets: one error source at a time towards the paper's.
# With error_budget.full, the paper-like tracking is rendered as its own session
# (data/<dataset>__paper_tracking, same seed and probe motion) and run through the
# tracking, segmentation and wire rules.

EB = config.get("error_budget", {})
EB_FULL = bool(EB.get("full", False))


rule acquire_paper_tracking:
    output:
        "data/{dataset}__paper_tracking/dataset.yaml",
    params:
        seed=lambda wc: SIMULATED[wc.dataset]["seed"],
        config=lambda wc: SIMULATED[wc.dataset].get("config"),
        overrides=EB.get("paper_tracking", "config/error_budget/paper_tracking.yaml"),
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


def error_budget_inputs(wildcards):
    d = wildcards.dataset
    out = {
        "dataset": f"data/{d}/dataset.yaml",
        "tracking": f"results/{d}/tracking.json",
        "wires": f"results/{d}/wires.json",
        "segments": f"results/{d}/segments.json",
        "measurements": f"results/{d}/measurements.json",
        "trials": f"results/{d}/error_budget/trials.csv",
    }
    if EB_FULL:
        p = f"{d}__paper_tracking"
        out.update(pt_dataset=f"data/{p}/dataset.yaml", pt_tracking=f"results/{p}/tracking.json",
                   pt_wires=f"results/{p}/wires.json", pt_segments=f"results/{p}/segments.json",
                   pt_measurements=f"results/{p}/measurements.json")
    return out


def budget_main_trials(wildcards):
    # the main study's trial files at the budget's N, where it has them (reused, not rerun)
    main = set(config["trials"]["n_frames"])
    return [f"results/{wildcards.dataset}/trials/N{n}.csv" for n in EB.get("n_frames", [10, 20, 30]) if n in main]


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
        budget=EB,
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
        budget=EB,
        trials=config["trials"],
        calibration=calibration_config(),
        evaluation=config["evaluation"],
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
