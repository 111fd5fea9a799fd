"""DeepSpatial office circuit (thesis ch.6 §IV): the robot drives a repeated office circuit at
0.2 m/s while people cross its path; every frame is ray cast as RGB-D, detected, tokenised,
tracked (our Kalman tracker, ground-truth egomotion) and predicted 1/3/5 s ahead, and the
§IV rules record and stop. Table II (predicted collisions per horizon) is regenerated beside
the thesis's (:func:`ds_jax.spatial.study.office`, the report's office part).

Usage::

    python sims/spatial_office.py --out runs/office           # 3 laps of 5 × 3 m, 30 people, 10 Hz
    python sims/spatial_office.py --quick --out runs/office_q # 1 lap of 3 × 1.5 m, 4 people, 4 Hz

Writes ``OUT/spatial/office.json`` (cached: a rerun computes nothing), ``OUT/office.json``
(Table II, frame counts, anticipation distances) and ``OUT/office_top_view.png`` (the circuit,
the walkers and the frame with most alerts, Figs. 4-5 style), and prints Table II.

Quick run (``--quick``, AMD EPYC 2 cores, 2026-12-24; the same part as the quick report's):
230 frames (57 s of circuit), 21 recorded, 21 stops; Table II counts at 0/1/3/5 s 8/8/3/2
(thesis, 1 h: 1/17/26/16). The full run (3 laps, 30 people, 10 Hz, 320 × 240) was not made
on this CPU: its Table II is the ``ds-jax reproduce --full`` report's.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    p.add_argument("--quick", action="store_true",
                   help="1 lap of a 3 × 1.5 m circuit, 4 people, 4 Hz (default: 3 laps of "
                        "5 × 3 m, 30 people, 10 Hz)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p.parse_args(argv)


def _trip(v) -> str:
    return "–" if v is None else f"{v[0]:.3f} / {v[1]:.3f} / {v[2]:.3f}"


def table2_lines(t2: dict, thesis: dict) -> list[str]:
    """Markdown lines of Table II (ours, the thesis's in brackets)."""
    lines = ["| horizon [s] | count (thesis) | d token↔robot prediction [m] avg / min / max "
             "(thesis) | d token↔robot real [m] | robot speed [m/s] | object speed [m/s] |",
             "|---|---|---|---|---|---|"]
    for h in (0, 1, 3, 5):
        r, th = t2[h], thesis[h]
        lines.append(f"| {h} | {r['count']} ({th[0]}) | {_trip(r['d_pred'])} ({_trip(th[1])}) "
                     f"| {_trip(r['d_real'])} | {_trip(r['robot_speed'])} | "
                     f"{_trip(r['object_speed'])} |")
    return lines


def main(argv=None) -> int:
    args = parse_args(argv)
    from tqdm.auto import tqdm

    from ds_jax import io
    from ds_jax.spatial import study

    out = pathlib.Path(args.out)
    folder = out / "spatial"
    folder.mkdir(parents=True, exist_ok=True)
    cfg = study.settings(bool(args.quick))
    t0 = time.perf_counter()
    with tqdm(total=1, desc="office circuit", unit="run", disable=args.no_progress) as bar:
        res = study.office(folder, cfg)
        bar.update(1)
    wall = time.perf_counter() - t0
    study.plot_top_view(res, out / "office_top_view.png")
    t2 = study.table2(res["events"])
    doc = {"quick": bool(args.quick), "settings": cfg, "duration_s": res["duration_s"],
           "n_frames": res["n_frames"], "n_record": res["n_record"], "n_stop": res["n_stop"],
           "anticipation_m": res["anticipation"], "table2": {str(h): v for h, v in t2.items()},
           "thesis_table2": {str(h): v for h, v in study.THESIS["table2"].items()},
           "wall_s": wall}
    io.atomic_json(out / "office.json", doc)
    print("\n".join(table2_lines(t2, study.THESIS["table2"])))
    print(f"{res['n_frames']} frames ({res['duration_s']:.0f} s of circuit), "
          f"{res['n_record']} recorded, {res['n_stop']} stops; {wall:.1f} s")
    print(out / "office.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
