# One calibration from all frames, and the study: 50 trials of N random frames per N.


rule calibrate_all:
    input:
        dataset=dataset_yaml,
        measurements="results/{dataset}/measurements.json",
        tracking="results/{dataset}/tracking.json",
    output:
        all="results/{dataset}/calibration_all.json",
        json="reports/{dataset}/calibration.json",
        xml="reports/{dataset}/calibration_plus.xml",
        tfm="reports/{dataset}/calibration_ImageToProbe.tfm",
    params:
        calibration=calibration_config(),
    log:
        "logs/{dataset}/calibrate_all.log",
    benchmark:
        "benchmarks/{dataset}/calibrate_all.tsv"
    priority: 1  # the user's calibration first (and evaluate, at the end of the study, waits for it)
    threads: 1
    resources:
        mem_mb=800,
        runtime=10,
    script:
        "../../scripts/calibrate_all.py"


rule trials:
    input:
        dataset=dataset_yaml,
        measurements="results/{dataset}/measurements.json",
    output:
        "results/{dataset}/trials/N{n}.csv",
        time="results/{dataset}/trials/N{n}_time_ms.csv",
    params:
        calibration=calibration_config(),
        trials=config["trials"],
    log:
        "logs/{dataset}/trials_N{n}.log",
    benchmark:
        "benchmarks/{dataset}/trials_N{n}.tsv"
    threads: 1
    resources:
        mem_mb=800,
        runtime=20,
    script:
        "../../scripts/trials.py"
