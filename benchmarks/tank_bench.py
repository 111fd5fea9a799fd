"""Benchmark of the tank-inspection kernels (thesis ch.3) against peers and the thesis.

Measured in one run:

* **fit**: one 50k-point sphere fit (a 3 % cap of an 18.25 m sphere seen from inside, 3 cm
  noise, 10 % outliers uniform in the cap's segment) — ds_jax ``kasa``/``hyper``/
  ``geometric``/``robust`` against scikit-spatial ``Sphere.best_fit`` and pyransac3d
  ``Sphere.fit`` (time and error; ratio of times);
* **cap**: the issue's accuracy criterion — median radius and centre error over 100 seeds of
  the same cap (18 000 points + 10 % outliers), ``robust`` on the outliers and the other
  methods on the clean points;
* **confidence**: per-voxel fuzzy confidence of a full 18.25 m tank grid (0.2 m voxels)
  against the thesis's 0.05 s per voxel;
* **tanks**: whole tanks per second batched (scan -> fuse -> fit -> layout -> grid ->
  confidence for 10 m tanks), on the CPU and, with ``--gpu``, on the GPU.

Usage::

    python benchmarks/tank_bench.py            # CPU, writes docs/benchmarks.md section tank_bench:cpu
    python benchmarks/tank_bench.py --quick    # smoke run, nothing written unless --out
    python benchmarks/tank_bench.py --gpu      # GPU rows (section tank_bench:gpu)
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from _common import (  # noqa: E402
    fmt_seconds,
    machine_summary,
    markdown_table,
    package_version,
    plain_table,
    utc_now,
    write_markdown_section,
)

R_TANK = 9.125  # 18.25 m diameter
C_TANK = np.array([12.0, -3.5, 9.125])
COS_CAP = 1.0 - 2.0 * 0.03  # 3 % of the sphere's area


SENSOR_HEIGHT = 1.0  # m above the bottom: the "rays" outlier model's sensor


def cap_points(seed: int, n: int, n_out: int, sigma: float = 0.03, r: float = R_TANK,
               c: np.ndarray = C_TANK, cos_cap: float = COS_CAP,
               outliers: str = "segment") -> np.ndarray:
    """Bottom cap seen from inside (area-uniform), Gaussian noise, ``n_out`` outliers.

    ``outliers="segment"``: uniform in the cap's segment (the volume between the cap and
    its base plane; near the rim they hug the wall, where no fit can tell them from wall
    points). ``"rays"``: spurious returns of a range sensor ``SENSOR_HEIGHT`` above the
    bottom, uniform in range along the rays to random wall points (mixed pixels, dust).
    """
    rng = np.random.default_rng(seed)
    cphi = rng.uniform(cos_cap, 1.0, n)
    sphi = np.sqrt(1.0 - cphi**2)
    a = rng.uniform(0.0, 2.0 * np.pi, n)
    p = np.stack([r * sphi * np.cos(a), r * sphi * np.sin(a), -r * cphi], 1)
    p = p + rng.normal(0.0, sigma, (n, 3))
    if outliers == "rays":
        sensor = np.array([0.0, 0.0, -r + SENSOR_HEIGHT])
        idx = rng.choice(n, n_out, replace=n_out > n)
        t = rng.uniform(0.0, 1.0, n_out)
        return np.concatenate([p, sensor + (p[idx] - sensor) * t[:, None]]) + c
    half = r * np.sqrt(1.0 - cos_cap**2)
    lo, hi = np.array([-half, -half, -r]), np.array([half, half, -r * cos_cap])
    out = np.zeros((0, 3))
    while len(out) < n_out:
        x = rng.uniform(lo, hi, (2 * n_out + 16, 3))
        out = np.concatenate([out, x[np.linalg.norm(x, axis=1) < r]])
    return np.concatenate([p, out[:n_out]]) + c


def _timeit(fn, repeats: int) -> tuple[float, float]:
    """(first call s, best of ``repeats`` s); ``fn`` must block until done."""
    t0 = time.perf_counter()
    fn()
    first = time.perf_counter() - t0
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return first, best


def _errors(center, radius) -> tuple[float, float]:
    return abs(float(radius) - R_TANK) * 1e3, float(np.linalg.norm(np.asarray(center) - C_TANK)) * 1e3


# ------------------------------------------------------------------------------------ fit


def bench_fit(args) -> list[dict]:
    import jax
    import jax.numpy as jnp

    from ds_jax.tank import fit_sphere_core

    n = 50_000
    pts = cap_points(0, n - n // 10, n // 10)
    rows = []
    for dtype in ("float64", "float32"):
        p = jnp.asarray(pts, dtype)
        w = jnp.ones(n, dtype)
        m = jnp.ones(n, bool)
        for method in ("kasa", "hyper", "geometric", "robust"):
            key = jax.random.key(0)

            def call(method=method, p=p, w=w, m=m, key=key):
                return jax.block_until_ready(fit_sphere_core(p, w, m, key, method=method))

            first, best = _timeit(call, args.repeats)
            f = call()
            dr, dc = _errors(f.center, f.radius)
            rows.append(dict(impl=f"ds_jax {method}", dtype=dtype, n=n, compile_s=first - best,
                             time_s=best, dr_mm=dr, dc_mm=dc))
    peers = []
    try:
        from skspatial.objects import Sphere

        def sk():
            return Sphere.best_fit(pts)

        first, best = _timeit(sk, args.repeats)
        s = sk()
        dr, dc = _errors(s.point, s.radius)
        peers.append(dict(impl=f"scikit-spatial {package_version('scikit-spatial')} best_fit",
                          dtype="float64", n=n, compile_s=0.0, time_s=best, dr_mm=dr, dc_mm=dc))
    except ImportError:
        print("scikit-spatial not installed: skipped", file=sys.stderr)
    try:
        import pyransac3d

        def pr():
            np.random.seed(0)
            return pyransac3d.Sphere().fit(pts, thresh=0.09, maxIteration=args.ransac_iters)

        first, best = _timeit(pr, max(1, args.repeats // 2))
        res = pr()
        center, radius = (res[0], res[1]) if isinstance(res, tuple) else (res.center, res.radius)
        dr, dc = _errors(center, radius)
        peers.append(dict(impl=f"pyransac3d {package_version('pyransac3d')} "
                          f"({args.ransac_iters} it, 9 cm)", dtype="float64", n=n, compile_s=0.0,
                          time_s=best, dr_mm=dr, dc_mm=dc))
    except ImportError:
        print("pyransac3d not installed: skipped", file=sys.stderr)
    robust64 = next(r for r in rows if r["impl"] == "ds_jax robust" and r["dtype"] == "float64")
    for r in rows + peers:
        r["vs_robust"] = r["time_s"] / robust64["time_s"]
    return rows + peers


def fit_table(rows, md: bool) -> str:
    headers = ["implementation", "dtype", "points", "time", "compile", "|Δr| mm", "|Δc| mm",
               "time / ds_jax robust f64"]
    body = [[r["impl"], r["dtype"], r["n"], fmt_seconds(r["time_s"]),
             fmt_seconds(r["compile_s"]) if r["compile_s"] > 0 else "–",
             f"{r['dr_mm']:.1f}", f"{r['dc_mm']:.1f}", f"{r['vs_robust']:.2f}"] for r in rows]
    return (markdown_table if md else plain_table)(headers, body)


# ------------------------------------------------------------------------------------ cap


def bench_cap(args) -> list[dict]:
    import jax
    import jax.numpy as jnp

    from ds_jax.tank import fit_sphere_core

    n_cap = 18_000
    n_out = n_cap // 9  # 10 % of all points
    ones, mask = jnp.ones(n_cap), jnp.ones(n_cap, bool)
    onesd, maskd = jnp.ones(n_cap + n_out), jnp.ones(n_cap + n_out, bool)
    res = {m: [] for m in ("kasa", "hyper", "geometric", "robust")}
    res_dirty = {m: [] for m in ("kasa", "geometric")}
    res_rays = []
    for seed in range(args.seeds):
        clean = jnp.asarray(cap_points(seed, n_cap, 0))
        dirty = jnp.asarray(cap_points(seed, n_cap, n_out))
        rays = jnp.asarray(cap_points(seed, n_cap, n_out, outliers="rays"))
        f = fit_sphere_core(rays, onesd, maskd, jax.random.key(seed), method="robust")
        res_rays.append(_errors(f.center, f.radius))
        for m in ("kasa", "hyper", "geometric"):
            f = fit_sphere_core(clean, ones, mask, None, method=m)
            res[m].append(_errors(f.center, f.radius))
            if m in res_dirty:
                f = fit_sphere_core(dirty, onesd, maskd, None, method=m)
                res_dirty[m].append(_errors(f.center, f.radius))
        f = fit_sphere_core(dirty, onesd, maskd, jax.random.key(seed), method="robust")
        res["robust"].append(_errors(f.center, f.radius))
    rows = []
    for m, v in res.items():
        a = np.array(v)
        rows.append(dict(method=m, data="10 % outliers, segment" if m == "robust"
                         else "clean", dr=np.median(a[:, 0]), dc=np.median(a[:, 1])))
        if m == "robust":
            a = np.array(res_rays)
            rows.append(dict(method=m, data=f"10 % outliers, rays ({SENSOR_HEIGHT:g} m)",
                             dr=np.median(a[:, 0]), dc=np.median(a[:, 1])))
    for m, v in res_dirty.items():
        a = np.array(v)
        rows.append(dict(method=m, data="10 % outliers, segment", dr=np.median(a[:, 0]),
                         dc=np.median(a[:, 1])))
    return rows


def cap_table(rows, seeds: int, md: bool) -> str:
    headers = ["method", "data", f"median |Δr| mm ({seeds} seeds)", "median |Δc| mm", "target"]
    body = []
    for r in rows:
        target = ""
        if r["method"] == "robust":
            ok = r["dr"] <= 10 and r["dc"] <= 20
            target = f"≤ 10 / ≤ 20 mm: {'PASS' if ok else 'MISS'}"
        body.append([r["method"], r["data"], f"{r['dr']:.1f}", f"{r['dc']:.1f}", target])
    return (markdown_table if md else plain_table)(headers, body)


# ----------------------------------------------------------------------------- confidence


def bench_confidence(args) -> list[dict]:
    """All voxels of the 18.25 m grid (0.2 m) in one call, 20 % grouped / scattered."""
    import jax
    import jax.numpy as jnp

    from ds_jax import fuzzy
    from ds_jax.tank import confidence_engine, grid_size, observed_mask, predicted_grid
    from ds_jax.tank import voxel_confidence_core

    rows = []
    for dtype in ("float32", "float64"):
        g = predicted_grid(jnp.array([0.0, 0.0, R_TANK]), R_TANK, 0.2, grid_size(R_TANK, 0.2))
        pts = g.points.astype(dtype)
        params = fuzzy.cast_params(confidence_engine().params, dtype)
        for mode in ("grouped", "scattered"):
            obs = observed_mask(jax.random.key(1), g.points, g.mask, 0.2, mode=mode)

            def call(obs=obs, pts=pts, params=params):
                return jax.block_until_ready(voxel_confidence_core(
                    pts, g.mask, obs, jnp.asarray(R_TANK, dtype), jnp.asarray(1.0, dtype),
                    params))

            first, best = _timeit(call, args.repeats)
            n = int(g.n)
            rows.append(dict(dtype=dtype, mode=mode, voxels=n, time_s=best,
                             compile_s=first - best, per_voxel_s=best / n,
                             vs_thesis=0.05 / (best / n)))
    return rows


def confidence_table(rows, md: bool) -> str:
    headers = ["dtype", "observed 20 %", "voxels", "one tank", "per voxel", "thesis 0.05 s/voxel ÷ ours",
               "target ≤ 50 ms"]
    body = [[r["dtype"], r["mode"], r["voxels"], fmt_seconds(r["time_s"]),
             f"{r['per_voxel_s'] * 1e9:.0f} ns", f"{r['vs_thesis']:.2e}",
             "PASS" if r["time_s"] <= 0.05 else "MISS"] for r in rows]
    return (markdown_table if md else plain_table)(headers, body)


# ---------------------------------------------------------------------------------- tanks


def bench_tanks(args) -> list[dict]:
    """Whole 10 m tanks per second: scan -> fuse -> fit -> layout -> grid -> confidence."""
    import jax
    import jax.numpy as jnp

    from ds_jax.tank import TankSetup, make_tank_pipeline, stack_cases, tank_case

    rows = []
    for decimation in args.decimations:
        setup = TankSetup(decimation=decimation, max_radius=5.0, fuse_capacity=16_384)
        run = jax.jit(jax.vmap(make_tank_pipeline(setup)))
        for batch in args.tank_batches:
            cases = stack_cases([tank_case(5.0, polar=0.5 + 0.3 * (i % 4) / 4,
                                           azimuth=0.1 * i, outlier_rate=0.05)
                                 for i in range(batch)])
            cases = jax.tree.map(lambda a: jnp.asarray(a, jnp.float32), cases)
            keys = jax.random.split(jax.random.key(0), batch)

            def call(cases=cases, keys=keys, run=run):
                return jax.block_until_ready(run(keys, cases))

            try:
                first, best = _timeit(call, max(1, args.repeats // 2))
            except Exception as e:  # noqa: BLE001 - e.g. out of memory at large batches
                print(f"tanks batch {batch} decimation {decimation}: {type(e).__name__}: {e}",
                      file=sys.stderr)
                break
            res = call()
            rows.append(dict(decimation=decimation, batch=batch, time_s=best,
                             compile_s=first - best, tanks_per_s=batch / best,
                             dr_mm=float(np.median(np.abs(np.asarray(res.radius_error)))) * 1e3,
                             observed=float(np.mean(np.asarray(res.observed_share)))))
    return rows


def tanks_table(rows, md: bool, gpu: bool) -> str:
    headers = ["sensor decimation", "tanks per call", "time", "compile", "tanks/s",
               "median |Δr| mm", "observed %"] + (["target ≥ 1,000/s"] if gpu else [])
    body = [[r["decimation"], r["batch"], fmt_seconds(r["time_s"]), fmt_seconds(r["compile_s"]),
             f"{r['tanks_per_s']:.1f}", f"{r['dr_mm']:.1f}", f"{100 * r['observed']:.2f}"]
            + (["PASS" if r["tanks_per_s"] >= 1000 else "MISS"] if gpu else []) for r in rows]
    return (markdown_table if md else plain_table)(headers, body)


# ----------------------------------------------------------------------------------- main


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="small smoke run; writes nothing")
    ap.add_argument("--gpu", action="store_true", help="GPU rows (section tank_bench:gpu)")
    ap.add_argument("--out", type=Path, default=None, help="markdown file to update "
                    "(default docs/benchmarks.md unless --quick)")
    ap.add_argument("--json", type=Path, default=None, help="also write the rows as JSON")
    ap.add_argument("--parts", default=None,
                    help="comma list of fit,cap,confidence,tanks (default: all; --gpu: "
                         "confidence,tanks)")
    ap.add_argument("--batches", default=None,
                    help="comma list of tank batch sizes for the tanks part (default: 4,16; "
                         "--gpu: 256,1024,4096)")
    ap.add_argument("--device-tag", default=None, help="machine description for the table")
    args = ap.parse_args(argv)
    args.repeats = 2 if args.quick else 7
    args.seeds = 5 if args.quick else 100
    args.ransac_iters = 100 if args.quick else 1000
    default_parts = "confidence,tanks" if args.gpu else "fit,cap,confidence,tanks"
    parts = [p.strip() for p in (args.parts or default_parts).split(",") if p.strip()]
    args.decimations = (4,) if args.gpu else (8, 4)
    args.tank_batches = (tuple(int(x) for x in args.batches.split(",")) if args.batches else
                         (256, 1024, 4096) if args.gpu else ((4,) if args.quick else (4, 16)))

    import jax

    jax.config.update("jax_enable_x64", True)
    devices = ", ".join(str(d) for d in jax.devices())
    tag = args.device_tag or f"{machine_summary()}; JAX devices: {devices}"
    results: dict[str, object] = {"machine": tag, "date": utc_now(),
                                  "jax": package_version("jax")}
    md = [f"Machine: {tag}. jax {package_version('jax')}. Run {utc_now()}. "
          f"Command: `python benchmarks/tank_bench.py{' --gpu' if args.gpu else ''}`.", ""]
    if "fit" in parts:
        rows = bench_fit(args)
        results["fit"] = rows
        print("\n50k-point sphere fit (3 % cap of an 18.25 m sphere, 3 cm noise, 10 % outliers)")
        print(fit_table(rows, md=False))
        md += ["**50k-point sphere fit** (3 % cap of an 18.25 m sphere from inside, 3 cm noise, "
               "10 % outliers; best of several calls). Target: robust ≤ 20 ms on the 2-core "
               "CPU.", "", fit_table(rows, md=True), ""]
    if "cap" in parts:
        rows = bench_cap(args)
        results["cap"] = rows
        print(f"\nsmall-cap accuracy, median over {args.seeds} seeds")
        print(cap_table(rows, args.seeds, md=False))
        md += [f"**Small-cap accuracy** (issue criterion; 18 000 cap points + 10 % outliers, "
               f"median over {args.seeds} seeds). Two outlier models: *segment* = uniform in "
               f"the cap's segment (near the rim they hug the wall and cannot be told from "
               f"it; the radius is ~15x more sensitive than the sagitta), *rays* = spurious "
               f"returns uniform in range along the rays of a sensor {SENSOR_HEIGHT:g} m above "
               f"the bottom.", "", cap_table(rows, args.seeds, md=True), ""]
    if "confidence" in parts:
        rows = bench_confidence(args)
        results["confidence"] = rows
        print("\nvoxel confidence of the full 18.25 m grid (0.2 m voxels), one call")
        print(confidence_table(rows, md=False))
        md += ["**Voxel confidence of a full 18.25 m tank** (26 100 voxels at 0.2 m, 20 % "
               "observed; best of several calls) against the thesis's 0.05 s per voxel "
               "(≈ 1 300 s for this grid).", "", confidence_table(rows, md=True), ""]
    if "tanks" in parts:
        rows = bench_tanks(args)
        results["tanks"] = rows
        print("\nwhole 10 m tanks, batched (float32)")
        print(tanks_table(rows, md=False, gpu=args.gpu))
        md += ["**Whole 10 m tanks per second** (five sources on the platform -> relevance "
               "-> eq.1 fusion -> robust fit -> eq.10-11 -> grid (7900 voxels) -> confidence; "
               "float32, `jax.jit(jax.vmap(make_tank_pipeline(...)))`).", "",
               tanks_table(rows, md=True, gpu=args.gpu), ""]
    if args.json:
        args.json.write_text(json.dumps(results, indent=1, default=float))
    out = args.out or (None if args.quick else ROOT / "docs" / "benchmarks.md")
    if out is not None:
        write_markdown_section(out, f"tank_bench:{'gpu' if args.gpu else 'cpu'}",
                               "## Tank inspection (`benchmarks/tank_bench.py`)\n\n" + "\n".join(md))
        print(f"\nwrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
