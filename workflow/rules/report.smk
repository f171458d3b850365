# Tables, figures (with captions for `snakemake --report`) and the Rerun recording.


rule report:
    input:
        trials="reports/{dataset}/trials.csv",
        points="results/{dataset}/pra_points.csv",
    output:
        table_csv=report(
            "reports/{dataset}/table1_pra_by_depth.csv",
            caption="../report/table1.rst",
            category="{dataset}",
            labels={"figure": "Table 1"},
        ),
        table_md="reports/{dataset}/table1_pra_by_depth.md",
        fig09=report(
            "reports/{dataset}/fig09_parameters.png",
            caption="../report/fig09.rst",
            category="{dataset}",
            labels={"figure": "Fig. 9"},
        ),
        fig11=report(
            "reports/{dataset}/fig11_pra_reprojection.png",
            caption="../report/fig11.rst",
            category="{dataset}",
            labels={"figure": "Fig. 11"},
        ),
        fig12=report(
            "reports/{dataset}/fig12_single_vs_multi_plane.png",
            caption="../report/fig12.rst",
            category="{dataset}",
            labels={"figure": "Fig. 12"},
        ),
    params:
        rows=config["report"]["table_rows"],
        bands=config["evaluation"]["depth_bands_mm"],
    log:
        "logs/{dataset}/report.log",
    threads: 1
    resources:
        mem_mb=1000,
        runtime=5,
    script:
        "../../scripts/report.py"


rule measurement_quality:
    input:
        dataset=dataset_yaml,
        tracking="results/{dataset}/tracking.json",
        segments="results/{dataset}/segments.json",
        wires="results/{dataset}/wires.json",
        calibration="results/{dataset}/calibration_all.json",
        measurements="results/{dataset}/measurements.json",
    output:
        report(
            "reports/{dataset}/measurement_quality.md",
            caption="../report/measurement_quality.rst",
            category="{dataset}",
            labels={"figure": "measurement quality"},
        ),
    log:
        "logs/{dataset}/measurement_quality.log",
    threads: 1
    resources:
        mem_mb=500,
        runtime=5,
    script:
        "../../scripts/measurement_quality.py"


def rerun_inputs(wildcards):
    d = f"results/{wildcards.dataset}"
    base = {"dataset": dataset_yaml(wildcards), "tracking": f"{d}/tracking.json"}
    extra = {
        "tracking": {},
        "segmentation": {"segments": f"{d}/segments.json", "wires": f"{d}/wires.json", "calibration": f"{d}/calibration_all.json"},
        "calibration": {"calibration": f"{d}/calibration_all.json"},
        "evaluation": {"wires": f"{d}/wires.json", "calibration": f"{d}/calibration_all.json", "trials": f"reports/{wildcards.dataset}/trials.csv"},
    }[wildcards.stage]
    return {**base, **extra}


rule rerun_stage:
    input:
        unpack(rerun_inputs),
    output:
        "results/{dataset}/rerun/{stage}.rrd",
    params:
        max_frames=config["rerun"]["max_frames"],
        evaluation=config["evaluation"],
    wildcard_constraints:
        stage="tracking|segmentation|calibration|evaluation",
    log:
        "logs/{dataset}/rerun_{stage}.log",
    threads: 1
    resources:
        mem_mb=1500,
        runtime=10,
    script:
        "../../scripts/rerun_log.py"


rule debug_recording:
    input:
        expand("results/{{dataset}}/rerun/{stage}.rrd", stage=["tracking", "segmentation", "calibration", "evaluation"]),
    output:
        "reports/{dataset}/debug.rrd",
    params:
        analytics=config["rerun"]["analytics"],
    log:
        "logs/{dataset}/debug_recording.log",
    threads: 1
    resources:
        mem_mb=1000,
        runtime=5,
    script:
        "../../scripts/debug_recording.py"


rule trust_report:
    input:
        dataset=dataset_yaml,
        calibration="results/{dataset}/calibration_all.json",
        trials="reports/{dataset}/trials.csv",
    output:
        diagnostics=report(
            "reports/{dataset}/diagnostics.md",
            caption="../report/diagnostics.rst",
            category="{dataset}",
            labels={"figure": "diagnostics"},
        ),
        coverage_md=report(
            "reports/{dataset}/uncertainty_coverage.md",
            caption="../report/uncertainty_coverage.rst",
            category="{dataset}",
            labels={"figure": "uncertainty coverage"},
        ),
        coverage_csv="reports/{dataset}/uncertainty_coverage.csv",
    log:
        "logs/{dataset}/trust_report.log",
    threads: 1
    resources:
        mem_mb=500,
        runtime=5,
    script:
        "../../scripts/trust_report.py"
