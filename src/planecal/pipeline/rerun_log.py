"""Intermediate results as Rerun recordings, for visual debugging in the Rerun viewer.

Each pipeline stage writes its own ``.rrd`` (one ``RecordingStream`` per job) with the same
application and recording id, so ``rerun rrd merge`` joins them into one recording:
``reports/<dataset>/debug.rrd``; open it with ``rerun reports/<dataset>/debug.rrd``.

Entity layout (the station/camera frame is ``world``; OpenCV camera axes, x right, y down)::

    world/camera                       Pinhole of the stationary camera
    world/phantoms/<name>              phantom pose, its plane(s) as quads, its wires
    world/<sequence>/marker            probe marker pose per frame (timeline "frame")
    world/<sequence>/marker/ultrasound the frame's B-mode image placed by the calibration
    camera/<sequence>                  camera image, detected board corners (cyan) and the
                                       corners re-projected by the pose (magenta), board axes
    ultrasound/<sequence>              B-mode image, candidates (inlier / outlier of the
                                       final RANSAC), the re-projected plane line(s)
    ultrasound/validation              validation frames, blobs, matched wires
    world/validation                   reconstructed wire points vs wire crossings
    study/<sequence>/...               trial errors as scalars over N (timeline "n_frames")

Usage analytics. The ``rerun`` command (``rerun rrd merge``) writes usage analytics under the
user's home (``~/.config/rerun/analytics.json``, ``~/.local/share/rerun/analytics/``) and
sends them to Rerun; the SDK's ``RecordingStream.save`` writes none (both checked with
rerun-sdk 0.41 and an empty ``HOME``). :func:`merge_recordings` runs the command with
``CI=1``, which rerun's analytics treat as "disabled on CI": nothing is written or sent.
``analytics=True`` (the pipeline's ``rerun.analytics: true``) leaves the user's choice.
"""

from __future__ import annotations

import os
import subprocess
import uuid

import numpy as np

from planecal.options import Options, section

APP_ID = "planecal"
INLIER = (40, 200, 80)
OUTLIER = (230, 60, 50)
REPROJECTED = (255, 200, 0)


@section("rerun")
class RerunOptions(Options):
    """The Rerun debug recording (config section ``rerun``; descriptions in the schema).

    Attributes
    ----------
    max_frames : int
        Frames per sequence logged with their images.
    analytics : bool
        Let the ``rerun`` command write and send Rerun's usage analytics.
    """

    max_frames: int
    analytics: bool


STAGES = ("tracking", "segmentation", "calibration", "evaluation")
"""The stages of the debug recording, one ``.rrd`` each, in order."""


def recording(dataset: str, path):
    """A RecordingStream saving to ``path``; the recording id is derived from the dataset
    name so that the stages' files merge into one recording."""
    import rerun as rr

    rid = uuid.uuid5(uuid.NAMESPACE_URL, f"planecal/{dataset}")
    rec = rr.RecordingStream(APP_ID, recording_id=str(rid))
    rec.save(str(path))
    return rec


def rerun_command_env(analytics: bool = RerunOptions.analytics) -> dict:
    """The environment for a ``rerun`` command: the current one, with analytics off unless
    ``analytics`` (rerun 0.41 turns them off when ``CI`` is set, unless
    ``FORCE_RERUN_ANALYTICS`` is)."""
    env = dict(os.environ)
    if not analytics:
        env["CI"] = "1"
        env.pop("FORCE_RERUN_ANALYTICS", None)
    return env


def rerun_executable() -> str:
    """The ``rerun`` command of the running interpreter's environment (installed by rerun-sdk
    next to ``sys.executable``), so that a venv's Python finds it without the venv on ``PATH``
    (``/path/venv/bin/python -m pytest``, Snakemake started by its full path); else ``PATH``'s."""
    import shutil
    import sys
    from pathlib import Path

    own = Path(sys.executable).parent / "rerun"
    return str(own) if own.exists() else (shutil.which("rerun") or "rerun")


def merge_recordings(inputs, output, *, analytics: bool = RerunOptions.analytics) -> str:
    """Merge ``.rrd`` files into one with ``rerun rrd merge`` (atomically), analytics off by
    default (see the module docstring). Returns the command's output; raises
    ``subprocess.CalledProcessError`` (with that output) if it fails."""
    from planecal.io.atomic import atomic_path

    with atomic_path(output) as tmp:
        r = subprocess.run([rerun_executable(), "rrd", "merge", *map(str, inputs), "-o", str(tmp)], check=True, text=True,
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=rerun_command_env(analytics))
    return r.stdout


def blueprint(sequences: list[str]):
    """The default layout: 3D scene, camera and ultrasound views, study plots."""
    import rerun.blueprint as rrb

    us = [rrb.Spatial2DView(origin=f"ultrasound/{s}", name=f"ultrasound {s}") for s in sequences]
    cam = [rrb.Spatial2DView(origin=f"camera/{s}", name=f"camera {s}") for s in sequences]
    return rrb.Blueprint(
        rrb.Tabs(
            rrb.Horizontal(
                rrb.Spatial3DView(origin="world", name="3D scene"),
                rrb.Vertical(*(us[:1] + cam[:1])),
                column_shares=[3, 2],
                name="calibration",
            ),
            rrb.Grid(*us, rrb.Spatial2DView(origin="ultrasound/validation", name="validation"), name="ultrasound"),
            rrb.Grid(*cam, name="camera"),
            rrb.Grid(rrb.TimeSeriesView(origin="study", name="trial errors over N"), name="study"),
        ),
        collapse_panels=True,
    )


def _encoded(path, jpeg: bool = False):
    import rerun as rr

    if not jpeg:
        return rr.EncodedImage(contents=open(path, "rb").read(), media_type="image/png")
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 85])
    return rr.EncodedImage(contents=buf.tobytes(), media_type="image/jpeg")


def _plane_quad(plane, centre, half=120.0):
    """Vertices (4, 3) and triangles of a square patch of a plane around ``centre``."""
    n = plane[:3] / np.linalg.norm(plane[:3])
    c = centre - (n @ centre + plane[3]) * n
    a = np.cross(n, [1.0, 0, 0] if abs(n[0]) < 0.9 else [0, 1.0, 0])
    a /= np.linalg.norm(a)
    b = np.cross(n, a)
    v = np.array([c + half * (sa * a + sb * b) for sa, sb in [(-1, -1), (1, -1), (1, 1), (-1, 1)]])
    return v, np.array([[0, 1, 2], [0, 2, 3]])


def _frames_subset(ids, max_frames):
    ids = list(ids)
    return ids if max_frames is None or len(ids) <= max_frames else ids[:max_frames]


# --------------------------------------------------------------------------- stages
def log_tracking(rec, ds, tracking, max_frames: int | None = RerunOptions.max_frames) -> None:
    """Camera frames with the board corners and axes; the 3D scene of poses and phantoms."""
    import cv2
    import rerun as rr

    rec.log("world", rr.ViewCoordinates.RDF, static=True)
    intr = tracking.intrinsics
    if intr is not None:
        w, h = ds.camera.image_size
        rec.log("world/camera", rr.Pinhole(image_from_camera=intr.matrix, resolution=[w, h], image_plane_distance=100.0), static=True)
    for name, ph in tracking.phantoms.items():
        T = ph.camera_from_phantom
        rec.log(f"world/phantoms/{name}", rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]), static=True)
        spec = ds.phantoms[name]
        if spec.planes is not None:
            for k, pl in enumerate(spec.planes):
                v, tri = _plane_quad(pl, np.zeros(3))
                rec.log(f"world/phantoms/{name}/plane_{k}", rr.Mesh3D(vertex_positions=v, triangle_indices=tri,
                                                                       vertex_colors=[(90, 140, 220, 90)] * 4), static=True)
        if spec.wires is not None:
            strips = [np.array([w.point - 60 * w.direction, w.point + 60 * w.direction]) for w in spec.wires]
            rec.log(f"world/phantoms/{name}/wires", rr.LineStrips3D(strips, colors=[(230, 230, 230)], labels=[w.id for w in spec.wires]), static=True)
    seqs = dict(tracking.sequences)
    if tracking.validation is not None:
        seqs["validation"] = tracking.validation
    frames_spec = {n: {f.id: f for f in s.frames} for n, s in ds.sequences.items()}
    if ds.validation is not None:
        frames_spec["validation"] = {f.id: f for f in ds.validation.frames}
    for name, st in seqs.items():
        board = ds.markers.get("probe") if ds.markers else None
        for fid in _frames_subset(st.ids, max_frames):
            ft = st.frame(fid)
            rec.set_time("frame", sequence=int(fid))
            T = ft.camera_from_marker
            rec.log(f"world/{name}/marker", rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))
            rec.log(f"world/{name}/marker/axes", rr.Arrows3D(origins=np.zeros((3, 3)), vectors=np.eye(3) * 30,
                                                              colors=[(255, 0, 0), (0, 255, 0), (0, 0, 255)]))
            spec = frames_spec.get(name, {}).get(fid)
            if spec is None or spec.camera is None or intr is None:
                continue
            rec.log(f"camera/{name}/image", _encoded(spec.camera, jpeg=True))
            if ft.corners is not None:
                rec.log(f"camera/{name}/corners", rr.Points2D(np.asarray(ft.corners).reshape(-1, 2), radii=2.0, colors=[(0, 255, 255)]))
            if board is not None:
                obj = board.object_points()
                rvec, _ = cv2.Rodrigues(T[:3, :3])
                uv, _ = cv2.projectPoints(obj, rvec, T[:3, 3], intr.matrix, intr.distortion)
                rec.log(f"camera/{name}/corners_reprojected", rr.Points2D(uv.reshape(-1, 2), radii=1.0, colors=[(255, 0, 255)]))
                s = board.square_mm * 3
                axes = np.array([[0, 0, 0], [s, 0, 0], [0, s, 0], [0, 0, s]], float)
                ua, _ = cv2.projectPoints(axes, rvec, T[:3, 3], intr.matrix, intr.distortion)
                ua = ua.reshape(-1, 2)
                rec.log(f"camera/{name}/axes", rr.Arrows2D(origins=[ua[0]] * 3, vectors=ua[1:] - ua[0],
                                                            colors=[(255, 0, 0), (0, 255, 0), (0, 0, 255)], radii=2.0))
            if ft.rms_px is not None:
                rec.log(f"camera/{name}/rms_px", rr.TextLog(f"frame {fid}: board reprojection RMS {ft.rms_px:.3f} px"))
        for fid, why in st.dropped:
            rec.set_time("frame", sequence=int(fid))
            rec.log(f"camera/{name}/dropped", rr.TextLog(f"frame {fid} dropped: {why}", level="WARN"))


def log_segmentation(rec, ds, segments: dict, wires: dict, tracking, calibration_all: dict, max_frames: int | None = RerunOptions.max_frames) -> None:
    """Ultrasound frames with every candidate, coloured by the final RANSAC's label, and the
    plane line(s) re-projected by the all-frame calibration; validation blobs and matches."""
    import rerun as rr

    from planecal.estimation.outcome import CalibrationOutcome

    for name, frames in segments["sequences"].items():
        res = calibration_all["sequences"].get(name)
        oc = CalibrationOutcome.from_dict(res) if res else None
        inl = {(f, c) for f, c, _ in oc.inliers} if oc else set()
        spec = {f.id: f for f in ds.sequences[name].frames}
        st = tracking.sequences.get(name)
        tracked = {f.id: f for f in st.frames} if st else {}
        for fid_s in _frames_subset(frames.keys(), max_frames):
            fid = int(fid_s)
            rec.set_time("frame", sequence=fid)
            sp = spec.get(fid)
            if sp is not None and sp.ultrasound is not None:
                rec.log(f"ultrasound/{name}/image", _encoded(sp.ultrasound))
            cands = frames[fid_s]
            good = [np.asarray(c["segment"]) for k, c in enumerate(cands) if (fid, k) in inl]
            bad = [np.asarray(c["segment"]) for k, c in enumerate(cands) if (fid, k) not in inl]
            rec.log(f"ultrasound/{name}/candidates/inlier", rr.LineStrips2D(good, colors=[INLIER], radii=1.5))
            rec.log(f"ultrasound/{name}/candidates/outlier", rr.LineStrips2D(bad, colors=[OUTLIER], radii=1.5))
            pts = [np.asarray(c["points"]) for c in cands]
            rec.log(f"ultrasound/{name}/candidates/points", rr.Points2D(np.concatenate(pts) if pts else np.zeros((0, 2)), radii=0.6, colors=[(200, 200, 255)]))
            if oc is not None and fid in tracked and tracked[fid].planes_marker is not None:
                from planecal.geometry import clip_line_to_image

                lines = oc.calibration.plane_to_image_line(np.asarray(tracked[fid].planes_marker))
                strips = [s for s in (clip_line_to_image(l, tuple(ds.ultrasound.image_size)) for l in lines if np.all(np.isfinite(l))) if s is not None]
                rec.log(f"ultrasound/{name}/reprojected_plane", rr.LineStrips2D(strips, colors=[REPROJECTED], radii=0.8))
    if wires.get("frames") and ds.validation is not None:
        spec = {f.id: f for f in ds.validation.frames}
        for fid_s in _frames_subset(wires["frames"].keys(), max_frames):
            fid = int(fid_s)
            fr = wires["frames"][fid_s]
            rec.set_time("frame", sequence=fid)
            if fid in spec and spec[fid].ultrasound is not None:
                rec.log("ultrasound/validation/image", _encoded(spec[fid].ultrasound))
            b = np.asarray(fr["blobs"]).reshape(-1, 4)
            rec.log("ultrasound/validation/blobs", rr.Points2D(b[:, :2], radii=b[:, 3], colors=[(255, 120, 0)]))
            m = fr["matches"]
            rec.log("ultrasound/validation/matched", rr.Points2D([x["uv"] for x in m], labels=[x["wire"] for x in m],
                                                                 radii=2.5, colors=[INLIER]))


def log_calibration(rec, ds, tracking, calibration_all: dict, max_frames: int | None = RerunOptions.max_frames) -> None:
    """Each ultrasound image placed in 3D (in its marker frame) by the all-frame calibration."""
    import cv2
    import rerun as rr

    from planecal.estimation.outcome import CalibrationOutcome

    w, h = ds.ultrasound.image_size
    corners = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], float)
    primary = CalibrationOutcome.from_dict(calibration_all["sequences"][calibration_all["primary"]]).calibration
    for name, st in list(tracking.sequences.items()) + ([("validation", tracking.validation)] if tracking.validation else []):
        res = calibration_all["sequences"].get(name)
        cal = CalibrationOutcome.from_dict(res).calibration if res else primary
        verts = cal.image_to_marker(corners)
        spec = {f.id: f for f in (ds.validation.frames if name == "validation" else ds.sequences[name].frames)}
        rec.log(f"world/{name}/marker/scan_plane_outline", rr.LineStrips3D([np.vstack([verts, verts[:1]])], colors=[(255, 255, 0)]), static=True)
        for fid in _frames_subset(st.ids, max_frames):
            sp = spec.get(fid)
            if sp is None or sp.ultrasound is None:
                continue
            rec.set_time("frame", sequence=int(fid))
            img = cv2.imread(str(sp.ultrasound), cv2.IMREAD_GRAYSCALE)
            small = cv2.resize(img, (w // 2, h // 2), interpolation=cv2.INTER_AREA)
            tex = np.repeat(small[..., None], 3, axis=2)
            rec.log(
                f"world/{name}/marker/ultrasound",
                rr.Mesh3D(
                    vertex_positions=verts,
                    triangle_indices=[[0, 1, 2], [0, 2, 3]],
                    vertex_texcoords=[[0, 0], [1, 0], [1, 1], [0, 1]],
                    albedo_texture=tex,
                ),
            )
    for name, res in calibration_all["sequences"].items():
        oc = CalibrationOutcome.from_dict(res)
        rec.log(f"calibration/{name}", rr.TextDocument(f"{name}: {oc.calibration}\nrms {oc.rms_px:.3f} px, "
                                                        f"{len(oc.inlier_frames)}/{len(oc.frames_used)} frames inliers"), static=True)
        if oc.diagnostics:
            from planecal.trust.report import diagnostics_markdown

            rec.log(f"calibration/{name}/diagnostics", rr.TextDocument(diagnostics_markdown({name: res}, ds.name),
                                                                         media_type=rr.MediaType.MARKDOWN), static=True)


def log_evaluation(rec, ds, tracking, wires: dict, calibration_all: dict, trials: list[dict], correction) -> None:
    """Reconstructed wire points vs wire crossings (3D), and trial errors over N."""
    import rerun as rr

    from planecal.estimation.outcome import CalibrationOutcome
    from planecal.evaluation import pra
    from planecal.study.evaluate import validation_points

    pts = validation_points(ds, tracking, wires)
    if len(pts):
        cal = CalibrationOutcome.from_dict(calibration_all["sequences"][calibration_all["primary"]]).calibration
        we = pra(cal, pts.station_from_marker, pts.uv, pts.wire_point, pts.wire_direction, correction)
        rec.log("world/validation/reconstructed", rr.Points3D(we.reconstructed, radii=0.8, colors=[(255, 120, 0)]), static=True)
        rec.log("world/validation/wire_crossings", rr.Points3D(we.intersection, radii=0.8, colors=[INLIER]), static=True)
        rec.log("world/validation/error", rr.LineStrips3D(np.stack([we.reconstructed, we.intersection], 1), colors=[(255, 255, 255)]), static=True)
    cols = [("pra_mm", "PRA (mm)"), ("reprojection_px", "reprojection (px)"), ("gt_rotation_deg", "rotation error vs truth (deg)"),
            ("gt_translation_mm", "translation error vs truth (mm)"), ("ref_mapping_mm", "mapping error vs all-frame calibration (mm)")]
    ok = [t for t in trials if t.get("status") == "ok"]
    for seq in sorted({t["sequence"] for t in ok}):
        for col, lab in cols:
            if not any(t.get(col) not in (None, "") for t in ok if t["sequence"] == seq):
                continue
            for q in ("p25", "median", "p75"):
                rec.log(f"study/{seq}/{col}/{q}", rr.SeriesLines(names=f"{seq} {lab} {q}", widths=2.0 if q == "median" else 0.8), static=True)
            for n in sorted({int(t["n_frames"]) for t in ok if t["sequence"] == seq}):
                v = np.array([float(t[col]) for t in ok if t["sequence"] == seq and int(t["n_frames"]) == n and t.get(col) not in (None, "")])
                v = v[np.isfinite(v)]
                if not len(v):
                    continue
                rec.set_time("n_frames", sequence=n)
                for q, x in zip(("p25", "median", "p75"), np.percentile(v, [25, 50, 75])):
                    rec.log(f"study/{seq}/{col}/{q}", rr.Scalars(float(x)))


def log_stage(stage: str, path, ds, tracking, *, calibration_all: dict | None = None, segments: dict | None = None,
              wires: dict | None = None, trials: list[dict] | None = None, options: RerunOptions | None = None,
              evaluation=None) -> None:
    """Write one stage's recording (``results/<dataset>/rerun/<stage>.rrd``).

    Parameters
    ----------
    stage : str
        One of :data:`STAGES`.
    path : path-like
        The ``.rrd`` to write.
    ds, tracking
        The dataset and its :class:`~planecal.tracking.TrackingResult`.
    calibration_all, segments, wires : dict, optional
        What the stage shows (``calibration_all.json``, ``segments.json``, ``wires.json``):
        every stage but ``tracking`` needs the calibration, ``segmentation`` the segments and
        wires, ``evaluation`` the wires.
    trials : list of dict, optional
        ``evaluation``: the evaluated trials of the study (none: the all-frame calibration only).
    options : RerunOptions, optional
    evaluation : EvaluationOptions, optional
        ``evaluation``: the speed-of-sound correction.
    """
    options = RerunOptions() if options is None else options
    if stage not in STAGES:
        raise ValueError(f"unknown stage {stage!r} (stages: {', '.join(STAGES)})")
    rec = recording(ds.name, path)
    if stage == "tracking":
        rec.send_blueprint(blueprint(list(ds.sequences)))
        log_tracking(rec, ds, tracking, options.max_frames)
    elif stage == "segmentation":
        log_segmentation(rec, ds, segments, wires, tracking, calibration_all, options.max_frames)
    elif stage == "calibration":
        log_calibration(rec, ds, tracking, calibration_all, options.max_frames)
    else:
        from planecal.study.evaluate import sound_speed_correction

        log_evaluation(rec, ds, tracking, wires, calibration_all, trials or [], sound_speed_correction(ds, evaluation))
    rec.flush()
