"""Leader and worker control of the quadral-fuzzy fleet (thesis ch.4 §III-A, §III-B).

Everything here is written for ONE drone and is ``jax.jit``/``jax.vmap``/``jax.grad``-able:
the engines' parameters (:class:`~ds_jax.fleet.FleetParams`) and the configuration numbers
(:class:`~ds_jax.fleet.FleetConfig`) are pytrees of arrays; the inference scheme
(``"product"`` or ``"mamdani"``) and the switch kind (``"hard"`` or ``"smooth"``) are static
keywords.

Frames (see ``_config.py``): positions in the world frame (z up, metres); velocity
commands ``(vx, vy, vz, wz)`` in the drone's heading frame (x forward, y left, z up; m/s and
rad/s); δa, the fuzzy angle input, in degrees.

Leader (§III-A, Fig.3)::

    position control   (δe, δa, δz) to the goal     -> leader_position FIS -> (vx, 0, vz, ωz)
    obstacle avoidance (δe, δy, δz) of the nearest obstacle, heading frame
                                                    -> obstacle_avoidance FIS -> (0, vy, vz, 0)
    switch             avoidance when the obstacle is closer than cfg.switch_distance

Worker (§III-B, Fig.6): three single-input FIS towards the formation slot Wdp:
``δe -> vx`` (worker_vx), ``δz -> vz`` (worker_vz), ``δa -> ωz`` (worker_wz), i.e.
``(vx, 0, vz, ωz)``.

Inputs outside an engine's universe are clipped to it before inference (the same as the
``.fll`` files' ``lock-range: true``): a goal 35 m away counts as 20 m, a worker 3 m off its
slot as 1 m (full speed, vx = 0.6775 m/s in product mode), δz beyond ±5 m (worker) or
±20 m (leader) as the edge, an obstacle beyond 5 m as 5 m (no manoeuvre). The gradient
with respect to a clipped input is 0.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ._config import (
    FleetConfig,
    FleetParams,
    _inference_fns,
    as_float,
    check_config,
    check_inference,
    check_params,
)

SWITCHES = ("hard", "smooth")
FAR = 1.0e6  # m; distance used for "no obstacle" (finite so that gradients stay finite)


class DroneObs(NamedTuple):
    """What the controllers read about one drone (add a leading (N,) axis for a fleet).

    Attributes:
        pos: (3,) world position, m.
        rpy: (3,) roll, pitch, yaw, rad (world z-up; yaw about +z, counter-clockwise).
        vel: (4,) current heading-frame velocity (vx, vy, vz m/s, ωz rad/s).
    """

    pos: jax.Array  # (3,) m, world
    rpy: jax.Array  # (3,) rad
    vel: jax.Array  # (4,) heading frame: vx, vy, vz [m/s], wz [rad/s]


class LeaderInfo(NamedTuple):
    """Diagnostics of :func:`leader_command` (one leader)."""

    switch: jax.Array  # () weight of obstacle avoidance: 0 position control, 1 avoidance
    position_cmd: jax.Array  # (4,) position-control command
    avoid_cmd: jax.Array  # (4,) obstacle-avoidance command
    goal_de: jax.Array  # () m, ch.4 eq.2
    goal_da: jax.Array  # () deg, ch.4 Alg.1 (wrapped to (-180, 180])
    goal_dz: jax.Array  # () m, ch.4 eq.3
    obs_de: jax.Array  # () m, distance to the nearest obstacle (FAR when none)
    obs_dy: jax.Array  # () m, heading-frame lateral offset (left > 0)
    obs_dz: jax.Array  # () m, vertical offset (above > 0)


class WorkerInfo(NamedTuple):
    """Diagnostics of :func:`worker_command` (one worker)."""

    de: jax.Array  # () m, eq.2 to the slot
    da: jax.Array  # () deg, Alg.1 to the slot (or to the slot yaw inside the align radius)
    dz: jax.Array  # () m, eq.3 to the slot


# --------------------------------------------------------------------------- geometry


def wrap_deg(a):
    """Angle(s) in degrees wrapped to (-180, 180]."""
    return 180.0 - jnp.mod(180.0 - a, 360.0)


def wrap_pi(a):
    """Angle(s) in radians wrapped to (-π, π]."""
    return jnp.pi - jnp.mod(jnp.pi - a, 2.0 * jnp.pi)


def delta_e(rp, dp):
    """ch.4 eq.2: Euclidean distance |Dp - Rp| (m) between ``rp (3,)`` and ``dp (3,)``.

    The gradient at rp == dp is 0 (not NaN).
    """
    d = jnp.asarray(dp) - jnp.asarray(rp)
    s = jnp.sum(d * d)
    safe = jnp.where(s > 0, s, 1.0)
    return jnp.where(s > 0, jnp.sqrt(safe), 0.0)


def delta_z(rp, dp):
    """ch.4 eq.3: δz = Dp.z - Rp.z (m), positive when the target is above."""
    return jnp.asarray(dp)[2] - jnp.asarray(rp)[2]


def delta_a(rp, yaw, dp):
    """ch.4 Alg.1: angle (degrees, (-180, 180]) from the heading ``yaw`` (rad) to the
    horizontal bearing of ``dp (3,)`` seen from ``rp (3,)``; positive = counter-clockwise
    (target on the left).

    Alg.1 maps atan2 to [0, 2π), subtracts the yaw and folds |δa| > π back by 2π with a sign
    test; for |bearing - yaw| < 3π that is exactly ``wrap(bearing - yaw)``, computed here.
    Erratum (DESIGN 7): Alg.1 returns radians, but its universe (Table 1) is in degrees;
    this returns degrees. A target straight above/below (zero horizontal offset) has
    bearing atan2(0, 0) = 0.
    """
    d = jnp.asarray(dp) - jnp.asarray(rp)
    bearing = jnp.arctan2(d[1], d[0])  # Alg.1 line 1
    return wrap_deg(jnp.rad2deg(bearing - yaw))  # Alg.1 lines 2-8, in degrees


def world_to_heading(v, yaw):
    """World vector ``v (3,)`` expressed in the heading frame of yaw ``yaw`` (rad)."""
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    return jnp.stack([c * v[0] + s * v[1], -s * v[0] + c * v[1], v[2]])


def heading_to_world(v, yaw):
    """Heading-frame vector ``v (3,)`` (e.g. ``cmd[:3]``) expressed in the world frame."""
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    return jnp.stack([c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]])


def obstacle_offsets(pos, yaw, point):
    """(δe, δy, δz) of an obstacle ``point (3,)`` seen from a drone at ``pos (3,)`` with yaw
    ``yaw`` (rad): Euclidean distance, heading-frame lateral offset (left > 0) and vertical
    offset (above > 0), metres (ch.4 §III-A.2, Fig.5A)."""
    o = world_to_heading(jnp.asarray(point) - jnp.asarray(pos), yaw)
    return delta_e(jnp.zeros_like(o), o), o[1], o[2]


def nearest_obstacle(pos, obstacles, mask):
    """Nearest valid obstacle point to ``pos (3,)``.

    Args:
        pos: (3,) m, world.
        obstacles: (K, 3) m, world (rows with ``mask`` False are ignored, may hold NaN).
        mask: (K,) bool.

    Returns:
        ``(point (3,), valid ())``; ``point`` is ``pos`` when no row is valid.
    """
    pos = jnp.asarray(pos)
    obstacles = jnp.asarray(obstacles)
    mask = jnp.asarray(mask, bool)
    if obstacles.shape[0] == 0:
        return pos, jnp.zeros((), bool)
    obs = jnp.where(mask[:, None], obstacles, pos[None, :])
    d2 = jnp.sum((obs - pos[None, :]) ** 2, axis=1)
    d2 = jnp.where(mask, d2, jnp.inf)
    k = jnp.argmin(d2)
    valid = jnp.any(mask)
    return jnp.where(valid, obs[k], pos), valid


def clip_command(cfg: FleetConfig, cmd):
    """Clips a command ``(vx, vy, vz, wz)`` to the configured limits: horizontal norm
    ≤ ``max_vxy`` (direction kept), |vz| ≤ ``max_vz``, |ωz| ≤ ``max_wz``."""
    vxy = cmd[:2]
    n2 = jnp.sum(vxy * vxy)
    n = jnp.sqrt(jnp.where(n2 > 0, n2, 1.0))
    scale = jnp.where(n > cfg.max_vxy, cfg.max_vxy / n, 1.0)
    return jnp.concatenate([vxy * scale, jnp.clip(cmd[2:3], -cfg.max_vz, cfg.max_vz),
                            jnp.clip(cmd[3:4], -cfg.max_wz, cfg.max_wz)])


# ------------------------------------------------------------------------------ FIS


def _fis(params: FleetParams, field: str, inference: str, x):
    """Engine ``field`` of ``params`` at ``x`` with inputs clipped to the universes.

    ``x``: an ``(n_in,)`` array, or a tuple of ``n_in`` scalars — under ``vmap`` an input
    of the tuple that is not batched keeps its memberships unbatched (the compact
    product evaluator; the self-preservation field's 6·F² vectors share one vx, ωz)."""
    ep = getattr(params, field)
    fn = _inference_fns(inference)[field]
    if not isinstance(x, tuple):
        x = tuple(jnp.asarray(x)[i] for i in range(len(ep.inputs)))
    xs = tuple(jnp.clip(jnp.asarray(xi, v.range.dtype), v.range[0], v.range[1])
               for xi, v in zip(x, ep.inputs))
    return fn(ep, xs) if getattr(fn, "takes_tuple", False) else fn(ep, jnp.stack(xs))


def leader_position_control(params, cfg, leader: DroneObs, goal, *, inference="product"):
    """ch.4 §III-A.1 fuzzy position control of the leader (Tables 1-2, Fig.4).

    Inputs δe (eq.2), δa (Alg.1, degrees) and δz (eq.3) towards ``goal (3,)``; outputs of
    ``leader_position`` (vx, ωz from (δe, δa); vz from (δe, δz)).

    Returns:
        ``(cmd (4,), (de, da, dz))`` with ``cmd = (vx, 0, vz, ωz)`` in the heading frame.
    """
    del cfg
    de = delta_e(leader.pos, goal)
    da = delta_a(leader.pos, leader.rpy[2], goal)
    dz = delta_z(leader.pos, goal)
    y = _fis(params, "leader_position", inference, jnp.stack([de, da, dz]))  # (vx, wz, vz)
    zero = jnp.zeros_like(y[0])
    return jnp.stack([y[0], zero, y[2], y[1]]), (de, da, dz)


def obstacle_avoidance(params, cfg, leader: DroneObs, obstacle, valid, *,
                       inference="product"):
    """ch.4 §III-A.2 fuzzy obstacle avoidance of the leader (Table 3, Fig.5).

    Inputs δe, δy, δz of the nearest ``obstacle (3,)`` (world) in the leader's heading
    frame; outputs of ``obstacle_avoidance`` (vz from (δe, δz); vy from (δe, δy)). With
    ``valid`` False the obstacle is treated as absent (δe = FAR, clipped to 5 m: no
    manoeuvre).

    Returns:
        ``(cmd (4,), (de, dy, dz))``; ``cmd = (0, vy, vz, 0)`` in the heading frame.
    """
    del cfg
    de, dy, dz = obstacle_offsets(leader.pos, leader.rpy[2], obstacle)
    de = jnp.where(valid, de, FAR)
    dy = jnp.where(valid, dy, 0.0)
    dz = jnp.where(valid, dz, 0.0)
    y = _fis(params, "obstacle_avoidance", inference, jnp.stack([de, dy, dz]))  # (vy, vz)
    zero = jnp.zeros_like(y[0])
    return jnp.stack([zero, y[0], y[1], zero]), (de, dy, dz)


def switch_weight(cfg: FleetConfig, distance, switch: str = "hard"):
    """Weight of obstacle avoidance in the leader's command (§III-A.2 switch, Fig.3).

    ``"hard"`` (thesis): 1 when ``distance < cfg.switch_distance``, else 0.
    ``"smooth"`` (kinematic tuning): ``sigmoid((switch_distance - distance) / switch_width)``,
    differentiable in the distance and in both config numbers.
    """
    if switch == "hard":
        return (distance < cfg.switch_distance).astype(jnp.result_type(distance, float))
    if switch == "smooth":
        return jax.nn.sigmoid((cfg.switch_distance - distance) / cfg.switch_width)
    raise ValueError(f"switch: expected one of {SWITCHES}, got {switch!r}")


def _leader_command(params, cfg, leader, goal, obstacle, obstacle_valid, inference, switch):
    pos_cmd, (gde, gda, gdz) = leader_position_control(params, cfg, leader, goal,
                                                       inference=inference)
    av_cmd, (ode, ody, odz) = obstacle_avoidance(params, cfg, leader, obstacle,
                                                 obstacle_valid, inference=inference)
    # Fig.3: the switch hands the leader to the avoider; optionally keep the yaw rate.
    av_cmd = av_cmd.at[3].set(cfg.avoid_yaw_weight * pos_cmd[3])
    s = switch_weight(cfg, ode, switch)
    if switch == "hard":
        cmd = jnp.where(s > 0.5, av_cmd, pos_cmd)
    else:
        cmd = s * av_cmd + (1.0 - s) * pos_cmd
    info = LeaderInfo(s, pos_cmd, av_cmd, gde, gda, gdz, ode, ody, odz)
    return cmd, info


@functools.partial(jax.jit, static_argnames=("inference", "switch"))
def leader_command_core(params: FleetParams, cfg: FleetConfig, leader: DroneObs, goal,
                        obstacle, obstacle_valid, *, inference="product", switch="hard"):
    """Jitted :func:`leader_command` without input checks (for use inside jit/vmap/grad)."""
    return _leader_command(params, cfg, leader, goal, obstacle, obstacle_valid, inference,
                           switch)


def _worker_command(params, cfg, worker, slot, slot_yaw, inference):
    de = delta_e(worker.pos, slot)
    dz = delta_z(worker.pos, slot)
    yaw = worker.rpy[2]

    def bearing(target):  # Alg.1, or the slot yaw inside the align radius
        d = target - worker.pos
        align = d[0] * d[0] + d[1] * d[1] < cfg.worker_align_radius ** 2
        return jnp.where(align, wrap_deg(jnp.rad2deg(slot_yaw - yaw)),
                         delta_a(worker.pos, yaw, target))

    da = bearing(slot)
    ahead = jnp.stack([cfg.worker_lookahead_m, 0.0, 0.0]).astype(slot.dtype)
    da_turn = bearing(slot + heading_to_world(ahead, slot_yaw))
    vx = _fis(params, "worker_vx", inference, de[None])[0]
    gate = jnp.maximum(jnp.cos(jnp.deg2rad(da)), 0.0)
    vx = vx * ((1.0 - cfg.worker_heading_gate) + cfg.worker_heading_gate * gate)
    vz = _fis(params, "worker_vz", inference, dz[None])[0]
    wz = _fis(params, "worker_wz", inference, da_turn[None])[0]
    lateral = world_to_heading(slot - worker.pos, yaw)[1]
    vy = jnp.clip(cfg.worker_lateral_gain * lateral, -1.0, 1.0)
    cmd = jnp.stack([vx, vy, vz, wz])
    return cmd, WorkerInfo(de, da, dz)


@functools.partial(jax.jit, static_argnames=("inference",))
def worker_command_core(params: FleetParams, cfg: FleetConfig, worker: DroneObs, slot,
                        slot_yaw, *, inference="product"):
    """Jitted :func:`worker_command` without input checks."""
    return _worker_command(params, cfg, worker, slot, slot_yaw, inference)


# --------------------------------------------------------------------------- checks


def _is_tracer(x):
    return isinstance(x, jax.core.Tracer)


def check_array(name, x, shape, *, finite=True, allow_nonfinite_where=None):
    """Shape check always; finiteness check for concrete values. Returns ``x``."""
    got = np.shape(x)
    if len(got) != len(shape) or any(s is not None and g != s for g, s in zip(got, shape)):
        want = tuple("N" if s is None else s for s in shape)
        raise ValueError(f"{name}: expected shape {want}, got {got}")
    if finite and not _is_tracer(x):
        try:
            arr = np.asarray(x, dtype=float)
        except (TypeError, ValueError):
            raise TypeError(f"{name}: expected a numeric array, got {type(x).__name__}") \
                from None
        bad = ~np.isfinite(arr)
        if allow_nonfinite_where is not None:
            bad = bad & ~allow_nonfinite_where
        if np.any(bad):
            raise ValueError(f"{name}: expected finite values, got NaN or inf")
    return x


def check_obs(name, obs, lead=()):
    """Validates a :class:`DroneObs` (with leading shape ``lead``)."""
    if not isinstance(obs, DroneObs):
        raise TypeError(f"{name}: expected a DroneObs(pos, rpy, vel), got {type(obs).__name__}")
    check_array(f"{name}.pos", obs.pos, lead + (3,))
    check_array(f"{name}.rpy", obs.rpy, lead + (3,))
    check_array(f"{name}.vel", obs.vel, lead + (4,))
    return DroneObs(*(as_float(x) for x in obs))


def check_mask(name, mask, n):
    got = np.shape(mask)
    if got != (n,):
        raise ValueError(f"{name}: expected shape ({n},), got {got}")
    if not _is_tracer(mask) and np.asarray(mask).dtype != bool:
        raise ValueError(f"{name}: expected a bool array, got dtype {np.asarray(mask).dtype}")
    return mask


def check_switch(switch):
    if switch not in SWITCHES:
        raise ValueError(f"switch: expected one of {SWITCHES}, got {switch!r}")
    return switch


# ---------------------------------------------------------------------------- public


def leader_command(params: FleetParams, cfg: FleetConfig, leader: DroneObs, goal,
                   obstacle=None, obstacle_valid=None, *, inference="product",
                   switch="hard"):
    """Velocity command of the leader (ch.4 §III-A, Fig.3).

    Args:
        params: :class:`FleetParams` (``default_params()``).
        cfg: :class:`FleetConfig` (``default_config()``).
        leader: :class:`DroneObs` of the leader (pos (3,) m, rpy (3,) rad, vel (4,)).
        goal: (3,) m, world; the leader's desired position Dp.
        obstacle: (3,) m, world; the nearest obstacle point (``nearest_obstacle``), or
            None for no obstacle.
        obstacle_valid: () bool; False = no obstacle (default: ``obstacle is not None``).
        inference: ``"product"`` (§III, default) or ``"mamdani"`` (§II).
        switch: ``"hard"`` (thesis threshold) or ``"smooth"`` (sigmoid blend, for
            gradient-based tuning).

    Returns:
        ``(cmd (4,), LeaderInfo)``; ``cmd = (vx, vy, vz, ωz)`` in the leader's heading frame
        (m/s, rad/s): position control ``(vx, 0, vz, ωz)`` or avoidance
        ``(0, vy, vz, avoid_yaw_weight·ωz)``.

    Raises:
        ValueError: wrong shapes, non-finite values, unknown ``inference``/``switch``.

    Example:
        >>> import jax.numpy as jnp
        >>> from ds_jax import fleet
        >>> p, c = fleet.default_params(), fleet.default_config()
        >>> me = fleet.DroneObs(jnp.zeros(3), jnp.zeros(3), jnp.zeros(4))
        >>> cmd, info = fleet.leader_command(p, c, me, jnp.array([10.0, 0.0, 0.0]))
        >>> round(float(cmd[0]), 4)       # vx: δe = 10 m (A4), δa = 0 (A3) -> vx A4
        0.6775
    """
    check_inference(inference)
    check_switch(switch)
    params = check_params(params)
    cfg = check_config(cfg)
    leader = check_obs("leader", leader)
    check_array("goal", goal, (3,))
    if obstacle is None:
        obstacle = leader.pos
        obstacle_valid = False if obstacle_valid is None else obstacle_valid
    else:
        check_array("obstacle", obstacle, (3,))
        obstacle_valid = True if obstacle_valid is None else obstacle_valid
    check_array("obstacle_valid", obstacle_valid, ())
    return leader_command_core(params, cfg, leader, as_float(goal), as_float(obstacle),
                               jnp.asarray(obstacle_valid, bool), inference=inference,
                               switch=switch)


def worker_command(params: FleetParams, cfg: FleetConfig, worker: DroneObs, slot,
                   slot_yaw=0.0, *, inference="product"):
    """Velocity command of one worker towards its formation slot (ch.4 §III-B, Fig.6).

    Three independent FIS: ``worker_vx(δe)``, ``worker_vz(δz)``, ``worker_wz(δa)`` with
    δe (eq.2, clipped to [0, 1] m), δz (eq.3, clipped to [-5, 5] m) and δa (Alg.1, degrees,
    (-180, 180]) towards ``slot``. Within ``cfg.worker_align_radius`` (horizontal) of the
    slot, δa aims at ``slot_yaw`` instead (the bearing of a point straight above/below is
    undefined).

    Args:
        worker: :class:`DroneObs` of the worker.
        slot: (3,) m, world; the desired position Wdp (``formation_slots``).
        slot_yaw: () rad; the formation's heading (the leader's yaw).

    Returns:
        ``(cmd (4,), WorkerInfo)`` with ``cmd = (vx, 0, vz, ωz)`` in the worker's heading
        frame; vx ∈ [0, 1] m/s, vz ∈ [-4, 4] m/s, ωz ∈ [-4, 4] rad/s.
    """
    check_inference(inference)
    params = check_params(params)
    cfg = check_config(cfg)
    worker = check_obs("worker", worker)
    check_array("slot", slot, (3,))
    check_array("slot_yaw", slot_yaw, ())
    return worker_command_core(params, cfg, worker, as_float(slot), as_float(slot_yaw),
                               inference=inference)
