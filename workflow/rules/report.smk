# Tables, figures (with captions for `snakemake --report`), the diagnostics and the Rerun
# recording. Input functions: common.smk.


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
        report=config["report"],
        evaluation=config["evaluation"],
        paper=lambda wc: plan(wc).paper,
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


rule rerun_stage:
    input:
        unpack(rerun_inputs),
    output:
        "results/{dataset}/rerun/{stage}.rrd",
    params:
        rerun=config["rerun"],
        evaluation=config["evaluation"],
    wildcard_constraints:
        stage="|".join(STAGES),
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
        rerun_stage_files,
    output:
        "reports/{dataset}/debug.rrd",
    params:
        rerun=config["rerun"],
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
        calibration=calibration_input,
    output:
        diagnostics=report(
            "reports/{dataset}/diagnostics.md",
            caption="../report/diagnostics.rst",
            category="{dataset}",
            labels={"figure": "diagnostics"},
        ),
    log:
        "logs/{dataset}/trust_report.log",
    threads: 1
    resources:
        mem_mb=500,
        runtime=5,
    script:
        "../../scripts/trust_report.py"


rule uncertainty_coverage:
    input:
        dataset=dataset_yaml,
        trials="reports/{dataset}/trials.csv",
    output:
        coverage_md=report(
            "reports/{dataset}/uncertainty_coverage.md",
            caption="../report/uncertainty_coverage.rst",
            category="{dataset}",
            labels={"figure": "uncertainty coverage"},
        ),
        coverage_csv="reports/{dataset}/uncertainty_coverage.csv",
    params:
        imaging_kind=config["imaging_model"]["kind"],
    log:
        "logs/{dataset}/uncertainty_coverage.log",
    threads: 1
    resources:
        mem_mb=500,
        runtime=5,
    script:
        "../../scripts/uncertainty_coverage.py"
