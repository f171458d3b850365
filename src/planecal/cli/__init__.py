"""The ``planecal`` command line.

Subcommands
-----------
``planecal simulate --seed S --out data/<name> [--config FILE]``
    Write a complete simulated acquisition session in the drop-in dataset format.
``planecal calibrate data/<name>``
    Calibrate one dataset from all its frames and write ``calibration.json`` (and the same
    transform for PLUS, ``*_plus.xml``, and 3D Slicer, ``*_ImageToProbe.tfm``).
``planecal calibrate RECORDING.mha [--transform ProbeToReference] [--lag lag.json]``
    Calibrate a PLUS recording of a plane whose pose is unknown (plane estimated jointly); with
    ``--lag``, the tracker lag and the scan lines' firing times of ``planecal temporal``.
``planecal temporal VIDEO.mha TRACKER.mha [--transform ProbeToReference] --out lag.json``
    Estimate the tracker's time lag behind the video from a plane moved up and down.
``planecal export-plus CALIBRATION.json --config DEVICESET.xml --out NEW.xml [--lag lag.json]``
    Write a calibration (and a time offset) into a PLUS device-set configuration file.
``planecal transfer CALIBRATION.json --to TARGET --out OUT.json [--imaging-speed M_S]``
    Carry a calibration over to another depth or zoom of the same probe (TARGET: a dataset
    folder or a PLUS recording made at that depth).
``planecal live --host H --port P (--plane unknown | --dataset data/<name>) --out DIR``
    Calibrate live from an OpenIGTLink stream (PlusServer, 3D Slicer), guided: which motion is
    missing, and when the calibration is done.
``planecal serve RECORDING --port P [--speed X]``
    Replay a PLUS recording or a dataset folder as an OpenIGTLink server.

Exit status: 0 on success, 2 on refused input or a refused calibration (one line on stderr
naming the file and the cause), 3 when ``calibrate`` wrote a calibration that is inconsistent with
its data (``--accept-inconsistent``: 0), 130 when interrupted (Ctrl-C). ``planecal live`` tells
how the session ended: 0 the stop rule, 4 the end of a replay announced by the server, 5 a server
that closed without announcing, 6 a connection lost mid-message, 7 no image ever, 8 no message for
``--timeout``, 9 ``--max-frames``, 10 ``--max-kept``, 1 an internal error (what was collected is
written in each case; ``planecal live --help``, docs/live.md).
"""

from __future__ import annotations

import argparse
import sys

from planecal.errors import PlanecalError

DESCRIPTION = ("planecal: fully automatic spatial calibration of freehand 3D ultrasound with a plane phantom. "
               "Run 'planecal COMMAND --help' for a command's options.")
EPILOG = ("exit status: 0 success; 2 refused input or calibration (the message names the file and the cause); "
          "3 calibration written but inconsistent with its data (calibrate; --accept-inconsistent: 0); "
          "130 interrupted (Ctrl-C; live: with the summary and what was collected written). planecal live also "
          "tells how the stream ended: 0 stop rule reached, 4 end of replay announced, 5 server closed without "
          "announcing, 6 connection lost mid-message, 7 no image ever, 8 --timeout, 9 --max-frames, 10 --max-kept, "
          "1 internal error (see planecal live --help)")


def _ransac_defaults() -> tuple[float, int]:
    from planecal.estimation.options import RansacOptions

    o = RansacOptions()
    return o.threshold_px, o.seed


def build_parser() -> argparse.ArgumentParser:
    """The ``planecal`` argument parser (every option's help states its default)."""
    from planecal import __version__
    from planecal.cli.values import Parser, number, quantity

    p = Parser(prog="planecal", description=DESCRIPTION, epilog=EPILOG)
    p.add_argument("--version", action="version", version=f"planecal {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    s = sub.add_parser("simulate", help="simulate an acquisition session into a dataset folder",
                       description="Simulate a complete acquisition session (camera-tracked probe, floor plane, "
                                   "multi-plane and wire phantoms) into a dataset folder.")
    s.add_argument("--seed", type=number(lo=0, integer=True), default=0, help="random seed; same seed, same bytes (default: 0)")
    s.add_argument("--out", required=True, help="output dataset folder, e.g. data/sim_default (required)")
    s.add_argument("--config", default=None,
                   help="YAML file overriding simulation parameters (default: none, the built-in defaults of "
                        "docs/simulation.md)")
    s.add_argument("--force", action="store_true", help="replace an existing output folder (default: refuse)")

    threshold, seed = _ransac_defaults()
    c = sub.add_parser("calibrate", help="calibrate one dataset from all its frames",
                       description="Calibrate a dataset folder (dataset.yaml) or a PLUS recording from all its frames; "
                                   "writes the calibration document and the same transform for PLUS and 3D Slicer.")
    c.add_argument("dataset", help="dataset folder (holding dataset.yaml), or a PLUS recording (.mha, .igs.mha, .nrrd)")
    c.add_argument("--sequence", default=None,
                   help="calibration sequence (default: the first single-plane one, else the first)")
    c.add_argument("--out", default=None, help="output JSON (default: ./<dataset name>_calibration.json)")
    c.add_argument("--threshold-px", type=number(lo=0, lo_open=True, unit="px"), default=None,
                   help=f"RANSAC inlier threshold, px (default: {threshold:g}, the configuration's ransac.threshold_px)")
    c.add_argument("--seed", type=number(lo=0, integer=True), default=seed, help=f"RANSAC random seed (default: {seed})")
    c.add_argument("--accept-inconsistent", action="store_true",
                   help="exit 0 on a calibration inconsistent with its data (default: written, exit status 3)")
    c.add_argument("--transform", default=None,
                   help="PLUS recording: the probe pose (default: ProbeToReference, composed from ProbeToTracker "
                        "and ReferenceToTracker when the file has only those)")
    c.add_argument("--nominal-spacing", type=quantity("spacing"), nargs=2, metavar=("AX", "AY"), default=None,
                   help="PLUS recording: nominal mm/px, for a plausibility warning only; the scales are estimated "
                        "(default: none, no such check)")

    c.add_argument("--imaging-speed", type=quantity("imaging_speed"), default=None, metavar="M_S",
                   help="speed of sound (m/s) of the medium the calibration is used in (the patient): the PLUS and "
                        "3D Slicer matrices written are the calibration for it (default: the dataset's "
                        "speed_of_sound_m_s.imaging_medium, else the scanner's own speed: soft tissue)")
    c.add_argument("--calibration-speed", type=quantity("speed_of_sound"), default=None, metavar="M_S",
                   help="PLUS recording: speed of sound (m/s) of the medium it was recorded in (default: 1482, "
                        "water at 20 C; a dataset folder gives speed_of_sound_m_s.calibration_medium)")
    c.add_argument("--scanner-speed", type=quantity("speed_of_sound"), default=None, metavar="M_S",
                   help="PLUS recording: the speed of sound the scanner assumes (default: 1540)")
    c.add_argument("--lag", default=None, metavar="LAG_JSON",
                   help="PLUS recording: the lag.json of planecal temporal for this scanner and tracker; its "
                        "tracker_lag_s is applied to the recording's poses and, when its scan_line_timing was "
                        "detected, every echo point gets the pose at its scan line's firing time (default: none; "
                        "a warning when the frames moved during their sweep)")
    c.add_argument("--lag-in-poses", action="store_true",
                   help="with --lag: the recording's poses already include the tracker lag (recorded with a "
                        "device set exported by 'planecal export-plus --lag'): apply only the scan-line timing "
                        "(default: apply the lag)")

    from planecal.cli.export_plus import add_parser as add_export_plus
    from planecal.cli.temporal import add_parser as add_temporal
    from planecal.cli.transfer import add_parser as add_transfer

    add_temporal(sub)
    add_export_plus(sub)
    add_transfer(sub)
    from planecal.cli.live import add_parsers as add_live  # planecal live, planecal serve

    add_live(sub)
    return p


def _require_dataset_path(path) -> None:
    """Refuse, by what it is, a file that is neither a PLUS recording nor a dataset.yaml (the
    loader would report it as invalid YAML)."""
    from pathlib import Path

    from planecal.errors import DatasetError

    p = Path(path)
    if p.is_file() and p.suffix.lower() not in (".yaml", ".yml"):
        hint = (" (a PLUS configuration file: planecal export-plus writes a calibration into it)"
                if p.suffix.lower() == ".xml" else "")
        raise DatasetError(f"{p}: not a PLUS sequence file (.mha, .igs.mha, .nrrd), a dataset folder or its "
                           f"dataset.yaml{hint}")


def _run(args) -> int:
    if args.command == "simulate":
        from planecal.cli.simulate import main_simulate

        return main_simulate(args)
    if args.command == "calibrate":
        from planecal.cli.calibrate import main_calibrate
        from planecal.cli.calibrate_plus import is_plus_file, main_calibrate_plus

        if args.lag_in_poses and not args.lag:
            from planecal.errors import DatasetError

            raise DatasetError(f"{args.dataset}: --lag-in-poses needs --lag")
        if is_plus_file(args.dataset):
            return int(main_calibrate_plus(args) or 0)
        _require_dataset_path(args.dataset)
        if args.transform or args.nominal_spacing or args.lag or args.lag_in_poses or args.calibration_speed \
                or args.scanner_speed:
            from planecal.errors import DatasetError

            raise DatasetError(f"{args.dataset}: --transform, --nominal-spacing, --lag, --calibration-speed and "
                               "--scanner-speed are for a PLUS recording (.mha, .igs.mha, .nrrd); a dataset folder "
                               "names them in its dataset.yaml (plus.transform, ultrasound.nominal_spacing_mm, "
                               "plus.lag_document, speed_of_sound_m_s)")
        return int(main_calibrate(args) or 0)
    if args.command == "temporal":
        from planecal.cli.temporal import main_temporal

        return int(main_temporal(args) or 0)
    if args.command == "transfer":
        from planecal.cli.transfer import main_transfer

        return int(main_transfer(args) or 0)
    if args.command == "export-plus":
        from planecal.cli.export_plus import main_export_plus

        return int(main_export_plus(args) or 0)
    if args.command in ("live", "serve"):
        from planecal.cli import live

        return int((live.main_live if args.command == "live" else live.main_serve)(args) or 0)
    return 1


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    args = build_parser().parse_args(argv)
    if args.command in ("calibrate", "temporal", "simulate"):
        from planecal.pipeline.jobs import setup_logging

        setup_logging(None)  # before the command's imports: a first run's compile of the kernels is told
    try:
        return _run(args)
    except PlanecalError as exc:
        _end_progress()
        print(f"planecal {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        _end_progress()
        print(f"planecal {args.command}: interrupted (Ctrl-C)", file=sys.stderr)
        return 130


def _end_progress() -> None:
    from planecal.pipeline.jobs import finish_progress

    finish_progress()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
