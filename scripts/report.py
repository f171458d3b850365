"""Rule report: Table 1 (CSV and Markdown) and Figs. 9, 11, 12."""
from planecal.evaluation.bands import as_bands
from planecal.io.atomic import atomic_path, write_text
from planecal.pipeline.jobs import job
from planecal.study.figures import figure9, figure11, figure12
from planecal.study.tables import table1, table1_csv, table1_markdown
from planecal.study.trials import read_rows

with job(snakemake, "report") as log:
    trials = read_rows(snakemake.input.trials)
    points = read_rows(snakemake.input.points)
    ds = snakemake.wildcards.dataset
    kinds = {}
    for t in trials:
        kinds.setdefault(t["sequence"], t["kind"])
    single = next((s for s, k in kinds.items() if k == "single_plane"), None)
    multi = next((s for s, k in kinds.items() if k == "multi_plane"), None)
    primary = single or multi
    bands = as_bands(snakemake.params.bands)
    tab = table1(points, primary, rows=snakemake.params.rows, bands=bands, trials=trials)
    write_text(snakemake.output.table_csv, table1_csv(tab, bands))
    note = "" if points else "This dataset has no validation (wire phantom) frames: no PRA."
    write_text(snakemake.output.table_md, table1_markdown(tab, f"Table 1: PRA by depth, {ds} ({primary})", bands, note))
    has_truth = any(t.get("gt_rotation_deg") not in (None, "") for t in trials)
    for key, fn in [("fig09", lambda p: figure9(trials, primary, p)), ("fig11", lambda p: figure11(trials, primary, p)),
                    ("fig12", lambda p: figure12(trials, single, multi, p, has_truth))]:
        with atomic_path(getattr(snakemake.output, key)) as tmp:
            fn(tmp)
    log.info("report for %s written", ds)
