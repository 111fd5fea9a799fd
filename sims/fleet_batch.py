"""Random-course fleet batch (thesis ch.4): the leader and three workers flown closed loop
over B random obstacle courses at once, for each controller variant (as designed, tuned,
learned), with success and collision rates (95 % Wilson intervals) and the worker–leader
distance deviation against the thesis's 20 cm (:func:`ds_jax.fleet.study.batch`, the
report's batch).

Usage::

    python sims/fleet_batch.py --out runs/fleet_batch                   # GPU: 1,024 MJX courses
    python sims/fleet_batch.py --quick --out runs/fleet_quick           # CPU: 16 kinematic courses
    python sims/fleet_batch.py --quick --courses 4 --variants tuned --out /tmp/fb

Physics: MJX on a GPU (horizon 90 s as designed, 180 s tuned/learned), else the kinematic
loop with the SR4000 decimated to 44 × 36 rays (quick: 60/170 s, 16 courses). Courses and
start jitter from ``key(--seed)``; chunks are cached in ``OUT/`` (a rerun flies nothing).

Writes ``OUT/fleet_batch.json`` (per variant: the setup, per-flight records, the summary)
and ``OUT/fleet_batch.png`` (success and collision rates with intervals; the distribution
of each flight's maximum distance deviation), and prints the table.

Full run (H200, 2026-12-24, seed 2021, 1,024 MJX courses, the study's batch, docs/fleet.md):
success 66.6 % tuned, 97.7 % learned; collisions 24.8 % tuned, 2.3 % learned. Quick run
(``--quick --variants design,tuned``, AMD EPYC 2 cores, 16 kinematic courses, reusing the
quick report's cached chunks): success 0.0 % [0.0, 19.4] as designed, 56.2 % [33.2, 76.9]
tuned; max deviation ≤ 0.20 m 0.0 % and 43.8 %.
"""

from __future__ import annotations

import argparse
import pathlib
import sys

VARIANT_NAMES = ("design", "tuned", "learned")
LABELS = {"design": "as designed", "tuned": "tuned", "learned": "learned"}
SEED = 2021  # the study's batch seed
THESIS_LIMIT_M = 0.20  # ch.4 §IV: worker-leader distance deviation "a maximum of 20 cm"


def _variants(text: str) -> tuple[str, ...]:
    names = tuple(t.strip() for t in text.split(",") if t.strip())
    bad = [n for n in names if n not in VARIANT_NAMES]
    if bad or not names:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated variants from {', '.join(VARIANT_NAMES)}, got {text!r}")
    return names


def _positive(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        v = 0
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return v


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    p.add_argument("--quick", action="store_true",
                   help="CPU size: 16 kinematic courses, shorter horizons")
    p.add_argument("--courses", type=_positive, default=None, metavar="B",
                   help="number of random courses (default: 1,024; --quick 16)")
    p.add_argument("--chunk", type=_positive, default=None, metavar="C",
                   help="courses per compiled call (default: all on a GPU, else 16/64)")
    p.add_argument("--variants", type=_variants, default=VARIANT_NAMES, metavar="V[,V...]",
                   help=f"controller variants (default: {','.join(VARIANT_NAMES)})")
    p.add_argument("--seed", type=int, default=SEED,
                   help="courses and start jitter seed (default: %(default)s)")
    p.add_argument("--no-progress", action="store_true", help="no progress lines")
    return p.parse_args(argv)


def plot(summs: dict, records: dict, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4.2))
    keys = (("success", "success"), ("any_collision", "≥ 1 collision"),
            ("within_020", "max deviation ≤ 0.20 m"))
    width = 0.8 / len(summs)
    for j, (v, s) in enumerate(summs.items()):
        x = np.arange(len(keys)) + (j - (len(summs) - 1) / 2) * width
        p = np.array([100 * s[k][0] for k, _ in keys])
        lo = np.array([100 * s[k][1] for k, _ in keys])
        hi = np.array([100 * s[k][2] for k, _ in keys])
        ax.bar(x, p, width, yerr=[p - lo, hi - p], capsize=3, label=LABELS[v])
        dev = [r["max_distance_deviation_m"] for r in records[v]
               if r["max_distance_deviation_m"] is not None]
        if dev:
            bx.hist(dev, bins=20, histtype="step", lw=1.8, label=f"{LABELS[v]} (n = {len(dev)})")
    ax.set_xticks(np.arange(len(keys)), [lab for _, lab in keys])
    ax.set_ylabel("flights [%] (95 % Wilson interval)")
    ax.set_ylim(0, 105)
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    bx.axvline(THESIS_LIMIT_M, color="k", ls="--", lw=1, label="thesis limit 0.20 m")
    bx.set_xlabel("max worker–leader distance deviation of a flight [m]")
    bx.set_ylabel("flights")
    bx.legend(fontsize=8)
    bx.grid(alpha=0.3)
    n = next(iter(summs.values()))["n"]
    fig.suptitle(f"fleet on {n} random courses")
    fig.tight_layout()
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def main(argv=None) -> int:
    args = parse_args(argv)
    import jax

    from ds_jax import io
    from ds_jax.fleet import study

    jax.config.update("jax_enable_x64", True)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    doc, summs, records = {}, {}, {}
    # only what the command line changed (the study's defaults otherwise)
    given = {k: val for k, val in (("n_courses", args.courses), ("chunk", args.chunk),
                                   ("seed", None if args.seed == SEED else args.seed))
             if val is not None}
    for v in args.variants:
        if not args.no_progress:
            print(f"{LABELS[v]}:", flush=True)
        bt = study.batch(out, args.quick, v, progress=not args.no_progress, **given)
        summs[v] = study.batch_summary(bt["records"])
        records[v] = bt["records"]
        doc[v] = {**bt, "summary": summs[v]}
        print(f"{LABELS[v]}: {bt['b']} courses, {bt['physics']} on {bt['device']}, "
              f"{bt['wall_s']:.1f} s flying (first chunk {bt['first_chunk_s']:.1f} s)")
    io.atomic_json(out / "fleet_batch.json", doc)
    plot(summs, records, out / "fleet_batch.png")
    print("\n".join(study.batch_table(summs)))
    print(out / "fleet_batch.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
