"""scikit-image against planecal's hand-written wire-blob and ridge filters, measured.

Usage (needs scikit-image, which planecal itself does not use: ``pip install -e ".[compare]"``)::

    python tools/skimage_comparison.py data/sim_default [--real data/plus-single-wall/SingleWallCalibrationTest.mha]

Wire blobs (validation frames of a simulated dataset, against ``ground_truth.yaml``):

- ``planecal``: :func:`planecal.wires.detect_blobs` (scale-normalised LoG, per-depth-band
  noise normalisation, sub-pixel quadratic peak);
- ``blob_log t=...``: ``skimage.feature.blob_log`` on the same decompressed, median-filled
  image scaled by its robust spread, same scales, thresholds swept, the same sub-pixel
  refinement of each blob on the LoG response at its scale.

Figures: recall of the true wire crossings (a blob within 3 px), blobs per frame, wire
crossings matched after :func:`planecal.wires.register_wires`, wrong assignments, centre
error of the matched ones (px), CPU ms per frame; on the real recording (a wire-free plane),
blobs per frame, each one spurious.

Ridge filter (calibration frames of the simulated dataset, and the real PLUS recording):
the Hessian of :func:`planecal.segmentation.enhance.ridge_points` from OpenCV (anisotropic
Gaussian, 3x3 second differences) against ``skimage.feature.hessian_matrix`` (Gaussian
derivatives, the same anisotropic sigma); everything else in the detector unchanged. Figures:
frames with a candidate within 2 px RMS of a true plane line (simulation) or of the simple
per-column reference line (real, as in ``tests/test_segmentation_real.py``), candidates
ranked first, RMS of the best good candidate, CPU ms per frame.

An evaluation tool: the ground truth is read here only.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


# --------------------------------------------------------------------------- blobs
def blobs_skimage(image, mask, threshold, decompress_db=50.0, sigmas=None):
    """Blobs by ``skimage.feature.blob_log``, refined as planecal refines its own."""
    from scipy import ndimage as ndi
    from skimage.feature import blob_log

    from planecal.segmentation.enhance import robust_std
    from planecal.wires.detect import Blobs, _peak_subpixel

    if sigmas is None:
        sigmas = np.geomspace(1.5, 8.0, 8)
    img = np.asarray(image, float)
    valid = np.ones(img.shape, bool) if mask is None else np.asarray(mask) != 0
    img = np.exp(img * (decompress_db / 255.0 / 20.0 * np.log(10.0)))
    fill = np.median(img[valid])
    work = np.where(valid, img, fill) - fill
    work = work / robust_std(work[valid])
    found = blob_log(work, min_sigma=sigmas[0], max_sigma=sigmas[-1], num_sigma=len(sigmas), log_scale=True,
                     threshold=threshold, overlap=0.5, exclude_border=1)
    inner = ndi.binary_erosion(valid, iterations=int(np.ceil(2 * sigmas[-1]))) if mask is not None else valid
    out = []
    for r, c, s in found:
        r, c = int(r), int(c)
        if not inner[r, c]:
            continue
        resp = -(s**2) * ndi.gaussian_laplace(work, s)
        u, v = _peak_subpixel(resp, c, r)
        out.append((u, v, float(resp[r, c]), float(s)))
    out.sort(key=lambda x: -x[2])
    out = out[:50]
    if not out:
        return Blobs(np.zeros((0, 2)), np.zeros(0), np.zeros(0))
    a = np.array(out)
    return Blobs(a[:, :2], a[:, 2], a[:, 3])


def blob_figures(ds, gt, detector):
    from planecal.io.images import read_image
    from planecal.wires import register_wires

    mask = read_image(ds.ultrasound.mask) if ds.ultrasound.mask else None
    wires = ds.phantoms[ds.validation.phantom].wires
    truth = {f["id"]: {str(w["id"]): np.asarray(w["uv"], float) for w in f["wires"]} for f in gt["validation"]["frames"]}
    present = recalled = matched = wrong = n_blobs = 0
    errs, times = [], []
    for frame in ds.validation.frames:
        img = read_image(frame.ultrasound)
        t0 = time.process_time()
        b = detector(img, mask)
        times.append(time.process_time() - t0)
        t = truth.get(frame.id, {})
        present += len(t)
        n_blobs += len(b.uv)
        for uv in t.values():
            recalled += bool(len(b.uv)) and float(np.min(np.linalg.norm(b.uv - uv, axis=1))) <= 3.0
        reg = register_wires(b, wires, ds.ultrasound.nominal_spacing_mm)
        for wid, uv in reg.matches:
            e = np.linalg.norm(uv - t[str(wid)]) if str(wid) in t else np.inf
            matched += 1
            if e > 3.0:
                wrong += 1
            else:
                errs.append(e)
    errs = np.asarray(errs)
    n = len(ds.validation.frames)
    return {"recall": recalled / max(present, 1), "blobs_per_frame": n_blobs / n, "matched": matched, "present": present,
            "wrong": wrong, "err_median_px": float(np.median(errs)) if errs.size else np.nan,
            "err_p95_px": float(np.percentile(errs, 95)) if errs.size else np.nan, "ms_per_frame": 1e3 * float(np.mean(times))}


# --------------------------------------------------------------------------- ridges
def hessian_skimage(f, sigma_v, sigma_u):
    import cv2
    from skimage.feature import hessian_matrix

    g = cv2.GaussianBlur(f, (0, 0), sigmaX=sigma_u, sigmaY=sigma_v, borderType=cv2.BORDER_REFLECT)
    h_vv, h_uv, h_uu = hessian_matrix(f, sigma=(sigma_v, sigma_u), mode="reflect", order="rc", use_gaussian_derivatives=True)
    return g, h_uu.astype(np.float32), h_vv.astype(np.float32), h_uv.astype(np.float32)


def _rms(line, pts):
    line = np.asarray(line, float)
    return float(np.sqrt(np.mean((np.asarray(pts) @ line[:2] + line[2]) ** 2)))


def ridge_figures_sim(ds, gt):
    from planecal.io.images import read_image
    from planecal.segmentation import detect_segments

    mask = read_image(ds.ultrasound.mask) > 0 if ds.ultrasound.mask else None
    vis = hit = first = 0
    best_rms, times = [], []
    for name, seq in ds.sequences.items():
        truth = {f["id"]: f for f in gt["sequences"][name]["frames"]}
        for fr in seq.frames:
            img = read_image(fr.ultrasound)
            t0 = time.process_time()
            cands = detect_segments(img, mask)
            times.append(time.process_time() - t0)
            lines = [np.asarray(l, float) for l in truth[fr.id].get("lines", []) if l is not None]
            if not lines:
                continue
            rms = [min(_rms(l, c.points) for l in lines) for c in cands]
            good = [r for r in rms if r <= 2.0]
            vis += 1
            hit += bool(good)
            first += bool(rms) and rms[0] <= 2.0
            if good:
                best_rms.append(min(good))
    return {"found": hit, "frames": vis, "first": first, "rms_median_px": float(np.median(best_rms)),
            "ms_per_frame": 1e3 * float(np.mean(times))}


def ridge_figures_real(path):
    from planecal.io.plus import read_sequence
    from planecal.segmentation import detect_segments

    spec = importlib.util.spec_from_file_location("_real", REPO / "tests" / "test_segmentation_real.py")
    real = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(real)
    seq = read_sequence(path)
    rng = np.random.default_rng(0)
    found = first = 0
    n_cands, times = [], []
    for img in seq.images:
        ref = real.reference_line(img, rng)
        t0 = time.process_time()
        cands = detect_segments(img)
        times.append(time.process_time() - t0)
        ok = [k for k, c in enumerate(cands) if real.agrees(c, ref)]
        found += bool(ok)
        first += bool(ok) and ok[0] == 0
        n_cands.append(len(cands))
    return {"found": found, "frames": len(seq.images), "first": first, "cands_per_frame": float(np.mean(n_cands)),
            "ms_per_frame": 1e3 * float(np.mean(times))}


def real_blobs(path, detector):
    from planecal.io.plus import read_sequence

    seq = read_sequence(path)
    n = [len(detector(img, None).uv) for img in seq.images]
    return float(np.mean(n))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dataset", help="simulated dataset folder (with ground_truth.yaml)")
    ap.add_argument("--real", default=str(REPO / "data" / "plus-single-wall" / "SingleWallCalibrationTest.mha"))
    ap.add_argument("--thresholds", default="2,3,4,6", help="blob_log thresholds (robust-spread units)")
    args = ap.parse_args(argv)

    import planecal.segmentation.enhance as enhance
    from planecal.dataset import load, load_ground_truth
    from planecal.wires import detect_blobs

    ds = load(args.dataset)
    gt = load_ground_truth(args.dataset)
    print("## Wire blobs (simulation truth; real: blobs per frame on a wire-free recording)\n")
    print("| detector | recall (3 px) | blobs/frame | matched/present | wrong | error median / p95 px | ms/frame | real blobs/frame |")
    print("|---|---|---|---|---|---|---|---|")
    variants = [("planecal detect_blobs", detect_blobs)]
    for t in (float(x) for x in args.thresholds.split(",")):
        variants.append((f"skimage blob_log t={t:g}", lambda img, mask, t=t: blobs_skimage(img, mask, t)))
    for name, det in variants:
        f = blob_figures(ds, gt, det)
        rb = real_blobs(args.real, det)
        print(f"| {name} | {f['recall']:.3f} | {f['blobs_per_frame']:.1f} | {f['matched']}/{f['present']} | {f['wrong']} | "
              f"{f['err_median_px']:.3f} / {f['err_p95_px']:.3f} | {f['ms_per_frame']:.0f} | {rb:.1f} |", flush=True)

    print("\n## Ridge filter Hessian (plane-echo candidates)\n")
    print("| Hessian | sim found/frames | sim ranked first | sim RMS median px | sim ms/frame | real found/frames | real first | real cands/frame | real ms/frame |")
    print("|---|---|---|---|---|---|---|---|---|")
    own = enhance.smoothed_hessian
    for name, fn in (("OpenCV Gaussian + Sobel (planecal)", own), ("skimage hessian_matrix", hessian_skimage)):
        enhance.smoothed_hessian = fn
        try:
            s = ridge_figures_sim(ds, gt)
            r = ridge_figures_real(args.real)
        finally:
            enhance.smoothed_hessian = own
        print(f"| {name} | {s['found']}/{s['frames']} | {s['first']} | {s['rms_median_px']:.3f} | {s['ms_per_frame']:.0f} | "
              f"{r['found']}/{r['frames']} | {r['first']} | {r['cands_per_frame']:.2f} | {r['ms_per_frame']:.0f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
