"""``ate`` and ``rpe`` subcommands (mounted by ``ds_jax.cli`` under ``ds-jax spatial``).

::

    ds-jax spatial ate GT EST [--align se3|sim3|none] [--max-diff S] [--json OUT]
    ds-jax spatial rpe GT EST [--delta N] [--all-pairs] [--align ...] [--max-diff S]
                              [--json OUT]

GT and EST are TUM trajectory files (``timestamp tx ty tz qx qy qz qw``). Statistics of
the translational error (metres) are printed one per line (``rmse 0.013470``) and, with
``--json``, written as ``{"rmse", "mean", "median", "max", "std", "min", "n", ...}``.

Rows with an already seen timestamp are dropped with one ``warning: ...`` line per file
on stderr. Errors in the user's files or values raise ``FileNotFoundError``/``ValueError``;
``ds_jax.cli.main`` turns them into one ``ds-jax: error: ...`` line and exit status 2
(:func:`main` here does the same for standalone use).
"""

from __future__ import annotations

import argparse
import json
import pathlib

from .._util import atomic_text, positive_int, standalone_main
from ._io import data_warnings_as_lines
from ._trajectory import ALIGNMENTS, TRAJ_MAX_DIFFERENCE, ate, rpe

_ORDER = ("rmse", "mean", "median", "std", "min", "max")


def _seconds(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seconds >= 0, got {text!r}") from None
    if not v >= 0:
        raise argparse.ArgumentTypeError(f"expected seconds >= 0, got {text!r}")
    return v


def _common(p: argparse.ArgumentParser, align_default: str):
    p.add_argument("gt", metavar="GT", help="ground-truth trajectory, TUM format")
    p.add_argument("est", metavar="EST", help="estimated trajectory, TUM format")
    p.add_argument("--align", choices=ALIGNMENTS, default=align_default,
                   help="align EST to GT first: se3 (rigid), sim3 (with scale) or none "
                        "(default: %(default)s)")
    p.add_argument("--max-diff", type=_seconds, default=TRAJ_MAX_DIFFERENCE, metavar="S",
                   help="timestamp association tolerance in seconds (default: %(default)s)")
    p.add_argument("--json", metavar="OUT", help="also write the statistics as JSON")


def add_parsers(subparsers) -> None:
    """Adds the ``ate`` and ``rpe`` parsers to an argparse ``subparsers`` object.

    Each sets ``traj_handler`` in the namespace; call :func:`handle` with the parsed
    namespace.
    """
    a = subparsers.add_parser(
        "ate", help="absolute trajectory error of EST against GT (evo's APE)",
        description="Absolute trajectory error (translation part, metres) of EST against "
                    "GT after timestamp association and optional alignment; reproduces "
                    "'evo_ape tum GT EST -a'.")
    _common(a, "se3")
    a.set_defaults(traj_handler=_cmd_ate)
    r = subparsers.add_parser(
        "rpe", help="relative pose error of EST against GT (evo's RPE)",
        description="Relative pose error (translation part, metres) over pose pairs DELTA "
                    "associated frames apart; reproduces 'evo_rpe tum GT EST --delta N "
                    "--delta_unit f'.")
    _common(r, "none")
    r.add_argument("--delta", type=positive_int, default=1, metavar="N",
                   help="frame offset of the pose pairs (default: %(default)s)")
    r.add_argument("--all-pairs", action="store_true",
                   help="use every pair (i, i+N), not only (0, N), (N, 2N), ...")
    r.set_defaults(traj_handler=_cmd_rpe)


def _report(args, result, extra: dict) -> int:
    stats = result.stats.as_dict()
    for k in _ORDER:
        print(f"{k:>7s} {stats[k]:.6f}")
    if args.json:
        out = pathlib.Path(args.json)
        if not out.parent.exists():
            out.parent.mkdir(parents=True, exist_ok=True)
        doc = {k: stats[k] for k in ("rmse", "mean", "median", "max", "std", "min")}
        doc.update(n=int(result.errors.size), unit="m", gt=str(args.gt), est=str(args.est),
                   align=args.align, max_diff=args.max_diff, **extra)
        atomic_text(out, json.dumps(doc, indent=2) + "\n")
    return 0


def _cmd_ate(args) -> int:
    with data_warnings_as_lines():
        res = ate(args.gt, args.est, align=args.align, max_difference=args.max_diff)
    return _report(args, res, {"metric": "ate"})


def _cmd_rpe(args) -> int:
    with data_warnings_as_lines():
        res = rpe(args.gt, args.est, delta=args.delta, align=args.align,
                  all_pairs=args.all_pairs, max_difference=args.max_diff)
    return _report(args, res, {"metric": "rpe", "delta": args.delta,
                               "all_pairs": bool(args.all_pairs)})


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
