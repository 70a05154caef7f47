"""Binomial confidence intervals for Monte Carlo capture probabilities. Pure (stdlib + numpy).

A sweep cell that captured in k of n independent trials estimates P_capture by k / n; these
bounds say how far the truth may be from it, and the tests state their confidence with them.
"""

from __future__ import annotations

import math

import numpy as np


def _binom_cdf(k: int, n: int, p: float) -> float:
    """P(X <= k) for X ~ Binomial(n, p), summed in log space."""
    if k < 0:
        return 0.0
    if k >= n:
        return 1.0
    if p <= 0.0:
        return 1.0
    if p >= 1.0:
        return 0.0
    j = np.arange(k + 1)
    lg = np.array([math.lgamma(x + 1) for x in range(n + 1)])
    logpmf = lg[n] - lg[j] - lg[n - j] + j * math.log(p) + (n - j) * math.log1p(-p)
    top = logpmf.max()
    return float(min(1.0, math.exp(top) * np.sum(np.exp(logpmf - top))))


def _bisect(f, lo: float, hi: float) -> float:
    """The root of a decreasing function f on [lo, hi] (60 halvings, about 1e-18)."""
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if f(mid) > 0:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def clopper_pearson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """The exact (Clopper-Pearson) two-sided interval for p from k successes in n trials.

    Each side has probability at most (1 - confidence) / 2 of excluding the true p. With k = 0
    the upper bound is 1 - ((1 - confidence) / 2)^(1/n) (e.g. 3.7 / n at 95 %).
    """
    if n <= 0:
        return 0.0, 1.0
    if not 0 <= k <= n:
        raise ValueError(f"need 0 <= k <= n (got k={k}, n={n})")
    a = (1.0 - confidence) / 2.0
    lower = 0.0 if k == 0 else _bisect(lambda p: a - (1.0 - _binom_cdf(k - 1, n, p)), 0.0, 1.0)
    upper = 1.0 if k == n else _bisect(lambda p: _binom_cdf(k, n, p) - a, 0.0, 1.0)
    return lower, upper


def hoeffding_halfwidth(n: int, confidence: float = 0.95) -> float:
    """Half-width h with P(|k/n - p| >= h) <= 1 - confidence (Hoeffding's inequality)."""
    return math.sqrt(math.log(2.0 / (1.0 - confidence)) / (2.0 * n))


def paired_difference(x: np.ndarray, y: np.ndarray, confidence: float = 0.95) -> dict:
    """The difference p_x - p_y of two capture probabilities estimated on the same trials
    (common random numbers: trial k of both cells has the same seed), with its interval.

    The per-trial differences d_k = x_k - y_k in {-1, 0, 1} are independent across k, so the
    mean difference has the standard error sd(d) / sqrt(n) and the interval is the normal one,
    mean +- z sd / sqrt(n) (z = 1.96 at 95 %). Pairing removes the variance the two cells share:
    two orbits that capture on nearly the same seeds have a narrow interval even where their
    own Clopper-Pearson intervals overlap widely. `discordant` = (trials only x captured, only
    y captured), McNemar's counts; with both 0 the cells agree on every trial and the interval
    is [0, 0]. Needs n of a few hundred for the normal approximation.
    """
    x, y = np.asarray(x, dtype=bool), np.asarray(y, dtype=bool)
    if x.shape != y.shape or x.ndim != 1 or x.size == 0:
        raise ValueError(f"need two equal non-empty 1-d outcome arrays (got {x.shape}, "
                         f"{y.shape})")
    n = int(x.size)
    d = x.astype(np.int8) - y.astype(np.int8)
    mean = float(d.mean())
    sd = float(d.std(ddof=1)) if n > 1 else 0.0
    z = _normal_quantile(0.5 + confidence / 2.0)
    half = z * sd / math.sqrt(n)
    return {"difference": mean, "ci95": [mean - half, mean + half], "n": n,
            "discordant": [int(np.count_nonzero(x & ~y)), int(np.count_nonzero(~x & y))]}


def _normal_quantile(q: float) -> float:
    """The standard normal quantile, by bisection on math.erf (1.959964 at 0.975)."""
    return _bisect(lambda z: q - 0.5 * (1.0 + math.erf(z / math.sqrt(2.0))), -40.0, 40.0)
