"""The error budget: which of the paper's conditions give its Table 1.

Each source moves one condition of a simulated session from planecal's towards the paper's
(section 6.1), changing only what it names:

* ``click``: wire points picked by hand. The paper's blobs were "manually selected" and
  are "difficult to detect with a very high pixel accuracy" (reprojection ~3 px). A person
  clicks the centre of the displayed blob with an error that grows with the blob: Gaussian,
  per axis ``click_px`` at the top of the image, growing linearly to ``click_px *
  (1 + click_growth)`` at the bottom (the blob widens with depth, paper Fig. 10(b)). Applied
  to the wire detections in the evaluation (seeded); nothing else changes.
* ``sos_scale``: the paper's calibration for the speed of sound: its 8-DOF model of the echoes
  as recorded in water (``imaging_model.kind: affine``) and its correction to the validation
  medium (ax, ay scaled by c_validation / c_water = 1.03 about the image origin), instead of
  planecal's (the configured imaging model, and the evaluation's scan-line remap).
  ``sos_scale_axial``: ay only scaled, as for a linear probe. With the scan-geometry model
  planecal's calibrations are for the scanner's speed, so the paper's correction needs the
  paper's calibrations: these rows run their own trials with the 8-DOF model (the same frames
  and seeds); with ``imaging_model.kind: affine`` they reuse the session's trials.
* ``outliers_<p>``: one line per frame, as the paper's detector gave (30 detections, 9 off),
  wrong in ``p`` % of the frames: a chosen frame's candidates are replaced by one wrong line
  (brighter than the plane: 25-150 px off, or random), the other frames keep their
  candidate on the true echo. The measurements only.
* ``line_noise_<s>``: every candidate's end points and echo points moved by Gaussian noise
  of ``s`` px (per axis): the measurements only.
* ``paper_tracking``: the paper's camera set-up rendered by the simulator (a session of the
  same seed whose camera/boards differ and whose probe poses are drawn with the base
  configuration, so its ultrasound images are the base session's).
* ``all``: every source together.
"""

from __future__ import annotations

import logging
import zlib
from dataclasses import dataclass, replace

import numpy as np

from planecal.measurements.plane_lines import FrameMeasurements, SequenceMeasurements
from planecal.simulate.instances import wrong_line
from planecal.study.options import ErrorBudgetOptions

log = logging.getLogger("planecal.study")

__all__ = ["BUDGET_COLUMNS", "BudgetSession", "ErrorBudgetOptions", "budget_base_trials", "budget_corrections",
           "budget_session", "budget_title", "calibrations_by_n", "click_points", "error_budget_rows", "plot_budget",
           "render_paper_tracking", "run_source", "summarize", "trial_pra", "with_line_noise", "with_outliers"]

BUDGET_COLUMNS = ("source", "N", "pra_mean_mm", "pra_std_mm", "pra_median_mm", "reprojection_mean_px", "trials", "description")


def _rng(seed: int, *names) -> np.random.Generator:
    return np.random.default_rng([int(seed)] + [zlib.crc32(str(n).encode()) for n in names])


def click_points(uv, image_height: int, click_px: float, click_growth: float, seed: int) -> np.ndarray:
    """Wire points (V, 2) as a person would click them: ``uv`` plus a seeded Gaussian error
    whose per-axis std grows from ``click_px`` (row 0) to ``click_px (1 + click_growth)``
    (last row)."""
    uv = np.asarray(uv, float).reshape(-1, 2)
    sd = click_px * (1.0 + click_growth * np.clip(uv[:, 1] / max(image_height - 1, 1), 0, 1))
    return uv + _rng(seed, "click").normal(size=uv.shape) * sd[:, None]


def with_line_noise(meas: SequenceMeasurements, sigma_px: float, seed: int) -> SequenceMeasurements:
    """The measurements with every candidate's end points and echo points moved by
    Gaussian noise (per axis ``sigma_px``); the planes are untouched."""
    rng = _rng(seed, "line_noise", meas.name)
    frames = []
    for f in meas.frames:
        segs = f.segments + rng.normal(scale=sigma_px, size=f.segments.shape)
        pts = [p + rng.normal(scale=sigma_px, size=p.shape) for p in f.points]
        frames.append(replace(f, segments=segs, points=pts))
    return replace(meas, frames=frames)


def with_outliers(meas: SequenceMeasurements, true_candidate: dict, true_lines: dict, fraction: float, seed: int,
                  image_size=(640, 480)) -> SequenceMeasurements:
    """One candidate per frame; in ``round(fraction * frames)`` frames (seeded) a wrong one.

    Parameters
    ----------
    true_candidate : dict frame id -> candidate index on the true echo (frames without one
        keep their best-scored candidate, which is wrong)
    true_lines : dict frame id -> (3,) the true image line (for placing the wrong line)
    """
    rng = _rng(seed, "outliers", meas.name, fraction)
    ids = [f.id for f in meas.frames]
    n_out = int(round(fraction * len(ids)))
    wrong = set(rng.choice(ids, size=n_out, replace=False).tolist()) if n_out else set()
    frames = []
    for f in meas.frames:
        if not len(f.segments):
            frames.append(f)
            continue
        if f.id in wrong and f.id in true_lines:
            seg = wrong_line(rng, np.asarray(true_lines[f.id], float), image_size)
            pts = seg[0] + np.linspace(0, 1, 50)[:, None] * (seg[1] - seg[0])
            frames.append(FrameMeasurements(f.id, f.planes, seg[None], np.ones(1), [pts]))
            continue
        k = true_candidate.get(f.id, 0)
        frames.append(FrameMeasurements(f.id, f.planes, f.segments[k:k + 1], f.scores[k:k + 1], [f.points[k]]))
    return replace(meas, frames=frames)


def summarize(source: str, description: str, trial_pra: dict) -> list[dict]:
    """Rows (source, N, mean and std of the trials' PRA, mean reprojection error, trials)
    from ``{N: [(mean PRA, mean reprojection) of each trial]}``."""
    out = []
    for n in sorted(trial_pra):
        x = np.asarray(trial_pra[n], float).reshape(-1, 2)
        x = x[np.isfinite(x[:, 0])]
        out.append({"source": source, "N": int(n), "pra_mean_mm": float(np.mean(x[:, 0])) if len(x) else float("nan"),
                    "pra_std_mm": float(np.std(x[:, 0], ddof=1)) if len(x) > 1 else float("nan"),
                    "pra_median_mm": float(np.median(x[:, 0])) if len(x) else float("nan"),
                    "reprojection_mean_px": float(np.mean(x[:, 1])) if len(x) else float("nan"),
                    "trials": int(len(x)), "description": description})
    return out


def plot_budget(rows: list[dict], path, paper=None, title: str = "") -> None:
    """Per source (x) and N (colour): the trials' mean PRA (filled, +- std) and median
    (open); the paper's Table 1 totals as dashed lines in the same colours."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from planecal.io.atomic import atomic_path

    sources = list(dict.fromkeys(r["source"] for r in rows))
    ns = sorted({int(r["N"]) for r in rows})
    colours = plt.cm.viridis(np.linspace(0.0, 0.8, len(ns)))
    top, bottom = 30.0, 0.05  # a blown-up calibration (hundreds of mm) would flatten everything else
    fig, ax = plt.subplots(figsize=(max(8, 0.9 * len(sources) + 2), 5), constrained_layout=True)
    for j, (n, c) in enumerate(zip(ns, colours)):
        dx = 0.22 * (j - (len(ns) - 1) / 2)
        for i, s in enumerate(sources):
            r = next((r for r in rows if r["source"] == s and int(r["N"]) == n), None)
            if r is None or not np.isfinite(float(r["pra_mean_mm"])):
                continue
            m, sd, med = float(r["pra_mean_mm"]), float(r["pra_std_mm"]), float(r["pra_median_mm"])
            if m > top:
                ax.annotate(f"{m:.0f}", (i + dx, top), xytext=(i + dx, top * 0.55), ha="center", fontsize=7, color=c,
                            arrowprops={"arrowstyle": "->", "color": c})
            else:
                ax.errorbar(i + dx, m, yerr=[[min(np.nan_to_num(sd), m - bottom)], [np.nan_to_num(sd)]], fmt="o", color=c,
                            ms=5, capsize=2, label=f"N = {n}: mean +- std" if i == 0 else None)
            ax.plot(i + dx, min(med, top), "o", mfc="none", mec=c, ms=8, label=f"N = {n}: median" if i == 0 else None)
        if paper and n in paper:
            ax.axhline(paper[n], color=c, ls="--", lw=1, label=f"paper, N = {n}: {paper[n]:.2f} mm")
    ax.set_xticks(range(len(sources)))
    ax.set_xticklabels(sources, rotation=30, ha="right")
    ax.set_yscale("log")
    ax.set_ylim(bottom, top)
    ax.set_ylabel("PRA over the trials (mm)")
    ax.grid(True, which="both", axis="y", alpha=0.3)
    ax.legend(fontsize=7, ncol=3, loc="upper left")
    if title:
        ax.set_title(title)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def trial_pra(cals_by_n: dict, pts, correction) -> dict:
    """``{N: [(mean PRA, mean reprojection error) of each calibration]}`` for ``{N: [Calibration]}``."""
    from planecal.study.evaluate import evaluate_calibration

    out = {}
    for n, cals in cals_by_n.items():
        ev = [evaluate_calibration(c, pts, correction) for c in cals]
        out[n] = [(float(np.mean(e["pra_mm"])), float(np.mean(e["reprojection_px"]))) for e in ev]
    return out


def calibrations_by_n(rows: list[dict], sequence: str, n_frames, count: int | None = None) -> dict:
    """The ok trial calibrations of ``sequence`` per N (the first ``count`` trials)."""
    from planecal.study.evaluate import calibration_from_row

    out = {}
    for n in n_frames:
        rr = [r for r in rows if r.get("sequence") == sequence and str(r.get("n_frames")) == str(n) and r.get("status") == "ok"]
        rr = sorted(rr, key=lambda r: int(r["trial"]))
        if count is not None:
            rr = [r for r in rr if int(r["trial"]) < count]
        out[int(n)] = [calibration_from_row(r) for r in rr]
    return out


def run_source(meas: SequenceMeasurements, dataset: str, n_frames, count: int, study_seed: int, options) -> dict:
    """Trials of a modified sequence: ``{N: [Calibration]}`` (failed trials left out); ``options``:
    the trials' :class:`~planecal.estimation.options.CalibrationOptions`."""
    from planecal.study.evaluate import calibration_from_row
    from planecal.study.trials import run_trials

    out = {}
    for n in n_frames:
        rows = run_trials(meas, dataset, int(n), count, study_seed, options=options)
        out[int(n)] = [calibration_from_row(r) for r in rows if r["status"] == "ok"]
    return out


# --------------------------------------------------------------------------- the budget's sources
@dataclass(frozen=True)
class BudgetSession:
    """What the error budget needs of one simulated session.

    Attributes
    ----------
    image_height : int
        Rows of the ultrasound images (the click error grows towards the bottom).
    meas : SequenceMeasurements
        The primary sequence's measurements.
    points : planecal.study.evaluate.ValidationPoints
        The detected wire points.
    frames : dict
        :func:`planecal.study.limit.session_frames` of the primary sequence (each frame's
        candidate on the true echo, and its true line).
    """

    image_height: int
    meas: SequenceMeasurements
    points: object
    frames: dict

    def with_outliers(self, fraction: float, seed: int) -> SequenceMeasurements:
        """:func:`with_outliers` of this session's measurements, its true candidates and lines."""
        return with_outliers(self.meas, {k: f["candidate"] for k, f in self.frames.items()},
                             {k: f["line"] for k, f in self.frames.items()}, float(fraction), seed)

    def clicked(self, budget: ErrorBudgetOptions, seed: int):
        """The wire points as clicked by hand (:func:`click_points`)."""
        return replace(self.points, uv=click_points(self.points.uv, self.image_height, float(budget.click_px),
                                                    float(budget.click_growth), seed))


def budget_session(ds, ground_truth: dict, tracking, wires: dict, segments: dict, measurements: dict) -> BudgetSession:
    """A :class:`BudgetSession` from a session's dataset, ground truth, tracking, wire detections,
    segments and measurements (by sequence)."""
    from planecal.estimation.procedure import primary_sequence
    from planecal.study.evaluate import validation_points
    from planecal.study.limit import session_frames

    seq = primary_sequence(measurements)
    return BudgetSession(int(ds.ultrasound.image_size[1]), measurements[seq],
                         validation_points(ds, tracking, wires, ground_truth),
                         session_frames(ds, ground_truth, tracking, segments, seq))


def budget_corrections(ds, evaluation, estimate_speed: float | None = None) -> dict:
    """The speed-of-sound corrections the budget compares: ``ours`` (the configured one, from the
    medium planecal's calibrations are for: ``estimate_speed``, m/s, default the calibration
    medium), and the paper's, from its 8-DOF calibrations in the calibration medium: ``scale``
    (ax and ay scaled by c_validation / c_calibration, or the configured axes) and
    ``scale_axial`` (ay only)."""
    from planecal.study.evaluate import sound_speed_correction

    paper = evaluation.replace(speed_of_sound_correction="scale")
    return {"ours": sound_speed_correction(ds, evaluation, estimate_speed),
            "scale": sound_speed_correction(ds, paper, None),
            "scale_axial": sound_speed_correction(ds, paper.replace(speed_of_sound_axes="axial"), None)}


def error_budget_rows(session: BudgetSession, base_trials: list[dict], dataset: str, corrections: dict, *,
                      budget: ErrorBudgetOptions, seed: int, options, paper_tracking: BudgetSession | None = None) -> list[dict]:
    """Every row of the error budget (``reports/<dataset>/error_budget.csv``), source by source.

    Parameters
    ----------
    session : BudgetSession
        The simulated session.
    base_trials : list of dict
        The session's own trials at the budget's N (``results/<dataset>/error_budget/trials.csv``).
    dataset : str
        The dataset's name (seeds the trials of the modified sessions).
    corrections : dict
        :func:`budget_corrections` of the session's dataset.
    budget : ErrorBudgetOptions
    seed : int
        The study's seed (``trials.seed``): frame draws and the sources' noise.
    options : CalibrationOptions
        The trials' calibration options.
    paper_tracking : BudgetSession, optional
        The session re-rendered with the paper-like tracking (``budget.full``).

    Returns
    -------
    list of dict
        :data:`BUDGET_COLUMNS` rows: per source (in the order of the module docstring) and N.
    """
    ns, count = [int(n) for n in budget.n_frames], budget.trials
    ours, scale, scale_axial = corrections["ours"], corrections["scale"], corrections["scale_axial"]
    pts, clicked = session.points, session.clicked(budget, seed)
    log.info("%d validation points; %d of %d frames with a candidate on the echo", len(pts), len(session.frames),
             len(session.meas.frames))

    paper_options = options if options.imaging.kind == "affine" else \
        options.replace(imaging=replace(options.imaging, kind="affine"))

    def run(meas, opts=options):
        return run_source(meas, dataset, ns, count, seed, opts)

    rows = []
    base = calibrations_by_n(base_trials, session.meas.name, ns, count)
    paper_base = base if paper_options is options else run(session.meas, paper_options)
    rows += summarize("ours", "the session as simulated; planecal's evaluation", trial_pra(base, pts, ours))
    rows += summarize("click", f"wire points clicked by hand ({budget.click_px} px std, x{1 + budget.click_growth} at the bottom)",
                      trial_pra(base, clicked, ours))
    rows += summarize("sos_scale", f"speed of sound: the 8-DOF model in water, ax, ay scaled by {scale.ratio:.3f} (the paper's correction)",
                      trial_pra(paper_base, pts, scale))
    rows += summarize("sos_scale_axial", f"speed of sound: the 8-DOF model in water, ay only scaled by {scale_axial.ratio:.3f} "
                      "(a linear probe's correction)", trial_pra(paper_base, pts, scale_axial))
    for f in budget.outlier_fractions:
        cals = run(session.with_outliers(f, seed))
        rows += summarize(f"outliers_{round(100 * f)}", f"one line per frame, {round(100 * f)} % of frames a brighter wrong line",
                          trial_pra(cals, pts, ours))
        log.info("outliers %.2f done", f)
    for s in budget.line_noise_px:
        cals = run(with_line_noise(session.meas, float(s), seed))
        rows += summarize(f"line_noise_{s:g}", f"line points + {s:g} px Gaussian noise", trial_pra(cals, pts, ours))
        log.info("line noise %g done", s)
    f30 = float(budget.all_outlier_fraction)
    cals = run(session.with_outliers(f30, seed))
    rows += summarize(f"click+outliers_{round(100 * f30)}", "click and one line per frame with outliers, nothing else",
                      trial_pra(cals, clicked, ours))
    if paper_options is not options:
        cals = run(session.with_outliers(f30, seed), paper_options)
    rows += summarize(f"click+outliers_{round(100 * f30)}+sos_axial",
                      "the same with the 8-DOF model in water and the axial speed-of-sound scaling",
                      trial_pra(cals, clicked, scale_axial))
    every, desc = session, "click + sos_scale (the 8-DOF model in water) + outliers + line noise"
    if budget.full:
        if paper_tracking is None:
            raise ValueError("error_budget.full needs the paper-tracking session")
        cals = run(paper_tracking.meas)
        rows += summarize("paper_tracking", "the paper-like camera set-up, rendered", trial_pra(cals, paper_tracking.points, ours))
        every, desc = paper_tracking, "paper_tracking + " + desc
    m = with_line_noise(every.with_outliers(f30, seed), float(budget.all_line_noise_px), seed)
    rows += summarize("all", desc, trial_pra(run(m, paper_options), every.clicked(budget, seed), scale))
    return rows


def budget_title(dataset: str, budget: ErrorBudgetOptions) -> str:
    """The error budget figure's title."""
    return f"{dataset}: error budget ({'full' if budget.full else 'small'})"


def budget_base_trials(meas: SequenceMeasurements, dataset: str, main_rows: list[dict], *, budget: ErrorBudgetOptions,
                       trials, options) -> list[dict]:
    """The session's own trials at the budget's N: the main study's rows where it ran that N
    (with at least as many trials), the same trials run here otherwise.

    Parameters
    ----------
    meas : SequenceMeasurements
        The primary sequence's measurements.
    dataset : str
    main_rows : list of dict
        The main study's trial rows at the budget's N (any sequences).
    budget : ErrorBudgetOptions
    trials : planecal.study.options.TrialsOptions
        The main study's trials (its count and seed).
    options : CalibrationOptions
    """
    from planecal.study.trials import run_trials

    count = budget.trials
    have = {}
    for r in main_rows:
        if r["sequence"] == meas.name and r["trial"] != "" and int(r["trial"]) < count:
            have.setdefault(int(r["n_frames"]), []).append(r)
    rows = []
    for n in budget.n_frames:
        n = int(n)
        if n in have and len(have[n]) >= min(count, int(trials.count)):
            rows += have[n]
            log.info("N=%d: %d trials reused from the main study", n, len(have[n]))
        else:
            rows += run_trials(meas, dataset, n, count, int(trials.seed), options=options)
            log.info("N=%d: %d trials run", n, count)
    return rows


def render_paper_tracking(out, seed: int, base_config, overrides) -> None:
    """Render a session again with the paper-like camera set-up (the ``paper_tracking`` source).

    The same seed as the session, and its probe poses drawn with its own configuration
    (``base_config``, a simulation YAML or None), so that the ultrasound images are the same
    and only the tracking differs; ``overrides`` (``error_budget.paper_tracking``) changes the
    camera and boards. Written into the folder ``out``.
    """
    from pathlib import Path

    import yaml

    from planecal.simulate import simulate_session
    from planecal.simulate.config import load_config, merge_config

    base_cfg = yaml.safe_load(Path(base_config).read_text()) if base_config else {}
    over = yaml.safe_load(Path(overrides).read_text()) or {}
    variant = merge_config(load_config(base_cfg), over, where=str(overrides))
    simulate_session(out, seed=int(seed), config=variant, pose_config=base_cfg, force=True)
