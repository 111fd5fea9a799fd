"""Self-preservation system: fuzzy possibility map on a security cube (thesis ch.4 §III-C).

Written for ONE drone; ``jax.vmap`` over drones. All geometry is in the drone's heading
frame (x forward, y left, z up; see ``_config.py``).

1. **Security cube** of half-size ``h = cfg.cube_half`` centred on the drone, aligned with
   its heading frame.
2. **Possibility vectors Pv** (Fig.7A): each face is divided into ``n_face × n_face`` equal
   cells; the points P are the cell centres (``6·n_face²`` points, none on an edge, none on
   the vertical axis for even ``n_face``), and Pv[i] is the vector from the drone centre to
   P[i].
3. **Fuzziness of each Pv** (Fig.7B): δe = |P| (eq.2, in [h, h√3]), δa = Alg.1 angle of P
   from the heading (degrees); the linear module gives p_lin(δe, δa, vx), the angular
   module p_ang(δe, δa, ωz), joined by the algebraic sum p = p_lin + p_ang - p_lin·p_ang.
   vx, ωz are the drone's current heading-frame velocities.
4. **Neighbours** (other drones as spheres of ``cfg.body_radius``, obstacle points as
   spheres of ``cfg.obstacle_radius``) are *detected* when their sphere meets the cube.
   The **interception area** of a neighbour is the set of Pv whose direction (the ray from
   the centre through P) meets its sphere ("all directions Pv's that meet the surface of
   the detected drone", Fig.9A), plus always the Pv closest in direction to its centre (so
   a small neighbour between two vectors is never missed). Its **repulsive force** is the
   mean possibility over the interception area.
5. **Quadrants** of the neighbour's bearing δa (degrees): Q1 [0, 90) front-left,
   Q2 [90, 180] back-left, Q3 (-180, -90) back-right, Q4 [-90, 0) front-right. A
   neighbour dead ahead (δa = 0) falls in Q1, one dead behind (180) in Q2.
6. **Escape** ("slide to the opposite side ... into directions of 45, 135, -135 and -45
   degrees from the area containing the detected drone"): the bisector of the opposite
   quadrant, i.e. Q1 -> -135°, Q2 -> -45°, Q3 -> 45°, Q4 -> 135°.
7. **Highest-risk neighbour first**: with several detected neighbours, the drone escapes
   from the one with the highest repulsive force F.
8. **Command** (§III-D: the drone "tracks its desired position all the time except when it
   slides"): with ``o = cfg.sp_override`` the horizontal command becomes
   ``(1 - o·F)·cmd_xy + F·escape_speed·(cos θ, sin θ)`` -- at F = 1 and o = 1 the slide
   replaces the position command, at F = 0 nothing changes (our reading of the
   interleaving: the thesis weights the slide by F but does not say how the two commands
   are combined). vz and ωz are untouched.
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
    _fis,
    _is_tracer,
    check_array,
    check_mask,
    check_obs,
    world_to_heading,
    wrap_deg,
)

QUADRANT_ESCAPE_DEG = (-135.0, -45.0, 45.0, 135.0)  # Q1..Q4 -> escape direction (deg)


class SelfPreservationInfo(NamedTuple):
    """Result of :func:`self_preservation` for one drone with K candidate neighbours."""

    correction: jax.Array  # (4,) add to the command (heading frame; only vx, vy nonzero)
    active: jax.Array  # () bool, some neighbour is inside the cube
    force: jax.Array  # () repulsive force of the chosen (highest-risk) neighbour, [0, 1]
    target: jax.Array  # () int, index of that neighbour (-1 when none)
    quadrant: jax.Array  # () int 0..3 (Q1..Q4) of that neighbour (-1 when none)
    escape_deg: jax.Array  # () deg, escape direction in the heading frame (0 when none)
    risk: jax.Array  # (4,) highest force per quadrant Q1..Q4 (0 where none)
    forces: jax.Array  # (K,) force per neighbour (0 where not detected)
    inside: jax.Array  # (K,) bool, neighbour detected (mask & meets the cube)


@functools.cache
def cube_points(n_face: int) -> np.ndarray:
    """Points P on the unit-half-size cube surface, ``(6·n_face², 3)`` (scale by h).

    Faces in the order +x, -x, +y, -y, +z, -z; on each face the ``n_face²`` cell centres.
    """
    if not isinstance(n_face, int) or n_face < 1:
        raise ValueError(f"n_face: expected an int >= 1, got {n_face!r}")
    g = (2.0 * np.arange(n_face) + 1.0) / n_face - 1.0
    u, v = np.meshgrid(g, g, indexing="ij")
    u, v = u.ravel(), v.ravel()
    one = np.ones_like(u)
    faces = []
    for axis in range(3):
        for sign in (1.0, -1.0):
            cols = [None, None, None]
            cols[axis] = sign * one
            others = [a for a in range(3) if a != axis]
            cols[others[0]], cols[others[1]] = u, v
            faces.append(np.stack(cols, axis=1))
    return np.concatenate(faces, axis=0)


@functools.partial(jax.jit, static_argnames=("inference", "n_face"))
def possibility_field(params: FleetParams, cfg: FleetConfig, vx, wz, *, inference="product",
                      n_face: int = 8):
    """The Pv vector field of one drone (ch.4 §III-C, Fig.7, Fig.9); jitted, no checks.

    Args:
        vx: () m/s, the drone's forward velocity (input of the linear module).
        wz: () rad/s, its yaw rate (input of the angular module).

    Returns:
        ``(points (M, 3) m heading frame, possibility (M,) in [0, 1])``, M = 6·n_face².
    """
    q = jnp.asarray(cube_points(n_face), jnp.result_type(cfg.cube_half, float))
    pts = cfg.cube_half * q
    de = jnp.sqrt(jnp.sum(pts * pts, axis=1))  # eq.2 from the centre, >= h > 0
    da = wrap_deg(jnp.rad2deg(jnp.arctan2(pts[:, 1], pts[:, 0])))  # Alg.1 with yaw 0
    vx = jnp.asarray(vx, de.dtype)
    wz = jnp.asarray(wz, de.dtype)

    def one(e, a):  # vx, ωz shared by every vector: their memberships are computed once
        p_lin = _fis(params, "sp_linear", inference, (e, a, vx))[0]
        p_ang = _fis(params, "sp_angular", inference, (e, a, wz))[0]
        return p_lin + p_ang - p_lin * p_ang  # s-norm algebraic sum (§III-C)

    return pts, jax.vmap(one)(de, da)


def _neighbour(pts, poss, h, c, r):
    """Detection and repulsive force of one neighbour at heading-frame ``c (3,)``."""
    # detection: the sphere (c, r) meets the cube [-h, h]^3
    gap = jnp.maximum(jnp.abs(c) - h, 0.0)
    gap2 = jnp.sum(gap * gap)
    inside = (gap2 < r * r) | jnp.all(jnp.abs(c) < h)
    # interception: the direction of Pv (the ray from the centre through P) meets the sphere
    plen = jnp.sqrt(jnp.sum(pts * pts, axis=1))  # (M,)
    u = pts / plen[:, None]
    t = u @ c  # (M,) projection of the centre on each direction
    c2 = jnp.sum(c * c)
    hit = (t > 0.0) & (c2 - t * t <= r * r)
    hit = hit | (c2 <= r * r)  # the neighbour overlaps the centre: every direction
    nearest = jnp.arange(pts.shape[0]) == jnp.argmax(t)
    hit = hit | nearest
    force = jnp.sum(jnp.where(hit, poss, 0.0)) / jnp.sum(hit)
    bearing = wrap_deg(jnp.rad2deg(jnp.arctan2(c[1], c[0])))  # Alg.1 of the neighbour
    quadrant = jnp.where(bearing >= 0.0, jnp.where(bearing < 90.0, 0, 1),
                         jnp.where(bearing < -90.0, 2, 3)).astype(jnp.int32)
    return inside, force, quadrant


def _self_preservation(params, cfg, drone, cmd, neighbours, radii, mask, inference, n_face):
    yaw = drone.rpy[2]
    pts, poss = possibility_field(params, cfg, drone.vel[0], drone.vel[3],
                                  inference=inference, n_face=n_face)
    rel = jnp.where(mask[:, None], neighbours - drone.pos[None, :], 10.0 * cfg.cube_half + 1.0)
    rel = jax.vmap(world_to_heading, in_axes=(0, None))(rel, yaw)  # (K, 3)
    inside, force, quadrant = jax.vmap(_neighbour, in_axes=(None, None, None, 0, 0))(
        pts, poss, cfg.cube_half, rel, radii)
    inside = inside & mask
    forces = jnp.where(inside, force, 0.0)
    active = jnp.any(inside)
    k = jnp.argmax(jnp.where(inside, force, -1.0))  # highest repulsive force first
    f = jnp.where(active, forces[k], 0.0)
    qd = jnp.where(active, quadrant[k], -1).astype(jnp.int32)
    esc = jnp.asarray(QUADRANT_ESCAPE_DEG, forces.dtype)[jnp.clip(qd, 0, 3)]
    esc = jnp.where(active, esc, 0.0)
    th = jnp.deg2rad(esc)
    slide = f * cfg.escape_speed * jnp.stack([jnp.cos(th), jnp.sin(th)])
    dxy = slide - cfg.sp_override * f * cmd[:2]
    corr = jnp.concatenate([dxy, jnp.zeros((2,), dxy.dtype)])
    risk = jnp.stack([jnp.max(jnp.where(inside & (quadrant == i), forces, 0.0),
                              initial=0.0) for i in range(4)])
    target = jnp.where(active, k, -1).astype(jnp.int32)
    return SelfPreservationInfo(corr, active, f, target, qd, esc, risk,
                                forces, inside)


@functools.partial(jax.jit, static_argnames=("inference", "n_face"))
def self_preservation_core(params: FleetParams, cfg: FleetConfig, drone: DroneObs, cmd,
                           neighbours, radii, mask, *, inference="product", n_face=8):
    """Jitted :func:`self_preservation` without input checks."""
    return _self_preservation(params, cfg, drone, cmd, neighbours, radii, mask, inference,
                              n_face)


def self_preservation(params: FleetParams, cfg: FleetConfig, drone: DroneObs, cmd,
                      neighbours, radii=None, mask=None, *, inference="product",
                      n_face: int = 8) -> SelfPreservationInfo:
    """Collision-avoidance correction of one drone's command (ch.4 §III-C).

    See the module docstring for the exact procedure.

    Args:
        params: :class:`FleetParams`.
        cfg: :class:`FleetConfig` (``cube_half``, ``escape_speed``, ``sp_override``,
            ``body_radius`` as the default radius).
        drone: :class:`DroneObs` of this drone (its ``vel[0]`` = vx and ``vel[3]`` = ωz feed
            the fuzzy modules).
        cmd: (4,) the drone's nominal command (heading frame), needed by the override.
        neighbours: (K, 3) m, world centres of the other drones / obstacle points.
        radii: (K,) m (default ``cfg.body_radius`` for all).
        mask: (K,) bool, False = ignore the row (default all True). Masked rows may hold
            NaN.
        n_face: static, Pv points per cube-face side (6·n_face² vectors).

    Returns:
        :class:`SelfPreservationInfo`; ``cmd + info.correction`` is the corrected command.
        No detected neighbour -> zero correction.
    """
    check_inference(inference)
    params = check_params(params)
    cfg = check_config(cfg)
    drone = check_obs("drone", drone)
    check_array("cmd", cmd, (4,))
    nb = np.shape(neighbours)
    if len(nb) != 2 or nb[1] != 3:
        raise ValueError(f"neighbours: expected shape (K, 3), got {nb}")
    k = nb[0]
    if mask is None:
        mask = np.ones((k,), bool)
    check_mask("mask", mask, k)
    concrete_mask = None if _is_tracer(mask) else np.asarray(mask)
    check_array("neighbours", neighbours, (k, 3),
                allow_nonfinite_where=None if concrete_mask is None
                else ~concrete_mask[:, None])
    if radii is None:
        radii = jnp.full((k,), cfg.body_radius)
    check_array("radii", radii, (k,))
    if not _is_tracer(radii) and np.any(np.asarray(radii) < 0):
        raise ValueError("radii: expected non-negative values")
    cube_points(n_face)
    mask = jnp.asarray(mask, bool)
    nbr = jnp.where(mask[:, None], as_float(neighbours), 0.0)
    return self_preservation_core(params, cfg, drone, as_float(cmd), nbr, as_float(radii),
                                  mask, inference=inference, n_face=n_face)
