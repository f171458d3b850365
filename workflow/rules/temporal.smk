# Temporal calibration (tracker lag) of the pairs of PLUS streams listed under `temporal:`
# (TEMPORAL: the entries that passed the checks before any job, common.smk).
import re


rule temporal:
    input:
        video=lambda wc: TEMPORAL[wc.name].video,
        tracker=lambda wc: TEMPORAL[wc.name].tracker,
    output:
        json="reports/{name}/lag.json",
        png=report("reports/{name}/lag.png", caption="../report/temporal.rst", category="{name}",
                   labels={"figure": "tracker lag"}),
    params:
        entry=lambda wc: TEMPORAL[wc.name].to_dict(),
    wildcard_constraints:
        name="|".join(re.escape(n) for n in TEMPORAL) or "(?!)",
    log:
        "logs/{name}/temporal.log",
    benchmark:
        "benchmarks/{name}/temporal.tsv"
    threads: 1
    resources:
        mem_mb=1500,
        runtime=10,
    script:
        "../../scripts/temporal.py"
