"""The ``ds-jax`` command line.

::

    ds-jax fuzzy eval ENGINE.fll --inputs 0.3,0.5 [--inputs ...] [--out FILE.fld]
    ds-jax fuzzy eval ENGINE.fll --inputs-file DATA.fld
    ds-jax fuzzy plot ENGINE.fll --out DIR
    ds-jax fuzzy convert IN.fis OUT.fll [--semantics fuzzylite6|fuzzylite8]
    ds-jax fuzzy explain ENGINE.fll --inputs 0.3,0.5 [--fired]
    ds-jax reproduce [--out DIR] [--full] [--only fuzzy_controllers,tank,distil,fleet,spatial]
    ds-jax fleet fly --course thesis|random --mode mjx|kinematic --out DIR [...]
    ds-jax fleet sweep --out DIR --axis NAME=V1,V2,... [--courses B] [...]
    ds-jax distil --out DIR [--seed S] [--quick] [--seeds K] [--hidden 6|16,16] [--resume]
    ds-jax export --out DIR [--params FILE] [--inference product|mamdani] [--only NAMES]
                  [--fp16 [--yolo DETECTOR.onnx]]
    ds-jax spatial frame --rgb RGB.png --depth D.png --depth-scale S --intrinsics FX FY CX CY
                         --model M.onnx --json OUT.json
    ds-jax spatial run FOLDER --model M.onnx --out OUT.jsonl [--video OUT.mp4]
    ds-jax spatial ate GT.txt EST.txt [--align se3|sim3|none] [--json OUT.json]
    ds-jax spatial rpe GT.txt EST.txt [--delta N] [--json OUT.json]
    ds-jax spatial mot GT.txt HYP.txt [--distance iou|euclidean] [--threshold 0.5] [--json OUT]
    ds-jax --version

Errors in the user's files or arguments end the program with exit status 2 and one line
``ds-jax: error: ...`` on stderr (no traceback).
"""

from __future__ import annotations

import argparse
import pathlib
import re
import sys

from . import __version__
from ._util import positive_int

PROG = "ds-jax"
_NUMBER_LIST = re.compile(r"^\s*-[0-9.]")


class UsageError(Exception):
    """A problem with the user's input: reported as one line, exit status 2."""


def _fail(message: str):
    print(f"{PROG}: error: {' '.join(str(message).split())}", file=sys.stderr)
    raise SystemExit(2)


def _engine_options(p):
    """--resolution, --duplicate-terms and --semantics of a command that reads an engine."""
    from .fuzzy import SEMANTICS

    p.add_argument("--resolution", type=positive_int, default=None, metavar="N",
                   help="resolution of the integral defuzzifiers whose resolution the file "
                        "does not give (.fis never does; default: the reader's: 100 for "
                        ".fll, fuzzylite's default of the semantics for .fis)")
    p.add_argument("--duplicate-terms", choices=("error", "first", "last", "index"),
                   default=None,
                   help="a variable with two terms of one name: refuse it ('error', .fll's "
                        "default), bind rules to the first (fuzzylite C++) or the last "
                        "(pyfuzzylite 8) such name, or by position ('index', .fis's default, "
                        "as MATLAB)")
    p.add_argument("--semantics", choices=SEMANTICS, default=SEMANTICS[0],
                   help="fuzzylite generation whose results to reproduce (default: "
                        "%(default)s)")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG,
        description="JAX-vectorised fuzzy inference and the methods of Teixeira (UTFPR 2021).")
    p.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", required=True)

    fz = sub.add_parser("fuzzy", help="evaluate, explain, plot or convert a fuzzy engine",
                        description="Evaluate, explain, plot or convert a fuzzy engine: "
                                    "fuzzylite .fll, MATLAB .fis or IEC 61131-7 .fcl (the "
                                    "format is taken from the file's suffix).")
    fsub = fz.add_subparsers(dest="fuzzy_command", metavar="ACTION", required=True)

    ev = fsub.add_parser(
        "eval", help="evaluate an engine on input rows",
        description="Evaluate ENGINE (.fll, .fis or .fcl) on rows of inputs and print one "
                    "row of outputs per "
                    "input row (columns: the output variables). NaN inputs follow fuzzylite "
                    "(no rule fires: the output's default). Rows form a sequence when an "
                    "output locks its previous value.")
    ev.add_argument("engine", metavar="ENGINE", help="engine file: .fll, .fis or .fcl")
    src = ev.add_mutually_exclusive_group(required=True)
    src.add_argument("--inputs", action="append", metavar="X1,X2,...",
                     help="one input row, values in the engine's input order, comma "
                          "separated; repeat for more rows")
    src.add_argument("--inputs-file", metavar="FILE",
                     help=".fld file, or a whitespace/comma separated table with a header of "
                          "input names (any order, extra columns ignored) or no header "
                          "(columns in input order)")
    _engine_options(ev)
    ev.add_argument("--float32", action="store_true",
                    help="compute in float32 (default: float64, jax_enable_x64 on)")
    ev.add_argument("--out", metavar="FILE",
                    help="also write inputs and outputs as an .fld file (full precision)")

    xp = fsub.add_parser("explain", help="which rules fired for one input, and how much",
                         description="Evaluate ENGINE.fll at one input row and print, per "
                                     "rule, its activation degree, whether it fired and its "
                                     "share of each output (ds_jax.fuzzy.explain).")
    xp.add_argument("engine", metavar="ENGINE.fll", help="fuzzylite engine file")
    xp.add_argument("--inputs", required=True, metavar="X1,X2,...",
                    help="the input row, values in the engine's input order")
    xp.add_argument("--fired", action="store_true", help="list only the rules that fired")
    xp.add_argument("--resolution", type=positive_int, default=100, metavar="N",
                    help="as for eval (default: %(default)s)")
    xp.add_argument("--duplicate-terms", choices=("error", "first", "last"), default="error",
                    help="as for eval (default: %(default)s)")

    pl = fsub.add_parser("plot", help="plot membership functions and control surfaces",
                         description="Write ENGINE's membership functions and, per output, "
                                     "a control surface for every input pair its rules read "
                                     "(a curve for single-input outputs), as PNG files.")
    pl.add_argument("engine", metavar="ENGINE", help="engine file: .fll, .fis or .fcl")
    pl.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    pl.add_argument("--inputs", metavar="X1,X2,...",
                    help="also draw the activated and aggregated sets at this input row "
                         "(ENGINE_activation.png)")
    pl.add_argument("--grid", type=positive_int, default=41, metavar="N",
                    help="surface grid points per axis (default: %(default)s)")
    _engine_options(pl)

    cv = fsub.add_parser("convert", help="convert an engine between .fll, .fis and .fcl",
                         description="Read IN and write OUT, each in the format of its "
                                     "suffix (.fll, .fis, .fcl). What OUT's format cannot "
                                     "hold (e.g. chained outputs or lock flags in .fis) is "
                                     "refused with the reason; nothing is written then.")
    cv.add_argument("input", metavar="IN", help="engine file: .fll, .fis or .fcl")
    cv.add_argument("output", metavar="OUT", help="file to write: .fll, .fis or .fcl")
    _engine_options(cv)

    rp = sub.add_parser("reproduce", help="regenerate the thesis's results into a report",
                        description="Run every study (ds_jax.reproduce.STUDIES) and write "
                                    "DIR/report.md with its figures. Exit status 1 when a "
                                    "study failed (the others are still reported).")
    rp.add_argument("--out", default="reproduce-out", metavar="DIR",
                    help="output folder (default: %(default)s)")
    rp.add_argument("--full", action="store_true",
                    help="the thesis's sizes (default: small sizes, minutes on a laptop)")
    rp.add_argument("--quick", action="store_true",
                    help="the default small sizes (kept for compatibility)")
    from .reproduce import names as _study_names

    rp.add_argument("--only", default=None, metavar="NAMES",
                    help="comma-separated studies to run (default: all; names: "
                         f"{', '.join(_study_names())})")

    fl = sub.add_parser("fleet", help="fly the ch.4 fleet, or sweep its settings",
                        description="The quadral-fuzzy fleet of ch.4 (ds_jax.fleet): fly one "
                                    "course, or sweep controller settings over random "
                                    "courses.")
    flsub = fl.add_subparsers(dest="fleet_command", metavar="ACTION", required=True)
    from .fleet import _cli as _fleet_cli

    _fleet_cli.add_parsers(flsub)

    sp = sub.add_parser("spatial", help="DeepSpatial tools (trajectory metrics, ...)",
                        description="DeepSpatial (thesis ch.5-6) tools.")
    ssub = sp.add_subparsers(dest="spatial_command", metavar="ACTION", required=True)
    from .spatial import _cli_frame, _cli_mot, _cli_traj

    _cli_frame.add_parsers(ssub)
    _cli_traj.add_parsers(ssub)
    _cli_mot.add_parsers(ssub)
    from . import _cli_distil

    _cli_distil.add_parsers(sub)
    return p


def _fix_negative_rows(argv: list[str]) -> list[str]:
    """``--inputs -0.3,0.5`` -> ``--inputs=-0.3,0.5`` (argparse would take the value for an
    option)."""
    out, i = [], 0
    while i < len(argv):
        a = argv[i]
        if a == "--inputs" and i + 1 < len(argv) and _NUMBER_LIST.match(argv[i + 1]):
            out.append(f"--inputs={argv[i + 1]}")
            i += 2
            continue
        out.append(a)
        i += 1
    return out


# --------------------------------------------------------------------------- fuzzy

def _load(path: str, resolution: int | None = None, duplicate_terms: str | None = None,
          semantics: str = "fuzzylite6"):
    """The engine of the file ``path`` (.fis or .fcl by its suffix, any other is read as
    FLL); every problem with the file or these options is a UsageError. None: the
    reader's default."""
    from .fuzzy import load, load_fll

    kw = {"semantics": semantics}
    if resolution is not None:
        kw["default_resolution"] = resolution
    if duplicate_terms is not None:
        kw["duplicate_terms"] = duplicate_terms
    suffix = pathlib.Path(path).suffix.lower()
    what = {".fis": ".fis file", ".fcl": ".fcl file"}.get(suffix, "FLL file")
    try:
        return (load if suffix in (".fis", ".fcl") else load_fll)(pathlib.Path(path), **kw)
    except ValueError as e:  # FllError, a bad option value
        msg = str(e)
        raise UsageError(msg if msg.startswith(path) else f"{path}: {msg}") from None
    except TypeError as e:  # an option the format's reader lacks (fuzzy.load says which)
        raise UsageError(f"{path}: {e}") from None
    except OSError as e:
        raise UsageError(_os_error(path, e, what)) from None


def _os_error(path: str, e: OSError, what: str) -> str:
    if isinstance(e, IsADirectoryError):
        return f"{path}: is a directory, not an {what}"
    if isinstance(e, FileNotFoundError):
        return f"{path}: no such file"
    if isinstance(e, PermissionError):
        return f"{path}: permission denied"
    return f"{path}: cannot read it ({e.strerror or e})"


def _number(tok: str, what: str) -> float:
    from .fuzzy import FllError
    from .fuzzy._fll import _number as fll_number

    try:
        return fll_number(tok, None)
    except FllError as e:
        raise UsageError(f"{what}: {tok[:60]!r} is not a number ({e.base})") from None


def _parse_row(text: str, n: int, k: int) -> list[float]:
    toks = [t for t in re.split(r"[,\s]+", text.strip()) if t]
    vals = [_number(t, f"--inputs #{k}") for t in toks]
    if len(vals) != n:
        raise UsageError(f"--inputs #{k}: expected {n} value(s) (one per input), got "
                         f"{len(vals)}: {text[:200]!r}")
    return vals


def _short(names, n: int = 8) -> str:
    shown = [nm if len(nm) <= 30 else nm[:30] + "..." for nm in names[:n]]
    return str(shown) if len(names) <= n else f"{shown[:-1]} ... ({len(names)} names)"


def _read_table(path: str, engine):
    """Input matrix from an .fld file or a whitespace/CSV table (header optional).

    The file is read with the limit of ``ds_jax.fuzzy._fll.MAX_FLD_TEXT`` bytes, in
    chunks (a device such as /dev/zero is refused at its first NUL byte); empty files,
    directories, missing files, binary files and bad rows are each a UsageError.
    """
    import numpy as np

    from .fuzzy import FllError
    from .fuzzy._fll import MAX_FLD_TEXT, parse_fld, read_text

    names = list(engine.input_names)
    p = pathlib.Path(path)
    try:
        text = read_text(p, MAX_FLD_TEXT, "inputs file")
    except FllError as e:
        raise UsageError(str(e)) from None
    except OSError as e:
        raise UsageError(_os_error(path, e, "inputs file")) from None
    if not text.strip():
        raise UsageError(f"{path}: the inputs file is empty")
    if p.suffix.lower() != ".fld":
        text = "\n".join(line.replace(",", " ").replace(";", " ")
                         for line in text.splitlines())
    try:
        header, values = parse_fld(text)
    except FllError as e:
        raise UsageError(f"{path}: {e}") from None
    if values.shape[0] == 0:
        raise UsageError(f"{path}: no data rows (only a header or comments)")
    if header:
        missing = [n for n in names if n not in header]
        if missing:
            raise UsageError(f"{path}: header {_short(header)} lacks input(s) {missing} of "
                             f"engine {engine.name!r}")
        return values[:, [header.index(n) for n in names]]
    if values.shape[1] not in (len(names), len(names) + len(engine.output_names)):
        raise UsageError(f"{path}: rows have {values.shape[1]} columns; expected "
                         f"{len(names)} (inputs {names}) or {len(names)} inputs followed by "
                         f"{len(engine.output_names)} outputs")
    return np.asarray(values[:, :len(names)], dtype=np.float64)


def _format_table(header, rows) -> str:
    cells = [[f"{v:.10g}" for v in r] for r in rows]
    widths = [max([len(h)] + [len(c[j]) for c in cells]) for j, h in enumerate(header)]
    lines = [" ".join(h.rjust(w) for h, w in zip(header, widths)).rstrip()]
    lines += [" ".join(c.rjust(w) for c, w in zip(r, widths)) for r in cells]
    return "\n".join(lines)


def _cmd_eval(args) -> int:
    import jax
    import jax.numpy as jnp
    import numpy as np

    from .fuzzy import evaluate

    if args.out and pathlib.Path(args.out).is_dir():
        raise UsageError(f"--out {args.out}: is a directory; give a file name")
    if not args.float32:
        jax.config.update("jax_enable_x64", True)
    engine = _load(args.engine, args.resolution, args.duplicate_terms, args.semantics)
    names = engine.input_names
    if not names:
        raise UsageError(f"{args.engine}: engine {engine.name!r} has no input variables")
    if args.inputs is not None:
        xs = np.asarray([_parse_row(t, len(names), k + 1) for k, t in enumerate(args.inputs)],
                        dtype=np.float64).reshape(-1, len(names))
    else:
        xs = _read_table(args.inputs_file, engine)
    ys = evaluate(engine, xs, nan_policy="propagate",
                  dtype=jnp.float32 if args.float32 else jnp.float64)
    ys = np.asarray(ys, dtype=np.float64)
    print(_format_table(list(engine.output_names), ys))
    if args.out:
        from ._util import atomic_text

        out = pathlib.Path(args.out)
        if out.parent and not out.parent.exists():
            out.parent.mkdir(parents=True, exist_ok=True)
        header = " ".join(list(names) + list(engine.output_names))
        body = "\n".join(" ".join(repr(float(v)) for v in row)
                         for row in np.concatenate([xs, ys], axis=1))
        atomic_text(out, header + "\n" + body + "\n")  # a kill leaves no half file
    return 0


def _cmd_explain(args) -> int:
    import jax

    from .fuzzy import explain

    jax.config.update("jax_enable_x64", True)
    engine = _load(args.engine, args.resolution, args.duplicate_terms)
    row = _parse_row(args.inputs, len(engine.input_names), 1)
    print(explain(engine, row).table(fired_only=args.fired))
    return 0


def _cmd_plot(args) -> int:
    import jax

    from .fuzzy._plot import plot_engine

    jax.config.update("jax_enable_x64", True)
    engine = _load(args.engine, args.resolution, args.duplicate_terms, args.semantics)
    stem = pathlib.Path(args.engine).stem
    if args.inputs is not None:  # parse before drawing anything
        row = _parse_row(args.inputs, len(engine.input_names), 1)
    paths = plot_engine(engine, args.out, stem, n=args.grid)
    if args.inputs is not None:
        from .fuzzy._plot import _safe, plot_activation

        paths.append(plot_activation(engine, row, pathlib.Path(args.out) /
                                     f"{_safe(stem)}_activation.png"))
    for p in paths:
        print(p)
    return 0


def _cmd_convert(args) -> int:
    import jax

    from .fuzzy import save

    jax.config.update("jax_enable_x64", True)
    engine = _load(args.input, args.resolution, args.duplicate_terms, args.semantics)
    if pathlib.Path(args.output).is_dir():
        raise UsageError(f"{args.output}: is a directory; give a file name")
    try:
        save(engine, args.output)
    except ValueError as e:  # the format cannot hold the engine, or an unknown suffix
        raise UsageError(f"{args.output}: {e}") from None
    except OSError as e:
        raise UsageError(_os_error(args.output, e, "engine file")) from None
    print(args.output)
    from .fuzzy._fis import DEFAULT_RESOLUTION

    res = sorted({v.resolution for v in engine.structure.outputs
                  if v.defuzzifier not in ("WeightedAverage", "WeightedSum", None)})
    if (pathlib.Path(args.output).suffix.lower() == ".fis" and res
            and res[0] != DEFAULT_RESOLUTION[args.semantics]):
        print(f"note: .fis holds no resolution; read {args.output} back with --resolution "
              f"{res[0]} to get the same outputs", file=sys.stderr)
    return 0


def _cmd_reproduce(args) -> int:
    import jax

    from . import reproduce

    jax.config.update("jax_enable_x64", True)
    if args.full and args.quick:
        raise UsageError("--full and --quick exclude each other")
    try:
        studies = reproduce.select(args.only)
    except ValueError as e:
        raise UsageError(str(e)) from None
    rc = reproduce.run(args.out, quick=not args.full, studies=studies)
    out = pathlib.Path(args.out)
    print(f"{out / reproduce.REPORT}" + ("" if rc == 0 else
                                         "  (some studies FAILED: see the report)"))
    print(out / reproduce.HTML_REPORT)
    return rc


# --------------------------------------------------------------------------- main

def main(argv: list[str] | None = None) -> int:
    """Runs the command line ``argv`` (default ``sys.argv[1:]``); returns the exit status.

    Usage errors exit with status 2 (argparse's usage message, or one line
    ``ds-jax: error: ...`` for a bad file or value).
    """
    argv = _fix_negative_rows(list(sys.argv[1:] if argv is None else argv))
    if argv == ["--version"]:  # without building the subcommands' parsers (they import jax)
        print(f"{PROG} {__version__}")
        return 0
    args = _parser().parse_args(argv)
    from .fuzzy import FllError

    handler = {"reproduce": _cmd_reproduce}.get(args.command)
    if args.command == "fuzzy":
        handler = {"eval": _cmd_eval, "plot": _cmd_plot,
                   "explain": _cmd_explain, "convert": _cmd_convert}[args.fuzzy_command]
    elif args.command in ("distil", "export"):
        handler = args.distil_handler
    elif args.command == "fleet":
        from .fleet import _cli as _fleet_cli

        handler = _fleet_cli.handle
    elif args.command == "spatial":
        from .spatial import _cli_frame, _cli_mot, _cli_traj

        handler = (_cli_frame.handle if getattr(args, "frame_handler", None)
                   else _cli_mot.handle if getattr(args, "mot_handler", None)
                   else _cli_traj.handle)
    try:
        return handler(args)
    except UsageError as e:
        _fail(str(e))
    except FllError as e:
        _fail(str(e))
    except FileNotFoundError as e:
        _fail(f"{e.filename}: no such file" if e.filename else str(e))
    except OSError as e:
        _fail(f"{e.filename}: {e.strerror}" if e.filename else str(e))
    except ValueError as e:
        _fail(str(e))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

