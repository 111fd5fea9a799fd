"""``mot`` subcommand (mounted by ``ds_jax.cli`` under ``ds-jax spatial``).

::

    ds-jax spatial mot GT.txt HYP.txt [--distance iou|euclidean] [--threshold 0.5]
                                      [--frames N] [--max-switch-time F]
                                      [--continuity mutual|motmetrics]
                                      [--json OUT.json] [--events OUT.csv]

GT and HYP are MOTChallenge CSV files (``frame, id, bb_left, bb_top, bb_width, bb_height,
conf, x, y, z``). ``--distance iou`` (default) matches boxes with IoU >= THRESHOLD;
``--distance euclidean`` matches the ``x, y, z`` columns within THRESHOLD metres. The
CLEAR-MOT and identity metrics (:func:`ds_jax.spatial._metrics.mot_metrics`) are printed one
per line (``mota 0.750000``) and, with ``--json``, written as an object with ``mota``,
``motp``, ``idf1``, ``num_switches``, ``num_false_positives``, ``num_misses`` and the rest of
:class:`~ds_jax.spatial._metrics.MOTSummary` (HOTA and its parts ``hota``, ``deta``,
``assa``, ``loca``, ``detre``, ``detpr``, ``assre``, ``asspr`` as means over α, ``moda``,
``num_transfer``, ``num_ascend``, ``num_migrate``, ``num_detections``), ``hota_alpha`` (the
HOTA parts per α = 0.05 … 0.95), plus the inputs and settings; NaN and ±inf are written as
``null``. ``--frames N``: the sequence has frames 1..N (frames without rows count, as
MOTChallenge's ``seqLength``). ``--events``: the per-frame event log as CSV
(:func:`~ds_jax.spatial._metrics.write_mot_events`). An empty GT file is a sequence without
ground truth (all hypotheses FP).

Questionable rows (boxes of zero or negative size) give one ``warning: ...`` line each
file on stderr. Errors in the user's files or values raise ``FileNotFoundError``/``ValueError``;
``ds_jax.cli.main`` turns them into one ``ds-jax: error: ...`` line and exit status 2
(:func:`main` here does the same for standalone use).
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib

from .._util import atomic_text, nonneg_float, positive_int, standalone_main
from ._hota import HOTA_SCORES
from ._io import data_warnings_as_lines
from ._metrics import CONTINUITY, DISTANCES, evaluate_mot, read_mot, write_mot_events

_PRINT = ("mota", "motp", "idf1", "idp", "idr", "num_switches", "num_false_positives",
          "num_misses", "num_matches", "num_objects", "num_predictions", "num_frames",
          "mostly_tracked", "partially_tracked", "mostly_lost", "num_fragmentations",
          "moda", "num_transfer", "num_ascend", "num_migrate") + HOTA_SCORES


def _threshold(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(v) and v >= 0):
        raise argparse.ArgumentTypeError(f"expected a finite number >= 0, got {text!r}")
    return v


def add_parsers(subparsers) -> None:
    """Adds the ``mot`` parser to an argparse ``subparsers`` object.

    It sets ``mot_handler`` in the namespace; call :func:`handle` with the parsed namespace.
    """
    p = subparsers.add_parser(
        "mot", help="CLEAR-MOT (MOTA, MOTP, ID switches), IDF1 and HOTA of HYP against GT",
        description="Multi-object tracking metrics of HYP against GT (MOTChallenge CSV "
                    "files): CLEAR-MOT (Bernardin & Stiefelhagen 2008), IDF1 (Ristani et "
                    "al. 2016), py-motmetrics' identity events and HOTA (Luiten et al. 2021, "
                    "TrackEval's definitions).")
    p.add_argument("gt", metavar="GT", help="ground truth, MOTChallenge CSV")
    p.add_argument("hyp", metavar="HYP", help="tracker output, MOTChallenge CSV")
    p.add_argument("--distance", choices=DISTANCES, default="iou",
                   help="iou: boxes, match when IoU >= THRESHOLD; euclidean: x, y, z "
                        "columns, match within THRESHOLD metres (default: %(default)s)")
    p.add_argument("--threshold", type=_threshold, default=0.5, metavar="T",
                   help="minimum IoU or maximum distance; for euclidean also HOTA's distance "
                        "of zero similarity, max(0, 1 - d / T) (default: %(default)s)")
    p.add_argument("--frames", type=positive_int, default=None, metavar="N",
                   help="the sequence has frames 1..N; frames without rows count in "
                        "num_frames (default: the frames that have rows)")
    p.add_argument("--max-switch-time", type=nonneg_float, default=math.inf, metavar="F",
                   help="a re-match counts as an ID switch only if the object was present "
                        "at most F frames before (default: always)")
    p.add_argument("--continuity", choices=CONTINUITY, default="mutual",
                   help="mutual: an object keeps its last hypothesis while the mapping is "
                        "one-to-one (CLEAR-MOT); motmetrics: py-motmetrics 1.4.0's rule "
                        "(default: %(default)s)")
    p.add_argument("--json", metavar="OUT", help="also write the metrics as JSON")
    p.add_argument("--events", metavar="CSV", help="also write the per-frame event log "
                   "(MATCH, SWITCH, TRANSFER, ASCEND, MIGRATE, MISS, FP) as CSV")
    p.set_defaults(mot_handler=_cmd_mot)


def _fmt(v) -> str:
    return f"{v:.6f}" if isinstance(v, float) else str(v)


def _cmd_mot(args) -> int:
    with data_warnings_as_lines():
        gt, hyp = read_mot(args.gt), read_mot(args.hyp)
    frames = None if args.frames is None else range(1, args.frames + 1)
    res = evaluate_mot(gt, hyp, distance=args.distance, threshold=args.threshold,
                       frames=frames, max_switch_time=args.max_switch_time,
                       continuity=args.continuity, events=bool(args.events))
    d = res.as_dict()
    for k in _PRINT:
        print(f"{k:>20s} {_fmt(d[k])}")

    def finite(v):
        return None if isinstance(v, float) and not math.isfinite(v) else v

    if args.json:
        out = pathlib.Path(args.json)
        out.parent.mkdir(parents=True, exist_ok=True)
        doc = {k: finite(v) for k, v in d.items()}
        h = res.hota_alpha
        doc["hota_alpha"] = {k: [finite(float(x)) for x in getattr(h, k)]
                             for k in ("alpha",) + HOTA_SCORES}
        doc.update(gt=str(args.gt), hyp=str(args.hyp), distance=args.distance,
                   threshold=args.threshold, frames=args.frames,
                   max_switch_time=finite(float(args.max_switch_time)),
                   continuity=args.continuity)
        atomic_text(out, json.dumps(doc, indent=2) + "\n")
    if args.events:
        write_mot_events(args.events, res.events)
    return 0


def handle(args: argparse.Namespace) -> int:
    """Runs the subcommand parsed by :func:`add_parsers`; returns the exit status."""
    fn = getattr(args, "mot_handler", None)
    if fn is None:
        raise ValueError("namespace was not parsed by ds_jax.spatial._cli_mot parsers")
    return fn(args)


def main(argv: list[str] | None = None, prog: str = "ds-jax spatial") -> int:
    """Standalone entry: parses ``argv`` (``mot GT HYP ...``) and runs it.

    A bad file or value ends with one line ``PROG: error: ...`` on stderr and exit status 2.
    """
    return standalone_main(argv, prog, "Multi-object tracking metrics.", add_parsers, handle, "mot_command")
