"""What the Rerun stages share: colours, compressed images, plane patches, frame subsets, and the
calibrations of a stage's input (a known-plane ``calibration_all.json`` or one calibration
document) with the plane line predicted in each frame.

Images are logged JPEG-encoded (``rr.EncodedImage``): a 640 x 480 B-mode frame is 20-40 kB
instead of 300 kB of raw pixels, so a recording of every frame opens quickly.
"""

from __future__ import annotations

import numpy as np

__all__ = ["DETECTED", "INLIER", "MINUS_SIGMA", "OUTLIER", "PLUS_SIGMA", "REPROJECTED", "calibration_entries",
           "evenly_spaced", "jpeg", "plane_quad", "predicted_lines"]

INLIER = (40, 200, 80)
OUTLIER = (230, 60, 50)
REPROJECTED = (255, 200, 0)
DETECTED = (170, 170, 255)
PLUS_SIGMA = (255, 140, 0)
MINUS_SIGMA = (190, 90, 255)
JPEG_QUALITY = 85


def jpeg(image: np.ndarray, scale: float = 1.0):
    """``rr.EncodedImage`` of a grey (H, W) uint8 image, JPEG at :data:`JPEG_QUALITY`, resized by
    ``scale`` (<= 1; pixel coordinates logged over it must be scaled alike)."""
    import cv2
    import rerun as rr

    img = np.asarray(image)
    if scale != 1.0:
        h, w = img.shape[:2]
        img = cv2.resize(img, (max(1, round(w * scale)), max(1, round(h * scale))), interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    if not ok:
        raise ValueError("could not JPEG-encode an image")
    return rr.EncodedImage(contents=buf.tobytes(), media_type="image/jpeg")


def plane_quad(plane, centre, half: float = 120.0):
    """Vertices (4, 3) and triangles (2, 3) of a square patch (side ``2 half`` mm) of the plane
    ``n.X + d = 0`` (4,) around the projection of ``centre`` (3,) on it."""
    n = np.asarray(plane[:3], float) / np.linalg.norm(plane[:3])
    centre = np.asarray(centre, float)
    c = centre - (n @ centre + plane[3] / np.linalg.norm(plane[:3])) * n
    a = np.cross(n, [1.0, 0, 0] if abs(n[0]) < 0.9 else [0, 1.0, 0])
    a /= np.linalg.norm(a)
    b = np.cross(n, a)
    v = np.array([c + half * (sa * a + sb * b) for sa, sb in [(-1, -1), (1, -1), (1, 1), (-1, 1)]])
    return v, np.array([[0, 1, 2], [0, 2, 3]])


def evenly_spaced(ids, max_frames: int | None):
    """At most ``max_frames`` of ``ids``, evenly spaced over them (all when None or enough)."""
    ids = list(ids)
    if max_frames is None or len(ids) <= max_frames:
        return ids
    if max_frames <= 0:
        return []
    return [ids[k] for k in np.unique(np.round(np.linspace(0, len(ids) - 1, max_frames)).astype(int))]


def calibration_entries(calibration: dict) -> tuple[str, dict]:
    """The primary sequence and ``{sequence: calibration dict}`` of a stage's calibration input:
    a known-plane ``calibration_all.json`` (``primary``, ``sequences``) or one calibration
    document (``reports/<dataset>/calibration.json``: its ``sequence``)."""
    if "sequences" in calibration:
        return calibration["primary"], dict(calibration["sequences"])
    return calibration["sequence"], {calibration["sequence"]: calibration}


def predicted_lines(entry: dict, cal, track, image_size) -> dict:
    """``{frame id: (2, 2) segment}`` of the plane line(s) a calibration predicts in each tracked frame.

    Parameters
    ----------
    entry : dict
        The sequence's calibration dict: with a ``plane`` (an unknown-plane calibration) the
        estimated plane in the tracker's frame, else each frame's declared plane(s) in its
        marker frame (``planes_marker`` of the tracking).
    cal : Calibration
    track : planecal.tracking.result.SequenceTrack
    image_size : (w, h)

    Returns
    -------
    dict of int to list of ndarray (2, 2)
        The predicted segments clipped to the image, per frame (empty where none crosses it).
    """
    from planecal.geometry import clip_line_to_image

    size = tuple(int(x) for x in image_size)
    out = {}
    plane = entry.get("plane") if isinstance(entry.get("plane"), dict) else None
    if plane is not None:
        from planecal.unknown_plane.model import marker_planes

        ref = np.array(plane["normal"] + [plane["d_mm"]], float)
        poses = np.stack([np.asarray(f.camera_from_marker, float) for f in track.frames]) if track.frames else np.zeros((0, 4, 4))
        per_frame = {f.id: marker_planes(ref, poses[k:k + 1]) for k, f in enumerate(track.frames)}
    else:
        per_frame = {f.id: np.asarray(f.planes_marker, float).reshape(-1, 4) for f in track.frames if f.planes_marker is not None}
    for fid, planes in per_frame.items():
        lines = cal.plane_to_image_line(planes)
        out[int(fid)] = [s for s in (clip_line_to_image(l, size) for l in lines if np.all(np.isfinite(l))) if s is not None]
    return out


def entry_imaging(entry: dict):
    """The :class:`~planecal.imaging.model.ImagingModel` a calibration dict records, or None."""
    im = entry.get("imaging_model")
    if not im:
        return None
    from planecal.imaging.model import ImagingModel

    return ImagingModel.from_dict(im)


def to_recorded(imaging, segments, samples: int = 24) -> list:
    """Segments (each (2, 2)) in the estimate's display -> polylines (samples, 2) where the
    recorded images (the calibration medium) show them: a straight line at the scanner's own
    speed is curved in water (a curvilinear probe's range remap is not affine)."""
    if imaging is None or imaging.measurement_ratio == 1.0:
        return [np.asarray(s, float) for s in segments]
    t = np.linspace(0.0, 1.0, samples)[:, None]
    return [imaging.geometry.remap(np.asarray(s, float)[0] + t * (np.asarray(s, float)[1] - np.asarray(s, float)[0]),
                                   1.0 / imaging.measurement_ratio) for s in segments]


def calibration_for_speed(entry: dict, speed: float):
    """The calibration (:class:`~planecal.Calibration`) of a calibration dict for images taken at
    ``speed`` m/s (its estimate when it records no imaging model)."""
    from planecal.calibration import Calibration

    cal = Calibration.from_dict(entry)
    im = entry_imaging(entry)
    return cal if im is None else im.for_medium(cal, float(speed)).calibration
