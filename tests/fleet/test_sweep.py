"""Parameter sweeps and gradient tuning of the fleet (ds_jax.fleet._sweep, _tune).

Oracles: numpy scaling of the engine's MF vertices; the leader's switch rule (a larger
threshold must hand the leader to the avoider earlier on a course with an obstacle dead
ahead); a decreasing loss for the tuner.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ds_jax import fleet
from ds_jax.fleet._scene import Course, make_obstacles
from ds_jax.fleet._sim import FlightSetup, cached_flight, default_flight_config
from ds_jax.fleet._sweep import (
    apply_settings,
    check_axes,
    grid_values,
    parse_mf,
    scale_variable,
    sweep,
)
from ds_jax.fleet._tune import flight_loss, tune

P = fleet.default_params()
C = fleet.default_config()
F = default_flight_config()
SETUP = FlightSetup(mode="kinematic", dt=0.01, substeps=5, horizon_s=8.0, n_face=1,
                    sensing="omniscient", capacity=2)


def column_course():
    """A column dead ahead: x 4.7..5.3, |y| <= 0.3 (the leader meets it at x = 4.7)."""
    obs = make_obstacles(boxes=[((5.0, 0.0, 2.5), (0.3, 0.3, 2.5))], capacity=2)
    return Course(jnp.asarray([0.0, 0.0, 2.0]), jnp.asarray([12.0, 0.0, 2.0]), obs)


def test_scale_variable_matches_numpy():
    got = scale_variable(P, "deviation", "out", 0, 0.5).deviation.outputs[0]
    ref = P.deviation.outputs[0]
    for t_got, t_ref in zip(got.terms, ref.terms):  # Triangle (a, b, c, height)
        want = np.asarray(t_ref).copy()
        want[:-1] *= 0.5
        np.testing.assert_allclose(np.asarray(t_got), want)
    np.testing.assert_allclose(np.asarray(got.range), [-75.0, 75.0])
    # an input variable; the other variables and engines are untouched
    p2 = scale_variable(P, "worker_vx", "in", 0, 2.0)
    np.testing.assert_allclose(np.asarray(p2.worker_vx.inputs[0].terms[3])[:4],
                               2.0 * np.asarray(P.worker_vx.inputs[0].terms[3])[:4])
    for a, b in zip(jax.tree.leaves(p2.worker_vx.outputs), jax.tree.leaves(P.worker_vx.outputs)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # the scaled engine's output = the default engine's output on the scaled input
    from ds_jax.fleet._control import _fis

    fis = jax.jit(lambda p, x: _fis(p, "worker_vx", "product", x))
    x = jnp.asarray([0.37])
    np.testing.assert_allclose(np.asarray(fis(p2, 2.0 * x)), np.asarray(fis(P, x)),
                               atol=1e-12)
    _, c3, f3 = apply_settings(P, C, F, ["switch_distance", "hold_s"], [1.5, 3.0])
    assert float(c3.switch_distance) == 1.5 and float(f3.hold_s) == 3.0


def test_sweep_grid_shape_and_switch_monotone():
    fly = cached_flight(SETUP)
    course = jax.tree.map(lambda x: jnp.stack([x, x]), column_course())
    keys = jax.random.split(jax.random.key(0), 2)
    axes = {"switch_distance": [1.0, 2.0], "mf:deviation.out0": [0.5, 1.0, 1.5]}
    res = sweep(fly, keys, P, C, course, axes)
    assert res.collision_rate.shape == (2, 3) and res.deviation_p95_m.shape == (2, 3)
    assert res.metrics["first_avoid_time_s"].shape == (2, 3, 2)
    assert np.all(np.isfinite(res.first_avoid_s))
    # a larger switch threshold hands the leader to the avoider earlier (for every MF scale)
    assert np.all(res.first_avoid_s[1] < res.first_avoid_s[0])
    # at the threshold distance: the leader, cruising at <= 0.6775 m/s from x = 0, meets the
    # 2 m threshold 1 m before the 1 m threshold: >= 1 / 0.6775 s earlier
    assert np.all(res.first_avoid_s[0] - res.first_avoid_s[1] >= 1.0 / 0.6775 - 0.05)
    np.testing.assert_allclose(grid_values(check_axes(axes))[4], [2.0, 1.0])


def test_tune_lowers_loss():
    setup = FlightSetup(mode="kinematic", dt=0.01, substeps=5, horizon_s=3.0, n_face=1,
                        sensing="omniscient", capacity=2, switch="smooth")
    fly = cached_flight(setup)
    course = jax.tree.map(lambda x: x[None], column_course())
    keys = jax.random.split(jax.random.key(1), 1)
    fj = F._replace(start_jitter=jnp.asarray(0.02))
    res = tune(fly, keys, P, C, course, ["mf:worker_vx.out0"], steps=3, lr=0.2, fcfg=fj)
    assert len(res.history) == 4 and all(np.isfinite(res.history))
    assert res.history[-1] < res.history[0]
    # workers lag their slots while the leader accelerates: more speed lowers the loss
    assert res.values["mf:worker_vx.out0"] > 1.0
    with pytest.raises(ValueError, match="kinematic"):
        tune(_MjxLike(fly), keys, P, C, course, ["mf:worker_vx.out0"], steps=1)
    with pytest.raises(ValueError, match="steps"):
        tune(fly, keys, P, C, course, ["mf:worker_vx.out0"], steps=0)
    f = fly(keys[0], P, C, jax.tree.map(lambda x: x[0], course), fj)
    assert np.isfinite(float(flight_loss(f, jax.tree.map(lambda x: x[0], course))))


class _MjxLike:
    """A stand-in for an MJX flight (only its setup is read before the mode check)."""

    def __init__(self, fly):
        self.setup = fly.setup._replace(mode="mjx")


def test_bad_axes():
    with pytest.raises(ValueError, match="mf:"):
        check_axes({"mf:nope": [1.0]})
    with pytest.raises(ValueError, match="unknown engine"):
        parse_mf("mf:nope.in0")
    with pytest.raises(ValueError, match="variable"):
        parse_mf("mf:worker_vx.in3")
    with pytest.raises(ValueError, match="> 0"):
        check_axes({"mf:deviation.out0": [0.0, 1.0]})
    with pytest.raises(ValueError, match="non-empty"):
        check_axes({})
    with pytest.raises(ValueError, match="finite"):
        check_axes({"switch_distance": [np.nan]})
    assert np.isinf(check_axes({"deviation_rate_dps": [6.0, np.inf]})["deviation_rate_dps"][1])
    with pytest.raises(ValueError, match="> 0"):
        check_axes({"deviation_rate_dps": [0.0]})
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        check_axes({"worker_heading_gate": [1.5]})
    # the constraints are the configuration validators' own
    with pytest.raises(ValueError, match=r"leader_wait_m.*>= 0"):
        check_axes({"leader_wait_m": [0.1, -0.1]})
    with pytest.raises(ValueError, match=r"worker_lookahead_m.*>= 0"):
        check_axes({"worker_lookahead_m": [-0.1]})
    assert check_axes({"worker_lookahead_m": [0.0, 0.1]})["worker_lookahead_m"][1] == 0.1
    with pytest.raises(ValueError, match=r"worker_lateral_gain.*>= 0"):
        check_axes({"worker_lateral_gain": [-1.0]})
    with pytest.raises(ValueError, match=r"memory_s.*finite"):
        check_axes({"memory_s": [np.inf]})
    with pytest.raises(ValueError, match=r"cube_half.*> 0"):
        check_axes({"cube_half": [0.0]})
