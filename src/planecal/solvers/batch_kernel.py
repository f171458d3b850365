"""The batch minimal solver compiled per sample (numba, optional): :mod:`planecal.solvers.batch`
written as a loop over samples of fixed-size scalar arithmetic.

The same elimination, step by step and with the same tolerances as the array code in
:func:`planecal.solvers.batch.solve_minimal_batch`, which stays the reference (the test suite
checks the two agree to 1e-12). numpy evaluates each step over all K samples and writes every
intermediate to memory; here a sample's intermediates stay in registers and the call costs a few
microseconds instead of ~150 numpy calls, which matters for RANSAC's batches of 32-512 samples.

Compiled with ``cache=True``: the first process on a machine compiles (a few seconds) and stores
the machine code beside this file (or in numba's user cache when that is not writable); later
processes load it. :data:`AVAILABLE` is False when numba is not installed (it is a dependency,
but a machine may lack it); the array code is used then.
"""

from __future__ import annotations

import logging
import math
import os
import signal
import tempfile
import threading
from contextlib import contextmanager

import numpy as np

try:  # numba: a dependency, but the array code is kept for machines without it
    from numba import njit
except ImportError:  # pragma: no cover - exercised where numba is absent
    njit = None

#: Whether the compiled kernel can be used.
AVAILABLE = njit is not None


def _det3(x0, x1, x2, y0, y1, y2, z0, z1, z2):
    return x0 * (y1 * z2 - y2 * z1) - x1 * (y0 * z2 - y2 * z0) + x2 * (y0 * z1 - y1 * z0)


def _cross4(a, b, c, out):
    """Generalised cross product of three 4-vectors (as ``planecal.solvers.batch``)."""
    out[0] = _det3(a[1], a[2], a[3], b[1], b[2], b[3], c[1], c[2], c[3])
    out[1] = -_det3(a[0], a[2], a[3], b[0], b[2], b[3], c[0], c[2], c[3])
    out[2] = _det3(a[0], a[1], a[3], b[0], b[1], b[3], c[0], c[1], c[3])
    out[3] = -_det3(a[0], a[1], a[2], b[0], b[1], b[2], c[0], c[1], c[2])


def _inv3(M, out):
    """Inverse of a 3x3 matrix by the adjugate (as ``planecal.solvers.batch._inv3``)."""
    a, b, c = M[0, 0], M[0, 1], M[0, 2]
    d, e, f = M[1, 0], M[1, 1], M[1, 2]
    g, h, i = M[2, 0], M[2, 1], M[2, 2]
    A = e * i - f * h
    B = -(d * i - f * g)
    C = d * h - e * g
    det = a * A + b * B + c * C
    out[0, 0], out[0, 1], out[0, 2] = A / det, -(b * i - c * h) / det, (b * f - c * e) / det
    out[1, 0], out[1, 1], out[1, 2] = B / det, (a * i - c * g) / det, -(a * f - c * d) / det
    out[2, 0], out[2, 1], out[2, 2] = C / det, -(a * h - b * g) / det, (a * e - b * d) / det


def _norm(v):
    s = 0.0
    for x in v:
        s += x * x
    return math.sqrt(s)


def _solve(P, S, nearest, rank_tol, ortho_tol, R_out, t_out, sc_out, valid_out, approx_out):
    """Algorithm 2 on every sample; outputs as :class:`planecal.solvers.batch.BatchSolutions`."""
    K = P.shape[0]
    N = np.empty((4, 3))
    d = np.empty(4)
    la = np.empty(4)
    lb = np.empty(4)
    lc = np.empty(4)
    w = np.empty(4)
    col = np.empty((3, 4))
    G = np.empty((3, 4))
    mu0 = np.empty(4)
    mup = np.empty(4)
    GG = np.empty((3, 3))
    GGi = np.empty((3, 3))
    NN = np.empty((3, 3))
    NNi = np.empty((3, 3))
    Np = np.empty((3, 4))
    h1p = np.empty(3)
    h10 = np.empty(3)
    h2p = np.empty(3)
    h20 = np.empty(3)
    tp = np.empty(3)
    t0 = np.empty(3)
    roots = np.empty(2)
    rvalid = np.zeros(2, np.bool_)
    rapprox = np.zeros(2, np.bool_)
    sq8 = np.empty(8)
    for k in range(K):
        for j in range(2):
            valid_out[k, j] = False
            approx_out[k, j] = False
            for a in range(3):
                t_out[k, j, a] = np.nan
                for b in range(3):
                    R_out[k, j, a, b] = np.nan
            sc_out[k, j, 0] = np.nan
            sc_out[k, j, 1] = np.nan
        ok = True
        for i in range(4):
            for a in range(4):
                if not math.isfinite(P[k, i, a]):
                    ok = False
            for a in range(2):
                for b in range(2):
                    if not math.isfinite(S[k, i, a, b]):
                        ok = False
        if not ok:
            continue  # the array code zeroes such samples and marks them invalid
        for i in range(4):
            nn = math.sqrt(P[k, i, 0] ** 2 + P[k, i, 1] ** 2 + P[k, i, 2] ** 2)
            if not nn > 1e-12:
                ok = False
                nn = 1.0
            for a in range(3):
                N[i, a] = P[k, i, a] / nn
            d[i] = P[k, i, 3] / nn
        # image normalisation: centroid and RMS distance of the 8 end points
        cx = 0.0
        cy = 0.0
        for i in range(4):
            for e in range(2):
                cx += S[k, i, e, 0]
                cy += S[k, i, e, 1]
        cx /= 8.0
        cy /= 8.0
        for i in range(4):
            for e in range(2):
                sq8[2 * i + e] = (S[k, i, e, 0] - cx) ** 2 + (S[k, i, e, 1] - cy) ** 2
        # numpy's pairwise summation of 8 numbers
        ss = ((sq8[0] + sq8[1]) + (sq8[2] + sq8[3])) + ((sq8[4] + sq8[5]) + (sq8[6] + sq8[7]))
        scale = math.sqrt(ss / 8.0)
        if not scale > 0:
            scale = 1.0
        for i in range(4):
            p0x, p0y = (S[k, i, 0, 0] - cx) / scale, (S[k, i, 0, 1] - cy) / scale
            p1x, p1y = (S[k, i, 1, 0] - cx) / scale, (S[k, i, 1, 1] - cy) / scale
            a_, b_, c_ = p0y - p1y, p1x - p0x, p0x * p1y - p0y * p1x
            ln = math.hypot(a_, b_)
            if not ln > 1e-12:
                ok = False
                ln = 1.0
            la[i], lb[i], lc[i] = a_ / ln, b_ / ln, c_ / ln
        for a in range(3):
            for i in range(4):
                col[a, i] = N[i, a]
        _cross4(col[0], col[1], col[2], w)
        wn = _norm(w)
        if not wn > 1e-8:
            ok = False
        if wn > 0:
            for i in range(4):
                w[i] /= wn
        rhs = 0.0
        for i in range(4):
            G[0, i], G[1, i], G[2, i] = w[i] * la[i], w[i] * lb[i], w[i] * lc[i]
            rhs += w[i] * d[i]
        dn = _norm(d)
        if not abs(rhs) > rank_tol * max(dn, 1e-300):
            ok = False
        _cross4(G[0], G[1], G[2], mu0)
        gn = _norm(G[0]) * _norm(G[1]) * _norm(G[2])
        if not _norm(mu0) > rank_tol * max(gn, 1e-300):
            ok = False
        for a in range(3):
            for b in range(3):
                s = 0.0
                for i in range(4):
                    s += G[a, i] * G[b, i]
                GG[a, b] = s
        _inv3(GG, GGi)
        for i in range(4):
            mup[i] = (G[0, i] * GGi[0, 2] + G[1, i] * GGi[1, 2] + G[2, i] * GGi[2, 2]) * rhs
        for a in range(3):
            for b in range(3):
                s = 0.0
                for i in range(4):
                    s += N[i, a] * N[i, b]
                NN[a, b] = s
        _inv3(NN, NNi)
        for a in range(3):
            for i in range(4):
                Np[a, i] = NNi[a, 0] * N[i, 0] + NNi[a, 1] * N[i, 1] + NNi[a, 2] * N[i, 2]
        for a in range(3):
            s1p = s10 = s2p = s20 = sp = s0 = 0.0
            for i in range(4):
                s1p += Np[a, i] * (la[i] * mup[i])
                s10 += Np[a, i] * (la[i] * mu0[i])
                s2p += Np[a, i] * (lb[i] * mup[i])
                s20 += Np[a, i] * (lb[i] * mu0[i])
                sp += Np[a, i] * (lc[i] * mup[i] - d[i])
                s0 += Np[a, i] * (lc[i] * mu0[i])
            h1p[a], h10[a], h2p[a], h20[a], tp[a], t0[a] = s1p, s10, s2p, s20, sp, s0
        # h1 . h2 = qa beta^2 + qb beta + qc on the family (planecal.solvers.common.constraint_coefficients)
        qa = h10[0] * h20[0] + h10[1] * h20[1] + h10[2] * h20[2]
        qb = (h1p[0] * h20[0] + h1p[1] * h20[1] + h1p[2] * h20[2]) + (h10[0] * h2p[0] + h10[1] * h2p[1] + h10[2] * h2p[2])
        qc = h1p[0] * h2p[0] + h1p[1] * h2p[1] + h1p[2] * h2p[2]
        n1p, n10, n2p, n20 = _norm(h1p), _norm(h10), _norm(h2p), _norm(h20)
        size = n1p * n20 + n10 * n2p + n10 * n20 + n1p * n2p
        if not size > 0:
            size = 1.0
        if abs(qa) <= rank_tol * size and abs(qb) <= rank_tol * size and abs(qc) <= rank_tol * size:
            ok = False
        if not ok:
            continue
        # real roots (planecal.solvers.common.quadratic_roots)
        m = max(max(abs(qa), abs(qb)), abs(qc))
        if not m > 0:
            m = 1.0
        a_, b_, c_ = qa / m, qb / m, qc / m
        rvalid[0] = rvalid[1] = False
        rapprox[0] = rapprox[1] = False
        roots[0] = roots[1] = np.nan
        linear = abs(a_) < 1e-14
        disc = b_ * b_ - 4 * a_ * c_
        if not linear and disc >= 0:
            sq = math.sqrt(disc)
            q = -0.5 * (b_ + (sq if b_ >= 0 else -sq))
            roots[0] = q / a_
            roots[1] = c_ / q if q != 0 else q / a_
            rvalid[0] = True
            rvalid[1] = q != 0
        if linear and abs(b_) > 1e-14:
            roots[0] = -c_ / b_
            rvalid[0] = True
        if nearest and not linear and disc < 0:
            roots[0] = -b_ / (2 * a_)
            rvalid[0] = True
            rapprox[0] = True
        for j in range(2):
            if not rvalid[j]:
                continue
            beta = roots[j]
            h1x, h1y, h1z = (h1p[0] + beta * h10[0]) / scale, (h1p[1] + beta * h10[1]) / scale, (h1p[2] + beta * h10[2]) / scale
            h2x, h2y, h2z = (h2p[0] + beta * h20[0]) / scale, (h2p[1] + beta * h20[1]) / scale, (h2p[2] + beta * h20[2]) / scale
            tx = (tp[0] + beta * t0[0]) - h1x * cx - h2x * cy
            ty = (tp[1] + beta * t0[1]) - h1y * cx - h2y * cy
            tz = (tp[2] + beta * t0[2]) - h1z * cx - h2z * cy
            ax = math.sqrt(h1x * h1x + h1y * h1y + h1z * h1z)
            ay = math.sqrt(h2x * h2x + h2y * h2y + h2z * h2z)
            if not rapprox[j] and not abs(h1x * h2x + h1y * h2y + h1z * h2z) <= ortho_tol * (ax * ay):
                continue
            # the nearest orthonormal pair (planecal.solvers.common.orthonormal_pair)
            u1x, u1y, u1z = h1x / ax, h1y / ax, h1z / ax
            u2x, u2y, u2z = h2x / ay, h2y / ay, h2z / ay
            mx, my, mz = u1x + u2x, u1y + u2y, u1z + u2z
            kx, ky, kz = u1x - u2x, u1y - u2y, u1z - u2z
            mn = math.sqrt(mx * mx + my * my + mz * mz)
            kn = math.sqrt(kx * kx + ky * ky + kz * kz)
            mx, my, mz = mx / mn, my / mn, mz / mn
            kx, ky, kz = kx / kn, ky / kn, kz / kn
            s2 = math.sqrt(2.0)
            r1x, r1y, r1z = (mx + kx) / s2, (my + ky) / s2, (mz + kz) / s2
            r2x, r2y, r2z = (mx - kx) / s2, (my - ky) / s2, (mz - kz) / s2
            r3x, r3y, r3z = r1y * r2z - r1z * r2y, r1z * r2x - r1x * r2z, r1x * r2y - r1y * r2x
            vals = (r1x, r1y, r1z, r2x, r2y, r2z, r3x, r3y, r3z, tx, ty, tz)
            fin = True
            for v in vals:
                if not math.isfinite(v):
                    fin = False
            if not (fin and ax > 0 and ay > 0 and math.isfinite(ax) and math.isfinite(ay)):
                continue
            R_out[k, j, 0, 0], R_out[k, j, 1, 0], R_out[k, j, 2, 0] = r1x, r1y, r1z
            R_out[k, j, 0, 1], R_out[k, j, 1, 1], R_out[k, j, 2, 1] = r2x, r2y, r2z
            R_out[k, j, 0, 2], R_out[k, j, 1, 2], R_out[k, j, 2, 2] = r3x, r3y, r3z
            t_out[k, j, 0], t_out[k, j, 1], t_out[k, j, 2] = tx, ty, tz
            sc_out[k, j, 0], sc_out[k, j, 1] = ax, ay
            valid_out[k, j] = True
            approx_out[k, j] = rapprox[j]


if AVAILABLE:
    # error_model="numpy": a division by zero gives inf/NaN as in the array code (then rejected), not an exception
    _jit = njit(cache=True, error_model="numpy")
    _det3 = njit(cache=True, error_model="numpy", inline="always")(_det3)
    _cross4 = _jit(_cross4)
    _inv3 = _jit(_inv3)
    _norm = _jit(_norm)
    _solve = _jit(_solve)


def kernel_array(a, dtype=np.float64) -> np.ndarray:
    """``a`` as a writable C-contiguous array of ``dtype``: the one argument type the compiled
    kernels (this module's, :mod:`planecal.estimation.scoring_kernel`'s,
    :mod:`planecal.estimation.gauss_newton_kernel`'s) are compiled and cached for; a read-only
    array, as a Calibration's, would compile a second specialisation at its first call."""
    a = np.ascontiguousarray(a, dtype=dtype)
    return a if a.flags.writeable else a.copy()


def solve(P: np.ndarray, S: np.ndarray, nearest: bool, rank_tol: float, ortho_tol: float):
    """The compiled solver on (K, 4, 4) planes and (K, 4, 2, 2) segments (float64, C order):
    ``rotation (K, 2, 3, 3), translation (K, 2, 3), scale (K, 2, 2), valid (K, 2), approximate (K, 2)``."""
    K = P.shape[0]
    R = np.empty((K, 2, 3, 3))
    t = np.empty((K, 2, 3))
    sc = np.empty((K, 2, 2))
    valid = np.empty((K, 2), bool)
    approx = np.empty((K, 2), bool)
    _solve(kernel_array(P), kernel_array(S), bool(nearest),
           float(rank_tol), float(ortho_tol), R, t, sc, valid, approx)
    return R, t, sc, valid, approx


def load() -> None:
    """Load the compiled kernel now (from numba's cache; compiling it the first time on a machine)."""
    solve(np.zeros((1, 4, 4)), np.zeros((1, 4, 2, 2)), True, 1e-10, 1e-6)


@contextmanager
def compile_lock(name: str = "kernels", *, blocking: bool = True):
    """A lock shared by the processes of this machine, one per kernel ``name``, held while the
    kernel loads: on a fresh install the first process compiles it into numba's cache while the
    others wait, then load it from there (the pipeline's first jobs, the test workers), instead of
    each compiling it. Yields whether the lock is held: always True when ``blocking``; with
    ``blocking=False``, False if another process holds it. Without ``fcntl`` (Windows) it locks
    nothing and yields True."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - Windows
        yield True
        return
    try:
        fh = open(os.path.join(tempfile.gettempdir(), f"planecal-numba-compile-{name}.lock"), "a")
    except OSError:  # pragma: no cover - no writable temporary folder: compile unlocked
        yield True
        return
    with fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB))
        except BlockingIOError:
            yield False
            return
        try:
            yield True
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


_DEFERRED: list = []  # (name, load) of the kernels another process was loading when asked

#: A kernel set that takes longer than this (s) to load is being compiled (from numba's cache a set
#: loads in 0.1-0.3 s): the user is told once per process why nothing else happens meanwhile.
SLOW_LOAD_NOTICE_S = 2.0
_slow_load_told = threading.Event()


@contextmanager
def _slow_load_notice():
    """Log, once per process, that loading takes a while when the ``with`` block outlasts
    :data:`SLOW_LOAD_NOTICE_S` (a fresh install compiles the kernels: the first command's ~30 s
    of silence before its first line, otherwise)."""
    if _slow_load_told.is_set():
        yield
        return

    def tell():
        if not _slow_load_told.is_set():
            _slow_load_told.set()
            logging.getLogger("planecal").info(
                "loading planecal's compiled kernels is taking a while: the first run after an install or an upgrade "
                "compiles them into numba's cache (about half a minute, once)")

    timer = threading.Timer(SLOW_LOAD_NOTICE_S, tell)
    timer.daemon = True
    timer.start()
    try:
        yield
    finally:
        timer.cancel()


@contextmanager
def _interruptible():
    """Ctrl-C while a kernel set loads ends the load with KeyboardInterrupt, as anywhere else. The
    libraries below do not always let it through: numba's compiler turns it into a RuntimeError,
    and one raised inside llvmlite's ctypes callback (while a cached kernel loads) is printed and
    dropped, the command going on as if no key had been pressed. Acts only on the main thread with
    Python's own SIGINT handler in place."""
    if (threading.current_thread() is not threading.main_thread()
            or signal.getsignal(signal.SIGINT) is not signal.default_int_handler):
        yield
        return
    pressed = []

    def on_sigint(signum, frame):
        pressed.append(signum)
        raise KeyboardInterrupt

    signal.signal(signal.SIGINT, on_sigint)
    try:
        yield
    except Exception as exc:
        if pressed:
            raise KeyboardInterrupt from exc
        raise
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    if pressed:
        raise KeyboardInterrupt


def load_or_defer(name: str, load) -> None:
    """Load the compiled kernel ``name`` now (``load()``), unless another process holds its lock
    (it is compiling it into numba's cache): then leave it to :func:`load_deferred`. On a fresh
    install two processes that import the kernels at once (the test workers, the pipeline's first
    jobs) so compile different kernels side by side, instead of one waiting for all of them."""
    with compile_lock(name, blocking=False) as held:
        if held:
            with _slow_load_notice(), _interruptible():
                load()
            return
    _DEFERRED.append((name, load))


def load_deferred() -> None:
    """Load the kernels :func:`load_or_defer` left, each once its lock is free (from the cache the
    other process has written by then). A kernel never loaded this way loads at its first call."""
    while _DEFERRED:
        name, load = _DEFERRED.pop(0)
        with _slow_load_notice(), compile_lock(name), _interruptible():
            load()
