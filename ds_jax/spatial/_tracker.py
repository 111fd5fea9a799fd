"""Multi-object tracker: 3D constant-acceleration Kalman filters with gated greedy assignment.

The thesis identifies "the same token" in two frames by class and distance alone
(ch.6 §II-B.3, ch.5 Alg.2; see :mod:`._syntax`). This module is our tracker for the same
job, with memory: one Kalman filter per object, fixed capacity ``T`` and masks, so one frame
is one jitted call and a sequence one ``lax.scan``.

Model (per track, sensor frame x forward, y left, z up; metres, seconds)
-------------------------------------------------------------------------
* State ``x = (p, v, a)`` (9,): position, velocity, acceleration, ordered
  ``[px py pz vx vy vz ax ay az]``; covariance ``P`` (9, 9).
* Transition (constant acceleration): ``F = F₁(Δt) ⊗ I₃`` with
  ``F₁ = [[1, Δt, Δt²/2], [0, 1, Δt], [0, 0, 1]]``.
* Process noise: white jerk of spectral density ``q = jerk_psd`` (m²/s⁵) on each axis,
  ``Q = q·Q₁(Δt) ⊗ I₃``, ``Q₁ = [[Δt⁵/20, Δt⁴/8, Δt³/6], [Δt⁴/8, Δt³/3, Δt²/2],
  [Δt³/6, Δt²/2, Δt]]`` (the discretised continuous Wiener-acceleration model).
* Measurement: the token's 3D centre ``z = p + w``, ``w ~ N(0, σ² I₃)``,
  ``σ = meas_std``. Updates use the Joseph form.
* Egomotion (DESIGN.md erratum 6): before association every track is moved into the
  current sensor frame with the sensor's pose change ``T = T_prev⁻¹ T_cur``:
  ``p ← Rᵀ(p - t)``, ``v ← Rᵀv``, ``a ← Rᵀa``, ``P ← B P Bᵀ`` with ``B = I₃ ⊗ Rᵀ``. The
  state is therefore the object's motion over the ground, in current sensor axes, and a
  static object has zero velocity however the sensor moves.

Association
-----------
* Gate: Mahalanobis ``d² = yᵀS⁻¹y <= gate`` with ``y = z - p̂``, ``S = P_pp + σ²I``; the
  default ``gate = 11.345`` is the 99 % point of χ² with 3 degrees of freedom.
* Class consistency: a track only takes detections of the class it was born with.
* Cost ``d² + ln det S`` (the negative log-likelihood up to a constant, so a young track
  with a wide ``S`` does not outbid a mature one).
* **Greedy best-first assignment**, not Hungarian: the result of taking, ``min(T, K)``
  times, the globally cheapest gated (track, detection) pair whose track and detection are
  still free (ties: lowest track index, then lowest detection index); computed in rounds of
  mutually-cheapest pairs (:func:`greedy_assign`), with the same result.
  Limits: greedy is optimal when the cheapest pair of every conflict is also in the optimal
  assignment; it can differ from the minimum-total-cost assignment when one track's best
  detection is slightly better for a second track whose alternative lies outside its gate
  (e.g. costs [[1, 2], [1.5, ∞]]: greedy takes (0,0) and leaves track 1 unmatched, Hungarian
  takes (0,1), (1,0)). With motion prediction the crossing of two targets is resolved by the
  prediction (see tests/spatial/test_tracker.py), where nearest-neighbour on the last
  positions swaps identities.

Track management
----------------
* Birth: every masked detection left unassigned starts a track in the lowest free slot
  (detections in index order), ``v = a = 0``, ``P = diag(σ², σ_v0², σ_a0²) ⊗ I₃`` with
  ``σ_v0 = init_vel_std``, ``σ_a0 = init_acc_std``; ids count up from 0 per sequence.
  Detections beyond the free capacity are dropped (``n_dropped``).
* Confirmation: ``hits >= min_hits`` (default 2: a velocity needs two measurements, as
  the thesis's token needs two instants).
* Death: after more than ``max_misses`` consecutive frames without a measurement, or on the
  first miss of an unconfirmed track.

Outputs per track (:class:`TrackOutput`): id, class, position, velocity vector, speed
``|v|``, direction ``atan2(vy, vx)`` (heading in the sensor frame, ch.6 eq.7), acceleration
vector, tangential acceleration ``a·v/|v|`` (the rate of change of speed, ch.6 eq.8), life
time (seconds since birth), hits, misses; per detection the slot and id it went to.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ._syntax import TWISTS, check_sequence, motion_from_inputs, sequence_motions

CHI2_3_99 = 11.344866730144373  # 99 % quantile of χ²(3), scipy.stats.chi2.ppf(0.99, 3)
_STATE = 9


class TrackerParams(NamedTuple):
    """Tracker parameters (a pytree: vmap to sweep; defaults for walking people)."""

    jerk_psd: float | jax.Array = 1.0  # q, m²/s⁵ white-jerk spectral density
    meas_std: float | jax.Array = 0.05  # σ, m per axis (D435 at 1-3 m ≈ 2 % of depth)
    init_vel_std: float | jax.Array = 1.5  # m/s, newborn velocity σ (brisk walk)
    init_acc_std: float | jax.Array = 1.0  # m/s², newborn acceleration σ
    gate: float | jax.Array = CHI2_3_99  # Mahalanobis² gate, χ²(3) 99 %
    max_misses: int | jax.Array = 3  # frames coasted before deletion (0.3 s at 10 Hz)
    min_hits: int | jax.Array = 2  # measurements before a track is confirmed


DEFAULT_TRACKER = TrackerParams()


class TrackState(NamedTuple):
    """Tracks of one scene (fixed capacity T; ``active`` False = free slot)."""

    x: jax.Array  # (T, 9) [p, v, a], current sensor frame, m, m/s, m/s²
    P: jax.Array  # (T, 9, 9) covariance
    cls: jax.Array  # (T,) int32 class
    track_id: jax.Array  # (T,) int32, -1 = free
    active: jax.Array  # (T,) bool
    hits: jax.Array  # (T,) int32 measurements so far
    misses: jax.Array  # (T,) int32 consecutive frames without a measurement
    birth_time: jax.Array  # (T,) s
    time: jax.Array  # () s, time of the last frame
    next_id: jax.Array  # () int32


class TrackOutput(NamedTuple):
    """Per-frame tracker output (T tracks, K detections)."""

    track_id: jax.Array  # (T,) int32, -1 = free slot
    active: jax.Array  # (T,) bool
    confirmed: jax.Array  # (T,) bool, active and hits >= min_hits
    updated: jax.Array  # (T,) bool, measured (or born) this frame
    cls: jax.Array  # (T,) int32
    position: jax.Array  # (T, 3) m, sensor frame
    velocity: jax.Array  # (T, 3) m/s
    speed: jax.Array  # (T,) m/s, |v|
    direction: jax.Array  # (T,) rad, atan2(vy, vx)
    acceleration: jax.Array  # (T, 3) m/s²
    acceleration_tangential: jax.Array  # (T,) m/s², a·v/|v| (0 when |v| = 0)
    life_time: jax.Array  # (T,) s since birth
    hits: jax.Array  # (T,) int32
    misses: jax.Array  # (T,) int32
    det_track: jax.Array  # (K,) int32 slot each detection went to, -1 = none/dropped
    det_id: jax.Array  # (K,) int32 track id of each detection, -1 = none
    n_dropped: jax.Array  # () int32 detections not tracked for lack of capacity


# --------------------------------------------------------------------------- filters


def _f1(dt):
    one, zero = jnp.ones_like(dt), jnp.zeros_like(dt)
    return jnp.stack([jnp.stack([one, dt, 0.5 * dt * dt]), jnp.stack([zero, one, dt]),
                      jnp.stack([zero, zero, one])])


def _q1(dt):
    d2, d3 = dt * dt, dt * dt * dt
    d4, d5 = d3 * dt, d3 * d2
    return jnp.stack([jnp.stack([d5 / 20, d4 / 8, d3 / 6]), jnp.stack([d4 / 8, d3 / 3, d2 / 2]),
                      jnp.stack([d3 / 6, d2 / 2, dt])])


def ca_matrices(dt, jerk_psd):
    """``F`` (9, 9) and ``Q`` (9, 9) of the constant-acceleration model over ``dt``."""
    eye3 = jnp.eye(3, dtype=jnp.result_type(dt))
    return jnp.kron(_f1(dt), eye3), jerk_psd * jnp.kron(_q1(dt), eye3)


def _to_current_frame(x, P, motion):
    """Tracks (T, 9), (T, 9, 9) -> the current sensor frame of pose change ``motion``."""
    R, t = motion[:3, :3], motion[:3, 3]
    B = jnp.kron(jnp.eye(3, dtype=x.dtype), R.T)
    x = x @ B.T
    x = x.at[:, :3].add(-(R.T @ t)[None, :])
    P = jnp.einsum("ij,tjk,lk->til", B, P, B)
    return x, P


def greedy_assign(cost, valid):
    """Greedy best-first assignment (pure; jittable).

    The result of repeating ``min(T, K)`` times: take the cheapest ``valid`` pair whose row
    and column are both still free (ties: lowest row, then lowest column).

    Computed in rounds: each round takes at once every free pair that is the cheapest of
    its row and of its column under the order (cost, row, column). Sequential greedy takes
    exactly those pairs too (the pairs of a round share no row or column, and a pair that
    is cheapest in its row and column stays available until greedy takes it), so the result
    is identical; well-separated targets need one or two rounds instead of ``min(T, K)``
    sequential steps.

    Args:
        cost: (T, K) float. valid: (T, K) bool (gated pairs).

    Returns:
        ``(row_to_col (T,), col_to_row (K,))`` int32, -1 = unassigned.
    """
    cost = jnp.asarray(cost)
    nt, nk = cost.shape
    r2c = jnp.full(nt, -1, jnp.int32)
    c2r = jnp.full(nk, -1, jnp.int32)
    if nt == 0 or nk == 0:
        return r2c, c2r
    c0 = jnp.where(valid, cost, jnp.inf)
    rows = jnp.arange(nt, dtype=jnp.int32)
    cols = jnp.arange(nk, dtype=jnp.int32)

    def body(carry):
        c, r2c, c2r, _ = carry
        rbest = jnp.argmin(c, axis=1).astype(jnp.int32)  # (T,) lowest column on ties
        cbest = jnp.argmin(c, axis=0).astype(jnp.int32)  # (K,) lowest row on ties
        pick_r = (cbest[rbest] == rows) & jnp.isfinite(c[rows, rbest])
        pick_c = pick_r[cbest] & (rbest[cbest] == cols)
        r2c = jnp.where(pick_r, rbest, r2c)
        c2r = jnp.where(pick_c, cbest, c2r)
        c = jnp.where(pick_r[:, None] | pick_c[None, :], jnp.inf, c)
        return c, r2c, c2r, jnp.any(pick_r)

    _, r2c, c2r, _ = jax.lax.while_loop(lambda carry: carry[3], body,
                                        (c0, r2c, c2r, jnp.asarray(True)))
    return r2c, c2r


def _inv_logdet_3x3(S):
    """Inverse and log-determinant of symmetric positive-definite (T, 3, 3) matrices
    (closed form: adjugate / determinant; cheaper than batched LU on the CPU)."""
    a, b, c = S[:, 0, 0], S[:, 0, 1], S[:, 0, 2]
    d, e, f = S[:, 1, 1], S[:, 1, 2], S[:, 2, 2]
    A = d * f - e * e
    B = c * e - b * f
    C = b * e - c * d
    det = a * A + b * B + c * C
    D = a * f - c * c
    E = b * c - a * e
    G = a * d - b * b
    adj = jnp.stack([jnp.stack([A, B, C], -1), jnp.stack([B, D, E], -1),
                     jnp.stack([C, E, G], -1)], -2)
    return adj / det[:, None, None], jnp.log(det)


# ------------------------------------------------------------------------------ core


def tracker_init(capacity: int, dtype=None) -> TrackState:
    """Empty tracker with ``capacity`` slots."""
    dtype = dtype or (jnp.float64 if jax.config.jax_enable_x64 else jnp.float32)
    t = int(capacity)
    return TrackState(x=jnp.zeros((t, _STATE), dtype),
                      P=jnp.tile(jnp.eye(_STATE, dtype=dtype), (t, 1, 1)),
                      cls=jnp.zeros(t, jnp.int32), track_id=jnp.full(t, -1, jnp.int32),
                      active=jnp.zeros(t, bool), hits=jnp.zeros(t, jnp.int32),
                      misses=jnp.zeros(t, jnp.int32), birth_time=jnp.zeros(t, dtype),
                      time=jnp.zeros((), dtype), next_id=jnp.zeros((), jnp.int32))


def tracker_step(params: TrackerParams, state: TrackState, position, cls, mask, time, motion):
    """One frame of the tracker (pure, unchecked; jit with :data:`tracker_core`).

    Args:
        params: :class:`TrackerParams`. state: :class:`TrackState` (T slots).
        position: (K, 3) detections' 3D centres, current sensor frame, m.
        cls: (K,) int. mask: (K,) bool (False = padding; fold ``valid3d`` in).
        time: () s (> ``state.time`` once tracks exist).
        motion: (4, 4) sensor pose change ``T_prev⁻¹ T_cur`` in sensor axes.

    Returns:
        ``(state, TrackOutput)``.
    """
    x, P = state.x, state.P
    dtype = x.dtype
    z = jnp.asarray(position, dtype)
    cls = jnp.asarray(cls).astype(jnp.int32)
    mask = jnp.asarray(mask, bool)
    time = jnp.asarray(time, dtype)
    motion = jnp.asarray(motion, dtype)
    nt, nk = x.shape[0], z.shape[0]
    active = state.active
    eye9 = jnp.eye(_STATE, dtype=dtype)

    # egomotion, then constant-acceleration prediction
    dt = time - state.time
    dt = jnp.where(dt > 0, dt, 0.0)
    x, P = _to_current_frame(x, P, motion)
    F, Q = ca_matrices(dt, jnp.asarray(params.jerk_psd, dtype))
    x = x @ F.T
    P = jnp.einsum("ij,tjk,lk->til", F, P, F) + Q[None]
    x = jnp.where(active[:, None], x, 0.0)
    P = jnp.where(active[:, None, None], P, eye9)

    # gating and cost
    r_var = jnp.asarray(params.meas_std, dtype) ** 2
    S = P[:, :3, :3] + r_var * jnp.eye(3, dtype=dtype)[None]
    S = 0.5 * (S + jnp.swapaxes(S, 1, 2))
    Sinv, logdet = _inv_logdet_3x3(S)
    y = z[None, :, :] - x[:, None, :3]  # (T, K, 3)
    d2 = jnp.einsum("tki,tij,tkj->tk", y, Sinv, y)
    valid = (active[:, None] & mask[None, :] & (state.cls[:, None] == cls[None, :])
             & (d2 <= params.gate))
    r2c, c2r = greedy_assign(d2 + logdet[:, None], valid)
    matched = r2c >= 0

    # Kalman update (Joseph form) of the matched tracks
    zt = z[jnp.clip(r2c, 0, max(nk - 1, 0))] if nk else jnp.zeros((nt, 3), dtype)
    yt = zt - x[:, :3]
    gain = jnp.einsum("tij,tjk->tik", P[:, :, :3], Sinv)  # (T, 9, 3) = P Hᵀ S⁻¹
    x_up = x + jnp.einsum("tij,tj->ti", gain, yt)
    ikh = eye9[None] - jnp.concatenate([gain, jnp.zeros((nt, _STATE, 6), dtype)], axis=2)
    P_up = (jnp.einsum("tij,tjk,tlk->til", ikh, P, ikh)
            + r_var * jnp.einsum("tij,tkj->tik", gain, gain))
    x = jnp.where(matched[:, None], x_up, x)
    P = jnp.where(matched[:, None, None], P_up, P)
    P = 0.5 * (P + jnp.swapaxes(P, 1, 2))
    hits = jnp.where(matched, state.hits + 1, state.hits)
    misses = jnp.where(matched, 0, jnp.where(active, state.misses + 1, state.misses))

    # death
    min_hits = jnp.asarray(params.min_hits, jnp.int32)
    dead = active & ((misses > params.max_misses) | ((hits < min_hits) & (misses > 0)))
    active = active & ~dead

    # birth: k-th unassigned detection -> k-th free slot
    free = ~active
    unassigned = mask & (c2r < 0)
    det_rank = jnp.cumsum(unassigned.astype(jnp.int32)) - 1
    slot_rank = jnp.cumsum(free.astype(jnp.int32)) - 1
    E = free[:, None] & unassigned[None, :] & (slot_rank[:, None] == det_rank[None, :])
    born = jnp.any(E, axis=1)
    bdet = jnp.argmax(E, axis=1) if nk else jnp.zeros(nt, jnp.int32)
    n_born = jnp.sum(born).astype(jnp.int32)
    zb = z[bdet] if nk else jnp.zeros((nt, 3), dtype)
    x_new = jnp.concatenate([zb, jnp.zeros((nt, 6), dtype)], axis=1)
    p0 = jnp.stack([r_var, jnp.asarray(params.init_vel_std, dtype) ** 2,
                    jnp.asarray(params.init_acc_std, dtype) ** 2])
    P_new = jnp.diag(jnp.repeat(p0, 3))
    x = jnp.where(born[:, None], x_new, x)
    P = jnp.where(born[:, None, None], P_new[None], P)
    x = jnp.where((active | born)[:, None], x, 0.0)
    P = jnp.where((active | born)[:, None, None], P, eye9)
    new_ids = state.next_id + jnp.where(born, det_rank[bdet] if nk else 0, 0)
    track_id = jnp.where(born, new_ids, jnp.where(active, state.track_id, -1)).astype(jnp.int32)
    tcls = jnp.where(born, cls[bdet] if nk else 0, state.cls).astype(jnp.int32)
    hits = jnp.where(born, 1, jnp.where(active, hits, 0)).astype(jnp.int32)
    misses = jnp.where(born | ~active, 0, misses).astype(jnp.int32)
    birth_time = jnp.where(born, time, jnp.where(active, state.birth_time, 0.0))
    active = active | born
    n_unassigned = jnp.sum(unassigned).astype(jnp.int32)

    new = TrackState(x=x, P=P, cls=tcls, track_id=track_id, active=active, hits=hits,
                     misses=misses, birth_time=birth_time, time=time,
                     next_id=(state.next_id + n_born).astype(jnp.int32))

    # outputs
    slot_of_born = jnp.where(jnp.any(E, axis=0), jnp.argmax(E, axis=0), -1) if nt else \
        jnp.full(nk, -1, jnp.int32)
    det_track = jnp.where(c2r >= 0, c2r, slot_of_born).astype(jnp.int32)
    det_id = jnp.where(det_track >= 0, track_id[jnp.clip(det_track, 0, max(nt - 1, 0))], -1) \
        if nt else jnp.full(nk, -1, jnp.int32)
    v = x[:, 3:6]
    a = x[:, 6:9]
    speed = jnp.sqrt(jnp.sum(v * v, axis=1))
    moving = speed > 1e-12
    a_tan = jnp.where(moving, jnp.sum(a * v, axis=1) / jnp.where(moving, speed, 1.0), 0.0)
    out = TrackOutput(
        track_id=track_id, active=active, confirmed=active & (hits >= min_hits),
        updated=(matched & active) | born, cls=tcls, position=x[:, :3], velocity=v,
        speed=speed, direction=jnp.arctan2(v[:, 1], v[:, 0]), acceleration=a,
        acceleration_tangential=a_tan,
        life_time=jnp.where(active, time - birth_time, 0.0), hits=hits, misses=misses,
        det_track=det_track, det_id=det_id.astype(jnp.int32),
        n_dropped=(n_unassigned - n_born).astype(jnp.int32))
    return new, out


tracker_core = jax.jit(tracker_step)
tracker_core.__doc__ = "Jitted :func:`tracker_step` (one frame; vmap over scenes)."


def tracker_scan(params: TrackerParams, state: TrackState, positions, cls, mask, timestamps,
                 motions):
    """:func:`tracker_step` over a sequence with ``lax.scan`` (pure, unchecked, one scene).

    Args:
        positions: (N, K, 3). cls, mask: (N, K). timestamps: (N,) s.
        motions: (N, 4, 4), row i = pose change from frame i-1 to i (row 0 unused when the
            state is fresh).

    Returns:
        ``(final TrackState, TrackOutput with a leading N axis)``.
    """

    def body(st, xs):
        return tracker_step(params, st, *xs)

    return jax.lax.scan(body, state, (jnp.asarray(positions), jnp.asarray(cls),
                                      jnp.asarray(mask, bool), jnp.asarray(timestamps),
                                      jnp.asarray(motions)))


tracker_scan_core = jax.jit(tracker_scan)
tracker_scan_core.__doc__ = "Jitted :func:`tracker_scan` (one sequence; vmap over scenes)."


# ---------------------------------------------------------------------------- public


def check_tracker_params(params) -> TrackerParams:
    if not isinstance(params, TrackerParams):
        raise TypeError(f"params: expected a TrackerParams, got {type(params).__name__}")
    for name in ("jerk_psd", "meas_std", "init_vel_std", "init_acc_std", "gate"):
        v = np.asarray(getattr(params, name), dtype=float)
        if v.shape or not (np.isfinite(v) and v > 0):
            raise ValueError(f"params.{name}: expected a finite scalar > 0, got {v!r}")
    for name in ("max_misses", "min_hits"):
        v = getattr(params, name)
        if not (isinstance(v, (int, np.integer)) and v >= 0):
            raise ValueError(f"params.{name}: expected an integer >= 0, got {v!r}")
    return params


def track(positions, cls, timestamps, *, mask=None, motion=None, linear=None, angular=None,
          twist: str = "se3", params: TrackerParams = DEFAULT_TRACKER, capacity: int = 16):
    """Validated tracking of a detection sequence (one jitted ``lax.scan``).

    Args:
        positions: (N, K, 3) detections' 3D centres, sensor frame (x fwd, y left, z up), m.
        cls: (N, K) int classes. timestamps: (N,) s, strictly increasing.
        mask: (N, K) bool (False = padding / no valid depth), default all True.
        motion: (N or N-1, 4, 4) sensor pose changes (frame i-1 -> i, sensor axes), or
        linear, angular: (N or N-1, 3) sensor velocities in sensor axes held over each
            interval (``twist`` as :func:`~._syntax.sensor_motion`). None: a still sensor.
        params: :class:`TrackerParams`. capacity: track slots T (static).

    Returns:
        ``(TrackOutput with leading N axis, final TrackState)``.

    Raises:
        ValueError/TypeError: bad shapes, non-increasing timestamps (dt <= 0), a non-rigid
        motion, capacity < 1, bad parameters.

    Example:
        >>> ts = np.arange(5) * 0.1
        >>> pos = np.stack([[[1.0 + 0.5 * t, 0.0, 0.0]] for t in ts])  # (5, 1, 3)
        >>> out, _ = track(pos, np.zeros((5, 1), int), ts, capacity=2)
        >>> [int(i) for i in out.det_id[:, 0]]
        [0, 0, 0, 0, 0]
    """
    check_tracker_params(params)
    if twist not in TWISTS:
        raise ValueError(f"twist: expected one of {TWISTS}, got {twist!r}")
    if not (isinstance(capacity, (int, np.integer)) and capacity >= 1):
        raise ValueError(f"capacity: expected an integer >= 1, got {capacity!r}")
    p, c, _, m, ts = check_sequence(positions, cls, None, mask, timestamps)
    M = sequence_motions(p.shape[0], ts, motion, linear, angular, twist)
    dtype = np.float64 if jax.config.jax_enable_x64 else np.float32
    t_rel = ts - (ts[0] if ts.size else 0.0)
    state = tracker_init(int(capacity), dtype)
    final, out = tracker_scan_core(params, state, jnp.asarray(p, dtype), jnp.asarray(c),
                                   jnp.asarray(m), jnp.asarray(t_rel, dtype),
                                   jnp.asarray(M, dtype))
    return out, final


def track_step(params: TrackerParams, state: TrackState, position, cls, time, *, mask=None,
               motion=None, linear=None, angular=None, twist: str = "se3"):
    """Validated single frame of the tracker (online use; jitted, no retrace for a fixed K).

    ``time`` must exceed ``state.time`` once the tracker holds tracks. The motion arguments
    are as :func:`track` for one interval ((4, 4) or (3,) each). Returns ``(state, output)``.
    """
    check_tracker_params(params)
    if not isinstance(state, TrackState):
        raise TypeError(f"state: expected a TrackState, got {type(state).__name__}")
    p = np.asarray(position, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"position: expected (K, 3) metres, got shape {p.shape}")
    p3, c3, _, m3, _ = check_sequence(p[None], np.asarray(cls)[None],
                                      None, None if mask is None else np.asarray(mask)[None],
                                      [0.0])
    t = float(time)
    if not np.isfinite(t):
        raise ValueError("time: expected finite seconds")
    dt = t - float(state.time)
    if bool(np.any(np.asarray(state.active))) and dt <= 0:
        raise ValueError(f"time: must exceed the last frame's time (dt = {dt!r} s)")
    M = motion_from_inputs(1, [dt if dt > 0 else 1.0],
                           None if motion is None else np.asarray(motion)[None],
                           None if linear is None else np.asarray(linear)[None],
                           None if angular is None else np.asarray(angular)[None], twist)[0]
    dtype = state.x.dtype
    return tracker_core(params, state, jnp.asarray(p3[0], dtype), jnp.asarray(c3[0]),
                        jnp.asarray(m3[0]), jnp.asarray(t, dtype), jnp.asarray(M, dtype))
