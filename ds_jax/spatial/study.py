"""The DeepSpatial study (thesis ch.5-6) for ``ds-jax reproduce``.

Parts (each cached as JSON under ``outdir/spatial/``, written atomically; a rerun with the
same settings reuses finished parts; the batch is cached scene by scene):

* ``scene_<i>`` (four-digit scene index): a synthetic scene with ground truth — people walking past a moving sensor
  (the robot drives a gentle random arc, each walker crosses the robot's path ahead of it at
  a random time, angle and speed), depth ray cast (:func:`~._scene.render`), detections from
  the ground truth with box noise, misses and false positives
  (:class:`~._stream.SyntheticSequence`). Every scene runs through the stream four times:
  {our :class:`~._stream.KalmanTracker`, the thesis matcher
  :class:`~._stream.SyntaxTracker` (ch.6 §II-B.3, :data:`~._syntax.CH6_MATCHER`)} ×
  {egomotion compensation on (``egomotion="groundtruth"``), off (``"none"``)}. Scored
  against the ground truth: MOTA and IDF1 (:func:`~._metrics.mot_metrics`, IoU ≥ 0.5 on
  boxes), the velocity error (``|v_xy - v_true_xy|`` of every token with a velocity matched
  to a ground-truth person, velocity over the ground in sensor axes), ch.5 Table 2's share
  of tokens without velocity (:func:`~._metrics.tokens_without_velocity`) and tokens/s, and
  ch.5's anticipation (:func:`~._prediction.anticipation`: distance to the sensor when a
  collision was first predicted for a person who later came within 0.5 m).
* ``office``: the ch.6 §IV application example — the robot on a repeated office circuit
  (:func:`~._scene.office_circuit`, 0.2 m/s), people crossing its path; our pipeline with
  ground-truth egomotion and the §IV rules; Table II regenerated (predicted collisions at
  0/1/3/5 s with the distance token future ↔ robot prediction, token future ↔ robot real
  position, robot speed and object speed), and a top view like Figs. 4-5.
* ``odometry``: the ch.6 §III egomotion errors (RGB-D visual odometry, ``cv2.Odometry``, on
  the rendered office frames vs the ground-truth sensor velocity).

``spatial_study(outdir, quick)`` returns ``(markdown, rows)`` with rows
``(quantity, thesis, ds_jax, note)`` for the report's headline table.
"""

from __future__ import annotations

import math
import pathlib
import time

import numpy as np

from .._util import atomic_savefig
from .._util import cached_json as _cached
from ..stats import mean_interval

#: Thesis numbers (ch.5 §4 Table 2 and Accuracy and Precision; ch.6 §III-C, §IV Table II).
THESIS = {
    "no_velocity_pct": 4.835, "tokens_per_s": 3.684,
    "anticipation_m": 0.8479, "anticipation_min_m": 0.3443, "anticipation_max_m": 2.77,
    "ego_linear": 0.04, "ego_angular": 0.06,
    # horizon: (count, dist robot prediction avg/min/max, dist robot real avg/min/max,
    #           robot speed avg/min/max, object speed avg/min/max)
    "table2": {
        0: (1, (0.476, 0.476, 0.476), (0.476, 0.476, 0.476), (0.211, 0.211, 0.211),
            (0.391, 0.391, 0.391)),
        1: (17, (0.222, 0.038, 0.487), (0.304, 0.037, 1.040), (0.189, 0.123, 0.231),
            (0.901, 0.301, 1.366)),
        3: (26, (0.338, 0.026, 0.497), (0.705, 0.188, 1.163), (0.174, 0.093, 0.254),
            (0.461, 0.014, 0.951)),
        5: (16, (0.298, 0.149, 0.499), (0.852, 0.300, 1.501), (0.181, 0.094, 0.232),
            (0.469, -0.017, 1.226)),
    },
}

TRACKERS = ("kalman", "syntax")
EGO = {"on": "groundtruth", "off": "none"}
LABEL = {"kalman": "ours (Kalman)", "syntax": "thesis matcher (ch.6)"}
SHORT = {"kalman": "ours", "syntax": "thesis\nmatcher"}  # figure tick labels
HORIZONS = (1.0, 3.0, 5.0)
HOTA_D0 = 1.0  # [m] 3D HOTA: similarity max(0, 1 - d / HOTA_D0) of token and person positions
_S = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # camera -> sensor


# ----------------------------------------------------------------------------- setup


def settings(quick: bool) -> dict:
    """Every number the study uses (the cache key)."""
    return {
        "n_scenes": 3 if quick else 24, "duration_s": 5.0 if quick else 20.0,
        "fps": 10.0, "width": 160 if quick else 320, "height": 120 if quick else 240,
        "n_people": 3, "capacity": 8, "speed_range": (0.5, 1.5),
        "detector": {"miss_rate": 0.1, "fp_rate": 0.2, "box_noise_px": 1.0},
        "depth_rel_std": 0.01, "iou": 0.5, "min_pixels": 20, "max_range": 8.0,
        "office_laps": 1 if quick else 3, "office_fps": 4.0 if quick else 10.0,
        "office_length": 3.0 if quick else 5.0, "office_width": 1.5 if quick else 3.0,
        "office_people": 4 if quick else 30,
        "odometry_frames": 30 if quick else 300,
    }


def crossing_scene(seed: int, cfg: dict):
    """People walking past a moving sensor (host numpy, seeded)."""
    from ._scene import Walker, make_scene, robot_path, robot_pose, walk_path

    rng = np.random.default_rng(seed)
    dur = cfg["duration_s"]
    times = np.array([0.0, dur / 3, 2 * dur / 3])
    v = rng.uniform(0.15, 0.3, 3)
    w = rng.uniform(-0.25, 0.25, 3)
    rp = robot_path(times, v, w)
    base = make_scene([], robot=rp, capacity=1, n_segments=3)
    walkers = []
    for i in range(cfg["n_people"]):
        tc = rng.uniform(0.25, 0.75) * dur
        pose = np.asarray(robot_pose(base, tc)[0])
        ahead = rng.uniform(1.5, 4.0)
        lateral = rng.uniform(-0.3, 0.3)
        c, s = math.cos(pose[2]), math.sin(pose[2])
        p = pose[:2] + ahead * np.array([c, s]) + lateral * np.array([-s, c])
        ang = pose[2] + rng.choice([1, -1]) * rng.uniform(math.radians(40), math.radians(140))
        d = np.array([math.cos(ang), math.sin(ang)])
        sp = rng.uniform(*cfg["speed_range"])
        L = 6.0
        path = walk_path(np.stack([p - L * d, p + L * d]), sp, t0=tc - L / sp, n_segments=3)
        walkers.append(Walker(path, color=tuple(rng.uniform(0.1, 0.9, 3))))
    return make_scene(walkers, robot=rp, capacity=cfg["n_people"], n_segments=3)


def office_scene(cfg: dict):
    """ch.6 §IV: the robot on a repeated office circuit, people crossing its path."""
    from ._scene import Walker, make_scene, office_circuit, robot_path, robot_pose, walk_path

    rng = np.random.default_rng(1234)
    prof = office_circuit(cfg["office_length"], cfg["office_width"], speed=0.2,
                          laps=cfg["office_laps"], t0=0.0)
    rp = robot_path(*prof, pose0=(1.5, 1.5, 0.0))
    base = make_scene([], robot=rp, capacity=1, n_segments=3)
    t_end = float(prof[0][-1])
    walkers = []
    n = cfg["office_people"]
    for i in range(n):
        tc = (i + 0.5 + rng.uniform(-0.25, 0.25)) / n * t_end
        pose = np.asarray(robot_pose(base, tc)[0])
        c, s = math.cos(pose[2]), math.sin(pose[2])
        ahead = rng.uniform(0.6, 1.8)
        p = pose[:2] + ahead * np.array([c, s]) + rng.uniform(-0.2, 0.2) * np.array([-s, c])
        # half cross the path, half walk towards the robot (ch.6 Fig. 14)
        if i % 2 == 0:
            ang = pose[2] + rng.choice([1, -1]) * rng.uniform(math.radians(60), math.radians(120))
        else:
            ang = pose[2] + math.pi + rng.uniform(-0.4, 0.4)
        d = np.array([math.cos(ang), math.sin(ang)])
        sp = rng.uniform(0.3, 1.3)
        L = 5.0
        path = walk_path(np.stack([p - L * d, p + L * d]), sp, t0=tc - L / sp, n_segments=3)
        walkers.append(Walker(path, color=tuple(rng.uniform(0.1, 0.9, 3))))
    room = ((0.0, 0.0, 0.0), (cfg["office_length"] + 3.0, cfg["office_width"] + 3.0, 3.0))
    return make_scene(walkers, robot=rp, capacity=n, n_segments=3, room=room), t_end


def _sequence(scene, times, cfg, seed):
    import jax

    from ._scene import DetectorModel, default_intrinsics
    from ._stream import SyntheticSequence

    d = cfg["detector"]
    det = DetectorModel()._replace(miss_rate=d["miss_rate"], fp_rate=d["fp_rate"],
                                   box_noise_px=d["box_noise_px"])
    return SyntheticSequence(scene, times, default_intrinsics(cfg["width"], cfg["height"]),
                             key=jax.random.key(seed), detector=det,
                             depth_rel_std=cfg["depth_rel_std"], max_range=10.0)


def _tracker(kind):
    from ._stream import KalmanTracker, SyntaxTracker
    from ._syntax import CH6_MATCHER

    return KalmanTracker() if kind == "kalman" else SyntaxTracker(CH6_MATCHER)


def _records(seq, kind, ego, cfg):
    from ._stream import iter_sequence

    return list(iter_sequence(seq, tracker=_tracker(kind), egomotion=ego, with_truth=True,
                              capacity=cfg["capacity"], horizons=HORIZONS))


# ----------------------------------------------------------------------------- scoring


def _iou(a, b):
    """IoU of x0, y0, x1, y1 boxes ``a (n, 4)``, ``b (m, 4)`` -> (n, m)."""
    a, b = np.asarray(a, float).reshape(-1, 4), np.asarray(b, float).reshape(-1, 4)
    x0 = np.maximum(a[:, None, 0], b[None, :, 0])
    y0 = np.maximum(a[:, None, 1], b[None, :, 1])
    x1 = np.minimum(a[:, None, 2], b[None, :, 2])
    y1 = np.minimum(a[:, None, 3], b[None, :, 3])
    inter = np.clip(x1 - x0, 0, None) * np.clip(y1 - y0, 0, None)
    area = lambda r: (r[:, 2] - r[:, 0]) * (r[:, 3] - r[:, 1])
    union = area(a)[:, None] + area(b)[None, :] - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)


def _gt_of(rec, cfg):
    """Ground-truth people of one frame record that count (visible, in range)."""
    out = []
    for g in rec.get("truth", []):
        if g["class_id"] != 0 or g["n_pixels"] < cfg["min_pixels"]:
            continue
        if np.hypot(*g["center_sensor"][:2]) > cfg["max_range"]:
            continue
        out.append(g)
    return out


def score(records, cfg) -> dict:
    """MOT metrics, velocity error, ch.5 measures and anticipation of one run."""
    from scipy.optimize import linear_sum_assignment

    from ._metrics import mot_metrics, tokens_without_velocity
    from ._prediction import anticipation

    gf, gi, gb, hf, hi, hb = [], [], [], [], [], []
    g3, h3 = [], []  # (frame, id, x, y, z) in sensor axes, for HOTA in 3D
    verr, has_v = [], []
    vtok = []  # (frame, token index, velocity error): for the common-token comparison
    per_obj = {}  # gt id -> lists (alert, distance, predicted distance)
    n_dyn = 0
    for r in records:
        f = r["frame"] + 1
        gts = _gt_of(r, cfg)
        for g in gts:
            x0, y0, x1, y1 = g["box"]
            gf.append(f), gi.append(g["id"] + 1), gb.append((x0, y0, x1 - x0, y1 - y0))
            g3.append((f, g["id"] + 1, *g["center_sensor"]))
        idx = [j for j, t in enumerate(r["tokens"]) if t.get("id") is not None]
        toks = [r["tokens"][j] for j in idx]
        for t in r["tokens"]:
            if t["dynamic"] and t["position_sensor"] is not None:
                n_dyn += 1
                has_v.append(t.get("velocity") is not None)
        seen = set()
        for t in toks:
            if (f, t["id"]) in seen:  # the thesis matcher may give two tokens one id
                continue
            seen.add((f, t["id"]))
            x0, y0, x1, y1 = t["box"]
            hf.append(f), hi.append(t["id"]), hb.append((x0, y0, x1 - x0, y1 - y0))
            if t.get("position_sensor") is not None:
                h3.append((f, t["id"], *t["position_sensor"]))
        if gts and toks:
            iou = _iou([t["box"] for t in toks], [g["box"] for g in gts])
            rows, cols = linear_sum_assignment(-iou)
            for a, b in zip(rows, cols):
                if iou[a, b] < cfg["iou"]:
                    continue
                t, g = toks[a], gts[b]
                if t.get("velocity") is not None:
                    verr.append(float(np.hypot(*(np.subtract(t["velocity"][:2],
                                                             g["velocity_sensor"][:2])))))
                    vtok.append((r["frame"], idx[a], verr[-1]))
                col = t.get("collision") or {}
                alert = bool(t.get("alert", False)) or any(col.get(str(k), False)
                                                          for k in ("1", "3", "5"))
                per_obj.setdefault(g["id"], []).append(
                    (r["frame"], alert, float(np.hypot(*g["center_sensor"][:2]))))
    if not gf:
        raise ValueError("scene without ground truth in view")
    hb_arr = np.asarray(hb, float).reshape(-1, 4)
    s = mot_metrics(gf, gi, np.asarray(gb, float), hf or [0], hi or [0],
                    hb_arr if hf else np.zeros((1, 4)), distance="iou", threshold=cfg["iou"]) \
        if hf else None
    g3, h3 = np.asarray(g3, float).reshape(-1, 5), np.asarray(h3, float).reshape(-1, 5)
    s3 = mot_metrics(g3[:, 0], g3[:, 1], g3[:, 2:], h3[:, 0], h3[:, 1], h3[:, 2:],
                     distance="euclidean", threshold=HOTA_D0)
    duration = records[-1]["time"] - records[0]["time"] + 1.0 / cfg["fps"]
    antic = []
    for rows in per_obj.values():
        dist = np.array([x[2] for x in rows])
        if dist.min() > 0.5 + 0.25:  # the person never came near the sensor
            continue
        a = anticipation(np.array([x[1] for x in rows]), dist)
        if bool(a.found):
            antic.append(float(a.distance))
    return {
        "mota": float(s.mota) if s else -1.0, "idf1": float(s.idf1) if s else 0.0,
        "switches": int(s.num_switches) if s else 0,
        "hota3d": float(s3.hota), "deta3d": float(s3.deta), "assa3d": float(s3.assa),
        "vel_err": float(np.mean(verr)) if verr else float("nan"), "n_vel": len(verr),
        "no_velocity_pct": 100 * tokens_without_velocity(np.array(has_v)) if has_v
        else float("nan"),
        "tokens_per_s": n_dyn / duration, "anticipation": antic, "vel_tokens": vtok,
    }


def common_velocity_error(a: dict, b: dict) -> tuple[float, float, int]:
    """Mean velocity errors of two runs of the SAME detections (two trackers) over the
    tokens to which BOTH gave a velocity matched to the same ground truth: ``(a, b, n)``.

    Each run's own ``vel_err`` averages over its own tokens, and the sets differ: the ch.6
    matcher gives a velocity only to tokens that moved 0.035-0.15 m since the previous frame
    (a speed gate of 0.35-1.5 m/s at 10 Hz) and our tracker to every confirmed track, so the
    two means are over different (and differently hard) tokens."""
    ea = {(f, j): e for f, j, e in a["vel_tokens"]}
    eb = {(f, j): e for f, j, e in b["vel_tokens"]}
    common = sorted(set(ea) & set(eb))
    if not common:
        return float("nan"), float("nan"), 0
    return (float(np.mean([ea[c] for c in common])), float(np.mean([eb[c] for c in common])),
            len(common))


def _fmt(mci, digits=3, unit=""):
    m, lo, hi = mci
    if not math.isfinite(m):
        return "n/a"
    if not math.isfinite(lo):
        return f"{m:.{digits}f}{unit}"
    return f"{m:.{digits}f}{unit} [{lo:.{digits}f}, {hi:.{digits}f}]"


# ----------------------------------------------------------------------------- parts


def batch(folder, cfg, progress=True):
    out = []
    for i in range(cfg["n_scenes"]):
        def compute(i=i):
            sc = crossing_scene(1000 + i, cfg)
            times = np.arange(int(cfg["duration_s"] * cfg["fps"])) / cfg["fps"]
            seq = _sequence(sc, times, cfg, 2000 + i)
            res = {}
            for kind in TRACKERS:
                for comp, ego in EGO.items():
                    res[f"{kind}_{comp}"] = score(_records(seq, kind, ego, cfg), cfg)
            for comp in EGO:
                ka, kb = res[f"kalman_{comp}"], res[f"syntax_{comp}"]
                ea, eb, nc = common_velocity_error(ka, kb)
                ka["vel_err_common"], kb["vel_err_common"] = ea, eb
                ka["n_vel_common"] = kb["n_vel_common"] = nc
            for r in res.values():
                r.pop("vel_tokens", None)
            return res
        t0 = time.perf_counter()
        # "v": 2 = with the common-token velocity errors, 3 = with HOTA in 3D (older caches
        # are recomputed)
        out.append(_cached(folder, f"scene_{i:04d}", {"cfg": cfg, "i": i, "v": 3}, compute))
        if progress:
            print(f"[spatial] scene {i + 1}/{cfg['n_scenes']} {time.perf_counter() - t0:.1f}s",
                  flush=True)
    return out


def _to_world(pose_cw, p_sensor):
    """Sensor-frame point -> world (camera-to-world pose, camera axes)."""
    p_cam = _S.T @ np.asarray(p_sensor, float)
    return pose_cw[:3, :3] @ p_cam + pose_cw[:3, 3]


def office(folder, cfg):
    """ch.6 §IV: Table II events and a top-view snapshot."""
    def compute():
        from ._scene import camera_pose

        sc, t_end = office_scene(cfg)
        times = np.arange(int(t_end * cfg["office_fps"])) / cfg["office_fps"]
        seq = _sequence(sc, times, cfg, 77)
        recs = _records(seq, "kalman", "groundtruth", cfg)
        events = []
        n_record = n_stop = 0
        for r in recs:
            n_record += bool(r["record"])
            n_stop += bool(r["stop"])
            pose = np.asarray(seq.truth(r["frame"]).sensor_pose)
            lin = float(np.hypot(*r["sensor"]["linear"][:2]))
            for t in r["tokens"]:
                col = t.get("collision")
                if not col or t["position_sensor"] is None:
                    continue
                hit = [h for h in ("0", "1", "3", "5") if col.get(h)]
                if not hit:
                    continue
                h = hit[0]
                p_tok = (np.asarray(t["position_sensor"]) if h == "0" or not t["predictions"]
                         else np.asarray(t["predictions"][h]))
                p_rob = (np.zeros(3) if h == "0"
                         else np.asarray(r["sensor"]["predictions"][h]))
                d_pred = float(np.hypot(*(p_tok - p_rob)[:2]))
                real = np.asarray(camera_pose(sc, r["time"] + float(h)))[:3, 3]
                d_real = float(np.hypot(*(_to_world(pose, p_tok) - real)[:2]))
                events.append({"frame": r["frame"], "horizon": int(h), "id": t["id"],
                               "d_pred": d_pred, "d_real": d_real, "robot_speed": lin,
                               "object_speed": t["speed"] if t["speed"] is not None else 0.0,
                               "alert": bool(t.get("alert"))})
        # top-view snapshot: the frame with most alerts
        best = max(recs, key=lambda r: sum(bool(t.get("alert")) for t in r["tokens"]))
        pose = np.asarray(seq.truth(best["frame"]).sensor_pose)
        snap = {"frame": best["frame"], "time": best["time"], "robot": pose[:3, 3][:2],
                "heading": math.atan2(pose[1, 2], pose[0, 2]), "tokens": [],
                "robot_future": [_to_world(pose, best["sensor"]["predictions"][k])[:2]
                                 for k in ("1", "3", "5")]}
        for t in best["tokens"]:
            if t["position_sensor"] is None:
                continue
            snap["tokens"].append({
                "p": _to_world(pose, t["position_sensor"])[:2],
                "future": [_to_world(pose, t["predictions"][k])[:2] for k in ("1", "3", "5")]
                if t.get("predictions") else [], "alert": bool(t.get("alert"))})
        robot_xy = [np.asarray(seq.truth(i).sensor_pose)[:2, 3] for i in
                    range(0, len(seq), max(1, len(seq) // 200))]
        walk = []
        for i in range(0, len(seq), max(1, len(seq) // 200)):
            tr = seq.truth(i)
            walk.append(np.asarray(tr.position_world)[: cfg["office_people"], :2])
        antic = score(recs, {**cfg, "fps": cfg["office_fps"]})["anticipation"]
        return {"events": events, "n_frames": len(recs), "anticipation": antic, "duration_s": float(times[-1]),
                "n_record": n_record, "n_stop": n_stop, "snapshot": snap,
                "robot_xy": robot_xy, "walkers_xy": np.stack(walk, 1)}
    return _cached(folder, "office", {"cfg": cfg, "part": "office"}, compute)


def odometry(folder, cfg):
    """ch.6 §III: visual-odometry velocity errors vs the ground truth."""
    def compute():
        from ._stream import iter_sequence

        sc, t_end = office_scene(cfg)
        n = min(int(t_end * cfg["office_fps"]), cfg["odometry_frames"])
        times = np.arange(n) / cfg["office_fps"]
        seq = _sequence(sc, times, cfg, 78)
        el, ea = [], []
        for r in iter_sequence(seq, tracker="none", egomotion="odometry",
                               capacity=cfg["capacity"]):
            if r["frame"] == 0 or not r["sensor"]["motion_ok"]:
                continue
            tr = seq.truth(r["frame"] - 1)  # the velocity held over the interval
            el.append(abs(np.linalg.norm(r["sensor"]["linear"])
                          - np.linalg.norm(np.asarray(tr.sensor_linear))))
            ea.append(abs(r["sensor"]["angular"][2] - float(np.asarray(tr.sensor_angular)[2])))
        return {"linear": el, "angular": ea}
    return _cached(folder, "odometry", {"cfg": cfg, "part": "odometry"}, compute)


# ----------------------------------------------------------------------------- figures


def plot_bars(summary, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(11, 3.4))
    for ax, (q, title) in zip(axes, (("mota", "MOTA"), ("idf1", "IDF1"),
                                     ("vel_err", "velocity error [m/s]"))):
        x = 0
        for kind in TRACKERS:
            for comp in EGO:
                m, lo, hi = summary[f"{kind}_{comp}"][q]
                err = [[m - lo], [hi - m]] if math.isfinite(lo) else None
                ax.bar(x, m, yerr=err, capsize=3,
                       color=("C0" if kind == "kalman" else "C3"),
                       alpha=1.0 if comp == "on" else 0.5)
                x += 1
        ax.set_xticks(range(4), [f"{SHORT[k]}\nego {c}" for k in TRACKERS for c in EGO],
                      fontsize=8)
        ax.set_title(title)
        ax.set_ylabel(title if "[" in title else f"{title} [1]")
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def plot_top_view(res, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 5))
    r = np.asarray(res["robot_xy"])
    ax.plot(r[:, 0], r[:, 1], "k-", lw=1, label="robot circuit")
    w = np.asarray(res["walkers_xy"])
    for k in range(w.shape[0]):
        ax.plot(w[k, :, 0], w[k, :, 1], "-", color="0.7", lw=0.7)
    s = res["snapshot"]
    x, y = s["robot"]
    ax.arrow(x, y, 0.4 * math.cos(s["heading"]), 0.4 * math.sin(s["heading"]), width=0.03,
             color="k")
    rf = np.asarray(s["robot_future"])
    ax.plot(rf[:, 0], rf[:, 1], "ks", ms=4, mfc="none", label="robot at 1/3/5 s")
    for t in s["tokens"]:
        c = "r" if t["alert"] else "C0"
        ax.plot(*t["p"], "o", color=c)
        if t["future"]:
            f = np.asarray(t["future"])
            ax.annotate("", xy=f[0], xytext=t["p"], arrowprops={"arrowstyle": "->", "color": c})
            ax.plot(f[:, 0], f[:, 1], "x", color=c)
            for k, lab in enumerate(("1", "3", "5")):
                ax.text(f[k, 0], f[k, 1], f" {lab}s", fontsize=7, color=c)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]"), ax.set_ylabel("y [m]")
    ax.set_title(f"office circuit, t = {s['time']:.1f} s (red: alert)")
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=110)
    plt.close(fig)


# ----------------------------------------------------------------------------- study


def summarise(scenes) -> dict:
    out = {}
    for key in scenes[0]:
        runs = [s[key] for s in scenes]
        out[key] = {q: mean_interval([r.get(q, float("nan")) for r in runs]) for q in
                    ("mota", "idf1", "hota3d", "deta3d", "assa3d", "vel_err",
                     "vel_err_common", "no_velocity_pct", "tokens_per_s")}
        out[key]["anticipation"] = [a for r in runs for a in r["anticipation"]]
    # paired differences ours - thesis
    for comp in EGO:
        for q in ("mota", "idf1", "hota3d", "vel_err", "vel_err_common"):
            d = [s[f"kalman_{comp}"].get(q, float("nan"))
                 - s[f"syntax_{comp}"].get(q, float("nan")) for s in scenes]
            d = [x for x in d if math.isfinite(x)]
            out[f"diff_{comp}_{q}"] = mean_interval(d)
    return out


def table2(events) -> dict:
    out = {}
    for h in (0, 1, 3, 5):
        ev = [e for e in events if e["horizon"] == h]
        row = {"count": len(ev)}
        for q in ("d_pred", "d_real", "robot_speed", "object_speed"):
            v = np.array([e[q] for e in ev], float)
            row[q] = (float(v.mean()), float(v.min()), float(v.max())) if v.size else None
        out[h] = row
    return out


def shared_yolov3_tiny():
    """``(cfg, weights)`` paths of the real YOLOv3-tiny in
    ``$DS_JAX_SHARED/data/models/yolov3-tiny/`` (default ``DS_JAX_SHARED``: ``shared/``
    beside the repository, ``../shared`` from its root), or None when they are absent."""
    import os

    root = os.environ.get("DS_JAX_SHARED")
    root = pathlib.Path(root) if root else pathlib.Path(__file__).resolve().parents[3] / "shared"
    d = root / "data" / "models" / "yolov3-tiny"
    cfg, weights = d / "yolov3-tiny.cfg", d / "yolov3-tiny.weights"
    return (cfg, weights) if cfg.is_file() and weights.is_file() else None


def detector_rates(folder, quick: bool):
    """ch.6 §III-B detector rates: YOLOv3-tiny and YOLOv3 at 416 × 416 on this machine.

    YOLOv3-tiny runs with its real darknet weights when :func:`shared_yolov3_tiny` finds
    them; otherwise, and always for YOLOv3 (whose weights are not shipped anywhere this
    package can reach), the network is built from its published architecture
    (:func:`~ds_jax.spatial._darknet.yolov3_cfg`) with random parameters — the cost of a
    forward pass does not depend on the weights' values. Each is timed as ``YoloDetector.raw``
    (pre-processing of a 640 × 480 frame + onnxruntime), median of the repeats. Decoding
    and NMS are left out: their cost depends on how many boxes pass, which random weights
    would make meaningless (with the real YOLOv3-tiny weights the whole frame is timed in
    ``benchmarks/spatial_bench.py``)."""
    def compute():
        import tempfile

        from ._darknet import darknet_to_onnx, yolov3_cfg
        from ._detector import YoloDetector

        frame = np.random.default_rng(0).integers(0, 256, (480, 640, 3), np.uint8)
        out = {"machine": _machine()}
        with tempfile.TemporaryDirectory() as tmp:
            for key, tiny, reps in (("tiny", True, 10 if quick else 30),
                                    ("full", False, 3 if quick else 10)):
                path = pathlib.Path(tmp) / f"{key}.onnx"
                if tiny and real is not None:
                    cfg_text = real[0].read_text(encoding="utf-8")
                    darknet_to_onnx(cfg_text, str(real[1]), path)
                else:
                    cfg_text = yolov3_cfg(tiny)
                    darknet_to_onnx(cfg_text, None, path, random_seed=0)
                det = YoloDetector(path, cfg=cfg_text, providers=["CPUExecutionProvider"])
                det.raw(frame)  # warm-up
                ts = []
                for _ in range(reps):
                    t = time.perf_counter()
                    det.raw(frame)
                    ts.append(time.perf_counter() - t)
                out[key] = {"median_s": float(np.median(ts)), "repeats": reps,
                            "weights": "real" if tiny and real is not None else "random"}
                path.unlink()
        return out

    real = shared_yolov3_tiny()
    return _cached(folder, "detector_rates", {"part": "detector_rates", "quick": quick,
                                              "tiny_weights": "random" if real is None
                                              else "real"}, compute)


def _machine() -> str:
    from .._util import cpu_model, usable_cpus

    return f"{cpu_model()}, {usable_cpus()} usable cores"


def spatial_study(outdir, quick: bool = False, progress: bool = True):
    """Runs the DeepSpatial study; returns ``(markdown, rows)`` (see the module docstring)."""
    outdir = pathlib.Path(outdir)
    folder = outdir / "spatial"
    folder.mkdir(parents=True, exist_ok=True)
    cfg = settings(bool(quick))
    t0 = time.perf_counter()
    scenes = batch(folder, cfg, progress)
    summ = summarise(scenes)
    off = office(folder, cfg)
    odo = odometry(folder, cfg)
    plot_bars(summ, folder / "mot_bars.png")
    plot_top_view(off, folder / "office_top_view.png")
    t2 = table2(off["events"])
    rates = detector_rates(folder, bool(quick))
    n = cfg["n_scenes"]

    md = ["## DeepSpatial (ch.5-6)", "",
          (f"Synthetic scenes: {n} × {cfg['duration_s']:.0f} s at {cfg['fps']:.0f} Hz, "
          f"{cfg['width']}×{cfg['height']} px, {cfg['n_people']} people crossing ahead of a "
          f"moving robot; detector: miss {cfg['detector']['miss_rate']}, "
          f"{cfg['detector']['fp_rate']} false positives/frame, box noise "
          f"{cfg['detector']['box_noise_px']} px; depth noise {cfg['depth_rel_std']:.0%}. "
          f"Means with 95 % intervals over scenes; MOTA/IDF1 on boxes at IoU ≥ {cfg['iou']}; "
          "HOTA (Luiten et al. 2021, TrackEval's definitions, mean over α = 0.05 … 0.95) in "
          "3D on the token positions against the people's centres in sensor axes, "
          f"similarity max(0, 1 − d / {HOTA_D0:g} m), with its detection (DetA) and "
          "association (AssA) parts."),
          "", ("| tracker | egomotion | MOTA | IDF1 | HOTA (3D) | DetA (3D) | AssA (3D) | "
          "velocity error [m/s] | velocity error, "
          "tokens both give a velocity [m/s] | tokens w/o velocity [%] | tokens/s |"),
          "|---|---|---|---|---|---|---|---|---|---|---|"]
    for kind in TRACKERS:
        for comp in EGO:
            s = summ[f"{kind}_{comp}"]
            md.append(f"| {LABEL[kind]} | {comp} | {_fmt(s['mota'])} | {_fmt(s['idf1'])} | "
                      f"{_fmt(s['hota3d'])} | {_fmt(s['deta3d'])} | {_fmt(s['assa3d'])} | "
                      f"{_fmt(s['vel_err'])} | {_fmt(s['vel_err_common'])} | "
                      f"{_fmt(s['no_velocity_pct'], 2)} | {_fmt(s['tokens_per_s'], 2)} |")
    md += ["", ("Each tracker's own velocity error averages over the tokens it gives a "
                "velocity; the thesis matcher gives one only to tokens that moved 0.035-0.15 m "
                "since the previous frame (an implicit speed gate), so the fair comparison is "
                "the column over the tokens both give a velocity (same detections, same "
                "frames).")]
    md += ["", "Paired differences ours − thesis matcher (95 % intervals):", ""]
    for comp in EGO:
        md.append(f"* egomotion {comp}: ΔMOTA {_fmt(summ[f'diff_{comp}_mota'])}, "
                  f"ΔIDF1 {_fmt(summ[f'diff_{comp}_idf1'])}, "
                  f"ΔHOTA (3D) {_fmt(summ[f'diff_{comp}_hota3d'])}, Δvelocity error "
                  f"{_fmt(summ[f'diff_{comp}_vel_err'])} m/s (own tokens), "
                  f"{_fmt(summ[f'diff_{comp}_vel_err_common'])} m/s (common tokens)")
    md += ["", "![MOT bars](spatial/mot_bars.png)", "",
           (f"Office circuit (ch.6 §IV): {off['duration_s']:.0f} s, {off['n_frames']} frames, "
           f"{off['n_record']} frames recorded (rule 1), {off['n_stop']} stops (rule 2 "
           f"applied). Table II regenerated (avg / min / max):"), "",
           ("| horizon [s] | count (thesis) | d token↔robot prediction [m] | "
           "d token↔robot real [m] | robot speed [m/s] | object speed [m/s] |"),
           "|---|---|---|---|---|---|"]

    def trip(v):
        return "–" if v is None else f"{v[0]:.3f} / {v[1]:.3f} / {v[2]:.3f}"
    for h in (0, 1, 3, 5):
        r = t2[h]
        th = THESIS["table2"][h]
        md.append(f"| {h} | {r['count']} ({th[0]}) | {trip(r['d_pred'])} ({trip(th[1])}) | "
                  f"{trip(r['d_real'])} ({trip(th[2])}) | {trip(r['robot_speed'])} | "
                  f"{trip(r['object_speed'])} |")
    md += ["", "![office top view](spatial/office_top_view.png)", ""]
    lin, ang = mean_interval(odo["linear"]), mean_interval(odo["angular"])
    md.append(f"Visual odometry ({len(odo['linear'])} frame pairs): |Δv| {_fmt(lin, 3)} m/s, "
              f"|Δω| {_fmt(ang, 3)} rad/s.")
    hz = {k: 1.0 / rates[k]["median_s"] for k in ("tiny", "full")}
    wt = {k: ("its real weights (../shared/data)" if rates[k].get("weights") == "real" else
              "the published architecture with random weights") for k in ("tiny", "full")}
    md.append(f"Detector rates at 416 × 416 (pre-processing + onnxruntime, CPU provider, "
              f"{rates['machine']}): YOLOv3-tiny {hz['tiny']:.1f} Hz ({wt['tiny']}), YOLOv3 "
              f"{hz['full']:.2f} Hz ({wt['full']}) (thesis, Jetson Nano with darknet: 10 Hz "
              f"and 1.40 Hz).")
    md.append(f"\n_Study time {time.perf_counter() - t0:.0f} s._")

    ours, th = summ["kalman_on"], summ["syntax_on"]
    antic = ours["anticipation"] + off["anticipation"]
    rows = [
        ("tokens without velocity (ch.5 Table 2)", f"{THESIS['no_velocity_pct']} %",
         (f"{th['no_velocity_pct'][0]:.2f} % (thesis matcher), "
         f"{ours['no_velocity_pct'][0]:.2f} % (ours)"),
         (f"synthetic scenes, ego on. The share is set by the stream: every false positive "
          f"({cfg['detector']['fp_rate']} per frame here), first sighting and re-acquisition "
          f"after a miss ({cfg['detector']['miss_rate']:.0%} of detections) is a token "
          "without a velocity, and the thesis matcher gives none to a token that moved less "
          "than 0.035 m or more than 0.15 m since the previous frame (walkers at "
          f"{cfg['speed_range'][0]:g}-{cfg['speed_range'][1]:g} m/s, {cfg['fps']:.0f} Hz); "
          "the thesis's recorded stream is not reproduced")),
        ("tokens per second (ch.5 Table 2)", f"{THESIS['tokens_per_s']}",
         f"{ours['tokens_per_s'][0]:.2f}",
         (f"a count per second of the stream, set by its frame rate and the people in view: "
          f"here {cfg['fps']:.0f} Hz, {cfg['n_people']} people, "
          f"{cfg['detector']['fp_rate']} false positives per frame (the thesis's value comes "
          "from its recorded stream; this is not a speed)")),
        ("anticipation distance (ch.5 §4)", "84.79 cm (34.43 cm – 2.77 m)",
         (f"{100 * np.mean(antic):.1f} cm ({100 * np.min(antic):.1f} cm – "
          f"{np.max(antic):.2f} m), n={len(antic)}") if antic else "none found",
         (f"ours; crossing scenes + office circuit: {len(antic)} events, each one sample "
          f"of the walkers' speeds ({cfg['speed_range'][0]:g}-{cfg['speed_range'][1]:g} m/s) "
          "and approach angles, so a mean of few events is not the thesis's average over "
          "its recorded events")),
        ("MOTA ours vs thesis matcher (ego on)", "–",
         f"{ours['mota'][0]:.3f} vs {th['mota'][0]:.3f}", f"{n} scenes"),
        ("IDF1 ours vs thesis matcher (ego on)", "–",
         f"{ours['idf1'][0]:.3f} vs {th['idf1'][0]:.3f}", f"{n} scenes"),
        ("HOTA (3D) ours vs thesis matcher (ego on)", "–",
         f"{ours['hota3d'][0]:.3f} vs {th['hota3d'][0]:.3f}",
         f"{n} scenes; TrackEval's HOTA on 3D positions, similarity max(0, 1 − d / "
         f"{HOTA_D0:g} m)"),
        ("velocity error ours vs thesis (ego on/off)", "–",
         (f"{ours['vel_err'][0]:.3f} vs {th['vel_err'][0]:.3f} / "
         f"{summ['kalman_off']['vel_err'][0]:.3f} vs {summ['syntax_off']['vel_err'][0]:.3f}"
         " m/s"), "compensation on / off; each over its own tokens"),
        ("velocity error ours vs thesis, common tokens (ego on/off)", "–",
         (f"{ours['vel_err_common'][0]:.3f} vs {th['vel_err_common'][0]:.3f} / "
          f"{summ['kalman_off']['vel_err_common'][0]:.3f} vs "
          f"{summ['syntax_off']['vel_err_common'][0]:.3f} m/s"),
         "tokens both trackers give a velocity"),
        ("egomotion linear error (ch.6 §III)", "0.04 m/s", f"{lin[0]:.3f} m/s",
         (f"cv2 RGB-D odometry on {len(odo['linear'])} rendered frame pairs of the office "
          f"circuit (ray-cast pinhole frames, {cfg['depth_rel_std']:.0%} depth noise; the "
          "robot drives at 0.2 m/s and turns in place at the corners); the thesis's are real "
          "Kinect frames")),
        ("egomotion angular error (ch.6 §III)", "0.06 rad/s", f"{ang[0]:.3f} rad/s",
         "same frames as the row above (the thesis prints the unit as m/s)"),
    ]
    for h in (0, 1, 3, 5):
        r = t2[h]
        th2 = THESIS["table2"][h]
        rows.append((f"Table II predicted collisions at {h} s (count, d pred)",
                     f"{th2[0]}, {th2[1][0]:.3f} m",
                     f"{r['count']}, " + (f"{r['d_pred'][0]:.3f} m" if r["d_pred"] else "–"),
                     f"office circuit {off['duration_s']:.0f} s (thesis: 1 h)"))

        def avg(v):
            return f"{v[0]:.3f}" if v else "none"
        rows.append((f"Table II at {h} s: d real / robot speed / object speed (avg)",
                     f"{th2[2][0]:.3f} m / {th2[3][0]:.3f} / {th2[4][0]:.3f} m/s",
                     (f"{avg(r['d_real'])} m / {avg(r['robot_speed'])} / "
                      f"{avg(r['object_speed'])} m/s") if r["count"] else
                     "0 events at this horizon",
                     (f"the events of the row above: averages of few events in a "
                      f"{off['duration_s']:.0f} s circuit with {cfg['office_people']} people "
                      "(the thesis's: 1 h)")))
    for key, name, th in (("tiny", "YOLOv3-tiny", "10 Hz"), ("full", "YOLOv3", "1.40 Hz")):
        weights = ("real weights from ../shared/data" if rates[key].get("weights") == "real"
                   else "random weights (real ones not available here; a forward pass costs "
                        "the same)")
        rows.append((f"{name} rate (ch.6 §III-B)", th, f"{hz[key]:.2f} Hz",
                     (f"another machine: 416 × 416, pre-processing + onnxruntime on "
                      f"{rates['machine']} (thesis: Jetson Nano, darknet, whole frame); "
                      f"{weights}; decoding and NMS not timed")))
    return "\n".join(md), rows
