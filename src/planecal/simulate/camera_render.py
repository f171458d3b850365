"""Rendering camera images of checkerboards: ray casting through the lens model.

Each pixel's ray is found by inverting the lens distortion (once per session); rays are
intersected with the board plane, and the board texture is evaluated there with an exact
box filter over the pixel's footprint (anti-aliasing). The radiance image (board albedo x
illumination, over a cluttered static background) is blurred by the optics, then converted
to electrons with shot and read noise, and quantised to 8 bits.
"""

from __future__ import annotations

import functools

import cv2
import numpy as np

from planecal.dataset import Board

__all__ = ["CameraRenderer", "undistort_to_convergence"]

_BLACK, _WHITE = 0.05, 0.86  # albedo of the printed squares and of the paper


def _tri_integral(x: np.ndarray, s: float) -> np.ndarray:
    """Integral from 0 of the square wave (+1 on [0, s), -1 on [s, 2s), period 2s)."""
    u = np.mod(x / s, 2.0)
    return s * np.where(u < 1.0, u, 2.0 - u)


def _filtered_square(x: np.ndarray, w: np.ndarray, s: float) -> np.ndarray:
    """The square wave box-filtered over width ``w`` (>0) around ``x``: values in [-1, 1]."""
    w = np.maximum(w, 1e-6 * s)
    return (_tri_integral(x + w / 2, s) - _tri_integral(x - w / 2, s)) / w


def undistort_to_convergence(pts: np.ndarray, K: np.ndarray, dist: np.ndarray, max_iter: int = 40,
                             eps: float = 1e-13) -> np.ndarray:
    """Normalised ray coordinates ``(N, 1, 2)`` of pixel positions ``pts`` ``(N, 1, 2)``.

    Iterates the distortion inversion until it converges (``max_iter`` iterations or a step
    below ``eps``), not OpenCV's default of 5 fixed iterations. OpenCV 4 offers this as ``undistortPointsIter``; OpenCV 5
    dropped that name and takes ``criteria=`` in ``undistortPoints`` (which OpenCV 4 refuses).
    """
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, max_iter, eps)
    if hasattr(cv2, "undistortPointsIter"):  # OpenCV 4.x
        return cv2.undistortPointsIter(pts, K, dist, None, None, criteria)
    return cv2.undistortPoints(pts, K, dist, criteria=criteria)


@functools.lru_cache(maxsize=2)
def _pixel_rays(K: bytes, dist: bytes, w: int, h: int) -> np.ndarray:
    """Normalised ``(x/z, y/z)`` of each pixel's ray, (h, w, 2), read-only. Kept per process (the
    iterated undistortion of a megapixel grid is most of a small session's set-up, and every
    session of one camera needs the same grid)."""
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    pts = np.stack([u.ravel(), v.ravel()], 1).reshape(-1, 1, 2)
    und = undistort_to_convergence(pts, np.frombuffer(K).reshape(3, 3), np.frombuffer(dist))
    rays = und.reshape(h, w, 2)
    rays.flags.writeable = False
    return rays


class CameraRenderer:
    """Renders the stationary camera's images.

    Parameters
    ----------
    K : ndarray (3, 3)
    dist : ndarray (5,)
        OpenCV distortion coefficients.
    image_size : (int, int)
        (width, height).
    cfg : dict
        The ``camera`` section of the simulation config.
    margin_squares : float
        White border of every board, in squares.
    background_rng : numpy.random.Generator
        Draws the static clutter once.
    """

    def __init__(self, K, dist, image_size, cfg: dict, margin_squares: float, background_rng: np.random.Generator):
        self.K, self.dist = np.asarray(K, float), np.asarray(dist, float)
        self.w, self.h = image_size
        self.cfg = cfg
        self.margin = margin_squares
        self.rays = _pixel_rays(self.K.tobytes(), self.dist.tobytes(), self.w, self.h)
        self.background = self._background(background_rng)
        yy, xx = np.mgrid[0 : self.h, 0 : self.w].astype(np.float32)
        r2 = ((xx - self.w / 2) ** 2 + (yy - self.h / 2) ** 2) / ((self.w / 2) ** 2 + (self.h / 2) ** 2)
        self.vignette = (1.0 - cfg["vignetting"] * r2**1.5).astype(np.float32)
        self.xn = (xx / self.w - 0.5).astype(np.float32)
        self.yn = (yy / self.h - 0.5).astype(np.float32)

    # ------------------------------------------------------------------ background
    def _background(self, rng: np.random.Generator) -> np.ndarray:
        """A static, cluttered lab scene (albedo in [0, 1]), float32 (H, W)."""
        w, h = self.w, self.h
        img = np.full((h, w), 0.35, np.float32)
        # large shapes: table, tank rim, walls, equipment
        for _ in range(28):
            g = float(rng.uniform(0.08, 0.75))
            kind = rng.integers(0, 3)
            c = (int(rng.uniform(0, w)), int(rng.uniform(0, h)))
            if kind == 0:
                p2 = (int(c[0] + rng.uniform(-500, 500)), int(c[1] + rng.uniform(-400, 400)))
                cv2.rectangle(img, c, p2, g, -1, cv2.LINE_AA)
            elif kind == 1:
                axes = (int(rng.uniform(20, 250)), int(rng.uniform(20, 200)))
                cv2.ellipse(img, c, axes, float(rng.uniform(0, 180)), 0, 360, g, -1, cv2.LINE_AA)
            else:
                p2 = (int(c[0] + rng.uniform(-900, 900)), int(c[1] + rng.uniform(-700, 700)))
                cv2.line(img, c, p2, g, int(rng.integers(2, 14)), cv2.LINE_AA)
        # small high-contrast clutter: cables, labels, screws
        for _ in range(120):
            g = float(rng.uniform(0.0, 0.95))
            c = (int(rng.uniform(0, w)), int(rng.uniform(0, h)))
            p2 = (int(c[0] + rng.uniform(-60, 60)), int(c[1] + rng.uniform(-60, 60)))
            if rng.random() < 0.5:
                cv2.line(img, c, p2, g, int(rng.integers(1, 4)), cv2.LINE_AA)
            else:
                cv2.rectangle(img, c, p2, g, -1, cv2.LINE_AA)
        # fine texture (wood grain / fabric) and smooth shading
        tex = rng.normal(0, 1, (h // 8 + 1, w // 8 + 1)).astype(np.float32)
        tex = cv2.resize(cv2.GaussianBlur(tex, (0, 0), 1.5), (w, h), interpolation=cv2.INTER_CUBIC)
        img = img * (1.0 + 0.08 * tex)
        return cv2.GaussianBlur(np.clip(img, 0, 1), (0, 0), 1.2)

    # ------------------------------------------------------------------ boards
    def _project_bbox(self, pts_cam: np.ndarray, pad: int = 6):
        uv, _ = cv2.projectPoints(pts_cam, np.zeros(3), np.zeros(3), self.K, self.dist)
        uv = uv.reshape(-1, 2)
        u0, v0 = np.floor(uv.min(0)).astype(int) - pad
        u1, v1 = np.ceil(uv.max(0)).astype(int) + pad
        return max(u0, 0), max(v0, 0), min(u1, self.w - 1), min(v1, self.h - 1)

    def _draw_board(self, radiance: np.ndarray, board: Board, camera_from_marker: np.ndarray, shade: float):
        s = board.square_mm
        m = self.margin * s
        x0, y0 = -s - m, -s - m
        x1, y1 = board.columns * s + m, board.rows * s + m
        R, t = camera_from_marker[:3, :3], camera_from_marker[:3, 3]
        corners = np.array([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0]]) @ R.T + t
        u0, v0, u1, v1 = self._project_bbox(corners)
        if u1 <= u0 or v1 <= v0:
            return
        ray = self.rays[v0 : v1 + 1, u0 : u1 + 1]
        d = np.concatenate([ray, np.ones(ray.shape[:2] + (1,))], axis=2)
        n = R[:, 2]
        lam = (n @ t) / (d @ n)
        X = lam[..., None] * d - t
        bx = X @ R[:, 0]
        by = X @ R[:, 1]
        # pixel footprint in board mm (box filter widths)
        gx_u, gx_v = np.gradient(bx, axis=1), np.gradient(bx, axis=0)
        gy_u, gy_v = np.gradient(by, axis=1), np.gradient(by, axis=0)
        wx = np.abs(gx_u) + np.abs(gx_v)
        wy = np.abs(gy_u) + np.abs(gy_v)
        qx = _filtered_square(bx, wx, s)
        qy = _filtered_square(by, wy, s)
        # inside the squares area: checker; in the margin: white paper
        def cover(val, lo, hi, wv):
            a = np.clip((val - lo) / wv + 0.5, 0, 1)
            b = np.clip((hi - val) / wv + 0.5, 0, 1)
            return a * b
        in_sq = cover(bx, -s, board.columns * s, wx) * cover(by, -s, board.rows * s, wy)
        in_board = cover(bx, x0, x1, wx) * cover(by, y0, y1, wy) * (lam > 0)
        checker = 0.5 - 0.5 * qx * qy  # 1 white, 0 black; black where floor(x/s)+floor(y/s) is even
        albedo = _WHITE + in_sq * (checker - 1.0) * (_WHITE - _BLACK)
        patch = radiance[v0 : v1 + 1, u0 : u1 + 1]
        patch[:] = patch * (1 - in_board) + in_board * albedo * shade

    def _draw_polygon(self, radiance: np.ndarray, pts_cam: np.ndarray, albedo: float):
        uv, _ = cv2.projectPoints(pts_cam, np.zeros(3), np.zeros(3), self.K, self.dist)
        hull = cv2.convexHull(np.round(uv.reshape(-1, 2) * 16).astype(np.int32))
        cv2.fillConvexPoly(radiance, hull, float(albedo), cv2.LINE_AA, 4)

    def render(self, boards: list[tuple[Board, np.ndarray]], rng: np.random.Generator,
               occluders: list[tuple[np.ndarray, float]] = ()) -> np.ndarray:
        """One camera image.

        Parameters
        ----------
        boards : list of (Board, camera_from_marker (4, 4))
        rng : numpy.random.Generator
            Illumination jitter and sensor noise.
        occluders : list of (points (K, 3) in the camera frame, albedo)
            Convex objects drawn behind the boards (e.g. the probe's handle).

        Returns
        -------
        ndarray (H, W) uint8
        """
        c = self.cfg
        radiance = self.background.copy()
        for pts, alb in occluders:
            self._draw_polygon(radiance, pts, alb)
        light = np.array([0.3, -0.6, -0.75])
        light /= np.linalg.norm(light)
        for board, T in boards:
            # Lambertian shading of the board by a light above the camera
            shade = 0.55 + 0.45 * abs(float(T[:3, 2] @ light))
            self._draw_board(radiance, board, T, shade)
        gain = 1.0 + c["gain_jitter"] * rng.standard_normal()
        gdir = rng.uniform(-1, 1, 2)
        illum = self.vignette * (1.0 + c["light_gradient"] * (gdir[0] * self.xn + gdir[1] * self.yn))
        img = radiance * illum * gain
        img = cv2.GaussianBlur(img.astype(np.float32), (0, 0), c["blur_sigma_px"])
        electrons = np.clip(img, 0, None) * (0.8 * c["full_well_e"])
        noise = rng.standard_normal(img.shape, dtype=np.float32)
        electrons = electrons + noise * np.sqrt(electrons + c["read_noise_e"] ** 2)
        dn = electrons * (255.0 / c["full_well_e"])
        return np.clip(np.rint(dn), 0, 255).astype(np.uint8)
