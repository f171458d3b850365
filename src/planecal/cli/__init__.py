"""The ``planecal`` command line.

Subcommands
-----------
``planecal simulate --seed S --out data/<name> [--config FILE]``
    Write a complete simulated acquisition session in the drop-in dataset format.
``planecal calibrate data/<name>``
    Calibrate one dataset from all its frames and write ``calibration.json``.
``planecal calibrate RECORDING.mha [--transform ProbeToReference]``
    Calibrate a PLUS recording of a plane whose pose is unknown (plane estimated jointly).
``planecal temporal VIDEO.mha TRACKER.mha [--transform ProbeToReference] --out lag.json``
    Estimate the tracker's time lag behind the video from a plane moved up and down.
"""

from __future__ import annotations

import argparse
import sys

from planecal.errors import PlanecalError


def _build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="planecal", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("simulate", help="simulate an acquisition session into a dataset folder")
    s.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    s.add_argument("--out", required=True, help="output dataset folder, e.g. data/sim_default")
    s.add_argument("--config", default=None, help="YAML file overriding simulation parameters")
    s.add_argument("--force", action="store_true", help="replace an existing output folder")

    c = sub.add_parser("calibrate", help="calibrate one dataset from all its frames")
    c.add_argument("dataset", help="dataset folder (holding dataset.yaml), or a PLUS recording (.mha, .igs.mha, .nrrd)")
    c.add_argument("--sequence", default=None, help="calibration sequence (default: all single-plane ones)")
    c.add_argument("--out", default=None, help="output JSON (default: ./<dataset name>_calibration.json)")
    c.add_argument("--threshold-px", type=float, default=None, help="RANSAC inlier threshold (px)")
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("--accept-inconsistent", action="store_true",
                   help="exit 0 on a calibration inconsistent with its data (default: written, exit status 3)")
    c.add_argument("--transform", default=None,
                   help="PLUS recording: the probe pose (default ProbeToReference, composed from ProbeToTracker "
                        "and ReferenceToTracker when the file has only those)")
    c.add_argument("--nominal-spacing", type=float, nargs=2, metavar=("AX", "AY"), default=None,
                   help="PLUS recording: nominal mm/px, for a plausibility warning only (the scales are estimated)")

    from planecal.cli.temporal import add_parser as add_temporal

    add_temporal(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    args = _build_parser().parse_args(argv)
    try:
        if args.command == "simulate":
            from planecal.simulate import main_simulate

            return int(main_simulate(seed=args.seed, out=args.out, config=args.config, force=args.force) or 0)
        if args.command == "calibrate":
            from planecal.cli.calibrate import main_calibrate
            from planecal.cli.calibrate_plus import is_plus_file, main_calibrate_plus

            if is_plus_file(args.dataset):
                return int(main_calibrate_plus(args) or 0)
            if args.transform or args.nominal_spacing:
                from planecal.errors import DatasetError

                raise DatasetError(f"{args.dataset}: --transform and --nominal-spacing are for a PLUS recording "
                                   "(.mha, .igs.mha, .nrrd); a dataset folder names them in its dataset.yaml")

            return int(main_calibrate(args) or 0)
        if args.command == "temporal":
            from planecal.cli.temporal import main_temporal

            return int(main_temporal(args) or 0)
    except PlanecalError as exc:
        print(f"planecal {args.command}: error: {exc}", file=sys.stderr)
        return 2
    return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
