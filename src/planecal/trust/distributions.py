"""The chi-square, Student's t and F(2, n) distributions for integer degrees of freedom, in
closed form: the goodness of fit's chi-square test (:mod:`planecal.trust.fit`) and the
plane-consistency test's t and F tests.

The plane-consistency test (:mod:`planecal.trust.consistency`) needs ``t.sf``, ``t.ppf`` and
``f.sf`` with 2 numerator degrees of freedom, at integer degrees of freedom. Importing
``scipy.stats`` for them cost 1.4 s of CPU in every pipeline job that calibrates (it loads the
whole statistics package); these closed forms are equal to scipy's to ~1e-15 absolute (the test
suite compares them), as :func:`chi2_sf` is to ``scipy.special`` for the chi-square test.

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


def _decreasing_root(g, slope, x: float) -> float:
    """The ``x > 0`` where the decreasing ``g`` crosses zero (``slope`` = ``-g'`` > 0), by
    Newton's method from ``x``, kept inside a bracket (bisection where a step leaves it; doubling
    while no upper end is known), to 1e-15 relative."""
    lo, hi = 0.0, math.inf
    for _ in range(200):
        f = g(x)
        if f > 0:
            lo = x
        else:
            hi = x
        d = slope(x)
        nxt = x + f / d if d > 0 else math.nan
        if not lo < nxt < hi:
            nxt = 0.5 * (lo + hi) if math.isfinite(hi) else 2 * x
        if abs(nxt - x) <= 1e-15 * x:
            return float(nxt)
        x = nxt
    return float(x)


def chi2_sf(dof: int, x: float) -> float:
    """Survival function of the chi-square distribution with an integer ``dof``: ``P(X > x)``.

    The closed forms for integer degrees of freedom (``y = x / 2``): ``e^-y sum_{j < dof/2} y^j / j!``
    for even ``dof``, ``erfc(sqrt(y)) + e^-y sum_{j < (dof-1)/2} y^(j+1/2) / Gamma(j + 3/2)`` for odd;
    every term positive, each taken through its logarithm. Equal to ``scipy.special.chdtrc`` to
    ~1e-12 (the test suite compares them); written here because importing ``scipy.special`` took
    half of the library's import time in every pipeline job, for this function and its inverse.
    """
    dof = int(dof)
    if dof < 1:
        raise ValueError(f"chi2_sf: dof must be a positive integer, got {dof}")
    if not x > 0:
        return 1.0
    if math.isinf(x):
        return 0.0
    y = 0.5 * x
    ly = math.log(y)
    if dof % 2 == 0:
        return float(math.fsum(math.exp(j * ly - math.lgamma(j + 1) - y) for j in range(dof // 2)))
    return float(math.erfc(math.sqrt(y))
                 + math.fsum(math.exp((j + 0.5) * ly - math.lgamma(j + 1.5) - y) for j in range((dof - 1) // 2)))


@lru_cache(maxsize=1024)
def chi2_isf(dof: int, alpha: float) -> float:
    """The ``x`` with ``chi2_sf(dof, x) = alpha`` (``scipy.special.chdtri``), by Newton's method from
    the Wilson-Hilferty approximation, kept inside a bracket (bisection where a step leaves it)."""
    dof = int(dof)
    if not 0 < alpha < 1:
        raise ValueError(f"chi2_isf: alpha must be in (0, 1), got {alpha}")
    z = NormalDist().inv_cdf(1 - alpha)
    c = 2 / (9 * dof)
    x = max(dof * (1 - c + z * math.sqrt(c)) ** 3, 1e-12)
    # d sf / dx = -pdf(x) = -x^(dof/2 - 1) e^(-x/2) / (2^(dof/2) Gamma(dof/2))
    return _decreasing_root(
        lambda y: chi2_sf(dof, y) - alpha,
        lambda y: math.exp((0.5 * dof - 1) * math.log(y) - 0.5 * y - 0.5 * dof * math.log(2) - math.lgamma(0.5 * dof)),
        x)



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
    return _decreasing_root(lambda t: t_sf(dof, t) - q, lambda t: _t_pdf(dof, t), max(NormalDist().inv_cdf(p), 1e-3))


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
