"""Benchmark of the DeepSpatial per-frame pipeline (thesis ch.5-6): tokens, tracking, prediction.

Measured in one run (float32, 20 objects per frame, 640×480 RGB-D frames):

* **pipeline** (no detector): lexical tokens of 20 boxes (ch.6 eq.1-5, histograms), the
  Kalman tracker step with egomotion (capacity 32), prediction at 1/3/5 s with collision
  alerts (ch.6 eq.9-10, §IV), each alone and the three as ONE jitted per-frame function:
  (i) one frame per call (latency; the frame comes from host memory, the tracker state stays
  on the device), (ii) ``lax.scan`` over a stream of frames in one call (throughput), (iii)
  ``vmap`` over independent streams (``--gpu``: 64-1024 streams); the fused function also in
  the fast lexical modes (:data:`LEXICAL_MODES`: 16×16 window samples with 32×32 sampled
  histograms, or without histograms), with their distance to the exact tokens; the same
  without the image part (positions given: the "syntax" throughput, tracking + prediction);
* **peers**: the same constant-acceleration Kalman tracker written the way a typical Python
  tracker is (a loop over tracks; scipy Hungarian association), in plain numpy and with
  filterpy's ``KalmanFilter`` (if installed), on the same detections, with agreement to ours;
* **yolo**: YOLOv3-tiny end-to-end on the real Kinect frame (pre-processing + onnxruntime +
  decoding + NMS + lexical + tracking + prediction) in Hz against the thesis's 10 Hz
  (ch.6: YOLOv3-tiny on a Jetson Nano; 1.4 Hz with YOLOv3), for the previous detector
  defaults (numpy resize, spinning on) and the current ones (``cv2.remap`` resize, spinning
  off, ORT_ENABLE_ALL, sequential, inter-op 1) with the exact and fast lexical modes.

The synthetic stream (:func:`make_stream`): 20 objects (12 people, 3 dogs, 3 bicycles, 2
chairs) pacing sinusoidally 3-8 m ahead (one per bearing stratum across the view), seen
by a sensor moving forward at 0.15 m/s and turning at 0.02 rad/s, 30 Hz; a depth image with
a floor, a wall at 9 m and the objects painted at their depth (nearest wins), 1 % depth
noise, 8 % zero holes and 0.5 % NaN; a random-texture grey image; the boxes are the
objects' projections (Kinect intrinsics), all 20 in view. Twenty objects in one 640 px view
occlude each other: the sanity line reports the share whose box centre is hidden by a
nearer object. The syntax-only rows take the true positions plus 2 cm noise.

Usage::

    python benchmarks/spatial_bench.py            # CPU, writes docs/benchmarks.md section spatial_bench:cpu
    python benchmarks/spatial_bench.py --quick    # smoke run, nothing written unless --out
    python benchmarks/spatial_bench.py --gpu      # GPU rows (section spatial_bench:gpu)
    python benchmarks/spatial_bench.py --parts mot --peer-python /tmp/te/bin/python \
        --trackeval /tmp/trackeval                # MOT evaluation speed (spatial_bench:mot)

**mot**: ds_jax's MOT evaluation (CLEAR-MOT, IDF1, identity events, HOTA) of a 1,000-frame,
50-object sequence (:func:`make_mot_sequence`) against py-motmetrics 1.4.0 and TrackEval,
which run through ``benchmarks/mot_oracles.py`` in a NumPy < 1.24 environment.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from _common import (
    fmt_seconds,
    machine_summary,
    markdown_table,
    package_version,
    plain_table,
    utc_now,
    write_markdown_section,
)

H, W = 480, 640
KINECT = (525.0, 525.0, 319.5, 239.5)  # fx, fy, cx, cy [px] (PrimeSense/Kinect default)
FPS = 30.0  # Kinect frame rate of the synthetic stream
N_OBJ = 20  # objects (boxes) per frame, the figure
TRACK_CAP = 32  # tracker slots (> 20 so births never run out)
DET_CAP = 32  # detections padded to this capacity in the YOLO path
TARGET_FPS = 1000.0  # issue: tokens + tracking + prediction without the detector, this CPU
TARGET_HZ = 10.0  # thesis ch.6: YOLOv3-tiny on the Jetson Nano
SENSOR_LINEAR = (0.15, 0.0, 0.0)  # m/s, sensor axes (x forward)
SENSOR_ANGULAR = (0.0, 0.0, 0.02)  # rad/s (yaw); slow enough that all 20 stay in view
CAM_HEIGHT = 0.8  # m above the floor
# class (COCO index), box size (width, height) m, centre height above the floor m
_KINDS = {0: (0.5, 1.7, 0.85), 16: (0.6, 0.5, 0.25), 1: (1.6, 1.0, 0.5), 56: (0.5, 0.9, 0.45)}
CLASS_IDS = (0,) * 12 + (16,) * 3 + (1,) * 3 + (56,) * 2
DEPTH_NOISE = 0.01  # relative
HOLE_ZERO, HOLE_NAN = 0.08, 0.005  # fractions of depth pixels
POS_NOISE = 0.02  # m, syntax-only positions
DEPTH_RANGE = (3.0, 8.0)  # m, object centres ahead of the sensor (Kinect range)
BEARING = 0.5  # |y/x| of the centres, stratified: the 640 px view is ±0.61
AMPLITUDE = (0.1, 0.3)  # m, sinusoidal pacing per axis, periods 3-8 s
PAINT = 0.6  # an object fills the central 60 % of its box's width in the depth image
# lexical-analysis modes of the fused per-frame rows (ds_jax.spatial.lexical_tokens options):
# exact = every pixel (the thesis's definition); the fast modes read a 16×16 grid of each
# central window (exact for windows of <= 16 rows and columns) and either a 32×32 grid of
# each box for the histogram or no histogram (grey image not passed)
LEXICAL_MODES = {
    "exact": {},
    "fast, sampled histograms": {"samples": 16, "hist_samples": 32},
    "fast, no histograms": {"samples": 16, "histograms": False},
}


class Stream(NamedTuple):
    """One synthetic RGB-D stream (leading F axis; one frame without it)."""

    depth: object  # (F, H, W) float32 m, 0 / NaN = hole
    grey: object  # (F, H, W) uint8
    boxes: object  # (F, K, 4) x0, y0, x1, y1 px (clipped to the image)
    scores: object  # (F, K)
    classes: object  # (F, K) int32 COCO index
    box_mask: object  # (F, K) bool, the object is in view
    position: object  # (F, K, 3) m, sensor frame, true + POS_NOISE (syntax-only input)
    time: object  # (F,) s
    linear: object  # (F, 3) m/s sensor velocity (sensor axes)
    angular: object  # (F, 3) rad/s
    dt: object  # (F,) s since the previous frame


# ------------------------------------------------------------------------ synthetic data


def make_stream(key, n_frames: int, images: bool = True) -> Stream:
    """A synthetic stream of ``n_frames`` frames (pure JAX; jit/vmap over keys).

    ``images=False`` skips the rendering (depth and grey are ``(F, 1, 1)`` zeros): the
    syntax-only rows read only the boxes' mask, classes and positions.
    """
    import jax
    import jax.numpy as jnp

    from ds_jax.spatial import se3_exp

    f32 = jnp.float32
    k = N_OBJ
    keys = jax.random.split(key, 8)
    cls = jnp.asarray(CLASS_IDS, jnp.int32)
    size = jnp.asarray([_KINDS[c][:2] for c in CLASS_IDS], f32)  # (K, 2)
    z_rel = jnp.asarray([_KINDS[c][2] - CAM_HEIGHT for c in CLASS_IDS], f32)  # (K,)
    cx = jax.random.uniform(keys[0], (k,), f32, *DEPTH_RANGE)
    kb1, kb2 = jax.random.split(keys[1])
    slot = (jax.random.permutation(kb1, k) + jax.random.uniform(kb2, (k,), f32)) / k
    cy = (2.0 * slot - 1.0) * BEARING * cx  # one object per bearing stratum
    amp = jax.random.uniform(keys[2], (k, 2), f32, *AMPLITUDE)
    omega = 2 * math.pi / jax.random.uniform(keys[3], (k, 1), f32, 3.0, 8.0)
    phase = jax.random.uniform(keys[4], (k, 2), f32, 0.0, 2 * math.pi)
    t = jnp.arange(n_frames, dtype=f32) / FPS
    centre = jnp.stack([cx, cy], axis=1)
    xy = centre[None] + amp[None] * jnp.sin(omega[None] * t[:, None, None] + phase[None])
    pw = jnp.concatenate([xy, jnp.broadcast_to(z_rel[None, :, None], (n_frames, k, 1))], 2)
    lin = jnp.asarray(SENSOR_LINEAR, f32)
    ang = jnp.asarray(SENSOR_ANGULAR, f32)
    pose = jax.vmap(lambda s: se3_exp(jnp.concatenate([lin, ang]) * s))(t)  # (F, 4, 4)
    rot, tr = pose[:, :3, :3], pose[:, :3, 3]
    ps = jnp.einsum("fji,fkj->fki", rot, pw - tr[:, None, :])  # Rᵀ(p_w - t), sensor frame
    boxes, vis, zc = jax.vmap(lambda p: _project(p, size))(ps)
    if images:
        fkeys = jax.random.split(keys[5], n_frames)
        depth, grey = jax.lax.map(lambda a: _render(*a), (fkeys, boxes, vis, zc))
    else:
        depth = jnp.zeros((n_frames, 1, 1), f32)
        grey = jnp.zeros((n_frames, 1, 1), jnp.uint8)
    scores = jax.random.uniform(keys[7], (n_frames, k), f32, 0.3, 0.99)
    noisy = ps + POS_NOISE * jax.random.normal(keys[6], ps.shape, f32)
    return Stream(depth=depth, grey=grey, boxes=boxes, scores=scores,
                  classes=jnp.broadcast_to(cls[None], (n_frames, k)), box_mask=vis,
                  position=noisy, time=t, linear=jnp.broadcast_to(lin[None], (n_frames, 3)),
                  angular=jnp.broadcast_to(ang[None], (n_frames, 3)),
                  dt=jnp.full((n_frames,), 1.0 / FPS, f32))


def _project(ps, size):
    """Boxes (K, 4) clipped to the image, in-view mask (K,) and camera depth (K,) of objects
    at ``ps`` (K, 3) sensor frame with sizes ``size`` (K, 2) m (pinhole, Kinect intrinsics)."""
    import jax.numpy as jnp

    fx, fy, cx, cy = KINECT
    xc, yc, zc = -ps[:, 1], -ps[:, 2], ps[:, 0]  # sensor -> camera axes
    zs = jnp.maximum(zc, 0.1)
    u, v = fx * xc / zs + cx, fy * yc / zs + cy
    hw, hh = 0.5 * fx * size[:, 0] / zs, 0.5 * fy * size[:, 1] / zs
    x0, x1 = jnp.clip(u - hw, 0, W), jnp.clip(u + hw, 0, W)
    y0, y1 = jnp.clip(v - hh, 0, H), jnp.clip(v + hh, 0, H)
    vis = (zc > 0.5) & (x1 - x0 >= 2) & (y1 - y0 >= 2)
    return jnp.stack([x0, y0, x1, y1], axis=1), vis, zc


def _render(key, boxes, vis, zc):
    """Depth (H, W) float32 and grey (H, W) uint8 of one frame: floor, a wall at 9 m, the
    objects as rectangles (their box's full height, central :data:`PAINT` of its width) at
    their depth, nearest wins; noise and holes; random grey texture."""
    import jax
    import jax.numpy as jnp

    f32 = jnp.float32
    fy, cy = KINECT[1], KINECT[3]
    rows = jnp.arange(H, dtype=f32) + 0.5
    cols = jnp.arange(W, dtype=f32) + 0.5
    below = rows > cy + 1.0
    floor = jnp.where(below, fy * CAM_HEIGHT / jnp.where(below, rows - cy, 1.0), jnp.inf)
    bg = jnp.broadcast_to(jnp.minimum(floor, 9.0)[:, None], (H, W))

    uc = 0.5 * (boxes[:, 0] + boxes[:, 2])
    half = 0.5 * PAINT * (boxes[:, 2] - boxes[:, 0])

    def paint(i, z):
        inside = (((rows >= boxes[i, 1]) & (rows < boxes[i, 3]))[:, None]
                  & (jnp.abs(cols - uc[i]) < half[i])[None, :] & vis[i])
        return jnp.where(inside, jnp.minimum(z, zc[i]), z)

    z = jax.lax.fori_loop(0, boxes.shape[0], paint, bg)
    kn, kh, kg = jax.random.split(key, 3)
    z = z * (1.0 + DEPTH_NOISE * jax.random.normal(kn, (H, W), f32))
    u01 = jax.random.uniform(kh, (H, W), f32)
    z = jnp.where(u01 < HOLE_ZERO, 0.0, jnp.where(u01 > 1.0 - HOLE_NAN, jnp.nan, z))
    grey = jax.random.randint(kg, (H, W), 0, 256).astype(jnp.uint8)
    return z.astype(f32), grey


# ---------------------------------------------------------------------------- pipeline


class Pipeline(NamedTuple):
    """Pure per-frame functions (one stream, one frame) built from the public cores."""

    tokens: object  # (frame) -> Tokens
    track: object  # (state, position, cls, mask, time, linear, angular, dt) -> (state, out)
    predict: object  # (TrackOutput, linear, angular) -> Prediction
    image_frame: object  # (state, frame) -> (state, (Tokens, TrackOutput, Prediction))
    syntax_frame: object  # (state, frame) -> (state, (TrackOutput, Prediction))
    init: object  # () -> TrackState


def make_pipeline(lexical: dict | None = None) -> Pipeline:
    """``lexical``: options of :func:`ds_jax.spatial.lexical_tokens` (see
    :data:`LEXICAL_MODES`); default the exact mode."""
    import jax.numpy as jnp

    from ds_jax.spatial import (
        DEFAULT_HORIZONS,
        DEFAULT_PREDICTION,
        DEFAULT_TRACKER,
        is_dynamic,
        lexical_tokens,
        prediction_core,
        sensor_motion,
        tracker_init,
        tracker_step,
    )

    intr = jnp.asarray(KINECT, jnp.float32)
    horizons = jnp.asarray(DEFAULT_HORIZONS, jnp.float32)

    def tokens(fr):  # ch.6 eq.1-5 (lexical analysis), one frame
        return lexical_tokens(fr.depth, fr.grey, fr.boxes, fr.scores, fr.classes,
                              fr.box_mask, intr, **(lexical or {}))

    def track(state, position, cls, mask, t, linear, angular, dt):  # ch.6 §II-B.3
        motion = sensor_motion(linear, angular, dt)  # egomotion, T_prev⁻¹ T_cur
        return tracker_step(DEFAULT_TRACKER, state, position, cls, mask, t, motion)

    def predict(trk, linear, angular):  # ch.6 eq.9-10, §IV rules, confirmed tracks
        return prediction_core(DEFAULT_PREDICTION, trk.position, trk.speed,
                               trk.acceleration_tangential, trk.direction, trk.confirmed,
                               linear, angular, horizons)

    def image_frame(state, fr):
        tok = tokens(fr)
        mask = tok.mask & tok.valid3d & is_dynamic(tok.class_id)  # ch.6 Table I
        state, trk = track(state, tok.position_sensor, tok.class_id, mask, fr.time,
                           fr.linear, fr.angular, fr.dt)
        return state, (tok, trk, predict(trk, fr.linear, fr.angular))

    def syntax_frame(state, fr):
        mask = fr.box_mask & is_dynamic(fr.classes)
        state, trk = track(state, fr.position, fr.classes, mask, fr.time, fr.linear,
                           fr.angular, fr.dt)
        return state, (trk, predict(trk, fr.linear, fr.angular))

    return Pipeline(tokens, track, predict, image_frame, syntax_frame,
                    lambda: tracker_init(TRACK_CAP, jnp.float32))


# ------------------------------------------------------------------------------ timing


def _block(x):
    import jax

    return jax.block_until_ready(x)


def _time_calls(fn, repeats: int):
    """(first call s, list of the following ``repeats`` call times s)."""
    t0 = time.perf_counter()
    fn()
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return first, times


def _frame(s, i):
    return type(s)(*(a[i] for a in s))


def _row(part, stage, mode, frames_per_call, first, times, *, latencies=None, streams=1,
         target=None, note="", compiled=True):
    """A result row. ``times`` are durations of calls that each process ``frames_per_call``
    frames; with ``latencies`` (per-frame loops) each entry of ``times`` is one loop over the
    stream of ``frames_per_call`` one-frame calls, and ``time_s`` is the time per call.
    ``compiled=False``: the first call was compiled earlier (no compile time to report)."""
    best, med = min(times), statistics.median(times)
    per = frames_per_call if latencies else 1
    r = {"part": part, "stage": stage, "mode": mode, "streams": streams,
         "frames_per_call": 1 if latencies else frames_per_call, "time_s": med / per,
         "best_s": best / per,
         "compile_s": max(first - best / per, 0.0) if compiled else None,
         "fps": frames_per_call / med, "fps_best": frames_per_call / best, "note": note}
    if latencies:
        lat = sorted(latencies)
        r["latency_p50_s"] = statistics.median(lat)
        r["latency_p95_s"] = lat[min(len(lat) - 1, int(0.95 * len(lat)))]
    if target is not None:
        r["target"] = target
    return r


def _per_frame_loop(call, n_frames: int, repeats: int):
    """Time ``call(i)`` frame by frame over the stream; returns (first, loop times, latencies)."""
    t0 = time.perf_counter()
    call(0, True)
    first = time.perf_counter() - t0
    loops, lats = [], []
    for _ in range(repeats):
        total = 0.0
        for i in range(n_frames):
            t0 = time.perf_counter()
            call(i, i == 0)
            d = time.perf_counter() - t0
            total += d
            lats.append(d)
        loops.append(total)
    return first, loops, lats


# -------------------------------------------------------------------------- checks


def id_continuity(det_id, mask, warmup: int = 3) -> float:
    """Share of (frame, object) with the same track id as in the previous frame (both in view
    and tracked), after ``warmup`` frames. ``det_id``/``mask``: (F, K) (object k = column k)."""
    d, m = np.asarray(det_id), np.asarray(mask, bool)
    both = m[warmup:] & m[warmup - 1:-1]
    if not both.any():
        return float("nan")
    same = (d[warmup:] == d[warmup - 1:-1]) & (d[warmup:] >= 0)
    return float(same[both].mean())


def occluded(boxes, position, mask, margin: float = 0.2):
    """(F, K) bool: the box centre of object k lies in the painted part of a nearer object
    (by more than ``margin`` m) — the lexical window then sees the occluder's depth."""
    b, z, m = np.asarray(boxes), np.asarray(position)[..., 0], np.asarray(mask, bool)
    uc, vc = (b[..., 0] + b[..., 2]) / 2, (b[..., 1] + b[..., 3]) / 2
    half = PAINT * (b[..., 2] - b[..., 0]) / 2
    cover = ((np.abs(uc[:, :, None] - uc[:, None, :]) < half[:, None, :])
             & (b[:, None, :, 1] <= vc[:, :, None]) & (vc[:, :, None] < b[:, None, :, 3])
             & m[:, None, :] & (z[:, None, :] < z[:, :, None] - margin))
    return cover.any(axis=2) & m


def _checks(out_trk, out_pred, mask) -> dict:
    return {"id_continuity": id_continuity(out_trk.det_id, mask),
            "confirmed_last": int(np.asarray(out_trk.confirmed)[-1].sum()),
            "frames_stop": int(np.asarray(out_pred.stop).sum()),
            "frames_record": int(np.asarray(out_pred.record).sum()),
            "in_view_last": int(np.asarray(mask)[-1].sum()),
            "in_view": float(np.asarray(mask).mean())}


# ------------------------------------------------------------------------ pipeline part


def bench_pipeline(args) -> tuple[list[dict], dict, dict]:
    import jax

    from ds_jax.spatial import is_dynamic

    pl = make_pipeline()
    f = args.frames
    gen = jax.jit(make_stream, static_argnums=(1, 2))
    stream = _block(gen(jax.random.key(0), f))
    host = Stream(*(np.asarray(a) for a in stream))
    state0 = pl.init()
    rows, checks = [], {}
    dev = "gpu" if args.gpu else "cpu"
    tgt = None if args.gpu else TARGET_FPS

    # ---- (a) lexical tokens alone, one frame per call (host frame in)
    lex1 = jax.jit(pl.tokens)
    first, loops, lats = _per_frame_loop(lambda i, _: _block(lex1(_frame(host, i))), f,
                                         args.loops)
    rows.append(_row("image", "(a) lexical tokens, 20 boxes", "1 frame/call", f, first, loops,
                     latencies=lats))
    rows += _lexical_breakdown(host, f, args)

    # ---- (b) tracker step alone (positions = the stream's lexical positions), state on device
    img_scan = jax.jit(lambda s, x: jax.lax.scan(pl.image_frame, s, x))
    _, (tok_all, trk_all, _) = img_scan(state0, stream)
    tok_np = jax.tree.map(np.asarray, tok_all)
    tmask = np.asarray(tok_all.mask & tok_all.valid3d & is_dynamic(tok_all.class_id))
    trk1 = jax.jit(pl.track)
    st = [state0]

    def call_trk(i, reset):
        if reset:
            st[0] = state0
        st[0], out = trk1(st[0], tok_np.position_sensor[i], tok_np.class_id[i], tmask[i],
                          host.time[i], host.linear[i], host.angular[i], host.dt[i])
        _block(out)

    first, loops, lats = _per_frame_loop(call_trk, f, args.loops)
    rows.append(_row("image", "(b) tracker step + egomotion, T = 32", "1 frame/call", f, first,
                     loops, latencies=lats))

    # ---- (c) prediction alone on the tracker's outputs
    trk_np = jax.tree.map(np.asarray, trk_all)
    pred1 = jax.jit(pl.predict)
    first, loops, lats = _per_frame_loop(
        lambda i, _: _block(pred1(_frame(trk_np, i), host.linear[i], host.angular[i])), f,
        args.loops)
    rows.append(_row("image", "(c) prediction 1/3/5 s + alerts", "1 frame/call", f, first,
                     loops, latencies=lats))

    # ---- (a+b+c) fused, one frame per call
    img1 = jax.jit(pl.image_frame)

    def call_img(i, reset):
        if reset:
            st[0] = state0
        st[0], out = img1(st[0], _frame(host, i))
        _block(out)

    first, loops, lats = _per_frame_loop(call_img, f, args.loops)
    rows.append(_row("image", "tokens + tracking + prediction (one jit)", "1 frame/call", f,
                     first, loops, latencies=lats, target=tgt))

    # ---- fused, lax.scan over the stream (img_scan compiled above; first call re-timed)
    first, times = _time_calls(lambda: _block(img_scan(state0, stream)), args.repeats)
    rows.append(_row("image", "tokens + tracking + prediction (one jit)",
                     f"lax.scan, {f} frames/call", f, first, times, target=tgt,
                     compiled=False))
    _, (tok_s, trk_s, pred_s) = img_scan(state0, stream)
    checks["image"] = _checks(trk_s, pred_s, np.asarray(stream.box_mask))
    checks["image"]["valid3d"] = float(np.asarray(tok_s.valid3d)[np.asarray(stream.box_mask)]
                                       .mean())
    occ = occluded(host.boxes, host.position, host.box_mask)
    err = np.linalg.norm(np.asarray(tok_s.position_sensor) - host.position, axis=2)
    clear = host.box_mask & ~occ
    checks["image"]["occluded"] = float(occ[host.box_mask].mean())
    checks["image"]["median_token_error_m"] = float(np.median(err[clear]))

    # ---- fused, fast lexical modes (sampled window; sampled or no histograms)
    for label, opts in LEXICAL_MODES.items():
        if not opts:
            continue
        plf = make_pipeline(opts)
        hist = opts.get("histograms", True)
        host_f = host if hist else host._replace(grey=np.zeros((f, 1, 1), np.uint8))
        dev_f = stream if hist else stream._replace(grey=jax.numpy.zeros((f, 1, 1),
                                                                          jax.numpy.uint8))
        imgf = jax.jit(plf.image_frame)

        def call_f(i, reset, imgf=imgf, host_f=host_f):
            if reset:
                st[0] = state0
            st[0], out = imgf(st[0], _frame(host_f, i))
            _block(out)

        first, loops, lats = _per_frame_loop(call_f, f, args.loops)
        stage = f"tokens + tracking + prediction (one jit), {label}"
        rows.append(_row("image", stage, "1 frame/call", f, first, loops, latencies=lats,
                         target=tgt))
        scan_f = jax.jit(lambda s, x, fn=plf.image_frame: jax.lax.scan(fn, s, x))
        first, times = _time_calls(lambda f=scan_f, x=dev_f: _block(f(state0, x)),
                                   args.repeats)
        rows.append(_row("image", stage, f"lax.scan, {f} frames/call", f, first, times,
                         target=tgt))
        _, (tok_f, trk_f, pred_f) = scan_f(state0, dev_f)
        c = _checks(trk_f, pred_f, np.asarray(stream.box_mask))
        c["valid3d"] = float(np.asarray(tok_f.valid3d)[host.box_mask].mean())
        c["occluded"] = checks["image"]["occluded"]
        e = np.linalg.norm(np.asarray(tok_f.position_sensor) - host.position, axis=2)
        c["median_token_error_m"] = float(np.median(e[clear]))
        d_exact = np.linalg.norm(np.asarray(tok_f.position_sensor)
                                 - np.asarray(tok_s.position_sensor), axis=2)
        c["median_diff_to_exact_m"] = float(np.median(d_exact[host.box_mask]))
        if hist:
            pk = np.asarray(tok_f.hist_peak)[host.box_mask]
            c["hist_peak_within_30_of_exact"] = float(
                np.mean(np.abs(pk - np.asarray(tok_s.hist_peak)[host.box_mask]) <= 30))
        checks[f"image ({label})"] = c

    # ---- fused, vmap over streams of lax.scan
    for n_s, f_b in args.image_batches:
        r = _batched(pl.image_frame, gen, state0, n_s, f_b, args, "image",
                     "tokens + tracking + prediction (one jit)", None)
        if r is None:
            break
        rows.append(r)

    # ---- syntax only: tracking + prediction with positions given (no image passed)
    no_img = {"depth": np.zeros((f, 1, 1), np.float32), "grey": np.zeros((f, 1, 1), np.uint8)}
    host_syn = host._replace(**no_img)
    dev_syn = stream._replace(**{k: jax.numpy.asarray(v) for k, v in no_img.items()})
    syn1 = jax.jit(pl.syntax_frame)

    def call_syn(i, reset):
        if reset:
            st[0] = state0
        st[0], out = syn1(st[0], _frame(host_syn, i))
        _block(out)

    first, loops, lats = _per_frame_loop(call_syn, f, args.loops)
    rows.append(_row("syntax", "tracking + prediction (positions given)", "1 frame/call", f,
                     first, loops, latencies=lats, target=tgt))
    syn_scan = jax.jit(lambda s, x: jax.lax.scan(pl.syntax_frame, s, x))
    first, times = _time_calls(lambda: _block(syn_scan(state0, dev_syn)), args.repeats)
    rows.append(_row("syntax", "tracking + prediction (positions given)",
                     f"lax.scan, {f} frames/call", f, first, times, target=tgt))
    _, (trk_y, pred_y) = syn_scan(state0, dev_syn)
    checks["syntax"] = _checks(trk_y, pred_y, np.asarray(stream.box_mask))
    for n_s, f_b in args.syntax_batches:
        r = _batched(pl.syntax_frame, gen, state0, n_s, f_b, args, "syntax",
                     "tracking + prediction (positions given)", None)
        if r is None:
            break
        rows.append(r)
    for r in rows:
        r["device"] = dev
    return rows, checks, {"host": host, "pipeline": pl}


def _batched(frame_fn, gen, state0, n_streams, n_frames, args, part, stage, target):
    """vmap over ``n_streams`` independent streams of a ``lax.scan`` of ``n_frames``."""
    import jax

    try:
        keys = jax.random.split(jax.random.key(1), n_streams)
        images = part == "image"  # the syntax rows read no image: none rendered
        make = jax.jit(lambda ks: jax.lax.map(lambda k: gen(k, n_frames, images), ks,
                                              batch_size=min(n_streams, 64)))
        streams = _block(make(keys))
        run = jax.jit(jax.vmap(lambda x: jax.lax.scan(frame_fn, state0, x)))
        first, times = _time_calls(lambda: _block(run(streams)), max(1, args.repeats // 2))
    except Exception as e:  # noqa: BLE001 - e.g. out of memory at large batches
        print(f"{part} batch {n_streams}×{n_frames}: {type(e).__name__}: {e}", file=sys.stderr)
        return None
    return _row(part, stage, f"vmap {n_streams} streams × lax.scan {n_frames}",
                n_streams * n_frames, first, times, streams=n_streams, target=target)


def _lexical_breakdown(host, f, args) -> list[dict]:
    """Where the lexical time goes: 3D centres (window sums) vs histograms (private helpers;
    skipped if they change)."""
    import jax
    import jax.numpy as jnp

    try:
        from ds_jax.spatial._lexical import DEFAULT_TILE, _box_histograms, _span
    except ImportError:
        return []
    intr = jnp.asarray(KINECT, jnp.float32)

    def spans(boxes, mask):
        x0, x1 = jnp.clip(boxes[:, 0], 0, W), jnp.clip(boxes[:, 2], 0, W)
        y0, y1 = jnp.clip(boxes[:, 1], 0, H), jnp.clip(boxes[:, 3], 0, H)
        ne = mask & (x1 > x0) & (y1 > y0)
        ra, rb, rok = _span(y0, y1, H, ne)
        ca, cb, cok = _span(x0, x1, W, ne)
        return ra, rb, ca, cb, rok & cok

    def hist_only(fr):
        ra, rb, ca, cb, ok = spans(fr.boxes, fr.box_mask)
        return _box_histograms(fr.grey, ra, rb, ca, cb, ok, DEFAULT_TILE)

    from ds_jax.spatial import lexical_tokens

    def centres_only(fr):  # the histogram outputs unused: XLA drops that work
        tok = lexical_tokens(fr.depth, fr.grey, fr.boxes, fr.scores, fr.classes,
                             fr.box_mask, intr)
        return tok.position_sensor, tok.n_valid

    rows = []
    try:
        h1 = jax.jit(hist_only)
        first, loops, lats = _per_frame_loop(lambda i, _: _block(h1(_frame(host, i))), f,
                                             args.loops)
        rows.append(_row("image", "  of which: box histograms (256 bins)", "1 frame/call", f,
                         first, loops, latencies=lats))
        c1 = jax.jit(centres_only)
        first, loops, lats = _per_frame_loop(lambda i, _: _block(c1(_frame(host, i))), f,
                                             args.loops)
        rows.append(_row("image", "  of which: 3D centres (window sums)", "1 frame/call", f,
                         first, loops, latencies=lats))
    except Exception as e:  # noqa: BLE001 - the private helpers changed
        print(f"lexical breakdown skipped: {type(e).__name__}: {e}", file=sys.stderr)
    return rows


# ------------------------------------------------------------------------------- peers


class _PeerTrack:
    __slots__ = ("P", "cls", "hits", "kf", "misses", "tid", "x")


class PeerTracker:
    """The same tracker as ``ds_jax.spatial.tracker_step`` written as a typical Python
    tracker: one Python object per track, a loop over tracks for egomotion, prediction,
    gating and update, ``scipy.optimize.linear_sum_assignment`` for the association.

    ``backend="numpy"``: the Kalman algebra in numpy; ``"filterpy"``: one
    ``filterpy.kalman.KalmanFilter`` per track (``predict``/``update``; filterpy's update is
    the Joseph form too). Same model and parameters: constant acceleration, white jerk,
    χ²(3) 99 % gate, cost ``d² + ln det S``, class consistency, birth into free slots in
    detection order, confirmation after 2 hits, death after > 3 misses or a miss before
    confirmation. Association differs: Hungarian (minimum total cost) instead of greedy.
    """

    def __init__(self, params, capacity: int, backend: str = "numpy"):
        self.p = params
        self.capacity = capacity
        self.backend = backend
        self.tracks: list[_PeerTrack] = []
        self.time = 0.0
        self.next_id = 0
        self.r = float(params.meas_std) ** 2
        self.H = np.hstack([np.eye(3), np.zeros((3, 6))])

    def _fq(self, dt):
        f1 = np.array([[1, dt, dt * dt / 2], [0, 1, dt], [0, 0, 1]])
        q1 = np.array([[dt**5 / 20, dt**4 / 8, dt**3 / 6], [dt**4 / 8, dt**3 / 3, dt**2 / 2],
                       [dt**3 / 6, dt**2 / 2, dt]])
        return np.kron(f1, np.eye(3)), float(self.p.jerk_psd) * np.kron(q1, np.eye(3))

    def _new(self, z, c):
        tr = _PeerTrack()
        x = np.concatenate([z, np.zeros(6)])
        P = np.diag(np.repeat([self.r, float(self.p.init_vel_std) ** 2,
                               float(self.p.init_acc_std) ** 2], 3))
        if self.backend == "filterpy":
            from filterpy.kalman import KalmanFilter

            kf = KalmanFilter(dim_x=9, dim_z=3)
            kf.x, kf.P, kf.H, kf.R = x.reshape(9, 1), P, self.H, self.r * np.eye(3)
            tr.kf = kf
        else:
            tr.x, tr.P = x, P
        tr.cls, tr.tid, tr.hits, tr.misses = int(c), self.next_id, 1, 0
        self.next_id += 1
        return tr

    def step(self, z, cls, mask, t, motion):
        """One frame; returns per detection (track id, filtered position) (-1 / NaN)."""
        from scipy.optimize import linear_sum_assignment

        dt = t - self.time if t > self.time else 0.0
        F, Q = self._fq(dt)
        R, tt = motion[:3, :3], motion[:3, 3]
        B = np.kron(np.eye(3), R.T)
        shift = R.T @ tt
        fp = self.backend == "filterpy"
        for tr in self.tracks:  # egomotion, then the constant-acceleration prediction
            if fp:
                kf = tr.kf
                kf.x = B @ kf.x
                kf.x[:3, 0] -= shift
                kf.P = B @ kf.P @ B.T
                kf.predict(F=F, Q=Q)
            else:
                tr.x = B @ tr.x
                tr.x[:3] -= shift
                tr.P = B @ tr.P @ B.T
                tr.x = F @ tr.x
                tr.P = F @ tr.P @ F.T + Q
        k = len(z)
        nt = len(self.tracks)
        big = 1e12
        cost = np.full((nt, k), big)
        for i, tr in enumerate(self.tracks):  # Mahalanobis gate and cost per track
            P = tr.kf.P if fp else tr.P
            x = tr.kf.x[:3, 0] if fp else tr.x[:3]
            S = P[:3, :3] + self.r * np.eye(3)
            Si = np.linalg.inv(S)
            y = z - x[None, :]
            d2 = np.einsum("ki,ij,kj->k", y, Si, y)
            ok = mask & (cls == tr.cls) & (d2 <= float(self.p.gate))
            cost[i] = np.where(ok, d2 + np.linalg.slogdet(S)[1], big)
        assigned = np.full(k, -1)
        matched = np.zeros(nt, bool)
        if nt and k:
            rr, cc = linear_sum_assignment(cost)
            for i, j in zip(rr, cc):
                if cost[i, j] < big:
                    assigned[j], matched[i] = i, True
        eye9 = np.eye(9)
        for i, tr in enumerate(self.tracks):  # Kalman update (Joseph form) / miss
            if matched[i]:
                zj = z[np.flatnonzero(assigned == i)[0]]
                if fp:
                    tr.kf.update(zj)
                else:
                    S = tr.P[:3, :3] + self.r * np.eye(3)
                    K = tr.P[:, :3] @ np.linalg.inv(S)
                    tr.x = tr.x + K @ (zj - tr.x[:3])
                    ikh = eye9 - K @ self.H
                    tr.P = ikh @ tr.P @ ikh.T + self.r * K @ K.T
                    tr.P = 0.5 * (tr.P + tr.P.T)
                tr.hits += 1
                tr.misses = 0
            else:
                tr.misses += 1
        det_track = {int(assigned[j]): j for j in range(k) if assigned[j] >= 0}
        keep, ids, pos = [], np.full(k, -1), np.full((k, 3), np.nan)
        for i, tr in enumerate(self.tracks):  # death
            if tr.misses > self.p.max_misses or (tr.hits < self.p.min_hits and tr.misses > 0):
                continue
            keep.append(tr)
            if i in det_track:
                j = det_track[i]
                ids[j] = tr.tid
                pos[j] = tr.kf.x[:3, 0] if fp else tr.x[:3]
        self.tracks = keep
        for j in range(k):  # birth
            if mask[j] and assigned[j] < 0 and len(self.tracks) < self.capacity:
                tr = self._new(z[j], cls[j])
                self.tracks.append(tr)
                ids[j], pos[j] = tr.tid, z[j]
        self.time = t
        return ids, pos


def bench_peers(args, ctx) -> tuple[list[dict], dict]:
    """ds_jax tracker alone against the per-object Python trackers on the same detections."""
    import jax
    import jax.numpy as jnp

    from ds_jax.spatial import DEFAULT_TRACKER, is_dynamic, sensor_motion, tracker_scan_core

    host, pl = ctx["host"], ctx["pipeline"]
    f = args.frames
    mask = host.box_mask & np.asarray(is_dynamic(host.classes))
    motions = np.asarray(jax.vmap(sensor_motion)(host.linear, host.angular, host.dt),
                         np.float64)  # (F, 4, 4), the same pose changes ours computes
    rows = []
    state0 = pl.init()

    # ours: tracker alone, one frame per call and scan
    trk1 = jax.jit(pl.track)
    st = [state0]

    def call_trk(i, reset):
        if reset:
            st[0] = state0
        st[0], out = trk1(st[0], host.position[i], host.classes[i], mask[i], host.time[i],
                          host.linear[i], host.angular[i], host.dt[i])
        _block(out)

    first, loops, lats = _per_frame_loop(call_trk, f, args.loops)
    ours1 = _row("peers", "ds_jax `tracker_step`, jitted (params closed over)", "1 frame/call",
                 f, first, loops, latencies=lats)
    # the pipeline's tracker alone over the stream (params closed over, as in the pipeline)
    closed = jax.jit(lambda s0, x: jax.lax.scan(
        lambda c, fr: pl.track(c, fr.position, fr.classes, fr.box_mask & is_dynamic(
            fr.classes), fr.time, fr.linear, fr.angular, fr.dt), s0, x))
    dev_stream = Stream(*(jnp.asarray(v) for v in host._replace(
        depth=np.zeros((f, 1, 1), np.float32), grey=np.zeros((f, 1, 1), np.uint8))))
    first, times = _time_calls(lambda: _block(closed(state0, dev_stream)), args.repeats)
    ours_scan = _row("peers", "ds_jax `tracker_step` in `lax.scan` (params closed over)",
                     f"lax.scan, {f} frames/call", f, first, times)
    # the public sequence API (params are traced arguments)
    args_scan = (jnp.asarray(host.position), jnp.asarray(host.classes), jnp.asarray(mask),
                 jnp.asarray(host.time), jnp.asarray(motions, jnp.float32))
    first, times = _time_calls(lambda: _block(tracker_scan_core(DEFAULT_TRACKER, state0,
                                                                *args_scan)), args.repeats)
    ours_pub = _row("peers", "ds_jax `tracker_scan_core` (public; params traced)",
                    f"lax.scan, {f} frames/call", f, first, times)
    _, out = tracker_scan_core(DEFAULT_TRACKER, state0, *args_scan)
    ours_ids = np.asarray(out.det_id)
    slot = np.clip(np.asarray(out.det_track), 0, TRACK_CAP - 1)
    ours_pos = np.take_along_axis(np.asarray(out.position), slot[:, :, None], axis=1)
    rows += [ours1, ours_scan, ours_pub]
    per_frame = {id(r): r["time_s"] / r["frames_per_call"] for r in rows}
    agree = {}
    backends = ["numpy"]
    try:
        import filterpy  # noqa: F401

        backends.append("filterpy")
    except ImportError:
        print("filterpy not installed: its peer row is skipped", file=sys.stderr)
    pos64 = host.position.astype(np.float64)
    for be in backends:
        res = {}

        def run_peer(be=be, res=res):
            tr = PeerTracker(DEFAULT_TRACKER, TRACK_CAP, be)
            ids, ps = [], []
            for i in range(f):
                a, b = tr.step(pos64[i], host.classes[i], mask[i], float(host.time[i]),
                               motions[i])
                ids.append(a)
                ps.append(b)
            res["ids"], res["pos"] = np.array(ids), np.array(ps)

        first, times = _time_calls(run_peer, max(1, args.loops))
        name = ("numpy, loop over tracks + scipy Hungarian" if be == "numpy" else
                f"filterpy {package_version('filterpy')} KalmanFilter per track + scipy "
                "Hungarian")
        r = _row("peers", f"peer: {name}", f"Python loop, {f} frames", f, first, times,
                 compiled=False)
        pf = r["time_s"] / r["frames_per_call"]
        r["peer_time_per_frame_over_ours_call"] = pf / per_frame[id(ours1)]
        r["peer_time_per_frame_over_ours_scan"] = pf / per_frame[id(ours_scan)]
        rows.append(r)
        both = mask & (res["ids"] >= 0) & (ours_ids >= 0)
        same = both & (res["ids"] == ours_ids)
        dpos = np.linalg.norm(res["pos"] - ours_pos, axis=2)[same]
        agree[be] = {"same_id": float(same.sum() / max(both.sum(), 1)),
                     "max_dpos_m": float(dpos.max()) if dpos.size else float("nan"),
                     "median_dpos_m": float(np.median(dpos)) if dpos.size else float("nan")}
    for r in rows:
        r["device"] = "cpu" if not args.gpu else "gpu (ds_jax) / host CPU (peers)"
    return rows, agree


# -------------------------------------------------------------------------------- yolo


def bench_yolo(args, ctx) -> tuple[list[dict], dict | None]:
    """YOLOv3-tiny end-to-end on the real Kinect frame (onnxruntime CPU provider).

    Two onnxruntime sessions: as :class:`~ds_jax.spatial.YoloDetector` makes it (intra-op
    threads = ``--ort-threads``), and the same with ``session.intra_op.allow_spinning = 0``
    (onnxruntime's worker threads otherwise spin after a run, competing with XLA's threads
    for the 2 cores during the JAX part of the frame).
    """
    import jax

    base = args.data
    rgb_p = base / "external" / "rgbd-people-pcl" / "five_people_rgb.png"
    dep_p = base / "external" / "rgbd-people-pcl" / "five_people_depth_mm.png"
    model = base / "models" / "yolov3-tiny" / "yolov3-tiny.onnx"
    missing = [str(p) for p in (rgb_p, dep_p, model) if not p.is_file()]
    if missing:
        msg = f"YOLO part skipped: data not found: {', '.join(missing)}"
        print(msg, file=sys.stderr)
        return [], {"skipped": msg}
    try:
        import cv2
        import onnxruntime as ort

        from ds_jax.spatial import YoloDetector
    except ImportError as e:
        msg = f"YOLO part skipped: {e}"
        print(msg, file=sys.stderr)
        return [], {"skipped": msg}

    rgb = cv2.cvtColor(cv2.imread(str(rgb_p)), cv2.COLOR_BGR2RGB)
    depth = (cv2.imread(str(dep_p), cv2.IMREAD_UNCHANGED) / 1000.0).astype(np.float32)
    zeros3 = np.zeros(3, np.float32)
    names = ["pre-processing (resize to 416×416)", "onnxruntime YOLOv3-tiny",
             "decode + NMS", "lexical + tracking + prediction (one jit)", "end-to-end"]
    rows, info = [], {}
    fns = {}

    def frame_fn(mode):
        if mode not in fns:
            plm = make_pipeline(LEXICAL_MODES[mode])
            fns[mode] = (plm, jax.jit(plm.image_frame))  # fused, RGB in (grey inside)
        return fns[mode]

    def one(det, img1, state, i, hist):
        t0 = time.perf_counter()
        x = det.preprocess(rgb)
        t1 = time.perf_counter()
        outs = det.session.run(det.output_names, {det.input_name: x})
        t2 = time.perf_counter()
        d = det.select(*det.candidates(outs), rgb.shape[:2])
        t3 = time.perf_counter()
        n = min(len(d.scores), DET_CAP)
        boxes = np.zeros((DET_CAP, 4), np.float32)
        boxes[:n] = d.boxes[:n]
        scores = np.zeros(DET_CAP, np.float32)
        scores[:n] = d.scores[:n]
        classes = np.zeros(DET_CAP, np.int32)
        classes[:n] = d.classes[:n]
        fr = Stream(depth=depth, grey=rgb if hist else np.zeros((1, 1), np.uint8),
                    boxes=boxes, scores=scores, classes=classes,
                    box_mask=np.arange(DET_CAP) < n,
                    position=np.zeros((DET_CAP, 3), np.float32), time=np.float32(0.1 * i),
                    linear=zeros3, angular=zeros3, dt=np.float32(0.1))
        state, out = img1(state, fr)
        _block(out)
        t4 = time.perf_counter()
        return state, (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t4 - t0), d, out

    th = args.ort_threads
    # (label, YoloDetector options, lexical mode); the first is the old default behaviour
    configs = [
        ("before: numpy resize, spinning on, exact lexical",
         {"resize": "numpy", "spinning": True}, "exact"),
        ("YoloDetector defaults, exact lexical", {}, "exact"),
        ("YoloDetector defaults, fast lexical (sampled histograms)", {},
         "fast, sampled histograms"),
        ("YoloDetector defaults, fast lexical (no histograms)", {}, "fast, no histograms"),
        ("spinning on, fast lexical (sampled histograms)", {"spinning": True},
         "fast, sampled histograms"),
    ]
    dets = {}
    for label, dopts, mode in configs:
        key = tuple(sorted(dopts.items()))
        if key not in dets:
            dets[key] = YoloDetector(model, threads=th, providers=["CPUExecutionProvider"],
                                     **dopts)
        det = dets[key]
        plm, img1 = frame_fn(mode)
        hist = LEXICAL_MODES[mode].get("histograms", True)
        state = plm.init()
        t0 = time.perf_counter()
        state, _, _, _ = one(det, img1, state, 0, hist)  # compile + warm-up
        first = time.perf_counter() - t0
        state, _, _, _ = one(det, img1, state, 1, hist)
        stages = []
        for i in range(2, 2 + args.yolo_n):
            state, st, d, out = one(det, img1, state, i, hist)
            stages.append(st)
        st = np.array(stages)
        for j, nm in enumerate(names):
            r = {"part": "yolo", "session": label, "stage": nm,
                 "best_s": float(st[:, j].min()), "time_s": float(np.median(st[:, j])),
                 "n": len(stages), "first_s": first, "detector_options": det.session_options,
                 "resize": det.resize, "lexical": mode}
            if j == len(names) - 1:
                r.update(hz_best=1 / r["best_s"], hz_median=1 / r["time_s"], target=TARGET_HZ)
            rows.append(r)
        tok, trk, _ = out
        info = {"providers": det.session.get_providers(), "intra_op_threads": th,
                "ort": ort.__version__, "detections": len(d.scores),
                "people": sum(1 for nm in d.names if nm == "person"),
                "confirmed": int(np.asarray(trk.confirmed).sum()),
                "valid3d": int(np.asarray(tok.valid3d).sum()),
                "image": f"{rgb.shape[1]}×{rgb.shape[0]}", "frames": len(stages)}
    return rows, info


# ------------------------------------------------------------------------------ tables


# ------------------------------------------------------------------ MOT evaluation speed

MOT_FRAMES, MOT_OBJECTS = 1000, 50  # the sequence: 1,000 frames, 50 objects


def make_mot_sequence(folder: Path, n_frames: int = MOT_FRAMES, n_obj: int = MOT_OBJECTS,
                      seed: int = 23) -> tuple[Path, Path]:
    """Ground truth and a tracker's output as MOTChallenge files: ``n_obj`` people (40 × 90
    px boxes) walking in straight lines over a 1920 × 1080 view for ``n_frames`` frames; the
    tracker sees each with 4 px box noise, misses 10 %, changes the id of every seventh
    person every 300 frames, and adds a false positive in 20 % of the frames."""
    from ds_jax.spatial import write_mot

    rng = np.random.default_rng(seed)
    home = rng.uniform((0, 0), (1800, 980), (n_obj, 2))
    vel = rng.normal(0, 0.3, (n_obj, 2))
    gf, gi, gb, hf, hi, hb = [], [], [], [], [], []
    size = np.array([40.0, 90.0])
    for t in range(1, n_frames + 1):
        pos = home + vel * t
        for k in range(n_obj):
            gf.append(t), gi.append(k + 1), gb.append((*pos[k], *size))
            if rng.random() < 0.9:
                hid = k + 1 + (1000 * (t // 300) if k % 7 == 0 else 0)
                hf.append(t), hi.append(hid), hb.append((*(pos[k] + rng.normal(0, 4, 2)),
                                                         *size))
        if rng.random() < 0.2:
            hf.append(t), hi.append(100_000 + t), hb.append((*rng.uniform(0, 1800, 2), *size))
    folder.mkdir(parents=True, exist_ok=True)
    gt, hyp = folder / "gt.txt", folder / "hyp.txt"
    write_mot(gt, gf, gi, np.array(gb))
    write_mot(hyp, hf, hi, np.array(hb))
    return gt, hyp


def _peer(cmd: list[str]) -> dict | None:
    import subprocess

    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=900, check=False)
    except (OSError, subprocess.TimeoutExpired) as e:
        return {"error": str(e)[:200]}
    if p.returncode != 0:
        return {"error": (p.stderr.strip().splitlines() or ["failed"])[-1][:200]}
    return json.loads(p.stdout)


def bench_mot(args) -> tuple[list[dict], dict]:
    """ds_jax's MOT evaluation of the 1,000-frame, 50-object sequence against py-motmetrics
    1.4.0 and TrackEval (run by ``benchmarks/mot_oracles.py`` in a NumPy < 1.24
    environment, ``--peer-python``; their times are measured inside their process, without
    the interpreter's start)."""
    import tempfile

    from ds_jax.spatial import mot_metrics, read_mot

    n = 100 if args.quick else MOT_FRAMES
    rows, info = [], {"frames": n, "objects": MOT_OBJECTS}
    with tempfile.TemporaryDirectory() as tmp:
        gt_p, hyp_p = make_mot_sequence(Path(tmp), n)
        t0 = time.perf_counter()
        gt, hyp = read_mot(gt_p), read_mot(hyp_p)
        t_read = time.perf_counter() - t0
        info.update(gt_rows=int(gt.frame.size), hyp_rows=int(hyp.frame.size))
        args_ = (gt.frame, gt.id, gt.box, hyp.frame, hyp.id, hyp.box)
        res = {}
        for label, kw in (("CLEAR-MOT, IDF1, identity events, HOTA", {}),
                          ("CLEAR-MOT, IDF1, identity events (hota=False)", {"hota": False})):
            times = []
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                res[label] = mot_metrics(*args_, **kw)
                times.append(time.perf_counter() - t0)
            rows.append({"tool": "ds_jax mot_metrics", "what": label,
                         "best_s": min(times), "median_s": statistics.median(times)})
        rows.append({"tool": "ds_jax read_mot", "what": "parse both files", "best_s": t_read,
                     "median_s": t_read})
        s = res["CLEAR-MOT, IDF1, identity events, HOTA"]
        info["ds_jax"] = {k: s.as_dict()[k] for k in ("mota", "idf1", "num_switches",
                                                       "num_transfer", "hota", "deta", "assa")}
        oracles = str(ROOT / "benchmarks" / "mot_oracles.py")
        if args.peer_python:
            mm = _peer([args.peer_python, oracles, "motmetrics", str(gt_p), str(hyp_p),
                        "--time", str(max(1, min(args.repeats, 3)))])
            info["motmetrics"] = mm
            if mm and "seconds" in mm:
                rows.append({"tool": "py-motmetrics 1.4.0", "what": "CLEAR-MOT, IDF1, identity "
                             "events (MOTAccumulator per frame + metrics.compute)",
                             "best_s": mm["seconds"], "median_s": None})
            if args.trackeval:
                te = _peer([args.peer_python, oracles, "trackeval", "--trackeval",
                            args.trackeval, f"SEQ:{gt_p}:{hyp_p}:{n}"])
                info["trackeval"] = te
                if te and "seconds" in te:
                    rows.append({"tool": "TrackEval (12c8791)", "what": "HOTA + CLEAR "
                                 "(MotChallenge2DBox, MOT15)", "best_s": te["seconds"],
                                 "median_s": None})
    ours = rows[0]["best_s"]
    for r in rows:
        r["ratio"] = r["best_s"] / ours
    return rows, info


def mot_table(rows, md: bool) -> str:
    headers = ["tool", "what", "best", "median", "time ÷ ds_jax (all metrics)"]
    body = [[r["tool"], r["what"], fmt_seconds(r["best_s"]),
             fmt_seconds(r["median_s"]) if r["median_s"] is not None else "–",
             f"{r['ratio']:.2f}×"] for r in rows]
    return (markdown_table if md else plain_table)(headers, body)


def mot_agreement(info) -> str:
    d = info["ds_jax"]
    out = [(f"ds_jax: MOTA {d['mota']:.6f}, IDF1 {d['idf1']:.6f}, switches "
            f"{d['num_switches']}, transfers {d['num_transfer']}, HOTA {d['hota']:.6f}")]
    mm = info.get("motmetrics")
    if mm and "mota" in mm:
        out.append(f"py-motmetrics: MOTA {mm['mota']:.6f}, IDF1 {mm['idf1']:.6f}, switches "
                   f"{mm['num_switches']:.0f}, transfers {mm['num_transfer']:.0f}")
    elif mm:
        out.append(f"py-motmetrics not run: {mm.get('error')}")
    te = info.get("trackeval")
    if te and "SEQ" in te:
        out.append(f"TrackEval: HOTA {te['SEQ']['hota']:.6f} (|Δ| "
                   f"{abs(te['SEQ']['hota'] - d['hota']):.1e}), DetA {te['SEQ']['deta']:.6f}, "
                   f"AssA {te['SEQ']['assa']:.6f}")
    elif te:
        out.append(f"TrackEval not run: {te.get('error')}")
    return "; ".join(out)


def _fps(x):
    if x is None or not math.isfinite(x):
        return "-"
    return f"{x:,.0f}" if x >= 100 else f"{x:.3g}"


def pipeline_table(rows, md: bool) -> str:
    headers = ["part", "stage", "mode", "time per call (median)", "latency p50 / p95",
               "frames/s (median)", "frames/s (best)", "compile",
               "target ≥ 1,000 frames/s"]
    body = []
    for r in rows:
        lat = (f"{fmt_seconds(r['latency_p50_s'])} / {fmt_seconds(r['latency_p95_s'])}"
               if "latency_p50_s" in r else "–")
        tgt = ""
        if r.get("target"):
            tgt = "PASS" if r["fps"] >= r["target"] else "MISS"
        body.append([r["part"], r["stage"], r["mode"], fmt_seconds(r["time_s"]), lat,
                     _fps(r["fps"]), _fps(r["fps_best"]),
                     fmt_seconds(r["compile_s"]) if r["compile_s"] is not None else "(above)",
                     tgt])
    return (markdown_table if md else plain_table)(headers, body)


def peers_table(rows, md: bool) -> str:
    headers = ["tracker (20 detections/frame)", "mode", "time per frame (median)",
               "frames/s (median)", "peer time ÷ ds_jax 1 frame/call",
               "peer time ÷ ds_jax lax.scan (closed)"]
    body = []
    for r in rows:
        per = r["time_s"] / r["frames_per_call"]
        a = r.get("peer_time_per_frame_over_ours_call")
        b = r.get("peer_time_per_frame_over_ours_scan")
        body.append([r["stage"], r["mode"], fmt_seconds(per), _fps(r["fps"]),
                     f"{a:.1f}×" if a else "–", f"{b:.1f}×" if b else "–"])
    return (markdown_table if md else plain_table)(headers, body)


def yolo_table(rows, md: bool) -> str:
    headers = ["configuration", "stage", "best", "median", "Hz (best / median)",
               "target ≥ 10 Hz"]
    body = []
    for r in rows:
        hz = (f"{r['hz_best']:.1f} / {r['hz_median']:.1f}" if "hz_best" in r else "–")
        tgt = ("PASS" if r["hz_median"] >= TARGET_HZ else
               ("PASS (best only)" if r["hz_best"] >= TARGET_HZ else "MISS")) \
            if "hz_best" in r else ""
        body.append([r["session"], r["stage"], fmt_seconds(r["best_s"]),
                     fmt_seconds(r["time_s"]), hz, tgt])
    return (markdown_table if md else plain_table)(headers, body)


def checks_text(checks) -> str:
    out = []
    for k, c in checks.items():
        s = (f"{k}: {100 * c['in_view']:.1f} % of the {N_OBJ} objects in view over the "
             f"stream, ID continuity {100 * c['id_continuity']:.1f} % (same track id as the "
             f"previous frame, objects in view), {c['confirmed_last']} confirmed tracks of "
             f"{c['in_view_last']} objects in view at the last frame, collision recorded in "
             f"{c['frames_record']} frames, stop in {c['frames_stop']}")
        if "valid3d" in c:
            s += (f"; tokens with valid depth {100 * c['valid3d']:.1f} %, box centre hidden "
                  f"by a nearer object for {100 * c['occluded']:.1f} % of the tokens, median "
                  f"position error of the others {100 * c['median_token_error_m']:.1f} cm "
                  "(against truth + 2 cm noise)")
        if "median_diff_to_exact_m" in c:
            s += (f", median distance of the token positions to the exact mode's "
                  f"{100 * c['median_diff_to_exact_m']:.2f} cm")
        if "hist_peak_within_30_of_exact" in c:
            s += (f", histogram peak within 30 grey levels of the exact mode's for "
                  f"{100 * c['hist_peak_within_30_of_exact']:.1f} % of the tokens")
        out.append(s)
    return "; ".join(out) + "."


# -------------------------------------------------------------------------------- main


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="small smoke run; writes nothing")
    ap.add_argument("--gpu", action="store_true", help="GPU rows (section spatial_bench:gpu)")
    ap.add_argument("--out", type=Path, default=None, help="markdown file to update "
                    "(default docs/benchmarks.md unless --quick)")
    ap.add_argument("--json", type=Path, default=None, help="also write the rows as JSON")
    ap.add_argument("--parts", default=None, help="comma list of pipeline,peers,yolo,mot "
                    "(default: pipeline,peers,yolo; --gpu: pipeline,yolo; mot writes its own "
                    "section spatial_bench:mot)")
    ap.add_argument("--peer-python", default=None, metavar="PYTHON",
                    help="mot: a Python with NumPy < 1.24, scipy, pandas and motmetrics==1.4.0 "
                         "for the py-motmetrics (and TrackEval) peers")
    ap.add_argument("--trackeval", default=None, metavar="DIR",
                    help="mot: TrackEval's source folder (run with --peer-python)")
    ap.add_argument("--device-tag", default=None, help="machine description for the table")
    ap.add_argument("--data", type=Path, default=None,
                    help="shared data folder (default $DS_JAX_SHARED/data or ../shared/data)")
    ap.add_argument("--ort-threads", type=int, default=2,
                    help="onnxruntime intra-op threads (default 2: the 2-core CPU)")
    ap.add_argument("--wait-quiet", type=float, default=0.0, metavar="SECONDS",
                    help="first wait up to SECONDS for the 1-minute load average to drop "
                    "below half the core count")
    args = ap.parse_args(argv)
    q = args.quick
    args.frames = 10 if q else 100
    args.repeats = 2 if q else 5
    args.loops = 1 if q else 3
    args.yolo_n = 3 if q else 30
    if args.gpu:
        args.image_batches = [(8, 4)] if q else [(64, 10), (1024, 10)]
        args.syntax_batches = [(64, 10)] if q else [(1024, 100), (16384, 100)]
    else:
        args.image_batches = [(2, 4)] if q else [(4, 25)]
        args.syntax_batches = [(4, 10)] if q else [(16, 100), (64, 100)]
    if args.data is None:
        shared = os.environ.get("DS_JAX_SHARED")
        args.data = (Path(shared) if shared else ROOT.parent / "shared") / "data"
    default_parts = "pipeline,yolo" if args.gpu else "pipeline,peers,yolo"
    parts = [p.strip() for p in (args.parts or default_parts).split(",") if p.strip()]
    if "peers" in parts and "pipeline" not in parts:
        parts.insert(0, "pipeline")

    import jax

    devices = ", ".join(f"{d} ({d.device_kind})" if d.platform == "gpu" else str(d)
                        for d in jax.devices())
    if args.gpu and jax.default_backend() != "gpu":
        print(f"--gpu: no GPU backend (JAX devices: {devices})", file=sys.stderr)
        return 2
    tag = args.device_tag or f"{machine_summary()}; JAX devices: {devices}"
    t_wait = time.time()
    while (args.wait_quiet > 0 and os.getloadavg()[0] >= (os.cpu_count() or 1) / 2
           and time.time() - t_wait < args.wait_quiet):
        time.sleep(10)
    load0 = os.getloadavg()
    results: dict[str, object] = {"machine": tag, "date": utc_now(),
                                  "jax": package_version("jax"), "load_start": load0}
    ctx = None
    pipe_rows, peer_rows, yolo_rows = [], [], []
    checks, agree, yinfo = {}, {}, None
    if "pipeline" in parts:
        pipe_rows, checks, ctx = bench_pipeline(args)
        results["pipeline"], results["checks"] = pipe_rows, checks
        print(f"\nper-frame pipeline, {N_OBJ} objects/frame, {W}×{H} depth + grey, float32")
        print(pipeline_table(pipe_rows, md=False))
        print(checks_text(checks))
    if "peers" in parts:
        peer_rows, agree = bench_peers(args, ctx)
        results["peers"], results["agreement"] = peer_rows, agree
        print(f"\ntracking only, {N_OBJ} detections/frame, {args.frames} frames")
        print(peers_table(peer_rows, md=False))
        print(json.dumps(agree))
    if "yolo" in parts:
        yolo_rows, yinfo = bench_yolo(args, ctx)
        results["yolo"], results["yolo_info"] = yolo_rows, yinfo
        if yolo_rows:
            print(f"\nYOLOv3-tiny end-to-end on the real Kinect frame ({yinfo['providers']}, "
                  f"intra-op threads {yinfo['intra_op_threads']})")
            print(yolo_table(yolo_rows, md=False))
            print(json.dumps({k: v for k, v in yinfo.items()}))
    mot_rows, mot_info = [], {}
    if "mot" in parts:
        mot_rows, mot_info = bench_mot(args)
        results["mot"], results["mot_info"] = mot_rows, mot_info
        print(f"\nMOT evaluation, {mot_info['frames']} frames, {MOT_OBJECTS} objects")
        print(mot_table(mot_rows, md=False))
        print(mot_agreement(mot_info))
    load1 = os.getloadavg()
    results["load_end"] = load1
    if args.json:
        args.json.write_text(json.dumps(results, indent=1, default=str))

    cmd = ("python benchmarks/spatial_bench.py" + (" --gpu" if args.gpu else "")
           + (" --quick" if args.quick else ""))
    md = [f"Machine: {tag}. jax {package_version('jax')}, onnxruntime "
          f"{package_version('onnxruntime')}. Run {utc_now()}. Command: `{cmd}`. "
          f"Load average (1/5/15 min) at the start {load0[0]:.1f}/{load0[1]:.1f}/"
          f"{load0[2]:.1f}, at the end {load1[0]:.1f}/{load1[1]:.1f}/{load1[2]:.1f}"
          + ("; **the CPU was shared with other jobs during this run** (other helpers' "
             "tests and benchmarks), so absolute CPU numbers are pessimistic and noisy; "
             "ratios within the run are fairer." if not args.gpu else "."), ""]
    if pipe_rows:
        md += [(f"**Per-frame pipeline without the detector** ({N_OBJ} objects per frame, "
               f"{W}×{H} float32 depth with 8 % zero and 0.5 % NaN holes + uint8 grey, "
               f"synthetic stream at 30 Hz, sensor moving at {SENSOR_LINEAR[0]} m/s and "
               f"{SENSOR_ANGULAR[2]} rad/s; tracker "
               f"capacity {TRACK_CAP}; prediction at 1/3/5 s with the ch.6 §IV rules). "
               "\"1 frame/call\": a jitted call per frame fed from host memory, the tracker "
               "state kept on the device, times of a loop over the whole stream (latency "
               "per call beside it); \"lax.scan\": the stream in one call; \"vmap\": "
               "independent streams in one call (frames/s = all frames of all streams). "
               "Part \"syntax\" = tracking + prediction with positions given (no image)."), "",
               pipeline_table(pipe_rows, md=True), "", "Sanity of the synthetic stream: "
               + checks_text(checks), ""]
    if peer_rows:
        ag = "; ".join(f"{k}: same track id for {100 * v['same_id']:.1f} % of the tracked "
                       f"detections, filtered positions within {v['max_dpos_m'] * 1e3:.2g} mm "
                       f"(max) of ours" for k, v in agree.items())
        md += ["**Tracking peers** (same detections: true positions + 2 cm noise, "
               f"{N_OBJ} per frame, {args.frames} frames; the same constant-acceleration "
               "Kalman model, egomotion, gate, cost, birth/death rules, written as a typical "
               "Python tracker: a loop over track objects, scipy `linear_sum_assignment` "
               "(ours: greedy best-first); float64 peers, float32 ours). Agreement with "
               "ds_jax: " + ag + ".", "", peers_table(peer_rows, md=True), ""]
    if yolo_rows:
        md += [(f"**YOLOv3-tiny end-to-end** on the real Kinect frame "
               f"(`rgbd-people-pcl/five_people_rgb.png` + depth, {yinfo['image']}; "
               f"{yinfo['detections']} detections, {yinfo['people']} people; "
               f"onnxruntime {yinfo['ort']} {', '.join(yinfo['providers'])}, "
               f"intra-op threads = {yinfo['intra_op_threads']}"
               + (" on the GPU host's CPU" if args.gpu else "") + "; sessions: "
               "`YoloDetector(threads=2)` with its defaults (inter-op threads 1, sequential, "
               "ORT_ENABLE_ALL, `session.intra_op.allow_spinning = 0`, pre-processing by "
               "`cv2.remap` into the planar tensor) and variants (first row: the previous "
               "defaults, numpy resize and spinning on, exact lexical); detections padded to "
               f"{DET_CAP}; the JAX part is the fused per-frame function above (RGB "
               "converted to grey inside; no image passed without histograms) in the "
               f"lexical mode named; {yinfo['frames']} frames per configuration after "
               "2 warm-up frames; image decoding from PNG not counted). Target: the "
               "thesis's 10 Hz (ch.6, YOLOv3-tiny on a Jetson Nano GPU; 1.4 Hz with YOLOv3)."),
               "", yolo_table(yolo_rows, md=True), ""]
    elif yinfo and "skipped" in yinfo:
        md += [f"**YOLOv3-tiny end-to-end**: {yinfo['skipped']}.", ""]
    out = args.out or (None if args.quick else ROOT / "docs" / "benchmarks.md")
    if out is not None and mot_rows:
        cmd_mot = ("python benchmarks/spatial_bench.py --parts mot"
                   + (" --peer-python PYTHON" if args.peer_python else "")
                   + (" --trackeval DIR" if args.trackeval else "")
                   + (" --quick" if args.quick else ""))
        write_markdown_section(out, "spatial_bench:mot", "\n".join([
            "## MOT evaluation speed (`benchmarks/spatial_bench.py --parts mot`)", "",
            (f"Machine: {tag}. Run {utc_now()}. Command: `{cmd_mot}` (PYTHON: a NumPy "
             "1.23.5 environment with py-motmetrics 1.4.0, DIR: TrackEval at 12c8791; see "
             "`benchmarks/mot_oracles.py`). Load average at the start "
             f"{load0[0]:.1f}, at the end {load1[0]:.1f}"
             + (" (the CPU was shared with other jobs: absolute times are pessimistic, the "
                "ratios, measured in the same run, fairer)."
                if load0[0] >= (os.cpu_count() or 1) / 2 else ".")), "",
            (f"Sequence: {mot_info['frames']} frames, {MOT_OBJECTS} people walking "
             f"({mot_info['gt_rows']} ground-truth rows, {mot_info['hyp_rows']} tracker rows: "
             "4 px box noise, 10 % misses, id changes, false positives; "
             "`make_mot_sequence`), IoU ≥ 0.5. ds_jax times are the fastest of "
             f"{args.repeats} calls from arrays (the files parsed once, row below); the "
             "peers' are measured inside their process (py-motmetrics: fastest of up to 3, "
             "from its own parsed rows; TrackEval: one run including its file loading). "
             "Target: well under 1 s."), "", mot_table(mot_rows, md=True), "",
            "Agreement: " + mot_agreement(mot_info) + ".", ""]))
        print(f"\nwrote {out} (spatial_bench:mot)")
    if out is not None and (pipe_rows or peer_rows or yolo_rows or yinfo):
        write_markdown_section(out, f"spatial_bench:{'gpu' if args.gpu else 'cpu'}",
                               "## DeepSpatial per-frame pipeline (`benchmarks/spatial_bench.py`)"
                               "\n\n" + "\n".join(md))
        print(f"\nwrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
