"""Evaluation of the trial study: per-point PRA / reprojection, per-trial summaries, errors
against the all-frame calibration and (simulated datasets) against ground truth."""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from planecal.calibration import PARAM_NAMES, Calibration
from planecal.evaluation import (
    DEFAULT_BANDS_MM,
    SoundSpeedCorrection,
    band_column,
    band_label,
    calibration_error,
    depth_band_labels,
    point_errors,
    pra,
)
from planecal.evaluation.bands import band_columns
from planecal.evaluation.options import EvaluationOptions
from planecal.study.rows import TRIAL_COLUMNS

log = logging.getLogger("planecal.study")


@dataclass(frozen=True)
class ValidationPoints:
    """Detected wire points of the validation frames, with what PRA needs (V points).

    ``station_from_marker`` (V, 4, 4) tracked pose of each point's frame; ``uv`` (V, 2) px;
    ``wire_point`` / ``wire_direction`` (V, 3) the matched wire in the station frame;
    ``depth_mm`` (V,) the paper's depth: distance from the probe face along the point's scan
    line on the scanner's display scale (:meth:`planecal.scan_geometry.ScanGeometry.depth_mm`),
    the same for every calibration evaluated; ``true_uv``, ``true_xyz``, ``true_pose``:
    ground truth for the same wire crossing (NaN when unknown).
    """

    frame: np.ndarray
    wire: np.ndarray
    uv: np.ndarray
    station_from_marker: np.ndarray
    wire_point: np.ndarray
    wire_direction: np.ndarray
    depth_mm: np.ndarray
    true_uv: np.ndarray
    true_xyz: np.ndarray
    true_pose: np.ndarray

    def __len__(self) -> int:
        return len(self.frame)


def validation_points(ds, tracking, wires: dict, ground_truth: dict | None = None, geometry=None) -> ValidationPoints:
    """Collect the matched wire points of the tracked validation frames.

    Frames dropped by tracking are skipped; wires come from the dataset in the phantom's
    marker frame and are mapped to the station frame with the tracked phantom pose. The
    depth of each point is measured with ``geometry`` (a
    :class:`~planecal.scan_geometry.ScanGeometry`; default: :func:`dataset_scan_geometry`).

    Raises
    ------
    DatasetError
        No geometry given and none can be read off the dataset's images.
    """
    empty = ValidationPoints(*(np.zeros((0,) + s) for s in [(), (), (2,), (4, 4), (3,), (3,), (), (2,), (3,), (4, 4)]))
    if ds.validation is None or tracking.validation is None or not wires.get("frames"):
        return empty
    ph = ds.phantoms[ds.validation.phantom]
    T_ph = tracking.phantoms[ds.validation.phantom].camera_from_phantom
    wire_geo = {w.id: (T_ph[:3, :3] @ w.point + T_ph[:3, 3], T_ph[:3, :3] @ w.direction) for w in ph.wires}
    gt_frames = {}
    if ground_truth is not None:
        for f in ground_truth.get("validation", {}).get("frames", []):
            gt_frames[int(f["id"])] = f
    rows = []
    tracked = {f.id: f for f in tracking.validation.frames}
    for fid_s, fr in wires["frames"].items():
        fid = int(fid_s)
        if fid not in tracked:
            continue
        T = tracked[fid].camera_from_marker
        gt = gt_frames.get(fid)
        gt_w = {str(w["id"]): w for w in gt["wires"]} if gt else {}
        for m in fr["matches"]:
            p, d = wire_geo[m["wire"]]
            uv = np.asarray(m["uv"], float)
            g = gt_w.get(m["wire"])
            rows.append(
                (
                    fid,
                    m["wire"],
                    uv,
                    T,
                    p,
                    d,
                    np.asarray(g["uv"], float) if g else np.full(2, np.nan),
                    np.asarray(g["camera_xyz"], float) if g else np.full(3, np.nan),
                    np.asarray(gt["camera_from_marker"], float) if g else np.full((4, 4), np.nan),
                )
            )
    if not rows:
        return empty
    cols = list(zip(*rows))
    geometry = dataset_scan_geometry(ds) if geometry is None else geometry
    uv = np.array(cols[2])
    return ValidationPoints(
        frame=np.array(cols[0], int),
        wire=np.array(cols[1], dtype=object),
        uv=uv,
        station_from_marker=np.array(cols[3]),
        wire_point=np.array(cols[4]),
        wire_direction=np.array(cols[5]),
        depth_mm=geometry.depth_mm(uv),
        true_uv=np.array(cols[6]),
        true_xyz=np.array(cols[7]),
        true_pose=np.array(cols[8]),
    )


def calibration_from_row(row: dict) -> Calibration:
    """The calibration of a trial row (``rx .. ay`` columns)."""
    return Calibration.from_params([float(row[k]) for k in PARAM_NAMES])


def evaluate_calibration(cal: Calibration, pts: ValidationPoints, correction: SoundSpeedCorrection) -> dict:
    """Per-point arrays (V,) for one calibration.

    ``pra_mm``: the paper's PRA, the distance from the reconstructed wire point (detected
    pixel, tracked pose) to where the tracked wire meets the *calibrated* scan plane; both
    points lie in that plane, so an error normal to it does not count.
    ``true_crossing_mm``: the distance from the same reconstructed point to the *true* wire
    crossing (ground truth, 3-D: in-plane and out-of-plane error, detection and tracking
    included).
    ``pra_true_mm``: the true pixel reconstructed with the true pose against the true
    crossing: the error due to the calibration (and the speed-of-sound correction) alone.
    ``reprojection_px``: blob to re-projected intersection, px.
    Ground-truth arrays are NaN where the point has no truth.
    """
    if len(pts) == 0:
        z = np.zeros(0)
        return {"pra_mm": z, "reprojection_px": z, "pra_true_mm": z, "true_crossing_mm": z}
    we = pra(cal, pts.station_from_marker, pts.uv, pts.wire_point, pts.wire_direction, correction)
    has_gt = np.all(np.isfinite(pts.true_uv), axis=1)
    pra_true = np.full(len(pts), np.nan)
    crossing = np.full(len(pts), np.nan)
    if has_gt.any():
        pra_true[has_gt] = point_errors(cal, pts.true_pose[has_gt], pts.true_uv[has_gt], pts.true_xyz[has_gt], correction)
        crossing[has_gt] = point_errors(cal, pts.station_from_marker[has_gt], pts.uv[has_gt], pts.true_xyz[has_gt], correction)
    return {"pra_mm": we.pra_mm, "reprojection_px": we.reprojection_px, "pra_true_mm": pra_true, "true_crossing_mm": crossing}


def _band_means(values, labels, bands):
    """Mean of ``values`` over the points of each band: {band column: mean}."""
    out = {}
    for lo, hi in bands:
        lab = band_label(lo, hi)
        sel = np.array([l == lab for l in labels], bool)
        out[band_column(lo, hi)] = float(np.nanmean(values[sel])) if sel.any() and np.isfinite(values[sel]).any() else float("nan")
    return out


def evaluate_trials(
    rows: list[dict],
    pts: ValidationPoints,
    correction: SoundSpeedCorrection,
    references: dict,
    truth: Calibration | None,
    *,
    bands=DEFAULT_BANDS_MM,
    image_size=(640, 480),
    alternative: SoundSpeedCorrection | None = None,
):
    """Summaries per trial and rows per (trial, validation point).

    Parameters
    ----------
    rows : list of dict
        Trial rows (:data:`planecal.study.trials.TRIAL_COLUMNS`), any sequences.
    pts : ValidationPoints
    correction : SoundSpeedCorrection
        From the calibration medium to the validation medium.
    references : dict
        ``{"own": {sequence: Calibration}, "common": Calibration}``: each sequence's
        all-frame calibration, and the primary (single-plane) one used as the common
        reference of Fig. 12.
    truth : Calibration or None
        The ground-truth calibration for the medium the calibrations are for
        (:func:`planecal.dataset.truth.truth_for_speed`).
    alternative : SoundSpeedCorrection, optional
        A second correction (e.g. the paper's scale adjustment) whose mean PRA is reported
        as ``pra_alt_mm``, to show what the choice of correction does.

    Returns
    -------
    (trial_rows, point_rows) : lists of dict
    """
    labels = depth_band_labels(pts.depth_mm, bands)
    trial_out, point_out = [], []
    for r in rows:
        t = dict(r)
        if r["status"] != "ok":
            trial_out.append(t)
            continue
        cal = calibration_from_row(r)
        ev = evaluate_calibration(cal, pts, correction)
        t["pra_mm"] = float(np.mean(ev["pra_mm"])) if len(pts) else float("nan")
        t["reprojection_px"] = float(np.mean(ev["reprojection_px"])) if len(pts) else float("nan")
        t.update(_band_means(ev["pra_mm"], labels, bands))
        for key in ("pra_true_mm", "true_crossing_mm"):
            t[key] = float(np.nanmean(ev[key])) if np.isfinite(ev[key]).any() else float("nan")
        if alternative is not None and len(pts):
            alt = pra(cal, pts.station_from_marker, pts.uv, pts.wire_point, pts.wire_direction, alternative)
            t["pra_alt_mm"] = float(np.mean(alt.pra_mm))
        own = references["own"].get(r["sequence"])
        if own is not None:
            e = calibration_error(cal, own, image_size)
            t.update(
                d_rx_deg=e.rotation_xyz_deg[0], d_ry_deg=e.rotation_xyz_deg[1], d_rz_deg=e.rotation_xyz_deg[2],
                d_tx_mm=e.translation_xyz_mm[0], d_ty_mm=e.translation_xyz_mm[1], d_tz_mm=e.translation_xyz_mm[2],
            )
        common = references.get("common")
        if common is not None:
            e = calibration_error(cal, common, image_size)
            t.update(ref_rotation_deg=e.rotation_deg, ref_translation_mm=e.translation_mm, ref_mapping_mm=e.mapping_rms_mm)
        if truth is not None:
            e = calibration_error(cal, truth, image_size)
            t.update(
                gt_rotation_deg=e.rotation_deg,
                gt_translation_mm=e.translation_mm,
                gt_scale_x_pct=e.scale_pct[0],
                gt_scale_y_pct=e.scale_pct[1],
                gt_mapping_mm=e.mapping_rms_mm,
            )
        trial_out.append(t)
        for k in range(len(pts)):
            point_out.append(
                {
                    "sequence": r["sequence"],
                    "kind": r["kind"],
                    "n_frames": r["n_frames"],
                    "trial": r["trial"],
                    "frame": int(pts.frame[k]),
                    "wire": pts.wire[k],
                    "depth_mm": float(pts.depth_mm[k]),
                    "band": labels[k] or "",
                    "pra_mm": float(ev["pra_mm"][k]),
                    "reprojection_px": float(ev["reprojection_px"][k]),
                    "pra_true_mm": float(ev["pra_true_mm"][k]),
                    "true_crossing_mm": float(ev["true_crossing_mm"][k]),
                }
            )
    return trial_out, point_out


POINT_COLUMNS = (
    "sequence",
    "kind",
    "n_frames",
    "trial",
    "frame",
    "wire",
    "depth_mm",
    "band",
    "pra_mm",
    "reprojection_px",
    "pra_true_mm",
    "true_crossing_mm",
)


def sound_speed_correction(ds, options: EvaluationOptions | None = None,
                           estimate_speed: float | None = None) -> SoundSpeedCorrection:
    """The correction from the medium a calibration is for to the dataset's validation medium.

    ``estimate_speed`` (m/s): the speed the calibrations are estimated for
    (:func:`planecal.imaging.model.dataset_estimate_speed`: the scanner's with the scan-geometry
    model); default the calibration medium's (the paper's 8-DOF model).

    ``calibration_speed_m_s``: the speed the calibration is for (default the dataset's
    ``speed_of_sound_m_s.calibration_medium``); the ratio is ``c_validation`` over it.

    ``options`` (:class:`~planecal.evaluation.options.EvaluationOptions`, default the schema's)
    give the method (``speed_of_sound_correction``) and the axes of ``scale``. For ``scanline``
    the scan geometry is read off the dataset's fan mask, or, without one, off the validation
    frames (pixels that are nonzero in any frame). A dataset without validation frames needs
    no correction (method ``none``).

    Raises
    ------
    DatasetError
        ``scanline`` without a fan mask or validation images to read the geometry from.
    """
    options = EvaluationOptions() if options is None else options
    method, axes = options.speed_of_sound_correction, options.speed_of_sound_axes
    if ds.validation is None or ds.speed_of_sound.validation_medium is None:
        return SoundSpeedCorrection(ratio=1.0, method="none")
    c_e = float(ds.speed_of_sound.calibration_medium if estimate_speed is None else estimate_speed)
    ratio = float(ds.speed_of_sound.validation_medium) / c_e
    geometry = None
    if method == "scanline":
        geometry = dataset_scan_geometry(
            ds, "the scanline speed-of-sound correction", "or set evaluation.speed_of_sound_correction: scale")
    return SoundSpeedCorrection(ratio=ratio, method=method, geometry=geometry, axes=axes)


def dataset_scan_geometry(ds, needed_for: str = "the depth of the validation points", remedy: str = ""):
    """The scan geometry (apex, face) of a dataset's images.

    Read off the dataset's fan mask, or, without one, off its validation frames (pixels
    that are nonzero in any frame).

    Raises
    ------
    DatasetError
        Neither a fan mask nor validation images showing the fan; the message says what the
        geometry was ``needed_for`` and the ``remedy``.
    """
    from planecal.dataset.frames import ultrasound_frames, ultrasound_mask
    from planecal.errors import DatasetError
    from planecal.scan_geometry import estimate_scan_geometry, fan_from_images

    mask = ultrasound_mask(ds)
    if mask is not None and mask.any():
        return estimate_scan_geometry(mask, ds.ultrasound.nominal_spacing_mm)
    geometry = None
    if ds.validation is not None:
        geometry = fan_from_images((img for _, img in ultrasound_frames(ds, "validation")), ds.ultrasound.nominal_spacing_mm)
    if geometry is None or (geometry.source or "").startswith("assumed"):
        raise DatasetError(
            f"{ds.file}: ultrasound.mask: {needed_for} needs the scan geometry, read off a fan mask "
            f"(or validation images showing the fan); give one{', ' + remedy if remedy else ''}"
        )
    return geometry


#: Columns the evaluation adds to a trial row (before the per-band ones: see :func:`evaluated_trial_columns`).
EVALUATION_COLUMNS = ("pra_mm", "reprojection_px")
REFERENCE_COLUMNS = ("pra_true_mm", "true_crossing_mm", "pra_alt_mm", "d_rx_deg", "d_ry_deg", "d_rz_deg", "d_tx_mm",
                     "d_ty_mm", "d_tz_mm", "ref_rotation_deg", "ref_translation_mm", "ref_mapping_mm")
TRUTH_COLUMNS = ("gt_rotation_deg", "gt_translation_mm", "gt_scale_x_pct", "gt_scale_y_pct", "gt_mapping_mm")


def evaluated_trial_columns(bands=DEFAULT_BANDS_MM, with_truth: bool = False) -> list[str]:
    """The columns of ``reports/<dataset>/trials.csv``: a trial row's, then the evaluation's
    (mean PRA and reprojection, the mean PRA per band, errors against the references) and,
    ``with_truth``, the errors against the ground-truth calibration."""
    cols = list(TRIAL_COLUMNS) + list(EVALUATION_COLUMNS) + band_columns(bands) + list(REFERENCE_COLUMNS)
    return cols + list(TRUTH_COLUMNS) if with_truth else cols


def evaluate_dataset(ds, tracking, wires: dict, calibration_all: dict, rows: list[dict], ground_truth: dict | None,
                     options: EvaluationOptions | None = None):
    """Every trial of a dataset evaluated on its wire phantom (the ``evaluate`` rule).

    Parameters
    ----------
    ds : planecal.dataset.Dataset
    tracking : planecal.tracking.TrackingResult
    wires : dict
        The wire detections (``results/<dataset>/wires.json``).
    calibration_all : dict
        The all-frame calibrations (``results/<dataset>/calibration_all.json``): the references.
    rows : list of dict
        Trial rows (:data:`planecal.study.trials.TRIAL_COLUMNS`).
    ground_truth : dict or None
        :func:`planecal.dataset.load_ground_truth` of a simulated dataset.
    options : EvaluationOptions, optional
        Bands and speed-of-sound correction (default the schema's). ``pra_alt_mm`` is the PRA
        with the other correction (``scale`` against ``scanline``), where it can be built.

    Returns
    -------
    trial_rows, point_rows : lists of dict
    trial_columns : list of str
        :func:`evaluated_trial_columns` of these bands (with the ground-truth columns when given).
    """
    from planecal.dataset.truth import truth_for_speed
    from planecal.errors import DatasetError
    from planecal.estimation.outcome import CalibrationOutcome
    from planecal.imaging.model import document_estimate_speed

    options = EvaluationOptions() if options is None else options
    # the trials are calibrated as the all-frame calibrations are: for the same speed of sound
    c_e = document_estimate_speed(calibration_all["sequences"][calibration_all["primary"]],
                                  ds.speed_of_sound.calibration_medium)
    truth = truth_for_speed(ground_truth, c_e) if ground_truth else None
    own = {k: CalibrationOutcome.from_dict(v).calibration for k, v in calibration_all["sequences"].items()}
    refs = {"own": own, "common": own[calibration_all["primary"]]}
    correction = sound_speed_correction(ds, options, c_e)
    if correction.geometry is not None:
        log.info("scan geometry from the fan mask: %s", correction.geometry.to_dict())
    pts = validation_points(ds, tracking, wires, ground_truth, geometry=correction.geometry)
    log.info("%d validation points from %d frames; depth from the probe face %.1f-%.1f mm", len(pts),
             len(set(pts.frame.tolist())), *((pts.depth_mm.min(), pts.depth_mm.max()) if len(pts) else (0, 0)))
    method = options.speed_of_sound_correction
    try:  # the other method, for comparison (pra_alt_mm), where it can be built
        alternative = sound_speed_correction(ds, options.replace(
            speed_of_sound_correction="scale" if method != "scale" else "scanline"), c_e)
    except DatasetError as exc:
        log.info("no alternative speed-of-sound correction: %s", exc)
        alternative = None
    bands = options.bands
    trial_rows, point_rows = evaluate_trials(rows, pts, correction, refs, truth, bands=bands,
                                             image_size=tuple(ds.ultrasound.image_size), alternative=alternative)
    return trial_rows, point_rows, evaluated_trial_columns(bands, truth is not None)
