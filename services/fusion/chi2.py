"""Chi-square quantiles for the fusion's gates and NIS bounds, without scipy.stats.

``chi2_ppf(p, dof)`` is the x with P(dof/2, x/2) = p, P the regularised lower incomplete
gamma function: scipy's ``chi2.ppf(p, dof) = 2 gammaincinv(dof/2, p)`` to a few ulp
(tests/fusion/test_chi2.py), at no import cost (scipy.stats takes ~1.4 s and ~50 MB to
import). P and Q = 1 - P by their series and Legendre continued fraction (Numerical
Recipes 3rd ed., sec. 6.2, gser/gcf with modified Lentz), the root by Halley's method on
whichever of P, Q is the smaller tail, kept inside a bisection bracket.
"""
from __future__ import annotations

import math
from statistics import NormalDist

_EPS = 1e-17
_TINY = 1e-300


def _log_prefactor(a: float, x: float) -> float:
    """ln(x^a e^-x / Gamma(a)); for a >= 10 as a (log1p(t) - t) + ln(a / 2 pi) / 2 - s(a),
    t = x / a - 1, s(a) = lgamma(a) - (a - 1/2) ln a + a - ln(2 pi) / 2 by Stirling's series
    (no cancellation of the large terms a ln x, x and lgamma(a))."""
    if a < 10.0:
        return a * math.log(x) - x - math.lgamma(a)
    t = (x - a) / a
    r = 1.0 / (a * a)
    stirling = (1.0 / 12.0 - r * (1.0 / 360.0 - r * (1.0 / 1260.0 - r * (1.0 / 1680.0 - r * (
        1.0 / 1188.0 - r * (691.0 / 360360.0 - r / 156.0)))))) / a
    return a * (math.log1p(t) - t) + 0.5 * math.log(a / (2.0 * math.pi)) - stirling


def _p_series(a: float, x: float) -> float:
    """P(a, x) = x^a e^-x / Gamma(a) * sum_n x^n / (a (a+1) ... (a+n)), for x < a + 1."""
    term = total = 1.0 / a
    ap = a
    for _ in range(10_000):
        ap += 1.0
        term *= x / ap
        total += term
        if abs(term) < abs(total) * _EPS:
            break
    return total * math.exp(_log_prefactor(a, x))


def _q_fraction(a: float, x: float) -> float:
    """Q(a, x) by its continued fraction (modified Lentz), for x >= a + 1."""
    b = x + 1.0 - a
    c, d = 1.0 / _TINY, 1.0 / b
    h = d
    for i in range(1, 10_000):
        an = -i * (i - a)
        b += 2.0
        d = an * d + b
        d = _TINY if abs(d) < _TINY else d
        c = b + an / c
        c = _TINY if abs(c) < _TINY else c
        d = 1.0 / d
        delta = d * c
        h *= delta
        if abs(delta - 1.0) < _EPS:
            break
    return h * math.exp(_log_prefactor(a, x))


def gamma_tails(a: float, x: float) -> tuple[float, float]:
    """(P(a, x), Q(a, x)), each computed directly where it is the accurate one."""
    if x <= 0.0:
        return 0.0, 1.0
    if x < a + 1.0:
        p = _p_series(a, x)
        return p, 1.0 - p
    q = _q_fraction(a, x)
    return 1.0 - q, q


def chi2_ppf(p: float, dof: float) -> float:
    """Quantile of the chi-square distribution with ``dof`` degrees of freedom at p in (0, 1)."""
    if not 0.0 < p < 1.0 or dof <= 0.0:
        raise ValueError(f"chi2_ppf needs 0 < p < 1 and dof > 0, got p={p!r}, dof={dof!r}")
    a = 0.5 * dof
    upper = p > 0.5
    target = 1.0 - p if upper else p
    # start (in x = chi2 / 2): Wilson-Hilferty, chi2_p ~ k (1 - 2/(9k) + z_p sqrt(2/(9k)))^3,
    # or, below it in the lower tail, P(a, x) ~ x^a / Gamma(a + 1) solved for x
    c = 2.0 / (9.0 * dof)
    x = 0.5 * dof * (1.0 - c + NormalDist().inv_cdf(p) * math.sqrt(c)) ** 3
    if not upper:
        x = max(x, math.exp((math.log(p) + math.lgamma(a + 1.0)) / a))
        if x == 0.0:
            return 0.0   # below the smallest float
    lo, hi = 0.0, math.inf
    for _ in range(200):
        pp, qq = gamma_tails(a, x)
        f = (qq - target) if upper else (pp - target)
        # keep the bracket: P rises with x, Q falls
        if (f < 0.0) != upper:
            lo = x
        else:
            hi = x
        density = math.exp(_log_prefactor(a, x)) / x   # dP/dx
        if density == 0.0:
            step = math.nan
        else:
            ratio = (-f if upper else f) / density         # Newton step (P - p) / P'
            step = ratio / (1.0 - 0.5 * ratio * ((a - 1.0) / x - 1.0))   # Halley
        if abs(step) <= 2e-16 * x:   # converged (also when x - step rounds to x)
            return 2.0 * (x - step)
        new = x - step
        if not (lo < new < hi) or math.isnan(new):
            new = 0.5 * (lo + hi) if math.isfinite(hi) else 2.0 * x
        x = new
    return 2.0 * x
