# Temporal calibration (tracker lag) of the pairs of PLUS streams listed under `temporal:`.

import re

TEMPORAL = {t["name"]: t for t in config["temporal"]}


def temporal_outputs():
    return [f"reports/{n}/{f}" for n in TEMPORAL for f in ("lag.json", "lag.png")]


rule temporal:
    input:
        video=lambda wc: TEMPORAL[wc.name]["video"],
        tracker=lambda wc: TEMPORAL[wc.name]["tracker"],
    output:
        json="reports/{name}/lag.json",
        png=report("reports/{name}/lag.png", caption="../report/temporal.rst", category="{name}",
                   labels={"figure": "tracker lag"}),
    params:
        transform=lambda wc: TEMPORAL[wc.name]["transform"],
        max_lag_s=lambda wc: TEMPORAL[wc.name]["max_lag_s"],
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
