"""The edge path as the robot runs it: the edge CLI in an edge-only venv (issue 24).

Exports (in this process, with JAX) every thesis controller (product inference), the tank
confidence FIS and a 4-6-1 confidence net, each in float32 and, where the FP16 copy stays
within ``edge.FP16_BOUND`` of each output's range, in float16; then runs them through
``python -m ds_jax.edge run`` in a venv holding only numpy + onnxruntime + ds_jax_edge
(packaging/ds_jax_edge/make_venv.py), and the DeepSpatial pipeline through
``python -m ds_jax.edge spatial`` over a TUM folder of the real Kinect frame
(../shared/data, YOLOv3-tiny in float32 and float16). Peers in the same run: the JAX path
(``fuzzy.evaluate`` / ``nets.mlp_apply``, jitted, float32) on the same rows, and
``ds_jax.spatial.run_sequence`` (JAX lexical analysis and tracker, warm) over the same
folder. Errors are against the JAX path, in the outputs' own units and as a fraction of
their ranges.

Usage::

    python benchmarks/edge_bench.py            # CPU; writes section edge_bench:cpu
    python benchmarks/edge_bench.py --quick    # smoke run; writes nothing
    python benchmarks/edge_bench.py --edge-python /path/venv/bin/python   # another venv

On a device (a Jetson with ds_jax_edge installed) only the edge rows make sense; there
run ``python -m ds_jax.edge run/spatial`` directly (docs/edge.md).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from _common import (
    machine_summary,
    markdown_table,
    package_version,
    plain_table,
    utc_now,
    write_markdown_section,
)

KINECT = (525.0, 525.0, 319.5, 239.5)
SHARED = Path(os.environ.get("DS_JAX_SHARED", ROOT.parent / "shared"))


def _edge_venv(tmp: Path) -> Path:
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "make_venv", ROOT / "packaging" / "ds_jax_edge" / "make_venv.py")
    mv = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mv)
    return mv.make_venv(tmp / "venv")


def _edge(py: Path, *args) -> subprocess.CompletedProcess:
    r = subprocess.run([str(py), "-m", "ds_jax.edge", *map(str, args)], capture_output=True,
                       text=True, timeout=900, check=False, cwd=str(py.parent))
    if r.returncode != 0:
        raise RuntimeError(f"edge CLI {args[:2]} failed: {r.stderr[-2000:]}")
    return r


def _models(d: Path, n_rows: int):
    """name -> (float32 path, fp16 path or reason, x, JAX outputs, JAX rate, manifest)."""
    import jax

    from ds_jax import edge, fuzzy, nets
    from ds_jax.fuzzy import thesis
    from ds_jax.tank import confidence_engine

    rng = np.random.default_rng(0)
    out = {}

    def timed(f, x):
        f(x)  # compile
        best = float("inf")
        for _ in range(3):
            t0 = time.perf_counter()
            y = np.asarray(f(x))
            best = min(best, time.perf_counter() - t0)
        return y.astype(np.float64), x.shape[0] / best

    def add(name, export, jax_fn, ranges=None):
        p, _ = export(d / f"{name}.onnx")
        man = edge.read_manifest(edge.manifest_path(p))
        lo = np.array([v.min for v in man.inputs])
        hi = np.array([v.max for v in man.inputs])
        x = rng.uniform(lo, hi, (n_rows, lo.size)).astype(np.float32)
        y, rate = timed(jax_fn, x)
        try:
            p16 = edge.to_fp16(p, d / f"{name}_fp16.onnx")[0]
        except ValueError as e:
            p16 = str(e).split(": in float16 ")[-1][:120]
        out[name] = (p, p16, x, y, rate, man)

    for n in thesis.names():
        eng = thesis.load(n, "product")
        inf = jax.jit(jax.vmap(fuzzy.make_inference(eng), in_axes=(None, 0)))
        add(f"fuzzy_{n}", lambda path, e=eng: edge.export_engine(e, path),
            lambda x, f=inf, e=eng: f(e.params, x).block_until_ready())
    conf = confidence_engine()
    inf = jax.jit(jax.vmap(fuzzy.make_inference(conf), in_axes=(None, 0)))
    add("tank_confidence", lambda path: edge.export_engine(conf, path),
        lambda x: inf(conf.params, x).block_until_ready())
    ranges = {n: tuple(float(v) for v in np.asarray(conf.params.inputs[i].range))
              for i, n in enumerate(conf.input_names)}
    params = nets.init_mlp(jax.random.key(0), (4, 6, 1), x_norm=nets.Normaliser(
        np.array([0.5, 1.0, 2.0, 9.0]), np.array([0.3, 0.6, 1.5, 5.0])))
    apply = jax.jit(lambda x: nets.mlp_apply(params, x))
    add("confidence_mlp", lambda path: edge.export_mlp(params, path, manifest={
        "inputs": list(conf.input_names), "outputs": [{"name": "confidence", "min": 0.0,
                                                        "max": 1.0}], "ranges": ranges}),
        lambda x: apply(x).block_until_ready())
    return out


def _rate(stderr: str) -> float:
    m = re.search(r"([0-9.e+]+) inferences/s", stderr)
    return float(m.group(1)) if m else float("nan")


def bench_models(py: Path, d: Path, n_rows: int, repeat: int) -> list[dict]:
    rows = []
    for name, (p, p16, x, want, jax_rate, man) in _models(d, n_rows).items():
        inp = d / f"{name}_x.npy"
        np.save(inp, x)
        width = np.array([v.max - v.min for v in man.outputs])
        units = ", ".join(v.unit for v in man.outputs if v.unit) or "-"
        for prec, model in (("float32", p), ("float16", p16)):
            if isinstance(model, str):
                rows.append({"model": name, "precision": prec, "refused": model})
                continue
            outp = d / f"{model.stem}_y.npy"
            r = _edge(py, "run", model, "--input", inp, "--out", outp, "--repeat", repeat)
            y = np.load(outp).astype(np.float64)
            nan_ok = bool(np.array_equal(np.isnan(y), np.isnan(want)))
            err = np.nan_to_num(np.abs(y - want))
            provider = re.search(r"provider: (\S+)", r.stderr).group(1)
            rows.append({"model": name, "precision": prec, "provider": provider,
                         "edge_rate": _rate(r.stderr), "jax_rate": jax_rate,
                         "max_err": err.max(axis=0).tolist(),
                         "max_rel": float((err / width).max()), "nan_match": nan_ok,
                         "units": units})
    return rows


def bench_spatial(py: Path, d: Path, n_frames: int) -> list[dict]:
    import cv2

    from ds_jax import edge, spatial

    k = SHARED / "data" / "external" / "rgbd-people-pcl"
    yolo = SHARED / "data" / "models" / "yolov3-tiny" / "yolov3-tiny.onnx"
    if not (k / "five_people_rgb.png").is_file() or not yolo.is_file():
        print("spatial rows skipped: ../shared/data (Kinect frame, YOLOv3-tiny) not found")
        return []
    folder = d / "tum"
    (folder / "rgb").mkdir(parents=True)
    (folder / "depth").mkdir()
    ts = [100.0 + 0.1 * i for i in range(n_frames)]
    dep = cv2.imread(str(k / "five_people_depth_mm.png"), cv2.IMREAD_UNCHANGED)
    cv2.imwrite(str(folder / "depth" / "d.png"), (dep.astype(np.uint32) * 5).astype(np.uint16))
    shutil.copy(k / "five_people_rgb.png", folder / "rgb" / "c.png")
    (folder / "rgb.txt").write_text("".join(f"{t:.6f} rgb/c.png\n" for t in ts))
    (folder / "depth.txt").write_text("".join(f"{t + 0.003:.6f} depth/d.png\n" for t in ts))
    y16 = edge.to_fp16(yolo, d / "yolov3-tiny_fp16.onnx")[0]
    rows = []
    ref = None
    for prec, model in (("float32", yolo), ("float16", y16)):
        out = d / f"spatial_{prec}.jsonl"
        r = _edge(py, "spatial", folder, "--model", model, "--intrinsics", *KINECT,
                  "--out", out)
        m = re.search(r"; ([0-9.e+]+) frames/s \(([0-9.e+]+) frames/s without", r.stdout)
        recs = [json.loads(line) for line in out.read_text().splitlines()]
        toks = recs[0]["tokens"]
        row = {"what": "edge CLI spatial", "precision": prec,
               "provider": re.search(r"provider: (\S+)", r.stdout).group(1),
               "fps": float(m.group(1)), "pipeline_fps": float(m.group(2)),
               "tokens": len(toks), "tracks": len(recs[-1]["tracks"])}
        if ref is None:
            ref = toks
        elif len(toks) == len(ref) and [t["class_id"] for t in toks] == [t["class_id"]
                                                                          for t in ref]:
            row["box_err_px"] = float(max(np.abs(np.subtract(a["box"], b["box"])).max()
                                          for a, b in zip(toks, ref)))
            row["score_err"] = float(max(abs(a["probability"] - b["probability"])
                                         for a, b in zip(toks, ref)))
        else:
            row["box_err_px"] = float("nan")  # different detections
        rows.append(row)
    det = spatial.YoloDetector(yolo)
    spatial.run_sequence(folder, det, intrinsics=KINECT, max_frames=2, progress=False)  # warm
    s = spatial.run_sequence(folder, det, intrinsics=KINECT, progress=False)
    rows.append({"what": "ds_jax.spatial.run_sequence (JAX, warm)", "precision": "float32",
                 "provider": det.session.get_providers()[0], "fps": s.n_frames / s.seconds,
                 "pipeline_fps": float("nan"), "tokens": s.n_tokens // max(s.n_frames, 1),
                 "tracks": float("nan")})
    return rows


def _g(v, digits=3):
    return "-" if v is None or (isinstance(v, float) and not np.isfinite(v)) else \
        f"{v:.{digits}g}"


def tables(mrows, srows, md: bool):
    fmt = markdown_table if md else plain_table
    a = fmt(["model", "precision", "edge CLI inferences/s", "JAX inferences/s", "edge/JAX",
             "max |error| vs JAX (units)", "max error / range", "NaNs match"],
            [[r["model"], r["precision"], "refused: " + r["refused"], "", "", "", "", ""]
             if "refused" in r else
             [r["model"], r["precision"], _g(r["edge_rate"]), _g(r["jax_rate"]),
              _g(r["edge_rate"] / r["jax_rate"], 2),
              ", ".join(_g(e, 2) for e in r["max_err"]) + f" ({r['units']})",
              _g(r["max_rel"], 2), "yes" if r["nan_match"] else "NO"] for r in mrows])
    b = fmt(["pipeline", "detector precision", "provider", "frames/s",
             "frames/s w/o PNG reading", "tokens (frame 1)", "confirmed tracks (last)",
             "FP16 box / score error"],
            [[r["what"], r["precision"], r["provider"], _g(r["fps"]), _g(r["pipeline_fps"]),
              r["tokens"], _g(r["tracks"]),
              (f"{_g(r['box_err_px'], 2)} px / {_g(r['score_err'], 2)}"
               if "score_err" in r else "-")] for r in srows]) if srows else ""
    return a, b


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="smoke run; writes nothing")
    ap.add_argument("--edge-python", type=Path, default=None,
                    help="python of an edge-only environment (default: build one)")
    ap.add_argument("--out", type=Path, default=None,
                    help="markdown file (default docs/benchmarks.md unless --quick)")
    args = ap.parse_args(argv)
    n_rows, repeat, n_frames = (2000, 2, 3) if args.quick else (50_000, 3, 10)
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        py = args.edge_python or _edge_venv(d)
        load0 = os.getloadavg()
        mrows = bench_models(py, d, n_rows, repeat)
        srows = bench_spatial(py, d, n_frames)
        load1 = os.getloadavg()
    tag = machine_summary()
    load = f"load average {load0[0]:.1f} before, {load1[0]:.1f} after (1-min)"
    a, b = tables(mrows, srows, md=False)
    print(f"\n{tag}; {load}\n{a}\n\n{b}")
    out = args.out or (None if args.quick else ROOT / "docs" / "benchmarks.md")
    if out is not None:
        a, b = tables(mrows, srows, md=True)
        body = "\n".join([
            "## Edge path through the edge CLI (`benchmarks/edge_bench.py`)", "",
            (f"Machine: {tag}. Edge venv: only numpy {package_version('numpy')}, onnxruntime "
             f"{package_version('onnxruntime')} and ds_jax_edge (`python -m ds_jax.edge`); "
             f"JAX peer jax {package_version('jax')}, float32. Run {utc_now()}; {load}."), "",
            (f"Models: {n_rows:,} uniform rows over the input ranges; edge CLI: the mean of "
             f"`--repeat {repeat}` calls of one session (after a warm-up call; NPY reading "
             "not timed); JAX: the best of 3 jitted calls. Errors against the JAX path; FP16 copies are "
             "refused at export when any output misses 4e-3 of its range "
             "(`edge.FP16_BOUND`)."), "", a, "",
            (f"DeepSpatial: {n_frames} frames (the Kinect frame of five people, 640x480, as "
             "a TUM folder), YOLOv3-tiny + tokens + tracking + prediction; FP16 error = the "
             "detector's boxes and scores against float32 on the same frame."), "", b, ""])
        write_markdown_section(out, "edge_bench:cpu", body)
        print(f"\nwrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
