"""DeepSpatial's per-frame pipeline over a recorded RGB-D folder, on the edge runtime.

:func:`run_folder` reads a TUM RGB-D folder (:func:`~ds_jax.edge._files.tum_frames`, PNG
images by :mod:`~ds_jax.edge._png`), runs :class:`~ds_jax.edge._spatial.SpatialPipeline`
on every frame and writes one JSON line per frame::

    {"frame": 0, "time": 1305031102.175304, "rgb": "rgb/1305031102.175304.png",
     "tokens": [{"class": "person", "class_id": 0, "probability": 0.93,
                 "box": [x0, y0, x1, y1], "center": [u, v], "width": w, "height": h,
                 "position": [x, y, z] | null, "position_sensor": [x, y, z] | null,
                 "n_valid": n, "hist_peak": g, "hist_sum": n, "track": slot | null,
                 "id": id | null}, ...],
     "tracks": [{"id": 3, "slot": 0, "class": "person", "class_id": 0,
                 "position": [...], "velocity": [...], "speed": s, "direction": rad,
                 "acceleration": a, "life_time": s, "hits": n,
                 "predictions": {"1": [x, y, z], "3": [...], "5": [...]},
                 "distance_now": m, "collision": {"0": false, "1": false, ...},
                 "alert": false}, ...],
     "alerts": [ids], "record": false, "stop": false}

Tokens are in the camera frame (``position``) and the sensor frame (``position_sensor``);
tracks and predictions in the sensor frame (x forward, y left, z up), metres, seconds,
radians. Only confirmed tracks are listed (ch.6 §IV acts on them). Numbers are written
unrounded (float64 ``repr``). The sensor is taken as still (no egomotion), as
``ds-jax spatial run`` by default.
"""

from __future__ import annotations

import json
import pathlib
import time as _time
from typing import NamedTuple

import numpy as np

from .._util import atomic_text
from ._files import ASSOCIATE_MAX_DIFFERENCE, TUM_DEPTH_SCALE, tum_frames
from ._png import read_depth, read_rgb


class ReplaySummary(NamedTuple):
    """What :func:`run_folder` did."""

    n_frames: int
    n_tokens: int
    n_tracks: int  # confirmed track-frames written
    n_alerts: int  # frames with a stop
    seconds: float  # wall time, reading the images included
    pipeline_seconds: float  # SpatialPipeline.frame only (detector, tokens, tracks, alerts)
    provider: str  # the detector's execution provider
    out: pathlib.Path | None


def _vec(x):
    return [float(v) for v in np.asarray(x, float).reshape(-1)]


def frame_record(i, t, rgb_name, names, tok, trk, pred, horizons) -> dict:
    """The JSON-ready record of one frame (see the module docstring)."""
    def cname(c):
        return names[c] if 0 <= c < len(names) else f"class_{c}"

    tokens = []
    for k in np.flatnonzero(tok.mask):
        c = int(tok.class_id[k])
        u, v, w, h = (float(tok.center[k, 0]), float(tok.center[k, 1]), float(tok.width[k]),
                      float(tok.height[k]))
        ok3 = bool(tok.valid3d[k])
        slot = int(trk.det_track[k])
        tokens.append({
            "class": cname(c), "class_id": c, "probability": float(tok.prob[k]),
            "box": [u - w / 2, v - h / 2, u + w / 2, v + h / 2], "center": [u, v],
            "width": w, "height": h,
            "position": _vec(tok.position[k]) if ok3 else None,
            "position_sensor": _vec(tok.position_sensor[k]) if ok3 else None,
            "n_valid": int(tok.n_valid[k]), "hist_peak": int(tok.hist_peak[k]),
            "hist_sum": int(tok.hist_sum[k]), "track": slot if slot >= 0 else None,
            "id": int(trk.det_id[k]) if slot >= 0 else None})
    tracks = []
    for s in np.flatnonzero(trk.confirmed):
        c = int(trk.cls[s])
        col = {"0": bool(pred.collision_now[s])}
        col.update({f"{h:g}": bool(pred.collision[s, j]) for j, h in enumerate(horizons)})
        tracks.append({
            "id": int(trk.track_id[s]), "slot": int(s), "class": cname(c), "class_id": c,
            "position": _vec(trk.position[s]), "velocity": _vec(trk.velocity[s]),
            "speed": float(trk.speed[s]), "direction": float(trk.direction[s]),
            "acceleration": float(trk.acceleration_tangential[s]),
            "life_time": float(trk.life_time[s]), "hits": int(trk.hits[s]),
            "predictions": {f"{h:g}": _vec(pred.future[s, j]) for j, h in enumerate(horizons)},
            "distance_now": float(pred.distance_now[s]), "collision": col,
            "alert": bool(pred.alert[s])})
    return {"frame": int(i), "time": float(t), "rgb": rgb_name, "tokens": tokens,
            "tracks": tracks, "alerts": [r["id"] for r in tracks if r["alert"]],
            "record": bool(pred.record), "stop": bool(pred.stop)}


def run_folder(folder, pipeline, out_jsonl=None, *, depth_scale: float = TUM_DEPTH_SCALE,
               max_difference: float = ASSOCIATE_MAX_DIFFERENCE, max_frames=None,
               names=None) -> ReplaySummary:
    """Runs ``pipeline`` (a :class:`~ds_jax.edge.SpatialPipeline` with a detector) over the
    TUM RGB-D ``folder`` and writes the JSON lines to ``out_jsonl`` (atomically; None:
    nothing written).

    Args:
        folder: ``rgb.txt``, ``depth.txt`` and the PNG images they list.
        pipeline: the per-frame pipeline (its detector names the classes).
        out_jsonl: output file.
        depth_scale: depth units per metre (5000 TUM, 1000 millimetres).
        max_difference: colour/depth pairing window [s].
        max_frames: stop after this many frames (None: all).
        names: class names (default: the detector's).

    Returns:
        a :class:`ReplaySummary`.
    """
    if pipeline.detector is None:
        raise ValueError("pipeline: needs a detector (SpatialPipeline(intrinsics, model))")
    if not (isinstance(depth_scale, (int, float)) and np.isfinite(depth_scale)
            and depth_scale > 0):
        raise ValueError(f"depth_scale: expected a positive number of units per metre, got "
                         f"{depth_scale!r}")
    frames = tum_frames(folder, max_difference)
    if max_frames is not None:
        frames = frames[:int(max_frames)]
    names = list(pipeline.detector.names if names is None else names)
    folder = pathlib.Path(folder)
    lines, n_tok, n_trk, n_alert, busy = [], 0, 0, 0, 0.0
    start = _time.perf_counter()
    for i, (t, rgb_path, depth_path) in enumerate(frames):
        rgb = read_rgb(rgb_path)
        depth = read_depth(depth_path, depth_scale)
        if depth.shape != rgb.shape[:2]:
            raise ValueError(f"size mismatch: depth {depth_path} is {depth.shape[1]}x"
                             f"{depth.shape[0]} but colour {rgb_path} is {rgb.shape[1]}x"
                             f"{rgb.shape[0]}")
        t0 = _time.perf_counter()
        _, tok, trk, pred = pipeline.frame(rgb, depth, t)
        busy += _time.perf_counter() - t0
        try:
            rgb_name = str(rgb_path.relative_to(folder))
        except ValueError:  # an absolute path in rgb.txt
            rgb_name = str(rgb_path)
        rec = frame_record(i, t, rgb_name, names, tok, trk, pred, pipeline.horizons)
        n_tok += len(rec["tokens"])
        n_trk += len(rec["tracks"])
        n_alert += int(rec["stop"])
        lines.append(json.dumps(rec, allow_nan=False) + "\n")
    seconds = _time.perf_counter() - start
    out = None
    if out_jsonl is not None:
        out = pathlib.Path(out_jsonl)
        out.parent.mkdir(parents=True, exist_ok=True)
        atomic_text(out, "".join(lines))
    provider = pipeline.detector.session.get_providers()[0]
    return ReplaySummary(len(frames), n_tok, n_trk, n_alert, seconds, busy, provider, out)
