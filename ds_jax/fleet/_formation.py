"""Formation maintenance of the quadral-fuzzy fleet (thesis ch.4 §III-D) and the per-step
control of a whole fleet (leader + workers + self-preservation).

Written for ONE fleet; ``jax.vmap`` over fleets.

Formation (Fig.10-12): the leader's position Lp, its attitude Lw and the obstacle points
give the desired worker positions (slots) Wdp[i]:

- **cruiser** formation (Fig.12A) with offsets ``cfg.vd_cruiser`` (leader frame), rotated
  by the deviation FIS (``deviation``: δyaw from (δe, δy), δpitch from (δe, δz) of the
  nearest obstacle, degrees in [-150, 150]; δyaw > 0 swings the back line to the right,
  δpitch > 0 lifts it);
- **safe (line) mode** (Fig.12B, §III-D.2) with ``cfg.vd_safe`` when there are obstacle
  points on both sides of the leader (heading-frame δy > ``safe_lateral_min`` and
  < -``safe_lateral_min``), each closer than ``cfg.safe_distance`` (1 m). In safe mode the
  deviation angles are not applied (the line follows the leader "through the same space",
  and swinging it away from the nearest side would push it into the other), and δroll
  (``cfg.delta_roll_deg``) is (eq.5 "only applied in safe formation mode").

Rotation and translation, DESIGN erratum 4 (proper matrices, the thesis's order x -> z -> y,
then eq.8)::

    Wdp[i] = Lp + Ry(ωy) · Rz(ωz) · Rx(ωx) · Vd[i]
    ωx = w·Lw.x + δroll (safe mode only),  ωz = Lw.z + δyaw,  ωy = w·Lw.y + δpitch

with ``w = cfg.tilt_weight`` (0 by default: the formation turns with the leader's yaw only;
1 is the thesis's literal Lw.x, Lw.y).

The thesis's literal equations, for the record (ch.4 eq.4-8)::

    eq.4  Wdp.x = (Vd.x·cos(Lw.z) - Vd.x·sin(Lo.z)) + Lp.x
          Wdp.y = (Vd.y·cos(Lw.z) - Vd.y·sin(Lo.z)) + Lp.y
          Wdp.z = Lp.z
    eq.5  Wdp.x = Vd.x
          Wdp.y = Vd.y·cos(δroll + Lw.x) - Vd.z·sin(δroll + Lw.x)
          Wdp.z = Vd.y·sin(δroll + Lw.x) + Vd.z·cos(δroll + Lw.x)
    eq.6  Wdp.x = Wdp.x·cos(δyaw + Lw.z) - Wdp.z·sin(δyaw + Lw.z)
          Wdp.y = Wdp.y
          Wdp.z = Wdp.x·sin(δyaw + Lw.z) + Wdp.z·cos(δyaw + Lw.z)
    eq.7  Wdp.x = Wdp.x·cos(δpitch + Lw.y) - Wdp.y·sin(δpitch + Lw.y)
          Wdp.y = Wdp.x·sin(δpitch + Lw.y) + Wdp.y·cos(δpitch + Lw.y)
          Wdp.z = Wdp.z
    eq.8  Wdp = Wdp + Lp

Why they are wrong: eq.4 multiplies the same component by cos and sin (x·cos - x·sin, a
misprinted rotation that does not preserve lengths: at Lw.z = 45° every offset collapses
onto the leader, and at 90° the middle worker (-1.5, 0) lands at (+1.5, 0), to the right of
a leader facing +y instead of behind it), uses an undefined ``Lo.z`` and drops Vd.z. Eq.5 is a correct
rotation about x. Eq.6 claims a rotation about z but mixes x with z (that is a rotation
about y), and eq.7 claims one about y but mixes x with y (a rotation about z): the axes of
eq.6 and eq.7 are swapped. Both also overwrite Wdp.x before using it in the next line, so
even the intended 2x2 rotation is not applied. The implementation uses proper matrices.

**Caution about the thesis order** (not fixed here, see ``order``): in Ry·Rz·Rx, the pitch
rotation is about the *world* y axis after the yaw. When the leader flies along world x
(yaw 0, the thesis's experiments) δpitch lifts the back line; at yaw = 90° it rolls the
formation instead (the middle worker, then on the world y axis, does not move). Pass
``order="body"`` for Rz(ωz)·Ry(ωy)·Rx(ωx) (yaw last, the aerospace z-y-x convention), where
δpitch always lifts the back line in the leader's heading frame.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ._config import FleetConfig, FleetParams, as_float, check_config, check_inference, check_params
from ._control import (
    DroneObs,
    LeaderInfo,
    WorkerInfo,
    _fis,
    _is_tracer,
    _leader_command,
    _worker_command,
    check_array,
    check_mask,
    check_obs,
    check_switch,
    clip_command,
    nearest_obstacle,
    obstacle_offsets,
)
from ._self_preservation import SelfPreservationInfo, _self_preservation, cube_points

ORDERS = ("thesis", "body")


class FormationInfo(NamedTuple):
    """Diagnostics of :func:`formation_slots` (one fleet, W workers)."""

    slots: jax.Array  # (W, 3) m, world: desired worker positions Wdp
    safe: jax.Array  # () bool, safe (line) mode
    dyaw: jax.Array  # () deg, deviation FIS output (0 in safe mode / without obstacle)
    dpitch: jax.Array  # () deg
    angles: jax.Array  # (3,) rad, (ωx, ωy, ωz) actually applied
    rotation: jax.Array  # (3, 3) the applied rotation matrix


class FleetInfo(NamedTuple):
    """Diagnostics of :func:`fleet_commands` (one fleet of N = 1 + W drones)."""

    leader: LeaderInfo
    formation: FormationInfo
    workers: WorkerInfo  # fields with a leading (W,) axis
    self_preservation: SelfPreservationInfo  # fields with a leading (N,) axis
    nominal: jax.Array  # (N, 4) commands before self-preservation and clipping
    obstacle: jax.Array  # (3,) nearest obstacle point to the leader (world)
    obstacle_valid: jax.Array  # () bool


# -------------------------------------------------------------------------- rotations


def rot_x(a):
    """Rotation matrix (3, 3) about +x by ``a`` rad (right-hand rule)."""
    c, s = jnp.cos(a), jnp.sin(a)
    o, z = jnp.ones_like(c), jnp.zeros_like(c)
    return jnp.stack([jnp.stack([o, z, z]), jnp.stack([z, c, -s]), jnp.stack([z, s, c])])


def rot_y(a):
    """Rotation matrix (3, 3) about +y by ``a`` rad (right-hand rule: +x towards -z)."""
    c, s = jnp.cos(a), jnp.sin(a)
    o, z = jnp.ones_like(c), jnp.zeros_like(c)
    return jnp.stack([jnp.stack([c, z, s]), jnp.stack([z, o, z]), jnp.stack([-s, z, c])])


def rot_z(a):
    """Rotation matrix (3, 3) about +z by ``a`` rad (counter-clockwise seen from above)."""
    c, s = jnp.cos(a), jnp.sin(a)
    o, z = jnp.ones_like(c), jnp.zeros_like(c)
    return jnp.stack([jnp.stack([c, -s, z]), jnp.stack([s, c, z]), jnp.stack([z, z, o])])


def formation_rotation(wx, wy, wz, order: str = "thesis"):
    """Rotation of the formation offsets (rad about x, y, z).

    ``"thesis"``: Ry(wy)·Rz(wz)·Rx(wx) (ch.4 eq.5 -> 6 -> 7: x first, then z, then y; DESIGN
    erratum 4) = scipy ``Rotation.from_euler("xzy", [wx, wz, wy])``.
    ``"body"``: Rz(wz)·Ry(wy)·Rx(wx) = scipy ``from_euler("ZYX", [wz, wy, wx])``.
    """
    if order == "thesis":
        return rot_y(wy) @ rot_z(wz) @ rot_x(wx)
    if order == "body":
        return rot_z(wz) @ rot_y(wy) @ rot_x(wx)
    raise ValueError(f"order: expected one of {ORDERS}, got {order!r}")


# -------------------------------------------------------------------------- formation


def safe_mode(cfg: FleetConfig, leader: DroneObs, obstacles, mask):
    """§III-D.2 trigger: obstacle points on both sides of the leader within
    ``cfg.safe_distance``. ``obstacles (K, 3)`` world, ``mask (K,)`` bool. Returns () bool."""
    obstacles = jnp.asarray(obstacles)
    if obstacles.shape[0] == 0:
        return jnp.zeros((), bool)
    mask = jnp.asarray(mask, bool)
    off = jax.vmap(obstacle_offsets, in_axes=(None, None, 0))(leader.pos, leader.rpy[2],
                                                              obstacles)
    de, dy = off[0], off[1]
    near = mask & (de < cfg.safe_distance)
    left = jnp.any(near & (dy > cfg.safe_lateral_min))
    right = jnp.any(near & (dy < -cfg.safe_lateral_min))
    return left & right


def deviation_angles(params: FleetParams, cfg: FleetConfig, leader: DroneObs, obstacle,
                     valid, *, inference="product"):
    """§III-D.3 deviation FIS (Fig.13): ``(δyaw, δpitch)`` in degrees for the nearest
    ``obstacle (3,)`` (world); (0, 0) when ``valid`` is False."""
    del cfg
    de, dy, dz = obstacle_offsets(leader.pos, leader.rpy[2], obstacle)
    y = _fis(params, "deviation", inference, jnp.stack([de, dy, dz]))
    return jnp.where(valid, y[0], 0.0), jnp.where(valid, y[1], 0.0)


def _formation_slots(params, cfg, leader, obstacle, valid, obstacles, mask, inference,
                     order, prev=None, max_step=None):
    dyaw, dpitch = deviation_angles(params, cfg, leader, obstacle, valid, inference=inference)
    safe = safe_mode(cfg, leader, obstacles, mask)
    vd = jnp.where(safe, cfg.vd_safe, cfg.vd_cruiser)
    roll, pitch, yaw = leader.rpy[0], leader.rpy[1], leader.rpy[2]
    dyaw = jnp.where(safe, 0.0, dyaw)
    dpitch = jnp.where(safe, 0.0, dpitch)
    if prev is not None:  # closed loop: the deviation angles move at most max_step a call
        dyaw = prev[0] + jnp.clip(dyaw - prev[0], -max_step, max_step)
        dpitch = prev[1] + jnp.clip(dpitch - prev[1], -max_step, max_step)
    droll = jnp.where(safe, cfg.delta_roll_deg, 0.0)
    wx = cfg.tilt_weight * roll + jnp.deg2rad(droll)  # eq.5: δroll + Lw.x
    wz = yaw + jnp.deg2rad(dyaw)  # eq.6: δyaw + Lw.z
    wy = cfg.tilt_weight * pitch + jnp.deg2rad(dpitch)  # eq.7: δpitch + Lw.y
    rot = formation_rotation(wx, wy, wz, order)
    slots = leader.pos[None, :] + vd @ rot.T  # eq.8 translation
    return slots, FormationInfo(slots, safe, dyaw, dpitch, jnp.stack([wx, wy, wz]), rot)


@functools.partial(jax.jit, static_argnames=("inference", "order"))
def formation_slots_core(params: FleetParams, cfg: FleetConfig, leader: DroneObs, obstacles,
                         mask, *, inference="product", order="thesis"):
    """Jitted :func:`formation_slots` without input checks."""
    obstacle, valid = nearest_obstacle(leader.pos, obstacles, mask)
    return _formation_slots(params, cfg, leader, obstacle, valid, obstacles, mask, inference,
                            order)


# ------------------------------------------------------------------------ fleet step


def formation_values(cfg: FleetConfig):
    """Worker–leader distances of the two formations: ``(cruiser (W,), safe (W,))`` m."""
    def norm(v):
        return jnp.sqrt(jnp.sum(v * v, axis=-1))

    return norm(cfg.vd_cruiser), norm(cfg.vd_safe)


def distance_deviation(pos, values):
    """| |p_i - p_0| - values_i | for the workers of ``pos (N, 3)``; ``values (W,)`` m."""
    d = pos[1:] - pos[:1]
    s = jnp.sum(d * d, axis=-1)
    dist = jnp.where(s > 0, jnp.sqrt(jnp.where(s > 0, s, 1.0)), 0.0)
    return jnp.abs(dist - values)


def leader_wait_gain(cfg: FleetConfig, pos):
    """Factor of the leader's nominal command (``FleetConfig.leader_wait_m``): 1 while
    every worker of ``pos (N, 3)`` is within d of its formation distance (``vd_cruiser``,
    the flown formation), falling linearly to 0.25 at 2d; 1 when d = 0 (off)."""
    d = cfg.leader_wait_m
    err = jnp.max(distance_deviation(pos, formation_values(cfg)[0]))
    on = d > 0
    safe_d = jnp.where(on, d, 1.0)
    gain = jnp.maximum(0.25, 1.0 - jax.nn.relu(err - safe_d) / safe_d)
    return jnp.where(on, gain, 1.0)


def _fleet_commands(params, cfg, fleet, goal, obstacles, mask, inference, switch, order,
                    n_face, formation_obstacle=None, formation_valid=None,
                    deviation_prev=None, deviation_max_step=None, sp_obstacles=None,
                    sp_mask=None):
    n = fleet.pos.shape[0]
    leader = jax.tree.map(lambda x: x[0], fleet)
    workers = jax.tree.map(lambda x: x[1:], fleet)
    # 1. leader (§III-A): nearest obstacle -> position control / avoidance / switch
    obstacle, valid = nearest_obstacle(leader.pos, obstacles, mask)
    lcmd, linfo = _leader_command(params, cfg, leader, goal, obstacle, valid, inference,
                                  switch)
    # 2. formation (§III-D): slots of the workers (the deviation FIS sees the leader's
    # nearest obstacle, or the point the caller passes, e.g. a remembered one)
    f_obstacle = obstacle if formation_obstacle is None else formation_obstacle
    f_valid = valid if formation_valid is None else formation_valid
    slots, finfo = _formation_slots(params, cfg, leader, f_obstacle, f_valid, obstacles,
                                    mask, inference, order, deviation_prev,
                                    deviation_max_step)
    # 3. workers (§III-B): three single-input FIS towards the slots
    wcmd, winfo = jax.vmap(_worker_command, in_axes=(None, None, 0, 0, None, None))(
        params, cfg, workers, slots, leader.rpy[2], inference)
    lcmd = lcmd * leader_wait_gain(cfg, fleet.pos)
    nominal = jnp.concatenate([lcmd[None, :], wcmd], axis=0)  # (N, 4)
    # 4. self-preservation (§III-C) of every drone against the others and the obstacle
    # points: the leader's cloud, or for the workers the points the caller passes
    dt = fleet.pos.dtype

    def sp(i, drone, cmd, points, valid):
        nb = jnp.concatenate([fleet.pos, points], axis=0)  # (N + K, 3)
        radii = jnp.concatenate([jnp.full((n,), cfg.body_radius, dt),
                                 jnp.full((points.shape[0],), cfg.obstacle_radius, dt)])
        m = jnp.concatenate([jnp.arange(n) != i, valid])
        return _self_preservation(params, cfg, drone, cmd, nb, radii, m, inference, n_face)

    if sp_obstacles is None:
        spinfo = jax.vmap(sp, in_axes=(0, 0, 0, None, None))(jnp.arange(n), fleet, nominal,
                                                              obstacles, mask)
    else:
        spl = sp(0, leader, nominal[0], obstacles, mask)
        spw = jax.vmap(sp)(jnp.arange(1, n), workers, nominal[1:], sp_obstacles, sp_mask)
        width = n + max(obstacles.shape[0], sp_obstacles.shape[1])

        def join(a, b):  # per-neighbour fields padded to one width
            if a.ndim and a.shape[-1] != b.shape[-1] and b.ndim == 2:
                a = jnp.pad(a, (0, width - a.shape[0]))
                b = jnp.pad(b, ((0, 0), (0, width - b.shape[1])))
            return jnp.concatenate([a[None], b], axis=0)

        spinfo = jax.tree.map(join, spl, spw)
    cmd = jax.vmap(clip_command, in_axes=(None, 0))(cfg, nominal + spinfo.correction)
    return cmd, FleetInfo(linfo, finfo, winfo, spinfo, nominal, obstacle, valid)


@functools.partial(jax.jit, static_argnames=("inference", "switch", "order", "n_face"))
def fleet_commands_core(params: FleetParams, cfg: FleetConfig, fleet: DroneObs, goal,
                        obstacles, mask, formation_obstacle=None, formation_valid=None,
                        deviation_prev=None, deviation_max_step=None, sp_obstacles=None,
                        sp_mask=None, *, inference="product", switch="hard", order="thesis",
                        n_face=8):
    """Jitted :func:`fleet_commands` without input checks (vmap it over fleets).

    ``formation_obstacle (3,)`` world m / ``formation_valid ()`` bool (both or neither):
    the obstacle point given to the formation's deviation FIS instead of the leader's
    nearest cloud point (the closed loop passes its obstacle memory,
    ``ds_jax.fleet._sim``); the leader's own control always uses the nearest point.
    ``deviation_prev (2,)`` deg / ``deviation_max_step ()`` deg (both or neither): the
    (δyaw, δpitch) applied in the previous call; the new ones move at most
    ``deviation_max_step`` from them (the closed loop's rate limit,
    ``FlightConfig.deviation_rate_dps``). ``info.formation.dyaw/dpitch`` are the applied
    angles. ``sp_obstacles (W, M, 3)`` world m / ``sp_mask (W, M)`` bool (both or
    neither): each worker's obstacle points for its self-preservation instead of
    ``obstacles`` (the closed loop passes its map's, ``FlightSetup.sp_memory``); the
    leader's always sees ``obstacles``. ``info.self_preservation.forces/inside`` are then padded to
    N + max(K, M) columns."""
    return _fleet_commands(params, cfg, fleet, goal, obstacles, mask, inference, switch,
                           order, n_face, formation_obstacle, formation_valid,
                           deviation_prev, deviation_max_step, sp_obstacles, sp_mask)


# ---------------------------------------------------------------------------- public


def _check_obstacles(obstacles, mask):
    ob = np.shape(obstacles)
    if len(ob) != 2 or ob[1] != 3:
        raise ValueError(f"obstacles: expected shape (K, 3), got {ob}")
    k = ob[0]
    if mask is None:
        mask = np.ones((k,), bool)
    check_mask("obstacle_mask", mask, k)
    cm = None if _is_tracer(mask) else np.asarray(mask)
    check_array("obstacles", obstacles, (k, 3),
                allow_nonfinite_where=None if cm is None else ~cm[:, None])
    mask = jnp.asarray(mask, bool)
    obstacles = jnp.where(mask[:, None], as_float(obstacles), 0.0)
    return obstacles, mask


def formation_slots(params: FleetParams, cfg: FleetConfig, leader: DroneObs, obstacles,
                    obstacle_mask=None, *, inference="product", order="thesis"):
    """Desired worker positions Wdp (ch.4 §III-D, eq.5-8 corrected; module docstring).

    Args:
        leader: :class:`DroneObs` of the leader (pos m, rpy rad).
        obstacles: (K, 3) m, world obstacle points seen by the leader (K may be 0).
        obstacle_mask: (K,) bool, False = padding (may hold NaN); default all True.
        order: ``"thesis"`` (Ry·Rz·Rx, default) or ``"body"`` (Rz·Ry·Rx).

    Returns:
        ``(slots (W, 3) m world, FormationInfo)``; rows in the order of ``cfg.vd_cruiser``
        (middle, left, right).

    Example:
        >>> import jax.numpy as jnp
        >>> from ds_jax import fleet
        >>> p, c = fleet.default_params(), fleet.default_config()
        >>> me = fleet.DroneObs(jnp.zeros(3), jnp.zeros(3), jnp.zeros(4))
        >>> slots, _ = fleet.formation_slots(p, c, me, jnp.zeros((0, 3)))
        >>> slots.tolist()[1]                 # the left worker, 1.5 m behind, 1.5 m left
        [-1.5, 1.5, 0.0]
    """
    check_inference(inference)
    if order not in ORDERS:
        raise ValueError(f"order: expected one of {ORDERS}, got {order!r}")
    params = check_params(params)
    cfg = check_config(cfg)
    leader = check_obs("leader", leader)
    obstacles, mask = _check_obstacles(obstacles, obstacle_mask)
    return formation_slots_core(params, cfg, leader, obstacles, mask, inference=inference,
                                order=order)


def fleet_commands(params: FleetParams, cfg: FleetConfig, fleet: DroneObs, goal, obstacles,
                   obstacle_mask=None, *, inference="product", switch="hard",
                   order="thesis", n_face: int = 8):
    """One control step of a whole fleet: the four subsystems of ch.4 Fig.1.

    Order: (1) nearest obstacle to the leader, leader position control / obstacle
    avoidance / switch; (2) formation slots (deviation FIS, safe mode, rotations);
    (3) worker controllers towards their slots; (4) self-preservation of every drone
    against the other drones and the obstacle points; (5) clip to the speed limits.

    Args:
        params: :class:`FleetParams`; cfg: :class:`FleetConfig`.
        fleet: :class:`DroneObs` with a leading axis N = 1 + cfg.n_workers: row 0 the
            leader, rows 1.. the workers in the order of ``cfg.vd_cruiser`` (middle, left,
            right).
        goal: (3,) m, world; the leader's desired position.
        obstacles: (K, 3) m, world obstacle points from the leader's sensor (K may be 0).
        obstacle_mask: (K,) bool, False = padding; default all True.
        inference, switch, order, n_face: static options (see :func:`leader_command`,
            :func:`formation_slots`, :func:`self_preservation`).

    Returns:
        ``(cmd (N, 4), FleetInfo)``; ``cmd[i] = (vx, vy, vz, ωz)`` in drone i's heading frame
        (m/s, rad/s).

    Raises:
        ValueError: fleet size ≠ 1 + cfg.n_workers, wrong shapes, non-finite values.
    """
    check_inference(inference)
    check_switch(switch)
    if order not in ORDERS:
        raise ValueError(f"order: expected one of {ORDERS}, got {order!r}")
    cube_points(n_face)
    params = check_params(params)
    cfg = check_config(cfg)
    if not isinstance(fleet, DroneObs):
        raise TypeError(f"fleet: expected a DroneObs with a leading (N,) axis, got "
                        f"{type(fleet).__name__}")
    n_expected = 1 + cfg.n_workers
    n = np.shape(fleet.pos)[0] if np.ndim(fleet.pos) == 2 else None
    if n != n_expected:
        raise ValueError(f"fleet: expected 1 leader + {cfg.n_workers} workers = {n_expected} "
                         f"drones (pos shape ({n_expected}, 3)), got pos shape "
                         f"{np.shape(fleet.pos)}")
    fleet = check_obs("fleet", fleet, (n_expected,))
    check_array("goal", goal, (3,))
    obstacles, mask = _check_obstacles(obstacles, obstacle_mask)
    return fleet_commands_core(params, cfg, fleet, as_float(goal), obstacles, mask,
                               inference=inference, switch=switch, order=order, n_face=n_face)

