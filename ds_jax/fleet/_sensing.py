"""Obstacle sensing of the fleet leader (thesis ch.4 §III-A): an SR4000-like depth sensor.

ch.4 §III-A: "The 3D perception source embedded in the leader drone delivers a cloud of
points at a resolution of 176 by 144 points with a viewing angle of 69° (h) x 56° (v). This
source can operate up to 10 meters away ... based on the Mesa SR4000 3D ToF sensor." Only
objects that are not fleet members are obstacles (§III-A.2), so the caster intersects the
rays with the scene's obstacle primitives alone (axis-aligned boxes: slab test; spheres:
the quadratic), never with the drones; the floor plane is not an obstacle either (ground
points are removed, as the thesis's ref. [14] processing detects "objects in front of the
leader"). No noise model: the thesis ignores sensing errors ("odometry errors, considered
non-existent").

From the point cloud the leader takes (§III-A.2, Fig.5A) the nearest obstacle point and
its δe (Euclidean distance, m), δy (lateral offset in the leader's heading frame, left > 0)
and δz (vertical offset, above > 0), the inputs of the obstacle-avoidance and deviation
FIS; and (§III-D.2) the number of cloud points closer than ``close_distance`` = 1 m on
each side of the leader, for the safe (line) formation test.

Frames: world z up, metres. The sensor frame is x forward, y left, z up
(``ds_jax.tank._geometry.pinhole_dirs``: row 0 is the top row, column 0 the leftmost);
it is fixed to the leader's body (it pitches and rolls with it) at ``mount_offset`` and
``mount_rpy``. Everything is written for ONE sensor / ONE leader and ``jax.vmap``-able.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..tank._geometry import pinhole_dirs, rotation
from ._quadrotor import FAR, FleetState, quat_to_mat
from ._scene import SPHERE, Obstacles, check_obstacles


class SensorSpec(NamedTuple):
    """Static description of a depth sensor (Python numbers; hashable)."""

    n_h: int = 176  # columns
    n_v: int = 144  # rows
    fov_h_deg: float = 69.0  # horizontal field of view, degrees
    fov_v_deg: float = 56.0  # vertical field of view, degrees
    max_range: float = 10.0  # m; farther hits are not returned
    mount_offset: tuple = (0.0, 0.0, 0.0)  # m, sensor origin in the leader's body frame
    mount_rpy: tuple = (0.0, 0.0, 0.0)  # rad, sensor attitude in the body frame


#: ch.4 §III-A: Mesa SR4000-like sensor, 176 x 144 rays, 69° x 56°, 10 m, at the leader's
#: centre looking along body x.
SR4000 = SensorSpec()


def check_spec(spec) -> SensorSpec:
    if not isinstance(spec, SensorSpec):
        raise TypeError(f"spec: expected a SensorSpec (e.g. SR4000), got "
                        f"{type(spec).__name__}")
    for name in ("n_h", "n_v"):
        v = getattr(spec, name)
        if not isinstance(v, (int, np.integer)) or v < 1:
            raise ValueError(f"spec.{name}: expected an int >= 1, got {v!r}")
    for name, hi in (("fov_h_deg", 179.0), ("fov_v_deg", 179.0)):
        v = getattr(spec, name)
        if not (np.isfinite(v) and 0 < v <= hi):
            raise ValueError(f"spec.{name}: expected a field of view in (0, {hi}] degrees, "
                             f"got {v!r}")
    if not (np.isfinite(spec.max_range) and spec.max_range > 0):
        raise ValueError(f"spec.max_range: expected > 0 m, got {spec.max_range!r}")
    for name in ("mount_offset", "mount_rpy"):
        v = np.asarray(getattr(spec, name), float)
        if v.shape != (3,) or not np.all(np.isfinite(v)):
            raise ValueError(f"spec.{name}: expected 3 finite numbers, got {v}")
    return spec


def sensor_dirs(spec: SensorSpec = SR4000, dtype=None):
    """Unit ray directions ``(n_v, n_h, 3)`` in the sensor frame."""
    return pinhole_dirs(spec.fov_h_deg, spec.fov_v_deg, spec.n_h, spec.n_v, dtype=dtype)


def sensor_pose(spec: SensorSpec, pos, quat):
    """Sensor origin ``(3,)`` and rotation sensor→world ``(3, 3)`` for a leader at ``pos
    (3,)`` with attitude ``quat (4,)`` (w, x, y, z)."""
    rb = quat_to_mat(quat)
    off = jnp.asarray(spec.mount_offset, rb.dtype)
    rm = rotation(*(jnp.asarray(a, rb.dtype) for a in spec.mount_rpy))
    return pos + rb @ off, rb @ rm


# --------------------------------------------------------------------------- ray casting


def _ray_box(origin, dirs, center, half):
    """Entry distance of rays ``dirs (R, 3)`` into an axis-aligned box (slab test); 0 if
    the origin is inside; ``inf`` on a miss."""
    tiny = 1e-12
    d = jnp.where(jnp.abs(dirs) < tiny, jnp.where(dirs < 0, -tiny, tiny), dirs)
    inv = 1.0 / d
    lo = (center - half - origin)[None, :] * inv
    hi = (center + half - origin)[None, :] * inv
    tmin = jnp.max(jnp.minimum(lo, hi), axis=-1)
    tmax = jnp.min(jnp.maximum(lo, hi), axis=-1)
    hit = tmax >= jnp.maximum(tmin, 0.0)
    return jnp.where(hit, jnp.maximum(tmin, 0.0), jnp.inf)


def _ray_sphere(origin, dirs, center, radius):
    """Entry distance of unit rays ``dirs (R, 3)`` into a sphere; 0 inside; ``inf`` miss."""
    oc = origin - center
    b = dirs @ oc
    c = jnp.sum(oc * oc) - radius * radius
    disc = b * b - c
    sq = jnp.sqrt(jnp.maximum(disc, 0.0))
    t0, t1 = -b - sq, -b + sq
    hit = (disc >= 0) & (t1 >= 0)
    return jnp.where(hit, jnp.maximum(t0, 0.0), jnp.inf)


def cast_obstacles(origin, dirs, obstacles: Obstacles, max_range=jnp.inf):
    """Range along unit world rays ``dirs (..., 3)`` from ``origin (3,)`` to the nearest
    obstacle surface: ``(ranges (...), obstacle index (...) int32)``; ``inf`` and -1 where
    nothing is hit within ``max_range`` (an origin inside an obstacle gives range 0).

    Scans over the K obstacle slots (memory O(rays), not O(rays x K)).
    """
    shape = dirs.shape[:-1]
    flat = dirs.reshape(-1, 3)

    def body(carry, ob):
        best, idx = carry
        kind, c, h, m, k = ob
        t = jnp.where(kind == SPHERE, _ray_sphere(origin, flat, c, h[0]),
                      _ray_box(origin, flat, c, h))
        t = jnp.where(m, t, jnp.inf)
        closer = t < best
        return (jnp.where(closer, t, best), jnp.where(closer, k, idx)), None

    r = flat.shape[0]
    init = (jnp.full((r,), jnp.inf, flat.dtype), jnp.full((r,), -1, jnp.int32))
    ks = jnp.arange(obstacles.kind.shape[0], dtype=jnp.int32)
    (best, idx), _ = jax.lax.scan(body, init, (obstacles.kind, obstacles.center,
                                               obstacles.half_size, obstacles.mask, ks))
    keep = best <= max_range
    return (jnp.where(keep, best, jnp.inf).reshape(shape),
            jnp.where(keep, idx, -1).reshape(shape))


class DepthScan(NamedTuple):
    """One depth image of the leader's sensor."""

    range: jax.Array  # (n_v, n_h) m along each ray; inf where nothing within max_range
    hit: jax.Array  # (n_v, n_h) bool
    points: jax.Array  # (n_v, n_h, 3) m, world; 0 where not hit
    obstacle: jax.Array  # (n_v, n_h) int32 slot of the hit obstacle, -1 where not hit


def depth_scan(spec: SensorSpec, pos, quat, obstacles: Obstacles) -> DepthScan:
    """Depth image of the obstacles seen by a sensor on a drone at ``pos (3,)``, ``quat
    (4,)`` (core, no input checks; ``spec`` is static)."""
    origin, rot = sensor_pose(spec, pos, quat)
    dirs = sensor_dirs(spec, dtype=pos.dtype) @ rot.T
    rng, idx = cast_obstacles(origin, dirs, obstacles, spec.max_range)
    hit = jnp.isfinite(rng)
    pts = origin[None, None, :] + jnp.where(hit, rng, 0.0)[..., None] * dirs
    return DepthScan(rng, hit, jnp.where(hit[..., None], pts, 0.0), idx)


# --------------------------------------------------------------------------- the reading


class ObstacleReading(NamedTuple):
    """What the leader's controllers take from one scan (heading frame of the leader).

    ``de``/``dy``/``dz`` are ``FAR``/0/0 and ``point`` is the leader position when
    ``valid`` is False (no obstacle point within range).
    """

    valid: jax.Array  # () bool, an obstacle point was seen
    point: jax.Array  # (3,) m, world: the nearest obstacle point
    de: jax.Array  # () m, Euclidean distance leader -> point (ch.4 §III-A.2, eq.2 form)
    dx: jax.Array  # () m, forward offset in the heading frame
    dy: jax.Array  # () m, lateral offset in the heading frame, left > 0 (Table 3 δy)
    dz: jax.Array  # () m, vertical offset, above > 0 (Table 3 δz)
    n_left: jax.Array  # () int32, cloud points closer than close_distance with dy > lat
    n_right: jax.Array  # () int32, ... with dy < -lat
    obstacle: jax.Array  # () int32, slot of the nearest obstacle (-1 if none)


def _offsets(pos, yaw, point):
    d = point - pos
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    return c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2]


def _safe_dist(d):
    s = jnp.sum(d * d, axis=-1)
    return jnp.where(s > 0, jnp.sqrt(jnp.where(s > 0, s, 1.0)), 0.0)


def reading_from_scan(scan: DepthScan, pos, yaw, close_distance=1.0, lateral_min=0.0):
    """:class:`ObstacleReading` of a scan taken by a leader at ``pos (3,)``, ``yaw`` rad."""
    pts = scan.points.reshape(-1, 3)
    hit = scan.hit.reshape(-1)
    dist = jnp.where(hit, _safe_dist(pts - pos[None, :]), jnp.inf)
    i = jnp.argmin(dist)
    valid = hit[i]
    point = jnp.where(valid, pts[i], pos)
    dx, dy, dz = _offsets(pos, yaw, point)
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    lat = -s * (pts[:, 0] - pos[0]) + c * (pts[:, 1] - pos[1])
    close = hit & (dist < close_distance)
    n_left = jnp.sum(close & (lat > lateral_min), dtype=jnp.int32)
    n_right = jnp.sum(close & (lat < -lateral_min), dtype=jnp.int32)
    de = jnp.where(valid, dist[i], FAR)
    z = jnp.zeros_like(de)
    return ObstacleReading(valid, point, de, jnp.where(valid, dx, z), jnp.where(valid, dy, z),
                           jnp.where(valid, dz, z), n_left, n_right,
                           jnp.where(valid, scan.obstacle.reshape(-1)[i], -1))


def smallest_k(values, m: int, tile: int = 16):
    """Indices of the ``m`` smallest entries of ``values (n,)`` (static ``m``), smallest
    first, equal values in index order: exactly ``lax.top_k(-values, m)[1]``, without
    sorting all n.

    Exact by this argument, with entries ordered by (value, index): cut ``values`` into
    tiles of ``tile`` consecutive entries and let τ be the m-th smallest entry. A tile that
    holds one of the m smallest entries has its minimum ≤ τ; each such tile's minimum is a
    distinct entry ≤ τ, so there are at most m of them, and the m tiles with the smallest
    minima include them all. The m smallest entries are therefore among those m · ``tile``
    candidates, gathered in index order so that ties resolve as in one ``top_k``.

    Two small ``top_k``s (over the n / tile minima, then over the candidates) replace one
    over n, which XLA sorts on a GPU: on an H100, 1,024 leaders × 25,344 rays, 0.47 ms
    instead of 2.18 ms. Padding (n not a multiple of ``tile``) is ``inf``; an index past n
    is clipped to n - 1, which only happens when fewer than m entries are finite, so
    callers mask by finiteness (:func:`nearest_cloud_points` does).
    """
    n = values.shape[0]
    n_tiles = -(-n // tile)
    if n_tiles < m:  # too few tiles to gain anything
        return jax.lax.top_k(-values, m)[1]
    pad = jnp.full((n_tiles * tile - n,), jnp.inf, values.dtype)
    tiles = jnp.concatenate([values, pad]).reshape(n_tiles, tile)
    _, best_tiles = jax.lax.top_k(-jnp.min(tiles, axis=1), m)
    best_tiles = jnp.sort(best_tiles)
    _, best = jax.lax.top_k(-tiles[best_tiles].reshape(-1), m)
    idx = (best_tiles[:, None] * tile + jnp.arange(tile)[None, :]).reshape(-1)[best]
    return jnp.minimum(idx, n - 1)


def nearest_cloud_points(scan: DepthScan, pos, m: int = 64):
    """The ``m`` cloud points nearest to ``pos (3,)`` (static ``m``), for consumers that
    take an obstacle point list (e.g. ``fleet_commands(obstacles, obstacle_mask)``) and
    should not iterate over all 25 344 rays: ``(points (m, 3), mask (m,))``, nearest
    first; ``mask`` False where the scan had fewer than ``m`` hits (points 0 there).
    Selected by :func:`smallest_k` (exact)."""
    pts = scan.points.reshape(-1, 3)
    hit = scan.hit.reshape(-1)
    if not isinstance(m, (int, np.integer)) or not 1 <= m <= pts.shape[0]:
        raise ValueError(f"m: expected an int in [1, {pts.shape[0]}], got {m!r}")
    dist = jnp.where(hit, _safe_dist(pts - pos[None, :]), jnp.inf)
    idx = smallest_k(dist, int(m))
    ok = jnp.isfinite(dist[idx])
    return jnp.where(ok[:, None], pts[idx], 0.0), ok


def sense_core(spec: SensorSpec, pos, quat, obstacles: Obstacles, close_distance=1.0,
               lateral_min=0.0):
    """Scan + reading for ONE leader (no input checks): ``(DepthScan, ObstacleReading)``."""
    scan = depth_scan(spec, pos, quat, obstacles)
    w, x, y, z = quat[0], quat[1], quat[2], quat[3]
    yaw = jnp.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return scan, reading_from_scan(scan, pos, yaw, close_distance, lateral_min)


_sense_jit = jax.jit(sense_core, static_argnums=0)


def leader_sensing(state: FleetState, obstacles: Obstacles, spec: SensorSpec = SR4000,
                   close_distance=1.0, lateral_min=0.0, leader: int = 0):
    """Depth scan and obstacle reading of the fleet leader (drone ``leader``) of ONE fleet.

    Args:
        state: :class:`~ds_jax.fleet._quadrotor.FleetState` (n drones).
        obstacles: the scene (:class:`Obstacles`).
        spec: the sensor (default :data:`SR4000`, 25 344 rays; decimate with
            ``SR4000._replace(n_h=44, n_v=36)`` for cheaper studies).
        close_distance: m, the safe-mode side test distance (ch.4 §III-D.2: 1 m).
        lateral_min: m, |δy| above which a close point counts as left/right.
        leader: index of the leader in the fleet.

    Returns:
        ``(DepthScan, ObstacleReading)``.

    Example:
        >>> from ds_jax.fleet._scene import thesis_course
        >>> from ds_jax.fleet._quadrotor import fleet_model, init_state
        >>> c = thesis_course()
        >>> fm = fleet_model(1, c.obstacles)
        >>> scan, r = leader_sensing(init_state(fm, [[5.0, 0.0, 2.0]]), c.obstacles)
        >>> bool(r.valid), round(float(r.de), 3)
        (True, 1.704)
    """
    check_spec(spec)
    check_obstacles(obstacles)
    if not isinstance(state, FleetState):
        raise TypeError(f"state: expected a FleetState, got {type(state).__name__}")
    n = np.shape(state.pos)[0] if np.ndim(state.pos) == 2 else 0
    if np.shape(state.pos) != (n, 3) or np.shape(state.quat) != (n, 4) or n == 0:
        raise ValueError(f"state: expected pos (n, 3) and quat (n, 4) of ONE fleet, got "
                         f"{np.shape(state.pos)} and {np.shape(state.quat)}")
    if not (isinstance(leader, (int, np.integer)) and 0 <= leader < n):
        raise ValueError(f"leader: expected an index in [0, {n}), got {leader!r}")
    for name in ("pos", "quat"):
        v = getattr(state, name)
        if not isinstance(v, jax.core.Tracer) and not np.all(np.isfinite(np.asarray(v))):
            raise ValueError(f"state.{name}: expected finite values")
    for name, v in (("close_distance", close_distance), ("lateral_min", lateral_min)):
        if not isinstance(v, jax.core.Tracer) and not (np.isfinite(v) and v >= 0):
            raise ValueError(f"{name}: expected a finite value >= 0 m, got {v!r}")
    return _sense_jit(spec, state.pos[leader], state.quat[leader], obstacles,
                      close_distance, lateral_min)


# --------------------------------------------------------------------------- omniscient


def closest_points(pos, obstacles: Obstacles):
    """Closest surface point ``(K, 3)`` of each obstacle to ``pos (3,)`` and its signed
    distance ``(K,)`` (negative inside; ``FAR`` for padding)."""
    d = pos[None, :] - obstacles.center
    h = obstacles.half_size
    # box: clamp outside; inside, push to the nearest face
    clamped = jnp.clip(d, -h, h)
    inside = jnp.all(jnp.abs(d) < h, axis=-1)
    gap = h - jnp.abs(d)
    ax = jnp.argmin(gap, axis=-1)
    face = jnp.where(jnp.arange(3)[None, :] == ax[:, None],
                     jnp.where(d >= 0, h, -h), d)
    q_box = jnp.where(inside[:, None], face, clamped)
    dist_box = jnp.where(inside, -jnp.min(gap, axis=-1), _safe_dist(d - clamped))
    r = h[:, 0]
    nd = _safe_dist(d)
    u = jnp.where(nd[:, None] > 0, d / jnp.where(nd > 0, nd, 1.0)[:, None],
                  jnp.asarray([1.0, 0.0, 0.0], d.dtype)[None, :])
    q_sph = u * r[:, None]
    sph = obstacles.kind == SPHERE
    q = jnp.where(sph[:, None], q_sph, q_box) + obstacles.center
    dist = jnp.where(sph, nd - r, dist_box)
    return q, jnp.where(obstacles.mask, dist, FAR)


def omniscient_reading(pos, yaw, obstacles: Obstacles, close_distance=1.0,
                       lateral_min=0.0, max_range=10.0) -> ObstacleReading:
    """A cheap stand-in for the depth sensor (ONE leader, no input checks): the exact
    closest obstacle surface point in all directions (no field of view), within
    ``max_range``. ``n_left``/``n_right`` count *obstacles* (not cloud points) whose closest
    point is nearer than ``close_distance`` on each side. Not the thesis's sensor: for
    large batched studies and as a reference."""
    q, dist = closest_points(pos, obstacles)
    i = jnp.argmin(dist)
    valid = dist[i] <= max_range
    point = jnp.where(valid, q[i], pos)
    dx, dy, dz = _offsets(pos, yaw, point)
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    lat = -s * (q[:, 0] - pos[0]) + c * (q[:, 1] - pos[1])
    close = obstacles.mask & (dist < close_distance)
    z = jnp.zeros_like(dx)
    return ObstacleReading(valid, point, jnp.where(valid, jnp.maximum(dist[i], 0.0), FAR),
                           jnp.where(valid, dx, z), jnp.where(valid, dy, z),
                           jnp.where(valid, dz, z),
                           jnp.sum(close & (lat > lateral_min), dtype=jnp.int32),
                           jnp.sum(close & (lat < -lateral_min), dtype=jnp.int32),
                           jnp.where(valid, i, -1).astype(jnp.int32))
