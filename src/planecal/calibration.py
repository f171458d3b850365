"""The 8-DOF ultrasound calibration ``marker_from_image``.

A pixel ``(u, v)`` (column, row; origin at the centre of the top-left pixel) of the
ultrasound image maps to the tracking-sensor (marker) frame as

    X_marker = R @ (ax*u, ay*v, 0) + t  =  H @ (u, v) + t,   H = [ax*r1, ay*r2],

with ``R`` a rotation (probe frame -> marker frame), ``t`` in mm and the pixel scales
``ax, ay > 0`` in mm per pixel (docs/conventions.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_ORTHO_TOL = 1e-6

#: Names of the 8 parameters in the order of :meth:`Calibration.params` (the rotation vector
#: about the marker axes, rad; the translation, mm; the two pixel scales, mm/px).
PARAM_NAMES = ("rx", "ry", "rz", "tx", "ty", "tz", "ax", "ay")


@dataclass(frozen=True, init=False)
class Calibration:
    """Rotation, translation and pixel scales mapping image pixels to the marker frame.

    Parameters
    ----------
    rotation : array_like, shape (3, 3)
        ``R``, the probe (scan-plane) frame's axes in the marker frame. Must be a proper
        rotation (orthonormal, det +1) to within 1e-6.
    translation : array_like, shape (3,)
        ``t``, the image origin (pixel (0, 0)) in the marker frame, mm.
    scale : array_like, shape (2,)
        ``(ax, ay)``, mm per pixel along image columns and rows; both > 0 and finite.

    Raises
    ------
    ValueError
        If a shape is wrong, a value is not finite, a scale is not positive, or the
        rotation is not orthonormal with determinant +1.
    """

    rotation: np.ndarray
    translation: np.ndarray
    scale: np.ndarray

    def __init__(self, rotation, translation, scale):
        R = np.array(rotation, dtype=float)
        t = np.array(translation, dtype=float)
        s = np.array(scale, dtype=float)
        if R.shape != (3, 3):
            raise ValueError(f"Calibration: rotation must have shape (3, 3), got {R.shape}")
        if t.shape != (3,):
            raise ValueError(f"Calibration: translation must have shape (3,), got {t.shape}")
        if s.shape != (2,):
            raise ValueError(f"Calibration: scale must have shape (2,) = (ax, ay), got {s.shape}")
        for name, arr in (("rotation", R), ("translation", t), ("scale", s)):
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"Calibration: {name} contains non-finite values: {arr.tolist()}")
        if np.any(s <= 0):
            raise ValueError(f"Calibration: scale (ax, ay) must be > 0 mm/px, got {s.tolist()}")
        err = np.abs(R.T @ R - np.eye(3)).max()
        if err > _ORTHO_TOL:
            raise ValueError(
                f"Calibration: rotation is not orthonormal (max |R^T R - I| = {err:.2e} > {_ORTHO_TOL:g})"
            )
        det = np.linalg.det(R)
        if det < 0:
            raise ValueError(f"Calibration: rotation has determinant {det:.6f}; a reflection is not a rotation")
        for name, arr in (("rotation", R), ("translation", t), ("scale", s)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_h(cls, h1, h2, t) -> Calibration:
        """From the columns ``h1 = ax*r1``, ``h2 = ay*r2`` of ``H`` and ``t``.

        ``h1`` and ``h2`` must be orthogonal to within the rotation tolerance.
        """
        h1 = np.asarray(h1, dtype=float)
        h2 = np.asarray(h2, dtype=float)
        ax, ay = np.linalg.norm(h1), np.linalg.norm(h2)
        r1, r2 = h1 / ax, h2 / ay
        R = np.column_stack([r1, r2, np.cross(r1, r2)])
        return cls(R, t, (ax, ay))

    @classmethod
    def from_matrix(cls, matrix) -> Calibration:
        """From a (4, 4) ``marker_from_image`` matrix (columns ax*r1, ay*r2, r3, t)."""
        M = np.asarray(matrix, dtype=float)
        if M.shape != (4, 4):
            raise ValueError(f"Calibration.from_matrix: expected shape (4, 4), got {M.shape}")
        ax, ay = np.linalg.norm(M[:3, 0]), np.linalg.norm(M[:3, 1])
        R = np.column_stack([M[:3, 0] / ax, M[:3, 1] / ay, M[:3, 2] / np.linalg.norm(M[:3, 2])])
        return cls(R, M[:3, 3], (ax, ay))

    @classmethod
    def from_params(cls, params) -> Calibration:
        """From the 8-vector ``(rotvec (3), t (3), ax, ay)`` used by the refiner."""
        from planecal.geometry import rotvec_to_matrix

        p = np.asarray(params, dtype=float)
        if p.shape != (8,):
            raise ValueError(f"Calibration.from_params: expected shape (8,), got {p.shape}")
        return cls(rotvec_to_matrix(p[:3]), p[3:6], p[6:8])

    # ------------------------------------------------------------------ views
    @property
    def h(self) -> np.ndarray:
        """``H = [ax*r1, ay*r2]``, shape (3, 2)."""
        return self.rotation[:, :2] * self.scale

    @property
    def matrix(self) -> np.ndarray:
        """(4, 4) ``marker_from_image``: columns ``ax*r1, ay*r2, r1 x r2, t``."""
        M = np.eye(4)
        M[:3, :2] = self.h
        M[:3, 2] = self.rotation[:, 2]
        M[:3, 3] = self.translation
        return M

    @property
    def marker_from_probe(self) -> np.ndarray:
        """(4, 4) rigid part ``[R t]``: probe frame (scan plane z = 0, mm) -> marker."""
        M = np.eye(4)
        M[:3, :3] = self.rotation
        M[:3, 3] = self.translation
        return M

    def params(self) -> np.ndarray:
        """The 8-vector ``(rotvec, t, ax, ay)``."""
        from planecal.geometry import matrix_to_rotvec

        return np.concatenate([matrix_to_rotvec(self.rotation), self.translation, self.scale])

    def with_scale(self, scale) -> Calibration:
        """The same rigid part with other pixel scales (e.g. a speed-of-sound correction)."""
        return Calibration(self.rotation, self.translation, scale)

    # ------------------------------------------------------------------ maps
    def image_to_marker(self, uv) -> np.ndarray:
        """Map pixels (..., 2) to marker-frame points (..., 3), mm."""
        uv = np.asarray(uv, dtype=float)
        if uv.shape[-1] != 2:
            raise ValueError(f"image_to_marker: expected (..., 2) pixel coordinates, got shape {uv.shape}")
        return uv @ self.h.T + self.translation

    def marker_to_image(self, X) -> tuple[np.ndarray, np.ndarray]:
        """Project marker-frame points (..., 3) orthogonally onto the scan plane.

        Returns
        -------
        uv : ndarray, shape (..., 2)
            Pixel coordinates of the foot of the perpendicular on the scan plane.
        elevation : ndarray, shape (...)
            Signed distance of each point from the scan plane, mm (along ``r1 x r2``).
        """
        X = np.asarray(X, dtype=float)
        local = (X - self.translation) @ self.rotation  # probe-frame coordinates, mm
        return local[..., :2] / self.scale, local[..., 2]

    def plane_to_image_line(self, planes) -> np.ndarray:
        """Image lines (..., 3), normalised, where marker-frame planes (..., 4) cut the scan plane.

        With ``n' = R^T n`` and ``d' = n.t + d`` the plane in the probe frame, the line is
        ``(ax n'x, ay n'y, d')`` (docs/conventions.md, erratum to eq. 16). A plane parallel to the scan
        plane gives a line with ``a = b = 0`` and is returned as NaN.
        """
        P = np.asarray(planes, dtype=float)
        if P.shape[-1] != 4:
            raise ValueError(f"plane_to_image_line: expected (..., 4) planes, got shape {P.shape}")
        n, d = P[..., :3], P[..., 3]
        raw = np.concatenate([n @ self.h, (n @ self.translation + d)[..., None]], axis=-1)
        norm = np.linalg.norm(raw[..., :2], axis=-1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(norm > 1e-12 * (1.0 + np.abs(raw[..., 2:3])), raw / norm, np.nan)

    # ------------------------------------------------------------------ misc
    def to_dict(self) -> dict:
        """JSON-ready dict: ``rotation``, ``translation``, ``scale``, ``matrix``."""
        return {
            "rotation": self.rotation.tolist(),
            "translation": self.translation.tolist(),
            "scale": self.scale.tolist(),
            "matrix": self.matrix.tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict) -> Calibration:
        """Inverse of :meth:`to_dict` (reads ``rotation``, ``translation``, ``scale``)."""
        return cls(d["rotation"], d["translation"], d["scale"])

    def __eq__(self, other):
        if not isinstance(other, Calibration):
            return NotImplemented
        return (
            np.array_equal(self.rotation, other.rotation)
            and np.array_equal(self.translation, other.translation)
            and np.array_equal(self.scale, other.scale)
        )

    def __hash__(self):
        return hash((self.rotation.tobytes(), self.translation.tobytes(), self.scale.tobytes()))

    def __repr__(self) -> str:
        from planecal.geometry import matrix_to_rotvec

        deg = np.degrees(matrix_to_rotvec(self.rotation))
        return (
            f"Calibration(rotvec_deg={np.round(deg, 4).tolist()}, "
            f"translation_mm={np.round(self.translation, 4).tolist()}, "
            f"scale_mm_per_px={np.round(self.scale, 6).tolist()})"
        )
