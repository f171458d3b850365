"""Every ultrasound frame in the Rerun recording: its image, its line candidates, what the
calibration made of them (inlier, outlier, the predicted line, the residual) and why a frame
was dropped.

The segmentation stage (:func:`log_segmentation`) needs no calibration, so that a dataset whose
calibration is refused still has its frames to look at; the calibration stage
(:func:`log_frame_fits`) draws over the same entities. Entities (timeline ``frame``)::

    ultrasound/<sequence>/image                  B-mode image (JPEG)
    ultrasound/<sequence>/candidates/detected    every candidate line the segmentation found
    ultrasound/<sequence>/candidates/points      their echo points
    ultrasound/<sequence>/candidates/inlier      the candidate the calibration used (green)
    ultrasound/<sequence>/candidates/outlier     the others (red)
    ultrasound/<sequence>/reprojected_plane      the plane line(s) the calibration predicts (yellow)
    ultrasound/<sequence>/dropped                text log: frame dropped, and why (no candidate,
                                                 no candidate near the predicted line, tracking)
    residuals/<sequence>/rms_px                  RMS distance (px) of the inlier's echo points to
                                                 the predicted line, per frame
    ultrasound/validation/...                    validation frames, wire blobs and matches
"""

from __future__ import annotations

import numpy as np

from planecal.pipeline.rerun_draw import (
    DETECTED,
    INLIER,
    OUTLIER,
    REPROJECTED,
    calibration_entries,
    entry_imaging,
    jpeg,
    predicted_lines,
    to_recorded,
)

__all__ = ["frame_residuals_px", "log_frame_fits", "log_segmentation"]


def log_segmentation(rec, ds, segments: dict, wires: dict | None = None) -> None:
    """Every frame of every sequence: its image (JPEG) and the candidates found in it; a frame
    without any is logged as dropped ("no candidate line found"). Validation frames: blobs
    and matched wires (``wires.json``), when the dataset has them.

    Parameters
    ----------
    segments : dict
        ``segments.json`` (``{"sequences": {sequence: {str(frame id): [candidates]}}}``).
    wires : dict, optional
        ``wires.json``.
    """
    import rerun as rr

    from planecal.dataset.frames import ultrasound_frames

    for name, frames in segments["sequences"].items():
        for fid, img in ultrasound_frames(ds, name):
            rec.set_time("frame", sequence=int(fid))
            rec.log(f"ultrasound/{name}/image", jpeg(img))
            cands = frames.get(str(fid), [])
            rec.log(f"ultrasound/{name}/candidates/detected",
                    rr.LineStrips2D([np.asarray(c["segment"]) for c in cands], colors=[DETECTED], radii=0.8))
            pts = [np.asarray(c["points"]).reshape(-1, 2) for c in cands]
            rec.log(f"ultrasound/{name}/candidates/points",
                    rr.Points2D(np.concatenate(pts) if pts else np.zeros((0, 2)), radii=0.6, colors=[(200, 200, 255)]))
            if not cands:
                rec.log(f"ultrasound/{name}/dropped", rr.TextLog(f"frame {fid}: no candidate line found", level="WARN"))
    if wires and wires.get("frames") and ds.validation is not None:
        images = dict(ultrasound_frames(ds, "validation"))
        for fid_s, fr in wires["frames"].items():
            fid = int(fid_s)
            rec.set_time("frame", sequence=fid)
            if fid in images:
                rec.log("ultrasound/validation/image", jpeg(images[fid]))
            b = np.asarray(fr["blobs"]).reshape(-1, 4)
            rec.log("ultrasound/validation/blobs", rr.Points2D(b[:, :2], radii=b[:, 3], colors=[(255, 120, 0)]))
            m = fr["matches"]
            rec.log("ultrasound/validation/matched", rr.Points2D([x["uv"] for x in m], labels=[x["wire"] for x in m],
                                                                 radii=2.5, colors=[INLIER]))


def frame_residuals_px(points, segments) -> float:
    """RMS distance (px) of echo points (k, 2) to the nearest of predicted segments (each (2, 2));
    NaN without either."""
    pts = np.asarray(points, float).reshape(-1, 2)
    if not len(pts) or not segments:
        return float("nan")
    best = np.full(len(pts), np.inf)
    for s in segments:
        a, b = np.asarray(s, float)
        d = b - a
        n = np.array([-d[1], d[0]]) / (np.hypot(*d) or 1.0)
        best = np.minimum(best, np.abs((pts - a) @ n))
    return float(np.sqrt(np.mean(best**2)))


def log_frame_fits(rec, ds, segments: dict, tracking, calibration: dict, dropped: dict | None = None) -> None:
    """What the calibration made of every frame: inlier and outlier candidates, the predicted
    plane line, the inlier's residual (``residuals/<sequence>/rms_px``), and every dropped
    frame with its reason.

    Parameters
    ----------
    segments : dict
        ``segments.json``.
    tracking : TrackingResult
    calibration : dict
        ``calibration_all.json`` (known plane) or the calibration document (plane unknown).
    dropped : dict of str to list of (frame id, reason), optional
        Per sequence, the frames the calibration's inputs left out (the measurements'
        ``dropped``); a document's ``dropped_frames`` are used for its sequence.
    """
    import rerun as rr

    from planecal.calibration import Calibration

    _, entries = calibration_entries(calibration)
    size = tuple(ds.ultrasound.image_size)
    for name, entry in entries.items():
        track = tracking.sequences.get(name)
        if track is None:
            continue
        cal = Calibration.from_dict(entry)
        frames = segments["sequences"].get(name, {})
        inl = {(int(f), int(c)) for f, c, *_ in entry.get("inliers", [])}
        used = {int(f) for f in entry.get("frames_used", [])}
        # the calibration predicts lines in its estimate's display (the scanner's own speed with the
        # scan-geometry model): drawn where the recorded images show them; residuals where it fitted
        imaging = entry_imaging(entry)
        lines = predicted_lines(entry, cal, track, size)
        reasons = {int(f): str(r) for f, r in (dropped or {}).get(name, [])}
        reasons.update({int(f): str(r) for f, r in entry.get("dropped_frames", [])})
        rec.log(f"residuals/{name}/rms_px", rr.SeriesPoints(names=f"{name}: inlier's RMS distance to the predicted line (px)",
                                                             markers="circle", marker_sizes=3.0), static=True)
        for fid in sorted(set(int(k) for k in frames) | set(lines) | set(reasons)):
            rec.set_time("frame", sequence=fid)
            cands = frames.get(str(fid), [])
            good = [k for k in range(len(cands)) if (fid, k) in inl]
            rec.log(f"ultrasound/{name}/candidates/inlier",
                    rr.LineStrips2D([np.asarray(cands[k]["segment"]) for k in good], colors=[INLIER], radii=1.5))
            rec.log(f"ultrasound/{name}/candidates/outlier",
                    rr.LineStrips2D([np.asarray(c["segment"]) for k, c in enumerate(cands) if k not in good],
                                    colors=[OUTLIER], radii=1.5))
            rec.log(f"ultrasound/{name}/reprojected_plane", rr.LineStrips2D(to_recorded(imaging, lines.get(fid, [])),
                                                                           colors=[REPROJECTED], radii=0.8))
            if good:
                c = cands[good[0]]
                pts = np.asarray(c["points"] if len(c.get("points", [])) >= 2 else c["segment"], float).reshape(-1, 2)
                if imaging is not None:
                    pts = imaging.to_estimate_display(pts)
                r = frame_residuals_px(pts, lines.get(fid, []))
                if np.isfinite(r):
                    rec.log(f"residuals/{name}/rms_px", rr.Scalars(r))
            why = reasons.get(fid)
            if why is None and fid in used and cands and not good:
                why = f"no candidate within {entry.get('threshold_px', float('nan')):g} px of the predicted line (an outlier frame)"
            if why is not None:
                rec.log(f"ultrasound/{name}/dropped", rr.TextLog(f"frame {fid} dropped: {why}", level="WARN"))
