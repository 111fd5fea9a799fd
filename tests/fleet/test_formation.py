"""Formation maintenance (ch.4 §III-D, eq.4-8 corrected) and the fleet control step.

Oracles: scipy.spatial.transform.Rotation for the rotation algebra; slots worked out by
hand for yaw = 0/90/180 deg and for deviation angles read off deviation.fll (one rule
firing: the triangle's vertex); the thesis's literal eq.4 in numpy.
"""

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ds_jax import fleet

P = fleet.default_params()
C = fleet.default_config()
SLOTS = functools.partial(fleet.formation_slots_core, inference="product", order="thesis")
# the static options spelled out as the public wrapper passes them: one jit cache entry
FLEET = functools.partial(fleet.fleet_commands_core, inference="product", switch="hard",
                          order="thesis", n_face=8)
VD = np.array([[-1.5, 0.0, 0.0], [-1.5, 1.5, 0.0], [-1.5, -1.5, 0.0]])
VX_A4 = (0.355 + 1.0) / 2
D = math.radians
K = 2  # obstacle rows in every test (one compiled program per shape)


def F(v):
    return jnp.asarray(v, jnp.float64)


def obs(pos=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0), vel=(0.0, 0.0, 0.0, 0.0)):
    return fleet.DroneObs(F(pos), F(rpy), F(vel))


def obstacles(*pts):
    rows = list(pts) + [(0.0, 0.0, 0.0)] * (K - len(pts))
    return F(rows), jnp.arange(K) < len(pts)


def slots(leader, *pts, cfg=C, order="thesis"):
    ob, m = obstacles(*pts)
    return SLOTS(P, cfg, leader, ob, m, order=order)


# -------------------------------------------------------------------------- rotations


def test_rotations_match_scipy_and_are_orthonormal():
    rng = np.random.default_rng(0)
    for wx, wy, wz in rng.uniform(-math.pi, math.pi, (20, 3)):
        rt = np.asarray(fleet.formation_rotation(wx, wy, wz, "thesis"))
        rb = np.asarray(fleet.formation_rotation(wx, wy, wz, "body"))
        # extrinsic x, then z, then y: Ry · Rz · Rx
        np.testing.assert_allclose(rt, Rotation.from_euler("xzy", [wx, wz, wy]).as_matrix(),
                                   atol=1e-12)
        np.testing.assert_allclose(rb, Rotation.from_euler("ZYX", [wz, wy, wx]).as_matrix(),
                                   atol=1e-12)
        for r in (rt, rb):
            np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
            assert np.linalg.det(r) == pytest.approx(1.0)
    for f, axis in ((fleet.rot_x, "x"), (fleet.rot_y, "y"), (fleet.rot_z, "z")):
        np.testing.assert_allclose(f(0.7), Rotation.from_euler(axis, 0.7).as_matrix(),
                                   atol=1e-12)
    # the order matters: x -> z -> y is not x -> y -> z
    assert not np.allclose(fleet.formation_rotation(0.3, 0.5, 0.7),
                           Rotation.from_euler("xyz", [0.3, 0.5, 0.7]).as_matrix())


# ------------------------------------------------------------------------ cruiser mode


@pytest.mark.parametrize("yaw, want", [
    (0.0, VD),
    # leader facing +y: behind is -y, its left is -x
    (90.0, [[0.0, -1.5, 0.0], [-1.5, -1.5, 0.0], [1.5, -1.5, 0.0]]),
    (180.0, [[1.5, 0.0, 0.0], [1.5, -1.5, 0.0], [1.5, 1.5, 0.0]]),
    (-90.0, [[0.0, 1.5, 0.0], [1.5, 1.5, 0.0], [-1.5, 1.5, 0.0]]),
])
def test_cruiser_slots_follow_leader_yaw(yaw, want):
    lp = np.array([3.0, -2.0, 5.0])
    got, info = slots(obs(pos=lp, rpy=(0, 0, D(yaw))))
    np.testing.assert_allclose(got, lp + np.asarray(want), atol=1e-12)  # eq.8 translation
    assert not bool(info.safe)
    np.testing.assert_allclose(np.linalg.norm(np.asarray(got) - lp, axis=1),
                               np.linalg.norm(VD, axis=1), atol=1e-12)


def test_deviation_yaw_for_obstacle_on_the_left():
    # obstacle 1 m ahead, 1.5 m left: de 1.80 (Close), dy 1.5 (Left), dz 0 (Front):
    # dyaw = A5 vertex = 150 deg, dpitch = A3 = 0 -> the back line swings right by 150 deg
    got, info = slots(obs(), (1.0, 1.5, 0.0))
    assert float(info.dyaw) == pytest.approx(150.0) and float(info.dpitch) == pytest.approx(0)
    c, s = math.cos(D(150)), math.sin(D(150))
    want = [[-1.5 * c, -1.5 * s, 0], [-1.5 * c - 1.5 * s, -1.5 * s + 1.5 * c, 0],
            [-1.5 * c + 1.5 * s, -1.5 * s - 1.5 * c, 0]]
    np.testing.assert_allclose(got, want, atol=1e-12)
    assert float(got[0, 1]) < 0  # δyaw > 0 moves the workers to the right


def test_deviation_pitch_and_the_thesis_order_pitfall():
    # obstacle below: de 2.06 (Close), dz -1.8 (Below) -> dpitch = A5 vertex = 150 deg
    got, info = slots(obs(), (1.0, 0.0, -1.8))
    assert float(info.dpitch) == pytest.approx(150.0) and float(info.dyaw) == pytest.approx(0)
    c, s = math.cos(D(150)), math.sin(D(150))
    np.testing.assert_allclose(got[0], [-1.5 * c, 0.0, 1.5 * s], atol=1e-12)  # lifted
    # leader facing +y, same obstacle in its heading frame (1 m ahead, 1.8 m below)
    leader = obs(rpy=(0, 0, D(90)))
    thesis, _ = slots(leader, (0.0, 1.0, -1.8))
    body, _ = slots(leader, (0.0, 1.0, -1.8), order="body")
    # thesis order Ry(δpitch)·Rz(yaw): the pitch turns about the world y axis, along which
    # the middle worker now sits: it does not move (DESIGN erratum 4 order, documented)
    np.testing.assert_allclose(thesis[0], [0.0, -1.5, 0.0], atol=1e-12)
    # body order Rz(yaw)·Ry(δpitch): the middle worker is lifted as at yaw 0
    np.testing.assert_allclose(body[0], [0.0, -1.5 * c, 1.5 * s], atol=1e-12)


def test_tilt_weight():
    leader = obs(rpy=(0.0, D(10), 0.0))
    flat, _ = slots(leader)
    np.testing.assert_allclose(flat, VD, atol=1e-12)  # default: yaw only
    tilted, info = slots(leader, cfg=C._replace(tilt_weight=F(1.0)))
    want = VD @ Rotation.from_euler("y", D(10)).as_matrix().T  # eq.7 with Lw.y
    np.testing.assert_allclose(tilted, want, atol=1e-12)
    np.testing.assert_allclose(info.angles, [0.0, D(10), 0.0], atol=1e-15)


def test_thesis_eq4_as_printed_is_not_a_rotation():
    def eq4(vd, lp, yaw):  # ch.4 eq.4 literally (Lo.z read as Lw.z)
        return np.array([vd[0] * math.cos(yaw) - vd[0] * math.sin(yaw) + lp[0],
                         vd[1] * math.cos(yaw) - vd[1] * math.sin(yaw) + lp[1], lp[2]])
    lp = np.zeros(3)
    for yaw in (0.0, 45.0, 90.0):
        ours, _ = slots(obs(rpy=(0, 0, D(yaw))))
        lit = np.stack([eq4(v, lp, D(yaw)) for v in VD])
        if yaw == 0.0:
            np.testing.assert_allclose(ours, lit, atol=1e-12)  # they agree only at yaw 0
        else:
            assert not np.allclose(ours, lit)
        np.testing.assert_allclose(np.linalg.norm(ours, axis=1), np.linalg.norm(VD, axis=1))
    lit45 = np.stack([eq4(v, lp, D(45)) for v in VD])
    np.testing.assert_allclose(lit45, 0.0, atol=1e-12)  # eq.4 collapses the fleet at 45°


# --------------------------------------------------------------------------- safe mode


def test_safe_mode_trigger_and_line():
    both = ((0.2, 0.8, 0.0), (0.2, -0.8, 0.0))  # 0.82 m each side
    got, info = slots(obs(pos=(1.0, 1.0, 1.0)), *(np.add(b, 1.0) for b in both))
    assert bool(info.safe)
    np.testing.assert_allclose(got, np.array([1.0, 1.0, 1.0]) + np.asarray(C.vd_safe),
                               atol=1e-12)
    assert float(info.dyaw) == 0.0 and float(info.dpitch) == 0.0  # no deviation in line
    for pts in (((0.2, 0.8, 0.0),), ((0.2, 0.8, 0.0), (0.2, -1.2, 0.0))):
        _, info = slots(obs(), *pts)
        assert not bool(info.safe)  # one side only / one side farther than 1 m
    # facing +y the sides are ±x
    _, info = slots(obs(rpy=(0, 0, D(90))), (0.8, 0.2, 0.0), (-0.8, 0.2, 0.0))
    assert bool(info.safe)
    assert bool(fleet.safe_mode(C, obs(), F(both), jnp.array([True, True])))
    assert not bool(fleet.safe_mode(C, obs(), F(both), jnp.array([True, False])))


def test_safe_mode_roll():
    vd_safe = F([[-1.5, 0.5, 0.0], [-3.0, 0.0, 0.0], [-4.5, 0.0, 0.0]])
    cfg = C._replace(vd_safe=vd_safe, delta_roll_deg=F(90.0))
    both = ((0.2, 0.8, 0.0), (0.2, -0.8, 0.0))
    got, info = slots(obs(), *both, cfg=cfg)
    np.testing.assert_allclose(got, [[-1.5, 0.0, 0.5], [-3.0, 0, 0], [-4.5, 0, 0]],
                               atol=1e-12)  # Rx(90°): +y -> +z; the line is unchanged
    got, info = slots(obs(), (0.2, 0.8, 0.0), cfg=cfg)  # cruiser: no roll
    assert abs(float(info.angles[0])) < 1e-15


# --------------------------------------------------------------------------- fleet step


def in_formation(lp=(0.0, 0.0, 2.0), yaw=0.0):
    lp = np.asarray(lp)
    r = Rotation.from_euler("z", yaw).as_matrix()
    pos = np.concatenate([lp[None], lp + VD @ r.T])
    return fleet.DroneObs(F(pos), F(np.tile([0.0, 0.0, yaw], (4, 1))), F(np.zeros((4, 4))))


def test_fleet_step_in_formation():
    ob, m = obstacles()
    cmd, info = FLEET(P, C, in_formation(), F([20.0, 0.0, 2.0]), ob, m)
    # leader: goal 20 m ahead (de A4, da A3, dz A3); workers in their slots: de = 0 -> vx A1
    # (centre 0), dz = 0, slot yaw = own yaw; nobody inside anybody's cube
    want = np.zeros((4, 4))
    want[0, 0] = VX_A4
    np.testing.assert_allclose(cmd, want, atol=1e-12)
    assert not np.any(np.asarray(info.self_preservation.active))
    np.testing.assert_allclose(info.formation.slots, np.asarray(in_formation().pos[1:]),
                               atol=1e-12)


def test_fleet_step_self_preservation_between_drones():
    fl = in_formation()
    fl = fl._replace(pos=fl.pos.at[1].set(F([-0.6, 0.0, 2.0])))  # middle worker too close
    ob, m = obstacles()
    cmd, info = FLEET(P, C, fl, F([20.0, 0.0, 2.0]), ob, m)
    sp = info.self_preservation
    np.testing.assert_array_equal(sp.active, [True, True, False, False])
    assert int(sp.target[0]) == 1 and float(sp.escape_deg[0]) == -45.0  # behind -> Q2
    assert int(sp.target[1]) == 0 and float(sp.escape_deg[1]) == -135.0  # ahead -> Q1
    np.testing.assert_allclose(cmd, np.asarray(info.nominal) + np.asarray(sp.correction),
                               atol=1e-12)  # no clipping needed here


def test_formation_obstacle_override():
    """The closed loop's obstacle memory enters through ``formation_obstacle``: it moves
    the slots exactly as that point would as the leader's nearest obstacle, and leaves the
    leader's own command (position control, nothing in the scan) untouched."""
    ob, m = obstacles()
    goal = F([20.0, 0.0, 2.0])
    point = F([-0.8, -1.2, 2.0])  # behind-right of the leader, 1.44 m away (Close, Right)
    cmd0, info0 = FLEET(P, C, in_formation(), goal, ob, m)
    cmd, info = FLEET(P, C, in_formation(), goal, ob, m, point, jnp.asarray(True))
    want, finfo = slots(obs((0.0, 0.0, 2.0)), np.asarray(point))
    np.testing.assert_allclose(info.formation.slots, want, atol=1e-12)
    assert float(finfo.dyaw) < -100.0  # obstacle on the right: the back line swings left
    np.testing.assert_allclose(cmd[0], cmd0[0], atol=1e-12)  # leader: position control
    assert not bool(info.leader.switch) and not bool(info.obstacle_valid)
    d = np.linalg.norm(np.asarray(info.formation.slots) - np.array([0.0, 0.0, 2.0]), axis=1)
    np.testing.assert_allclose(d, np.linalg.norm(VD, axis=1), atol=1e-12)
    # formation_valid False: as without the override
    _, info2 = FLEET(P, C, in_formation(), goal, ob, m, point, jnp.asarray(False))
    np.testing.assert_allclose(info2.formation.slots, info0.formation.slots, atol=1e-12)


def test_fleet_vmap_equals_loop_and_no_retrace():
    rng = np.random.default_rng(7)
    fleets = [in_formation(lp=rng.normal(size=3) * 3, yaw=rng.uniform(-3, 3))
              for _ in range(8)]
    fleets = [f._replace(pos=f.pos + F(rng.normal(size=(4, 3)) * 0.4)) for f in fleets]
    batch = jax.tree.map(lambda *x: jnp.stack(x), *fleets)
    goals = F(rng.normal(size=(8, 3)) * 10)
    obs_b = F(rng.normal(size=(8, K, 3)) * 2)
    mask_b = jnp.asarray(rng.uniform(size=(8, K)) < 0.7)
    got = jax.jit(jax.vmap(FLEET, in_axes=(None, None, 0, 0, 0, 0)))(P, C, batch, goals,
                                                                      obs_b, mask_b)
    n0 = fleet.fleet_commands_core._cache_size()
    for i in range(8):
        want = FLEET(P, C, fleets[i], goals[i], obs_b[i], mask_b[i])
        jax.tree.map(lambda a, b, i=i: np.testing.assert_allclose(a[i], b, atol=1e-12), got,
                     want)
    assert fleet.fleet_commands_core._cache_size() <= n0 + 1  # one program for all eight fleets
    n1 = fleet.fleet_commands_core._cache_size()
    fleet.fleet_commands(P, C, fleets[0], np.array([1.0, 2.0, 3.0]), np.zeros((K, 3)),
                         np.array([False, False]))
    assert fleet.fleet_commands_core._cache_size() == n1  # the public wrapper hits the same program


# --------------------------------------------------------------------------- bad input


def test_bad_input_raises():
    fl = in_formation()
    goal = np.zeros(3)
    five = fleet.DroneObs(jnp.zeros((5, 3)), jnp.zeros((5, 3)), jnp.zeros((5, 4)))
    with pytest.raises(ValueError, match="1 leader \\+ 3 workers"):
        fleet.fleet_commands(P, C, five, goal, np.zeros((K, 3)))
    with pytest.raises(ValueError, match="fleet.pos"):
        fleet.fleet_commands(P, C, fl._replace(pos=fl.pos.at[2, 1].set(np.nan)), goal,
                             np.zeros((K, 3)))
    with pytest.raises(ValueError, match="fleet.vel"):
        fleet.fleet_commands(P, C, fl._replace(vel=jnp.zeros((4, 3))), goal,
                             np.zeros((K, 3)))
    with pytest.raises(ValueError, match="obstacles"):
        fleet.fleet_commands(P, C, fl, goal, np.zeros((K, 2)))
    with pytest.raises(ValueError, match="obstacles"):
        fleet.fleet_commands(P, C, fl, goal, np.full((K, 3), np.nan))
    with pytest.raises(ValueError, match="obstacle_mask"):
        fleet.fleet_commands(P, C, fl, goal, np.zeros((K, 3)), np.ones(K + 1, bool))
    with pytest.raises(ValueError, match="order"):
        fleet.fleet_commands(P, C, fl, goal, np.zeros((K, 3)), order="zyx")
    with pytest.raises(ValueError, match="leader.rpy"):
        fleet.formation_slots(P, C, obs(rpy=(0.0, np.nan, 0.0)), np.zeros((K, 3)))
    with pytest.raises(ValueError, match="vd_safe"):
        fleet.formation_slots(P, C._replace(vd_safe=jnp.zeros((2, 3))), obs(),
                              np.zeros((K, 3)))
    # NaN rows are fine where masked off
    slots_, _ = fleet.formation_slots(P, C, obs(), np.array([[np.nan] * 3, [1.0, 0, 0]]),
                                      np.array([False, True]))
    assert np.all(np.isfinite(slots_))


def test_deviation_rate_limit():
    """``deviation_prev``/``deviation_max_step``: the applied (δyaw, δpitch) move at most
    max_step from the previous ones towards the FIS's; the slots stay on the circle."""
    ob, m = obstacles()
    goal = F([20.0, 0.0, 2.0])
    point = F([-0.8, -1.2, 2.0])  # the same point as test_formation_obstacle_override
    _, free = FLEET(P, C, in_formation(), goal, ob, m, point, jnp.asarray(True))
    target = np.array([float(free.formation.dyaw), float(free.formation.dpitch)])
    for prev, step in (((0.0, 0.0), 5.0), ((-3.0, 1.0), 2.5), ((0.0, 0.0), 1e6)):
        _, info = FLEET(P, C, in_formation(), goal, ob, m, point, jnp.asarray(True),
                        F(prev), F(step))
        want = np.asarray(prev) + np.clip(target - np.asarray(prev), -step, step)
        got = np.array([float(info.formation.dyaw), float(info.formation.dpitch)])
        np.testing.assert_allclose(got, want, atol=1e-9)
        d = np.linalg.norm(np.asarray(info.formation.slots) - np.array([0.0, 0.0, 2.0]),
                           axis=1)
        np.testing.assert_allclose(d, np.linalg.norm(VD, axis=1), atol=1e-12)


@pytest.mark.parametrize("shift", [0.0, 0.05, 0.15, 0.18, 0.5])
def test_leader_wait(shift):
    """``leader_wait_m`` d scales the leader's nominal command by max(0.25, 1 - relu(e - d)
    / d), e the largest worker–leader distance error (here the left worker moved ``shift``
    straight away from the leader: its distance error is ``shift``); the workers' commands
    are untouched; d = 0 is the thesis's leader."""
    fl = in_formation()
    away = np.array([-1.5, 1.5, 0.0]) / np.linalg.norm([-1.5, 1.5])
    fl = fl._replace(pos=fl.pos.at[2].add(F(shift * away)))
    ob, m = obstacles()
    goal = F([20.0, 0.0, 2.0])
    _, info0 = FLEET(P, C, fl, goal, ob, m)
    cfg = C._replace(leader_wait_m=F(0.1))
    _, info = FLEET(P, cfg, fl, goal, ob, m)
    want = max(0.25, 1.0 - max(shift - 0.1, 0.0) / 0.1)
    np.testing.assert_allclose(info.nominal[0], want * np.asarray(info0.nominal[0]), atol=1e-12)
    np.testing.assert_allclose(info.nominal[1:], info0.nominal[1:], atol=1e-12)
    assert float(info0.nominal[0, 0]) == pytest.approx(VX_A4)
    np.testing.assert_allclose(fleet._formation.leader_wait_gain(cfg, fl.pos), want, atol=1e-12)
    np.testing.assert_allclose(fleet._formation.leader_wait_gain(C, fl.pos), 1.0)
