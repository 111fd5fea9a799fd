"""Closed-loop flights (ds_jax.fleet._sim).

Oracles: hand-built scenes whose outcome is known in advance (an empty course, a wall the
fleet is made to fly through, two workers given overlapping slots), the leader's cruise
speed from Table 2 (vx A4 centre 0.6775 m/s) for the time to goal, numpy recomputation of
the deviation metric from the logged positions, and a hand-computed trajectory for the
transition rule. All kinematic flights share ONE compiled program (the scenes and settings
differ only in values); the MJX case is a 0.4 s flight.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ds_jax import fleet
from ds_jax.fleet._scene import Course, make_obstacles
from ds_jax.fleet._sim import (
    FlightSetup,
    cached_flight,
    default_flight_config,
    deviation_trace,
    distance_deviation,
    make_flight,
)

CAP = 2
SETUP = FlightSetup(mode="kinematic", dt=0.01, substeps=5, horizon_s=24.0, n_face=1,
                    sensing="omniscient", capacity=CAP)
P = fleet.default_params()
C = fleet.default_config()
F = default_flight_config()
VX_A4 = 0.6775  # m/s, leader cruise speed (Table 2 vx A4 centre, product inference)


def course(boxes=(), goal=(6.0, 0.0, 2.0)):
    obs = make_obstacles(boxes=boxes, capacity=CAP)
    return Course(jnp.asarray([0.0, 0.0, 2.0]), jnp.asarray(goal, float), obs)


@pytest.fixture(scope="module")
def fly():
    return cached_flight(SETUP)


@pytest.fixture(scope="module")
def empty_flight(fly):
    return fly(jax.random.key(0), P, C, course())


def leader_1d(goal_x=6.0, tol=1.5):
    """numpy oracle: the leader flying straight at its goal (δa = δz = 0), its vx from the
    leader_position engine (host-side fuzzy evaluate), the kinematic first-order lag
    (τ = 0.31 s) integrated exactly over 10 ms steps, the command held for 50 ms."""
    from ds_jax.fuzzy import evaluate

    eng = fleet.engine("leader_position")
    tau, dt, x, v, t = 0.31, 0.01, 0.0, 0.0, 0.0
    a = 1.0 - np.exp(-dt / tau)
    while t < 60.0:
        de = goal_x - x
        vx = float(np.asarray(evaluate(eng, np.array([[min(de, 20.0), 0.0, 0.0]])))[0, 0])
        for _ in range(5):
            v += a * (vx - v)
            x += dt * v
            t += dt
        if goal_x - x <= tol:
            return t
    return np.inf


def test_reaches_goal_on_empty_course(empty_flight):
    m, log = empty_flight.metrics, empty_flight.log
    assert bool(m.reached_goal) and not bool(m.diverged)
    assert int(m.collisions) == 0 and int(m.floor_contacts) == 0
    t = float(m.time_to_goal_s)
    assert t >= (6.0 - 1.5) / VX_A4  # never faster than the cruise speed
    assert t == pytest.approx(leader_1d(), abs=0.051)  # one control period
    # the first log row at which the leader is within the tolerance is at t_goal (±0.2 s)
    gd = np.linalg.norm(np.asarray(log.pos[:, 0]) - [6.0, 0.0, 2.0], axis=1)
    first = np.asarray(log.time)[np.argmax(gd <= 1.5)]
    assert t <= first + 1e-9 and first - t < 0.2 + 1e-9
    np.testing.assert_allclose(np.asarray(log.time), 0.2 * np.arange(1, 121), atol=1e-9)
    assert float(m.first_avoid_time_s) == np.inf and float(m.safe_time_s) == 0.0


def test_logged_deviation_matches_numpy(empty_flight):
    log = empty_flight.log
    pos = np.asarray(log.pos)
    vd = np.linalg.norm(np.asarray(C.vd_cruiser), axis=1)
    want = np.abs(np.linalg.norm(pos[:, 1:] - pos[:, :1], axis=2) - vd[None])
    np.testing.assert_allclose(np.asarray(log.deviation), want, atol=1e-12)
    d = np.linalg.norm(pos[:, :, None] - pos[:, None, :], axis=3)
    np.testing.assert_allclose(np.asarray(log.distances), d, atol=1e-12)
    m = empty_flight.metrics
    # the flight-wide max (every period) bounds the sampled one
    assert float(m.max_distance_deviation_m) >= want.max() - 1e-12
    np.testing.assert_allclose(float(m.deviation_p50_m), np.percentile(want, 50), atol=1e-12)
    np.testing.assert_allclose(float(m.deviation_p95_m), np.percentile(want, 95), atol=1e-12)


def test_collision_counting_constructed_crash(fly):
    # a 0.4 m thick wall across the path (x 2.8..3.2, |y| <= 4, z 0..5) that the fleet is
    # made to fly through (no avoidance, no self-preservation slide: kinematic drones pass
    # through it), and the middle and left workers given slots 0.3 m apart (their 0.35 m
    # rotor spheres overlap from the start and stay overlapping: ONE drone-drone event)
    crash = course(boxes=[((3.0, 0.0, 2.5), (0.2, 4.0, 2.5))])
    cfg = C._replace(switch_distance=jnp.asarray(0.0), escape_speed=jnp.asarray(1e-9),
                     sp_override=jnp.asarray(0.0),
                     vd_cruiser=jnp.asarray([[-1.5, 0.0, 0.0], [-1.5, 0.3, 0.0],
                                             [-1.5, -1.5, 0.0]]))
    f = fly(jax.random.key(0), P, cfg, crash)
    m, log = f.metrics, f.log
    assert int(m.collisions_obstacle) == 4  # every drone crosses the wall once
    assert int(m.collisions_drone) == 1
    assert int(m.collisions) == 5
    ho = np.asarray(log.hit_obstacle)
    rising = ho & ~np.concatenate([np.zeros((1, 4), bool), ho[:-1]])
    assert rising.sum(axis=0).tolist() == [1, 1, 1, 1]  # the log agrees (contacts > 0.2 s)
    hd = np.asarray(log.hit_drone)
    assert hd[:, 1].all() and hd[:, 2].all() and not hd[:, 3].any()
    assert float(m.min_clearance_obstacle_m) < 0 and float(m.min_clearance_drone_m) < 0
    # the empty course and this one ran the same compiled program
    assert fly.trace_count[0] == 1


def test_deviation_metric_hand_computed():
    # leader fixed at the origin; middle worker at 1.5 + 0.3 sin(t) m; side workers at their
    # cruiser distances; at t = 2 s the fleet switches to safe mode (line: 1.5, 3, 4.5 m)
    # while the side workers are still at 2.12 m; transition 1 s, period 0.1 s
    # (period 0.125 s, exactly representable, so the 1 s window ends exactly)
    h = np.hypot(1.5, 1.5)
    t = 0.125 * np.arange(1, 33)
    safe = t > 2.0
    r = np.stack([1.5 + 0.3 * np.sin(t), np.full_like(t, h), np.full_like(t, h)], axis=1)
    pos = np.zeros((32, 4, 3))
    pos[:, 1:, 0] = -r
    dev, tr, mx, mx_all = deviation_trace(C, pos, safe, 1.0, 0.125)
    want = np.abs(r - np.where(safe[:, None], [1.5, 3.0, 4.5], [1.5, h, h]))
    np.testing.assert_allclose(np.asarray(dev), want, atol=1e-12)
    # excluded: the switch period (t = 2.125) and the 1 s after it (since < 1 s): to 3.0
    want_tr = (t > 2.06) & (t < 3.06)
    assert np.asarray(tr).tolist() == want_tr.tolist()
    np.testing.assert_allclose(float(mx), want[~want_tr].max(), atol=1e-12)
    np.testing.assert_allclose(float(mx_all), want.max(), atol=1e-12)
    assert float(mx_all) == pytest.approx(4.5 - h)
    np.testing.assert_allclose(
        np.asarray(distance_deviation(jnp.asarray(pos[0]), jnp.asarray([1.5, 2.0, 2.0]))),
        np.abs(r[0] - [1.5, 2.0, 2.0]), atol=1e-12)


def test_safe_mode_hold(fly):
    # a 1 m gate (posts x 1.75..2.25, |y| 0.5..1.0) on the path; no avoidance so the leader
    # flies through its middle. Hold 0: safe only while the leader sees both posts within
    # 1 m; hold 2 s: safe mode lasts 2 s longer.
    gate = course(boxes=[((2.0, 0.75, 2.5), (0.25, 0.25, 2.5)),
                         ((2.0, -0.75, 2.5), (0.25, 0.25, 2.5))])
    cfg = C._replace(switch_distance=jnp.asarray(0.0), escape_speed=jnp.asarray(1e-9),
                     sp_override=jnp.asarray(0.0))
    f0 = fly(jax.random.key(0), P, cfg, gate, F._replace(hold_s=jnp.asarray(0.0)))
    f2 = fly(jax.random.key(0), P, cfg, gate, F._replace(hold_s=jnp.asarray(2.0)))
    s0, s2 = float(f0.metrics.safe_time_s), float(f2.metrics.safe_time_s)
    # leader at y = 0 between the posts' corners (x 1.75 ± 0.866) and faces: about 2.2 m
    # at <= 0.68 m/s
    assert s0 >= 2.2 / VX_A4 - 0.3
    assert s2 - s0 == pytest.approx(2.0, abs=0.051)
    log = f2.log
    det = np.asarray(log.safe_detected)
    safe = np.asarray(log.safe)
    assert np.all(safe[det])  # a detection always flies the line
    last = np.asarray(log.time)[det].max()
    t = np.asarray(log.time)
    assert np.all(safe[(t > last) & (t < last + 1.95)]) and not np.any(safe[t > last + 2.05])


def test_vmap_equals_loop_and_no_retrace(fly):
    c1 = course()
    c2 = course(boxes=[((4.0, -0.6, 2.5), (0.3, 0.3, 2.5))], goal=(6.0, 1.0, 2.0))
    courses = jax.tree.map(lambda a, b: jnp.stack([a, b]), c1, c2)
    keys = jax.random.split(jax.random.key(3), 2)
    fj = F._replace(start_jitter=jnp.asarray(0.1))
    batch = fly.batch(keys, P, C, courses, fj)
    n = fly.trace_count[0]
    for i, c in enumerate((c1, c2)):
        one = fly(keys[i], P, C, c, fj)
        for a, b in zip(jax.tree.leaves(one), jax.tree.leaves(batch)):
            np.testing.assert_allclose(np.asarray(a, float), np.asarray(b[i], float),
                                       rtol=1e-9, atol=1e-9)
    assert fly.trace_count[0] == n  # new keys, new courses, new values: no retrace
    fly(jax.random.key(9), P, C._replace(cube_half=jnp.asarray(0.6)), c2, fj)
    assert fly.trace_count[0] == n
    # the jitter moves the start
    p0 = np.asarray(batch.log.pos[0, 0])
    assert not np.allclose(p0, np.asarray(fly(keys[0], P, C, c1).log.pos[0]))


def test_obstacle_memory_is_inert_with_all_round_sensing(fly):
    """The obstacle memory never overrides a nearer current point: with omniscient
    (all-round, exact) sensing the current nearest point is always the nearest one, so a
    30 s memory gives exactly the memory-free (thesis-literal) flight."""
    c = course(boxes=[((3.0, -0.9, 2.5), (0.2, 0.2, 2.5))])
    key = jax.random.key(0)
    a = fly(key, P, C, c, F)
    b = fly(key, P, C, c, F._replace(memory_s=jnp.asarray(30.0)))
    assert float(F.memory_s) == 0.0  # the default is the literal loop
    np.testing.assert_array_equal(np.asarray(a.log.pos), np.asarray(b.log.pos))
    assert float(a.metrics.avoid_time_s) > 0  # the column was in play


def test_mjx_flight_short(empty_flight):
    setup = FlightSetup(mode="mjx", horizon_s=0.4, n_face=1, capacity=CAP,
                        sensor=fleet.SR4000._replace(n_h=8, n_v=6), n_points=8)
    f = make_flight(setup)(jax.random.key(0), P, C, course())
    pos = np.asarray(f.log.pos)
    assert pos.shape == (2, 4, 3) and np.all(np.isfinite(pos))
    assert not bool(f.metrics.diverged) and int(f.metrics.collisions) == 0
    # the leader accelerates forward; the kinematic lag model was fitted to MJX: same
    # displacement within 3 cm after 0.4 s
    dx_m = pos[-1, 0, 0]
    dx_k = float(empty_flight.log.pos[1, 0, 0])  # same course, t = 0.4 s
    assert 0.05 < dx_m < 0.4
    assert abs(dx_m - dx_k) < 0.03
    assert abs(pos[-1, 0, 2] - 2.0) < 0.05  # holds the altitude


def test_bad_input(fly):
    c = course()
    key = jax.random.key(0)
    two = C._replace(vd_cruiser=C.vd_cruiser[:2], vd_safe=C.vd_safe[:2])
    with pytest.raises(ValueError, match="fleet size mismatch"):
        fly(key, P, two, c)
    with pytest.raises(ValueError, match="dt"):
        make_flight(SETUP._replace(dt=0.0))
    with pytest.raises(ValueError, match="dt"):
        make_flight(SETUP._replace(dt=-0.01))
    big = Course(c.start, c.goal, make_obstacles(capacity=CAP + 2))
    with pytest.raises(ValueError, match="capacity"):
        fly(key, P, C, big)
    with pytest.raises(ValueError, match="mode"):
        make_flight(SETUP._replace(mode="warp"))
    with pytest.raises(ValueError, match="log_every_s"):
        make_flight(SETUP._replace(log_every_s=0.07))
    with pytest.raises(ValueError, match="hold_s"):
        fly(key, P, C, c, F._replace(hold_s=jnp.asarray(-1.0)))
    for bad in (0.0, np.nan):  # inf is allowed (no limit, the default)
        with pytest.raises(ValueError, match="deviation_rate_dps"):
            fly(key, P, C, c, F._replace(deviation_rate_dps=jnp.asarray(bad)))
    with pytest.raises(ValueError, match="goal"):
        fly(key, P, C, Course(c.start, jnp.asarray([np.nan, 0, 2.0]), c.obstacles))
    with pytest.raises((TypeError, ValueError), match="key"):
        fly(np.zeros(3), P, C, c)
    with pytest.raises(ValueError, match="keys"):
        fly.batch(key, P, C, c)
    with pytest.raises(TypeError, match="course"):
        fly(key, P, C, c.obstacles)


def test_obstacle_map_matches_a_dictionary():
    """The workers' obstacle map (``_map_write`` / ``_map_near``) against a Python dict
    from cell to the last point written there: with a table much larger than the cells
    used (no two cells share a slot) a lookup gives exactly the dict's points within the
    reach, nearest first; with a tiny table, never a point from outside the reach or one
    the dict does not hold (slots shared by two cells are told apart by the cell)."""
    from ds_jax.fleet._sim import _map_near, _map_slot, _map_write

    rng = np.random.default_rng(4)
    size, reach, m = 0.25, 2, 6
    for slots in (1 << 20, 7):
        table, valid = jnp.zeros((slots, 3)), jnp.zeros((slots,), bool)
        ref = {}
        for _ in range(5):  # five scans of 40 rays, some missing
            pts = rng.uniform(-1.5, 1.5, (40, 3))
            hit = rng.random(40) < 0.8
            table, valid = _map_write(table, valid, jnp.asarray(pts), jnp.asarray(hit), size)
            for q, h in zip(pts, hit):
                if h:
                    ref[tuple(np.floor(q / size).astype(int))] = q
        if slots > 1000:  # the premise: no two cells written share a slot
            assert len(set(np.asarray(_map_slot(jnp.asarray(list(ref)), slots)).tolist())) \
                == len(ref)
        for pos in rng.uniform(-1, 1, (10, 3)):
            got, ok = _map_near(table, valid, jnp.asarray(pos), m, size, reach)
            got, ok = np.asarray(got)[np.asarray(ok)], np.asarray(ok)
            c0 = np.floor(pos / size).astype(int)
            near = [q for c, q in ref.items() if np.max(np.abs(np.array(c) - c0)) <= reach]
            near.sort(key=lambda q: np.linalg.norm(q - pos))
            if slots > 1000:
                assert ok.sum() == min(m, len(near))
                np.testing.assert_allclose(got, np.asarray(near[:m]).reshape(-1, 3), atol=1e-6)
            else:
                held = np.asarray(near).reshape(-1, 3)
                for q in got:
                    assert np.min(np.linalg.norm(held - q, axis=1)) < 1e-6


def test_obstacle_map_lets_a_worker_slide_past_what_the_leader_no_longer_sees():
    """A column in the right worker's lane (y = -1.5 m, the cruiser slot's offset), the
    leader flying straight (no avoidance) along y = 0: the SR4000's 69° view loses the
    column when the leader is 1.5 / tan(34.5°) = 2.2 m before it, while the worker 1.5 m
    behind is still 3.7 m away. Without the map the worker's self-preservation has no point
    to slide from and it flies into the column; with the map it slides and the column is
    never touched. The leader's own flight (its control and self-preservation see the
    current cloud either way) is the same to the bit."""
    setup = FlightSetup(mode="kinematic", dt=0.01, substeps=5, horizon_s=14.0, n_face=2,
                        capacity=CAP, sensor=fleet.SR4000._replace(n_h=44, n_v=36),
                        n_points=16, sp_map_reach=5)
    cfg = C._replace(switch_distance=jnp.asarray(0.0))
    col = course(boxes=[((5.0, -1.5, 2.5), (0.2, 0.2, 2.5))], goal=(12.0, 0.0, 2.0))
    runs = {m: cached_flight(setup._replace(sp_memory=m))(jax.random.key(0), P, cfg, col, F)
            for m in (0, 4096)}
    off, on = runs[0], runs[4096]
    assert not np.any(np.asarray(off.log.sp_active))
    assert float(np.min(np.asarray(off.log.clearance_obstacle)[:, 3])) < 0.0
    assert int(off.metrics.collisions_obstacle) >= 1
    spa = np.asarray(on.log.sp_active)
    assert spa[:, 3].any() and not spa[:, :3].any()
    assert int(on.metrics.collisions) == 0
    assert float(np.min(np.asarray(on.log.clearance_obstacle)[:, 3])) > 0.1
    np.testing.assert_array_equal(np.asarray(off.log.pos)[:, 0], np.asarray(on.log.pos)[:, 0])
