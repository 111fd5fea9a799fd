"""DeepSpatial's per-frame pipeline on the JAX-free edge runtime: numpy + onnxruntime only.

The same four stages as the JAX path of :mod:`ds_jax.spatial` (thesis ch.6 §II-B), for a
robot that has only ``numpy`` and ``onnxruntime`` (a Jetson):

1. detector: :class:`ds_jax.spatial.YoloDetector` (its module is numpy + onnxruntime);
2. lexical analysis (ch.6 eq.1-5): :func:`tokens` — the definition of
   :func:`ds_jax.spatial.lexical_tokens` (clipped boxes, pixel spans, central window, 3D
   centre of the valid depth, grey histogram, the fast ``samples`` / ``hist_samples`` /
   ``histograms=False`` modes), computed per box with numpy slices;
3. tracking: :class:`Tracker` — :func:`ds_jax.spatial.tracker_step` (constant-acceleration
   Kalman filters, egomotion, χ² gate, greedy best-first assignment, birth/death), vectorised
   over the track slots;
4. prediction (ch.6 eq.9-10 corrected, §IV rules): :func:`predict` —
   :func:`ds_jax.spatial.prediction_core`.

Frames and units as there: camera frame x right, y down, z forward; sensor frame x forward,
y left, z up; metres, seconds, radians; boxes ``x0, y0, x1, y1`` pixels. Outputs are numpy
:class:`Tokens`, :class:`TrackOutput` and :class:`Prediction` named tuples with the JAX
types' field names. tests/edge/test_spatial.py checks, in a process where ``import jax``
fails, that the tokens equal the JAX path's (1e-5) and the tracks and predictions too.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..spatial._detector import Detections, YoloDetector, load_names

N_BINS = 256
DEFAULT_WINDOW = 0.2  # ch.6 eq.5
DEFAULT_HORIZONS = (1.0, 3.0, 5.0)  # s, ch.6 §II-B.4
CHI2_3_99 = 11.344866730144373  # χ²(3) 99 %
_GREY_RGB = (9798, 19235, 3735)  # OpenCV RGB2GRAY, 15-bit fixed point
DYNAMIC_NAMES = (  # ch.6 Table I "Is it dynamic?" (as ds_jax.spatial.DYNAMIC_CLASSES)
    "person", "bicycle", "car", "motorbike", "aeroplane", "bus", "train", "truck", "boat",
    "bird", "cat", "dog", "horse", "sheep", "cow", "elephant", "bear", "zebra", "giraffe",
    "frisbee", "snowboard", "sports ball", "skateboard", "surfboard", "tennis racket", "chair",
)
_COCO = load_names(None)
DYNAMIC_CLASSES = tuple(_COCO.index(n) for n in DYNAMIC_NAMES)
_DYNAMIC_TABLE = np.isin(np.arange(len(_COCO)), DYNAMIC_CLASSES)


class TrackerParams(NamedTuple):
    """As :class:`ds_jax.spatial.TrackerParams` (same defaults)."""

    jerk_psd: float = 1.0  # m²/s⁵
    meas_std: float = 0.05  # m
    init_vel_std: float = 1.5  # m/s
    init_acc_std: float = 1.0  # m/s²
    gate: float = CHI2_3_99
    max_misses: int = 3
    min_hits: int = 2


class PredictionParams(NamedTuple):
    """As :class:`ds_jax.spatial.PredictionParams` (same defaults)."""

    collision_distance: float = 0.5  # m
    safe_distance: float = 0.5  # m
    min_speed: float = 0.05  # m/s
    towards_speed: float = 0.05  # m/s


DEFAULT_TRACKER = TrackerParams()
DEFAULT_PREDICTION = PredictionParams()


class Tokens(NamedTuple):
    """Tokens of one frame, K padded boxes (numpy; fields as ds_jax.spatial.Tokens)."""

    class_id: np.ndarray  # (K,) int32
    prob: np.ndarray  # (K,)
    center: np.ndarray  # (K, 2) (u, v) px
    width: np.ndarray  # (K,) px
    height: np.ndarray  # (K,) px
    position: np.ndarray  # (K, 3) camera frame m
    position_sensor: np.ndarray  # (K, 3) sensor frame m
    valid3d: np.ndarray  # (K,) bool
    n_valid: np.ndarray  # (K,) int32
    hist_peak: np.ndarray  # (K,) int32, -1 = not computed
    hist_sum: np.ndarray  # (K,) int32 pixels in the clipped box
    life_time: np.ndarray  # (K,) s (0 here)
    mask: np.ndarray  # (K,) bool


class TrackOutput(NamedTuple):
    """Per-frame tracker output (fields as ds_jax.spatial.TrackOutput)."""

    track_id: np.ndarray
    active: np.ndarray
    confirmed: np.ndarray
    updated: np.ndarray
    cls: np.ndarray
    position: np.ndarray  # (T, 3) m, sensor frame
    velocity: np.ndarray  # (T, 3) m/s
    speed: np.ndarray
    direction: np.ndarray  # rad, atan2(vy, vx)
    acceleration: np.ndarray
    acceleration_tangential: np.ndarray
    life_time: np.ndarray
    hits: np.ndarray
    misses: np.ndarray
    det_track: np.ndarray  # (K,)
    det_id: np.ndarray  # (K,)
    n_dropped: np.ndarray  # ()


class Prediction(NamedTuple):
    """Forecast and ch.6 §IV decisions (fields as ds_jax.spatial.Prediction)."""

    future: np.ndarray  # (K, H, 3) m
    sensor_future: np.ndarray  # (H, 3) m
    distance_now: np.ndarray
    distance_future: np.ndarray
    collision_now: np.ndarray
    collision: np.ndarray
    collision_index: np.ndarray
    moving: np.ndarray
    radial_speed: np.ndarray
    towards: np.ndarray
    exempt: np.ndarray
    alert: np.ndarray
    record: np.ndarray
    stop: np.ndarray


def is_dynamic(cls) -> np.ndarray:
    """ch.6 Table I "Is it dynamic?" for COCO class indices."""
    c = np.asarray(cls)
    inside = (c >= 0) & (c < len(_DYNAMIC_TABLE))
    return inside & _DYNAMIC_TABLE[np.clip(c, 0, len(_DYNAMIC_TABLE) - 1)]


def rgb_to_grey(rgb) -> np.ndarray:
    """uint8 RGB ``(..., 3)`` -> uint8 grey exactly as OpenCV ``COLOR_RGB2GRAY`` (OpenCV
    itself for an image when installed: the same integers, faster)."""
    c = np.asarray(rgb)
    if c.ndim == 3 and c.dtype == np.uint8:
        try:
            import cv2

            return cv2.cvtColor(np.ascontiguousarray(c), cv2.COLOR_RGB2GRAY)
        except ImportError:
            pass
    c = c.astype(np.int32)
    y = (c[..., 0] * _GREY_RGB[0] + c[..., 1] * _GREY_RGB[1] + c[..., 2] * _GREY_RGB[2]
         + (1 << 14)) >> 15
    return y.astype(np.uint8)


# ---------------------------------------------------------------------------- lexical


def _span(lo, hi, n, nonempty):
    a = np.floor(lo).astype(np.int64)
    b = np.maximum(np.ceil(hi).astype(np.int64) - 1, a)
    a, b = np.maximum(a, 0), np.minimum(b, n - 1)
    return a, b, nonempty & (a <= b)


def _grid(a, b, s):
    """Sample pixels of the inclusive range a..b (ds_jax.spatial._lexical "Fast modes")."""
    n = b - a + 1
    m = min(n, s)
    t = np.arange(m)
    return a + ((2 * t + 1) * n) // (2 * m)


def tokens(depth, grey, boxes, scores, classes, box_mask, intrinsics,
           window: float = DEFAULT_WINDOW, *, samples: int | None = None,
           histograms: bool = True, hist_samples: int | None = None) -> Tokens:
    """Lexical analysis of ONE frame (the definition of ds_jax.spatial.lexical_tokens).

    Args:
      depth: ``(H, W)`` float depth [m] (0 / NaN / inf / negative = invalid); its float
        dtype is the computation's (float32 or float64).
      grey: ``(H, W)`` uint8 grey or ``(H, W, 3)`` uint8 RGB (unused if not histograms).
      boxes: ``(K, 4)`` x0, y0, x1, y1 px. scores, classes, box_mask: ``(K,)``.
      intrinsics: fx, fy, cx, cy [px]. window, samples, histograms, hist_samples: as
        :func:`ds_jax.spatial.lexical_analysis`.
    """
    depth = np.asarray(depth)
    if depth.ndim != 2 or not np.issubdtype(depth.dtype, np.floating):
        raise TypeError(f"depth: expected a float (H, W) array in metres, got "
                        f"{depth.dtype} {depth.shape}")
    fdt = depth.dtype.type
    h, w = depth.shape
    boxes = np.asarray(boxes, fdt).reshape(-1, 4)
    k = boxes.shape[0]
    box_mask = np.asarray(box_mask, bool).reshape(k)
    fx, fy, cx, cy = (fdt(v) for v in np.asarray(intrinsics, float).reshape(4))
    window = fdt(window)
    x0, x1 = np.clip(boxes[:, 0], 0, w), np.clip(boxes[:, 2], 0, w)
    y0, y1 = np.clip(boxes[:, 1], 0, h), np.clip(boxes[:, 3], 0, h)
    bw, bh = x1 - x0, y1 - y0
    two = fdt(2)
    uc, vc = x0 + bw / two, y0 + bh / two
    nonempty = box_mask & (bw > 0) & (bh > 0)
    ra, rb, rok = _span(y0, y1, h, nonempty)
    ca, cb, cok = _span(x0, x1, w, nonempty)
    box_ok = rok & cok
    half = window / two
    wra, wrb, wrok = _span(vc - half * bh, vc + half * bh, h, nonempty)
    wca, wcb, wcok = _span(uc - half * bw, uc + half * bw, w, nonempty)
    win_ok = wrok & wcok

    sums = np.zeros((k, 4), fdt)  # n, Σx, Σy, Σz
    for i in np.flatnonzero(win_ok):
        if samples is None:
            rows = np.arange(wra[i], wrb[i] + 1)
            cols = np.arange(wca[i], wcb[i] + 1)
            z = depth[wra[i]:wrb[i] + 1, wca[i]:wcb[i] + 1]
        else:
            rows = _grid(int(wra[i]), int(wrb[i]), int(samples))
            cols = _grid(int(wca[i]), int(wcb[i]), int(samples))
            z = depth[np.ix_(rows, cols)]
        ok = np.isfinite(z) & (z > 0)
        z = np.where(ok, z, fdt(0))
        xw = (cols.astype(fdt) - cx) / fx
        yw = (rows.astype(fdt) - cy) / fy
        sums[i] = (ok.sum(), (z * xw[None, :]).sum(), (z * yw[:, None]).sum(), z.sum())
    n_valid = np.round(sums[:, 0]).astype(np.int32)
    valid3d = n_valid > 0
    inv = np.where(valid3d, 1.0 / np.where(valid3d, sums[:, 0], 1.0), 0.0).astype(fdt)
    pos = sums[:, 1:] * inv[:, None]
    pos_s = np.stack([pos[:, 2], -pos[:, 0], -pos[:, 1]], axis=1)

    total = np.where(box_ok, (rb - ra + 1) * (cb - ca + 1), 0).astype(np.int32)
    peak = np.full(k, -1 if not histograms else 0, np.int32)
    if histograms:
        g = np.asarray(grey)
        if g.ndim == 3 and hist_samples is None:
            g = rgb_to_grey(g)
        for i in np.flatnonzero(box_ok):
            if hist_samples is None:
                vals = g[ra[i]:rb[i] + 1, ca[i]:cb[i] + 1]
            else:  # only the samples are converted from RGB
                vals = g[np.ix_(_grid(int(ra[i]), int(rb[i]), int(hist_samples)),
                                _grid(int(ca[i]), int(cb[i]), int(hist_samples)))]
                if vals.ndim == 3:
                    vals = rgb_to_grey(vals.reshape(-1, 3))
            peak[i] = int(np.argmax(np.bincount(vals.ravel(), minlength=N_BINS)))
    m = box_mask
    zero = fdt(0)
    return Tokens(
        class_id=np.where(m, np.asarray(classes).astype(np.int32).reshape(k), 0),
        prob=np.where(m, np.asarray(scores, fdt).reshape(k), zero),
        center=np.where(m[:, None], np.stack([uc, vc], axis=1), zero),
        width=np.where(m, bw, zero), height=np.where(m, bh, zero),
        position=pos, position_sensor=pos_s, valid3d=valid3d, n_valid=n_valid,
        hist_peak=peak, hist_sum=total, life_time=np.zeros(k, fdt), mask=m)


# ------------------------------------------------------------------------- egomotion


def _coeffs(theta2):
    if theta2 < 1e-4:  # θ < 1e-2: series, as ds_jax.spatial._egomotion
        a = 1 - theta2 / 6 + theta2 ** 2 / 120
        b = 0.5 - theta2 / 24 + theta2 ** 2 / 720
        c = 1 / 6 - theta2 / 120 + theta2 ** 2 / 5040 - theta2 ** 3 / 362880
        return a, b, c
    t = math.sqrt(theta2)
    half = math.sin(0.5 * t) / (0.5 * t)
    return math.sin(t) / t, 0.5 * half * half, (t - math.sin(t)) / (theta2 * t)


def se3_exp(xi) -> np.ndarray:
    """Pose ``(4, 4)`` of a twist ``(ρ, φ)`` (metres, radians), translational part first."""
    xi = np.asarray(xi, float).reshape(6)
    rho, phi = xi[:3], xi[3:]
    a, b, c = _coeffs(float(phi @ phi))
    K = np.array([[0, -phi[2], phi[1]], [phi[2], 0, -phi[0]], [-phi[1], phi[0], 0]])
    K2 = K @ K
    T = np.eye(4)
    T[:3, :3] = np.eye(3) + a * K + b * K2
    T[:3, 3] = (np.eye(3) + b * K + c * K2) @ rho
    return T


def sensor_motion(linear, angular, dt) -> np.ndarray:
    """Pose change ``T_prev⁻¹ T_cur`` (4, 4) of a sensor moving with the constant twist
    (linear m/s, angular rad/s, sensor axes) for ``dt`` s (ds_jax.spatial.sensor_motion)."""
    return se3_exp(np.concatenate([np.asarray(linear, float).reshape(3),
                                   np.asarray(angular, float).reshape(3)]) * float(dt))


# -------------------------------------------------------------------------- tracker


def greedy_assign(cost, valid):
    """Greedy best-first assignment (ties: lowest row, then column), as the JAX path."""
    c = np.where(valid, cost, np.inf)
    nt, nk = c.shape
    r2c = np.full(nt, -1, np.int32)
    c2r = np.full(nk, -1, np.int32)
    for _ in range(min(nt, nk)):
        if not np.isfinite(c).any():
            break
        flat = int(np.argmin(c))
        r, k = divmod(flat, nk)
        r2c[r], c2r[k] = k, r
        c[r, :] = np.inf
        c[:, k] = np.inf
    return r2c, c2r


def _ca(dt, q):
    f1 = np.array([[1, dt, dt * dt / 2], [0, 1, dt], [0, 0, 1]])
    q1 = np.array([[dt ** 5 / 20, dt ** 4 / 8, dt ** 3 / 6], [dt ** 4 / 8, dt ** 3 / 3, dt ** 2 / 2],
                   [dt ** 3 / 6, dt ** 2 / 2, dt]])
    return np.kron(f1, np.eye(3)), q * np.kron(q1, np.eye(3))


class Tracker:
    """The ds_jax Kalman tracker (see :mod:`ds_jax.spatial._tracker`) in numpy.

    ``step(position, cls, mask, time, motion)`` with position ``(K, 3)`` sensor frame m,
    ``time`` s, ``motion`` the (4, 4) pose change since the previous frame (sensor axes);
    returns a :class:`TrackOutput`.
    """

    def __init__(self, capacity: int = 32, params: TrackerParams = DEFAULT_TRACKER,
                 dtype=np.float64):
        if not (isinstance(capacity, (int, np.integer)) and capacity >= 1):
            raise ValueError(f"capacity: expected an integer >= 1, got {capacity!r}")
        self.p, self.dtype, t = params, np.dtype(dtype), int(capacity)
        self.x = np.zeros((t, 9), self.dtype)
        self.P = np.tile(np.eye(9, dtype=self.dtype), (t, 1, 1))
        self.cls = np.zeros(t, np.int32)
        self.track_id = np.full(t, -1, np.int32)
        self.active = np.zeros(t, bool)
        self.hits = np.zeros(t, np.int32)
        self.misses = np.zeros(t, np.int32)
        self.birth_time = np.zeros(t, self.dtype)
        self.time = 0.0
        self.next_id = 0

    def step(self, position, cls, mask, time, motion) -> TrackOutput:
        p, dt_ = self.p, self.dtype
        z = np.asarray(position, dt_).reshape(-1, 3)
        cls = np.asarray(cls).astype(np.int32).reshape(-1)
        mask = np.asarray(mask, bool).reshape(-1)
        motion = np.asarray(motion, float)
        nt, nk = self.x.shape[0], z.shape[0]
        active = self.active
        eye9 = np.eye(9)
        dt = float(time) - self.time
        dt = dt if dt > 0 else 0.0
        R, t = motion[:3, :3], motion[:3, 3]
        B = np.kron(np.eye(3), R.T)
        x = self.x @ B.T
        x[:, :3] -= R.T @ t
        P = np.einsum("ij,tjk,lk->til", B, self.P, B)
        F, Q = _ca(dt, float(p.jerk_psd))
        x = x @ F.T
        P = np.einsum("ij,tjk,lk->til", F, P, F) + Q[None]
        x = np.where(active[:, None], x, 0.0)
        P = np.where(active[:, None, None], P, eye9)
        r_var = float(p.meas_std) ** 2
        S = P[:, :3, :3] + r_var * np.eye(3)[None]
        S = 0.5 * (S + np.swapaxes(S, 1, 2))
        Sinv = np.linalg.inv(S)
        logdet = np.linalg.slogdet(S)[1]
        y = z[None, :, :] - x[:, None, :3]
        d2 = np.einsum("tki,tij,tkj->tk", y, Sinv, y)
        valid = (active[:, None] & mask[None, :] & (self.cls[:, None] == cls[None, :])
                 & (d2 <= p.gate))
        r2c, c2r = greedy_assign(d2 + logdet[:, None], valid)
        matched = r2c >= 0
        zt = z[np.clip(r2c, 0, max(nk - 1, 0))] if nk else np.zeros((nt, 3))
        yt = zt - x[:, :3]
        gain = np.einsum("tij,tjk->tik", P[:, :, :3], Sinv)
        x_up = x + np.einsum("tij,tj->ti", gain, yt)
        ikh = eye9[None] - np.concatenate([gain, np.zeros((nt, 9, 6))], axis=2)
        P_up = (np.einsum("tij,tjk,tlk->til", ikh, P, ikh)
                + r_var * np.einsum("tij,tkj->tik", gain, gain))
        x = np.where(matched[:, None], x_up, x)
        P = np.where(matched[:, None, None], P_up, P)
        P = 0.5 * (P + np.swapaxes(P, 1, 2))
        hits = np.where(matched, self.hits + 1, self.hits)
        misses = np.where(matched, 0, np.where(active, self.misses + 1, self.misses))
        dead = active & ((misses > p.max_misses) | ((hits < p.min_hits) & (misses > 0)))
        active = active & ~dead
        free = ~active
        unassigned = mask & (c2r < 0)
        det_rank = np.cumsum(unassigned) - 1
        slot_rank = np.cumsum(free) - 1
        E = free[:, None] & unassigned[None, :] & (slot_rank[:, None] == det_rank[None, :])
        born = E.any(axis=1)
        bdet = np.argmax(E, axis=1) if nk else np.zeros(nt, int)
        n_born = int(born.sum())
        zb = z[bdet] if nk else np.zeros((nt, 3))
        x_new = np.concatenate([zb, np.zeros((nt, 6))], axis=1)
        P_new = np.diag(np.repeat([r_var, float(p.init_vel_std) ** 2,
                                   float(p.init_acc_std) ** 2], 3))
        x = np.where(born[:, None], x_new, x)
        P = np.where(born[:, None, None], P_new[None], P)
        x = np.where((active | born)[:, None], x, 0.0)
        P = np.where((active | born)[:, None, None], P, eye9)
        new_ids = self.next_id + np.where(born, det_rank[bdet] if nk else 0, 0)
        track_id = np.where(born, new_ids, np.where(active, self.track_id, -1)).astype(np.int32)
        tcls = np.where(born, cls[bdet] if nk else 0, self.cls).astype(np.int32)
        hits = np.where(born, 1, np.where(active, hits, 0)).astype(np.int32)
        misses = np.where(born | ~active, 0, misses).astype(np.int32)
        birth_time = np.where(born, float(time), np.where(active, self.birth_time, 0.0))
        active = active | born
        n_unassigned = int(unassigned.sum())
        self.x, self.P = x.astype(dt_), P.astype(dt_)
        self.cls, self.track_id, self.active = tcls, track_id, active
        self.hits, self.misses, self.birth_time = hits, misses, birth_time.astype(dt_)
        self.time, self.next_id = float(time), self.next_id + n_born
        slot_of_born = np.where(E.any(axis=0), np.argmax(E, axis=0), -1)
        det_track = np.where(c2r >= 0, c2r, slot_of_born).astype(np.int32)
        det_id = np.where(det_track >= 0, track_id[np.clip(det_track, 0, nt - 1)], -1)
        v, a = self.x[:, 3:6], self.x[:, 6:9]
        speed = np.sqrt(np.sum(v * v, axis=1))
        moving = speed > 1e-12
        a_tan = np.where(moving, np.sum(a * v, axis=1) / np.where(moving, speed, 1.0), 0.0)
        return TrackOutput(
            track_id=track_id, active=active, confirmed=active & (hits >= p.min_hits),
            updated=(matched & active) | born, cls=tcls, position=self.x[:, :3].copy(),
            velocity=v.copy(), speed=speed, direction=np.arctan2(v[:, 1], v[:, 0]),
            acceleration=a.copy(), acceleration_tangential=a_tan,
            life_time=np.where(active, float(time) - self.birth_time, 0.0), hits=hits,
            misses=misses, det_track=det_track, det_id=det_id.astype(np.int32),
            n_dropped=np.int32(n_unassigned - n_born))


# ------------------------------------------------------------------------ prediction


def predict(position, speed, acceleration, direction, mask, linear, angular,
            horizons=DEFAULT_HORIZONS, params: PredictionParams = DEFAULT_PREDICTION
            ) -> Prediction:
    """ch.6 eq.9-10 (corrected) and the §IV rules for K objects (planar distances, the
    sensor on its constant twist), as :func:`ds_jax.spatial.prediction_core`."""
    position = np.asarray(position, float)
    speed, acc, dirn = (np.asarray(v, float) for v in (speed, acceleration, direction))
    mask = np.asarray(mask, bool)
    hz = np.asarray(horizons, float)
    decel = speed[:, None] * acc[:, None] < 0
    a_safe = np.where(decel, acc[:, None], 1.0)
    tau = np.where(decel, np.minimum(hz[None], -speed[:, None] / a_safe), hz[None])
    d = speed[:, None] * tau + 0.5 * acc[:, None] * tau * tau
    u = np.stack([np.cos(dirn), np.sin(dirn), np.zeros_like(dirn)], axis=1)
    fut = position[:, None, :] + d[:, :, None] * u[:, None, :]
    xi = np.concatenate([np.asarray(linear, float), np.asarray(angular, float)])
    sen = np.stack([se3_exp(xi * h)[:3, 3] for h in hz]) if hz.size else np.zeros((0, 3))
    rel_fut = fut[:, :, :2] - sen[None, :, :2]
    dist_now = np.sqrt(np.sum(position[:, :2] ** 2, axis=-1))
    dist_fut = np.sqrt(np.sum(rel_fut * rel_fut, axis=-1))
    col_now = mask & (dist_now < params.collision_distance)
    col = mask[:, None] & (dist_fut < params.collision_distance)
    any_col = col_now | col.any(axis=1)
    first_h = np.argmax(col, axis=1) + 1 if hz.size else np.zeros(len(mask), int)
    index = np.where(col_now, 0, np.where(any_col, first_h, -1)).astype(np.int32)
    r = dist_now
    r_hat = position[:, :2] / np.where(r > 0, r, 1.0)[:, None]
    v_xy = speed[:, None] * np.stack([np.cos(dirn), np.sin(dirn)], axis=1)
    radial = np.where(r > 0, np.sum(r_hat * v_xy, axis=1), 0.0)
    moving = mask & (np.abs(speed) > params.min_speed)
    towards = moving & (radial < -params.towards_speed)
    exempt = moving & ~towards & (dist_now > params.safe_distance)
    alert = any_col & ~exempt
    return Prediction(future=fut, sensor_future=sen, distance_now=dist_now,
                      distance_future=dist_fut, collision_now=col_now, collision=col,
                      collision_index=index, moving=moving, radial_speed=radial,
                      towards=towards, exempt=exempt, alert=alert,
                      record=np.bool_(any_col.any()), stop=np.bool_(alert.any()))


# -------------------------------------------------------------------------- pipeline


class SpatialPipeline:
    """Detector + tokens + tracking + prediction per frame, numpy + onnxruntime only.

    Args:
      intrinsics: fx, fy, cx, cy [px] of the depth camera (registered to the RGB image).
      detector: a :class:`YoloDetector`, an ``.onnx`` path, or None (then call
        :meth:`frame` with ``detections=``).
      capacity: detections kept per frame (best first). track_capacity: tracker slots.
      window, samples, histograms, hist_samples: the lexical options (:func:`tokens`).
      horizons: prediction horizons [s]. tracker, prediction: parameters.

    ``frame(rgb, depth, time, linear=0, angular=0, detections=None)``: ``rgb`` uint8
    (H, W, 3), ``depth`` float (H, W) m, ``time`` s, the sensor's velocity over the last
    interval (sensor axes, m/s and rad/s) -> ``(Detections, Tokens, TrackOutput,
    Prediction)``. Tracking uses the tokens of dynamic classes with valid depth (ch.6
    Table I); the prediction covers confirmed tracks.
    """

    def __init__(self, intrinsics, detector=None, *, capacity: int = 32,
                 track_capacity: int = 32, window: float = DEFAULT_WINDOW,
                 samples: int | None = None, histograms: bool = True,
                 hist_samples: int | None = None, horizons=DEFAULT_HORIZONS,
                 tracker: TrackerParams = DEFAULT_TRACKER,
                 prediction: PredictionParams = DEFAULT_PREDICTION):
        k = np.asarray(intrinsics, float).reshape(-1)
        if k.shape != (4,) or not np.all(np.isfinite(k)) or k[0] <= 0 or k[1] <= 0:
            raise ValueError(f"intrinsics: expected (fx, fy, cx, cy) with fx, fy > 0, got "
                             f"{intrinsics!r}")
        self.intrinsics = k
        if detector is not None and not isinstance(detector, YoloDetector):
            detector = YoloDetector(detector)
        self.detector = detector
        self.capacity = int(capacity)
        self.lexical = {"window": float(window), "samples": samples,
                        "histograms": bool(histograms), "hist_samples": hist_samples}
        self.horizons = tuple(float(h) for h in horizons)
        self.prediction = prediction
        self.tracker = Tracker(track_capacity, tracker)
        self._last_time = None

    def frame(self, rgb, depth, time, linear=(0.0, 0.0, 0.0), angular=(0.0, 0.0, 0.0),
              detections: Detections | None = None):
        rgb = np.asarray(rgb)
        depth = np.asarray(depth)
        if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
            raise TypeError(f"rgb: expected uint8 (H, W, 3), got {rgb.dtype} {rgb.shape}")
        if depth.shape != rgb.shape[:2]:
            raise ValueError(f"depth: size {depth.shape} does not match rgb {rgb.shape[:2]}")
        t = float(time)
        if self._last_time is not None and not t > self._last_time:
            raise ValueError(f"time: must exceed the last frame's ({self._last_time} s), "
                             f"got {t}")
        if detections is None:
            if self.detector is None:
                raise ValueError("detections: no detector configured; pass detections=")
            detections = self.detector.detect(rgb)
        kk = min(len(detections.scores), self.capacity)
        cap = self.capacity
        boxes = np.zeros((cap, 4))
        boxes[:kk] = detections.boxes[:kk]
        scores = np.zeros(cap)
        scores[:kk] = detections.scores[:kk]
        classes = np.zeros(cap, np.int32)
        classes[:kk] = detections.classes[:kk]
        mask = np.arange(cap) < kk
        tok = tokens(depth, rgb, boxes, scores, classes, mask, self.intrinsics, **self.lexical)
        dt = 0.0 if self._last_time is None else t - self._last_time
        motion = sensor_motion(linear, angular, dt)
        use = tok.mask & tok.valid3d & is_dynamic(tok.class_id)
        trk = self.tracker.step(tok.position_sensor, tok.class_id, use, t, motion)
        pred = predict(trk.position, trk.speed, trk.acceleration_tangential, trk.direction,
                       trk.confirmed, linear, angular, self.horizons, self.prediction)
        self._last_time = t
        return detections, tok, trk, pred
