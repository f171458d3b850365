"""Checkerboard detection (section ``tracking`` of ``python -m planecal.bench``).

On held-out simulated sessions (``--tracking-seeds``, default 5 and 11; the suite's sessions are
seeds 0-3 and 7; 1384 x 1032 camera images), for the probe board of every camera frame (70 a
session) and the calibration board of every intrinsics image (20): CPU ms per image of
:func:`planecal.tracking.board.find_board` as it runs (the half-size search first) and with the
full-size search only, and each one's corners against the truth (the simulator's board pose
projected with its true intrinsics and distortion): boards missed, boards found wrong (a corner
more than 2 px off) and the median and 95th percentile of a board's largest corner error.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np


def truth_corners(gt: dict, camera_from_board, board) -> np.ndarray:
    """A board's true inner corners, shape (rows*columns, 2), in canonical order: its pose
    ``camera_from_board`` (4, 4) projected with the true intrinsics and distortion of a simulated
    session's ``ground_truth.yaml`` (``gt``)."""
    import cv2

    s = board.square_mm
    obj = np.array([[j * s, i * s, 0.0] for i in range(board.rows) for j in range(board.columns)])
    T = np.asarray(camera_from_board, float)
    uv, _ = cv2.projectPoints(obj, cv2.Rodrigues(T[:3, :3])[0], T[:3, 3], np.array(gt["camera"]["matrix"]),
                              np.array(gt["camera"]["distortion"]))
    return uv.reshape(-1, 2)


def board_views(folder) -> list:
    """``(image path, board, true corners (N, 2), kind)`` of every board view of a simulated
    session: the probe board of each camera frame (kind ``"probe"``) and the calibration board of
    each intrinsics image (``"intrinsics"``)."""
    from planecal.dataset import load, load_ground_truth

    ds, gt = load(folder), load_ground_truth(folder)
    views = []
    seqs = [(ds.sequences[k].frames, gt["sequences"][k]["frames"]) for k in ds.sequences]
    if ds.validation is not None:
        seqs.append((ds.validation.frames, gt["validation"]["frames"]))
    for frames, truth in seqs:
        pose = {f["id"]: f["camera_from_marker"] for f in truth}
        views += [(f.camera, ds.markers["probe"], truth_corners(gt, pose[f.id], ds.markers["probe"]), "probe")
                  for f in frames]
    cam = ds.camera
    views += [(p, cam.calibration_board, truth_corners(gt, T, cam.calibration_board), "intrinsics")
              for p, T in zip(cam.calibration_images, gt["intrinsics"]["camera_from_board"])]
    return views


def detection_stats(views, *, half_size: bool = True) -> dict:
    """CPU ms per view and the corners against the truth, for each kind of view (see the module)."""
    import cv2

    from planecal.tracking import board as board_module

    saved = board_module.COARSE_MIN_SIDE_PX
    board_module.COARSE_MIN_SIDE_PX = saved if half_size else np.inf
    out: dict = {}
    try:
        for path, board, truth, kind in views:
            image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
            t0 = time.process_time()
            corners, _ = board_module.find_board(image, board)
            row = out.setdefault(kind, {"cpu_s": 0.0, "errors": []})
            row["cpu_s"] += time.process_time() - t0
            row["errors"].append(np.inf if corners is None else float(np.linalg.norm(corners - truth, axis=1).max()))
    finally:
        board_module.COARSE_MIN_SIDE_PX = saved
    for row in out.values():
        e = np.array(row.pop("errors"))
        found = e[np.isfinite(e)]
        right = found[found <= 2.0]
        row.update(views=len(e), ms_per_view=1e3 * row.pop("cpu_s") / len(e), missed=int(np.sum(~np.isfinite(e))),
                   wrong=int(np.sum(found > 2.0)), median_px=float(np.median(right)), p95_px=float(np.percentile(right, 95)))
    return out


def print_tracking(a) -> None:
    import cv2

    from planecal.simulate import simulate_session

    cv2.setNumThreads(1)
    views = []
    for seed in a.tracking_seeds:
        folder = Path(a.sweep_cache) / f"tracking_seed{seed}"
        if not (folder / "dataset.yaml").is_file():
            print(f"simulating the session of seed {seed} into {folder} (once) ...", flush=True)
            simulate_session(folder, seed=seed, force=True)
        views += board_views(folder)
    print(f"checkerboard detection, sessions of seeds {', '.join(map(str, a.tracking_seeds))} (CPU ms per image; "
          "largest corner error per board against the truth):")
    for half_size, what in ((True, "half-size search first"), (False, "full-size search only")):
        for kind, r in detection_stats(views, half_size=half_size).items():
            print(f"  {what:24s} {kind:10s} {r['views']:4d} boards: {r['ms_per_view']:6.1f} ms; missed {r['missed']}, "
                  f"wrong {r['wrong']}; error median {r['median_px']:.4f} px, p95 {r['p95_px']:.4f} px", flush=True)
