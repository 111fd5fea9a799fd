"""Fleet learning throughput (issue 19): flights evaluated per second by ``ds_jax.fleet.learn``
— evolution strategies in kinematic and MJX mode, and the gradient path — against the raw
batch rate of the same flights (``fleet.cached_flight(setup).batch``, what ``ds-jax fleet
batch`` flies), all in one run on one device.

* **raw batch**: B random courses flown by one controller (``tuned``) with the setup of the
  learning mode, one ``jit(vmap)`` call, timed after its compilation;
* **ES**: ``fleet.learn`` with SNES for a few generations; flights per second of a
  generation (P × C population flights + C + V of the mean) over its wall time, median
  over the generations after the first (the learner's own record, ``flights_per_s``);
* **gradient**: ``fleet.learn(method="grad")``, Adam on θ through the kinematic model with
  the smooth switch; training flights differentiated per second (``grad_flights_per_s``).

Usage::

    python benchmarks/fleet_learn_bench.py --quick     # CPU smoke: tiny sizes, writes nothing
    python benchmarks/fleet_learn_bench.py --gpu       # the device sizes; section fleet_learn:gpu

Full run: one NVIDIA H100 (device tool), about 5 minutes; the table is in
docs/benchmarks.md ("Fleet learning throughput").
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import (  # noqa: E402
    machine_summary,
    markdown_table,
    package_version,
    utc_now,
    write_markdown_section,
)


def _raw(fleet, study, setup, b: int) -> dict:
    import jax

    fly = fleet.cached_flight(setup._replace(log_positions=False))
    p, c, f = study.flight_settings("tuned")
    keys = jax.random.split(jax.random.key(11), 2 * b)
    courses = jax.vmap(lambda k: fleet.random_course(k, setup.capacity))(keys[:b])
    t0 = time.perf_counter()
    jax.block_until_ready(fly.batch(keys[b:], p, c, courses, f))
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    jax.block_until_ready(fly.batch(keys[b:], p, c, courses, f))
    dt = time.perf_counter() - t0
    return {"flights": b, "first_s": first, "s": dt, "flights_per_s": b / dt}


def _learn(fleet, setup, lc) -> dict:
    with tempfile.TemporaryDirectory() as d:
        res = fleet.learn(d, lc, setup, progress=False)
    hist = res.history
    key = "grad_flights_per_s" if lc.method == "grad" else "flights_per_s"
    rates = [h[key] for h in hist[1:]] or [hist[0][key]]
    out = {"generations": len(hist), "flights_per_s": float(sorted(rates)[len(rates) // 2]),
           "compile_s": hist[0].get("compile_s"),
           "flights_per_generation": hist[0]["flights"]}
    if lc.method == "grad":
        out["nonfinite_grad_entries"] = [h["nonfinite_grad_entries"] for h in hist]
        out["eval_flights_per_s"] = float(sorted(h["flights_per_s"] for h in hist)[
            len(hist) // 2])
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="tiny CPU smoke; writes nothing")
    ap.add_argument("--gpu", action="store_true", help="device sizes (section fleet_learn:gpu)")
    ap.add_argument("--out", type=Path, default=None, help="markdown file (default: "
                    "docs/benchmarks.md unless --quick)")
    ap.add_argument("--json", type=Path, default=None, help="also write the rows as JSON")
    ap.add_argument("--skip-es-kinematic", action="store_true",
                    help="leave out the kinematic ES row (to fit the rest into one device "
                         "call where that row was measured before)")
    args = ap.parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    from ds_jax import fleet
    from ds_jax.fleet import study

    kin = fleet.learn_setup("kinematic")
    mjx = fleet.learn_setup("mjx")
    if args.quick:
        kin, mjx = kin._replace(horizon_s=4.0), mjx._replace(horizon_s=1.0)
        sizes = {"es_kin": (4, 2, 2, 2), "es_mjx": (2, 2, 2, 2), "grad": 2, "raw_kin": 8,
                 "raw_mjx": 4}
    else:
        sizes = {"es_kin": (64, 64, 64, 3), "es_mjx": (16, 16, 16, 3), "grad": 16,
                 "raw_kin": 4160, "raw_mjx": 288}
    lc = fleet.LearnConfig(test_courses=0)
    rows, raw = [], {}
    for name, setup, b in (("kinematic", kin, sizes["raw_kin"]), ("MJX", mjx, sizes["raw_mjx"])):
        r = _raw(fleet, study, setup, b)
        raw[name] = r
        rows.append({"what": f"raw batch ({name})", "setup": _setup_text(setup),
                     "flights per call": b, "flights/s": r["flights_per_s"],
                     "ratio to raw": 1.0, "compile": r["first_s"] - r["s"]})
        print(rows[-1], flush=True)
    es = (("kinematic", kin, sizes["es_kin"]), ("MJX", mjx, sizes["es_mjx"]))
    for name, setup, (pp, cc, vv, g) in es[args.skip_es_kinematic:]:
        r = _learn(fleet, setup, lc._replace(population=pp, courses=cc, val_courses=vv,
                                             generations=g))
        rows.append({"what": f"ES, SNES ({name})", "setup": _setup_text(setup),
                     "flights per call": r["flights_per_generation"],
                     "flights/s": r["flights_per_s"],
                     "ratio to raw": r["flights_per_s"] / raw[name]["flights_per_s"],
                     "compile": r["compile_s"]})
        print(rows[-1], flush=True)
    g = _learn(fleet, kin, lc._replace(method="grad", courses=sizes["grad"],
                                       val_courses=sizes["grad"], generations=3))
    rows.append({"what": "gradient, Adam (kinematic, smooth switch)", "setup": _setup_text(kin),
                 "flights per call": sizes["grad"], "flights/s": g["flights_per_s"],
                 "ratio to raw": g["flights_per_s"] / raw["kinematic"]["flights_per_s"],
                 "compile": g["compile_s"],
                 "note": f"non-finite gradient entries per step {g['nonfinite_grad_entries']}"})
    print(rows[-1], flush=True)
    table = markdown_table(
        ["what", "setup", "flights per call", "flights/s", "ratio to raw", "compile s", "note"],
        [[r["what"], r["setup"], r["flights per call"], f"{r['flights/s']:.1f}",
          f"{r['ratio to raw']:.2f}", f"{r['compile']:.0f}" if r["compile"] else "-",
          r.get("note", "")] for r in rows])
    body = "\n".join([
        f"## Fleet learning throughput ({'gpu' if args.gpu else 'cpu'})", "",
        f"- Machine: {machine_summary()}", f"- Date: {utc_now()}",
        f"- Software: jax {package_version('jax')}, mujoco-mjx {package_version('mujoco-mjx')}, "
        f"evosax {package_version('evosax')}; float64",
        "- Rerun: `python benchmarks/fleet_learn_bench.py" + (" --gpu`" if args.gpu else "`"),
        "- raw batch: B random courses, one controller (`tuned`), one jit(vmap) call after "
        "its compilation; ES: flights of a generation (P × C + C + V, each row its own "
        "controller) over its wall time, median after the first generation; gradient: "
        "training flights differentiated per second (forward + backward through the "
        "kinematic model).", "", table])
    print(body)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    out = args.out or (None if args.quick else Path(__file__).resolve().parent.parent / "docs"
                       / "benchmarks.md")
    if out:
        write_markdown_section(out, f"fleet_learn:{'gpu' if args.gpu else 'cpu'}", body)
    return 0


def _setup_text(s) -> str:
    return (f"{s.mode}, {s.sensor.n_h} × {s.sensor.n_v} rays, {s.n_points} points, "
            f"{s.horizon_s:.0f} s")


if __name__ == "__main__":
    sys.exit(main())
