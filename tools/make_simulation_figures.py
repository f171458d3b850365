"""Figures of docs/simulation.md: simulated vs real ultrasound, a camera frame, artefacts.

Usage: ``python tools/make_simulation_figures.py [--seed 0] [--out docs/img]``

Writes ``sim_us_vs_real.png``, ``sim_camera.png`` and ``sim_artefacts.png``. The real frame
comes from ``data/plus-single-wall/SingleWallCalibrationTest.mha`` (a PLUS sequence metafile:
text header up to ``ElementDataFile = LOCAL``, then a zlib-compressed uint8 block), read here
with a few lines so the figure does not depend on planecal.io.plus.
"""

from __future__ import annotations

import argparse
import re
import zlib
from pathlib import Path

import cv2
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from planecal.simulate import Session  # noqa: E402
from planecal.simulate.camera_render import CameraRenderer  # noqa: E402
from planecal.simulate.ultrasound import UltrasoundSimulator  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
REAL = ROOT / "data" / "plus-single-wall" / "SingleWallCalibrationTest.mha"


def read_mha_frames(path: Path) -> np.ndarray:
    """(F, H, W) uint8 frames of a compressed PLUS .mha file."""
    raw = path.read_bytes()
    end = raw.index(b"ElementDataFile = LOCAL")
    header = raw[:end].decode("latin-1")
    w, h, f = map(int, re.search(r"DimSize = (\d+) (\d+) (\d+)", header).groups())
    data = raw[raw.index(b"\n", end) + 1 :]
    if "CompressedData = True" in header:
        data = zlib.decompress(data)
    return np.frombuffer(data, np.uint8)[: w * h * f].reshape(f, h, w)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=str(ROOT / "docs" / "img"))
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    S = Session(args.seed, {"session": {"n_intrinsics_images": 3}})
    us = UltrasoundSimulator(S.model, S.cfg)
    seq = S.poses["single_plane"]
    plain = next(i for i, p in enumerate(seq) if p.event is None)
    sim_frame = S.ultrasound_frame(us, "single_plane", plain).bmode

    # --- simulated vs real ultrasound
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.6))
    ax[0].imshow(sim_frame, cmap="gray", vmin=0, vmax=255)
    ax[0].set_title(f"simulated: curvilinear 3 MHz, water, floor plane (seed {args.seed}, frame {plain})", fontsize=9)
    if REAL.is_file():
        frames = read_mha_frames(REAL)
        k = int(np.argmax(frames.reshape(len(frames), -1).mean(1)))
        ax[1].imshow(frames[k], cmap="gray", vmin=0, vmax=255)
        ax[1].set_title(f"real: PLUS SingleWallCalibrationTest.mha, frame {k}\n(linear probe, water tank floor)", fontsize=9)
    else:
        ax[1].text(0.5, 0.5, f"{REAL} not found", ha="center")
    for a in ax:
        a.set_xticks([]), a.set_yticks([])
    fig.tight_layout()
    fig.savefig(out / "sim_us_vs_real.png", dpi=110)
    plt.close(fig)

    # --- a camera frame (probe marker) and a zoom on the board
    s = S.setup
    cam = CameraRenderer(s.K, s.dist, s.image_size, S.cfg["camera"], s.margin,
                         np.random.default_rng(S.background_seed))
    from planecal.simulate.session import _probe_handle

    cm = S.camera_from_marker("single_plane", plain)
    cp = s.camera_from_tank @ seq[plain].tank_from_probe
    img = cam.render([(s.boards["probe"], cm)], S.job_rngs("single_plane", plain)[0],
                     occluders=[(_probe_handle(S, cp), 0.12)])
    uv, _ = cv2.projectPoints(s.boards["probe"].object_points(), cv2.Rodrigues(cm[:3, :3])[0], cm[:3, 3], s.K, s.dist)
    c = uv.reshape(-1, 2).mean(0).astype(int)
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.3), gridspec_kw={"width_ratios": [1.34, 1]})
    ax[0].imshow(img, cmap="gray", vmin=0, vmax=255)
    ax[0].set_title("simulated camera frame, 1384 x 1032 (Grasshopper2-like)", fontsize=9)
    crop = img[max(c[1] - 110, 0) : c[1] + 110, max(c[0] - 150, 0) : c[0] + 150]
    ax[1].imshow(crop, cmap="gray", vmin=0, vmax=255, interpolation="nearest")
    ax[1].set_title("zoom: probe marker (blur, noise, uneven light)", fontsize=9)
    for a in ax:
        a.set_xticks([]), a.set_yticks([])
    fig.tight_layout()
    fig.savefig(out / "sim_camera.png", dpi=110)
    plt.close(fig)

    # --- artefacts and the other phantoms
    pick = {}
    for i, p in enumerate(seq):
        if p.event and p.event not in pick:
            pick[p.event] = i
    panels = [(S.ultrasound_frame(us, "single_plane", i).bmode, f"{ev} (frame {i})") for ev, i in pick.items()]
    rev = max(range(len(seq)), key=lambda i: -abs(np.degrees(np.arccos(min(1.0, abs(seq[i].tank_from_probe[2, 1]))))))
    panels.append((S.ultrasound_frame(us, "single_plane", rev).bmode, f"reverberations (frame {rev}, probe square to plane)"))
    panels.append((S.ultrasound_frame(us, "multi_plane", 0).bmode, "multi-plane phantom (frame 0)"))
    panels.append((S.ultrasound_frame(us, "validation", 0).bmode, "wire phantom in gel (validation 0)"))
    fig, ax = plt.subplots(2, 3, figsize=(12, 6.4))
    for a, (im, title) in zip(ax.ravel(), panels):
        a.imshow(im, cmap="gray", vmin=0, vmax=255)
        a.set_title(title, fontsize=9)
        a.set_xticks([]), a.set_yticks([])
    # pre-log envelope of homogeneous gel against the Rayleigh law
    fr = us.simulate(s.scenes["validation"], S.poses["validation"][0].tank_from_probe, np.random.default_rng(1),
                     homogeneous=True)
    r = us.rho_d - S.model.radius
    env = fr.envelope[40:216, (r > 30) & (r < 90)].ravel().astype(float)
    env /= np.sqrt(np.mean(env**2) / 2)  # Rayleigh scale sigma = 1
    a = ax.ravel()[len(panels)]
    a.hist(env, bins=80, density=True, color="0.6", label="simulated envelope (gel)")
    x = np.linspace(0, env.max(), 200)
    a.plot(x, x * np.exp(-x**2 / 2), "k-", label="Rayleigh")
    a.set_title(f"envelope before log: mean/std = {env.mean() / env.std():.3f} (Rayleigh: 1.913)", fontsize=9)
    a.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "sim_artefacts.png", dpi=100)
    plt.close(fig)
    print(f"wrote {out}/sim_us_vs_real.png, sim_camera.png, sim_artefacts.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
