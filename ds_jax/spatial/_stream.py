"""The per-frame DeepSpatial pipeline over a sequence: frames -> tokens -> tracks -> forecasts.

One frame (thesis ch.6 §II-B, Fig. "follow-up approach"):

1. **frame**: an RGB-D :class:`~._io.Frame` from a folder (:func:`~._io.open_rgbd`: TUM or
   Redwood layout), a list of frames, or the synthetic renderer (:class:`SyntheticSequence`);
2. **egomotion** (§II-B.1): the sensor's pose change since the previous frame, from nothing
   (a still sensor), the sequence's ground-truth trajectory, a supplied trajectory (e.g. a
   T265's, TUM format), per-frame poses, or RGB-D visual odometry (``cv2.Odometry``). It is
   turned into sensor axes (x forward, y left, z up) and into the sensor's linear and angular
   velocity ``se3_log(T_prev⁻¹ T_cur)/Δt``;
3. **detector**: a :class:`~._detector.YoloDetector` (or supplied / simulated detections);
4. **lexical analysis** (§II-B.2): :func:`~._lexical.lexical_analysis` with a fixed
   capacity (no retrace between frames);
5. **tracking / syntax analysis** (§II-B.3) through the :class:`Tracker` adapter interface
   ``update(tokens, egomotion, dt) -> TokenTracks``: :class:`KalmanTracker` (the
   constant-acceleration Kalman tracker of :mod:`._tracker`, default) or
   :class:`SyntaxTracker` (the thesis's same-token matcher of :mod:`._syntax`, ids chained
   through the matches). Only dynamic classes (ch.6 Table I) with valid depth are tracked;
6. **prediction** (§II-B.4): :func:`~._prediction.predict` at 1, 3, 5 s and collision
   flags (now and at each horizon) with the ch.6 §IV robot rules;
7. a **JSON line** per frame (:func:`run_sequence`).

Record of one frame (one JSON object per line)::

    {"frame": 0, "time": 0.0, "timestamp": 1305031102.175, "source": "rgb/...png",
     "sensor": {"linear": [vx, vy, vz], "angular": [wx, wy, wz], "motion_ok": true,
                "predictions": {"1": [x, y, z], "3": ..., "5": ...}},
     "n_tokens": 2, "record": false, "stop": false,
     "tokens": [TOKEN, ...]}

Token (the fields ch.5 §4 and ch.6 §II-B list)::

    class, class_id, probability, box [x0, y0, x1, y1] px, center [u, v] px, width, height px,
    position [x, y, z] m camera axes (x right, y down, z forward) or null (no valid depth),
    position_sensor [x, y, z] m (x forward, y left, z up) or null, n_valid,
    hist_peak, hist_sum, life_time (s since the stream start: ch.6 "time values when the
    object is detected ... starting at zero"), dynamic, alive,
    and with tracking on: id (null if untracked), track_age s, velocity [vx, vy, vz] m/s
    (over the ground, sensor axes), speed m/s, direction rad (atan2(vy, vx), sensor frame),
    acceleration m/s² (rate of change of speed), predictions {"1": [x, y, z], ...}
    (sensor frame, null without a velocity), collision {"0": bool, "1": ..., ...},
    alert (a predicted collision not exempt by ch.6 §IV rule 2).

The JAX stages are jitted once per shape (fixed token capacity, fixed image size); the host
loop over frames is plain Python with a tqdm bar.
"""

from __future__ import annotations

import json
import math
import os
import pathlib
import sys
import time as _time
from collections.abc import Iterator, Sequence
from typing import NamedTuple, Protocol

import jax
import jax.numpy as jnp
import numpy as np

from . import _prediction, _syntax, _tracker
from ._detector import Detections, YoloDetector, load_names
from ._egomotion import relative_pose, se3_exp, se3_log
from ._io import (
    Frame,
    Intrinsics,
    RGBDSequence,
    Trajectory,
    check_frame,
    check_poses,
    open_rgbd,
    read_tum_trajectory,
)
from ._lexical import DEFAULT_WINDOW, Tokens, lexical_analysis
from ._scene import (
    DEFAULT_DETECTOR,
    DetectorModel,
    Scene,
    _camera,
    check_scene,
    depth_noise,
    detections_core,
    render_core,
)

PathLike = str | os.PathLike
TRACKERS = ("kalman", "syntax", "none")
DEFAULT_CAPACITY = 32  # tokens per frame (detections beyond it: lowest scores dropped)
EGOMOTION_SOURCES = ("none", "groundtruth", "odometry")
_S = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # camera -> sensor axes
_se3_log = jax.jit(se3_log)
_se3_exp = jax.jit(se3_exp)


# ---------------------------------------------------------------------- adapters


class SensorMotion(NamedTuple):
    """The sensor's motion since the previous frame (host numpy, sensor axes)."""

    time: float  # s since the stream start
    dt: float  # s since the previous frame (0 on the first frame)
    motion: np.ndarray  # (4, 4) pose change T_prev⁻¹ T_cur, sensor axes
    linear: np.ndarray  # (3,) m/s, sensor axes
    angular: np.ndarray  # (3,) rad/s, sensor axes
    ok: bool  # False: the source had no pose (identity used)


class TokenTracks(NamedTuple):
    """Tracker output per token of one frame (K = the tokens' capacity)."""

    track_id: np.ndarray  # (K,) int64, -1 = not tracked
    has_velocity: np.ndarray  # (K,) bool
    velocity: np.ndarray  # (K, 3) m/s over the ground, sensor axes
    speed: np.ndarray  # (K,) m/s
    direction: np.ndarray  # (K,) rad, atan2(vy, vx)
    has_acceleration: np.ndarray  # (K,) bool
    acceleration: np.ndarray  # (K,) m/s², rate of change of speed
    age: np.ndarray  # (K,) s since the track began


class Tracker(Protocol):
    """The adapter interface the stream drives (host side, one sequence at a time).

    ``update`` receives the frame's :class:`~._lexical.Tokens` whose ``mask`` marks the
    tokens to track (the stream folds ``valid3d`` and the dynamic classes in), the
    :class:`SensorMotion` since the previous frame and ``dt`` (s, 0 on the first frame).
    """

    def reset(self) -> None: ...

    def update(self, tokens: Tokens, egomotion: SensorMotion, dt: float) -> TokenTracks: ...


def _empty_tracks(k: int) -> TokenTracks:
    return TokenTracks(np.full(k, -1, np.int64), np.zeros(k, bool), np.zeros((k, 3)),
                       np.zeros(k), np.zeros(k), np.zeros(k, bool), np.zeros(k), np.zeros(k))


class KalmanTracker:
    """:class:`Tracker` adapter over :mod:`._tracker` (constant-acceleration Kalman filters,
    Mahalanobis gate, greedy assignment, egomotion moved into the state).

    ``has_velocity`` = the track is confirmed (``hits >= min_hits``); ``has_acceleration``
    = at least 3 measurements; ``acceleration`` = the tangential acceleration ``a·v/|v|``.
    """

    def __init__(self, params: _tracker.TrackerParams = _tracker.DEFAULT_TRACKER, *,
                 capacity: int = 16):
        _tracker.check_tracker_params(params)
        if not (isinstance(capacity, (int, np.integer)) and capacity >= 1):
            raise ValueError(f"capacity: expected an integer >= 1, got {capacity!r}")
        self.params = params
        self.capacity = int(capacity)
        self.reset()

    def reset(self) -> None:
        self._state = None

    def update(self, tokens: Tokens, egomotion: SensorMotion, dt: float) -> TokenTracks:
        dtype = np.float64 if jax.config.jax_enable_x64 else np.float32
        if self._state is None:
            self._state = _tracker.tracker_init(self.capacity, dtype)
        t = float(egomotion.time)
        self._state, out = _tracker.tracker_core(
            self.params, self._state, jnp.asarray(tokens.position_sensor, dtype),
            jnp.asarray(tokens.class_id), jnp.asarray(tokens.mask),
            jnp.asarray(t, dtype), jnp.asarray(egomotion.motion, dtype))
        o = jax.tree_util.tree_map(np.asarray, out)
        slot = o.det_track
        ok = slot >= 0
        s = np.clip(slot, 0, self.capacity - 1)
        hv = ok & o.confirmed[s]
        return TokenTracks(
            track_id=np.where(ok, o.det_id, -1).astype(np.int64), has_velocity=hv,
            velocity=np.where(hv[:, None], o.velocity[s], 0.0),
            speed=np.where(hv, o.speed[s], 0.0), direction=np.where(hv, o.direction[s], 0.0),
            has_acceleration=hv & (o.hits[s] >= 3),
            acceleration=np.where(hv & (o.hits[s] >= 3), o.acceleration_tangential[s], 0.0),
            age=np.where(ok, o.life_time[s], 0.0))


class SyntaxTracker:
    """:class:`Tracker` adapter over the thesis's same-token matcher (:mod:`._syntax`).

    ch.6 §II-B.3 by default (:data:`~._syntax.CH6_MATCHER`: same dynamic class,
    ``0.035 < distance < 0.15`` m; ch.5 Alg.2 with :data:`~._syntax.CH5_MATCHER`). A token
    matched to a previous one inherits its id, otherwise it gets a new one; the matcher is
    not one-to-one, so two tokens may share an id (as the thesis's tables allow).
    """

    def __init__(self, matcher: _syntax.MatcherParams = _syntax.CH6_MATCHER, *,
                 compensation: str = "proper", select: str = "nearest"):
        _syntax.check_params(matcher)
        _syntax.check_options(compensation, select)
        self.matcher, self.compensation, self.select = matcher, compensation, select
        self.reset()

    def reset(self) -> None:
        self._state = None
        self._ids = None
        self._age0 = None
        self._next = 0

    def update(self, tokens: Tokens, egomotion: SensorMotion, dt: float) -> TokenTracks:
        dtype = np.float64 if jax.config.jax_enable_x64 else np.float32
        k = int(np.shape(tokens.mask)[0])
        if self._state is None or self._state.mask.shape[0] != k:
            self._state = _syntax.syntax_init(k, dtype)
            self._ids = np.full(k, -1, np.int64)
            self._age0 = np.zeros(k)
        t = float(egomotion.time)
        self._state, res = _syntax.syntax_core(
            self.matcher, self._state, jnp.asarray(tokens.position_sensor, dtype),
            jnp.asarray(tokens.class_id), jnp.asarray(tokens.hist_peak, dtype),
            jnp.asarray(tokens.mask), jnp.asarray(t, dtype),
            jnp.asarray(egomotion.motion, dtype), compensation=self.compensation,
            select=self.select)
        r = jax.tree_util.tree_map(np.asarray, res)
        mask = np.asarray(tokens.mask)
        j = np.clip(r.match, 0, k - 1)
        matched = mask & (r.match >= 0)
        ids = np.where(matched, self._ids[j], -1)
        born = mask & ~matched
        ids[born] = self._next + np.arange(int(born.sum()))
        self._next += int(born.sum())
        age0 = np.where(matched, self._age0[j], t)
        self._ids, self._age0 = ids, age0
        return TokenTracks(track_id=ids.astype(np.int64), has_velocity=r.has_velocity & mask,
                           velocity=r.velocity, speed=r.speed, direction=r.direction,
                           has_acceleration=r.has_acceleration & mask,
                           acceleration=r.acceleration,
                           age=np.where(mask, t - age0, 0.0))


def make_tracker(kind) -> Tracker | None:
    """``"kalman"`` (default), ``"syntax"``, ``"none"``/None, or a :class:`Tracker`."""
    if kind is None or kind == "none":
        return None
    if kind == "kalman":
        return KalmanTracker()
    if kind == "syntax":
        return SyntaxTracker()
    if hasattr(kind, "update") and hasattr(kind, "reset"):
        return kind
    raise ValueError(f"tracker: expected one of {TRACKERS} or an object with update() and "
                     f"reset(), got {kind!r}")


# --------------------------------------------------------------------- synthetic source


class SyntheticSequence(Sequence[Frame]):
    """Frames of a synthetic :class:`~._scene.Scene` rendered at ``times`` (lazily).

    Args:
        scene: one :class:`~._scene.Scene`. times: (N,) s, strictly increasing.
        intrinsics: :class:`~._io.Intrinsics` (its width/height give the image size).
        key: PRNG key for the simulated detector and depth noise (default key 0).
        detector: :class:`~._scene.DetectorModel` of :meth:`detections`.
        fp_classes: false-positive classes. max_fp: false-positive slots.
        depth_rel_std, depth_dropout: :func:`~._scene.depth_noise` (0 = clean depth).
        max_range: m.

    ``groundtruth`` is the camera trajectory (:class:`~._io.Trajectory`), so
    ``egomotion="groundtruth"`` gives the exact sensor motion.
    """

    def __init__(self, scene: Scene, times, intrinsics: Intrinsics, *, key=None,
                 detector: DetectorModel = DEFAULT_DETECTOR, fp_classes=(0,),
                 max_fp: int = 4, depth_rel_std: float = 0.0, depth_dropout: float = 0.0,
                 max_range: float = 10.0):
        check_scene(scene)
        self.camera, self.height, self.width = _camera(intrinsics)
        ts = np.asarray(times, dtype=float).reshape(-1)
        if ts.size == 0 or not np.all(np.isfinite(ts)) or np.any(np.diff(ts) <= 0):
            raise ValueError("times: expected a non-empty, strictly increasing 1-D array of "
                             "seconds")
        if not isinstance(detector, DetectorModel):
            raise TypeError(f"detector: expected a DetectorModel, got "
                            f"{type(detector).__name__}")
        for name, v in (("depth_rel_std", depth_rel_std), ("depth_dropout", depth_dropout)):
            if not (math.isfinite(v) and 0 <= v <= 1):
                raise ValueError(f"{name}: expected a number in [0, 1], got {v!r}")
        self.scene, self.intrinsics, self.timestamps = scene, intrinsics, ts
        self.key = jax.random.key(0) if key is None else key
        self.detector, self.max_fp = detector, int(max_fp)
        self.fp_classes = jnp.asarray(np.asarray(fp_classes, np.int32).reshape(-1))
        self.depth_rel_std, self.depth_dropout = float(depth_rel_std), float(depth_dropout)
        self.max_range = float(max_range)
        self._cache = (None, None)

    def __len__(self) -> int:
        return len(self.timestamps)

    def rendered(self, i: int):
        """The :class:`~._scene.Rendered` frame ``i`` (cached for the last index)."""
        n = len(self)
        if not isinstance(i, (int, np.integer)) or not -n <= i < n:
            raise IndexError(f"frame index {i!r} out of range for {n} frames")
        i = int(i) % n
        if self._cache[0] != i:
            dtype = self.scene.path_t.dtype
            out = render_core(self.scene, jnp.asarray(self.timestamps[i], dtype),
                              jnp.asarray(self.camera, dtype),
                              jnp.asarray(self.max_range, dtype), height=self.height,
                              width=self.width)
            self._cache = (i, jax.tree_util.tree_map(np.asarray, out))
        return self._cache[1]

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self[j] for j in range(*i.indices(len(self)))]
        r = self.rendered(i)
        depth = r.depth
        if self.depth_rel_std > 0 or self.depth_dropout > 0:
            k = jax.random.fold_in(jax.random.fold_in(self.key, 1), int(i) % len(self))
            depth = np.asarray(depth_noise(k, jnp.asarray(depth), self.depth_rel_std,
                                           self.depth_dropout))
        return Frame(rgb=np.ascontiguousarray(r.rgb), depth=depth.astype(np.float32),
                     timestamp=float(self.timestamps[int(i) % len(self)]))

    def truth(self, i: int):
        """Ground truth (:class:`~._scene.Truth`, numpy) of frame ``i``."""
        return self.rendered(i).truth

    def detections(self, i: int):
        """Simulated detections ``(boxes, scores, classes, mask)`` numpy of frame ``i``."""
        k = jax.random.fold_in(jax.random.fold_in(self.key, 0), int(i) % len(self))
        truth = jax.tree_util.tree_map(jnp.asarray, self.truth(i))
        det = detections_core(k, truth, self.detector, self.fp_classes, max_fp=self.max_fp)
        d = jax.tree_util.tree_map(np.asarray, det)
        return d.boxes, d.scores, d.classes, d.mask

    def write_mot_truth(self, path: PathLike, *, min_pixels: int = 20,
                        max_frames: int | None = None) -> pathlib.Path:
        """Ground truth as MOTChallenge rows: every labelled instance with at least
        ``min_pixels`` visible pixels (frame and id 1-based, visible box, conf 1, centre in
        sensor axes), for :func:`~._metrics.evaluate_mot` against ``run_sequence(mot_out=)``.
        """
        from ._metrics import write_mot

        rows = []
        n = len(self) if max_frames is None else min(len(self), int(max_frames))
        for i in range(n):
            tr = self.truth(i)
            for k in np.flatnonzero(tr.exists & tr.visible & (tr.class_id >= 0)
                                    & (tr.n_pixels >= min_pixels)):
                x0, y0, x1, y1 = tr.box[k]
                rows.append((i + 1, k + 1, x0, y0, x1 - x0, y1 - y0, 1.0, *tr.center_sensor[k]))
        a = np.asarray(rows, dtype=float).reshape(-1, 10)
        write_mot(path, a[:, 0].astype(int), a[:, 1].astype(int), a[:, 2:6], conf=a[:, 6],
                  xyz=a[:, 7:10])
        return pathlib.Path(path)

    @property
    def groundtruth(self) -> Trajectory:
        poses = np.stack([np.asarray(self.truth(i).sensor_pose) for i in range(len(self))])
        return Trajectory(self.timestamps.copy(), poses)


# ------------------------------------------------------------------------ egomotion


def _to_sensor(T_cam):
    """A pose change in camera axes -> sensor axes (``S T Sᵀ``)."""
    out = np.eye(4)
    out[:3, :3] = _S @ T_cam[:3, :3] @ _S.T
    out[:3, 3] = _S @ T_cam[:3, 3]
    return out


def _interpolate(traj: Trajectory, t: float):
    """Camera-to-world pose at time ``t`` by SE(3) interpolation, None outside the range."""
    ts = traj.timestamps
    if t < ts[0] - 1e-9 or t > ts[-1] + 1e-9:
        return None
    k = int(np.clip(np.searchsorted(ts, t, side="right") - 1, 0, len(ts) - 1))
    if k == len(ts) - 1 or abs(t - ts[k]) < 1e-12:
        return traj.poses[k]
    a = (t - ts[k]) / (ts[k + 1] - ts[k])
    rel = np.linalg.inv(traj.poses[k]) @ traj.poses[k + 1]
    xi = np.asarray(_se3_log(jnp.asarray(rel)))
    return traj.poses[k] @ np.asarray(_se3_exp(jnp.asarray(a * xi)))


class _Ego:
    """Per-frame camera pose change from the chosen egomotion source."""

    def __init__(self, spec, source, intrinsics):
        self.kind, self.traj, self.poses = "none", None, None
        self.intrinsics = intrinsics
        if spec is None or (isinstance(spec, str) and spec == "none"):
            return
        if isinstance(spec, str) and spec == "odometry":
            if not isinstance(intrinsics, Intrinsics):
                raise ValueError("egomotion='odometry' needs an Intrinsics with the image size")
            self.kind = "odometry"
            return
        if isinstance(spec, str) and spec == "groundtruth":
            traj = getattr(source, "groundtruth", None)
            if traj is None:
                raise ValueError("egomotion='groundtruth': the source has no ground-truth "
                                 "trajectory (TUM groundtruth.txt / Redwood trajectory.log)")
            self.kind, self.traj = "trajectory", traj
            return
        if isinstance(spec, Trajectory):
            self.kind, self.traj = "trajectory", spec
            return
        if isinstance(spec, (str, os.PathLike)):
            self.kind, self.traj = "trajectory", read_tum_trajectory(spec)
            return
        P = np.asarray(spec, dtype=float)
        if P.ndim == 3 and P.shape[1:] == (4, 4):
            self.kind, self.poses = "poses", check_poses(P, "egomotion")
            return
        raise ValueError(f"egomotion: expected one of {EGOMOTION_SOURCES}, a Trajectory, a "
                         f"TUM trajectory file or (N, 4, 4) camera-to-world poses, got "
                         f"{type(spec).__name__}")

    def pose(self, i, t):
        if self.kind == "trajectory":
            return _interpolate(self.traj, t)
        if self.kind == "poses":
            if i >= len(self.poses):
                raise ValueError(f"egomotion: {len(self.poses)} poses for more frames "
                                 f"(frame {i})")
            return self.poses[i]
        return None

    def change(self, i, prev, cur, prev_pose, cur_pose):
        """Camera-axes pose change ``T_prev⁻¹ T_cur`` (identity, ok=False when unknown)."""
        if self.kind == "none" or prev is None:
            return np.eye(4), self.kind == "none" or prev is None
        if self.kind == "odometry":
            r = relative_pose(prev, cur, self.intrinsics)
            return r.pose, bool(r.success)
        if prev_pose is None or cur_pose is None:
            return np.eye(4), False
        return np.linalg.inv(prev_pose) @ cur_pose, True


def _sensor_motion(T_cam, time, dt, ok) -> SensorMotion:
    M = _to_sensor(T_cam)
    if dt > 0:
        xi = np.asarray(_se3_log(jnp.asarray(M))) / dt
    else:
        xi = np.zeros(6)
    return SensorMotion(float(time), float(dt), M, xi[:3].copy(), xi[3:].copy(), bool(ok))


# ----------------------------------------------------------------------- per frame


def _normalise_detections(det):
    """Detections / (boxes, scores, classes[, mask]) -> numpy arrays and names list."""
    if isinstance(det, Detections):
        b, s, c = det.boxes, det.scores, det.classes
        m = np.ones(len(s), bool)
    else:
        try:
            parts = tuple(det)
        except TypeError:
            raise TypeError(f"detections: expected Detections or (boxes, scores, classes[, "
                            f"mask]), got {type(det).__name__}") from None
        if len(parts) not in (3, 4):
            raise ValueError(f"detections: expected 3 or 4 arrays, got {len(parts)}")
        b, s, c = (np.asarray(p) for p in parts[:3])
        m = np.asarray(parts[3], bool) if len(parts) == 4 else np.ones(len(s), bool)
    b = np.asarray(b, dtype=float).reshape(-1, 4)
    s = np.asarray(s, dtype=float).reshape(-1)
    c = np.asarray(c).reshape(-1).astype(np.int64)
    m = np.asarray(m, bool).reshape(-1)
    keep = np.flatnonzero(m)
    order = keep[np.argsort(-s[keep], kind="stable")]
    return b[order], s[order], c[order]


def frame_tokens(frame: Frame, intrinsics, detections, *, window: float = DEFAULT_WINDOW,
                 capacity: int | None = None) -> Tokens:
    """Lexical analysis of one frame from its detections (best ``capacity`` kept).

    Args:
        frame: :class:`~._io.Frame`. intrinsics: (fx, fy, cx, cy) or Intrinsics.
        detections: :class:`~._detector.Detections` or ``(boxes, scores, classes[, mask])``.
        window: central window fraction (ch.6: 0.2). capacity: pad to this many tokens.

    Returns:
        :class:`~._lexical.Tokens`.
    """
    check_frame(frame)
    b, s, c = _normalise_detections(detections)
    if capacity is not None:
        b, s, c = b[:capacity], s[:capacity], c[:capacity]
    return lexical_analysis(frame.depth, frame.rgb, b, s, c, intrinsics, window=window,
                            capacity=capacity)


def _vec(x, nd=6):
    return [round(float(v), nd) for v in np.asarray(x).reshape(-1)]


def _hkey(h):
    return f"{float(h):g}"


def token_records(tokens: Tokens, names, *, time: float = 0.0, tracks: TokenTracks | None = None,
                  prediction=None, horizons=(), predicted=None) -> list[dict]:
    """JSON-ready dicts of the masked tokens of one frame (see the module docstring).

    Args:
        tokens: :class:`~._lexical.Tokens`. names: class names by index.
        time: s since the stream start (the tokens' life time, ch.6).
        tracks: :class:`TokenTracks` or None (no tracking fields).
        prediction: :class:`~._prediction.Prediction` of the tokens, with ``horizons``.
        predicted: (K,) bool, tokens whose forecast is reported (has a velocity).
    """
    t = jax.tree_util.tree_map(np.asarray, tokens)
    out = []
    for k in np.flatnonzero(t.mask):
        c = int(t.class_id[k])
        name = names[c] if 0 <= c < len(names) else f"class_{c}"
        u, v = float(t.center[k, 0]), float(t.center[k, 1])
        w, h = float(t.width[k]), float(t.height[k])
        ok3 = bool(t.valid3d[k])
        rec = {
            "class": name, "class_id": c, "probability": round(float(t.prob[k]), 6),
            "box": _vec([u - w / 2, v - h / 2, u + w / 2, v + h / 2], 3),
            "center": _vec([u, v], 3), "width": round(w, 3), "height": round(h, 3),
            "position": _vec(t.position[k]) if ok3 else None,
            "position_sensor": _vec(t.position_sensor[k]) if ok3 else None,
            "n_valid": int(t.n_valid[k]), "hist_peak": int(t.hist_peak[k]),
            "hist_sum": int(t.hist_sum[k]), "life_time": round(float(time), 6),
            "dynamic": name in _syntax.DYNAMIC_NAMES, "alive": name in _syntax.ALIVE_NAMES,
        }
        if tracks is not None:
            tid = int(tracks.track_id[k])
            hv = bool(tracks.has_velocity[k])
            rec.update({
                "id": tid if tid >= 0 else None,
                "track_age": round(float(tracks.age[k]), 6) if tid >= 0 else None,
                "velocity": _vec(tracks.velocity[k]) if hv else None,
                "speed": round(float(tracks.speed[k]), 6) if hv else None,
                "direction": round(float(tracks.direction[k]), 6) if hv else None,
                "acceleration": round(float(tracks.acceleration[k]), 6)
                if bool(tracks.has_acceleration[k]) else None,
            })
        if prediction is not None:
            p = prediction
            show = bool(predicted[k]) if predicted is not None else True
            rec["predictions"] = ({_hkey(hh): _vec(p.future[k, i]) for i, hh in
                                   enumerate(horizons)} if show else None)
            col = {"0": bool(p.collision_now[k])}
            col.update({_hkey(hh): bool(p.collision[k, i]) for i, hh in enumerate(horizons)})
            rec["collision"] = col
            rec["alert"] = bool(p.alert[k])
        out.append(rec)
    return out


def _truth_records(truth, names) -> list[dict]:
    tr = jax.tree_util.tree_map(np.asarray, truth)
    out = []
    for k in np.flatnonzero(tr.exists & tr.visible):
        c = int(tr.class_id[k])
        out.append({"id": int(k), "class": None if c < 0 else (names[c] if c < len(names)
                                                             else f"class_{c}"),
                    "class_id": c, "box": _vec(tr.box[k], 3), "n_pixels": int(tr.n_pixels[k]),
                    "center": _vec(tr.center[k]), "center_sensor": _vec(tr.center_sensor[k]),
                    "surface_center": _vec(tr.surface_center[k]),
                    "velocity_sensor": _vec(tr.velocity_sensor[k])})
    return out


# ----------------------------------------------------------------------- sequences


class StreamSummary(NamedTuple):
    """What :func:`run_sequence` did."""

    n_frames: int
    n_tokens: int  # tokens written
    n_tracked: int  # tokens with a track id
    n_alerts: int  # frames with a stop (alert)
    seconds: float  # wall time of the loop
    out: pathlib.Path | None  # the JSON lines file
    video: pathlib.Path | None = None  # the video (or its PNG frames folder), if asked
    skipped: tuple = ()  # indices of the frames skipped as unreadable or invalid


def _intrinsics_for(source, intrinsics, first: Frame):
    h, w = first.depth.shape
    if isinstance(intrinsics, Intrinsics):
        return intrinsics
    if intrinsics is not None:
        k = np.asarray(intrinsics, dtype=float).reshape(-1)
        if k.shape != (4,) or not np.all(np.isfinite(k)) or k[0] <= 0 or k[1] <= 0:
            raise ValueError(f"intrinsics: expected 4 numbers FX FY CX CY with FX, FY > 0, "
                             f"got {intrinsics!r}")
        return Intrinsics(*(float(v) for v in k), int(w), int(h))
    own = getattr(source, "intrinsics", None)
    if isinstance(own, Intrinsics):
        return own
    if isinstance(source, RGBDSequence):
        if source.layout == "redwood":
            base = Intrinsics.preset("redwood")
        else:
            where = str(source.rgb_paths[0]) if source.rgb_paths else ""
            fr = next((f"tum_fr{d}" for d in "123" if f"freiburg{d}" in where), None)
            if fr is None:
                raise ValueError("intrinsics: not known for this TUM folder (no 'freiburg1/2/3' "
                                 "in its path); pass --intrinsics FX FY CX CY")
            base = Intrinsics.preset(fr)
        if (base.width, base.height) != (w, h):
            raise ValueError(f"intrinsics: the {source.layout} preset is for "
                             f"{base.width}x{base.height} images, the frames are {w}x{h}; "
                             "pass --intrinsics")
        return base
    raise ValueError("intrinsics: required for a list of frames (fx, fy, cx, cy)")


def _detector_for(model, cfg, names, conf):
    if model is None:
        return None
    if hasattr(model, "detect"):
        return model
    p = pathlib.Path(model)
    if not p.is_file():
        raise FileNotFoundError(2, "no such ONNX model file", str(p))
    return YoloDetector(p, cfg=cfg, names=names, conf_threshold=conf)


def iter_sequence(source, model=None, *, intrinsics=None, layout: str = "auto",
                  detections=None, cfg=None, names=None, conf: float = 0.25,
                  window: float = DEFAULT_WINDOW, capacity: int = DEFAULT_CAPACITY,
                  tracker="kalman", egomotion=None, horizons=_prediction.DEFAULT_HORIZONS,
                  prediction_params: _prediction.PredictionParams = (
                      _prediction.DEFAULT_PREDICTION),
                  max_frames: int | None = None, with_truth: bool = False,
                  progress: bool = False, on_error: str = "skip",
                  skipped: list | None = None) -> Iterator[dict]:
    """The per-frame records of a sequence, one dict per frame (see :func:`run_sequence`).

    ``on_error="skip"``: a frame after the first that cannot be read or is invalid (corrupt
    or missing image, size mismatch) is reported on stderr and skipped (its index appended
    to ``skipped`` if given); ``"raise"``: the error propagates."""
    if on_error not in ("skip", "raise"):
        raise ValueError(f"on_error: expected 'skip' or 'raise', got {on_error!r}")
    if isinstance(source, (str, os.PathLike)):
        source = open_rgbd(source, layout)
    try:
        n_total = len(source)
    except TypeError:
        raise TypeError(f"source: expected a folder, an RGBDSequence, a SyntheticSequence or a "
                        f"sequence of Frame, got {type(source).__name__}") from None
    if n_total == 0:
        raise ValueError("source: no frames")
    if not (isinstance(capacity, (int, np.integer)) and capacity >= 1):
        raise ValueError(f"capacity: expected an integer >= 1, got {capacity!r}")
    if not (math.isfinite(window) and 0 < window <= 1):
        raise ValueError(f"window: expected a fraction in (0, 1], got {window!r}")
    if max_frames is not None:
        if not (isinstance(max_frames, (int, np.integer)) and max_frames >= 1):
            raise ValueError(f"max_frames: expected an integer >= 1, got {max_frames!r}")
        n_total = min(n_total, int(max_frames))
    hz = _prediction.check_horizons(horizons)
    detector = _detector_for(model, cfg, names, conf)
    if detector is None and detections is None and not hasattr(source, "detections"):
        raise ValueError("model: a detector model (ONNX path or YoloDetector) or supplied "
                         "detections are needed")
    class_names = (detector.names if detector is not None else
                   load_names(names) if names is not None else list(_syntax.COCO_NAMES))
    trk = make_tracker(tracker)
    if trk is not None:
        trk.reset()
    first = source[0]
    check_frame(first, "source[0]")
    intr = _intrinsics_for(source, intrinsics, first)
    ego = _Ego(egomotion, source, intr)
    dynamic_table = np.array([n in _syntax.DYNAMIC_NAMES for n in class_names] + [False])

    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=n_total, desc="deepspatial", unit="frame")
    prev, prev_pose, t_start, t_prev = None, None, None, None
    try:
        for i in range(n_total):
            try:
                frame = first if i == 0 else source[i]
                check_frame(frame, f"source[{i}]")
            except (ValueError, OSError) as e:  # corrupt / missing image, size mismatch
                if on_error == "raise" or i == 0:
                    raise
                print(f"deepspatial: skipping frame {i}: {type(e).__name__}: {e}",
                      file=sys.stderr)
                if skipped is not None:
                    skipped.append(i)
                if bar is not None:
                    bar.update(1)
                continue
            ts = float(frame.timestamp)
            if t_start is None:
                t_start = ts
            elif ts <= t_prev:
                raise ValueError(f"source[{i}].timestamp {ts!r} does not exceed the previous "
                                 f"frame's {t_prev!r}")
            t_rel = ts - t_start
            dt = 0.0 if t_prev is None else ts - t_prev
            pose = ego.pose(i, ts)
            T_cam, ok = ego.change(i, prev, frame, prev_pose, pose)
            motion = _sensor_motion(T_cam, t_rel, dt, ok)

            if detections is not None:
                det = detections(i, frame) if callable(detections) else detections[i]
            elif detector is not None:
                det = detector.detect(frame.rgb)
            else:
                det = source.detections(i)
            tok = frame_tokens(frame, intr, det, window=window, capacity=int(capacity))

            tracks = pred = predicted = None
            if trk is not None:
                cls = np.asarray(tok.class_id)
                dyn = dynamic_table[np.clip(cls, 0, len(class_names))]
                dyn = np.where((cls >= 0) & (cls < len(class_names)), dyn, False)
                track_mask = np.asarray(tok.mask) & np.asarray(tok.valid3d) & dyn
                tracks = trk.update(tok._replace(mask=jnp.asarray(track_mask)), motion, dt)
                predicted = tracks.has_velocity & track_mask
                pred = _prediction.predict(
                    np.asarray(tok.position_sensor), np.where(predicted, tracks.speed, 0.0),
                    np.where(predicted, tracks.acceleration, 0.0),
                    np.where(predicted, tracks.direction, 0.0), mask=track_mask,
                    linear=motion.linear, angular=motion.angular, horizons=hz,
                    params=prediction_params)
                pred = jax.tree_util.tree_map(np.asarray, pred)
            recs = token_records(tok, class_names, time=t_rel, tracks=tracks, prediction=pred,
                                 horizons=hz, predicted=predicted)
            record = {
                "frame": i, "time": round(t_rel, 6), "timestamp": ts,
                "source": (str(source.rgb_paths[i]) if isinstance(source, RGBDSequence)
                           else None),
                "sensor": {"linear": _vec(motion.linear), "angular": _vec(motion.angular),
                           "motion_ok": motion.ok},
                "n_tokens": len(recs),
                "record": bool(pred.record) if pred is not None else None,
                "stop": bool(pred.stop) if pred is not None else None,
                "tokens": recs,
            }
            if pred is not None:
                record["sensor"]["predictions"] = {_hkey(h): _vec(pred.sensor_future[j])
                                                   for j, h in enumerate(hz)}
            if with_truth and hasattr(source, "truth"):
                record["truth"] = _truth_records(source.truth(i), class_names)
            yield record
            prev, prev_pose, t_prev = frame, pose, ts
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()


def run_sequence(source, model=None, *, out_jsonl: PathLike | None = None,
                 intrinsics=None, layout: str = "auto", detections=None, cfg=None, names=None,
                 conf: float = 0.25, window: float = DEFAULT_WINDOW,
                 capacity: int = DEFAULT_CAPACITY, tracker="kalman", egomotion=None,
                 horizons=_prediction.DEFAULT_HORIZONS,
                 prediction_params: _prediction.PredictionParams = _prediction.DEFAULT_PREDICTION,
                 max_frames: int | None = None, with_truth: bool = False,
                 progress: bool = True, mot_out: PathLike | None = None,
                 video: PathLike | None = None, video_fps: float | None = None,
                 on_error: str = "skip") -> StreamSummary:
    """Runs the DeepSpatial pipeline over a sequence and writes one JSON line per frame.

    Args:
        source: an RGB-D folder (TUM or Redwood, ``layout``), an
            :class:`~._io.RGBDSequence`, a :class:`SyntheticSequence` or a list of
            :class:`~._io.Frame`.
        model: ONNX detector path or a :class:`~._detector.YoloDetector`; None with
            ``detections`` given, or for a :class:`SyntheticSequence` (simulated detector).
        out_jsonl: output file (None: nothing written; records are then only counted).
        intrinsics: (fx, fy, cx, cy) or :class:`~._io.Intrinsics`; default the layout's
            preset (Redwood: 525/525/319.5/239.5; TUM: by the freiburg1/2/3 in the path).
        detections: a sequence of per-frame detections or ``f(i, frame)`` returning them
            (:class:`~._detector.Detections` or ``(boxes, scores, classes[, mask])``).
        cfg, names, conf: detector cfg, class names, confidence threshold.
        window: central window of the lexical 3D centre. capacity: tokens per frame.
        tracker: ``"kalman"`` | ``"syntax"`` | ``"none"`` | a :class:`Tracker`.
        egomotion: None/``"none"`` | ``"groundtruth"`` | ``"odometry"`` | a
            :class:`~._io.Trajectory` | a TUM trajectory path | (N, 4, 4) poses.
        horizons: prediction horizons in s (ch.6: 1, 3, 5).
        prediction_params: :class:`~._prediction.PredictionParams`.
        max_frames: stop after this many frames. with_truth: add ground truth records
            (synthetic sources). progress: tqdm bar on stderr.
        mot_out: also write the tracked tokens as MOTChallenge rows (frame and id 1-based,
            box, score, sensor-frame position).
        video: also write a video of the run (``.mp4``, codec ``mp4v``; PNG frames in
            ``<stem>_frames/`` when the codec is missing): each frame's image with the
            tokens beside the Fig. 4-5 style top view (:mod:`._video`).
        video_fps: its frame rate (default: from the timestamps, else 10).
        on_error: ``"skip"`` (default): a corrupt or invalid frame after the first is
            reported on stderr and skipped (:attr:`StreamSummary.skipped`); ``"raise"``.

    Returns:
        :class:`StreamSummary`.

    Raises:
        FileNotFoundError: folder, images or model missing. ValueError: unreadable model or
        images, size mismatch, bad arguments.
    """
    t0 = _time.perf_counter()
    out = None if out_jsonl is None else pathlib.Path(out_jsonl)
    fh = None
    n_frames = n_tokens = n_tracked = n_alerts = 0
    mot_rows = []
    vw = None
    if video is not None:
        from ._video import VideoWriter, compose

        if isinstance(source, (str, os.PathLike)):
            source = open_rgbd(source, layout)  # opened once: the video re-reads frames
        vw = VideoWriter(video, 10.0 if video_fps is None else float(video_fps))
    t_first = None
    skipped: list[int] = []
    it = iter_sequence(source, model, intrinsics=intrinsics, layout=layout,
                       detections=detections, cfg=cfg, names=names, conf=conf, window=window,
                       capacity=capacity, tracker=tracker, egomotion=egomotion,
                       horizons=horizons, prediction_params=prediction_params,
                       max_frames=max_frames, with_truth=with_truth, progress=progress,
                       on_error=on_error, skipped=skipped)
    try:
        for rec in it:
            if fh is None and out is not None:
                out.parent.mkdir(parents=True, exist_ok=True)
                fh = out.open("w", encoding="utf-8")
            if fh is not None:
                fh.write(json.dumps(rec, allow_nan=False) + "\n")
            if vw is not None:
                if video_fps is None and rec["frame"] == 1 and rec["time"] > 0:
                    vw.fps = 1.0 / rec["time"]  # from the first interval, before opening
                if rec["frame"] == 0:
                    t_first = compose(source[0].rgb, rec)  # held until the rate is known
                else:
                    if t_first is not None:
                        vw.write(t_first)
                        t_first = None
                    vw.write(compose(source[rec["frame"]].rgb, rec))
            n_frames += 1
            n_tokens += rec["n_tokens"]
            n_alerts += int(bool(rec["stop"]))
            for tk in rec["tokens"]:
                if tk.get("id") is not None:
                    n_tracked += 1
                    x0, y0, x1, y1 = tk["box"]
                    xyz = tk["position_sensor"] or [-1.0, -1.0, -1.0]
                    mot_rows.append((rec["frame"] + 1, tk["id"] + 1, x0, y0, x1 - x0, y1 - y0,
                                     tk["probability"], *xyz))
        if vw is not None and t_first is not None:  # a one-frame run
            vw.write(t_first)
    finally:
        if fh is not None:
            fh.close()
        if vw is not None:
            vw.close()
    if mot_out is not None:
        from ._metrics import write_mot

        a = np.asarray(mot_rows, dtype=float).reshape(-1, 10)
        write_mot(mot_out, a[:, 0].astype(int), a[:, 1].astype(int), a[:, 2:6], conf=a[:, 6],
                  xyz=a[:, 7:10])
    return StreamSummary(n_frames, n_tokens, n_tracked, n_alerts,
                         _time.perf_counter() - t0, out, None if vw is None else vw.path,
                         tuple(skipped))


def read_jsonl(path: PathLike) -> list[dict]:
    """Reads the records written by :func:`run_sequence`."""
    p = pathlib.Path(path)
    if not p.is_file():
        raise FileNotFoundError(2, "no such JSON lines file", str(p))
    out = []
    try:
        text = p.read_bytes().decode("utf-8")
    except UnicodeDecodeError as e:
        raise ValueError(f"{p}: not UTF-8 text (byte {e.start}: {e.reason})") from None
    for k, line in enumerate(text.splitlines(), 1):
        if line.strip():
            try:
                out.append(json.loads(line))
            except (json.JSONDecodeError, RecursionError) as e:  # RecursionError: nesting
                raise ValueError(f"{p}:{k}: not a JSON line ({type(e).__name__}: "
                                 f"{str(e)[:80]})") from None
    return out
