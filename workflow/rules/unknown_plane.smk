# Datasets whose plane phantom has 'pose: unknown' (a water-tank floor): the plane is estimated
# with the calibration (docs/unknown_plane.md). They get these outputs instead of the study
# (UNKNOWN_PLANE_RE: those datasets, common.smk).

# The document has the same keys as every dataset's; for these datasets it comes from here.
ruleorder: calibrate_unknown_plane > calibrate_all


rule calibrate_unknown_plane:
    input:
        dataset=dataset_yaml,
        tracking="results/{dataset}/tracking.json",
        segments="results/{dataset}/segments.json",
    output:
        json=report(
            "reports/{dataset}/calibration.json",
            caption="../report/unknown_plane.rst",
            category="{dataset}",
            labels={"figure": "calibration (plane unknown)"},
        ),
        xml="reports/{dataset}/calibration_plus.xml",
        tfm="reports/{dataset}/calibration_ImageToProbe.tfm",
        residuals="reports/{dataset}/residuals.csv",
    params:
        calibration=plane_unknown_config(),
    wildcard_constraints:
        dataset=UNKNOWN_PLANE_RE,
    log:
        "logs/{dataset}/calibrate_unknown_plane.log",
    benchmark:
        "benchmarks/{dataset}/calibrate_unknown_plane.tsv"
    threads: 1
    resources:
        mem_mb=1000,
        runtime=10,
    script:
        "../../scripts/calibrate_unknown_plane.py"


rule unknown_plane_repeatability:
    input:
        dataset=dataset_yaml,
        tracking="results/{dataset}/tracking.json",
        segments="results/{dataset}/segments.json",
    output:
        "reports/{dataset}/repeatability.json",
    params:
        calibration=plane_unknown_config(),
    wildcard_constraints:
        dataset=UNKNOWN_PLANE_RE,
    log:
        "logs/{dataset}/unknown_plane_repeatability.log",
    benchmark:
        "benchmarks/{dataset}/unknown_plane_repeatability.tsv"
    threads: 1
    resources:
        mem_mb=1000,
        runtime=20,
    script:
        "../../scripts/unknown_plane_repeatability.py"


rule unknown_plane_report:
    input:
        dataset=dataset_yaml,
        calibration="reports/{dataset}/calibration.json",
        repeatability="reports/{dataset}/repeatability.json",
    output:
        summary=report(
            "reports/{dataset}/summary.md",
            caption="../report/unknown_plane.rst",
            category="{dataset}",
            labels={"figure": "summary (plane unknown)"},
        ),
        spacing="reports/{dataset}/spacing.json",
        figure=report(
            "reports/{dataset}/repeatability.png",
            caption="../report/unknown_plane_repeatability.rst",
            category="{dataset}",
            labels={"figure": "split-half repeatability"},
        ),
    wildcard_constraints:
        dataset=UNKNOWN_PLANE_RE,
    log:
        "logs/{dataset}/unknown_plane_report.log",
    threads: 1
    resources:
        mem_mb=800,
        runtime=5,
    script:
        "../../scripts/unknown_plane_report.py"
