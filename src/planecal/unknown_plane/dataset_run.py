"""The unknown-plane calibration of a dataset folder: shared by ``planecal calibrate`` and the pipeline.

A dataset whose plane phantom has ``pose: unknown`` (a water-tank floor) is tracked and
segmented as any other; its unknown-plane sequence is then calibrated with
:func:`planecal.unknown_plane.calibrate_unknown_plane` (plane estimated jointly; frames from a
PLUS recording through :mod:`planecal.unknown_plane.moving`: the scan lines' firing times of
``plus.lag_document``, or the check of the motion during a sweep) and written
as the calibration document with its per-frame residuals.
"""

from __future__ import annotations

from planecal.errors import DatasetError
from planecal.io.atomic import write_text
from planecal.io.calibration_document import write_calibration
from planecal.measurements.moving_frames import moving_inputs
from planecal.unknown_plane.moving import calibrate_moving_dataset_frames
from planecal.unknown_plane.options import PlaneUnknownOptions
from planecal.unknown_plane.procedure import UnknownPlaneOutcome, calibrate_unknown_plane, frames_from_tracking

__all__ = ["unknown_plane_sequence", "calibrate_dataset_unknown_plane", "dataset_imaging_model", "dataset_repeatability",
           "displayed_frames", "write_unknown_plane_outputs"]


def unknown_plane_sequence(ds, sequence: str | None = None) -> str | None:
    """The dataset's unknown-plane sequence (``sequence`` if given and of that kind), or None."""
    names = [k for k in ds.sequences if ds.sequence_kind(k) == "unknown_plane"]
    if sequence is not None:
        return sequence if sequence in names else None
    return names[0] if names else None


def calibrate_dataset_unknown_plane(ds, tracking, segments: dict, *, sequence: str | None = None,
                                    **options) -> tuple[str, UnknownPlaneOutcome]:
    """Calibrate the unknown-plane sequence of a tracked and segmented dataset.

    Parameters
    ----------
    ds : planecal.dataset.Dataset
    tracking : planecal.tracking.TrackingResult
    segments : dict
        ``segment_dataset(ds)["sequences"]``: ``{sequence: {str(frame id): [candidates]}}``.
    sequence : str, optional
        Default: the dataset's first sequence on a ``pose: unknown`` plane.
    **options
        For :func:`calibrate_unknown_plane` (e.g. ``options=PlaneUnknownOptions.from_config(config)``).

    Returns
    -------
    name : str
        The sequence calibrated.
    outcome : UnknownPlaneOutcome

    Raises
    ------
    DatasetError
        If the dataset has no such sequence.
    """
    name = unknown_plane_sequence(ds, sequence)
    if name is None:
        what = f"sequence {sequence!r} is not" if sequence else "no sequence is"
        raise DatasetError(f"{ds.file}: {what} on a plane with 'pose: unknown'")
    track = tracking.sequences[name]
    options.setdefault("nominal_spacing_mm", ds.ultrasound.nominal_spacing_mm)
    options.setdefault("image_size", tuple(ds.ultrasound.image_size))
    frames = frames_from_tracking(track, segments[name])
    if "imaging" not in options:
        kind = (options.get("options") or PlaneUnknownOptions()).imaging.kind
        options["imaging"] = dataset_imaging_model(ds, name, kind)
    frames = displayed_frames(frames, options["imaging"])
    inputs = moving_inputs(ds, tracking, name)
    if inputs is None:
        return name, calibrate_unknown_plane(frames, dropped=track.dropped, name=f"{ds.name}/{name}", **options)
    quick = dict(options, jackknife=False)
    return name, calibrate_moving_dataset_frames(
        frames, inputs, lambda fr: calibrate_unknown_plane(fr, dropped=track.dropped, name=f"{ds.name}/{name}", **quick),
        final=lambda fr: calibrate_unknown_plane(fr, dropped=track.dropped, name=f"{ds.name}/{name}", **options),
        refine_points=options["options"].refine.points if options.get("options") is not None else "echo")


def dataset_imaging_model(ds, sequence: str, kind: str):
    """The :class:`~planecal.imaging.model.ImagingModel` of a dataset's sequence: its speeds of
    sound, image size, depth and the scan geometry of its fan (mask, or the images)."""
    from planecal.imaging.model import ImagingModel
    from planecal.measurements.plane_lines import dataset_speeds
    from planecal.measurements.prior import sequence_geometry

    sp = dataset_speeds(ds)
    return ImagingModel(kind=kind, geometry=sequence_geometry(ds, sequence), scanner_speed=sp["scanner"],
                        calibration_speed=sp["calibration_medium"], imaging_speed=sp["imaging_medium"],
                        image_size=tuple(int(x) for x in ds.ultrasound.image_size), depth_mm=ds.ultrasound.depth_mm,
                        nominal_spacing_mm=tuple(float(x) for x in ds.ultrasound.nominal_spacing_mm))


def displayed_frames(frames, imaging) -> list:
    """PoseFrames with their candidates moved to the display of ``imaging``'s estimate (the
    scanner's own speed with the scan-geometry model; unchanged with the affine one or None)."""
    from dataclasses import replace

    import numpy as np

    if imaging is None or imaging.measurement_ratio == 1.0:
        return list(frames)
    return [replace(f, segments=np.asarray(imaging.to_estimate_display(f.segments), float).reshape(-1, 2, 2)
                    if len(f.segments) else f.segments,
                    points=[imaging.to_estimate_display(p) if len(p) else p for p in f.points]) for f in frames]


def write_unknown_plane_outputs(path, ds, name: str, up: UnknownPlaneOutcome, *, xml_path=None, tfm_path=None,
                                residuals_csv=None):
    """Write the calibration document (with the PLUS XML and the Slicer transform: see
    :func:`~planecal.io.calibration_document.write_calibration`) and, if asked, the per-frame
    residuals CSV.

    Returns the document (dict) as written.
    """
    extra = up.extra()
    extra["frame_residuals"] = up.frame_residuals
    out = write_calibration(path, up.outcome, dataset=ds.name, sequence=name, kind="unknown_plane",
                            extra=extra, dropped=up.dropped, xml_path=xml_path, tfm_path=tfm_path)
    if residuals_csv is not None:
        rows = ["frame,candidate,points,rms_px,rms_mm"] + [
            f"{r['frame']},{r['candidate']},{r['points']},{r['rms_px']:.4f},{r['rms_mm']:.4f}" for r in up.frame_residuals]
        write_text(residuals_csv, "\n".join(rows) + "\n")
    return out


def dataset_repeatability(ds, tracking, segments: dict, *, options=None, progress=None) -> dict:
    """The split-half repeatability of a dataset's unknown-plane sequence (the pipeline's
    ``unknown_plane_repeatability``): :func:`planecal.unknown_plane.repeatability.split_half`
    with progress, its summary logged.

    Parameters
    ----------
    ds, tracking, segments
        As for :func:`calibrate_dataset_unknown_plane`.
    options : PlaneUnknownOptions, optional
    progress : callable, optional
        ``progress(total, label)`` gives the callback of the halves (e.g.
        :class:`planecal.pipeline.jobs.Progress`).
    """
    import logging

    from planecal.unknown_plane.repeatability import split_half

    log = logging.getLogger("planecal.unknown_plane")
    options = PlaneUnknownOptions() if options is None else options
    name = unknown_plane_sequence(ds)
    if name is None:
        raise DatasetError(f"{ds.file}: no sequence is on a plane with 'pose: unknown'")
    n = options.unknown_plane.repeatability_halves
    frames = displayed_frames(frames_from_tracking(tracking.sequences[name], segments[name]),
                              dataset_imaging_model(ds, name, options.imaging.kind))
    rep = split_half(frames, options=options,
                     image_size=ds.ultrasound.image_size,
                     progress=progress(n, f"split-half {ds.name}/{name}") if progress else None)
    log.info("%d/%d halves; points %.3f mm RMS spread", rep["n_calibrated"], rep["n_halves"], rep["points"]["rms_mm"])
    for f in rep["failed"]:
        log.warning("%s", f)
    return rep
