"""The calibration in the Rerun scene: the images placed in 3D, the estimated plane, the weak
direction of the uncertainty, and the verdict's reasons beside what they concern.

Entities of the calibration stage (the world frame is the camera's or the tracker's reference)::

    world/<sequence>/marker/scan_plane_outline     the image's outline placed by the calibration
    world/<sequence>/marker/ultrasound             B-mode images placed in 3D (``rerun.max_frames``)
    world/<sequence>/marker/weak_direction/plus_1_sigma, minus_1_sigma
                                                   the outline moved by +-1 sigma along the least
                                                   determined direction (:func:`weak_direction`)
    world/<sequence>/marker/weak_direction/what    that direction in words, its sigma in mm
    world/<sequence>/estimated_plane               plane unknown: the plane estimated with the
                                                   calibration; .../plus_1_sigma, minus_1_sigma:
                                                   the plane moved with the calibration's +-1 sigma
    calibration/<sequence>                         the calibration; .../diagnostics (the report's
                                                   section), .../verdict (the verdict and every reason)
    <entity>/reasons                               the verdict's reasons that concern <entity>
                                                   (:func:`reason_entity`)

The weak direction is the misfit-aware covariance's worst direction in the mapped-point metric
(:mod:`planecal.trust.metric`, as ``diagnostics.observability.misfit_directions`` and, for an
unknown plane, ``uncertainty.worst_direction_std_mm`` measure it); without a jackknife, the
formal covariance's.
"""

from __future__ import annotations

import numpy as np

from planecal.pipeline.rerun_draw import (
    MINUS_SIGMA,
    PLUS_SIGMA,
    calibration_entries,
    calibration_for_speed,
    entry_imaging,
    evenly_spaced,
    plane_quad,
)

__all__ = ["REASON_ENTITIES", "log_scene", "log_verdict", "reason_entity", "weak_direction"]

#: The entity a reason concerns, by the start of its text (docs/trust.md, "Every warning and its
#: trigger"); ``{s}`` is the sequence. Anything else goes to ``calibration/{s}``.
REASON_ENTITIES = (
    (("only ", "RANSAC stopped", "two consistent surfaces"), "ultrasound/{s}/candidates"),
    (("poorly determined", "weakly determined", "not determined"), "world/{s}/marker/weak_direction"),
    (("scales ", "declared speed of sound"), "world/{s}/marker/scan_plane_outline"),
    (("the residuals are",), "residuals/{s}"),
    (("declared geometry contradicted",), "world/phantoms"),
)


def reason_entity(reason: str, sequence: str) -> str:
    """The entity path a verdict reason (or warning) concerns (:data:`REASON_ENTITIES`)."""
    text = reason.strip()
    if "during their sweep" in text:
        return f"world/{sequence}/path"
    if text.startswith("only ") and "inlier line measurements" in text:
        return f"world/{sequence}/marker/weak_direction"  # too few lines for the 8 parameters
    for starts, path in REASON_ENTITIES:
        if text.startswith(starts):
            return path.format(s=sequence)
    return f"calibration/{sequence}"


def _covariance(entry: dict, cal):
    """(8, 8) covariance over (delta, t, ax, ay), its (3, 8) cross-covariance with the plane's
    (tilt_1, tilt_2, d) in rotvec coordinates (None without a plane), and its source in words."""
    from planecal.trust.metric import to_local

    u = entry.get("uncertainty") or {}
    if u.get("cov_local") is not None:
        return np.asarray(u["cov_local"], float), None, None, "misfit-aware (jackknife)"
    if u.get("covariance") is not None:
        C = np.asarray(u["covariance"], float)
        cross = C[8:11, :8] if C.shape[0] >= 11 else None
        return to_local(cal, C[:8, :8]), cross, C[:8, :8], "misfit-aware (jackknife)"
    return to_local(cal, np.asarray(entry["covariance"], float)), None, None, "noise-only (formal)"


def weak_direction(entry: dict, cal, image_size) -> dict | None:
    """The least determined direction of a calibration and the calibration moved by +-1 sigma along it.

    Parameters
    ----------
    entry : dict
        The sequence's calibration dict (``uncertainty.cov_local``, an unknown plane's 11 x 11
        ``uncertainty.covariance``, else the formal ``covariance``).
    cal : Calibration
    image_size : (w, h)

    Returns
    -------
    dict or None
        ``std_mm`` (1 sigma: RMS mapped-point displacement over a 9 x 9 grid of the image),
        ``step`` (8,) the +1 sigma increment over (delta, t, ax, ay), ``plus``/``minus`` the
        calibrations moved, ``text`` (the direction in words), ``source`` (which covariance),
        ``plane_step`` (3,) the plane's (tilt_1, tilt_2, d) moved with it (its regression on
        the calibration; None without a plane). None when the covariance is not finite.
    """
    from planecal.calibration import Calibration
    from planecal.geometry import left_jacobian_inverse, matrix_to_rotvec, rotvec_to_matrix
    from planecal.trust.directions import describe_direction
    from planecal.trust.metric import image_grid, mapping_metric

    C, cross, C_rotvec, source = _covariance(entry, cal)
    if not np.all(np.isfinite(C)):
        return None
    grid = image_grid(image_size)
    L = np.linalg.cholesky(mapping_metric(cal, grid))
    lam, W = np.linalg.eigh(L.T @ C @ L)
    std = float(np.sqrt(max(lam[-1], 0.0)))
    p = np.linalg.solve(L.T, W[:, -1])  # 1 mm RMS of mapped points
    step = std * p

    def moved(s):
        return Calibration(rotvec_to_matrix(s[:3]) @ cal.rotation, cal.translation + s[3:6], cal.scale + s[6:8])

    plane_step = None
    if cross is not None:
        rv = np.concatenate([left_jacobian_inverse(matrix_to_rotvec(cal.rotation)) @ step[:3], step[3:]])
        plane_step = cross @ np.linalg.lstsq(C_rotvec, rv, rcond=None)[0]
    try:
        plus, minus = moved(step), moved(-step)
    except ValueError:  # a step through a zero scale: no calibration to draw
        return None
    return {"std_mm": std, "step": step, "plus": plus, "minus": minus, "source": source,
            "text": describe_direction(cal, p, grid)["text"], "plane_step": plane_step}


def _outline(cal, w, h):
    corners = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1], [0, 0]], float)
    return cal.image_to_marker(corners)


def _moved_plane(plane: dict, step) -> np.ndarray:
    from planecal.unknown_plane.model import tangent_basis

    n = np.asarray(plane["normal"], float)
    n2 = n + tangent_basis(n) @ step[:2]
    return np.concatenate([n2 / np.linalg.norm(n2), [plane["d_mm"] + step[2]]])


def log_scene(rec, ds, tracking, calibration: dict, max_frames: int | None) -> None:
    """The calibration stage's 3D scene: each sequence's images placed by its calibration
    (``max_frames`` of them, evenly spaced, at half resolution), the image outline, the weak
    direction at +-1 sigma, and for an unknown plane the estimated plane (with its +-1 sigma).

    Parameters
    ----------
    calibration : dict
        ``calibration_all.json`` (known plane) or the calibration document (plane unknown).
    """
    import cv2
    import rerun as rr

    from planecal.calibration import Calibration
    from planecal.dataset.frames import ultrasound_frames

    primary, entries = calibration_entries(calibration)
    w, h = ds.ultrasound.image_size
    seqs = [(n, st) for n, st in tracking.sequences.items() if n in entries]
    if tracking.validation is not None:
        seqs.append(("validation", tracking.validation))
    for name, st in seqs:
        entry = entries.get(name, entries[primary])
        cal = Calibration.from_dict(entry)
        # each image placed by the calibration for the medium it was taken in
        speed = ds.speed_of_sound.validation_medium if name == "validation" else ds.speed_of_sound.calibration_medium
        placed = calibration_for_speed(entry, speed) if speed else cal
        verts = placed.image_to_marker(np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], float))
        rec.log(f"world/{name}/marker/scan_plane_outline", rr.LineStrips3D([_outline(placed, w, h)], colors=[(255, 255, 0)]),
                static=True)
        keep = set(evenly_spaced(st.ids, max_frames))
        for fid, img in ultrasound_frames(ds, name):
            if fid not in keep:
                continue
            rec.set_time("frame", sequence=int(fid))
            small = cv2.resize(img, (w // 2, h // 2), interpolation=cv2.INTER_AREA)
            rec.log(f"world/{name}/marker/ultrasound",
                    rr.Mesh3D(vertex_positions=verts, triangle_indices=[[0, 1, 2], [0, 2, 3]],
                              vertex_texcoords=[[0, 0], [1, 0], [1, 1], [0, 1]],
                              albedo_texture=np.repeat(small[..., None], 3, axis=2)))
        if name == "validation":
            continue
        weak = weak_direction(entry, cal, (w, h))
        im = entry_imaging(entry)
        if weak is not None and im is not None and speed:  # the same move of the images as placed
            weak = {**weak, "plus": im.for_medium(weak["plus"], speed).calibration,
                    "minus": im.for_medium(weak["minus"], speed).calibration}
        if weak is not None:
            base = f"world/{name}/marker/weak_direction"
            rec.log(f"{base}/plus_1_sigma", rr.LineStrips3D([_outline(weak["plus"], w, h)], colors=[PLUS_SIGMA],
                                                            labels=["+1 sigma"]), static=True)
            rec.log(f"{base}/minus_1_sigma", rr.LineStrips3D([_outline(weak["minus"], w, h)], colors=[MINUS_SIGMA],
                                                             labels=["-1 sigma"]), static=True)
            rec.log(f"{base}/what", rr.TextDocument(
                f"Least determined direction ({weak['source']}): {weak['text']}; 1 sigma = {weak['std_mm']:.3g} mm of "
                "mapped points (RMS over the image). The outlines are the image placed by the calibration moved by +1 "
                "sigma (orange) and -1 sigma (purple) along it."), static=True)
        plane = entry.get("plane") if isinstance(entry.get("plane"), dict) else None
        if plane is not None:
            _log_estimated_plane(rec, name, st, cal, plane, weak, (w, h))


def _log_estimated_plane(rec, name, st, cal, plane: dict, weak, size) -> None:
    import rerun as rr

    w, h = size
    ref = np.array(plane["normal"] + [plane["d_mm"]], float)
    centre = cal.image_to_marker(np.array([(w - 1) / 2, (h - 1) / 2]))
    centres = [T[:3, :3] @ centre + T[:3, 3] for T in (np.asarray(f.camera_from_marker, float) for f in st.frames)]
    c = np.mean(centres, axis=0) if centres else np.zeros(3)
    v, tri = plane_quad(ref, c, half=60.0)
    rec.log(f"world/{name}/estimated_plane", rr.Mesh3D(vertex_positions=v, triangle_indices=tri,
                                                         vertex_colors=[(90, 140, 220, 110)] * 4), static=True)
    if weak is not None and weak["plane_step"] is not None:
        for sign, tag, colour in ((1, "plus_1_sigma", PLUS_SIGMA), (-1, "minus_1_sigma", MINUS_SIGMA)):
            vs, _ = plane_quad(_moved_plane(plane, sign * weak["plane_step"]), c, half=60.0)
            rec.log(f"world/{name}/estimated_plane/{tag}", rr.LineStrips3D([np.vstack([vs, vs[:1]])], colors=[colour]),
                    static=True)


def log_verdict(rec, ds, calibration: dict) -> None:
    """Each sequence's calibration, its diagnostics (the report's section), its verdict with every
    reason, and each warning again beside the entity it concerns (``<entity>/reasons``)."""
    import rerun as rr

    from planecal.calibration import Calibration
    from planecal.trust.report import diagnostics_markdown, verdict_line

    _, entries = calibration_entries(calibration)
    for name, entry in entries.items():
        cal = Calibration.from_dict(entry)
        dg = entry.get("diagnostics") or {}
        rec.log(f"calibration/{name}", rr.TextDocument(
            f"{name}: {cal}\nrms {entry['rms_px']:.3f} px, {len(entry['inlier_frames'])}/{len(entry['frames_used'])} "
            "frames inliers"), static=True)
        if dg:
            rec.log(f"calibration/{name}/diagnostics", rr.TextDocument(diagnostics_markdown({name: entry}, ds.name),
                                                                        media_type=rr.MediaType.MARKDOWN), static=True)
        warnings = list(entry.get("warnings") or dg.get("warnings") or [])
        lines = [verdict_line(name, dg), ""] + [f"- {w} (see `{reason_entity(w, name)}`)" for w in warnings]
        rec.log(f"calibration/{name}/verdict", rr.TextDocument("\n".join(lines), media_type=rr.MediaType.MARKDOWN),
                static=True)
        by_entity: dict[str, list[str]] = {}
        for w in warnings:
            by_entity.setdefault(reason_entity(w, name), []).append(w)
        for path, ws in by_entity.items():
            rec.log(f"{path}/reasons", rr.TextDocument("\n\n".join(ws)), static=True)
