"""The accuracy limit of a simulated session: its noise measured against ground truth, the
Cramer-Rao bound (:mod:`planecal.evaluation.limit`) for the frames of every trial, and the
trials' errors against the truth beside it.

Noise measured on the session (evaluation code: it reads ``ground_truth.yaml``):

* line: each frame's candidate on the plane echo (the candidate within
  :data:`planecal.evaluation.quality.LINE_TOL_PX` RMS of the true echo) is measured by the
  line fitted (orthogonal least squares) to its sub-pixel echo points, as the refinement
  sees it: the errors of that line against the true image line (under the true calibration)
  at the two extremities of the echo points, pooled over frames into a 2 x 2 covariance
  (``endpoint_cov``; model misfit and the segmentation's bias count as noise). The echo
  points' own errors are correlated along a line, so treating them as independent would
  make the bound too low; the candidate's segment end points (RANSAC's input) are noisier
  than the fitted line and would make it too high. Both RMS figures are reported.
* probe tracking: the second moment of the pose errors ``T_true^-1 T_tracked`` over the
  sequence's tracked frames;
* phantom tracking: one pose per session cannot give a covariance, so the probe's is used
  for it (the phantom boards are larger than the probe's: a conservative proxy).
"""

from __future__ import annotations

import logging
from dataclasses import replace

import numpy as np

from planecal.calibration import PARAM_NAMES, Calibration
from planecal.evaluation.accuracy import calibration_error
from planecal.evaluation.limit import (
    NoiseModel,
    combine_information,
    covariance_from_information,
    crlb,
    frame_information,
    image_grid,
    mapped_point_jacobian,
    pose_error_covariance,
    rotation_rms_deg,
    translation_rms_mm,
)
from planecal.evaluation.quality import LINE_TOL_PX, segment_rms_to_echo
from planecal.geometry import invert_rigid, transform_planes

log = logging.getLogger("planecal.study")

LIMIT_COLUMNS = ("sequence", "n_frames", "trials", "metric", "bound", "bound_with_phantom", "bound_line_only",
                 "refined_rms", "initial_rms", "refined_median")


def session_frames(ds, gt: dict, tracking, segments: dict, sequence: str) -> dict:
    """Per frame of ``sequence`` with a candidate on the plane echo: its true marker-frame
    plane, the measurement points (the candidate's end points projected on the true line),
    ``marker_from_phantom`` (true), and the end-point and echo-point residuals against the
    true line (px).

    Returns
    -------
    dict of frame id -> dict(candidate (index), line (true, normalised), plane, points (the
    echo points' extremities on the true line), marker_from_phantom, end_residuals (of the
    fitted line there), segment_residuals (of the candidate's end points), echo_residuals)
    """
    seq = ds.sequences[sequence]
    ph = ds.phantoms[seq.phantom]
    if ph.planes is None or len(ph.planes) != 1:
        raise ValueError(f"session_frames: sequence {sequence} is not a single-plane sequence")
    T_ph = np.asarray(gt["phantoms"][seq.phantom]["camera_from_phantom"], float)
    cands_by_frame = segments.get("sequences", {}).get(sequence, {})
    tracked = set(tracking.sequences[sequence].ids) if sequence in tracking.sequences else set()
    out = {}
    for f in gt["sequences"][sequence]["frames"]:
        fid = int(f["id"])
        line = (f.get("lines") or [None])[0]
        echo = (f.get("echo") or [None])[0]
        cands = cands_by_frame.get(str(fid))
        if fid not in tracked or line is None or echo is None or not cands:
            continue
        line = np.asarray(line, float)
        line = line / np.linalg.norm(line[:2])
        rms = [segment_rms_to_echo(c["segment"], echo)[0] for c in cands]
        k = int(np.argmin(rms))
        if not rms[k] <= LINE_TOL_PX:
            continue
        seg = np.asarray(cands[k]["segment"], float)
        d_seg = seg @ line[:2] + line[2]
        pts = np.asarray(cands[k].get("points") or [], float).reshape(-1, 2)
        if len(pts) < 3:
            continue
        ends, d_end = _fitted_line_ends(pts, line)
        on_line = ends - (ends @ line[:2] + line[2])[:, None] * line[None, :2]
        M = invert_rigid(np.asarray(f["camera_from_marker"], float)) @ T_ph
        out[fid] = {
            "segment_residuals": d_seg,
            "candidate": k,
            "line": line,
            "plane": transform_planes(M, ph.planes[0]),
            "points": on_line,
            "marker_from_phantom": M,
            "end_residuals": d_end,
            "echo_residuals": pts @ line[:2] + line[2] if len(pts) else np.zeros(0),
        }
    return out


def _fitted_line_ends(pts, line):
    """The orthogonal LS line through ``pts`` (k, 2): its points (2, 2) nearest the two
    extremities of ``pts`` along the true ``line``, and their signed distances (2,) to it."""
    c = pts.mean(0)
    _, _, Vt = np.linalg.svd(pts - c, full_matrices=False)
    d = Vt[0]
    t_true = np.array([-line[1], line[0]])
    s = (pts - c) @ t_true
    ends_true = [pts[np.argmin(s)], pts[np.argmax(s)]]
    out = []
    for q in ends_true:
        foot = q - (q @ line[:2] + line[2]) * line[:2]          # on the true line
        # where the fitted line crosses the true line's normal at that foot
        nrm = line[:2]
        A = np.column_stack([d, -nrm])
        lam = np.linalg.solve(A, foot - c)
        out.append(c + lam[0] * d)
    ends = np.array(out)
    return ends, ends @ line[:2] + line[2]


def session_noise(gt: dict, tracking, frames: dict, sequence: str) -> tuple[NoiseModel, dict]:
    """The noise model measured on the session, and its figures (JSON-ready)."""
    pairs = np.array([f["end_residuals"] for f in frames.values()]).reshape(-1, 2)
    end = pairs.ravel()
    seg = np.concatenate([f["segment_residuals"] for f in frames.values()]) if frames else np.zeros(0)
    echo = np.concatenate([f["echo_residuals"] for f in frames.values()]) if frames else np.zeros(0)
    if len(pairs) < 3:
        raise ValueError(f"session_noise: sequence {sequence} has no candidate on the plane echo")
    st = tracking.sequences[sequence]
    truth = {int(f["id"]): np.asarray(f["camera_from_marker"], float) for f in gt["sequences"][sequence]["frames"]}
    ids = [i for i in st.ids if i in truth]
    S = pose_error_covariance(np.array([st.frame(i).camera_from_marker for i in ids]), np.array([truth[i] for i in ids]))
    line_px = float(np.sqrt(np.mean(end**2)))
    E = pairs.T @ pairs / len(pairs)  # second moment: a bias counts as noise
    noise = NoiseModel(line_px, S, S.copy(), endpoint_cov=E)
    info = {
        "fitted_line_end_rms_px": line_px,
        "fitted_line_end_mean_px": float(np.mean(end)),
        "fitted_line_end_correlation": float(E[0, 1] / np.sqrt(E[0, 0] * E[1, 1])),
        "segment_endpoint_rms_px": float(np.sqrt(np.mean(seg**2))) if len(seg) else float("nan"),
        "echo_point_rms_px": float(np.sqrt(np.mean(echo**2))) if len(echo) else float("nan"),
        "frames_with_true_candidate": len(frames),
        "pose_rotation_rms_deg": float(np.degrees(np.sqrt(np.trace(S[:3, :3])))),
        "pose_translation_rms_mm": float(np.sqrt(np.trace(S[3:, 3:]))),
        "pose_frames": len(ids),
        "phantom_pose_cov": "the probe's (proxy)",
    }
    return noise, info


def _rms(x):
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x**2))) if len(x) else float("nan")


def limit_rows(trial_rows: list[dict], frames: dict, noise: NoiseModel, truth: Calibration, sequence: str,
               image_size=(640, 480)) -> list[dict]:
    """Per N and metric: the bound (RMS over the trials of the bound for each trial's frames
    that have a candidate on the echo) from line and probe-tracking noise (``bound``), with
    the phantom-pose term too (``bound_with_phantom``), from line noise only
    (``bound_line_only``); and the RMS error against the truth of the refined and of the
    initial (RANSAC) calibrations (and the refined ones' median: the RMS is dominated by
    any trial RANSAC got wrong).

    Metrics: ``mapping_mm`` (RMS over the 9 x 9 image grid of the mapped-point error),
    ``rotation_deg``, ``translation_mm``.
    """
    ids_all = list(frames)
    pos = {fid: i for i, fid in enumerate(ids_all)}
    planes = np.array([frames[i]["plane"] for i in ids_all]).reshape(-1, 4)
    pts = [frames[i]["points"] for i in ids_all]
    M = np.array([frames[i]["marker_from_phantom"] for i in ids_all]).reshape(-1, 4, 4)
    A, U, W = frame_information(truth, planes, pts, noise, M)
    A0, _, _ = frame_information(truth, planes, pts, replace(noise, pose_cov=np.zeros((6, 6))))
    by_n: dict[int, list] = {}
    for r in trial_rows:
        if r.get("sequence") == sequence and r.get("status") == "ok":
            by_n.setdefault(int(r["n_frames"]), []).append(r)
    kinds = ("bound", "bound_with_phantom", "bound_line_only", "refined_rms", "initial_rms")
    # the metrics are quadratic forms of the covariance with Jacobians fixed at the truth
    Jm = mapped_point_jacobian(truth, image_grid(image_size))
    A_map = np.einsum("pki,pkj->ij", Jm, Jm) / len(Jm)
    out = []
    for n in sorted(by_n):
        acc = {k: {"mapping_mm": [], "rotation_deg": [], "translation_mm": []} for k in kinds}
        for r in by_n[n]:
            sel = [pos[int(i)] for i in str(r["frames"]).split() if int(i) in pos]
            try:
                covs = {"bound": covariance_from_information(combine_information(A[sel], U[sel], W[sel])),
                        "bound_with_phantom": covariance_from_information(
                            combine_information(A[sel], U[sel], W[sel], noise.phantom_pose_cov)),
                        "bound_line_only": covariance_from_information(combine_information(A0[sel], U[sel], W[sel]))}
            except np.linalg.LinAlgError:
                continue
            for k, cov in covs.items():
                acc[k]["mapping_mm"].append(float(np.sqrt(np.trace(A_map @ cov))))
                acc[k]["rotation_deg"].append(rotation_rms_deg(truth, cov))
                acc[k]["translation_mm"].append(translation_rms_mm(cov))
            cal = Calibration.from_params([float(r[k]) for k in PARAM_NAMES])
            for k, c in (("refined_rms", cal), ("initial_rms", _initial(r))):
                if c is None:
                    continue
                err = calibration_error(c, truth, image_size)
                acc[k]["mapping_mm"].append(err.mapping_rms_mm)
                acc[k]["rotation_deg"].append(err.rotation_deg)
                acc[k]["translation_mm"].append(err.translation_mm)
        for m in ("mapping_mm", "rotation_deg", "translation_mm"):
            row = {"sequence": sequence, "n_frames": n, "trials": len(acc["bound"][m]), "metric": m}
            row.update({k: _rms(acc[k][m]) for k in kinds})
            row["refined_median"] = float(np.median(acc["refined_rms"][m])) if acc["refined_rms"][m] else float("nan")
            out.append(row)
    return out


def bound_map(frames: dict, noise: NoiseModel, truth: Calibration, image_size=(640, 480), step_px: int = 20):
    """The bound's (line and probe-tracking noise) RMS mapped-point error (mm) per pixel
    (grid every ``step_px``) for all the frames with a candidate on the echo:
    ``(u (U,), v (V,), rms (V, U))``."""
    from planecal.evaluation.limit import mapped_point_covariance

    fr = list(frames.values())
    C = crlb(truth, np.array([f["plane"] for f in fr]), [f["points"] for f in fr], replace(noise, phantom_pose_cov=np.zeros((6, 6))))
    u = np.arange(0, image_size[0], step_px, dtype=float)
    v = np.arange(0, image_size[1], step_px, dtype=float)
    grid = np.stack(np.meshgrid(u, v), -1).reshape(-1, 2)
    P = mapped_point_covariance(truth, C, grid)
    return u, v, np.sqrt(np.trace(P, axis1=1, axis2=2)).reshape(len(v), len(u))


def _initial(row: dict) -> Calibration | None:
    try:
        return Calibration.from_params([float(row[f"init_{k}"]) for k in PARAM_NAMES])
    except (KeyError, ValueError, TypeError):
        return None


def plot_limit(rows: list[dict], path, title: str = "", image_map=None) -> None:
    """RMS error against the truth per N (refined, initial) and the bound, one panel per
    metric; with ``image_map = (u, v, rms, label)`` a fourth panel maps the bound over the image."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from planecal.io.atomic import atomic_path

    metrics = [("mapping_mm", "mapped points over the image (mm)"), ("rotation_deg", "rotation (deg)"),
               ("translation_mm", "translation (mm)")]
    fig, axes = plt.subplots(1, 4 if image_map else 3, figsize=(17.5 if image_map else 13, 4.8), layout="constrained")
    for ax, (m, label) in zip(axes, metrics):
        rr = [r for r in rows if r["metric"] == m]
        n = [int(r["n_frames"]) for r in rr]
        for key, style, lab in (("refined_rms", "o-", "minimal + RANSAC + LM"), ("initial_rms", "s--", "minimal + RANSAC (before LM)"),
                                ("refined_median", "^", "minimal + RANSAC + LM, median"),
                                ("bound", "k-", "CRLB (line + probe tracking noise)"),
                                ("bound_with_phantom", "k--", "CRLB (+ phantom pose, proxy)"), ("bound_line_only", "k:", "CRLB (line noise only)")):
            y = [float(r[key]) for r in rr]
            if np.isfinite(y).any():
                ax.plot(n, y, style, label=lab, ms=4)
        ax.set_yscale("log")
        ax.set_xlabel("N (frames)")
        ax.set_ylabel(f"RMS error vs truth: {label}")
        ax.grid(True, which="both", alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=len(labels), fontsize=8)
    if image_map:
        u, v, rms, lab = image_map
        im = axes[3].imshow(rms, extent=(u[0], u[-1], v[-1], v[0]), cmap="viridis", aspect="equal")
        cs = axes[3].contour(u, v, rms, colors="w", linewidths=0.6)
        axes[3].clabel(cs, fontsize=7, fmt="%.2f")
        fig.colorbar(im, ax=axes[3], shrink=0.8, label="bound: RMS mapped-point error (mm)")
        axes[3].set_xlabel("u (px)")
        axes[3].set_ylabel("v (px)")
        axes[3].set_title(lab, fontsize=9)
    if title:
        fig.suptitle(title)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def limit_study(ds, ground_truth: dict, tracking, segments: dict, trials: list[dict], estimate_speed: float | None = None):
    """The accuracy limit of a simulated dataset's single-plane sequences (the ``limit`` rule).

    ``estimate_speed`` (m/s): the speed of sound the trials' calibrations are for
    (:func:`planecal.imaging.model.dataset_estimate_speed`; default the calibration medium's):
    the bound is taken at the truth for that medium, the points on its display.

    For each single-plane sequence with ground truth: the noise measured on the session
    (:func:`session_noise`), the bound per N beside the trials' errors (:func:`limit_rows`), and
    for the first one the bound's map over the image (:func:`bound_map`).

    Returns
    -------
    rows : list of dict
        :data:`LIMIT_COLUMNS` rows.
    noise : dict
        Per sequence, the measured noise and its model (``results/<dataset>/limit_noise.json``).
    image_map : tuple or None
        ``(u, v, rms, label)`` for :func:`plot_limit`.
    title : str
        The figure's title.
    """
    from planecal.dataset.truth import truth_for_speed

    seqs = [s for s in ds.sequences if ds.sequence_kind(s) == "single_plane" and s in ground_truth.get("sequences", {})]
    rows, noise_info, image_map = [], {}, None
    size = tuple(ds.ultrasound.image_size)
    c_cal = float(ds.speed_of_sound.calibration_medium)
    c_e = c_cal if estimate_speed is None else float(estimate_speed)
    truth = truth_for_speed(ground_truth, c_e)  # the truth for the medium the trials are for
    geometry = None
    if c_e != c_cal:  # the points where the trials' calibrations saw them: on the estimate's display
        from planecal.measurements.prior import sequence_geometry

        geometry = sequence_geometry(ds, seqs[0]) if seqs else None
    for seq in seqs:
        frames = session_frames(ds, ground_truth, tracking, segments, seq)
        if geometry is not None:
            for f in frames.values():
                f["points"] = geometry.remap(f["points"], c_cal / c_e)
        try:
            noise, info = session_noise(ground_truth, tracking, frames, seq)
        except ValueError as exc:  # no candidate on the echo: nothing to measure the noise on
            log.warning("%s: no bound: %s", seq, exc)
            continue
        log.info("%s noise: %s", seq, info)
        noise_info[seq] = {**info, "model": noise.to_dict()}
        rows += limit_rows(trials, frames, noise, truth, seq, size)
        if image_map is None:
            u, v, rms = bound_map(frames, noise, truth, size)
            image_map = (u, v, rms, f"bound, all {len(frames)} frames on the echo")
    return rows, noise_info, image_map, f"{ds.name}: accuracy limit ({', '.join(seqs)})"
