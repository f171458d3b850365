"""The study's report of one dataset: Table 1 (CSV and Markdown) and Figs. 9, 11, 12."""

from __future__ import annotations

from planecal.evaluation.bands import DEFAULT_BANDS_MM
from planecal.io.atomic import atomic_path, write_text
from planecal.study.figures import figure9, figure11, figure12
from planecal.study.options import ReportOptions
from planecal.study.tables import table1, table1_csv, table1_markdown


def trial_sequences(trials: list[dict]) -> tuple[str | None, str | None, str | None]:
    """``(single, multi, primary)``: the first single-plane and multi-plane sequence of the
    trial rows, and the one Table 1 shows (the single-plane one, else the multi-plane one)."""
    kinds = {}
    for t in trials:
        kinds.setdefault(t["sequence"], t["kind"])
    single = next((s for s, k in kinds.items() if k == "single_plane"), None)
    multi = next((s for s, k in kinds.items() if k == "multi_plane"), None)
    return single, multi, single or multi


def write_study_report(trials: list[dict], points: list[dict], dataset: str, *, table_csv, table_md, fig09, fig11,
                       fig12, bands=DEFAULT_BANDS_MM, options: ReportOptions | None = None, paper: bool = False) -> None:
    """Write Table 1 and Figs. 9, 11, 12 of a dataset's evaluated trials (atomically).

    Parameters
    ----------
    trials, points : list of dict
        ``reports/<dataset>/trials.csv`` and ``results/<dataset>/pra_points.csv`` rows.
    dataset : str
        The dataset's name (titles).
    table_csv, table_md, fig09, fig11, fig12 : path-like
        The outputs.
    bands : sequence of (lo, hi)
        Depth bands, mm (``evaluation.depth_bands_mm``).
    options : ReportOptions, optional
        Table 1's rows (default the schema's).
    paper : bool
        Show the paper's Table 1 beside ours (a dataset that reproduces its set-up).
    """
    options = ReportOptions() if options is None else options
    single, multi, primary = trial_sequences(trials)
    tab = table1(points, primary, rows=options.table_rows, bands=bands, trials=trials, paper=paper)
    write_text(table_csv, table1_csv(tab, bands))
    note = "" if points else "This dataset has no validation (wire phantom) frames: no PRA."
    write_text(table_md, table1_markdown(tab, f"Table 1: PRA by depth, {dataset} ({primary})", bands, note))
    has_truth = any(t.get("gt_rotation_deg") not in (None, "") for t in trials)
    for path, draw in [(fig09, lambda p: figure9(trials, primary, p)), (fig11, lambda p: figure11(trials, primary, p)),
                       (fig12, lambda p: figure12(trials, single, multi, p, has_truth))]:
        with atomic_path(path) as tmp:
            draw(tmp)
