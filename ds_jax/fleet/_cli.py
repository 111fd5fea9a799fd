"""``fly``, ``sweep`` and ``batch`` subcommands (mounted by ``ds_jax.cli`` under ``ds-jax fleet``).

::

    ds-jax fleet fly --course thesis|random --seed S --mode mjx|kinematic --out DIR
                     [--variant tuned|design|learned] [--horizon S (260)]
                     [--sensing sr4000|omniscient]
                     [--rays NHxNV] [--points M] [--sp-memory S] [--sp-map-reach R]
                     [--n-face F] [--dt S] [--substeps K]
    ds-jax fleet sweep --out DIR --axis NAME=V1,V2,... [--axis ...] [--courses B]
                       [--seed S] [--mode kinematic|mjx] [--horizon S] [...]
    ds-jax fleet batch --out DIR [--courses B (1024)] [--chunk K] [--seed S]
                       [--variant both|all|design|tuned|learned] [--quick]

``fly`` writes ``DIR/metrics.json`` (at least ``collisions``, ``max_distance_deviation_m``,
``reached_goal``; every :class:`~ds_jax.fleet._sim.FlightMetrics` field plus the setup),
``DIR/log.npz`` (the 0.2 s log), ``DIR/fig14_paths.png``, ``DIR/fig15_distances.png`` and
``DIR/deviation.png``. ``sweep`` writes ``DIR/sweep.json``, ``DIR/sweep.npz`` and
``DIR/heatmaps.png`` (axis names: ``ds_jax.fleet._sweep``). ``batch`` flies the fleet
study's batch (``ds_jax.fleet.study.batch``) and writes ``DIR/batch.json`` and
``DIR/batch.md``.

Errors in the user's values raise ``ValueError``; ``ds_jax.cli.main`` turns them into one
``ds-jax: error: ...`` line and exit status 2.
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib

from .._util import (
    atomic_savez,
    atomic_text,
    json_default,
    nonneg_int,
    output_lock,
    positive_float,
    positive_int,
)


def _rays(text: str):
    try:
        h, v = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected NHxNV (e.g. 176x144), got {text!r}") \
            from None
    if h < 1 or v < 1:
        raise argparse.ArgumentTypeError(f"expected positive ray counts, got {text!r}")
    return h, v


def _axis(text: str):
    if "=" not in text:
        raise argparse.ArgumentTypeError(f"expected NAME=V1,V2,..., got {text!r}")
    name, vals = text.split("=", 1)
    try:
        values = [float(v) for v in vals.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{name}: expected comma-separated numbers, got "
                                         f"{vals!r}") from None
    if not values:
        raise argparse.ArgumentTypeError(f"{name}: no values")
    return name.strip(), values


def _setup_args(p: argparse.ArgumentParser, mode_default: str, horizon: float,
                variant_default: str = "design"):
    p.add_argument("--mode", choices=("mjx", "kinematic"), default=mode_default,
                   help="physics: MuJoCo MJX or the kinematic surrogate (default: "
                        "%(default)s)")
    p.add_argument("--horizon", type=positive_float, default=horizon, metavar="S",
                   help="flight duration in seconds (default: %(default)s)")
    p.add_argument("--sensing", choices=("sr4000", "omniscient"), default="sr4000",
                   help="the leader's depth sensor, or the exact closest points "
                        "(default: %(default)s)")
    p.add_argument("--rays", type=_rays, default=(176, 144), metavar="NHxNV",
                   help="sensor rays (default: 176x144, the SR4000)")
    p.add_argument("--points", type=positive_int, default=32, metavar="M",
                   help="nearest cloud points given to the controllers (default: "
                        "%(default)s)")
    p.add_argument("--sp-memory", type=nonneg_int, default=None, metavar="S",
                   help="slots of the workers' obstacle map (FlightSetup.sp_memory; 0: none, "
                        "the thesis; default: the variant's, fleet.study.variant_sp_memory)")
    p.add_argument("--sp-map-reach", type=positive_int, default=4, metavar="R",
                   help="cells of 0.25 m each way a worker looks up in the map "
                        "(default: %(default)s; the design's cube needs 5)")
    p.add_argument("--n-face", type=positive_int, default=8, metavar="F",
                   help="self-preservation vectors per cube-face side (6 F^2 vectors; "
                        "default: %(default)s)")
    p.add_argument("--dt", type=float, default=0.002, metavar="S",
                   help="physics time step, s (default: %(default)s)")
    p.add_argument("--substeps", type=positive_int, default=25, metavar="K",
                   help="physics steps per control period (default: %(default)s)")
    p.add_argument("--variant", choices=("design", "tuned", "learned"),
                   default=variant_default,
                   help="controller settings: as designed, ds_jax.fleet.study.TUNED, or the "
                        "shipped learned controllers (fleet.learned_params()) "
                        "(default: %(default)s)")


def add_parsers(subparsers) -> None:
    """Adds the ``fly``, ``sweep`` and ``batch`` parsers to an argparse ``subparsers`` object; each
    sets ``fleet_handler``; call :func:`handle` with the parsed namespace."""
    f = subparsers.add_parser(
        "fly", help="fly one fleet through a course (closed loop)",
        description="Fly the 4-drone quadral-fuzzy fleet (ch.4) through the Fig.14-like "
                    "course or a seeded random course; write metrics.json, the 0.2 s log "
                    "and Fig.14/15-like plots to DIR.")
    f.add_argument("--course", choices=("thesis", "random"), default="thesis",
                   help="course (default: %(default)s)")
    f.add_argument("--seed", type=int, default=0, metavar="S",
                   help="random course and start jitter seed (default: %(default)s)")
    f.add_argument("--jitter", type=float, default=None, metavar="M",
                   help="start-position jitter, m (default: 0 for the thesis course, 0.1 "
                        "for random courses)")
    f.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    # tuned by default: the best settings we have; 260 s: its leader cruises at 0.25 m/s
    _setup_args(f, "mjx", 260.0, "tuned")
    f.set_defaults(fleet_handler=cmd_fly)

    s = subparsers.add_parser(
        "sweep", help="sweep controller settings over a batch of random courses",
        description="Fly B random courses at every point of a grid of settings in one "
                    "compiled program; write collision rates and formation errors "
                    "(sweep.json, sweep.npz, heatmaps.png) to DIR.")
    add_sweep_args(s)
    s.set_defaults(fleet_handler=cmd_sweep)

    b = subparsers.add_parser(
        "batch", help="fly the study's batch of random courses (success and collision rates)",
        description="Fly B seeded random courses × start jitters with the settings of the "
                    "fleet study's batch (MJX and the full SR4000 on a GPU; on a CPU the "
                    "kinematic mode with a 44 × 36 sensor), one vmapped program per chunk; "
                    "write batch.json (per-flight records and the summary with 95 % "
                    "intervals) and batch.md to DIR. Finished chunks are cached in DIR, so "
                    "an interrupted run resumes.")
    b.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    b.add_argument("--courses", type=positive_int, default=1024, metavar="B",
                   help="random courses (default: %(default)s)")
    b.add_argument("--chunk", type=positive_int, default=None, metavar="K",
                   help="flights per compiled call (default: all of them on a GPU, 64 on "
                        "a CPU)")
    b.add_argument("--seed", type=int, default=2021, metavar="S",
                   help="(default: %(default)s, the study's)")
    b.add_argument("--variant", choices=("design", "tuned", "learned", "both", "all"),
                   default="both",
                   help="controller settings; both: design and tuned, all: design, tuned and "
                        "learned (default: %(default)s)")
    b.add_argument("--quick", action="store_true",
                   help="the study's quick settings (shorter horizon; smaller sensor on a CPU)")
    b.set_defaults(fleet_handler=cmd_batch)

    from ._cli_learn import add_learn_parser

    add_learn_parser(subparsers)


def add_sweep_args(s: argparse.ArgumentParser) -> None:
    """The arguments of ``sweep`` (shared with ``training/sweep_fleet.py``)."""
    from ._sweep import AXES

    s.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    s.add_argument("--axis", type=_axis, action="append", metavar="NAME=V1,V2,...",
                   help=f"a swept quantity and its values (repeat; names: {', '.join(AXES)}). "
                        "Default: switch_distance=1.5,2,2.5 and mf:deviation.out0=0.3,0.6,1")
    s.add_argument("--courses", type=positive_int, default=8, metavar="B",
                   help="random courses per grid point (default: %(default)s)")
    s.add_argument("--seed", type=int, default=0, metavar="S", help="(default: %(default)s)")
    _setup_args(s, "kinematic", 60.0)
    s.set_defaults(rays=(44, 36), n_face=4)


def _setup(args):
    """The validated :class:`~ds_jax.fleet._sim.FlightSetup` of the flags (ValueError for
    bad values or a horizon whose log would not fit in memory, before anything is written
    or allocated)."""
    from . import study
    from ._sensing import SR4000
    from ._sim import FlightSetup, check_setup

    nh, nv = args.rays
    sp_memory = (study.variant_sp_memory(args.variant) if args.sp_memory is None
                 else args.sp_memory)
    return check_setup(FlightSetup(
        mode=args.mode, horizon_s=float(args.horizon), sensing=args.sensing,
        sensor=SR4000._replace(n_h=nh, n_v=nv), n_points=args.points, n_face=args.n_face,
        sp_memory=sp_memory, sp_map_reach=args.sp_map_reach,
        dt=float(args.dt), substeps=args.substeps,
        log_positions=getattr(args, "fleet_handler", None) is cmd_fly))


def _write_json(path, doc) -> None:
    """``doc`` as JSON with NaN written as null (strict JSON readers), atomically."""
    atomic_text(path, json.dumps(doc, indent=1, default=json_default).replace("NaN", "null")
                + "\n")


def cmd_fly(args) -> int:
    import jax
    import numpy as np

    jax.config.update("jax_enable_x64", True)
    setup = _setup(args)
    jitter = args.jitter if args.jitter is not None else (0.0 if args.course == "thesis"
                                                          else 0.1)
    if not np.isfinite(jitter) or jitter < 0:
        raise ValueError(f"--jitter: expected a finite value >= 0, got {jitter}")
    with output_lock(args.out):
        return _fly(args, setup, jitter)


def _fly(args, setup, jitter) -> int:
    import jax
    import numpy as np

    from . import study
    from ._scene import random_course, thesis_course
    from ._sim import cached_flight, metrics_dict

    out = pathlib.Path(args.out)
    if args.course == "thesis":
        course = thesis_course(setup.capacity)
    else:
        course = random_course(jax.random.key(args.seed), setup.capacity)
    fly = cached_flight(setup)
    p, c, f = study.flight_settings(args.variant)
    f = f._replace(start_jitter=f.start_jitter * 0 + jitter)
    flight = fly(jax.random.fold_in(jax.random.key(args.seed), 1), p, c, course, f)
    jax.block_until_ready(flight)
    metrics = metrics_dict(flight.metrics)
    log = {k: np.asarray(v) for k, v in flight.log._asdict().items()}
    doc = dict(metrics)
    doc.update({"course": args.course, "seed": args.seed, "variant": args.variant,
                "setup": study._setup_dict(setup), "start_jitter_m": jitter,
                "thesis_max_deviation_m": study.THESIS["max_deviation_m"]})
    _write_json(out / "metrics.json", doc)
    atomic_savez(out / "log.npz", compressed=True, **log)
    cd = {"start": np.asarray(course.start), "goal": np.asarray(course.goal),
          "obstacles": course.obstacles}
    title = f"{args.course} course, {args.mode}, {args.variant}"
    study.plot_paths(log, cd, out / "fig14_paths.png", title)
    study.plot_distances(log, out / "fig15_distances.png", study.formation_distances(c), title)
    study.plot_deviation(log, out / "deviation.png", title=title)
    print(f"collisions {metrics['collisions']}  max_distance_deviation_m "
          f"{metrics['max_distance_deviation_m']:.3f}  reached_goal {metrics['reached_goal']}")
    print(out / "metrics.json")
    return 0


def cmd_sweep(args) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)
    from ._sim import SWEEP_LOG_FIELDS, check_memory
    from ._sweep import check_axes

    axes = dict(args.axis) if args.axis else {"switch_distance": [1.5, 2.0, 2.5],
                                              "mf:deviation.out0": [0.3, 0.6, 1.0]}
    axes = check_axes(axes)
    setup = _setup(args)
    b = args.courses
    n_points = math.prod(len(v) for v in axes.values())
    check_memory(setup, n_points * b, courses=b, fields=SWEEP_LOG_FIELDS, what="sweep")
    with output_lock(args.out):
        return _sweep(args, setup, axes, b)


def _sweep(args, setup, axes, b) -> int:
    import jax
    import numpy as np

    from . import study
    from ._scene import random_course
    from ._sim import cached_flight
    from ._sweep import plot_heatmaps, sweep

    out = pathlib.Path(args.out)
    fly = cached_flight(setup)
    keys = jax.random.split(jax.random.key(args.seed), 2 * b)
    courses = jax.vmap(lambda k: random_course(k, setup.capacity))(keys[:b])
    p, c, f = study.flight_settings(args.variant)
    f = f._replace(start_jitter=f.start_jitter * 0 + 0.1)
    res = sweep(fly, keys[b:], p, c, courses, axes, f)
    atomic_savez(out / "sweep.npz", compressed=True,
                 **{f"axis:{k}": v for k, v in res.axes.items()},
                 **{f"metric:{k}": v for k, v in res.metrics.items()})
    doc = {"axes": {k: v.tolist() for k, v in res.axes.items()}, "courses": b,
           "seed": args.seed, "setup": study._setup_dict(setup), "variant": args.variant}
    for k in ("collision_rate", "success_rate", "deviation_p95_m", "max_deviation_m",
              "first_avoid_s", "time_to_goal_s"):
        a = np.asarray(getattr(res, k), float)
        doc[k] = np.where(np.isfinite(a), a, np.nan).tolist()
    _write_json(out / "sweep.json", doc)
    plot_heatmaps(res, out / "heatmaps.png", f"{b} random courses, {setup.mode}")
    print(out / "sweep.json")
    return 0


def cmd_batch(args) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)
    with output_lock(args.out):
        return _batch(args)


def _batch(args) -> int:
    from . import study

    out = pathlib.Path(args.out)
    variants = {"both": ("design", "tuned"), "all": ("design", "tuned", "learned")}.get(
        args.variant, (args.variant,))
    doc, summs = {}, {}
    for v in variants:
        bt = study.batch(out, args.quick, v, n_courses=args.courses, chunk=args.chunk,
                         seed=args.seed)
        summs[v] = study.batch_summary(bt["records"])
        doc[v] = dict(bt, summary=summs[v])
        print(f"{v}: {bt['b']} courses, {bt['physics']} on {bt['device']}, "
              f"{bt['wall_s']:.1f} s flying (first chunk {bt['first_chunk_s']:.1f} s)")
    _write_json(out / "batch.json", doc)
    table = "\n".join(study.batch_table(summs)) + "\n"
    atomic_text(out / "batch.md", table)
    print(table, end="")
    print(out / "batch.json")
    return 0


def handle(args) -> int:
    """Runs the parsed ``fly``/``sweep``/``batch`` command."""
    return args.fleet_handler(args)


def main(argv=None) -> int:
    """Standalone entry point (``python -m ds_jax.fleet._cli fly ...``)."""
    import sys

    p = argparse.ArgumentParser(prog="ds-jax fleet")
    sub = p.add_subparsers(dest="fleet_command", metavar="ACTION", required=True)
    add_parsers(sub)
    args = p.parse_args(argv)
    try:
        return handle(args)
    except (ValueError, OSError) as e:
        print(f"ds-jax: error: {' '.join(str(e).split())}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
