"""Batched tank study (thesis ch.3): tanks of several diameters seen from several placements
(so several observed shares), sensor-noise levels and outlier rates, each through the whole
§4 pipeline (sensors, fusion, robust sphere fit, layout, predicted grid, confidence) in one
vmapped program per chunk of tanks (:func:`ds_jax.tank.study.batch`, the report's batch).

Usage::

    python sims/tank_batch.py --out runs/tank_batch            # 4 × 3 × 3 × 3 × 3 = 324 tanks
    python sims/tank_batch.py --quick --out runs/tank_quick    # 4 × 2 × 2 × 2 = 32 tanks

Grid: diameters 6, 10, 14.6, 18.25 m; the robot 0.6, 1.0 (and 1.4) × the thesis's 3.930 m up
the shell; noise 0.5, 1, 2 × the Table 1 errors (quick 1, 2); outliers 0, 5, 10 % (quick 0,
10 %); 3 seeds (quick 1). Sensors decimated ×4 (quick ×8).

Writes ``OUT/tank_batch.json`` (one record per tank: diameter, placement, noise, outliers,
seed, radius error dr_mm, centre error dc_mm, observed share, fused points; tanks/s) and
``OUT/tank_batch.png`` (|radius error| and observed share against the diameter, per
placement), and prints the table.

Full run (``python sims/tank_batch.py --out /tmp/tank_full``; AMD EPYC, 2 usable cores shared
with other work, 2026-12-24): 324 tanks in 78.8 s, 11.7 tanks/s after the first chunk;
|radius error| 5.3-5.9 mm on the 6 m tanks, 11-14 mm at 10 m, 18-19 mm at 14.6 m, 24-26 mm
at 18.25 m (means over noise 0.5-2 × Table 1, outliers 0-10 %, 3 seeds); observed share
12.9 % (6 m) falling to 6.4 % (18.25 m), the placement changing it by < 0.1 point.
"""

from __future__ import annotations

import argparse
import math
import pathlib
import sys
import time


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    p.add_argument("--quick", action="store_true",
                   help="32 tanks, sensors decimated ×8 (default: the full 324 tanks, ×4)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p.parse_args(argv)


def _mean_ci(v) -> tuple[float, float]:
    """Mean and normal 95 % half width (``ds_jax.stats.mean_ci``)."""
    from ds_jax.stats import mean_ci

    m, h, _ = mean_ci(v)
    return m, h


def summary_table(rows) -> list[str]:
    """Markdown lines: one row per (diameter, placement), mean ± 95 % over the others."""
    lines = ["| diameter [m] | placement [× 3.930 m] | tanks | \\|Δr\\| [mm] | Δc [mm] | "
             "observed [%] |", "|---|---|---|---|---|---|"]
    for d in sorted({r["diameter"] for r in rows}):
        for pl in sorted({r["placement"] for r in rows}):
            sel = [r for r in rows if r["diameter"] == d and r["placement"] == pl]
            cells = [_mean_ci([abs(r["dr_mm"]) for r in sel]), _mean_ci([r["dc_mm"] for r in sel]),
                     _mean_ci([100 * r["observed"] for r in sel])]
            lines.append(f"| {d:g} | {pl:g} | {len(sel)} | "
                         + " | ".join(f"{m:.2f} ± {h:.2f}" for m, h in cells) + " |")
    return lines


def plot(rows, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(1, 2, figsize=(10.5, 4.2))
    diameters = sorted({r["diameter"] for r in rows})
    for j, pl in enumerate(sorted({r["placement"] for r in rows})):
        for ax, key, scale in ((axs[0], "dr_mm", None), (axs[1], "observed", 100.0)):
            stats = [_mean_ci([abs(r[key]) * (scale or 1.0) for r in rows
                               if r["diameter"] == d and r["placement"] == pl])
                     for d in diameters]
            ax.errorbar([d + 0.15 * (j - 1) for d in diameters], [m for m, _ in stats],
                        yerr=[0.0 if math.isnan(h) else h for _, h in stats], fmt="o-",
                        capsize=3, label=f"robot {pl:g} × 3.930 m up the shell")
    axs[0].set_ylabel("|radius error| [mm]")
    axs[1].set_ylabel("observed voxels [% of the predicted grid]")
    for ax in axs:
        ax.set_xlabel("tank diameter [m]")
        ax.grid(alpha=0.3)
    axs[1].legend(fontsize=8)
    fig.suptitle(f"{len(rows)} batched tanks: mean with 95 % interval over noise, outliers "
                 "and seeds")
    fig.tight_layout()
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def main(argv=None) -> int:
    args = parse_args(argv)
    import jax

    from ds_jax import io
    from ds_jax.tank import study

    jax.config.update("jax_enable_x64", True)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    res = study.batch(out, args.quick, progress=not args.no_progress)
    wall = time.perf_counter() - t0
    doc = {**res, "quick": bool(args.quick), "wall_s": wall,
           "device": jax.devices()[0].device_kind}
    io.atomic_json(out / "tank_batch.json", doc)
    plot(res["rows"], out / "tank_batch.png")
    tps = res["tanks_per_s"]
    print("\n".join(summary_table(res["rows"])))
    print(f"{len(res['rows'])} tanks in {wall:.1f} s"
          + ("" if tps is None else f" ({tps:.1f} tanks/s after the first chunk)")
          + f" on {doc['device']}")
    print(out / "tank_batch.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
