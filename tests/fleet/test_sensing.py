"""Leader sensing (ds_jax.fleet._sensing).

Oracle: classic MuJoCo's ``mj_ray`` (one call per ray; ``mj_multiRay`` with a negative cutoff
returns only plane hits, DESIGN.md) on the MjModel that ``fleet_model`` builds for the same
obstacles, restricted to geom group 2 (obstacles: no drones, no floor). The nearest point,
δe/δy/δz and the left/right counts are recomputed from the mj_ray ranges in numpy.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from ds_jax.fleet._quadrotor import fleet_model, init_state, quat_to_mat, rpy_to_quat
from ds_jax.fleet._scene import make_obstacles, thesis_course
from ds_jax.fleet._sensing import (
    SR4000,
    ObstacleReading,
    cast_obstacles,
    closest_points,
    leader_sensing,
    nearest_cloud_points,
    omniscient_reading,
    sense_core,
    sensor_dirs,
    smallest_k,
)

OBSTACLES_ONLY = np.array([0, 0, 1, 0, 0, 0], np.uint8)  # geom group 2
SMALL = SR4000._replace(n_h=44, n_v=36)
TINY = SR4000._replace(n_h=8, n_v=6)


@pytest.fixture(scope="module")
def course():
    return thesis_course()


@pytest.fixture(scope="module")
def mj(course):
    fm = fleet_model(4, course.obstacles)
    m = fm.mj_model
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    return fm, m, d


def _mj_ranges(m, d, origin, dirs, groups=OBSTACLES_ONLY, max_range=10.0, exclude=-1):
    gid = np.zeros(1, np.int32)
    out = np.empty(len(dirs))
    for i, v in enumerate(dirs):
        r = mujoco.mj_ray(m, d, np.asarray(origin, float), np.asarray(v, float), groups, 1,
                          exclude, gid)
        out[i] = r if 0 <= r <= max_range else np.inf
    return out


def _state(fm, pos, rpy=(0.0, 0.0, 0.0)):
    s = init_state(fm, [pos] + [[-50.0 - 2 * i, 0.0, 2.0] for i in range(fm.n_drones - 1)])
    return s._replace(quat=s.quat.at[0].set(rpy_to_quat(jnp.asarray(rpy, float))))


def _numpy_reading(origin, dirs, rng, pos, yaw, close=1.0):
    hit = np.isfinite(rng)
    pts = origin[None] + np.where(hit, rng, 0)[:, None] * dirs
    dist = np.where(hit, np.linalg.norm(pts - pos[None], axis=1), np.inf)
    i = np.argmin(dist)
    dlt = pts - pos[None]
    lat = -np.sin(yaw) * dlt[:, 0] + np.cos(yaw) * dlt[:, 1]
    closeb = hit & (dist < close)
    return {"de": dist[i], "dy": lat[i], "dz": dlt[i, 2], "point": pts[i],
            "n_left": int(np.sum(closeb & (lat > 0))),
            "n_right": int(np.sum(closeb & (lat < 0)))}


# ------------------------------------------------------------------------ caster vs mj_ray


@pytest.mark.parametrize("origin", [(5.0, 0.0, 2.0), (12.0, 0.3, 2.1), (29.5, 0.2, 2.4),
                                    (18.2, 0.0, 2.0), (24.0, 0.0, 2.0)])
def test_caster_matches_mj_ray(mj, course, origin):
    _fm, m, d = mj
    rng = np.random.default_rng(int(origin[0] * 10))
    dirs = np.concatenate([
        np.asarray(sensor_dirs(SR4000)).reshape(-1, 3)[rng.choice(25344, 200, replace=False)],
        rng.normal(size=(200, 3))])
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    got, idx = jax.jit(cast_obstacles)(jnp.asarray(origin), jnp.asarray(dirs),
                                       course.obstacles, 10.0)
    want = _mj_ranges(m, d, origin, dirs)
    got = np.asarray(got)
    assert np.isfinite(want).sum() >= 40  # the poses really look at obstacles
    np.testing.assert_array_equal(np.isfinite(got), np.isfinite(want))
    fin = np.isfinite(want)
    np.testing.assert_allclose(got[fin], want[fin], atol=1e-9)
    assert np.all(np.asarray(idx)[~fin] == -1) and np.all(np.asarray(idx)[fin] >= 0)


def test_full_sensor_reading_matches_mj_ray(mj, course):
    """SR4000 (176 x 144) at the gate, leader pitched and yawed: every range, the nearest
    point, δe/δy/δz and the side counts equal the mj_ray-based numpy computation."""
    fm, m, d = mj
    rpy = (0.03, -0.08, 0.02)
    pos = np.array([17.95, 0.0, 2.0])
    scan, r = leader_sensing(_state(fm, pos, rpy), course.obstacles)
    assert scan.range.shape == (144, 176) and scan.points.shape == (144, 176, 3)
    rot = np.asarray(quat_to_mat(rpy_to_quat(jnp.asarray(rpy))))
    dirs = np.asarray(sensor_dirs(SR4000)).reshape(-1, 3) @ rot.T
    want = _mj_ranges(m, d, pos, dirs)
    got = np.asarray(scan.range).reshape(-1)
    np.testing.assert_array_equal(np.isfinite(got), np.isfinite(want))
    fin = np.isfinite(want)
    np.testing.assert_allclose(got[fin], want[fin], atol=1e-9)
    ref = _numpy_reading(pos, dirs, want, pos, rpy[2])
    assert bool(r.valid)
    np.testing.assert_allclose(float(r.de), ref["de"], atol=1e-9)
    np.testing.assert_allclose(float(r.dy), ref["dy"], atol=1e-9)
    np.testing.assert_allclose(float(r.dz), ref["dz"], atol=1e-9)
    np.testing.assert_allclose(np.asarray(r.point), ref["point"], atol=1e-9)
    assert int(r.n_left) == ref["n_left"] > 0  # both gate columns closer than 1 m
    assert int(r.n_right) == ref["n_right"] > 0


def test_nearest_cloud_points(mj, course):
    fm, _, _ = mj
    pos = np.array([6.0, 0.15, 2.0])
    scan, r = leader_sensing(_state(fm, pos), course.obstacles, spec=SMALL)
    pts, ok = jax.jit(nearest_cloud_points, static_argnums=2)(scan, jnp.asarray(pos), 16)
    allp = np.asarray(scan.points).reshape(-1, 3)[np.asarray(scan.hit).reshape(-1)]
    want = np.sort(np.linalg.norm(allp - pos, axis=1))[:16]
    assert np.all(np.asarray(ok))
    np.testing.assert_allclose(np.linalg.norm(np.asarray(pts) - pos, axis=1), want, atol=1e-12)
    np.testing.assert_allclose(np.asarray(pts[0]), np.asarray(r.point), atol=1e-12)
    _, ok2 = nearest_cloud_points(scan, jnp.asarray(pos), len(allp) + 5)
    assert int(np.sum(np.asarray(ok2))) == len(allp)
    with pytest.raises(ValueError, match="m:"):
        nearest_cloud_points(scan, jnp.asarray(pos), 0)


@pytest.mark.parametrize("n, m, tile, levels", [(1584, 32, 16, 81), (1584, 32, 16, 9),
                                                 (1000, 7, 13, 52), (50, 16, 4, 4),
                                                 (33, 33, 1, 3), (20, 5, 16, 3)])
def test_smallest_k_is_a_stable_sort_prefix(n, m, tile, levels):
    """Oracle: numpy's stable argsort (ties in index order), on values with many ties
    (``levels`` distinct ones; at 81, equal values fall in tiles of different minima) and
    inf entries (rays that hit nothing); n not a multiple of the tile, m = n, and too few
    tiles (the plain top_k path) included."""
    rng = np.random.default_rng(n + m)
    v = rng.integers(0, levels, n).astype(np.float32)
    v[rng.random(n) < 0.4] = np.inf
    got = np.asarray(smallest_k(jnp.asarray(v), m, tile))
    want = np.argsort(v, kind="stable")[:m]
    fin = np.isfinite(v[want])
    np.testing.assert_array_equal(got[fin], want[fin])
    assert np.all(~np.isfinite(v[got[~fin]])) and np.all((got >= 0) & (got < n))


def test_side_counts_single_column(mj, course):
    """Beside the column only one side is close: right of the leader (δy < 0)."""
    fm, m, d = mj
    pos = np.array([6.0, 0.15, 2.0])
    _scan, r = leader_sensing(_state(fm, pos), course.obstacles, spec=SMALL)
    dirs = np.asarray(sensor_dirs(SMALL)).reshape(-1, 3)
    ref = _numpy_reading(pos, dirs, _mj_ranges(m, d, pos, dirs), pos, 0.0)
    assert int(r.n_right) == ref["n_right"] > 0 and int(r.n_left) == ref["n_left"] == 0
    assert float(r.dy) < 0 and int(r.obstacle) == 0
    np.testing.assert_allclose(float(r.de), ref["de"], atol=1e-9)


def test_fleet_members_are_not_obstacles(mj, course):
    """A worker 0.8 m in front of the leader is seen by mj_ray with the drone group on, but
    not by the leader's sensor (only non-fleet objects count, ch.4 §III-A.2)."""
    fm, m, _d = mj
    pos = np.array([2.0, 0.0, 2.0])
    s = _state(fm, pos)
    s = s._replace(pos=s.pos.at[1].set(jnp.asarray([2.8, 0.0, 2.0])))
    _, r = leader_sensing(s, course.obstacles, spec=SMALL)
    _, r0 = leader_sensing(_state(fm, pos), course.obstacles, spec=SMALL)
    for a, b in zip(r, r0):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    dd = mujoco.MjData(m)
    dd.qpos[:] = np.concatenate([np.concatenate([np.asarray(p), np.asarray(q)])
                                 for p, q in zip(s.pos, s.quat)])
    mujoco.mj_forward(m, dd)
    with_drones = _mj_ranges(m, dd, pos, [[1.0, 0, 0]], np.array([0, 1, 1, 0, 0, 0], np.uint8),
                             exclude=m.body("drone0").id)
    assert with_drones[0] < 0.8 < float(r.de)


def test_nothing_in_range():
    obs = make_obstacles(spheres=[((30.0, 0, 2), 1.0)], capacity=2)
    fm = fleet_model(1, obs)
    _, r = leader_sensing(init_state(fm, [[0.0, 0.0, 2.0]]), obs, spec=SMALL)
    assert not bool(r.valid) and float(r.de) >= 1e5 and int(r.obstacle) == -1
    assert int(r.n_left) == int(r.n_right) == 0


# ------------------------------------------------------------------------ omniscient


def test_omniscient_reading_bounds_the_scan(mj, course):
    fm, _, _ = mj
    for pos in ([5.0, 0.0, 2.0], [12.2, 0.0, 2.0], [24.3, 0.0, 2.0], [29.0, 0.0, 2.2]):
        _, r = leader_sensing(_state(fm, np.asarray(pos)), course.obstacles)
        o = jax.jit(omniscient_reading)(jnp.asarray(pos), 0.0, course.obstacles)
        assert float(o.de) <= float(r.de) + 1e-12
        # the true nearest point is in view here: the scan is within its ray spacing
        assert float(r.de) - float(o.de) < 0.03 * float(o.de) + 0.01
        assert np.sign(float(o.dz)) == np.sign(float(r.dz)) or abs(float(o.dz)) < 1e-9


def test_closest_points_brute_force(course):
    """Closest surface points against a dense numpy sampling of each surface."""
    rng = np.random.default_rng(5)
    q, dist = jax.jit(closest_points)(jnp.asarray([10.0, 0.5, 2.5]), course.obstacles)
    p = np.array([10.0, 0.5, 2.5])
    obs = jax.tree.map(np.asarray, course.obstacles)
    for k in np.nonzero(obs.mask)[0]:
        c, h = obs.center[k], obs.half_size[k]
        if obs.kind[k] == 1:
            u = rng.normal(size=(200000, 3))
            pts = c + h[0] * u / np.linalg.norm(u, axis=1, keepdims=True)
        else:
            u = rng.uniform(-1, 1, (200000, 3))
            ax = rng.integers(0, 3, 200000)
            u[np.arange(200000), ax] = np.sign(u[np.arange(200000), ax])
            pts = c + h * u
        brute = np.min(np.linalg.norm(pts - p, axis=1))
        assert float(dist[k]) <= brute + 1e-12
        assert brute - float(dist[k]) < 0.02
        np.testing.assert_allclose(np.linalg.norm(np.asarray(q[k]) - p), float(dist[k]),
                                   atol=1e-12)


# ------------------------------------------------------------------------ jit, vmap, traces


def test_jit_eager_vmap_loop_no_retrace(course):
    rng = np.random.default_rng(6)
    pos = jnp.asarray(np.array([[5.0, 0, 2], [12.0, 0.2, 2.0], [18.0, 0.0, 2.1]])
                      + rng.normal(0, 0.05, (3, 3)))
    quat = jax.vmap(rpy_to_quat)(jnp.asarray(rng.normal(0, 0.1, (3, 3))))
    f = jax.jit(sense_core, static_argnums=0)
    # eager JAX compiles every primitive separately (seconds per distinct op on this CPU),
    # so jit == eager is checked on the caster (its lax.scan compiles as one program)
    dirs = jnp.asarray(rng.normal(size=(64, 3)))
    dirs = dirs / jnp.linalg.norm(dirs, axis=1, keepdims=True)
    eager = cast_obstacles(pos[2], dirs, course.obstacles, 10.0)
    jitted = jax.jit(cast_obstacles)(pos[2], dirs, course.obstacles, 10.0)
    for a, b in zip(eager, jitted):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    batched = jax.jit(jax.vmap(sense_core, (None, 0, 0, None)), static_argnums=0)(
        TINY, pos, quat, course.obstacles)
    for b in range(3):
        one = f(TINY, pos[b], quat[b], course.obstacles)
        for a, c in zip(jax.tree.leaves(jax.tree.map(lambda x, b=b: x[b], batched)),
                        jax.tree.leaves(one)):
            np.testing.assert_allclose(np.asarray(a), np.asarray(c), atol=1e-12)
    n0 = f._cache_size()
    for b in range(3):
        f(TINY, pos[b] + 0.1, quat[b], course.obstacles)
    assert f._cache_size() == n0


# ------------------------------------------------------------------------ bad input


def test_bad_input(mj, course):
    fm, _, _ = mj
    s = _state(fm, np.array([5.0, 0, 2]))
    with pytest.raises(ValueError, match="spec.n_h"):
        leader_sensing(s, course.obstacles, spec=SR4000._replace(n_h=0))
    with pytest.raises(ValueError, match="spec.fov_v_deg"):
        leader_sensing(s, course.obstacles, spec=SR4000._replace(fov_v_deg=200.0))
    with pytest.raises(ValueError, match="spec.max_range"):
        leader_sensing(s, course.obstacles, spec=SR4000._replace(max_range=-1.0))
    with pytest.raises(TypeError, match="spec"):
        leader_sensing(s, course.obstacles, spec=(176, 144))
    with pytest.raises(TypeError, match="state"):
        leader_sensing(np.zeros((4, 3)), course.obstacles)
    with pytest.raises(ValueError, match="leader"):
        leader_sensing(s, course.obstacles, leader=4)
    with pytest.raises(ValueError, match="finite"):
        leader_sensing(s._replace(pos=s.pos.at[0, 1].set(jnp.nan)), course.obstacles)
    with pytest.raises(ValueError, match="close_distance"):
        leader_sensing(s, course.obstacles, close_distance=-1.0)
    with pytest.raises(TypeError, match="obstacles"):
        leader_sensing(s, {"center": 0})
    bad = course.obstacles._replace(kind=course.obstacles.kind.at[0].set(2))
    with pytest.raises(ValueError, match="kind"):
        leader_sensing(s, bad)
    assert ObstacleReading._fields[0] == "valid"
