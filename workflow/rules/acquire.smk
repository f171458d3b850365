# The embedded default: a simulated acquisition session, written in the drop-in format.


rule acquire:
    output:
        "data/{dataset}/dataset.yaml",
    params:
        seed=lambda wc: SIMULATED[wc.dataset]["seed"],
        config=lambda wc: SIMULATED[wc.dataset]["config"],
    log:
        "logs/{dataset}/acquire.log",
    benchmark:
        "benchmarks/{dataset}/acquire.tsv"
    wildcard_constraints:
        dataset="|".join(SIMULATED) if SIMULATED else "^$",
    priority: 1  # the chain acquire -> track, segment -> measurements feeds every study job: run it first
    threads: 2
    resources:
        mem_mb=1500,
        runtime=10,
    script:
        "../../scripts/acquire.py"
