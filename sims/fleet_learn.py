"""The learned-fleet run (issue 19): learn every fuzzy set of the fleet over random courses
in kinematic mode, optionally go on in MJX, then confirm in MJX on the study's courses.

Stages (``--stages``, in this order; each is resumable: rerun the same command and it goes
on from the last finished generation or the last cached batch chunk):

* ``kinematic`` — :func:`ds_jax.fleet.learn` into ``OUT/kinematic`` (SNES, the kinematic
  learning setup ``fleet.learn_setup("kinematic")``) from ``--base``;
* ``mjx`` — the same into ``OUT/mjx``, in MJX physics, from the kinematic stage's export
  (without one: from ``--base-dir`` or ``--base``; ``--mjx-generations 0``: skipped);
* ``evaluate`` — the result (the last stage's export), ``tuned`` and ``design`` on the fleet
  study's random courses (``--eval-seed``, default the study's 2021; 1,024 MJX courses with
  the full SR4000 on a GPU, the quick kinematic batch on a CPU) and, unless
  ``--skip-starts``, the result and ``tuned`` on the thesis course from 8 jittered starts
  (MJX, full SR4000), written to ``OUT/evaluate.json``.

``--budget-s`` stops a learning stage cleanly after the generation that passes it (exit 0;
rerun to go on): for device calls with a time limit.

The runs made with it (docs/fleet.md, "Second run" and "Third run"; each folder's README
names its command, machine and time): ``sims/runs/fleet_learn_v2_cpu`` (kinematic, 2-core CPU,
33 min) and ``sims/runs/fleet_learn_v3_mjx_cpu`` (MJX from the second, 2-core CPU, 39 min);
both evaluated on the study's 1,024 MJX courses on an H100 with::

    python sims/fleet_learn.py --out DIR --stages evaluate --skip-starts   # export in DIR/mjx

The shipped ``learned`` (``sims/runs/fleet_map_v5_h100``) is the second with the leader's
formation feedback, a smaller self-preservation cube and the workers' obstacle map
(``FlightSetup.sp_memory``), chosen on validation courses by ``sims/fleet_blend.py``, which
writes its choice to ``DIR/mjx`` for the same evaluate stage (the evaluate stage flies an
export's own ``sp_memory``; the learning stages fly without the map). The CPU checks of
issue 19::

    python sims/fleet_learn.py --out DIR --stages evaluate --eval-courses 32 --eval-seed 90210

A device-sized run from the shipped variant (not made yet)::

    python sims/fleet_learn.py --out DIR --stages mjx,evaluate --base learned \\
        --mjx-generations 30 --mjx-population 32 --mjx-courses 32 --budget-s 500

Quick (CPU smoke, a minute or two)::

    python sims/fleet_learn.py --out /tmp/fl --quick
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys
import time


class _Budget(Exception):
    pass


def _nonneg(text: str) -> float:
    """argparse type of the fitness weights: a finite number >= 0 (as FitnessWeights)."""
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not (math.isfinite(v) and v >= 0):
        raise argparse.ArgumentTypeError(f"expected a finite number >= 0, got {text!r}")
    return v


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", required=True, type=pathlib.Path, help="output folder (created)")
    p.add_argument("--quick", action="store_true",
                   help="CPU smoke sizes: 2 generations of 4 x 2 courses, short flights")
    p.add_argument("--stages", default="kinematic,mjx,evaluate",
                   help="comma-separated stages (default: %(default)s)")
    p.add_argument("--base", default="tuned", choices=("tuned", "design", "learned"),
                   help="starting controllers of the kinematic stage (default: %(default)s)")
    p.add_argument("--base-dir", type=pathlib.Path, default=None, metavar="DIR",
                   help="start the kinematic stage from a learning run's export (DIR/config.json "
                        "and DIR/engines) instead of --base")
    p.add_argument("--leader-speed", type=float, default=None, metavar="M_S",
                   help="start the kinematic stage with the leader's vx universe scaled to "
                        "[0, M_S] m/s (the learned UNIVERSE_BOUNDS entry; default: the base's)")
    p.add_argument("--generations", type=int, default=30)
    p.add_argument("--population", type=int, default=64)
    p.add_argument("--courses", type=int, default=64)
    p.add_argument("--val-courses", type=int, default=64)
    p.add_argument("--test-courses", type=int, default=256)
    p.add_argument("--sigma", type=float, default=0.01)
    p.add_argument("--mjx-generations", type=int, default=0)
    p.add_argument("--mjx-population", type=int, default=16)
    p.add_argument("--mjx-courses", type=int, default=16)
    p.add_argument("--mjx-rays", default="44x36", help="MJX stage's sensor rays NHxNV")
    p.add_argument("--mjx-points", type=int, default=16)
    p.add_argument("--mjx-n-face", type=int, default=2)
    p.add_argument("--eval-seed", type=int, default=2021,
                   help="seed of the evaluation's random courses (default: the study's "
                        "%(default)s; 90210 with --eval-courses 32 on a CPU: issue 19's quick "
                        "batch)")
    p.add_argument("--eval-courses", type=int, default=None,
                   help="random courses of the evaluation (default: the study's, 1,024 on "
                        "a GPU, 16 on a CPU)")
    p.add_argument("--skip-starts", action="store_true",
                   help="evaluate on the random courses only (not the thesis course's 8 starts)")
    p.add_argument("--budget-s", type=float, default=None,
                   help="stop a learning stage after the generation that passes this many "
                        "seconds (rerun to go on)")
    p.add_argument("--finish-on-budget", action="store_true",
                   help="when --budget-s stops a learning stage, export what it has and go on "
                        "to the next stage")
    p.add_argument("--time-weight", type=_nonneg, default=None, metavar="X",
                   help="fitness weight of the time to goal (default: FitnessWeights().time)")
    p.add_argument("--margin-m", type=_nonneg, default=None, metavar="M",
                   help="deviation threshold of the fitness's margin term, m (default: "
                        "FitnessWeights().margin_m)")
    p.add_argument("--seed", type=int, default=0)
    return p


def _stop_after(budget_s, t0):
    def on_generation(gen, rec):
        if budget_s is not None and time.perf_counter() - t0 > budget_s:
            raise _Budget(gen)
    return on_generation


def _learn_stage(fleet, folder, lc, setup, base, budget_s, t0, finish=False) -> bool:
    """True when the stage finished (its export exists). ``finish``: when the budget stops
    it, export what it has (the stage counts as done at that many generations; a rerun with
    a larger ``--generations`` goes on from the checkpoint)."""
    if (folder / "config.json").exists() and (folder / "learn.json").exists():
        doc = json.loads((folder / "learn.json").read_text())
        if doc.get("summary") and len(doc.get("history", [])) >= lc.generations:
            print(f"{folder.name}: done ({len(doc['history'])} generations)", flush=True)
            return True
    try:
        res = fleet.learn(folder, lc, setup, base=base, on_generation=_stop_after(budget_s, t0))
    except _Budget as b:
        print(f"{folder.name}: stopped after generation {b.args[0]} (budget); rerun to go on",
              flush=True)
        if not finish:
            return False
        res = fleet.learn(folder, lc._replace(generations=int(b.args[0])), setup, base=base,
                          progress=False)
    for split in ("val", "test"):
        for who in ("base", "learned"):
            s = res.summary.get(who, {}).get(split)
            if s:
                print(f"{folder.name} {who:7s} {split}: success {s['success']:.3f} collision "
                      f"{s['collision']:.3f} within 0.20 m {s['within_020']:.3f} time "
                      f"{s['time_to_goal_mean_s']}", flush=True)
    return True


def _evaluate(fleet, study, out, result_dir, quick, n_courses, starts=True, seed=2021):
    import jax

    from ds_jax import io

    learned = fleet.load_learned(result_dir)
    sp_memory = fleet.learned_sp_memory(result_dir)
    doc = {"result": str(result_dir), "sp_memory": sp_memory, "device": str(jax.devices()[0]),
           "seed": seed, "batch": {},
           "starts": {}}
    cache = out / "evaluate_cache"
    for v in ("learned", "tuned", "design"):
        t0 = time.perf_counter()
        bt = study.batch(cache, quick=quick, variant=v, progress=False, n_courses=n_courses,
                         seed=seed, settings=learned if v == "learned" else None,
                         sp_memory=sp_memory if v == "learned" else 0)
        doc["batch"][v] = {"summary": study.batch_summary(bt["records"]),
                           "wall_s": bt["wall_s"], "call_s": time.perf_counter() - t0,
                           "physics": bt["physics"], "setup": bt["setup"]}
        s = doc["batch"][v]["summary"]
        print(f"batch {v:7s}: success {s['success'][0]:.3f} collision "
              f"{s['any_collision'][0]:.3f} within 0.20 m {s['within_020'][0]:.3f} time "
              f"{s['time_to_goal_s'][0]:.1f} s ({bt['wall_s']:.1f} s)", flush=True)
        io.atomic_json(out / "evaluate.json", doc)
    if starts:
        for v in ("learned", "tuned"):
            st = study.thesis_starts(variant=v, settings=learned if v == "learned" else None,
                                     sp_memory=sp_memory if v == "learned" else 0)
            dev = [r["max_distance_deviation_m"] for r in st["records"]]
            col = [r["collisions"] for r in st["records"]]
            doc["starts"][v] = {"records": st["records"], "wall_s": st["wall_s"],
                                "within_020": sum(d is not None and d <= 0.20 for d in dev),
                                "with_collision": sum(c > 0 for c in col)}
            print(f"thesis course, 8 starts, {v}: {doc['starts'][v]['within_020']} within "
                  f"0.20 m, {doc['starts'][v]['with_collision']} with a collision; max dev "
                  + ", ".join(f"{d:.3f}" for d in dev), flush=True)
            io.atomic_json(out / "evaluate.json", doc)
    return doc


def _with_leader_speed(fleet, study, variant, speed):
    """The variant's ``(params, cfg, fcfg)`` with the leader's vx universe at [0, speed]
    (``fleet.apply_settings``' ``mf:`` scaling on top of the variant, inside the learned
    box)."""
    import numpy as np

    lo, hi = fleet.UNIVERSE_BOUNDS["leader_position.out0"]
    if not lo <= speed <= hi:
        raise SystemExit(f"--leader-speed: expected a value in [{lo:g}, {hi:g}] m/s, got {speed}")
    p, c, f = study.flight_settings(variant)
    x0 = float(np.asarray(p.leader_position.outputs[0].range)[1])
    return fleet.apply_settings(p, c, f, ["mf:leader_position.out0"], [speed / x0])


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    from ds_jax import fleet
    from ds_jax.fleet import study

    stages = [s.strip() for s in args.stages.split(",") if s.strip()]
    bad = set(stages) - {"kinematic", "mjx", "evaluate"}
    if bad:
        raise SystemExit(f"--stages: unknown stage(s) {sorted(bad)}")
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    if args.quick:
        kin = fleet.LearnConfig(generations=2, population=4, courses=2, val_courses=2,
                                test_courses=2, sigma=args.sigma, seed=args.seed)
        setup = fleet.learn_setup("kinematic")._replace(horizon_s=6.0)
    else:
        kin = fleet.LearnConfig(generations=args.generations, population=args.population,
                                courses=args.courses, val_courses=args.val_courses,
                                test_courses=args.test_courses, sigma=args.sigma,
                                seed=args.seed)
        setup = fleet.learn_setup("kinematic")
    given = {k: v for k, v in (("time", args.time_weight), ("margin_m", args.margin_m))
             if v is not None}
    if given:
        kin = kin._replace(fitness=kin.fitness._replace(**given))
    result = None
    if args.base_dir is not None:
        if args.leader_speed is not None:
            raise SystemExit("--base-dir and --leader-speed: give one of them")
        base = fleet.load_learned(args.base_dir)
    else:
        base = args.base if args.leader_speed is None else _with_leader_speed(
            fleet, study, args.base, args.leader_speed)
    if "kinematic" in stages:
        if not _learn_stage(fleet, out / "kinematic", kin, setup, base, args.budget_s, t0,
                            args.finish_on_budget):
            return 0
        result = out / "kinematic"
    if "mjx" in stages and args.mjx_generations > 0:
        nh, nv = (int(x) for x in args.mjx_rays.lower().split("x"))
        msetup = fleet.learn_setup("mjx")
        msetup = msetup._replace(sensor=msetup.sensor._replace(n_h=nh, n_v=nv),
                                 n_points=args.mjx_points, n_face=args.mjx_n_face)
        mlc = kin._replace(generations=args.mjx_generations, population=args.mjx_population,
                           courses=args.mjx_courses, val_courses=args.mjx_courses,
                           test_courses=min(args.test_courses, 64))
        if "kinematic" in stages or (out / "kinematic" / "config.json").exists():
            base = fleet.load_learned(out / "kinematic")
        if not _learn_stage(fleet, out / "mjx", mlc, msetup, base, args.budget_s, t0,
                            args.finish_on_budget):
            return 0
        result = out / "mjx"
    if "evaluate" in stages:
        if result is None:
            result = out / ("mjx" if (out / "mjx" / "config.json").exists() else "kinematic")
        _evaluate(fleet, study, out, result, args.quick or jax.default_backend() != "gpu",
                  args.eval_courses or (2 if args.quick else None),
                  not (args.skip_starts or args.quick), args.eval_seed)
    print(f"done in {time.perf_counter() - t0:.0f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
