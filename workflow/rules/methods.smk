# Baselines side by side with the paper's method, on the same trials (same frames, same
# candidates, same RANSAC seeds): one estimation job per N, then one evaluation job.


rule methods:
    input:
        dataset=dataset_yaml,
        measurements="results/{dataset}/measurements.json",
        trials="results/{dataset}/trials/N{n}.csv",
        time="results/{dataset}/trials/N{n}_time_ms.csv",
    output:
        "results/{dataset}/methods/N{n}.csv",
    params:
        calibration=calibration_config(),
    log:
        "logs/{dataset}/methods_N{n}.log",
    benchmark:
        "benchmarks/{dataset}/methods_N{n}.tsv"
    threads: 1
    resources:
        mem_mb=800,
        runtime=10,
    script:
        "../../scripts/methods.py"


rule methods_report:
    input:
        dataset=dataset_yaml,
        tracking="results/{dataset}/tracking.json",
        wires="results/{dataset}/wires.json",
        estimates=method_outputs,
    output:
        csv="reports/{dataset}/methods.csv",
        fig=report(
            "reports/{dataset}/fig_methods.png",
            caption="../report/fig_methods.rst",
            category="{dataset}",
            labels={"figure": "methods"},
        ),
    params:
        evaluation=config["evaluation"],
        imaging_kind=config["imaging_model"]["kind"],
    log:
        "logs/{dataset}/methods_report.log",
    threads: 1
    resources:
        mem_mb=1000,
        runtime=5,
    script:
        "../../scripts/methods_report.py"
