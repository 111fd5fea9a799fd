"""The robot's command line, ``python -m ds_jax.edge`` (console script ``ds-jax-edge``).

Needs only numpy and onnxruntime (no JAX, OpenCV or matplotlib)::

    python -m ds_jax.edge providers
    python -m ds_jax.edge info MODEL.onnx
    python -m ds_jax.edge run MODEL.onnx --input X.csv|X.npy [--out Y.csv|Y.npy]
                          [--provider NAME ...] [--nan-policy raise|propagate]
                          [--range-policy ignore|clip|raise] [--repeat N]
    python -m ds_jax.edge spatial FOLDER --model YOLO.onnx --intrinsics FX FY CX CY
                          --out OUT.jsonl [--depth-scale 5000] [--capacity 32]
                          [--conf 0.25] [--horizons 1 3 5] [--max-frames N]
                          [--provider NAME ...]

``run`` prints the execution provider that runs the model (and every provider tried),
the rows and the rate; ``spatial`` prints the detector's provider and the frame rate.
Errors in the user's files or arguments end the program with status 2 and one line
``ds-jax-edge: error: ...`` on stderr.
"""

from __future__ import annotations

import argparse
import sys
import time

from .._util import positive_float, positive_int

PROG = "ds-jax-edge"


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description="ds_jax's on-device runtime: exported "
                                "models and DeepSpatial on numpy + onnxruntime (no JAX).")
    p.add_argument("--version", action="store_true", help="print the version and exit")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.add_parser("providers", help="the execution providers of this onnxruntime and the "
                                     "order EdgeModel tries them")
    i = sub.add_parser("info", help="print a model's manifest (inputs, outputs, precision)")
    i.add_argument("model", metavar="MODEL.onnx")
    r = sub.add_parser("run", help="run an exported model on a CSV or NPY table",
                       description="Rows of --input (columns in the manifest's input order, "
                                   "or any order under a header of names) -> one output row "
                                   "each, written to --out (CSV with a header, or NPY) or "
                                   "printed as CSV.")
    r.add_argument("model", metavar="MODEL.onnx", help="exported model (manifest beside it)")
    r.add_argument("--input", required=True, metavar="X.csv|X.npy", help="input table")
    r.add_argument("--out", default=None, metavar="Y.csv|Y.npy",
                   help="output table (default: print CSV to stdout)")
    _provider_arg(r)
    r.add_argument("--nan-policy", choices=("raise", "propagate"), default="raise",
                   help="refuse NaN/inf inputs, or pass them (default: %(default)s)")
    r.add_argument("--range-policy", choices=("ignore", "clip", "raise"), default="ignore",
                   help="inputs outside the manifest's ranges (default: %(default)s)")
    r.add_argument("--repeat", type=positive_int, default=1, metavar="N",
                   help="run the table N times for the rate (default: %(default)s)")
    s = sub.add_parser("spatial", help="DeepSpatial over a TUM RGB-D folder (JSON lines)",
                       description="Detector, tokens, tracking, prediction and collision "
                                   "alerts per frame of a TUM RGB-D folder (rgb.txt, "
                                   "depth.txt, PNG images); one JSON line per frame.")
    s.add_argument("folder", metavar="FOLDER", help="TUM RGB-D folder")
    s.add_argument("--model", required=True, metavar="YOLO.onnx", help="the detector")
    s.add_argument("--cfg", default=None, metavar="FILE",
                   help="darknet cfg of the detector (anchors; default: YOLOv3-tiny's)")
    s.add_argument("--names", default=None, metavar="FILE",
                   help="class names, one a line (default: COCO-80)")
    s.add_argument("--intrinsics", required=True, nargs=4, type=float,
                   metavar=("FX", "FY", "CX", "CY"),
                   help="pinhole intrinsics of the depth camera in pixels (Kinect: "
                        "525 525 319.5 239.5)")
    s.add_argument("--out", required=True, metavar="OUT.jsonl", help="output JSON lines")
    s.add_argument("--depth-scale", type=positive_float, default=5000.0, metavar="S",
                   help="depth units per metre (default: %(default)s, TUM; 1000: mm)")
    s.add_argument("--capacity", type=positive_int, default=32, metavar="K",
                   help="detections kept per frame, best first (default: %(default)s)")
    s.add_argument("--conf", type=positive_float, default=0.25, metavar="P",
                   help="detector score threshold (default: %(default)s)")
    s.add_argument("--horizons", nargs="+", type=positive_float, default=[1.0, 3.0, 5.0],
                   metavar="S", help="prediction horizons in seconds (default: 1 3 5)")
    s.add_argument("--max-frames", type=positive_int, default=None, metavar="N",
                   help="stop after N frames")
    _provider_arg(s)
    return p


def _provider_arg(p) -> None:
    p.add_argument("--provider", action="append", default=None, metavar="NAME",
                   help="execution provider to try, in order (repeatable; default: "
                        "TensorRT, CUDA, CPU among those available)")


def _cmd_providers(args) -> int:
    from ._runtime import PREFERRED_PROVIDERS, ort

    if ort is None:
        raise ValueError("onnxruntime is not installed (pip install onnxruntime, or the "
                         "Jetson wheel)")
    avail = ort.get_available_providers()
    print(f"onnxruntime {ort.__version__}: {', '.join(avail)}")
    print("EdgeModel tries: " + " -> ".join(
        f"{p}{'' if p in avail else ' (absent)'}" for p in PREFERRED_PROVIDERS))
    return 0


def _cmd_info(args) -> int:
    from ._runtime import EdgeModel

    m = EdgeModel(args.model, ["CPUExecutionProvider"])
    man = m.manifest
    if man is None:
        print(f"{args.model}: no manifest; inputs {m.n_inputs}, outputs {m.n_outputs}")
        return 0
    print(f"{man.name or args.model} ({man.kind}), precision {man.precision}, opset "
          f"{man.opset}, ds_jax {man.ds_jax_version}")
    for what, vs in (("input", man.inputs), ("output", man.outputs)):
        for v in vs:
            rng = "" if v.min is None and v.max is None else f" [{v.min}, {v.max}]"
            print(f"  {what} {v.name}{rng} {v.unit}".rstrip())
    return 0


def _cmd_run(args) -> int:
    from ._files import read_table, write_table
    from ._runtime import EdgeModel

    m = EdgeModel(args.model, args.provider)
    x = read_table(args.input, m.input_names)
    m.run(x[:1], nan_policy="propagate")  # warm-up (kernels, arenas), not timed
    t0 = time.perf_counter()
    for _ in range(args.repeat):
        y = m.run(x, nan_policy=args.nan_policy, range_policy=args.range_policy)
    dt = time.perf_counter() - t0
    tried = ", ".join(f"{a.provider}: {'ok' if a.ok else a.reason}" for a in m.attempts)
    print(f"provider: {m.provider} (tried {tried})", file=sys.stderr)
    rate = x.shape[0] * args.repeat / dt if dt > 0 else float("inf")
    print(f"{x.shape[0]} row(s) x {args.repeat}: {rate:.4g} inferences/s", file=sys.stderr)
    if args.out is None:
        print(",".join(m.output_names))
        for row in y:
            print(",".join(repr(float(v)) for v in row))
    else:
        print(write_table(args.out, y, m.output_names))
    return 0


def _cmd_spatial(args) -> int:
    from ..spatial._detector import YoloDetector
    from ._replay import run_folder
    from ._spatial import SpatialPipeline

    if args.conf >= 1:
        raise ValueError(f"--conf: expected a score threshold in (0, 1), got {args.conf}")
    det = YoloDetector(args.model, cfg=args.cfg, names=args.names, conf_threshold=args.conf,
                       providers=args.provider)
    pipe = SpatialPipeline(args.intrinsics, det, capacity=args.capacity,
                           horizons=tuple(args.horizons))
    s = run_folder(args.folder, pipe, args.out, depth_scale=args.depth_scale,
                   max_frames=args.max_frames)
    print(f"provider: {s.provider}")
    fps = s.n_frames / s.seconds if s.seconds > 0 else float("inf")
    pfps = s.n_frames / s.pipeline_seconds if s.pipeline_seconds > 0 else float("inf")
    print(f"{s.n_frames} frame(s), {s.n_tokens} token(s), {s.n_tracks} confirmed track(s), "
          f"{s.n_alerts} frame(s) with a stop alert; {fps:.3g} frames/s ({pfps:.3g} frames/s "
          f"without reading the PNGs) -> {s.out}")
    return 0


def main(argv=None) -> int:
    """Runs the edge CLI on ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    p = _parser()
    args = p.parse_args(sys.argv[1:] if argv is None else argv)
    if args.version:
        from .. import __version__

        print(f"{PROG} {__version__}")
        return 0
    handler = {"providers": _cmd_providers, "info": _cmd_info, "run": _cmd_run,
               "spatial": _cmd_spatial}.get(args.command)
    if handler is None:
        p.print_help(sys.stderr)
        return 2
    try:
        return handler(args)
    except (ValueError, TypeError, FileNotFoundError, RuntimeError, ImportError) as e:
        msg = str(e) if not isinstance(e, FileNotFoundError) or not e.filename else \
            f"{e.strerror}: {e.filename}"
        print(f"{PROG}: error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
