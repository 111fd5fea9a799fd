"""``frame`` and ``run`` subcommands (to be mounted by ``ds_jax.cli`` under ``ds-jax spatial``).

::

    ds-jax spatial frame --rgb RGB.png --depth DEPTH.png --depth-scale S
                         --intrinsics FX FY CX CY --model MODEL.onnx [--cfg CFG]
                         [--names NAMES] [--conf 0.25] [--window 0.2] --json OUT.json
    ds-jax spatial run FOLDER --model MODEL.onnx --out OUT.jsonl [--layout tum|redwood|auto]
                       [--intrinsics FX FY CX CY] [--cfg CFG] [--names NAMES] [--conf 0.25]
                       [--window 0.2] [--capacity 32] [--tracker kalman|syntax|none]
                       [--egomotion none|groundtruth|odometry|TRAJ.txt]
                       [--horizons 1 3 5] [--max-frames N] [--mot OUT.txt]
                       [--video OUT.mp4 [--video-fps FPS]] [--no-progress]

``frame`` runs the detector and the lexical analysis (thesis ch.6 §II-B.2) on one RGB-D
frame (depth PNG of ``S`` units per metre: 1000 for millimetres, 5000 for TUM) and writes a
JSON list of tokens: ``class``, ``class_id``, ``probability``, ``box`` ``[x0, y0, x1, y1]``
pixels, ``center``, ``width``, ``height``, ``position`` ``[x, y, z]`` metres in the camera
frame (x right, y down, z forward) or ``null`` without valid depth, ``position_sensor``
(x forward, y left, z up), ``n_valid``, ``hist_peak``, ``hist_sum``, ``life_time``,
``dynamic``, ``alive``. It prints one line per token.

``run`` processes a TUM or Redwood folder frame by frame (detector, lexical analysis,
tracking, prediction at the horizons, collision flags) with a progress bar and writes one
JSON line per frame (:func:`ds_jax.spatial._stream.run_sequence`); ``--video`` also writes
each image with its tokens beside the Fig. 4-5 style top view (:mod:`ds_jax.spatial._video`;
codec ``mp4v``, or PNG frames in ``OUT_frames/`` when OpenCV cannot open it).

Errors in the user's files or values raise ``FileNotFoundError``/``ValueError``;
``ds_jax.cli.main`` turns them into one ``ds-jax: error: ...`` line and exit status 2
(:func:`main` here does the same for standalone use).
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib

from .._util import atomic_text, positive_float, positive_int, standalone_main

TRACKER_CHOICES = ("kalman", "syntax", "none")


def _fraction(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number in (0, 1], got {text!r}") from None
    if not (0.0 < v <= 1.0):
        raise argparse.ArgumentTypeError(f"expected a number in (0, 1], got {text!r}")
    return v


def _conf(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number in [0, 1), got {text!r}") from None
    if not (0.0 <= v < 1.0):
        raise argparse.ArgumentTypeError(f"expected a number in [0, 1), got {text!r}")
    return v


def _seconds(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seconds >= 0, got {text!r}") from None
    if not (math.isfinite(v) and v >= 0):
        raise argparse.ArgumentTypeError(f"expected seconds >= 0, got {text!r}")
    return v


def _detector_args(p: argparse.ArgumentParser):
    p.add_argument("--model", required=True, metavar="MODEL.onnx",
                   help="YOLO detector as ONNX (e.g. yolov3-tiny.onnx)")
    p.add_argument("--cfg", metavar="CFG",
                   help="darknet cfg of the model (anchors, classes, input size)")
    p.add_argument("--names", metavar="NAMES",
                   help="class names file, one per line (default: COCO-80)")
    p.add_argument("--conf", type=_conf, default=0.25, metavar="C",
                   help="detector confidence threshold (default: %(default)s)")
    p.add_argument("--window", type=_fraction, default=0.2, metavar="F",
                   help="central window of the box used for the 3D centre, fraction of "
                        "its width and height (ch.6: 0.2; ch.5: 0.6; default: %(default)s)")


def add_parsers(subparsers) -> None:
    """Adds the ``frame`` and ``run`` parsers to an argparse ``subparsers`` object.

    Each sets ``frame_handler`` in the namespace; call :func:`handle` with the parsed
    namespace.
    """
    f = subparsers.add_parser(
        "frame", help="detect objects in one RGB-D frame and write their tokens as JSON",
        description="Run the detector and the lexical analysis (thesis ch.6 §II-B.2) on one "
                    "RGB-D frame; write a JSON list of tokens (class, probability, box, 3D "
                    "position in the camera frame, ...).")
    f.add_argument("--rgb", required=True, metavar="RGB.png", help="colour image")
    f.add_argument("--depth", required=True, metavar="DEPTH.png",
                   help="16-bit depth PNG registered to the colour image (0 = no depth)")
    f.add_argument("--depth-scale", required=True, type=positive_float, metavar="S",
                   help="depth units per metre (1000: millimetres, 5000: TUM)")
    f.add_argument("--intrinsics", required=True, nargs=4, type=float,
                   metavar=("FX", "FY", "CX", "CY"),
                   help="pinhole intrinsics of the depth camera in pixels (e.g. Kinect: "
                        "525 525 319.5 239.5)")
    _detector_args(f)
    f.add_argument("--json", required=True, metavar="OUT.json", help="output JSON file")
    f.set_defaults(frame_handler=_cmd_frame)

    r = subparsers.add_parser(
        "run", help="run the DeepSpatial pipeline over an RGB-D folder (JSON lines)",
        description="Process a TUM or Redwood RGB-D folder frame by frame: detector, lexical "
                    "analysis, tracking, prediction at the horizons and collision flags; "
                    "write one JSON line per frame.")
    r.add_argument("folder", metavar="FOLDER",
                   help="RGB-D folder: TUM (rgb.txt, depth.txt) or Redwood (color/, depth/)")
    _detector_args(r)
    r.add_argument("--out", required=True, metavar="OUT.jsonl", help="output JSON lines file")
    r.add_argument("--layout", choices=("auto", "tum", "redwood"), default="auto",
                   help="folder layout (default: %(default)s)")
    r.add_argument("--intrinsics", nargs=4, type=float, metavar=("FX", "FY", "CX", "CY"),
                   help="pinhole intrinsics in pixels (default: the layout's preset)")
    r.add_argument("--capacity", type=positive_int, default=32, metavar="K",
                   help="tokens per frame; lower-scoring detections are dropped "
                        "(default: %(default)s)")
    r.add_argument("--tracker", choices=TRACKER_CHOICES, default="kalman",
                   help="kalman: constant-acceleration Kalman tracker; syntax: the thesis's "
                        "same-token matcher (ch.6); none: tokens only (default: %(default)s)")
    r.add_argument("--egomotion", default="none", metavar="SRC",
                   help="sensor motion: none, groundtruth (the folder's trajectory), "
                        "odometry (RGB-D visual odometry) or a TUM trajectory file "
                        "(default: %(default)s)")
    r.add_argument("--horizons", nargs="+", type=_seconds, default=[1.0, 3.0, 5.0],
                   metavar="S", help="prediction horizons in seconds (default: 1 3 5)")
    r.add_argument("--max-frames", type=positive_int, default=None, metavar="N",
                   help="stop after N frames")
    r.add_argument("--mot", metavar="OUT.txt",
                   help="also write the tracked tokens as MOTChallenge rows")
    r.add_argument("--video", metavar="OUT.mp4",
                   help="also write a video: each image with its tokens beside the top view "
                   "(Figs. 4-5); PNG frames in OUT_frames/ if the mp4v codec is missing")
    r.add_argument("--video-fps", type=positive_float, default=None, metavar="FPS",
                   help="video frame rate (default: from the timestamps)")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.set_defaults(frame_handler=_cmd_run)


def _check_file(path: str, what: str) -> pathlib.Path:
    p = pathlib.Path(path)
    if not p.is_file():
        raise FileNotFoundError(2, f"no such {what}", str(p))
    return p


def _check_intrinsics(k) -> tuple:
    k = tuple(float(v) for v in k)
    if not all(math.isfinite(v) for v in k) or k[0] <= 0 or k[1] <= 0:
        raise ValueError(f"--intrinsics: expected FX FY CX CY with FX, FY > 0 (finite), got "
                         f"{' '.join(map(str, k))}")
    return k


def _detector(args):
    from ._detector import YoloDetector

    model = _check_file(args.model, "ONNX model file")
    if args.cfg is not None:
        _check_file(args.cfg, "darknet cfg file")
    if args.names is not None:
        _check_file(args.names, "class names file")
    return YoloDetector(model, cfg=args.cfg, names=args.names, conf_threshold=args.conf)


def _write_json(path: str, doc) -> pathlib.Path:
    out = pathlib.Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_text(out, json.dumps(doc, indent=1, allow_nan=False) + "\n")
    return out


def _cmd_frame(args) -> int:
    from ._io import read_frame
    from ._stream import DEFAULT_CAPACITY, frame_tokens, token_records

    kin = _check_intrinsics(args.intrinsics)
    rgb = _check_file(args.rgb, "colour image")
    depth = _check_file(args.depth, "depth image")
    frame = read_frame(rgb, depth, args.depth_scale)
    h, w = frame.depth.shape
    if not (-0.5 <= kin[2] <= w - 0.5 and -0.5 <= kin[3] <= h - 0.5):
        raise ValueError(f"--intrinsics: principal point ({kin[2]}, {kin[3]}) lies outside "
                         f"the {w}x{h} image")
    det = _detector(args)
    found = det.detect(frame.rgb)
    # a fixed capacity (as `run` uses) so one compiled lexical analysis serves any count
    cap = max(DEFAULT_CAPACITY, len(found.scores))
    tok = frame_tokens(frame, kin, found, window=args.window, capacity=cap)
    recs = token_records(tok, det.names)
    _write_json(args.json, recs)
    for r in recs:
        pos = r["position"]
        where = "no depth" if pos is None else f"x {pos[0]:+.3f} y {pos[1]:+.3f} " \
                                               f"z {pos[2]:.3f} m"
        print(f"{r['class']:>14s} {r['probability']:.3f}  {where}")
    print(f"{len(recs)} token(s) -> {args.json}")
    return 0


def _cmd_run(args) -> int:
    from ._io import data_warnings_as_lines
    from ._stream import EGOMOTION_SOURCES, run_sequence

    folder = pathlib.Path(args.folder)
    if not folder.is_dir():
        raise FileNotFoundError(2, "no such RGB-D folder", str(folder))
    kin = None if args.intrinsics is None else _check_intrinsics(args.intrinsics)
    ego = args.egomotion
    if ego not in EGOMOTION_SOURCES:
        _check_file(ego, "trajectory file")
    det = _detector(args)
    with data_warnings_as_lines():
        summary = run_sequence(folder, det, out_jsonl=args.out, intrinsics=kin,
                               layout=args.layout, window=args.window,
                               capacity=args.capacity, tracker=args.tracker, egomotion=ego,
                               horizons=tuple(args.horizons), max_frames=args.max_frames,
                               progress=not args.no_progress,
                               mot_out=args.mot, video=args.video,
                               video_fps=args.video_fps)
    print(f"{summary.n_frames} frame(s), {summary.n_tokens} token(s), {summary.n_tracked} "
          f"tracked, {summary.n_alerts} frame(s) with a stop alert, "
          f"{summary.seconds:.2f} s -> {args.out}"
          + ("" if summary.video is None else f", video {summary.video}"))
    return 0


def handle(args: argparse.Namespace) -> int:
    """Runs the subcommand parsed by :func:`add_parsers`; returns the exit status."""
    fn = getattr(args, "frame_handler", None)
    if fn is None:
        raise ValueError("namespace was not parsed by ds_jax.spatial._cli_frame parsers")
    return fn(args)


def main(argv: list[str] | None = None, prog: str = "ds-jax spatial") -> int:
    """Standalone entry: parses ``argv`` (``frame ...`` or ``run ...``) and runs it.

    A bad file or value ends with one line ``PROG: error: ...`` on stderr and exit status 2.
    """
    return standalone_main(argv, prog, "DeepSpatial frame and sequence tools.", add_parsers, handle, "frame_command")
