"""Intermediate results as Rerun recordings, for visual debugging in the Rerun viewer.

Each pipeline stage writes its own ``.rrd`` (one ``RecordingStream`` per job) with the same
application and recording id, so ``rerun rrd merge`` joins them into one recording:
``reports/<dataset>/debug.rrd``; open it with ``rerun reports/<dataset>/debug.rrd``.

Every dataset that gets a calibration gets a recording: known plane (stages :data:`STAGES`)
and plane unknown (:data:`UNKNOWN_PLANE_STAGES`: no wire validation, no study), camera- or
tracker-tracked, PLUS recordings included. Entity layout (the station frame, the camera's or the
tracker's reference, is ``world``; OpenCV camera axes, x right, y down)::

    world/camera                       Pinhole of the stationary camera
    world/phantoms/<name>              phantom pose, its plane(s) as quads, its wires
    world/<sequence>/marker            probe marker pose per frame (timeline "frame")
    world/<sequence>/path              the tracked probe path (marker origins), dropped poses
    world/<sequence>/marker/...        the images placed by the calibration, the weak direction
                                       at +-1 sigma; world/<sequence>/estimated_plane (plane
                                       unknown): :mod:`planecal.pipeline.rerun_scene`
    camera/<sequence>                  camera image, detected board corners (cyan) and the
                                       corners re-projected by the pose (magenta), board axes
    ultrasound/<sequence>, residuals/<sequence>
                                       every frame: B-mode image, candidates (detected; inlier /
                                       outlier of the calibration), the predicted plane line,
                                       the residual, dropped frames and why
                                       (:mod:`planecal.pipeline.rerun_frames`)
    calibration/<sequence>             the calibration, diagnostics, verdict; its reasons also
                                       beside the entities they concern (``<entity>/reasons``)
    ultrasound/validation              validation frames, blobs, matched wires
    world/validation                   reconstructed wire points vs wire crossings
    study/<sequence>/...               trial errors as scalars over N (timeline "n_frames")

Size: images are JPEG-encoded; the recording of the default simulated session is 9.8 MB, that
of the PLUS single-wall sweep (100 frames) 0.60 MB (docs/pipeline.md, "The debug recording").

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
from planecal.pipeline.rerun_draw import INLIER, evenly_spaced, jpeg, plane_quad

APP_ID = "planecal"


@section("rerun")
class RerunOptions(Options):
    """The Rerun debug recording (config section ``rerun``; descriptions in the schema).

    Attributes
    ----------
    max_frames : int
        Frames per sequence whose images are placed in the 3D scene and whose camera images are
        logged (evenly spaced); every frame's ultrasound image and candidates are logged.
    analytics : bool
        Let the ``rerun`` command write and send Rerun's usage analytics.
    """

    max_frames: int
    analytics: bool


STAGES = ("tracking", "segmentation", "calibration", "evaluation")
"""The stages of the debug recording, one ``.rrd`` each, in order."""

UNKNOWN_PLANE_STAGES = ("tracking", "segmentation", "calibration")
"""The stages of a dataset on a plane of unknown pose (no validation, no study)."""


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


def blueprint(sequences: list[str], camera: bool = True, study: bool = True, validation: bool = True):
    """The default layout: 3D scene, ultrasound views, the residuals and the verdict; camera
    views (``camera``), the validation frames (``validation``) and the study's plots (``study``)
    when the dataset has them."""
    import rerun.blueprint as rrb

    us = [rrb.Spatial2DView(origin=f"ultrasound/{s}", name=f"ultrasound {s}") for s in sequences]
    cam = [rrb.Spatial2DView(origin=f"camera/{s}", name=f"camera {s}") for s in sequences] if camera else []
    side = rrb.Vertical(*(us[:1] + cam[:1]), rrb.TimeSeriesView(origin="residuals", name="residuals per frame (px)"),
                        rrb.TextDocumentView(origin="calibration", name="verdict"))
    tabs = [rrb.Horizontal(rrb.Spatial3DView(origin="world", name="3D scene"), side, column_shares=[3, 2],
                           name="calibration"),
            rrb.Grid(*us, *([rrb.Spatial2DView(origin="ultrasound/validation", name="validation")] if validation else []),
                     name="ultrasound")]
    if cam:
        tabs.append(rrb.Grid(*cam, name="camera"))
    if study:
        tabs.append(rrb.Grid(rrb.TimeSeriesView(origin="study", name="trial errors over N"), name="study"))
    return rrb.Blueprint(rrb.Tabs(*tabs), collapse_panels=True)


def log_tracking(rec, ds, tracking, max_frames: int | None = RerunOptions.max_frames) -> None:
    """The 3D scene of poses (every tracked frame, the probe's path) and phantoms; camera frames
    (``max_frames``, evenly spaced) with the board corners and axes; dropped poses and why."""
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
        if getattr(spec, "planes", None) is not None:
            for k, pl in enumerate(spec.planes):
                v, tri = plane_quad(pl, np.zeros(3))
                rec.log(f"world/phantoms/{name}/plane_{k}", rr.Mesh3D(vertex_positions=v, triangle_indices=tri,
                                                                       vertex_colors=[(90, 140, 220, 90)] * 4), static=True)
        if getattr(spec, "wires", None) is not None:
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
        if st.frames:
            rec.log(f"world/{name}/path", rr.LineStrips3D([st.poses[:, :3, 3]], colors=[(200, 200, 200)], radii=0.3),
                    static=True)
        with_image = set(evenly_spaced(st.ids, max_frames))
        rec.log(f"world/{name}/marker/axes", rr.Arrows3D(origins=np.zeros((3, 3)), vectors=np.eye(3) * 30,
                                                          colors=[(255, 0, 0), (0, 255, 0), (0, 0, 255)]), static=True)
        for fid in st.ids:
            ft = st.frame(fid)
            rec.set_time("frame", sequence=int(fid))
            T = ft.camera_from_marker
            rec.log(f"world/{name}/marker", rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))
            spec = frames_spec.get(name, {}).get(fid)
            if fid not in with_image or spec is None or getattr(spec, "camera", None) is None or intr is None:
                continue
            rec.log(f"camera/{name}/image", jpeg(cv2.imread(str(spec.camera), cv2.IMREAD_GRAYSCALE)))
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
            where = f"camera/{name}" if intr is not None else f"world/{name}/path"
            rec.log(f"{where}/dropped", rr.TextLog(f"frame {fid} dropped by the tracking: {why}", level="WARN"))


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


def log_stage(stage: str, path, ds, tracking, *, calibration: dict | None = None, segments: dict | None = None,
              wires: dict | None = None, trials: list[dict] | None = None, dropped: dict | None = None,
              options: RerunOptions | None = None, evaluation=None) -> None:
    """Write one stage's recording (``results/<dataset>/rerun/<stage>.rrd``).

    Parameters
    ----------
    stage : str
        One of :data:`STAGES` (a plane of unknown pose: :data:`UNKNOWN_PLANE_STAGES`).
    path : path-like
        The ``.rrd`` to write.
    ds, tracking
        The dataset and its :class:`~planecal.tracking.TrackingResult`.
    calibration : dict, optional
        ``calibration`` and ``evaluation``: ``calibration_all.json`` (known plane) or the
        calibration document ``reports/<dataset>/calibration.json`` (plane unknown).
    segments, wires : dict, optional
        ``segments.json`` (``segmentation``, ``calibration``), ``wires.json`` (``segmentation``
        and ``evaluation`` of a dataset with validation frames).
    trials : list of dict, optional
        ``evaluation``: the evaluated trials of the study (none: the all-frame calibration only).
    dropped : dict of str to list of (frame id, reason), optional
        ``calibration``: per sequence, the frames its measurements left out (known plane;
        a document's ``dropped_frames`` are read from it).
    options : RerunOptions, optional
    evaluation : EvaluationOptions, optional
        ``evaluation``: the speed-of-sound correction.
    """
    from planecal.pipeline.rerun_frames import log_frame_fits, log_segmentation
    from planecal.pipeline.rerun_scene import log_scene, log_verdict

    options = RerunOptions() if options is None else options
    if stage not in STAGES:
        raise ValueError(f"unknown stage {stage!r} (stages: {', '.join(STAGES)})")
    rec = recording(ds.name, path)
    if stage == "tracking":
        known = any(ds.sequence_kind(k) != "unknown_plane" for k in ds.sequences)
        rec.send_blueprint(blueprint(list(ds.sequences), camera=tracking.intrinsics is not None, study=known,
                                     validation=ds.validation is not None))
        log_tracking(rec, ds, tracking, options.max_frames)
    elif stage == "segmentation":
        log_segmentation(rec, ds, segments, wires)
    elif stage == "calibration":
        log_frame_fits(rec, ds, segments, tracking, calibration, dropped)
        log_scene(rec, ds, tracking, calibration, options.max_frames)
        log_verdict(rec, ds, calibration)
    else:
        from planecal.imaging.model import document_estimate_speed
        from planecal.study.evaluate import sound_speed_correction

        c_e = document_estimate_speed(calibration["sequences"][calibration["primary"]], ds.speed_of_sound.calibration_medium)
        log_evaluation(rec, ds, tracking, wires, calibration, trials or [], sound_speed_correction(ds, evaluation, c_e))
    rec.flush()
