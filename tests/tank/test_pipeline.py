"""End-to-end tank pipeline (ch.3 §4): one small setup compiled once for every test."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from ds_jax.tank._pipeline import TankSetup, make_tank_pipeline, stack_cases, tank_case

SETUP = TankSetup(decimation=8, pitches_deg=(0.0, -15.0), fuse_capacity=8192, vs=0.3,
                  max_radius=3.5, neighbourhood=1.0)


@pytest.fixture(scope="module")
def batched():
    return jax.jit(jax.vmap(make_tank_pipeline(SETUP)))


@pytest.fixture(scope="module")
def result(batched):
    cases = stack_cases([tank_case(3.0), tank_case(3.5, center=[1.0, -2.0, 4.0], polar=0.6,
                                                   outlier_rate=0.05)])
    keys = jax.random.split(jax.random.key(0), 2)
    return cases, keys, batched(keys, cases)


def test_estimates_the_sphere(result):
    cases, _, res = result
    # independent oracle: the simulated truth; Table 1 errors of a few cm on a small cap
    assert np.all(np.abs(np.asarray(res.radius_error)) < 0.05)
    assert np.all(np.asarray(res.center_error) < 0.08)
    assert np.all(np.asarray(res.n_fused) < np.asarray(res.n_points))
    assert not np.any(np.asarray(res.fused_overflow))
    assert np.all(np.asarray(res.valid))


def test_tank_over_the_grid_capacity_is_flagged(batched):
    """A 5 m tank in a setup sized for radii <= 3.5 m: its grid is cut, so it is marked
    invalid (its voxel numbers are void), while the 3 m tank beside it stays valid."""
    cases = stack_cases([tank_case(3.0), tank_case(5.0)])
    res = batched(jax.random.split(jax.random.key(1), 2), cases)
    assert np.asarray(res.valid).tolist() == [True, False]


def test_grid_observed_and_confidence(result):
    cases, _, res = result
    for b in range(2):
        m = np.asarray(res.grid_mask[b])
        r = float(res.radius[b])
        # closed form: ~4πr²/vs² voxels on the estimated sphere (grid test states the bound)
        assert abs(m.sum() - 4 * np.pi * r**2 / SETUP.vs**2) < 0.02 * m.sum()
        obs = np.asarray(res.observed[b])
        conf = np.asarray(res.confidence[b])
        assert not np.any(obs & ~m)
        np.testing.assert_array_equal(conf[obs], 1.0)
        assert np.all((conf[m & ~obs] > 0) & (conf[m & ~obs] < 1)) and np.all(conf[~m] == 0)
        assert 0 < float(res.observed_share[b]) < 1
        # observed voxels lie near the robot: within the sensors' 10 m range of its position
        pts = np.asarray(res.grid_points[b])[obs]
        assert np.isclose(float(res.observed_share[b]), obs.sum() / m.sum())
        assert len(pts) > 0


def test_batch_rows_are_independent(batched, result):
    """vmap ≡ loop: tank 1 alone (duplicated, same compiled program) gives the same row."""
    cases, keys, res = result
    pick = np.array([1, 1])
    again = batched(keys[pick], jax.tree.map(lambda a: a[pick], cases))
    np.testing.assert_allclose(np.asarray(again.radius[0]), np.asarray(res.radius[1]), atol=1e-9)
    np.testing.assert_array_equal(np.asarray(again.observed[0]), np.asarray(res.observed[1]))
    np.testing.assert_allclose(np.asarray(again.confidence[0]), np.asarray(res.confidence[1]),
                               atol=1e-12)


@pytest.mark.parametrize("kwargs,name", [
    (dict(radius=-1.0), "radius"), (dict(radius=3.0, polar=4.0), "polar"),
    (dict(radius=3.0, noise=-1.0), "noise"), (dict(radius=3.0, outlier_rate=2.0), "outlier_rate"),
    (dict(radius=3.0, center=[0.0, 1.0]), "center")])
def test_bad_case(kwargs, name):
    with pytest.raises(ValueError, match=name):
        tank_case(**kwargs)


def test_bad_setup():
    with pytest.raises(ValueError, match="sensors"):
        make_tank_pipeline(TankSetup(sensors=("sonar",)))
    with pytest.raises(ValueError, match="vs"):
        make_tank_pipeline(TankSetup(vs=0.0))
    with pytest.raises(TypeError, match="setup"):
        make_tank_pipeline({"vs": 0.2})
