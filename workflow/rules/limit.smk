# The accuracy limit (Cramer-Rao bound) of simulated datasets, beside the trials' errors.


rule limit:
    input:
        dataset=dataset_yaml,
        tracking="results/{dataset}/tracking.json",
        segments="results/{dataset}/segments.json",
        trials="reports/{dataset}/trials.csv",
    output:
        csv="reports/{dataset}/limit.csv",
        noise="results/{dataset}/limit_noise.json",
        fig=report(
            "reports/{dataset}/fig_limit.png",
            caption="../report/fig_limit.rst",
            category="{dataset}",
            labels={"figure": "accuracy limit"},
        ),
    params:
        imaging_kind=config["imaging_model"]["kind"],
    log:
        "logs/{dataset}/limit.log",
    benchmark:
        "benchmarks/{dataset}/limit.tsv"
    threads: 1
    resources:
        mem_mb=800,
        runtime=10,
    script:
        "../../scripts/limit.py"
