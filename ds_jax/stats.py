"""Interval estimates the studies and scripts report (``fleet.study``, ``spatial.study``,
``sims/``): one implementation of each, so every table's "[lo, hi]" means the same thing::

    from ds_jax import stats
    stats.wilson(19, 1024)              # (rate, lo, hi): 95 % Wilson score interval
    stats.mean_ci([103.2, 104.9, None]) # (mean, half width, n) of the finite values
    stats.mean_interval([1.0, 2.0])     # (mean, lo, hi) = mean ± that half width
"""

from __future__ import annotations

import math

import numpy as np


def wilson(k: int, n: int, z: float = 1.96):
    """95 % Wilson score interval of a rate k/n: ``(rate, lo, hi)`` (NaNs for n = 0)."""
    if n == 0:
        return float("nan"), float("nan"), float("nan")
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return p, max(0.0, mid - half), min(1.0, mid + half)


def mean_ci(v, z: float = 1.96):
    """Mean and normal-approximation 95 % half width of the finite values of ``v`` (None,
    NaN and inf dropped): ``(mean, half, n)``; half is NaN for one value, everything NaN
    (and n = 0) for none."""
    v = np.asarray([x for x in v if x is not None and np.isfinite(x)], float)
    if v.size == 0:
        return float("nan"), float("nan"), 0
    h = z * v.std(ddof=1) / math.sqrt(v.size) if v.size > 1 else float("nan")
    return float(v.mean()), float(h), int(v.size)


def mean_interval(v, z: float = 1.96):
    """:func:`mean_ci` as an interval: ``(mean, mean - half, mean + half)``."""
    m, h, _ = mean_ci(v, z)
    return m, m - h, m + h


__all__ = ["mean_ci", "mean_interval", "wilson"]
