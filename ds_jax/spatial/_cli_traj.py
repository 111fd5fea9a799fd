"""``ate`` and ``rpe`` subcommands (mounted by ``ds_jax.cli`` under ``ds-jax spatial``).

::

    ds-jax spatial ate GT EST [--align se3|sim3|none] [--pose-relation R] [--format F]
                              [--max-diff S] [--json OUT] [--plot PNG]
    ds-jax spatial rpe GT EST [--delta D] [--delta-unit f|m|d|r] [--all-pairs]
                              [--delta-tol X] [--pairs-from-reference] [--align ...]
                              [--pose-relation R] [--format F] [--max-diff S]
                              [--json OUT] [--plot PNG]

GT and EST are trajectory files in TUM (``timestamp tx ty tz qx qy qz qw``), KITTI (12
numbers a line) or EuRoC (``data.csv``) format, told apart by their first data line
unless ``--format`` names it. ``R`` is evo's pose relation: ``trans_part`` (default,
metres), ``rot_part``, ``full``, ``angle_deg``, ``angle_rad``. Statistics are printed one
per line (``rmse 0.013470``) and, with ``--json``, written as ``{"rmse", "mean", "median",
"max", "std", "min", "n", "unit", ...}``; ``--plot`` draws the estimate coloured by its
error and the error over time (PNG).

Rows with an already seen timestamp are dropped with one ``warning: ...`` line per file
on stderr. Errors in the user's files or values raise ``FileNotFoundError``/``ValueError``;
``ds_jax.cli.main`` turns them into one ``ds-jax: error: ...`` line and exit status 2
(:func:`main` here does the same for standalone use).
"""

from __future__ import annotations

import argparse
import json
import pathlib

from .._util import atomic_text, nonneg_float, positive_float, standalone_main
from ._io import data_warnings_as_lines
from ._traj_io import TRAJECTORY_FORMATS
from ._traj_plot import plot_trajectory_error
from ._trajectory import (
    ALIGNMENTS,
    DELTA_TOL,
    DELTA_UNITS,
    POSE_RELATIONS,
    TRAJ_MAX_DIFFERENCE,
    ate,
    rpe,
)

_ORDER = ("rmse", "mean", "median", "std", "min", "max")


def _common(p: argparse.ArgumentParser, align_default: str):
    p.add_argument("gt", metavar="GT", help="ground-truth trajectory (TUM, KITTI or EuRoC)")
    p.add_argument("est", metavar="EST", help="estimated trajectory (TUM, KITTI or EuRoC)")
    p.add_argument("--align", choices=ALIGNMENTS, default=align_default,
                   help="align EST to GT first: se3 (rigid), sim3 (with scale) or none "
                        "(default: %(default)s)")
    p.add_argument("--pose-relation", choices=POSE_RELATIONS, default="trans_part",
                   help="what is measured of each error pose, evo's names: translation (m), "
                        "rotation part |R - I|, full |E - I|, rotation angle in degrees or "
                        "radians (default: %(default)s)")
    p.add_argument("--format", choices=("auto",) + TRAJECTORY_FORMATS, default="auto",
                   help="file format of GT and EST (default: told from each file's first "
                        "line)")
    p.add_argument("--max-diff", type=nonneg_float, default=TRAJ_MAX_DIFFERENCE, metavar="S",
                   help="timestamp association tolerance in seconds (default: %(default)s)")
    p.add_argument("--json", metavar="OUT", help="also write the statistics as JSON")
    p.add_argument("--plot", metavar="PNG",
                   help="also draw the estimate coloured by its error and the error over "
                        "time")


def add_parsers(subparsers) -> None:
    """Adds the ``ate`` and ``rpe`` parsers to an argparse ``subparsers`` object.

    Each sets ``traj_handler`` in the namespace; call :func:`handle` with the parsed
    namespace.
    """
    a = subparsers.add_parser(
        "ate", help="absolute trajectory error of EST against GT (evo's APE)",
        description="Absolute trajectory error of EST against GT after timestamp "
                    "association and optional alignment; reproduces 'evo_ape tum GT EST -a "
                    "--pose_relation R'.")
    _common(a, "se3")
    a.set_defaults(traj_handler=_cmd_ate)
    r = subparsers.add_parser(
        "rpe", help="relative pose error of EST against GT (evo's RPE)",
        description="Relative pose error over pose pairs DELTA apart (frames, metres of "
                    "path or degrees/radians of rotation, picked on the estimate); "
                    "reproduces 'evo_rpe tum GT EST --delta D --delta_unit U "
                    "--pose_relation R'.")
    _common(r, "none")
    r.add_argument("--delta", type=positive_float, default=1, metavar="D",
                   help="distance of the pose pairs, in --delta-unit (default: %(default)s)")
    r.add_argument("--delta-unit", choices=DELTA_UNITS, default="f",
                   help="f (frames, D a whole number), m (metres of path), d (degrees), "
                        "r (radians) (default: %(default)s)")
    r.add_argument("--all-pairs", action="store_true",
                   help="use every pair D apart, not only consecutive ones")
    r.add_argument("--delta-tol", type=nonneg_float, default=DELTA_TOL, metavar="X",
                   help="relative tolerance of --all-pairs for m/d/r deltas "
                        "(default: %(default)s)")
    r.add_argument("--pairs-from-reference", action="store_true",
                   help="pick the pose pairs on GT instead of EST (evo's default is EST)")
    r.set_defaults(traj_handler=_cmd_rpe)


def _report(args, result, extra: dict) -> int:
    stats = result.stats.as_dict()
    for k in _ORDER:
        print(f"{k:>7s} {stats[k]:.6f}")
    if args.plot:
        plot_trajectory_error(result, args.plot)
    if args.json:
        out = pathlib.Path(args.json)
        if not out.parent.exists():
            out.parent.mkdir(parents=True, exist_ok=True)
        doc = {k: stats[k] for k in ("rmse", "mean", "median", "max", "std", "min")}
        doc.update(n=int(result.errors.size), unit=result.unit,
                   pose_relation=result.pose_relation, gt=str(args.gt), est=str(args.est),
                   format=args.format, align=args.align, max_diff=args.max_diff, **extra)
        atomic_text(out, json.dumps(doc, indent=2) + "\n")
    return 0


def _cmd_ate(args) -> int:
    with data_warnings_as_lines():
        res = ate(args.gt, args.est, align=args.align, max_difference=args.max_diff,
                  pose_relation=args.pose_relation, file_format=args.format)
    return _report(args, res, {"metric": "ate"})


def _cmd_rpe(args) -> int:
    delta = args.delta
    if args.delta_unit == "f":
        if not float(delta).is_integer():
            raise ValueError(f"--delta: a delta in frames must be a whole number, got {delta!r}")
        delta = int(delta)
    with data_warnings_as_lines():
        res = rpe(args.gt, args.est, delta=delta, align=args.align, all_pairs=args.all_pairs,
                  max_difference=args.max_diff, delta_unit=args.delta_unit,
                  pose_relation=args.pose_relation, delta_tol=args.delta_tol,
                  pairs_from_reference=args.pairs_from_reference, file_format=args.format)
    return _report(args, res, {"metric": "rpe", "delta": delta, "delta_unit": args.delta_unit,
                               "all_pairs": bool(args.all_pairs), "delta_tol": args.delta_tol,
                               "pairs_from_reference": bool(args.pairs_from_reference)})


def handle(args: argparse.Namespace) -> int:
    """Runs the subcommand parsed by :func:`add_parsers`; returns the exit status."""
    fn = getattr(args, "traj_handler", None)
    if fn is None:
        raise ValueError("namespace was not parsed by ds_jax.spatial._cli_traj parsers")
    return fn(args)


def main(argv: list[str] | None = None, prog: str = "ds-jax spatial") -> int:
    """Standalone entry: parses ``argv`` (``ate ...`` or ``rpe ...``) and runs it.

    A bad file or value ends with one line ``PROG: error: ...`` on stderr and exit status 2.
    """
    return standalone_main(argv, prog, "Trajectory error metrics.", add_parsers, handle, "traj_command")
