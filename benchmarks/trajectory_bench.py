"""Trajectory metrics (``ds_jax.spatial.ate`` / ``rpe``) against evo, same data, same run.

::

    python benchmarks/trajectory_bench.py                 # fr2/desk ORB vs ground truth
    python benchmarks/trajectory_bench.py --gt GT --est EST --repeats 5 --no-write

Each row is one evo setting on one TUM pair: ds_jax's time (association from loaded
trajectories + alignment + pair search + errors; the minimum of ``--repeats`` calls) and,
where evo is importable (``pip install evo``; it is not a dependency), evo's time for the
same metric on trajectories it associated beforehand (``metrics.RPE/APE.process_data`` and
its statistics: association NOT included, which favours evo), the ratio and the larger
|rmse difference|. Prints a table and writes the ``trajectory_bench:cpu`` section of
``docs/benchmarks.md`` (``--no-write`` skips that). CPU only, host-side numpy.
"""

from __future__ import annotations

import argparse
import os
import time
import warnings
from pathlib import Path

from _common import (
    machine_summary,
    markdown_table,
    package_version,
    plain_table,
    utc_now,
    write_markdown_section,
)

from ds_jax.spatial import ate, read_tum_trajectory, rpe

ROOT = Path(__file__).resolve().parent.parent
DATA = Path(os.environ.get("DS_JAX_SHARED", ROOT.parent / "shared")) / "data" / "external" \
    / "trajectories-tum"
# (metric, keyword arguments of ds_jax's ate/rpe); evo gets the same settings
SETTINGS = [
    ("ape", {"align": "se3", "pose_relation": "trans_part"}),
    ("ape", {"align": "se3", "pose_relation": "angle_deg"}),
    ("rpe", {"delta": 1, "delta_unit": "f", "pose_relation": "angle_deg"}),
    ("rpe", {"delta": 0.5, "delta_unit": "m", "pose_relation": "trans_part"}),
    ("rpe", {"delta": 0.5, "delta_unit": "m", "pose_relation": "trans_part", "all_pairs": True}),
    ("rpe", {"delta": 10.0, "delta_unit": "d", "pose_relation": "trans_part"}),
    ("rpe", {"delta": 10.0, "delta_unit": "d", "pose_relation": "trans_part", "all_pairs": True}),
]
EVO_REL = {"trans_part": "translation_part", "rot_part": "rotation_part",
           "full": "full_transformation", "angle_deg": "rotation_angle_deg",
           "angle_rad": "rotation_angle_rad"}
EVO_UNIT = {"f": "frames", "m": "meters", "d": "degrees", "r": "radians"}


def _best(fn, repeats: int):
    out, best = None, float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return out, best


def _evo_runner(gt_path, est_path):
    """A function (metric, kwargs) -> rmse of evo on pre-associated trajectories, or None
    when evo is not installed."""
    try:
        import copy

        from evo.core import metrics, sync
        from evo.tools import file_interface
    except ImportError:
        return None
    ref, est = sync.associate_trajectories(file_interface.read_tum_trajectory_file(gt_path),
                                           file_interface.read_tum_trajectory_file(est_path),
                                           max_diff=0.01)

    def run(metric, kw):
        e = copy.deepcopy(est)
        if kw.get("align", "none") != "none":
            e.align(ref, correct_scale=kw["align"] == "sim3")
        rel = getattr(metrics.PoseRelation, EVO_REL[kw.get("pose_relation", "trans_part")])
        if metric == "ape":
            m = metrics.APE(rel)
        else:
            m = metrics.RPE(rel, kw["delta"], getattr(metrics.Unit, EVO_UNIT[kw["delta_unit"]]),
                            0.1, kw.get("all_pairs", False))
        m.process_data((ref, e))
        return m.get_all_statistics()["rmse"]

    return run


def _label(metric, kw):
    if metric == "ape":
        return f"ATE {kw['pose_relation']}, {kw['align']}"
    return (f"RPE {kw['pose_relation']}, delta {kw['delta']:g} {kw['delta_unit']}"
            + (", all pairs" if kw.get("all_pairs") else ""))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--gt", default=str(DATA / "fr2_desk_groundtruth.txt"))
    p.add_argument("--est", default=str(DATA / "fr2_desk_ORB.txt"))
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--no-write", action="store_true")
    p.add_argument("--out", default=str(ROOT / "docs" / "benchmarks.md"))
    args = p.parse_args(argv)
    warnings.simplefilter("ignore")  # fr2/desk's ground truth repeats one stamp
    gt, est = read_tum_trajectory(args.gt), read_tum_trajectory(args.est)
    evo = _evo_runner(args.gt, args.est)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    rows = []
    for metric, kw in SETTINGS:
        fn = ate if metric == "ape" else rpe
        res, t_ours = _best(lambda fn=fn, kw=kw: fn(gt, est, **kw), args.repeats)
        row = [_label(metric, kw), f"{res.errors.size}", f"{t_ours * 1e3:.0f} ms"]
        if evo is not None:
            rmse, t_evo = _best(lambda metric=metric, kw=kw: evo(metric, kw),
                                1 if kw.get("all_pairs") and kw["delta_unit"] in "dr"
                                else args.repeats)
            row += [f"{t_evo * 1e3:.0f} ms", f"{t_evo / t_ours:.1f}x",
                    f"{abs(rmse - res.stats.rmse):.1e}"]
        else:
            row += ["—", "—", "—"]
        rows.append(row)
    headers = ["setting", "values", "ds_jax", "evo", "evo / ds_jax", "|Δ rmse|"]
    print(plain_table(headers, rows))
    if not args.no_write:
        body = (f"## Trajectory metrics against evo (`benchmarks/trajectory_bench.py`)\n\n"
                f"{utc_now()}; {machine_summary()}; 1-minute load average {load:.1f}; "
                f"evo {package_version('evo') or 'not installed'}, numpy "
                f"{package_version('numpy')}. Data: `{Path(args.gt).name}` vs "
                f"`{Path(args.est).name}` ({len(est.timestamps)} estimated poses). ds_jax: "
                "association + alignment + pairs + errors, from loaded trajectories; evo: "
                "the metric on trajectories it associated beforehand (association not "
                "timed). Minimum of "
                f"{args.repeats} calls (evo's all-pairs angle search: one).\n\n"
                + markdown_table(headers, rows))
        write_markdown_section(Path(args.out), "trajectory_bench:cpu", body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
