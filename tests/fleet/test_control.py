"""Leader and worker control (ch.4 §III-A, §III-B, Alg.1, eq.2-3).

Oracles: the literal Alg.1 pseudocode in numpy; outputs at points where one rule (or two,
computed by hand) fires, read off the shipped .fll tables (product inference: the centre
(b + c)/2 of the consequent; Mamdani: a numpy midpoint-rule centroid); ds_jax.fuzzy's
general engine for the compact product evaluator; central finite differences for grads.
"""

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ds_jax import fleet
from ds_jax.fleet._config import _engines, _inference_fns
from ds_jax.fuzzy import evaluate

P = fleet.default_params()
C = fleet.default_config()
# static options spelled out as the public wrappers pass them, so that tests and wrappers
# share one jit cache entry per option
LEADER = functools.partial(fleet.leader_command_core, inference="product", switch="hard")
WORKER = functools.partial(fleet.worker_command_core, inference="product")


def F(v):
    """A strongly typed float64 array (a weak-typed leaf would retrace the cores)."""
    return jnp.asarray(v, jnp.float64)

# centres (b + c) / 2 of the consequent sets (Table 2; worker sets x4; Table 3)
VX_A1, VX_A2, VX_A4 = 0.0, 0.15, (0.355 + 1.0) / 2
WZ_A1, WZ_A2, WZ_A5 = (-1.0 - 0.75) / 2, -0.375, (0.625 + 1.0) / 2
VZ_A1, VZ_A5 = (-1.0 - 0.35) / 2, (0.4 + 1.0) / 2
T3_A1, T3_A4, T3_A5 = (-1.3 - 0.6) / 2, 0.3, (0.6 + 1.3) / 2
W_VZ = {"A1": (-4.0 - 1.4) / 2, "A4": 0.8, "A5": (1.6 + 4.0) / 2}
W_WZ = {"A1": (-4.0 - 3.0) / 2, "A4": 1.5, "A5": (2.5 + 4.0) / 2}


def obs(pos=(0.0, 0.0, 0.0), yaw=0.0, vel=(0.0, 0.0, 0.0, 0.0)):
    return fleet.DroneObs(jnp.asarray(pos, float), jnp.asarray([0.0, 0.0, yaw]),
                          jnp.asarray(vel, float))


def alg1_deg(rp, yaw, dp):
    """ch.4 Alg.1 as printed (radians), converted to degrees at the end."""
    ad = math.atan2(dp[1] - rp[1], dp[0] - rp[0])
    if ad < 0:
        ad = math.pi + (math.pi - abs(ad))
    da = ad - yaw
    if abs(da) > math.pi:
        da = 2 * math.pi - abs(da)
        if yaw < ad:
            da = -da
    return math.degrees(da)


# ------------------------------------------------------------------------ δa, δe, δz

D = math.radians


@pytest.mark.parametrize("rp, yaw, dp, want", [
    ((0, 0, 0), 0.0, (1, 0, 0), 0.0),
    ((0, 0, 0), 0.0, (0, 1, 0), 90.0),
    ((0, 0, 0), 0.0, (0, -1, 0), -90.0),
    ((0, 0, 0), 0.0, (-1, 0, 0), 180.0),  # behind: +180, not -180
    ((0, 0, 0), D(170), (1, 0, 0), -170.0),
    ((0, 0, 0), D(-170), (math.cos(D(170)), math.sin(D(170)), 0), -20.0),  # wrap-around
    ((0, 0, 0), D(170), (math.cos(D(-170)), math.sin(D(-170)), 0), 20.0),  # wrap-around
    ((0, 0, 0), D(350), (1, 0, 0), 10.0),  # yaw given in [0, 360)
    ((0, 0, 0), 3 * math.pi, (1, 0, 0), 180.0),  # unwrapped yaw
    ((1, 1, 5), D(45), (2, 2, 0), 0.0),  # the height difference plays no part
    ((2, -1, 0), D(90), (1, -1, 3), 90.0),
])
def test_delta_a_constructed(rp, yaw, dp, want):
    got = float(fleet.delta_a(jnp.asarray(rp, float), yaw, jnp.asarray(dp, float)))
    assert got == pytest.approx(want, abs=1e-9)
    assert -180.0 < got <= 180.0


def test_delta_a_matches_printed_alg1():
    rng = np.random.default_rng(1)
    for lo, hi in ((-math.pi, math.pi), (0.0, 2 * math.pi)):
        rp = rng.normal(size=(300, 3)) * 5
        dp = rng.normal(size=(300, 3)) * 5
        yaw = rng.uniform(lo, hi, 300)
        got = np.asarray(jax.vmap(fleet.delta_a)(jnp.asarray(rp), jnp.asarray(yaw),
                                                 jnp.asarray(dp)))
        want = np.array([alg1_deg(a, y, b) for a, y, b in zip(rp, yaw, dp)])
        np.testing.assert_allclose(got, want, atol=1e-9)


def test_delta_e_z_and_safe_gradient():
    rp, dp = jnp.array([1.0, 2.0, 3.0]), jnp.array([4.0, 6.0, -9.0])
    assert float(fleet.delta_e(rp, dp)) == pytest.approx(13.0)  # 3-4-12
    assert float(fleet.delta_z(rp, dp)) == pytest.approx(-12.0)  # eq.3: Dp.z - Rp.z
    g = jax.grad(fleet.delta_e)(rp, rp)
    assert np.all(np.asarray(g) == 0.0)


def test_heading_frames_round_trip():
    v = jnp.array([1.0, 2.0, 3.0])
    h = fleet.world_to_heading(v, D(90))
    np.testing.assert_allclose(h, [2.0, -1.0, 3.0], atol=1e-12)
    np.testing.assert_allclose(fleet.heading_to_world(h, D(90)), v, atol=1e-12)


# ------------------------------------------------------------- compact product engine


@pytest.mark.parametrize("field", ["leader_position", "obstacle_avoidance", "worker_vx",
                                   "worker_vz", "worker_wz", "deviation"])
def test_table_inference_matches_engine(field):
    eng = _engines("product")[field]
    f = _inference_fns("product")[field]
    lo = np.array([v.range[0] for v in eng.params.inputs])
    hi = np.array([v.range[1] for v in eng.params.inputs])
    x = np.random.default_rng(2).uniform(lo - 0.2 * (hi - lo), hi + 0.2 * (hi - lo),
                                         size=(150, lo.size))
    want = evaluate(eng, x)
    got = jax.jit(jax.vmap(f, in_axes=(None, 0)))(eng.params, jnp.asarray(x))
    np.testing.assert_allclose(got, want, atol=1e-12)


@pytest.mark.parametrize("field", ["sp_linear", "sp_angular", "deviation"])
def test_table_inference_tuple_inputs(field):
    """Inputs passed as a tuple, the last one shared along the vmapped axis (as the
    self-preservation field passes vx, ωz): the same outputs as the fuzzylite-semantics
    engine evaluated row by row."""
    eng = _engines("product")[field]
    f = _inference_fns("product")[field]
    assert f.takes_tuple
    lo = np.array([v.range[0] for v in eng.params.inputs])
    hi = np.array([v.range[1] for v in eng.params.inputs])
    rng = np.random.default_rng(3)
    x = rng.uniform(lo, hi, size=(120, lo.size))
    for shared in (lo[2], 0.5 * (lo[2] + hi[2]), 0.37 * lo[2] + 0.63 * hi[2], np.nan):
        x[:, 2] = shared
        want = evaluate(eng, x, nan_policy="propagate")
        got = jax.jit(jax.vmap(lambda a, b, c: f(eng.params, (a, b, c)), in_axes=(0, 0, None)))(
            jnp.asarray(x[:, 0]), jnp.asarray(x[:, 1]), jnp.asarray(shared))
        np.testing.assert_allclose(got, want, atol=1e-12)


# -------------------------------------------------------------- leader position control


@pytest.mark.parametrize("goal, yaw, want", [
    # de = 10 (A4), da = 0 (A3), dz = 0 (A3): vx A4, wz A3, vz A3
    ((10.0, 0.0, 0.0), 0.0, (VX_A4, 0.0, 0.0, 0.0)),
    # de = 10 (A4), da = 0, dz = 6 (A5): vz A5
    ((8.0, 0.0, 6.0), 0.0, (VX_A4, 0.0, VZ_A5, 0.0)),
    # de = 10, da = 120 (A5): vx A1, wz A5
    ((10 * math.cos(D(120)), 10 * math.sin(D(120)), 0.0), 0.0, (VX_A1, 0.0, 0.0, WZ_A5)),
    # leader facing +y, goal at bearing 40 deg, 3 m: de A3, da = -50 (A2): vx A2, wz A2
    ((3 * math.cos(D(40)), 3 * math.sin(D(40)), 0.0), D(90), (VX_A2, 0.0, 0.0, WZ_A2)),
    # goal behind and 10 m below: de = 10.44 (A4), da = 180 (A5), dz = -10 (A1)
    ((-3.0, 0.0, -10.0), 0.0, (VX_A1, 0.0, VZ_A1, WZ_A5)),
])
def test_leader_position_single_rule(goal, yaw, want):
    cmd, info = LEADER(P, C, obs(yaw=yaw), jnp.asarray(goal), jnp.zeros(3), False)
    np.testing.assert_allclose(cmd, want, atol=1e-12)
    assert float(info.switch) == 0.0


def test_leader_position_mamdani_centroid():
    # de = 10, da = 0, dz = 0 fire one rule per output: vx A4, wz A3, vz A3. Mamdani =
    # midpoint-rule centroid (1000 points) of the consequent set inside the output range.
    xs = (np.arange(1000) + 0.5) / 1000
    a, b, c, d = 0.25, 0.355, 1.0, 1.5
    mu = np.clip(np.minimum((xs - a) / (b - a), (d - xs) / (d - c)), 0, 1)
    want_vx = np.sum(mu * xs) / np.sum(mu)
    cmd, _ = fleet.leader_command(P, C, obs(), [10.0, 0, 0], inference="mamdani")
    np.testing.assert_allclose(cmd, [want_vx, 0.0, 0.0, 0.0], atol=1e-9)


# ------------------------------------------------------------------ obstacle avoidance


@pytest.mark.parametrize("yaw, obstacle, want", [
    # de = 1 (Close), dy = 0 (Face), dz = 0 (Front): vy A3, vz A4 (the climb tie-break)
    (0.0, (1.0, 0.0, 0.0), (0.0, 0.0, T3_A4, 0.0)),
    # facing +y, obstacle world (1.5, 0.5) -> heading (0.5, -1.5): Right -> vy A5 (left)
    (D(90), (1.5, 0.5, 0.0), (0.0, T3_A5, T3_A4, 0.0)),
    # dz = -1: Below 2/3, Front 1/3 -> vz = 2/3 * A5 + 1/3 * A4
    (0.0, (0.5, 0.0, -1.0), (0.0, 0.0, 2 / 3 * T3_A5 + 1 / 3 * T3_A4, 0.0)),
    # dz = 1.8: Above only -> vz A1 (down)
    (0.0, (0.3, 0.0, 1.8), (0.0, 0.0, T3_A1, 0.0)),
])
def test_obstacle_avoidance_single_rule(yaw, obstacle, want):
    cmd, info = LEADER(P, C, obs(yaw=yaw), jnp.array([10.0, 0, 0]), jnp.asarray(obstacle),
                       True)
    np.testing.assert_allclose(info.avoid_cmd, want, atol=1e-12)
    np.testing.assert_allclose(cmd, want, atol=1e-12)  # closer than 2.5 m: avoiding
    assert float(info.switch) == 1.0


def test_no_obstacle_means_position_control():
    cmd, info = LEADER(P, C, obs(), jnp.array([10.0, 0, 0]), jnp.array([0.5, 0, 0]), False)
    np.testing.assert_allclose(cmd, [VX_A4, 0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(info.avoid_cmd, 0.0, atol=1e-12)
    assert float(info.switch) == 0.0 and float(info.obs_de) == fleet.FAR


# ------------------------------------------------------------------------------ switch


def test_hard_switch_threshold():
    goal = jnp.array([10.0, 0, 0])
    # 2.4 m ahead: Close 0.5, Far 0.5, both -> vz A4, vy A3: avoidance (0, 0, 0.3, 0)
    cmd, info = LEADER(P, C, obs(), goal, jnp.array([2.4, 0, 0]), True)
    np.testing.assert_allclose(cmd, [0, 0, T3_A4, 0], atol=1e-12)
    cmd, info = LEADER(P, C, obs(), goal, jnp.array([2.6, 0, 0]), True)
    np.testing.assert_allclose(cmd, [VX_A4, 0, 0, 0], atol=1e-12)
    assert float(info.switch) == 0.0


def test_avoid_yaw_weight_keeps_goal_heading():
    goal = jnp.array([10 * math.cos(D(120)), 10 * math.sin(D(120)), 0.0])
    cfg = C._replace(avoid_yaw_weight=F(1.0))
    cmd, _ = LEADER(P, cfg, obs(), goal, jnp.array([1.0, 0, 0]), True)
    np.testing.assert_allclose(cmd, [0, 0, T3_A4, WZ_A5], atol=1e-12)
    cmd, _ = LEADER(P, C, obs(), goal, jnp.array([1.0, 0, 0]), True)
    np.testing.assert_allclose(cmd, [0, 0, T3_A4, 0.0], atol=1e-12)


def test_smooth_switch_blends():
    goal = jnp.array([10.0, 0, 0])
    # at the threshold s = 1/2: mean of avoidance (0, 0, vz, 0) and position (vx, 0, 0, 0)
    cmd, info = LEADER(P, C, obs(), goal, jnp.array([2.5, 0, 0]), True, switch="smooth")
    # at 2.5 m only Far fires: vz A4 = 0.3
    np.testing.assert_allclose(cmd, [VX_A4 / 2, 0, T3_A4 / 2, 0], atol=1e-12)
    assert float(info.switch) == pytest.approx(0.5)
    for d in (1.0, 4.0):  # 15 widths from the threshold: as the hard switch
        ob = jnp.array([d, 0.3, 0.2])
        a, _ = LEADER(P, C, obs(), goal, ob, True, switch="smooth")
        b, _ = LEADER(P, C, obs(), goal, ob, True, switch="hard")
        np.testing.assert_allclose(a, b, atol=1e-6)


GOAL_AHEAD = jnp.array([10.0, 0, 0])
OBS_BLEND = jnp.array([2.55, 0.0, 0.0])  # s = sigmoid((2.5 - 2.55) / 0.1) = sigmoid(-0.5)


def _vx_blend(params, cfg):
    """Leader vx behind the smooth switch (avoidance has vx = 0: vx = (1 - s) vx_pos)."""
    return LEADER(params, cfg, obs(), GOAL_AHEAD, OBS_BLEND, True, switch="smooth")[0][0]


def _with_vx_a4_b(theta):
    lp = P.leader_position
    out0 = lp.outputs[0]
    terms = list(out0.terms)
    terms[3] = terms[3].at[1].set(theta)
    lp = lp._replace(outputs=(out0._replace(terms=tuple(terms)),) + tuple(lp.outputs[1:]))
    return P._replace(leader_position=lp)


def test_grad_through_smooth_blend_matches_fd():
    gp, gc = jax.jit(jax.grad(_vx_blend, argnums=(0, 1)))(P, C)
    assert all(np.all(np.isfinite(x)) for x in jax.tree.leaves((gp, gc)))
    g_theta = gp.leader_position.outputs[0].terms[3][1]  # vx A4 vertex b (0.355)
    g_thr = gc.switch_distance
    h = 1e-6
    fd_theta = (_vx_blend(_with_vx_a4_b(0.355 + h), C)
                - _vx_blend(_with_vx_a4_b(0.355 - h), C)) / (2 * h)
    fd_thr = (_vx_blend(P, C._replace(switch_distance=C.switch_distance + h))
              - _vx_blend(P, C._replace(switch_distance=C.switch_distance - h))) / (2 * h)
    np.testing.assert_allclose(g_theta, fd_theta, rtol=1e-6)
    np.testing.assert_allclose(g_thr, fd_thr, rtol=1e-6)
    # closed form: vx = (1 - s) (b + c) / 2 -> d/db = (1 - s) / 2, s = sigmoid(-0.5)
    s = 1 / (1 + math.exp(0.5))
    np.testing.assert_allclose(g_theta, (1 - s) / 2, rtol=1e-9)
    # d/dthr = -vx s (1 - s) / width
    np.testing.assert_allclose(g_thr, -VX_A4 * s * (1 - s) / 0.1, rtol=1e-9)


# ------------------------------------------------------------------------------ worker


@pytest.mark.parametrize("slot, want", [
    # de = 0.5 (A4): vx A4; dz = 0: vz A3; da = 0: wz A3
    ((0.5, 0.0, 0.0), (VX_A4, 0.0, 0.0, 0.0)),
    # de = 3.04 -> clipped to 1 m (A4); dz = 3 (A5); da = -120 (A1)
    ((0.5 * math.cos(D(-120)), 0.5 * math.sin(D(-120)), 3.0),
     (VX_A4, 0.0, W_VZ["A5"], W_WZ["A1"])),
    # slot behind and 8 m below: dz -> -5 (A1), da = 180 (A5)
    ((-2.0, 0.0, -8.0), (VX_A4, 0.0, W_VZ["A1"], W_WZ["A5"])),
    # de = 0.12: A2 0.6, A3 0.4 -> vx = 0.6 * 0.15 + 0.4 * 0.25
    ((0.12, 0.0, 0.0), (0.6 * 0.15 + 0.4 * 0.25, 0.0, 0.0, 0.0)),
])
def test_worker_single_input_fis(slot, want):
    cmd, _ = WORKER(P, C, obs(), jnp.asarray(slot), 0.0)
    np.testing.assert_allclose(cmd, want, atol=1e-12)


def test_worker_inputs_clipped_to_universes():
    a, _ = WORKER(P, C, obs(), jnp.array([1.0, 0, 0]), 0.0)
    b, ib = WORKER(P, C, obs(), jnp.array([30.0, 0, 0]), 0.0)
    np.testing.assert_allclose(a, b, atol=1e-15)
    assert float(ib.de) == pytest.approx(30.0)  # the info keeps the raw distance
    a, _ = WORKER(P, C, obs(), jnp.array([0.0, 0, 5.0]), 0.0)
    b, _ = WORKER(P, C, obs(), jnp.array([0.0, 0, 50.0]), 0.0)
    np.testing.assert_allclose(a[2], b[2], atol=1e-15)


def test_worker_align_radius():
    # slot 0.5 m straight above: inside the align radius da = slot_yaw - yaw = 60 deg:
    # A4 (90-60)/40 = 0.75, A5 (60-50)/50 = 0.2 -> wz = (0.75*1.5 + 0.2*3.25) / 0.95
    cmd, info = WORKER(P, C, obs(), jnp.array([0.0, 0, 0.5]), D(60))
    wz = (0.75 * W_WZ["A4"] + 0.2 * W_WZ["A5"]) / 0.95
    np.testing.assert_allclose(cmd, [VX_A4, 0, W_VZ["A4"], wz], atol=1e-12)
    assert float(info.da) == pytest.approx(60.0)
    # literal thesis (radius 0): Alg.1 bearing of atan2(0, 0) = 0 -> no rotation
    cfg = C._replace(worker_align_radius=F(0.0))
    cmd, _ = WORKER(P, cfg, obs(), jnp.array([0.0, 0, 0.5]), D(60))
    assert float(cmd[3]) == pytest.approx(0.0, abs=1e-12)


def test_worker_lookahead():
    # slot 0.5 m to the left (bearing 90 deg), formation heading +x, look-ahead 0.5 m: the
    # worker turns towards (0.5, 0.5, 0) (bearing 45 deg), i.e. the same wz as a worker
    # whose slot is there; vx (δe, gate) and the info still refer to the slot itself
    slot = jnp.array([0.0, 0.5, 0.0])
    cfg = C._replace(worker_lookahead_m=F(0.5))
    cmd, info = WORKER(P, cfg, obs(), slot, F(0.0))
    at45, _ = WORKER(P, C, obs(), jnp.array([0.5, 0.5, 0.0]), F(0.0))
    assert float(cmd[3]) == pytest.approx(float(at45[3]), abs=1e-12)
    assert 0.0 < float(cmd[3]) < float(WORKER(P, C, obs(), slot, F(0.0))[0][3])
    assert float(cmd[0]) == pytest.approx(VX_A4, abs=1e-12)  # δe = 0.5 m (A4), no gate
    assert float(info.da) == pytest.approx(90.0)
    gated, _ = WORKER(P, cfg._replace(worker_heading_gate=F(1.0)), obs(), slot, F(0.0))
    assert float(gated[0]) == pytest.approx(0.0, abs=1e-12)  # cos 90 deg = 0
    # a worker 0.3 m ahead of its slot: without look-ahead it turns round (δa = 180 deg),
    # with 0.5 m it keeps facing forward (the point 0.2 m ahead: δa = 0, no turn) and,
    # gated, waits for the slot (vx = 0)
    behind = jnp.array([-0.3, 0.0, 0.0])
    turn, _ = WORKER(P, C._replace(worker_heading_gate=F(1.0)), obs(), behind, F(0.0))
    assert abs(float(turn[3])) > 1.0
    wait, _ = WORKER(P, cfg._replace(worker_heading_gate=F(1.0)), obs(), behind, F(0.0))
    np.testing.assert_allclose(np.asarray(wait)[[0, 3]], [0.0, 0.0], atol=1e-12)


def test_worker_lateral_gain():
    # the thesis worker has no vy; with gain k the slot's lateral offset in the worker's
    # heading frame (left > 0) gives vy = k · offset, clipped to ±1 m/s; a worker facing
    # +y (yaw 90 deg) sees a slot at world (+0.3, 0) as 0.3 m to its right
    slot = jnp.array([0.2, 0.3, 0.0])
    assert float(WORKER(P, C, obs(), slot, F(0.0))[0][1]) == 0.0
    cfg = C._replace(worker_lateral_gain=F(2.0))
    cmd, _ = WORKER(P, cfg, obs(), slot, F(0.0))
    assert float(cmd[1]) == pytest.approx(0.6, abs=1e-12)
    base, _ = WORKER(P, C, obs(), slot, F(0.0))
    np.testing.assert_array_equal(np.asarray(cmd)[[0, 2, 3]], np.asarray(base)[[0, 2, 3]])
    turned = obs(yaw=np.pi / 2)
    cmd, _ = WORKER(P, cfg, turned, jnp.array([0.3, 0.0, 0.0]), F(0.0))
    assert float(cmd[1]) == pytest.approx(-0.6, abs=1e-12)
    far, _ = WORKER(P, cfg, obs(), jnp.array([0.0, -5.0, 0.0]), F(0.0))
    assert float(far[1]) == -1.0


def test_clip_command():
    got = fleet.clip_command(C, jnp.array([3.0, 4.0, 5.0, -6.0]))
    np.testing.assert_allclose(got, [1.2, 1.6, 4.0, -4.0], atol=1e-12)
    np.testing.assert_allclose(fleet.clip_command(C, jnp.zeros(4)), 0.0)


# ------------------------------------------------------------ jit, vmap, retrace, smoke


def _random_leaders(n, seed):
    rng = np.random.default_rng(seed)
    return (fleet.DroneObs(jnp.asarray(rng.normal(size=(n, 3))),
                           jnp.asarray(rng.uniform(-3, 3, (n, 3))),
                           jnp.asarray(rng.normal(size=(n, 4)))),
            jnp.asarray(rng.normal(size=(n, 3)) * 6), jnp.asarray(rng.normal(size=(n, 3)) * 2))


def test_vmap_equals_loop_and_jit_equals_eager():
    leaders, goals, obstacles = _random_leaders(8, 3)
    valid = jnp.arange(8) % 3 != 0
    vm = jax.jit(jax.vmap(LEADER, in_axes=(None, None, 0, 0, 0, 0)))
    got = vm(P, C, leaders, goals, obstacles, valid)
    for i in range(8):
        li = jax.tree.map(lambda x, i=i: x[i], leaders)
        want = LEADER(P, C, li, goals[i], obstacles[i], valid[i])
        jax.tree.map(lambda a, b, i=i: np.testing.assert_allclose(a[i], b, atol=1e-12), got,
                     want)
    li = jax.tree.map(lambda x: x[1], leaders)
    jitted = WORKER(P, C, li, goals[1], 0.2)[0]
    with jax.disable_jit():
        eager = WORKER(P, C, li, goals[1], 0.2)[0]
    np.testing.assert_allclose(eager, jitted, atol=1e-12)


def test_sweep_over_config():
    thr = F([1.0, 2.0, 3.0])
    cfgs = C._replace(switch_distance=thr)
    axes = C._replace(**{f: (0 if f == "switch_distance" else None) for f in C._fields})
    f = jax.vmap(lambda c: LEADER(P, c, obs(), jnp.array([10.0, 0, 0]),
                                  jnp.array([2.4, 0, 0]), True)[0], in_axes=(axes,))
    got = f(cfgs)
    np.testing.assert_allclose(got[:, 0], [VX_A4, VX_A4, 0.0], atol=1e-12)


def test_no_retrace_on_second_call():
    leaders, goals, obstacles = _random_leaders(2, 4)
    a = jax.tree.map(lambda x: x[0], leaders)
    b = jax.tree.map(lambda x: x[1], leaders)
    fleet.leader_command(P, C, a, goals[0], obstacles[0])
    n0 = fleet.leader_command_core._cache_size()
    fleet.leader_command(P, C, b, goals[1], obstacles[1])
    fleet.leader_command(P, C._replace(switch_distance=jnp.asarray(1.7)), b, goals[1])
    assert fleet.leader_command_core._cache_size() == n0
    fleet.worker_command(P, C, a, goals[0])
    n1 = fleet.worker_command_core._cache_size()
    fleet.worker_command(P, C, b, goals[1], 0.4)
    assert fleet.worker_command_core._cache_size() == n1


@pytest.mark.parametrize("inference", ["product", "mamdani"])
def test_public_wrappers_smoke(inference):
    leaders, goals, obstacles = _random_leaders(1, 5)
    li = jax.tree.map(lambda x: x[0], leaders)
    cmd, _ = fleet.leader_command(P, C, li, goals[0], obstacles[0], inference=inference)
    assert cmd.shape == (4,) and np.all(np.isfinite(cmd))
    cmd, _ = fleet.worker_command(P, C, li, goals[0], inference=inference)
    assert cmd.shape == (4,) and np.all(np.isfinite(cmd))


# ---------------------------------------------------------------------------- bad input


def test_bad_input_raises():
    me, goal = obs(), jnp.array([1.0, 0, 0])
    nan_me = obs(pos=(np.nan, 0.0, 0.0))
    with pytest.raises(ValueError, match="leader.pos"):
        fleet.leader_command(P, C, nan_me, goal)
    with pytest.raises(ValueError, match="goal"):
        fleet.leader_command(P, C, me, jnp.ones(2))
    with pytest.raises(ValueError, match="goal"):
        fleet.leader_command(P, C, me, jnp.array([np.inf, 0, 0]))
    with pytest.raises(ValueError, match="obstacle"):
        fleet.leader_command(P, C, me, goal, jnp.array([np.nan, 0, 0]))
    with pytest.raises(ValueError, match="switch"):
        fleet.leader_command(P, C, me, goal, switch="soft")
    with pytest.raises(ValueError, match="inference"):
        fleet.leader_command(P, C, me, goal, inference="sugeno")
    with pytest.raises(ValueError, match="switch_width"):
        fleet.leader_command(P, C._replace(switch_width=jnp.asarray(-1.0)), me, goal)
    with pytest.raises(ValueError, match="vd_cruiser"):
        fleet.leader_command(P, C._replace(vd_cruiser=jnp.zeros((3, 2))), me, goal)
    with pytest.raises(TypeError, match="cfg"):
        fleet.leader_command(P, dict(C._asdict()), me, goal)
    with pytest.raises(TypeError, match="params"):
        fleet.leader_command(C, C, me, goal)
    with pytest.raises(ValueError, match="worker.vel"):
        fleet.worker_command(P, C, fleet.DroneObs(me.pos, me.rpy, jnp.zeros(3)), goal)
    with pytest.raises(ValueError, match="slot"):
        fleet.worker_command(P, C, me, jnp.array([np.nan, 0, 0]))
    with pytest.raises(TypeError, match="DroneObs"):
        fleet.worker_command(P, C, (me.pos, me.rpy, me.vel), goal)


@pytest.mark.parametrize("bearing_deg", [0.0, 60.0, 90.0, 135.0])
def test_worker_heading_gate(bearing_deg):
    # slot 0.5 m away at bearing b (δe in A4, δz 0): with gate g the FIS's vx is scaled by
    # (1 - g) + g·max(cos b, 0); vz and ωz are the ungated ones
    b = D(bearing_deg)
    slot = jnp.asarray([0.5 * math.cos(b), 0.5 * math.sin(b), 0.0])
    free, _ = WORKER(P, C, obs(), slot, 0.0)
    assert float(free[0]) == pytest.approx(VX_A4, abs=1e-12)
    for g in (1.0, 0.5):
        cmd, _ = WORKER(P, C._replace(worker_heading_gate=F(g)), obs(), slot, 0.0)
        scale = (1.0 - g) + g * max(math.cos(b), 0.0)
        np.testing.assert_allclose(cmd, [VX_A4 * scale, 0.0, free[2], free[3]], atol=1e-12)
