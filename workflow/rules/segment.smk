# Candidate plane lines on every calibration frame; wire blobs on validation frames.


rule segment:
    input:
        dataset=dataset_yaml,
    output:
        "results/{dataset}/segments.json",
    params:
        segmentation=config["segmentation"],
    log:
        "logs/{dataset}/segment.log",
    benchmark:
        "benchmarks/{dataset}/segment.tsv"
    priority: 1
    threads: 1
    resources:
        mem_mb=1000,
        runtime=15,
    script:
        "../../scripts/segment.py"


rule wires:
    input:
        dataset=dataset_yaml,
    output:
        "results/{dataset}/wires.json",
    log:
        "logs/{dataset}/wires.log",
    benchmark:
        "benchmarks/{dataset}/wires.tsv"
    threads: 1
    resources:
        mem_mb=1000,
        runtime=10,
    script:
        "../../scripts/wires.py"


rule measurements:
    input:
        dataset=dataset_yaml,
        tracking="results/{dataset}/tracking.json",
        segments="results/{dataset}/segments.json",
    output:
        "results/{dataset}/measurements.json",
    params:
        prior=config["candidate_prior"],
    log:
        "logs/{dataset}/measurements.log",
    priority: 1
    threads: 1
    resources:
        mem_mb=500,
        runtime=5,
    script:
        "../../scripts/measurements.py"
