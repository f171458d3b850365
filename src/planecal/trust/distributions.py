"""Student's t and the F(2, n) distribution for integer degrees of freedom, in closed form.

The plane-consistency test (:mod:`planecal.trust.consistency`) needs ``t.sf``, ``t.ppf`` and
``f.sf`` with 2 numerator degrees of freedom, at integer degrees of freedom. Importing
``scipy.stats`` for them cost 1.4 s of CPU in every pipeline job that calibrates (it loads the
whole statistics package); these closed forms are equal to scipy's to ~1e-15 absolute (the test
suite compares them), as :func:`planecal.trust.fit.chi2_sf` is for the chi-square test.

Examples
--------
>>> round(t_sf(1, 1.0), 12)  # Cauchy: P(T > 1) = 1/4
0.25
>>> round(t_ppf(2, 0.975), 6)
4.302653
>>> f2_sf(4, 0.0)
1.0
"""

from __future__ import annotations

import math
from functools import lru_cache
from statistics import NormalDist


def _two_sided(dof: int, t: float) -> float:
    """``P(|T| < t)`` for ``t >= 0``: the finite series of the integer-dof t distribution in
    ``theta = atan(t / sqrt(dof))``."""
    theta = math.atan(t / math.sqrt(dof))
    s, c2 = math.sin(theta), math.cos(theta) ** 2
    term = total = 1.0
    if dof % 2:  # (2/pi) (theta + sin cos (1 + 2/3 c2 + 2.4/(3.5) c2^2 + ...)), (dof - 1)/2 terms
        if dof == 1:
            return 2.0 * theta / math.pi
        for k in range(1, (dof - 1) // 2):
            term *= 2 * k / (2 * k + 1) * c2
            total += term
        return 2.0 / math.pi * (theta + s * math.cos(theta) * total)
    for k in range(1, dof // 2):  # sin (1 + 1/2 c2 + 1.3/(2.4) c2^2 + ...), dof/2 terms
        term *= (2 * k - 1) / (2 * k) * c2
        total += term
    return s * total


def t_sf(dof: int, t: float) -> float:
    """Survival function ``P(T > t)`` of Student's t with integer ``dof`` (``scipy.stats.t.sf``)."""
    dof = int(dof)
    if dof < 1:
        raise ValueError(f"t_sf: dof must be a positive integer, got {dof}")
    if math.isnan(t):
        return math.nan
    if math.isinf(t):
        return 0.0 if t > 0 else 1.0
    p = 0.5 * (1.0 - _two_sided(dof, abs(t)))
    return p if t >= 0 else 1.0 - p


def _t_pdf(dof: int, t: float) -> float:
    return math.exp(math.lgamma((dof + 1) / 2) - math.lgamma(dof / 2) - 0.5 * math.log(dof * math.pi)
                    - (dof + 1) / 2 * math.log1p(t * t / dof))


@lru_cache(maxsize=1024)
def t_ppf(dof: int, p: float) -> float:
    """The ``t`` with ``P(T <= t) = p`` (``scipy.stats.t.ppf``), by Newton's method from the normal
    quantile, kept inside a bracket (bisection where a step leaves it)."""
    dof = int(dof)
    if not 0 < p < 1:
        raise ValueError(f"t_ppf: p must be in (0, 1), got {p}")
    if p == 0.5:
        return 0.0
    if p < 0.5:
        return -t_ppf(dof, 1.0 - p)
    q = 1.0 - p  # the upper tail: t_sf(dof, t) = q, t > 0
    lo, hi = 0.0, math.inf
    t = max(NormalDist().inv_cdf(p), 1e-3)
    for _ in range(200):
        f = t_sf(dof, t) - q
        if f > 0:
            lo = t
        else:
            hi = t
        nxt = t + f / _t_pdf(dof, t)
        if not lo < nxt < hi:
            nxt = 0.5 * (lo + hi) if math.isfinite(hi) else 2 * t
        if abs(nxt - t) <= 1e-15 * t:
            return float(nxt)
        t = nxt
    return float(t)


def f2_sf(dof2: int, x: float) -> float:
    """Survival function of the F distribution with 2 and ``dof2`` degrees of freedom
    (``scipy.stats.f.sf(x, 2, dof2)``): ``(1 + 2 x / dof2)^(-dof2 / 2)``."""
    dof2 = int(dof2)
    if dof2 < 1:
        raise ValueError(f"f2_sf: dof2 must be a positive integer, got {dof2}")
    if math.isnan(x):
        return math.nan
    if not x > 0:
        return 1.0
    if math.isinf(x):
        return 0.0
    return math.exp(-0.5 * dof2 * math.log1p(2.0 * x / dof2))
