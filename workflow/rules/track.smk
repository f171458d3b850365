# Camera intrinsics, marker poses, and the phantom planes in the marker frame per frame.


rule track:
    input:
        dataset=dataset_yaml,
    output:
        "results/{dataset}/tracking.json",
    params:
        tracking=config["tracking"],
    log:
        "logs/{dataset}/track.log",
    benchmark:
        "benchmarks/{dataset}/track.tsv"
    priority: 2  # before segment: it takes both cores, which two one-core jobs would hold
    threads: 2  # frames tracked in parallel (OpenCV's own threads are off: planecal.tracking.driver.opencv_single_threaded)
    resources:
        mem_mb=1500,
        runtime=15,
    script:
        "../../scripts/track.py"
