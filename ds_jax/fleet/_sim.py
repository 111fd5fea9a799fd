"""Closed-loop flights of the quadral-fuzzy fleet (thesis ch.4 §IV, Figs. 14-15).

One **control period** (``FlightSetup.substeps`` physics steps of ``dt``; 25 × 2 ms = 50 ms
by default) is, for ONE fleet::

    observe(state)                         -> pos, rpy, heading-frame velocity of every drone
    sense_core(SR4000, leader pose, obstacles)   the leader's depth scan (§III-A)
    nearest_cloud_points(scan, m)          -> the m cloud points nearest to the leader
    safe-mode latch, obstacle memory (below)
    fleet_commands_core(params, cfg, ...)  -> (vx, vy, vz, ωz) of every drone (Fig.1)
    step.core(state, cmd, obstacles)       -> the next state (MJX or kinematic physics)

and a whole flight is one ``lax.scan`` over periods (nested: the outer scan emits one log
row every ``log_every_s`` = 0.2 s, the thesis's sampling rate of Fig.15; the inner one runs
the periods in between and OR-reduces the collision flags over them, so no contact is lost
by the sampling). Everything is written for ONE fleet; :func:`make_flight` also returns
the vmapped batch (``fly.batch``) and the unchecked core (``fly.core``) for sweeps.

**Safe-mode hold** (ours; the thesis has none). §III-D.2 switches to the line formation
when obstacle points lie within 1 m on both sides of the leader. A forward sensor of 69°
sees both inner faces of a 1 m gate only while the leader is 0.73-0.87 m before it (≈ 0.14
m of travel, three periods at cruise speed): the faces then leave the field of view, the
formation would snap back to the 3 m wide cruiser shape with the workers still in front of
the gate. The loop therefore *latches* safe mode: every period in which the §III-D.2 test
fires restarts a timer of ``FlightConfig.hold_s`` seconds (default 12 s: to clear a gate
the leader must fly the 0.87 m detection distance, the 0.5 m gate depth and the line's 4.5
m, 5.9 m in 8.7 s at its 0.6775 m/s cruise speed; 12 s leaves a margin for the slower
flight next to obstacles), and the fleet flies the line formation while the timer runs.
The latch is applied through the configuration, so ``fleet_commands_core`` is used
unchanged: while latched, ``cfg.vd_cruiser`` is replaced by ``cfg.vd_safe`` and the
§III-D.2 test is made to pass for any visible point (``safe_distance`` → ∞,
``safe_lateral_min`` → -∞), which gives exactly the safe-mode slots (no deviation
rotation, δroll applied); with no point in view the deviation angles are 0 anyway, and the
slots are the line rotated by the leader's yaw (δroll is not applied then; a line along
the leader's x axis is roll-invariant).

**Obstacle memory of the deviation FIS** (ours; the thesis has none). §III-D.3 rotates
the formation away from the nearest obstacle the leader detects. The SR4000 looks forward
(69° × 56°): an obstacle leaves its view when the leader is abreast of it, exactly when the
workers 1.5 m behind are about to pass it, so with the literal loop the formation swings
back into the obstacle (the right worker into the Fig.14-like course's column, the back
line down onto the wall). The loop therefore remembers the point fed to the deviation FIS:
each period it uses the nearer (to the leader, now) of the current scan's nearest point and
the remembered one, and forgets the remembered one ``FlightConfig.memory_s`` seconds
after it was last the current nearest point (0 by default: the literal loop;
``study.TUNED``: 30 s, longer than the ~20 s a back line at 0.25 m/s needs to pass a
0.6 m column). The FIS's own δe sets fade it
out as the leader moves away (``SoFar`` from 2.7 m gives no deviation), so the memory only
keeps the rotation while the back line passes the obstacle. The leader's own control
(position / avoidance switch) uses the current scan only. ``memory_s = 0`` is the thesis's
literal loop.

**Obstacle map of the workers' self-preservation** (``FlightSetup.sp_memory``; ours). By
default (0, the thesis) every drone's self-preservation sees the leader's current cloud,
the ``n_points`` scan points nearest to the *leader*: an obstacle beside a worker 1.5 m away
is crowded out by nearer ones, and one the leader has flown past is out of its forward
view while the workers behind still have to pass it. With ``sp_memory = S > 0`` the fleet
keeps a map of the leader's scans in world coordinates (the obstacles do not move): a
spatial hash table of S slots over cubic cells of ``sp_map_cell`` m (slot of cell (i, j,
k): the low 10 bits of i, j and k packed into 30 bits, through MurmurHash3's 32-bit
finaliser (a bijection, so cells of a 1024-cell cube never share a hash), ``mod S``), each slot
holding the last point seen in a cell that hashes to it. Every period each ray hit of the
scan (the exact closest points with ``sensing="omniscient"``) is written to its slot (of
the hits of one period that share a slot the last ray wins, so the result does not depend
on the order of the writes); a worker's self-preservation then sees the ``n_points``
points nearest to it among the cells within ``sp_map_reach`` cells of its own (a slot
counts for a cell only if its point lies in that cell: another cell's point that
overwrote it is not mistaken for this one). ``sp_map_reach · sp_map_cell`` must cover
``√2 · cfg.cube_half + cfg.obstacle_radius``, the farthest along x or y a point can be and
still meet the security cube (turned by the drone's yaw), so every such point is looked up
(``fly`` and ``fly.batch`` refuse a configuration beyond it; the unchecked ``fly.core`` of
sweeps does not look). The default, 4 cells of 0.25 m, covers the tuned and learned cubes
(0.95 and 0.75 m), not the design's (1.16 m: reach 5). The leader's self-preservation (and its control, the safe-mode test and
the deviation FIS) still sees the current cloud. A worker's self-preservation does the
same work per period as without the map; the map adds the writes of every ray and
``(2 · reach + 1)³`` lookups per worker.

**Metrics** (:class:`FlightMetrics`, from every control period unless said otherwise):

- *collisions*: contact events. A drone–obstacle event is a rising edge of one drone's
  ``hit_obstacle`` flag (two drones hitting the same post are two events); a drone–drone
  event is a rising edge of "some pair of drones of the fleet touches" (a crash of two
  drones is one event, whatever the number of drones involved). ``collisions`` is their
  sum; floor contacts are counted apart (``floor_contacts``).
- *distance deviation* (Fig.15, the thesis's "distance between the drones was preserved
  ... moving from a maximum of 20 centimeters"): for worker i,
  ``| |p_i - p_leader| - |Vd_i| |`` where Vd is the offset of the formation the loop is
  flying (the latched mode): ``cfg.vd_cruiser`` in cruiser mode, ``cfg.vd_safe`` in safe
  mode. The deviation rotations (δyaw, δpitch) preserve these distances, so they need no
  special case. **Transitions**: while the workers move between the two shapes the
  distance cannot match either one; the ``FlightConfig.transition_s`` seconds (default 8 s,
  see there)
  after every change of mode are flagged and left out of ``max_distance_deviation_m``
  and of the percentiles; ``max_distance_deviation_all_m`` includes them.
- *reached_goal*: the leader came within ``goal_tolerance`` (1.5 m) of the goal (before
  any divergence); *time_to_goal_s*: the first such time (``inf`` when never).
- *formation error percentiles*: the 50/90/95/99th percentiles of the deviation over the
  0.2 s log samples and workers (outside transitions), as the thesis's boxplots.
- *diverged*: the physics state left its limits (``make_step``); the fleet is frozen then.

Frames and units as ``_config.py``: world z up, metres, seconds.
"""

from __future__ import annotations

import functools
import math
import os
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ._config import (
    INFERENCES,
    FleetConfig,
    FleetParams,
    as_float,
    check_config,
    check_params,
    float_dtype,
)
from ._control import SWITCHES, DroneObs, _is_tracer, nearest_obstacle
from ._formation import (
    ORDERS,
    distance_deviation,
    fleet_commands_core,
    formation_values,
    safe_mode,
)
from ._quadrotor import (
    CONTACTS,
    FAR,
    MODES,
    FleetState,
    LowLevelConfig,
    check_low_level,
    fleet_model,
    make_step,
    observe,
)
from ._scene import Course, check_obstacles
from ._self_preservation import cube_points
from ._sensing import (
    SR4000,
    SensorSpec,
    check_spec,
    closest_points,
    nearest_cloud_points,
    sense_core,
)

SENSINGS = ("sr4000", "omniscient")
BIG = 1.0e6  # m; "any distance" for the safe-mode latch (finite: gradients stay finite)


# --------------------------------------------------------------------------- settings


class FlightSetup(NamedTuple):
    """Static structure of a flight (Python values; hashable; one compiled program each).

    Attributes:
        mode: physics, ``"mjx"`` or ``"kinematic"`` (``make_step``).
        contacts: ``"distance"`` (analytic sphere checks) or ``"mjx"`` (MuJoCo contacts;
            mjx mode only).
        n_drones: fleet size N = 1 leader + workers; must equal ``1 + cfg.n_workers``.
        capacity: obstacle slots K of every course flown.
        dt: physics time step, s (> 0, ≤ 0.01).
        substeps: physics steps per control period (25 × 2 ms = 50 ms, the rate at which
            the fuzzy controllers run; the thesis gives none for V-REP).
        horizon_s: flight duration, s (rounded up to whole log samples).
        log_every_s: log sampling period, s (0.2 s: ch.4 §IV "the position of each drone
            was taken in a rate of 0.2 seconds"); a whole number of control periods.
        sensing: ``"sr4000"`` (the leader's depth sensor ``sensor``, the thesis) or
            ``"omniscient"`` (the exact closest point of every obstacle within 10 m, all
            around; a cheap reference for big batches, not the thesis's sensor).
        sensor: :class:`~ds_jax.fleet.SensorSpec` (default SR4000 176 × 144, 69° × 56°,
            10 m; decimate for batches, e.g. ``SR4000._replace(n_h=44, n_v=36)``).
        n_points: m, cloud points passed to the controllers (the nearest m; ``sr4000``).
        sp_memory: slots S of the workers' obstacle map (module docstring; ours). 0
            (default) = the thesis: self-preservation sees the current cloud only.
        sp_map_cell: cell size of that map, m (0.25).
        sp_map_reach: cells each way a worker looks up in the map (4: 9³ cells, 1 m at
            0.25 m cells; module docstring).
        inference, switch, order, n_face: static options of ``fleet_commands_core``.
        floor: the model has the z = 0 ground plane.
        log_positions: keep the (S, N, 3) positions in the log (off for big batches).
        remat: recompute each control period in the backward pass (``jax.checkpoint``):
            reverse-mode memory O(periods) carries instead of every period's scan.
    """

    mode: str = "mjx"
    contacts: str = "distance"
    n_drones: int = 4
    capacity: int = 8
    dt: float = 0.002
    substeps: int = 25
    horizon_s: float = 120.0
    log_every_s: float = 0.2
    sensing: str = "sr4000"
    sensor: SensorSpec = SR4000
    n_points: int = 32
    sp_memory: int = 0
    sp_map_cell: float = 0.25
    sp_map_reach: int = 4
    inference: str = "product"
    switch: str = "hard"
    order: str = "thesis"
    n_face: int = 8
    floor: bool = True
    log_positions: bool = True
    remat: bool = False

    @property
    def period(self) -> float:
        """Control period, s."""
        return self.substeps * self.dt

    @property
    def periods_per_log(self) -> int:
        return round(self.log_every_s / self.period)

    @property
    def n_logs(self) -> int:
        """S, log samples of a flight."""
        return math.ceil(self.horizon_s / self.log_every_s - 1e-9)

    @property
    def n_periods(self) -> int:
        """T, control periods of a flight."""
        return self.n_logs * self.periods_per_log


class FlightConfig(NamedTuple):
    """Numbers of the closed loop (a pytree of float arrays; vmap or differentiate).

    Attributes:
        hold_s: () s, safe-mode hold time of the latch (module docstring). 12 s.
        transition_s: () s after each formation-mode change left out of the deviation
            metric. 8 s: the largest slot change (the right worker, cruiser (-1.5, -1.5)
            to line (-4.5, 0), 3.35 m) takes 4.9 s at the worker's 0.6775 m/s top speed;
            the rest is for turning and settling.
        goal_tolerance: () m, the leader "reached the goal" within this distance. 1.5 m:
            the leader's position control (Table 1 δe A1 = [0, 0, 1, 2] m, vx A1 centred
            on 0) slows to 0.075 m/s at 1.5 m and only creeps towards 1 m, so a tighter
            tolerance would measure the creep, not the arrival.
        start_jitter: () m, each start coordinate of each drone is moved by
            ``start_jitter · U(-1, 1)`` (drawn from the flight's key). 0 m: the thesis's
            single run; the batch study uses 0.1 m so that seeds differ.
        memory_s: () s, obstacle memory of the formation's deviation FIS (module
            docstring; ours). 0 (default) = the thesis's literal loop (the deviation FIS
            sees only the nearest point of the current scan); ``study.TUNED`` uses 30 s.
        deviation_rate_dps: () deg/s, largest rate of change of the deviation angles
            (δyaw, δpitch) applied to the formation (ours). inf (default) = the thesis's
            literal loop, where the deviation FIS's output is applied at once: when the
            nearest obstacle jumps (a new object enters the view, the memory expires, safe
            mode starts) the slots jump along a circle of 1.5-2.1 m radius and a worker
            flying straight to its new slot cuts the chord, shortening its distance to the
            leader. A finite rate moves the slots along the circle instead.
    """

    hold_s: jax.Array  # () s
    transition_s: jax.Array  # () s
    goal_tolerance: jax.Array  # () m
    start_jitter: jax.Array  # () m
    memory_s: jax.Array  # () s
    deviation_rate_dps: jax.Array  # () deg/s


def default_flight_config(dtype=None) -> FlightConfig:
    """The default :class:`FlightConfig` (values and reasons in its docstring)."""
    dtype = dtype or float_dtype()
    return FlightConfig(*(jnp.asarray(v, dtype) for v in (12.0, 8.0, 1.5, 0.0, 0.0,
                                                                jnp.inf)))


class FlightLog(NamedTuple):
    """Per-sample log of ONE flight (S samples every ``log_every_s``; W = N - 1 workers).

    State fields are taken at the end of the sample's last control period; collision
    flags are OR-ed over all periods since the previous sample.
    """

    time: jax.Array  # (S,) s
    pos: jax.Array  # (S, N, 3) m, world ((S, 0, 3) when log_positions is False)
    avoid: jax.Array  # (S,) leader's switch weight: 0 position control, 1 obstacle avoidance
    safe: jax.Array  # (S,) bool, the fleet flies the safe (line) formation (latched)
    safe_detected: jax.Array  # (S,) bool, the §III-D.2 test fired in some period
    transition: jax.Array  # (S,) bool, within transition_s of a formation-mode change
    deviation: jax.Array  # (S, W) m, | |worker - leader| - formation value |
    distances: jax.Array  # (S, N, N) m, all drone-drone centre distances (Fig.15)
    hit_drone: jax.Array  # (S, N) bool
    hit_obstacle: jax.Array  # (S, N) bool
    hit_floor: jax.Array  # (S, N) bool
    clearance_drone: jax.Array  # (S, N) m, smallest gap to another drone since the last sample
    clearance_obstacle: jax.Array  # (S, N) m, smallest gap to an obstacle since the last sample
    goal_distance: jax.Array  # (S,) m, leader to goal
    sp_active: jax.Array  # (S, N) bool, self-preservation slid the drone in some period


class FlightMetrics(NamedTuple):
    """Summary of ONE flight (module docstring for the definitions)."""

    collisions: jax.Array  # () int32, drone-drone + drone-obstacle events
    collisions_drone: jax.Array  # () int32, drone-drone events (fleet level)
    collisions_obstacle: jax.Array  # () int32, drone-obstacle events (per drone)
    floor_contacts: jax.Array  # () int32, drone-floor events (per drone)
    max_distance_deviation_m: jax.Array  # () m, outside transitions
    max_distance_deviation_all_m: jax.Array  # () m, whole flight
    max_deviation_per_worker_m: jax.Array  # (W,) m, outside transitions
    deviation_p50_m: jax.Array  # () m (log samples, outside transitions)
    deviation_p90_m: jax.Array  # () m
    deviation_p95_m: jax.Array  # () m
    deviation_p99_m: jax.Array  # () m
    reached_goal: jax.Array  # () bool
    time_to_goal_s: jax.Array  # () s (inf when not reached)
    final_goal_distance_m: jax.Array  # () m, leader to goal at the end
    min_clearance_drone_m: jax.Array  # () m, smallest drone-drone surface gap
    min_clearance_obstacle_m: jax.Array  # () m, smallest drone-obstacle surface gap
    safe_time_s: jax.Array  # () s flown in the safe formation
    avoid_time_s: jax.Array  # () s the leader flew on obstacle avoidance
    first_avoid_time_s: jax.Array  # () s, first period on obstacle avoidance (inf: never)
    excluded_time_s: jax.Array  # () s left out of the deviation metric (transitions)
    diverged: jax.Array  # () bool


class Flight(NamedTuple):
    """Result of :func:`make_flight`'s ``fly``."""

    log: FlightLog
    metrics: FlightMetrics
    final: FleetState


# --------------------------------------------------------------------------- the loop


class _Carry(NamedTuple):
    state: FleetState
    hold: jax.Array  # () s left on the safe-mode latch
    safe: jax.Array  # () bool, latched mode of the previous period
    since_change: jax.Array  # () s since the last mode change
    prev_drone: jax.Array  # () bool, some drone-drone contact in the previous period
    prev_obstacle: jax.Array  # (N,) bool
    prev_floor: jax.Array  # (N,) bool
    n_drone: jax.Array  # () int32
    n_obstacle: jax.Array  # () int32
    n_floor: jax.Array  # () int32
    max_dev: jax.Array  # (W,) m
    max_dev_all: jax.Array  # (W,) m
    reached: jax.Array  # () bool
    t_goal: jax.Array  # () s
    min_cd: jax.Array  # () m
    min_co: jax.Array  # () m
    safe_time: jax.Array  # () s
    avoid_time: jax.Array  # () s
    first_avoid: jax.Array  # () s
    excluded_time: jax.Array  # () s
    mem_point: jax.Array  # (3,) m, world: the deviation FIS's remembered obstacle point
    mem_left: jax.Array  # () s left on the obstacle memory
    dev_angles: jax.Array  # (2,) deg, (δyaw, δpitch) applied in the previous period
    sp_points: jax.Array  # (S, 3) m, world: the workers' obstacle map (module docstring)
    sp_valid: jax.Array  # (S,) bool


def _deviation_step(cfg, transition_s, period, since, prev_safe, safe, pos):
    """One period of the deviation metric: ``(since, transition, dev (W,))``.

    ``since``: seconds since the last formation-mode change (reset to 0 when ``safe`` !=
    ``prev_safe``); the period is a *transition* while ``since < transition_s``; ``dev``
    compares each worker–leader distance with the flown mode's formation value.
    """
    since = jnp.where(safe != prev_safe, 0.0, since + period)
    cru, saf = formation_values(cfg)
    return since, since < transition_s, distance_deviation(pos, jnp.where(safe, saf, cru))


def deviation_trace(cfg: FleetConfig, pos, safe, transition_s, period):
    """The deviation metric of a given trajectory (the loop's own definition, for
    analysis and tests).

    Args:
        cfg: FleetConfig (formation offsets ``vd_cruiser``/``vd_safe``).
        pos: (T, N, 3) m, positions at the end of each period (row 0 of each: the leader).
        safe: (T,) bool, formation mode flown in each period.
        transition_s: s excluded after each mode change; period: s per row.

    Returns:
        ``(dev (T, W), transition (T,), max outside transitions (), max overall ())``;
        the trajectory starts in cruiser mode with no transition pending.
    """
    pos = jnp.asarray(pos)
    safe = jnp.asarray(safe, bool)

    def body(c, x):
        since, prev = c
        p, sf = x
        since, tr, dev = _deviation_step(cfg, transition_s, period, since, prev, sf, p)
        return (since, sf), (dev, tr)

    init = (jnp.asarray(FAR, pos.dtype), jnp.zeros((), bool))
    _, (dev, tr) = jax.lax.scan(body, init, (pos, safe))
    return dev, tr, jnp.max(jnp.where(tr[:, None], 0.0, dev)), jnp.max(dev)


def _pair_distances(pos):
    d = pos[:, None, :] - pos[None, :, :]
    s = jnp.sum(d * d, axis=-1)
    return jnp.where(s > 0, jnp.sqrt(jnp.where(s > 0, s, 1.0)), 0.0)


def _latched_cfg(cfg: FleetConfig, latched):
    """The configuration that makes ``fleet_commands_core`` fly the safe formation while
    ``latched`` (module docstring)."""
    return cfg._replace(
        vd_cruiser=jnp.where(latched, cfg.vd_safe, cfg.vd_cruiser),
        safe_distance=jnp.where(latched, BIG, cfg.safe_distance),
        safe_lateral_min=jnp.where(latched, -BIG, cfg.safe_lateral_min))


def _start_state(setup: FlightSetup, key, cfg, course, fcfg, dtype):
    n = setup.n_drones
    start = course.start.astype(dtype)
    d = course.goal.astype(dtype) - start
    yaw = jnp.arctan2(d[1], d[0])  # face the goal
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    rz = jnp.stack([jnp.stack([c, -s, 0 * c]), jnp.stack([s, c, 0 * c]),
                    jnp.asarray([0.0, 0.0, 1.0], dtype)])
    offsets = jnp.concatenate([jnp.zeros((1, 3), dtype), cfg.vd_cruiser @ rz.T], axis=0)
    jitter = fcfg.start_jitter * jax.random.uniform(key, (n, 3), dtype, -1.0, 1.0)
    pos = start[None, :] + offsets + jitter
    half = 0.5 * yaw
    q = jnp.stack([jnp.cos(half), 0 * half, 0 * half, jnp.sin(half)])
    quat = jnp.broadcast_to(q, (n, 4))
    z3 = jnp.zeros((n, 3), dtype)
    f = jnp.zeros((n,), bool)
    far = jnp.full((n,), FAR, dtype)
    return FleetState(pos=pos, quat=quat, vel=z3, angvel=z3, time=jnp.zeros((), dtype),
                      hit_drone=f, hit_obstacle=f, hit_floor=f, clearance_drone=far,
                      clearance_obstacle=far, diverged=jnp.zeros((), bool))


def _map_slot(cell, slots: int):
    """Slot of integer cells ``cell (..., 3)`` in a table of ``slots`` (module docstring)."""
    c = cell.astype(jnp.uint32) & jnp.uint32(1023)
    h = c[..., 0] | (c[..., 1] << 10) | (c[..., 2] << 20)
    for shift, mul in ((16, 0x85EBCA6B), (13, 0xC2B2AE35)):  # MurmurHash3's finaliser
        h = (h ^ (h >> shift)) * jnp.uint32(mul)
    h = h ^ (h >> 16)
    return (h % jnp.uint32(slots)).astype(jnp.int32)


def _map_cell(points, size: float):
    return jnp.floor(points / size).astype(jnp.int32)


def _map_write(table, valid, points, hit, size: float):
    """The map ``(table (S, 3), valid (S,))`` after writing the points ``(R, 3)`` where
    ``hit (R,)``: each slot takes the last of its hits (a scatter-max of the ray index,
    independent of the order of the writes)."""
    slots = table.shape[0]
    slot = _map_slot(_map_cell(points, size), slots)
    ray = jnp.where(hit, jnp.arange(1, points.shape[0] + 1, dtype=jnp.int32), 0)
    win = jnp.zeros((slots,), jnp.int32).at[slot].max(ray)
    new = win > 0
    table = jnp.where(new[:, None], points[jnp.maximum(win - 1, 0)], table)
    return table, valid | new


def _map_near(table, valid, pos, m: int, size: float, reach: int):
    """The ``m`` map points nearest to ``pos (3,)`` among the cells within ``reach`` cells
    of its own: ``(points (m, 3), mask (m,))``."""
    r = np.arange(-reach, reach + 1)
    off = np.stack(np.meshgrid(r, r, r, indexing="ij"), axis=-1).reshape(-1, 3)
    cells = _map_cell(pos, size)[None, :] + jnp.asarray(off, jnp.int32)
    slot = _map_slot(cells, table.shape[0])
    pts = table[slot]
    ok = valid[slot] & jnp.all(_map_cell(pts, size) == cells, axis=-1)
    d2 = jnp.where(ok, jnp.sum((pts - pos[None, :]) ** 2, axis=-1), jnp.inf)
    _, idx = jax.lax.top_k(-d2, min(m, off.shape[0]))
    return jnp.where(ok[idx, None], pts[idx], 0.0), ok[idx]


def _build_core(setup: FlightSetup, step):
    period = setup.period
    n, w = setup.n_drones, setup.n_drones - 1
    ppl, n_logs = setup.periods_per_log, setup.n_logs

    def sense(pos, quat, obstacles, cfg):
        """The leader's cloud ``(pts, mask)`` and, with ``sp_memory``, the points to write
        to the workers' map ``(pts, hit)`` (module docstring)."""
        if setup.sensing == "omniscient":
            q, dist = closest_points(pos, obstacles)
            m = obstacles.mask & (dist <= 10.0)
            return q, m, q, m
        scan, _ = sense_core(setup.sensor, pos, quat, obstacles, cfg.safe_distance,
                             cfg.safe_lateral_min)
        pts, mask = nearest_cloud_points(scan, pos, setup.n_points)
        if not setup.sp_memory:
            return pts, mask, None, None
        return pts, mask, scan.points.reshape(-1, 3), scan.hit.reshape(-1)

    def period_step(params, cfg, course, fcfg, low, carry: _Carry):
        s = carry.state
        pos, rpy, vel = observe(s)
        drones = DroneObs(pos, rpy, vel)
        leader = DroneObs(pos[0], rpy[0], vel[0])
        pts, mask, new_pts, new_hit = sense(pos[0], s.quat[0], course.obstacles, cfg)
        # safe-mode latch (module docstring): the §III-D.2 test restarts the hold timer
        detected = safe_mode(cfg, leader, pts, mask)
        hold = jnp.where(detected, fcfg.hold_s, jnp.maximum(carry.hold - period, 0.0))
        latched = detected | (hold > 0.0)
        # obstacle memory of the deviation FIS (module docstring)
        near, seen = nearest_obstacle(pos[0], pts, mask)
        d_now = jnp.where(seen, jnp.sum((near - pos[0]) ** 2), jnp.inf)
        alive = carry.mem_left > 0.0
        d_mem = jnp.where(alive, jnp.sum((carry.mem_point - pos[0]) ** 2), jnp.inf)
        use_now = seen & (d_now <= d_mem)
        f_point = jnp.where(use_now, near, carry.mem_point)
        f_valid = seen | alive
        mem_left = jnp.where(use_now, fcfg.memory_s, jnp.maximum(carry.mem_left - period,
                                                                 0.0))
        if setup.sp_memory:
            size = setup.sp_map_cell
            sp_points, sp_valid = _map_write(carry.sp_points, carry.sp_valid, new_pts,
                                             new_hit, size)
            sp = jax.vmap(_map_near, in_axes=(None, None, 0, None, None, None))(
                sp_points, sp_valid, pos[1:], setup.n_points, size, setup.sp_map_reach)
        else:
            sp_points, sp_valid, sp = carry.sp_points, carry.sp_valid, (None, None)
        cmd, info = fleet_commands_core(
            params, _latched_cfg(cfg, latched), drones, course.goal, pts, mask,
            f_point, f_valid, carry.dev_angles, fcfg.deviation_rate_dps * period, *sp,
            inference=setup.inference, switch=setup.switch,
            order=setup.order, n_face=setup.n_face)
        new = step.core(s, cmd, course.obstacles, low)
        ok = ~new.diverged
        # metrics of this period
        since, transition, dev = _deviation_step(cfg, fcfg.transition_s, period,
                                                 carry.since_change, carry.safe, latched,
                                                 new.pos)
        hd = jnp.any(new.hit_drone)
        n_drone = carry.n_drone + (hd & ~carry.prev_drone).astype(jnp.int32)
        n_obst = carry.n_obstacle + jnp.sum(new.hit_obstacle & ~carry.prev_obstacle,
                                            dtype=jnp.int32)
        n_floor = carry.n_floor + jnp.sum(new.hit_floor & ~carry.prev_floor, dtype=jnp.int32)
        gd = new.pos[0] - course.goal
        at_goal = (jnp.sum(gd * gd) <= fcfg.goal_tolerance ** 2) & ok
        t_goal = jnp.where(at_goal & ~carry.reached, new.time, carry.t_goal)
        carry = _Carry(
            state=new, hold=hold, safe=latched, since_change=since, prev_drone=hd,
            prev_obstacle=new.hit_obstacle, prev_floor=new.hit_floor, n_drone=n_drone,
            n_obstacle=n_obst, n_floor=n_floor,
            max_dev=jnp.where(transition, carry.max_dev, jnp.maximum(carry.max_dev, dev)),
            max_dev_all=jnp.maximum(carry.max_dev_all, dev),
            reached=carry.reached | at_goal, t_goal=t_goal,
            min_cd=jnp.minimum(carry.min_cd, jnp.min(new.clearance_drone)),
            min_co=jnp.minimum(carry.min_co, jnp.min(new.clearance_obstacle)),
            safe_time=carry.safe_time + period * latched,
            avoid_time=carry.avoid_time + period * info.leader.switch,
            first_avoid=jnp.where((info.leader.switch > 0.5) & ~jnp.isfinite(carry.first_avoid),
                                  s.time, carry.first_avoid),
            excluded_time=carry.excluded_time + period * transition,
            mem_point=f_point, mem_left=mem_left,
            dev_angles=jnp.stack([info.formation.dyaw, info.formation.dpitch]),
            sp_points=sp_points, sp_valid=sp_valid)
        out = (info.leader.switch, detected, transition, dev, new.hit_drone,
               new.hit_obstacle, new.hit_floor, new.clearance_drone, new.clearance_obstacle,
               info.self_preservation.active)
        return carry, out

    def core(key, params: FleetParams, cfg: FleetConfig, course: Course,
             fcfg: FlightConfig, low: LowLevelConfig) -> Flight:
        core.trace_count[0] += 1
        dtype = cfg.vd_cruiser.dtype
        s0 = _start_state(setup, key, cfg, course, fcfg, dtype)
        z = jnp.zeros((), dtype)
        fz = jnp.zeros((n,), bool)
        i0 = jnp.zeros((), jnp.int32)
        big = jnp.asarray(FAR, dtype)
        carry = _Carry(s0, z, jnp.zeros((), bool), jnp.asarray(FAR, dtype),
                       jnp.zeros((), bool), fz, fz, i0, i0, i0, jnp.zeros((w,), dtype),
                       jnp.zeros((w,), dtype), jnp.zeros((), bool),
                       jnp.asarray(jnp.inf, dtype), big, big, z, z,
                       jnp.asarray(jnp.inf, dtype), z, s0.pos[0], z, jnp.zeros((2,), dtype),
                       jnp.zeros((setup.sp_memory, 3), dtype),
                       jnp.zeros((setup.sp_memory,), bool))

        def sample(carry, _):
            def inner(c, _):
                return period_step(params, cfg, course, fcfg, low, c)

            if setup.remat:
                inner = jax.checkpoint(inner)

            carry, (av, det, tr, dev, h_d, h_o, h_f, c_d, c_o, spa) = jax.lax.scan(
                inner, carry, None, length=ppl)
            s = carry.state
            row = FlightLog(
                time=s.time, pos=s.pos if setup.log_positions else jnp.zeros((0, 3), dtype),
                avoid=av[-1], safe=carry.safe, safe_detected=jnp.any(det),
                transition=tr[-1], deviation=dev[-1], distances=_pair_distances(s.pos),
                hit_drone=jnp.any(h_d, axis=0), hit_obstacle=jnp.any(h_o, axis=0),
                hit_floor=jnp.any(h_f, axis=0), clearance_drone=jnp.min(c_d, axis=0),
                clearance_obstacle=jnp.min(c_o, axis=0),
                goal_distance=jnp.sqrt(jnp.sum((s.pos[0] - course.goal) ** 2)),
                sp_active=jnp.any(spa, axis=0))
            return carry, row

        carry, log = jax.lax.scan(sample, carry, None, length=n_logs)
        keep = ~log.transition[:, None] & jnp.ones((1, w), bool)
        vals = jnp.where(keep, log.deviation, jnp.nan).reshape(-1)
        any_kept = jnp.any(keep)
        pct = jnp.nanpercentile(jnp.where(any_kept, vals, 0.0), jnp.asarray(
            [50.0, 90.0, 95.0, 99.0], dtype))
        gd = carry.state.pos[0] - course.goal
        metrics = FlightMetrics(
            collisions=carry.n_drone + carry.n_obstacle, collisions_drone=carry.n_drone,
            collisions_obstacle=carry.n_obstacle, floor_contacts=carry.n_floor,
            max_distance_deviation_m=jnp.max(carry.max_dev),
            max_distance_deviation_all_m=jnp.max(carry.max_dev_all),
            max_deviation_per_worker_m=carry.max_dev,
            deviation_p50_m=pct[0], deviation_p90_m=pct[1], deviation_p95_m=pct[2],
            deviation_p99_m=pct[3], reached_goal=carry.reached,
            time_to_goal_s=carry.t_goal, final_goal_distance_m=jnp.sqrt(jnp.sum(gd * gd)),
            min_clearance_drone_m=carry.min_cd, min_clearance_obstacle_m=carry.min_co,
            safe_time_s=carry.safe_time, avoid_time_s=carry.avoid_time,
            first_avoid_time_s=carry.first_avoid,
            excluded_time_s=carry.excluded_time, diverged=carry.state.diverged)
        return Flight(log, metrics, carry.state)

    core.trace_count = [0]
    return core


# --------------------------------------------------------------------------- checks


def check_setup(setup) -> FlightSetup:
    """Validates a :class:`FlightSetup`; returns it.

    Besides types and ranges, one flight's log must fit in memory (:func:`check_memory`:
    ``n_logs`` samples of about 355 bytes each for 4 drones under x64, at most
    :data:`MEMORY_FRACTION` of the machine's memory) and have at most :data:`MAX_PERIODS`
    control periods.

    Raises:
        TypeError: ``setup`` is not a :class:`FlightSetup`.
        ValueError: a bad value, or a horizon whose log would not fit.
    """
    if not isinstance(setup, FlightSetup):
        raise TypeError(f"setup: expected a FlightSetup, got {type(setup).__name__}")
    if setup.mode not in MODES:
        raise ValueError(f"setup.mode: expected one of {MODES}, got {setup.mode!r}")
    if setup.contacts not in CONTACTS:
        raise ValueError(f"setup.contacts: expected one of {CONTACTS}, got "
                         f"{setup.contacts!r}")
    if setup.sensing not in SENSINGS:
        raise ValueError(f"setup.sensing: expected one of {SENSINGS}, got {setup.sensing!r}")
    if setup.inference not in INFERENCES:
        raise ValueError(f"setup.inference: expected one of {INFERENCES}, got "
                         f"{setup.inference!r}")
    if setup.switch not in SWITCHES:
        raise ValueError(f"setup.switch: expected one of {SWITCHES}, got {setup.switch!r}")
    if setup.order not in ORDERS:
        raise ValueError(f"setup.order: expected one of {ORDERS}, got {setup.order!r}")
    cube_points(setup.n_face)
    check_spec(setup.sensor)
    for name in ("n_drones", "capacity", "substeps", "n_points", "sp_memory",
                 "sp_map_reach"):
        v = getattr(setup, name)
        low = 0 if name in ("sp_memory", "sp_map_reach") else 1
        if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < low:
            raise ValueError(f"setup.{name}: expected an int >= {low}, got {v!r}")
    if setup.n_drones < 2:
        raise ValueError(f"setup.n_drones: expected >= 2 (a leader and workers), got "
                         f"{setup.n_drones}")
    if setup.n_points > setup.sensor.n_h * setup.sensor.n_v:
        raise ValueError(f"setup.n_points: expected <= the sensor's "
                         f"{setup.sensor.n_h * setup.sensor.n_v} rays, got {setup.n_points}")
    v = setup.sp_map_cell
    if not isinstance(v, (int, float, np.floating, np.integer)) or not np.isfinite(v) or v <= 0:
        raise ValueError(f"setup.sp_map_cell: expected a finite number > 0 (m), got {v!r}")
    for name in ("dt", "horizon_s", "log_every_s"):
        v = getattr(setup, name)
        if not isinstance(v, (int, float, np.floating, np.integer)) or not np.isfinite(v) \
                or v <= 0:
            raise ValueError(f"setup.{name}: expected a finite number > 0 (seconds), got "
                             f"{v!r}")
    ratio = setup.log_every_s / setup.period
    if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
        raise ValueError(f"setup.log_every_s: expected a whole number (>= 1) of control "
                         f"periods ({setup.period:g} s = substeps × dt), got "
                         f"{setup.log_every_s!r}")
    check_memory(setup, 1)
    if setup.horizon_s / setup.period > MAX_PERIODS:
        raise ValueError(f"setup.horizon_s: expected at most {MAX_PERIODS} control periods "
                         f"({MAX_PERIODS * setup.period:.4g} s at {setup.period:g} s each), "
                         f"got {setup.horizon_s!r} s")
    return setup


# --------------------------------------------------------------------------- memory

#: Largest number of control periods of one flight (the loop counters are int32).
MAX_PERIODS = 2**31 - 1
#: Share of the memory (host RAM, and the accelerator's where JAX reports it) that the
#: log buffers of one compiled call may take before :func:`check_memory` refuses it.
MEMORY_FRACTION = 0.5
#: The log fields a sweep's metrics read (the rest of its log is never materialised).
SWEEP_LOG_FIELDS = ("deviation", "transition")
_BOOL_LOG = ("safe", "safe_detected", "transition", "hit_drone", "hit_obstacle",
             "hit_floor", "sp_active")


def _log_row_elems(setup: FlightSetup) -> dict:
    """Elements per log sample of each :class:`FlightLog` field."""
    n = setup.n_drones
    return {"time": 1, "pos": 3 * n if setup.log_positions else 0, "avoid": 1, "safe": 1,
            "safe_detected": 1, "transition": 1, "deviation": n - 1, "distances": n * n,
            "hit_drone": n, "hit_obstacle": n, "hit_floor": n, "clearance_drone": n,
            "clearance_obstacle": n, "goal_distance": 1, "sp_active": n}


def log_bytes(setup: FlightSetup, fields=None, itemsize: int | None = None) -> int:
    """Bytes of ONE flight's :class:`FlightLog` (``setup.n_logs`` samples).

    Args:
        setup: the flight's :class:`FlightSetup`.
        fields: the log fields kept (None: all of them; e.g. a sweep that keeps only the
            metrics needs ``("deviation", "transition")``).
        itemsize: bytes of a float (default: the default float dtype's, 8 under x64).

    Returns:
        ``n_logs × Σ elements × bytes`` (bools 1 byte).
    """
    f = np.dtype(float_dtype()).itemsize if itemsize is None else int(itemsize)
    elems = _log_row_elems(setup)
    keep = FlightLog._fields if fields is None else tuple(fields)
    row = sum(elems[k] * (1 if k in _BOOL_LOG else f) for k in keep)
    return int(setup.n_logs) * row


def course_bytes(setup: FlightSetup, itemsize: int | None = None) -> int:
    """Bytes of one :class:`~ds_jax.fleet.Course` of ``setup.capacity`` slots plus its two
    keys (course and flight)."""
    f = np.dtype(float_dtype()).itemsize if itemsize is None else int(itemsize)
    k = setup.capacity
    return (6 + 6 * k) * f + 5 * k + 16


def memory_budget() -> int:
    """Bytes one compiled flight call may give its log buffers: :data:`MEMORY_FRACTION` of
    the physical memory, and of the default device's memory when JAX reports a limit
    (GPUs)."""
    limits = []
    try:
        limits.append(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, OSError, ValueError):
        pass
    try:
        stats = jax.devices()[0].memory_stats() or {}
        if stats.get("bytes_limit"):
            limits.append(int(stats["bytes_limit"]))
    except Exception:  # noqa: BLE001 - a backend without memory stats: RAM alone
        pass
    total = min(limits) if limits else 16 * 2**30
    return int(MEMORY_FRACTION * total)


def _gb(n: float) -> str:
    return f"{n / 1e9:.3g} GB"


def check_memory(setup: FlightSetup, flights: int = 1, *, courses: int = 0, fields=None,
                 what: str = "flight") -> int:
    """Refuses a call whose log buffers would not fit, before anything is allocated.

    The estimate is ``flights × (log_bytes(setup, fields) + map bytes) + courses ×
    course_bytes(setup)``: the buffers that grow with the horizon and the batch, and the
    workers' obstacle map (``setup.sp_memory`` × 25 bytes per flight: a float64 point and a
    flag per slot); the per-period working memory of sensing and physics is not counted. The limit is :func:`memory_budget`.

    Args:
        setup: the flight's :class:`FlightSetup`.
        flights: flights in one compiled call (batch × grid points).
        courses: courses held at once (their arrays and keys).
        fields: log fields the call keeps (None: all; :func:`log_bytes`).
        what: the name used in the message (``"flight"``, ``"batch"``, ``"sweep"``).

    Returns:
        The estimate in bytes.

    Raises:
        ValueError: the estimate exceeds the budget (the message gives both and what to
            change: ``horizon_s``, ``log_every_s``, or fewer flights per call).
    """
    need = int(flights) * (log_bytes(setup, fields) + 25 * setup.sp_memory) \
        + int(courses) * course_bytes(setup)
    budget = memory_budget()
    if need > budget:
        raise ValueError(
            f"{what}: {flights} flight(s) of horizon_s {setup.horizon_s:g} s "
            f"({setup.n_logs} log samples every {setup.log_every_s:g} s, {setup.n_drones} "
            f"drones){f' and {courses} courses' if courses else ''} need about {_gb(need)} "
            f"of log buffers{' and obstacle maps' if setup.sp_memory else ''}, more than the "
            f"{_gb(budget)} allowed ({MEMORY_FRACTION:.0%} of "
            f"this machine's memory); shorten the horizon, log less often or fly fewer "
            f"flights per call")
    return need


def check_flight_config(fcfg) -> FlightConfig:
    """Validates a :class:`FlightConfig`; returns it with default-float fields."""
    if not isinstance(fcfg, FlightConfig):
        raise TypeError(f"fcfg: expected a FlightConfig (see default_flight_config()), got "
                        f"{type(fcfg).__name__}")
    fcfg = FlightConfig(*(as_float(v) for v in fcfg))
    for name in FlightConfig._fields:
        v = getattr(fcfg, name)
        if np.shape(v) != ():
            raise ValueError(f"fcfg.{name}: expected a scalar, got shape {np.shape(v)}")
        if isinstance(v, jax.core.Tracer):
            continue
        x = float(v)
        if name == "deviation_rate_dps":
            if np.isnan(x) or x <= 0:
                raise ValueError(f"fcfg.{name}: expected a value > 0 (deg/s; inf = no "
                                 f"limit), got {x}")
            continue
        if not np.isfinite(x) or x < 0 or (name == "goal_tolerance" and x <= 0):
            raise ValueError(f"fcfg.{name}: expected a finite value "
                             f"{'> 0' if name == 'goal_tolerance' else '>= 0'}, got {x}")
    return fcfg


def check_course(course, capacity: int, lead: tuple = ()) -> Course:
    """Validates a :class:`~ds_jax.fleet.Course` (or a batch with leading ``lead``)."""
    if not isinstance(course, Course):
        raise TypeError(f"course: expected a Course (thesis_course(), random_course()), got "
                        f"{type(course).__name__}")
    for name in ("start", "goal"):
        v = getattr(course, name)
        if tuple(np.shape(v)) != (*lead, 3):
            raise ValueError(f"course.{name}: expected shape {(*lead, 3)}, got "
                             f"{np.shape(v)}")
        if not isinstance(v, jax.core.Tracer) and not np.all(np.isfinite(np.asarray(v))):
            raise ValueError(f"course.{name}: expected finite values")
    k = np.shape(course.obstacles.kind)[-1] if np.ndim(course.obstacles.kind) else None
    if k is not None and k > capacity:
        raise ValueError(f"course.obstacles: {k} obstacle slots exceed the flight's capacity "
                         f"{capacity} (FlightSetup.capacity)")
    check_obstacles(course.obstacles, capacity=capacity, lead=lead)
    return Course(as_float(course.start), as_float(course.goal), course.obstacles)


def _check_key(key, lead=()):
    try:
        shape = tuple(np.shape(key))
        typed = jnp.issubdtype(key.dtype, jax.dtypes.prng_key)
    except AttributeError:
        raise TypeError(f"key: expected a jax.random key, got {type(key).__name__}") from None
    want = lead if typed else (*lead, 2)
    if shape != want:
        raise ValueError(f"key: expected a key of shape {want}, got {shape}")
    return key


# --------------------------------------------------------------------------- public


def make_flight(setup: FlightSetup | None = None, low: LowLevelConfig | None = None):
    """Builds the closed-loop flight of ONE fleet: ``fly(key, params, cfg, course, fcfg=None,
    low=None) -> Flight``.

    Args:
        setup: :class:`FlightSetup` (static structure: physics mode, sizes, sensor, ...;
            None: the defaults, MJX with the SR4000).
        low: default :class:`~ds_jax.fleet.LowLevelConfig` (None: the airframe's).

    Returns:
        ``fly`` (validates its inputs, then calls a jitted program). Attributes:
        ``fly.core(key, params, cfg, course, fcfg, low)`` the pure unchecked function (jit/
        vmap/grad it); ``fly.batch(keys (B,), params, cfg, courses (B,), fcfg=None,
        low=None)`` one compiled ``vmap`` over fleets (keys and courses batched, controller
        settings shared); ``fly.setup``, ``fly.model``, ``fly.step``, ``fly.low``,
        ``fly.trace_count`` (traces of the core so far).

    Raises:
        ValueError: bad setup values (e.g. ``dt <= 0``), or a horizon whose log would not
            fit in memory (:func:`check_memory`; ``fly.batch`` checks its B flights too).

    Example:
        >>> from ds_jax import fleet
        >>> fly = make_flight(FlightSetup(mode="kinematic", horizon_s=2.0))
        >>> f = fly(jax.random.key(0), fleet.default_params(), fleet.default_config(),
        ...         fleet.thesis_course())
        >>> int(f.metrics.collisions), f.log.pos.shape
        (0, (10, 4, 3))
    """
    setup = check_setup(FlightSetup() if setup is None else setup)
    model = fleet_model(setup.n_drones, capacity=setup.capacity, dt=float(setup.dt),
                        floor=setup.floor)
    step = make_step(setup.mode, model, low, contacts=setup.contacts,
                     substeps=int(setup.substeps))
    low0 = step.cfg
    core = _build_core(setup, step)
    core_jit = jax.jit(core)
    batch_jit = jax.jit(jax.vmap(core, in_axes=(0, None, None, 0, None, None)))

    def _checked(params, cfg, fcfg, low):
        params = check_params(params)
        cfg = check_config(cfg)
        if cfg.n_workers != setup.n_drones - 1:
            raise ValueError(f"cfg: fleet size mismatch: cfg.vd_cruiser has {cfg.n_workers} "
                             f"workers, the flight has n_drones = {setup.n_drones} (1 leader + "
                             f"{setup.n_drones - 1} workers)")
        reach = setup.sp_map_reach * setup.sp_map_cell
        if setup.sp_memory and not _is_tracer(cfg.cube_half) \
                and not _is_tracer(cfg.obstacle_radius):
            need = math.sqrt(2.0) * float(cfg.cube_half) + float(cfg.obstacle_radius)
            if need > reach + 1e-9:
                raise ValueError(
                    f"√2·cfg.cube_half + cfg.obstacle_radius = {need:.3g} m: expected at most "
                    f"the obstacle map's reach, setup.sp_map_reach × setup.sp_map_cell = "
                    f"{reach:.3g} m (the workers' cubes would miss map points that meet "
                    f"them); raise sp_map_reach to {math.ceil(need / setup.sp_map_cell - 1e-9)}")
        fcfg = default_flight_config() if fcfg is None else check_flight_config(fcfg)
        low = low0 if low is None else check_low_level(low)
        return params, cfg, fcfg, low

    def fly(key, params: FleetParams, cfg: FleetConfig, course: Course,
            fcfg: FlightConfig | None = None, low: LowLevelConfig | None = None) -> Flight:
        """One closed-loop flight (module docstring); inputs validated."""
        _check_key(key)
        params, cfg, fcfg, low = _checked(params, cfg, fcfg, low)
        course = check_course(course, setup.capacity)
        return core_jit(key, params, cfg, course, fcfg, low)

    def batch(keys, params: FleetParams, cfg: FleetConfig, courses: Course,
              fcfg: FlightConfig | None = None, low: LowLevelConfig | None = None) -> Flight:
        """B flights in one compiled vmap: ``keys (B,)``, ``courses`` with a leading (B,)."""
        b = int(np.shape(keys)[0]) if np.ndim(keys) >= 1 else None
        if b is None:
            raise ValueError(f"keys: expected a batch of keys (B,), got shape {np.shape(keys)}")
        _check_key(keys, (b,))
        check_memory(setup, b, what="batch")
        params, cfg, fcfg, low = _checked(params, cfg, fcfg, low)
        courses = check_course(courses, setup.capacity, lead=(b,))
        return batch_jit(keys, params, cfg, courses, fcfg, low)

    fly.core = core
    fly.batch = batch
    fly.setup = setup
    fly.model = model
    fly.step = step
    fly.low = low0
    fly.trace_count = core.trace_count
    return fly


@functools.cache
def cached_flight(setup: FlightSetup):
    """:func:`make_flight` memoised on ``setup`` (one compiled program per setup)."""
    return make_flight(setup)


def metrics_dict(metrics: FlightMetrics) -> dict:
    """Host-side ``dict`` of one flight's metrics (JSON-ready: inf -> None)."""
    out = {}
    for name, v in zip(FlightMetrics._fields, metrics):
        a = np.asarray(v)
        if a.dtype == bool or np.issubdtype(a.dtype, np.integer):
            out[name] = a.tolist()
        else:
            out[name] = [None if not np.isfinite(x) else float(x) for x in a.ravel()] \
                if a.ndim else (None if not np.isfinite(a) else float(a))
    return out
