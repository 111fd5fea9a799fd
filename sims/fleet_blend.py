"""Choose a learned fleet variant on validation courses (issue 19): blends of two learning
runs' exports and settings of the configuration, each flown on the same random courses of a
validation seed, the best exported for ``sims/fleet_learn.py --stages evaluate``.

Candidates: with A and B two exports (``fleet.load_learned`` folders), the space
``fleet.make_space`` around A and ``θ_B = fleet.params_to_theta(space, B)``, a candidate is
``fleet.theta_to_params(space, α·θ_B)`` (α = 0: A, α = 1: B) with the scalar
``FleetConfig`` fields given by ``--config FIELD=V1,V2,...`` set to one of their values
(``own``: the blend's own; every combination of α and the values is a candidate; each value
inside the field's ``fleet.CONFIG_BOUNDS`` box), and each ``--sp-memory`` value (the
closed loop's ``FlightSetup.sp_memory``, default A's own). Vertices move linearly and are
sorted per term, configuration numbers stay in their boxes: every candidate is a valid
controller.

Each candidate flies ``study.batch`` (the fleet study's flights: MJX with the full SR4000 on
a GPU, the quick kinematic batch on a CPU) on ``--courses`` courses of ``--seed``; the
seed must not be one the study or the CLI evaluates with (2021, 0, 90210). The choice:
most of the four 1,024-course targets met (success ≥ 95 %, flights with a collision
≤ 2 %, within 0.20 m ≥ 80 %, mean time to goal ≤ 110 s); ties broken by the largest
worst margin in standard errors (binomial for the rates, the mean's for the time), then
by the order of the candidates (α, then the values, then ``--sp-memory`` as given: the
first wins). The
chosen candidate is exported to ``OUT/mjx`` (``fleet.learn``'s export format), every
candidate's summary to ``OUT/blend.json``; ``study.batch``'s chunk cache makes a rerun go on.

Run on the H100 (docs/fleet.md, "Fourth variant")::

    python sims/fleet_blend.py --out DIR --b sims/runs/fleet_learn_v3_mjx_cpu \\
        --alphas 0,0.3,0.5,0.7,1 --config leader_wait_m=own,0.12
    python sims/fleet_learn.py --out DIR --stages evaluate --skip-starts

CPU smoke (kinematic quick batch, a few minutes)::

    python sims/fleet_blend.py --out /tmp/fb --b sims/runs/fleet_learn_v3_mjx_cpu \\
        --alphas 0,1 --config leader_wait_m=own,0.12 --courses 4
"""

from __future__ import annotations

import argparse
import math
import pathlib
import sys
import time

#: Issue 19's 1,024-course targets: (summary key, target, "ge" or "le").
TARGETS = (("success", 0.95, "ge"), ("any_collision", 0.02, "le"),
           ("within_020", 0.80, "ge"), ("time_to_goal_s", 110.0, "le"))


def _floats(text: str, what: str, own: bool = False) -> list[float | None]:
    """Comma-separated finite numbers (and, with ``own``, the word ``own`` -> None)."""
    try:
        vals = [None if own and v.strip() == "own" else float(v)
                for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{what}: expected comma-separated numbers"
                                         + (" or 'own'" if own else "")
                                         + f", got {text!r}") from None
    if not vals or not all(v is None or math.isfinite(v) for v in vals):
        raise argparse.ArgumentTypeError(f"{what}: expected finite numbers, got {text!r}")
    return vals


def _ints(text: str) -> list[int]:
    """Comma-separated integers >= 0 (``--sp-memory``)."""
    try:
        vals = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        vals = []
    if not vals or min(vals) < 0:
        raise argparse.ArgumentTypeError(f"--sp-memory: expected comma-separated integers "
                                         f">= 0, got {text!r}")
    return vals


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", required=True, type=pathlib.Path, help="output folder (created)")
    p.add_argument("--a", type=pathlib.Path, default=None, metavar="DIR",
                   help="export A (default: the shipped learned variant)")
    p.add_argument("--b", type=pathlib.Path, required=True, metavar="DIR", help="export B")
    p.add_argument("--alphas", type=lambda s: _floats(s, "--alphas"),
                   default="0,0.2,0.35,0.5,0.65,0.8,1",
                   help="blend weights α (default: %(default)s)")
    p.add_argument("--config", action="append", default=[], metavar="FIELD=V1,V2",
                   help="values of a scalar FleetConfig field ('own': the blend's); "
                        "repeatable (default: none)")
    p.add_argument("--sp-memory", type=_ints, default=None, metavar="M1,M2",
                   help="FlightSetup.sp_memory values (default: A's own)")
    p.add_argument("--seed", type=int, default=2_000_000,
                   help="validation seed of study.batch (default: %(default)s)")
    p.add_argument("--courses", type=int, default=256, help="validation courses (default: 256)")
    return p


def margins(summary: dict) -> list[float]:
    """Each target's margin in standard errors (positive: met). A rate's standard error is
    ``sqrt(max(p(1 - p), 1/n) / n)``: a rate of 0 or 1 counts as uncertain as one event in
    n, not as certain."""
    n = summary["n"]
    out = []
    for key, target, how in TARGETS:
        v = summary[key]
        if key == "time_to_goal_s":  # ds_jax.stats.mean_ci: (mean, 95 % half width, n)
            mean, half, _ = v
            if mean is None or not math.isfinite(mean):
                out.append(-math.inf)
                continue
            se = max(half / 1.96, 1e-9) if math.isfinite(half) else 1e-9
        else:
            mean = v[0]
            se = max(math.sqrt(max(mean * (1 - mean), 1.0 / n) / n), 1e-9)
        out.append((mean - target) / se if how == "ge" else (target - mean) / se)
    return out


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    if args.courses < 1:
        raise SystemExit(f"--courses: expected an int >= 1, got {args.courses}")
    import itertools

    import jax
    import numpy as np

    jax.config.update("jax_enable_x64", True)
    from ds_jax import fleet, io
    from ds_jax.fleet import study

    if args.seed in fleet.RESERVED_SEEDS:
        raise SystemExit(f"--seed: {args.seed} is a seed the study or the CLI evaluates "
                         f"with {fleet.RESERVED_SEEDS}; choose another")
    grid = {}
    for item in args.config:
        field, _, text = item.partition("=")
        if field not in fleet.CONFIG_BOUNDS:
            raise SystemExit(f"--config: {field!r} is not a learned scalar FleetConfig field "
                             f"(one of {sorted(fleet.CONFIG_BOUNDS)})")
        try:
            vals = _floats(text, f"--config {field}", own=True)
        except argparse.ArgumentTypeError as e:
            raise SystemExit(str(e)) from None
        lo, hi = fleet.CONFIG_BOUNDS[field]
        if any(v is not None and not lo <= v <= hi for v in vals):
            raise SystemExit(f"--config {field}: expected 'own' or values in [{lo}, {hi}]")
        grid[field] = vals

    a = fleet.load_learned(args.a) if args.a else study.learned_params()
    sp_memories = args.sp_memory or [fleet.learned_sp_memory(args.a or study.LEARNED_DIR)]
    b = fleet.load_learned(args.b)
    space = fleet.make_space(a[0], a[1])
    theta_b = fleet.params_to_theta(space, b[0], b[1])
    quick = jax.default_backend() != "gpu"
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    doc = {"a": str(args.a or study.LEARNED_DIR), "b": str(args.b), "seed": args.seed,
           "courses": args.courses, "device": str(jax.devices()[0]),
           "physics": "kinematic (quick batch)" if quick else "mjx", "candidates": []}
    best = None
    for alpha in args.alphas:
        params, cfg_alpha = fleet.theta_to_params(space, alpha * np.asarray(theta_b))
        for *combo, sp_memory in itertools.product(*grid.values(), sp_memories):
            cfg = cfg_alpha._replace(**{f: getattr(cfg_alpha, f) * 0 + v
                                        for f, v in zip(grid, combo) if v is not None})
            t0 = time.perf_counter()
            bt = study.batch(out / "cache", quick=quick, variant="learned", progress=False,
                             n_courses=args.courses, seed=args.seed,
                             settings=(params, cfg, a[2]), sp_memory=sp_memory)
            s = study.batch_summary(bt["records"])
            m = margins(s)
            met = sum(v >= 0 for v in m)
            row = {"alpha": alpha, "config": {f: float(getattr(cfg, f)) for f in grid},
                   "sp_memory": sp_memory, "summary": s, "margins_se": m, "targets_met": met,
                   "call_s": time.perf_counter() - t0}
            doc["candidates"].append(row)
            print(f"alpha {alpha:.2f} " + " ".join(f"{f} {v:.3g}" for f, v in
                                                 row["config"].items())
                  + f" sp_memory {sp_memory}: success "
                  f"{s['success'][0]:.3f} collision {s['any_collision'][0]:.3f} within "
                  f"{s['within_020'][0]:.3f} time {s['time_to_goal_s'][0]:.1f} s; "
                  f"{met}/4 met, worst margin {min(m):+.2f} se ({row['call_s']:.0f} s)",
                  flush=True)
            if best is None or (met, min(m)) > (best[0], best[1]):
                best = (met, min(m), row, params, cfg)
            io.atomic_json(out / "blend.json", doc)
    met, worst, row, params, cfg = best
    doc["chosen"] = {"alpha": row["alpha"], "config": row["config"],
                     "sp_memory": row["sp_memory"], "targets_met": met,
                     "worst_margin_se": worst}
    fleet.export_learned(out / "mjx", params, cfg, a[2], sp_memory=row["sp_memory"])
    io.atomic_json(out / "blend.json", doc)
    print(f"chosen: alpha {row['alpha']} {row['config']} sp_memory {row['sp_memory']} "
          f"({met}/4 targets met on "
          f"validation) -> {out / 'mjx'}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
