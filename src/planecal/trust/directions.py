"""The independent directions of a calibration and their description in words."""

from __future__ import annotations

import numpy as np

from planecal.calibration import Calibration
from planecal.trust.metric import mapping_jacobian

AXES = ("lateral (u)", "axial (v)", "elevation (scan-plane normal)")


def describe_direction(cal: Calibration, p: np.ndarray, grid) -> dict:
    """A parameter direction (delta, t, ax, ay) in words: its parts and the mm each moves.

    Returns ``{"text": str, "parts": {"rotation"|"translation"|"ax"|"ay": mm}}``: the parts
    moving the mapped points by at least a quarter of the largest part are named, largest
    first (``parts``: RMS mm each part alone moves for a direction of 1 mm RMS; parts can
    partly cancel). The rotation axis and the translation direction are given in the image's
    axes (lateral u, axial v, elevation), the frame the user moves the probe in.
    """
    G = mapping_jacobian(cal, grid)
    R = cal.rotation

    def rms(sel):
        q = np.zeros(8)
        q[sel] = p[sel]
        return float(np.sqrt(np.mean(np.sum((G @ q) ** 2, axis=1))))

    parts = {"rotation": rms(slice(0, 3)), "translation": rms(slice(3, 6)), "ax": rms(6), "ay": rms(7)}
    big = max(parts.values()) or 1.0
    words = []
    for name, mm in sorted(parts.items(), key=lambda kv: -kv[1]):
        if mm < 0.25 * big:
            continue
        if name in ("rotation", "translation"):
            v = R.T @ (p[0:3] if name == "rotation" else p[3:6])
            v = v / (np.linalg.norm(v) or 1.0)
            main = [f"{abs(c):.2f} {AXES[i].split(' ')[0]}" for i, c in enumerate(v) if abs(c) >= 0.3]
            k = int(np.argmax(np.abs(v)))
            where = f"the {AXES[k]} axis" if abs(v[k]) > 0.9 else "(" + ", ".join(main) + ")"
            words.append(f"{name} {'about' if name == 'rotation' else 'along'} {where}")
        else:
            words.append(f"scale {name} ({'lateral' if name == 'ax' else 'axial'} pixel spacing)")
    return {"text": " with ".join(words), "parts": {k: round(v, 6) for k, v in parts.items()}}


def directions(info: np.ndarray, metric: np.ndarray):
    """Generalised eigen-directions of an information matrix in the mapped-point metric.

    Parameters
    ----------
    info : (8, 8)
        Information matrix (inverse covariance) over (delta, t, ax, ay).
    metric : (8, 8)
        :func:`mapping_metric`.

    Returns
    -------
    std_mm : (8,)
        RMS mapped-point standard deviation along each direction, largest first (inf when
        the information matrix is singular along it).
    vectors : (8, 8)
        Columns: the directions in parameter space, scaled to 1 mm RMS displacement.
    """
    L = np.linalg.cholesky(metric)
    Li = np.linalg.inv(L)
    A = Li @ info @ Li.T
    A = 0.5 * (A + A.T)
    mu, W = np.linalg.eigh(A)  # ascending: the worst-determined first
    tiny = 1e-12 * max(abs(mu[-1]), 1e-300)
    std = np.where(mu > tiny, 1.0 / np.sqrt(np.maximum(mu, tiny)), np.inf)
    return std, Li.T @ W
