"""ds_jax.stats: the one implementation of the intervals the studies report."""

import math

import pytest

from ds_jax import stats
from ds_jax.fleet import study as fleet_study
from ds_jax.spatial import study as spatial_study


def test_studies_use_the_one_implementation():
    assert fleet_study.wilson is stats.wilson and fleet_study.mean_ci is stats.mean_ci
    assert spatial_study.mean_interval is stats.mean_interval


def test_mean_interval_is_mean_plus_minus_half_width():
    v = [103.0, 105.0, None, float("inf"), 107.0]
    m, h, n = stats.mean_ci(v)
    assert (m, n) == (105.0, 3)
    assert h == pytest.approx(1.96 * 2.0 / math.sqrt(3))  # sample std 2
    assert stats.mean_interval(v) == pytest.approx((m, m - h, m + h))
    assert all(math.isnan(x) for x in stats.mean_interval([]))


def test_wilson_against_newcombe_1998():
    # Newcombe, Statistics in Medicine 17 (1998) 857-872, Table I, method 3 (score, no
    # continuity correction), to the four places printed there
    table = {(81, 263): (0.2553, 0.3662), (15, 148): (0.0624, 0.1605),
             (0, 20): (0.0, 0.1611), (1, 29): (0.0061, 0.1718)}
    for (k, n), (lo, hi) in table.items():
        p, got_lo, got_hi = stats.wilson(k, n)
        assert p == k / n
        assert (round(got_lo, 4), round(got_hi, 4)) == (lo, hi)
    assert all(math.isnan(x) for x in stats.wilson(0, 0))
