"""Run the reference MOT tools on MOTChallenge files; prints JSON (the oracle values that
tests/spatial/test_hota.py and test_mot_events.py transcribe, and the peer timings of
``benchmarks/spatial_bench.py --parts mot``).

Both tools need NumPy < 1.24 (TrackEval uses ``np.float``, py-motmetrics 1.4.0
``np.asfarray``), so this script runs in its own environment and imports nothing of ds_jax::

    python -m venv /tmp/te && /tmp/te/bin/pip install "numpy<1.24" scipy pandas motmetrics==1.4.0
    git clone https://github.com/JonathonLuiten/TrackEval /tmp/trackeval   # tested at 12c8791

    # HOTA / CLEAR of TrackEval's MOTChallenge2DBox loader (BENCHMARK MOT15: no preprocessing
    # but the removal of gt rows with conf 0), one or more sequences NAME:GT:HYP:LENGTH:
    /tmp/te/bin/python benchmarks/mot_oracles.py trackeval --trackeval /tmp/trackeval \
        TUD-Campus:gt.txt:test.txt:71
    # TrackEval's HOTA on 3D points (columns 8-10), similarity max(0, 1 - d / D0):
    /tmp/te/bin/python benchmarks/mot_oracles.py trackeval3d --trackeval /tmp/trackeval GT HYP D0
    # py-motmetrics 1.4.0 (metrics, --events CSV without RAW rows, --time REPEATS):
    /tmp/te/bin/python benchmarks/mot_oracles.py motmetrics GT HYP [--distance iou|euclidean]
        [--threshold 0.5] [--frames N] [--max-switch-time F] [--events OUT.csv]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import shutil
import sys
import tempfile
import time

import numpy as np

FIELDS = ("HOTA", "DetA", "AssA", "LocA", "DetRe", "DetPr", "AssRe", "AssPr")
MM_METRICS = ("num_frames", "mota", "motp", "idf1", "idp", "idr", "idtp", "idfp", "idfn",
              "num_switches", "num_false_positives", "num_misses", "num_matches",
              "num_detections", "num_objects", "num_predictions", "num_unique_objects",
              "mostly_tracked", "partially_tracked", "mostly_lost", "num_fragmentations",
              "precision", "recall", "num_transfer", "num_ascend", "num_migrate")


def load(path):
    """MOT rows as a (n, 10) float array (missing columns -1)."""
    rows = []
    for line in open(path):
        t = line.split("#")[0].replace(",", " ").split()
        if t:
            v = [float(x) for x in t][:10]
            rows.append(v + [-1.0] * (10 - len(v)))
    return np.array(rows, float).reshape(-1, 10)


def run_trackeval(args):
    sys.path.insert(0, args.trackeval)
    with contextlib.redirect_stdout(sys.stderr):  # it prints missing optional packages
        import trackeval

    root = tempfile.mkdtemp()
    gtf, trf = os.path.join(root, "gt"), os.path.join(root, "trk")
    os.makedirs(os.path.join(trf, "T", "data"))
    info = {}
    for spec in args.seqs:
        name, gt, hyp, n = spec.rsplit(":", 3)
        os.makedirs(os.path.join(gtf, name, "gt"))
        shutil.copy(gt, os.path.join(gtf, name, "gt", "gt.txt"))
        shutil.copy(hyp, os.path.join(trf, "T", "data", name + ".txt"))
        info[name] = int(n)
    quiet = {"PRINT_CONFIG": False}
    ev = trackeval.Evaluator({**trackeval.Evaluator.get_default_eval_config(),
                              "USE_PARALLEL": False, "PRINT_RESULTS": False,
                              "TIME_PROGRESS": False, "OUTPUT_SUMMARY": False,
                              "OUTPUT_DETAILED": False, "PLOT_CURVES": False, **quiet})
    ds = trackeval.datasets.MotChallenge2DBox({
        **trackeval.datasets.MotChallenge2DBox.get_default_dataset_config(), **quiet,
        "GT_FOLDER": gtf, "TRACKERS_FOLDER": trf, "BENCHMARK": "MOT15",
        "SKIP_SPLIT_FOL": True, "SEQ_INFO": info, "TRACKERS_TO_EVAL": ["T"]})
    metrics = [trackeval.metrics.HOTA(), trackeval.metrics.CLEAR({"THRESHOLD": 0.5, **quiet})]
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(sys.stderr):  # its progress lines
        res, _ = ev.evaluate([ds], metrics)
    out = {"seconds": time.perf_counter() - t0}
    for seq, v in res["MotChallenge2DBox"]["T"].items():
        h, c = v["pedestrian"]["HOTA"], v["pedestrian"]["CLEAR"]
        out[seq] = {k.lower(): float(np.mean(h[k])) for k in FIELDS}
        out[seq]["tp"] = [int(x) for x in h["HOTA_TP"]]
        out[seq].update({k: float(c[k]) for k in ("MOTA", "MODA", "CLR_TP", "CLR_FN",
                                                   "CLR_FP", "IDSW")})
    shutil.rmtree(root, ignore_errors=True)
    return out


def run_trackeval3d(args):
    sys.path.insert(0, args.trackeval)
    with contextlib.redirect_stdout(sys.stderr):
        from trackeval.metrics import HOTA

    g, h, d0 = load(args.gt), load(args.hyp), float(args.d0)
    gu = {v: k for k, v in enumerate(sorted(set(g[:, 1])))}
    hu = {v: k for k, v in enumerate(sorted(set(h[:, 1])))}
    data = {"gt_ids": [], "tracker_ids": [], "similarity_scores": [], "num_gt_dets": len(g),
            "num_tracker_dets": len(h), "num_gt_ids": len(gu), "num_tracker_ids": len(hu)}
    for f in sorted(set(g[:, 0]) | set(h[:, 0])):
        a, b = g[g[:, 0] == f], h[h[:, 0] == f]
        data["gt_ids"].append(np.array([gu[v] for v in a[:, 1]], int))
        data["tracker_ids"].append(np.array([hu[v] for v in b[:, 1]], int))
        d = np.sqrt(((a[:, None, 7:10] - b[None, :, 7:10]) ** 2).sum(-1))
        data["similarity_scores"].append(np.maximum(0.0, 1.0 - d / d0))
    r = HOTA().eval_sequence(data)
    return {k.lower(): float(np.mean(r[k])) for k in FIELDS}


def run_motmetrics(args):
    import motmetrics as mm

    g, h = load(args.gt), load(args.hyp)
    frames = sorted(set(g[:, 0].astype(int)) | set(h[:, 0].astype(int)))
    if args.frames is not None:
        frames = sorted(set(frames) | set(range(1, args.frames + 1)))

    def evaluate():
        acc = mm.MOTAccumulator(auto_id=False, max_switch_time=args.max_switch_time)
        for f in frames:
            gr, hr = g[g[:, 0] == f], h[h[:, 0] == f]
            if args.distance == "iou":
                d = mm.distances.iou_matrix(gr[:, 2:6], hr[:, 2:6], max_iou=1 - args.threshold)
            else:
                d = np.sqrt(mm.distances.norm2squared_matrix(gr[:, 7:10], hr[:, 7:10],
                                                             max_d2=args.threshold ** 2))
            acc.update(gr[:, 1].astype(int), hr[:, 1].astype(int), d, frameid=f)
        return acc, mm.metrics.create().compute(acc, metrics=list(MM_METRICS), name="seq")

    times = []
    for _ in range(max(args.time, 1)):
        t0 = time.perf_counter()
        acc, s = evaluate()
        times.append(time.perf_counter() - t0)
    out = {}
    for k in MM_METRICS:
        v = float(s[k].iloc[0])
        out[k] = repr(v) if not math.isfinite(v) else v
    out["seconds"] = min(times)
    if args.events:
        ev = acc.events.reset_index()
        ev[ev.Type != "RAW"].to_csv(args.events, index=False)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="tool", required=True)
    p = sub.add_parser("trackeval")
    p.add_argument("--trackeval", required=True, help="TrackEval source folder")
    p.add_argument("seqs", nargs="+", metavar="NAME:GT:HYP:LENGTH")
    p = sub.add_parser("trackeval3d")
    p.add_argument("--trackeval", required=True)
    p.add_argument("gt")
    p.add_argument("hyp")
    p.add_argument("d0", type=float)
    p = sub.add_parser("motmetrics")
    p.add_argument("gt")
    p.add_argument("hyp")
    p.add_argument("--distance", choices=("iou", "euclidean"), default="iou")
    p.add_argument("--threshold", type=float, default=0.5)
    p.add_argument("--frames", type=int, default=None)
    p.add_argument("--max-switch-time", type=float, default=math.inf)
    p.add_argument("--events", default=None)
    p.add_argument("--time", type=int, default=1, help="repeats; the fastest is reported")
    args = ap.parse_args(argv)
    fn = {"trackeval": run_trackeval, "trackeval3d": run_trackeval3d,
          "motmetrics": run_motmetrics}[args.tool]
    print(json.dumps(fn(args), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
