"""Diagnostics of the plane-echo detector on a dataset folder or a PLUS sequence file.

Usage::

    python tools/segmentation_diagnostics.py data/sim_default [--sequence single_plane]
        [--mask] [--out /tmp/seg_diag] [--option max_candidates=8 ...]
    python tools/segmentation_diagnostics.py recording.igs.mha [--out /tmp/seg_diag]

Prints candidates per frame and CPU time per frame; with a ``ground_truth.yaml`` beside the
dataset (simulated sessions) also the fraction of frames with a candidate within 2 px RMS
of a true plane line, the per-plane recall and the wrong candidates per frame. With ``--out``
writes one overlay PNG per frame (best candidate green, others red/blue/magenta, the sub-pixel
points in yellow). Not a pipeline step: the ground truth is read here, never by the detector.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

COLOURS = [(0, 255, 0), (0, 0, 255), (255, 0, 0), (255, 0, 255)]


def _overlay(img, cands, path):
    import cv2

    out = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    for i, c in enumerate(cands):
        col = COLOURS[min(i, len(COLOURS) - 1)]
        for u, v in np.rint(c.points).astype(int):
            if 0 <= v < img.shape[0] and 0 <= u < img.shape[1]:
                out[v, u] = (0, 255, 255)
        s = np.rint(c.segment).astype(int)
        cv2.line(out, tuple(map(int, s[0])), tuple(map(int, s[1])), col, 1, cv2.LINE_AA)
    cv2.imwrite(str(path), out)


def _rms(line, pts):
    line = np.asarray(line, float)
    return float(np.sqrt(np.mean((pts @ line[:2] + line[2]) ** 2)))


def _frames_from_dataset(root: Path, sequence: str, use_mask: bool):
    import yaml

    from planecal.io.images import read_image

    ds = yaml.safe_load((root / "dataset.yaml").read_text())
    mask = None
    if use_mask and ds.get("ultrasound", {}).get("mask"):
        mask = read_image(root / ds["ultrasound"]["mask"]) > 0
    gt_path = root / "ground_truth.yaml"
    truth = {}
    if gt_path.is_file():
        gt = yaml.safe_load(gt_path.read_text())
        truth = {f["id"]: f for f in gt.get("sequences", {}).get(sequence, {}).get("frames", [])}
    seq = ds["sequences"][sequence]
    if "plus" in seq:
        from planecal.io.plus import read_sequence

        s = read_sequence(root / seq["plus"]["file"])
        for k, img in enumerate(s.images):
            yield k, img, mask, None
        return
    for fr in seq["frames"]:
        yield fr["id"], read_image(root / fr["ultrasound"]), mask, truth.get(fr["id"])


def _frames_from_plus(path: Path):
    from planecal.io.plus import read_sequence

    s = read_sequence(path)
    for k, img in enumerate(s.images):
        yield k, img, None, None


def _parse_option(text):
    key, _, val = text.partition("=")
    for conv in (int, float):
        try:
            return key, conv(val)
        except ValueError:
            pass
    if val.startswith("(") or val.startswith("["):
        return key, tuple(float(x) for x in val.strip("()[]").split(",") if x.strip())
    return key, val


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("source", help="dataset folder (with dataset.yaml) or a PLUS .mha/.nrrd file")
    ap.add_argument("--sequence", default="single_plane")
    ap.add_argument("--mask", action="store_true", help="pass the dataset's fan mask to the detector")
    ap.add_argument("--out", default=None, help="folder for overlay PNGs")
    ap.add_argument("--option", action="append", default=[], help="detector option NAME=VALUE")
    ap.add_argument("--tol-px", type=float, default=2.0, help="RMS tolerance for a correct candidate")
    args = ap.parse_args(argv)

    from planecal.segmentation import detect_segments

    options = dict(_parse_option(o) for o in args.option)
    src = Path(args.source)
    frames = _frames_from_dataset(src, args.sequence, args.mask) if src.is_dir() else _frames_from_plus(src)
    out = Path(args.out) if args.out else None
    if out:
        out.mkdir(parents=True, exist_ok=True)
    n = vis = hit = first = pl_vis = pl_hit = 0
    n_cands, wrong, times = [], [], []
    for fid, img, mask, truth in frames:
        t0 = time.process_time()
        cands = detect_segments(img, mask, **options)
        times.append(time.process_time() - t0)
        n += 1
        n_cands.append(len(cands))
        line_txt = ""
        if truth is not None:
            lines = [np.asarray(l, float) for l in truth.get("lines", []) if l is not None]
            rms = [min((_rms(l, c.points) for l in lines), default=np.inf) for c in cands]
            good = [r <= args.tol_px for r in rms]
            wrong.append(len(cands) - sum(good))
            if lines:
                vis += 1
                hit += any(good)
                first += bool(good) and good[0]
            for l, echo in zip(truth.get("lines", []), truth.get("echo", [None] * 99)):
                if l is None or not echo or len(echo) < 2:
                    continue
                pl_vis += 1
                pl_hit += any(_rms(l, c.points) <= args.tol_px for c in cands)
            line_txt = " rms " + ", ".join(f"{r:.2f}" for r in rms)
            if lines and not any(good):
                line_txt += "  MISS"
        print(f"frame {fid}: {len(cands)} candidate(s), scores "
              + ", ".join(f"{c.score:.0f}" for c in cands) + line_txt)
        if out:
            _overlay(img, cands, out / f"{args.sequence}_{fid:04d}.png")
    if n == 0:
        print("no frames")
        return 1
    print(f"\n{n} frames: {np.mean(n_cands):.2f} candidates/frame, "
          f"{1e3 * np.mean(times):.1f} ms/frame CPU (median {1e3 * np.median(times):.1f}, max {1e3 * np.max(times):.1f})")
    if vis:
        print(f"frames with a candidate within {args.tol_px} px RMS of a true line: {hit}/{vis} "
              f"({100 * hit / vis:.1f} %), ranked first {first}/{vis}; wrong candidates/frame "
              f"{np.mean(wrong):.2f}; per plane with an echo: {pl_hit}/{pl_vis}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
