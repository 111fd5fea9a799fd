"""``ds-jax fleet learn``: argument parsing for :func:`ds_jax.fleet._learn.learn`.

::

    ds-jax fleet learn --out DIR [--generations N] [--population P] [--courses C]
                       [--mode kinematic|mjx] [--seed S] [--method es|grad]
                       [--strategy snes|open_es|sep_cma_es|cma_es] [--sigma X] [--lr X]
                       [--val-courses V] [--test-courses T] [--fixed-courses]
                       [--learn-weights] [--base tuned|design|learned] [--horizon S]
                       [--rays NHxNV] [--points M] [--n-face F] [--chunk K]
                       [--time-weight X] [--margin-weight X] [--margin-m M]

A run resumes from ``DIR/checkpoint.npz`` when it exists (the same settings; a larger
``--generations`` goes on from where it stopped). Bad values exit with status 2 and one
line on stderr (``ds_jax.cli.main`` turns ``ValueError`` into that line).
"""

from __future__ import annotations

from .._util import nonneg_float, nonneg_int, positive_float, positive_int


def add_learn_parser(subparsers) -> None:
    """Adds ``learn`` to the ``ds-jax fleet`` subparsers (sets ``fleet_handler``)."""
    from ._cli import _rays
    from ._learn import METHODS, STRATEGIES

    p = subparsers.add_parser(
        "learn", help="learn the fleet's fuzzy sets and settings over random courses (ES "
                      "or gradient)",
        description="Optimise every membership function of the eight ch.4 engines and the "
                    "numeric FleetConfig settings over batches of random courses, with "
                    "evolution strategies (evosax; pip install 'ds_jax[learn]') or Adam "
                    "through the kinematic model. Writes DIR/checkpoint.npz after every "
                    "generation (an interrupted run resumes from it), DIR/learn.json, "
                    "DIR/learning_curve.png, and at the end DIR/engines/*.fll and "
                    "DIR/config.json. Training, validation and test courses come from "
                    "disjoint seed ranges (1,000,000 and up) that hold none of the "
                    "evaluation seeds (0, 2021, 90210).")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    p.add_argument("--generations", type=positive_int, default=20, metavar="N",
                   help="total generations (ES) or steps (grad) (default: %(default)s)")
    p.add_argument("--population", type=positive_int, default=16, metavar="P",
                   help="ES population (default: %(default)s)")
    p.add_argument("--courses", type=positive_int, default=16, metavar="C",
                   help="training courses per generation (default: %(default)s)")
    p.add_argument("--val-courses", type=positive_int, default=16, metavar="V",
                   help="validation courses (default: %(default)s)")
    p.add_argument("--test-courses", type=nonneg_int, default=32, metavar="T",
                   help="test courses flown at the end (default: %(default)s)")
    p.add_argument("--mode", choices=("kinematic", "mjx"), default="kinematic",
                   help="physics (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0, metavar="S",
                   help="the learner's RNG seed (courses come from the splits; default: "
                        "%(default)s)")
    p.add_argument("--method", choices=METHODS, default="es",
                   help="evolution strategies or gradient (default: %(default)s)")
    p.add_argument("--strategy", choices=STRATEGIES, default="snes",
                   help="ES strategy (default: %(default)s)")
    p.add_argument("--sigma", type=positive_float, default=0.01, metavar="X",
                   help="initial ES standard deviation in θ units, a fraction of each "
                        "universe's width (default: %(default)s)")
    p.add_argument("--lr", type=positive_float, default=0.02, metavar="X",
                   help="Adam learning rate of open_es and grad (default: %(default)s)")
    p.add_argument("--fixed-courses", action="store_true",
                   help="the same training courses every generation (default: fresh ones)")
    p.add_argument("--learn-weights", action="store_true", help="also learn the rule weights")
    p.add_argument("--base", choices=("tuned", "design", "learned"), default="tuned",
                   help="starting controllers, θ = 0 (default: %(default)s)")
    p.add_argument("--horizon", type=positive_float, default=None, metavar="S",
                   help="flight duration, s (default: the study batch's tuned horizon, 170 "
                        "s kinematic, 180 s MJX)")
    p.add_argument("--rays", type=_rays, default=None, metavar="NHxNV",
                   help="sensor rays (default: 44x36 kinematic, 176x144 MJX)")
    p.add_argument("--points", type=positive_int, default=None, metavar="M",
                   help="nearest cloud points given to the controllers (default: 16 "
                        "kinematic, 32 MJX)")
    p.add_argument("--n-face", type=positive_int, default=None, metavar="F",
                   help="self-preservation vectors per cube-face side (default: 2 "
                        "kinematic, 8 MJX)")
    p.add_argument("--chunk", type=positive_int, default=None, metavar="K",
                   help="flights per vmapped block inside the one program (bounds memory; "
                        "default: all)")
    w = _learn_fitness_defaults()
    p.add_argument("--time-weight", type=nonneg_float, default=w.time, metavar="X",
                   help="fitness weight of τ, the time to goal over the horizon (default: "
                        "%(default)s)")
    p.add_argument("--margin-weight", type=nonneg_float, default=w.margin, metavar="X",
                   help="fitness weight of the soft count of flights whose max deviation "
                        "exceeds --margin-m (default: %(default)s)")
    p.add_argument("--margin-m", type=nonneg_float, default=w.margin_m, metavar="M",
                   help="deviation threshold of that term, m (default: %(default)s)")
    p.set_defaults(fleet_handler=cmd_learn)


def _learn_fitness_defaults():
    from ._learn import FitnessWeights

    return FitnessWeights()


def cmd_learn(args) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)
    from . import _learn

    setup = _learn.learn_setup(args.mode)
    if args.horizon is not None:
        setup = setup._replace(horizon_s=float(args.horizon))
    if args.rays is not None:
        setup = setup._replace(sensor=setup.sensor._replace(n_h=args.rays[0],
                                                            n_v=args.rays[1]))
    if args.points is not None:
        setup = setup._replace(n_points=args.points)
    if args.n_face is not None:
        setup = setup._replace(n_face=args.n_face)
    lc = _learn.LearnConfig(
        method=args.method, strategy=args.strategy, generations=args.generations,
        population=args.population, courses=args.courses, val_courses=args.val_courses,
        test_courses=args.test_courses, sigma=args.sigma, lr=args.lr,
        resample=not args.fixed_courses, learn_weights=args.learn_weights, seed=args.seed,
        chunk=args.chunk, fitness=_learn.FitnessWeights(
            time=args.time_weight, margin=args.margin_weight, margin_m=args.margin_m))
    try:
        res = _learn.learn(args.out, lc, setup, base=args.base)
    except ImportError as e:  # the optional evosax: one line, exit 2
        raise ValueError(str(e)) from None
    s = res.summary

    def line(name, d):
        if not d:
            return f"  {name}: —"
        t = d.get("time_to_goal_mean_s")
        return (f"  {name}: fitness {d['fitness']:.1f}, success {100 * d['success']:.1f} %, "
                f"collisions {100 * d['collision']:.1f} %, within 0.20 m "
                f"{100 * d['within_020']:.1f} %, time to goal "
                + (f"{t:.0f} s" if t is not None else "—") + f" (n = {d['n']})")

    print(f"exported {s['exported']} after {s['generations']} generations; "
          f"{s['flights_per_s_median']:.1f} flights/s (median), compile {s['compile_s']:.0f} s")
    for split in ("train", "val", "test"):
        print(line(f"base, {split}", s["base"].get(split)))
        print(line(f"learned, {split}", s["learned"].get(split)))
    print(res.out / "learn.json")
    return 0
