"""The ch.3 study: the thesis's tank numbers regenerated, then a batch over tanks.

Parts (each cached as JSON under ``outdir/tank/``; a rerun with the same settings reuses
finished parts, so an interrupted study resumes):

* ``virtual``: the 18.25 m virtual tank of §5 — radius and centre (thesis 9.105 m and
  [0.098, -0.088, 9.037] m), observed share, the predicted grid and its confidence
  (Figs. 19-21);
* ``search``: the standard-observation-point search of §4.1/§5 (distance travelled,
  locomotion time; thesis 3.930 m and 1.85 min);
* ``room``: the real experiment of §6, a 2.02 m square room whose corner points are
  discarded, fitted as a sphere (thesis 1.334 m);
* ``classic``: the OctoMap baseline of §7 (Table 3's classic column; needs octomap-python);
* ``timing``: confidence of every voxel of the 18.25 m grid in one call against the
  thesis's 0.05 s per voxel;
* ``batch``: diameters 6, 10, 14.6, 18.25 m × placements × noise × outlier rates × seeds in
  one vmapped program, means with 95 % intervals.

``tank_study(outdir, quick)`` returns ``(markdown, rows)`` where rows are
``(quantity, thesis, ds_jax, note)`` for the report's headline table.
"""

from __future__ import annotations

import importlib.util
import math
import pathlib
import time

import numpy as np

from .._util import atomic_savefig, atomic_savez, cached_json

THESIS = {
    "radius_true": 9.125, "radius": 9.105, "center": (0.098, -0.088, 9.037),
    "room_side": 2.02, "room_radius": 1.334,
    "classic_distance": 52.006, "proposed_distance": 3.930,
    "classic_observed": 15.77, "proposed_observed": 3.82, "predicted": 96.18,
    "total_min": 21.42, "locomotion_min": 1.85, "classic_total_min": 25.0,
    "fuzzy_s_per_voxel": 0.05, "voxels_10m": 7926, "voxels_18m": None,
}
DIAMETERS = (6.0, 10.0, 14.6, 18.25)


# ----------------------------------------------------------------------------- cache


_cached = cached_json


# ------------------------------------------------------------------------------ parts


def _pipeline(setup):
    import jax

    from ._pipeline import make_tank_pipeline

    return jax.jit(make_tank_pipeline(setup))


def virtual_tank(folder: pathlib.Path, quick: bool) -> dict:
    """§5: the 18.25 m virtual tank from the standard observation point."""
    import jax

    from ._pipeline import TankSetup, tank_case

    setup = TankSetup(decimation=2 if quick else 1, fuse_capacity=131_072)
    run = _pipeline(setup)
    case = tank_case(THESIS["radius_true"])
    t0 = time.perf_counter()
    res = jax.block_until_ready(run(jax.random.key(2021), case))
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = jax.block_until_ready(run(jax.random.key(2021), case))
    steady = time.perf_counter() - t0
    m = np.asarray(res.grid_mask)
    atomic_savez(folder / "virtual_grid.npz", compressed=True,
                 points=np.asarray(res.grid_points)[m], observed=np.asarray(res.observed)[m],
                 confidence=np.asarray(res.confidence)[m], center=np.asarray(res.center),
                 radius=float(res.radius), true_center=np.asarray(case.center),
                 seams=np.asarray(res.layout.z))
    return {
        "radius": float(res.radius), "center": np.asarray(res.center).tolist(),
        "true_center": np.asarray(case.center).tolist(),
        "radius_error_mm": float(res.radius_error) * 1e3,
        "center_error_mm": float(res.center_error) * 1e3,
        "n_points": int(res.n_points), "n_fused": int(res.n_fused),
        "n_voxels": int(res.n_voxels), "observed_share": float(res.observed_share),
        "mean_confidence": float(np.asarray(res.confidence)[m & ~np.asarray(res.observed)].mean()),
        "seams_z": np.asarray(res.layout.z).tolist(), "course_h": np.asarray(res.layout.h).tolist(),
        "compile_s": first - steady, "pipeline_s": steady, "decimation": setup.decimation,
    }


def observation_search(folder: pathlib.Path, quick: bool) -> dict:
    """§4.1/§5: the search from the bottom centre (beads 10 cm x 2 cm: see _observation)."""
    from ._layout import course_layout, weld_set
    from ._observation import search_observation_point
    from ._pipeline import SEAM_FRACTION

    r = THESIS["radius_true"]
    c = np.array([0.0, 0.0, r])
    layout = course_layout(c, r, c[2] - SEAM_FRACTION * r)
    welds = weld_set(layout, width=0.10, height=0.02)
    start = c + np.array([0.0, 0.0, -r]) + r * np.array([math.sin(0.1), 0, 1 - math.cos(0.1)])
    t0 = time.perf_counter()
    res = search_observation_point(c, r, welds, start, np.array([1.0, 0.0, 0.0]),
                                   max_steps=80 if quick else 150)
    wall = time.perf_counter() - t0
    return {"status": str(res.status), "reason": str(getattr(res, "reason", "")),
            "distance_m": float(res.distance), "locomotion_s": float(res.locomotion_time_s),
            "n_motions": int(res.n_motions), "wall_s": wall}


def _box_scan(key, side: float, decimation: int):
    """Points of the five sources inside a cube room (robot at the floor centre)."""
    import jax
    import jax.numpy as jnp

    from ._sensors import MOUNTS, SENSORS, decimate, sensor_dirs, sensor_pose, sigma

    half = side / 2
    lo, hi = jnp.array([-half, -half, 0.0]), jnp.array([half, half, side])
    pts, keys = [], jax.random.split(key, len(SENSORS))
    for k, (name, spec) in zip(keys, SENSORS.items()):
        if spec.n_h * spec.n_v > 1 and name != "scanning_range_finder":
            spec = decimate(spec, decimation)
        mount = MOUNTS[name]
        pitches = (0.0, -0.13, -0.26) if bool(mount.on_platform) else (0.0,)
        for j, pitch in enumerate(pitches):
            o, R = sensor_pose(jnp.zeros(3), jnp.zeros(3), mount, pitch)
            d = sensor_dirs(spec) @ R.T
            safe = jnp.where(jnp.abs(d) > 1e-12, d, 1e-12)
            t = jnp.min(jnp.where(safe > 0, (hi[None, :] - o[None, :]) / safe,
                                  (lo[None, :] - o[None, :]) / safe), axis=1)
            ok = (t >= spec.range_min) & (t <= spec.range_max)
            noise = sigma(spec, t) * jax.random.normal(jax.random.fold_in(k, j), t.shape)
            p = o[None, :] + (t + noise)[:, None] * d
            pts.append(np.asarray(p)[np.asarray(ok)])
    return np.concatenate(pts)


def real_room(folder: pathlib.Path, quick: bool) -> dict:
    """§6: a 2.02 m square room; corner points discarded; fitted as a sphere."""
    import jax

    from ._sphere import fit_sphere

    side = THESIS["room_side"]
    pts = _box_scan(jax.random.key(6), side, 4 if quick else 2)
    half = side / 2
    # "the points related to room corners are discarded": drop points within 0.25 m of two
    # walls at once (the room's edges and corners)
    near = np.stack([half - np.abs(pts[:, 0]), half - np.abs(pts[:, 1]),
                     np.minimum(pts[:, 2], side - pts[:, 2])], 1) < 0.25
    keep = near.sum(1) < 2
    out = {"n_points": int(len(pts)), "n_kept": int(keep.sum())}
    for method in ("kasa", "geometric", "robust"):
        f = fit_sphere(pts[keep], method=method)
        out[f"radius_{method}"] = float(f.radius)
        out[f"center_{method}"] = np.asarray(f.center).tolist()
    return out


def classic(folder: pathlib.Path, quick: bool) -> dict:
    """§7: OctoMap mapping for 25 minutes (quick: 5 minutes)."""
    try:
        from ._mapping import classic_mapping
        res = classic_mapping(radius=THESIS["radius_true"],
                              duration_s=300.0 if quick else 1500.0,
                              n_h=88 if quick else 176, n_v=72 if quick else 144,
                              progress=False)
    except ImportError as e:
        return {"skipped": str(e)}
    return {"distance_m": float(res.distance_m), "observed_m2": float(res.observed_area_m2),
            "observed_share": float(res.observed_share), "n_scans": int(res.n_scans),
            "locomotion_min": float(res.locomotion_min),
            "processing_min": float(res.processing_min), "quick": quick}


def timing(folder: pathlib.Path, quick: bool) -> dict:
    """Confidence of every voxel of the 18.25 m grid (0.2 m) in one jitted call."""
    import jax
    import jax.numpy as jnp

    from ._confidence import confidence_engine, observed_mask, voxel_confidence_core
    from ._grid import grid_size, predicted_grid

    r = THESIS["radius_true"]
    g = predicted_grid(jnp.array([0.0, 0.0, r]), r, 0.2, grid_size(r, 0.2))
    params = confidence_engine().params
    out = {"n_voxels": int(g.n)}
    for mode in ("grouped", "scattered"):
        obs = observed_mask(jax.random.key(1), g.points, g.mask, 0.2, mode=mode)

        def call(obs=obs):
            return jax.block_until_ready(
                voxel_confidence_core(g.points, g.mask, obs, r, 1.0, params))

        call()
        best = min(_wall(call) for _ in range(3 if quick else 7))
        out[f"{mode}_s"] = best
    return out


def _wall(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def batch(folder: pathlib.Path, quick: bool, progress: bool = True) -> dict:
    """Diameters × placements × noise × outliers × seeds, one vmapped program per chunk."""
    import itertools

    import jax

    from ._pipeline import TankSetup, stack_cases, tank_case

    setup = TankSetup(decimation=8 if quick else 4, fuse_capacity=32_768)
    placements = (0.6, 1.0) if quick else (0.6, 1.0, 1.4)  # × the thesis's 3.930 m path
    noises = (1.0, 2.0) if quick else (0.5, 1.0, 2.0)
    outliers = (0.0, 0.1) if quick else (0.0, 0.05, 0.1)
    seeds = 1 if quick else 3
    grid = list(itertools.product(DIAMETERS, placements, noises, outliers, range(seeds)))
    cases = [tank_case(d / 2, polar=min(p * 3.930 / (d / 2), 1.2), noise=n, outlier_rate=o)
             for d, p, n, o, _ in grid]
    run = jax.jit(jax.vmap(_pipeline_fn(setup)))
    chunk = 8
    rows = []
    from tqdm.auto import tqdm

    t_run = 0.0
    n_run = 0
    bar = tqdm(range(0, len(cases), chunk), desc="tank batch", unit="chunk",
               disable=not progress)
    for i, s in enumerate(bar):
        part = cases[s:s + chunk]
        pad = chunk - len(part)
        stacked = stack_cases(part + part[:1] * pad)
        keys = jax.random.split(jax.random.key(1000 + s), chunk)
        t0 = time.perf_counter()
        res = jax.block_until_ready(run(keys, stacked))
        if i > 0:  # the first chunk includes compilation
            t_run += time.perf_counter() - t0
            n_run += chunk
        for j in range(len(part)):
            d, p, n, o, sd = grid[s + j]
            rows.append({"diameter": d, "placement": p, "noise": n, "outliers": o, "seed": sd,
                         "dr_mm": float(res.radius_error[j]) * 1e3,
                         "dc_mm": float(res.center_error[j]) * 1e3,
                         "observed": float(res.observed_share[j]),
                         "n_fused": int(res.n_fused[j])})
    return {"rows": rows, "tanks_per_s": n_run / t_run if t_run > 0 else None,
            "decimation": setup.decimation}


def _pipeline_fn(setup):
    from ._pipeline import make_tank_pipeline

    return make_tank_pipeline(setup)


# ---------------------------------------------------------------------------- figures


def _figures(folder: pathlib.Path, virtual: dict, batch_res: dict, classic_res: dict,
             search: dict) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    files = []
    g = np.load(folder / "virtual_grid.npz")
    pts, obs, conf = g["points"], g["observed"], g["confidence"]
    # Figs. 20-21: predicted grid, observed voxels, confidence
    fig = plt.figure(figsize=(11, 5))
    for k, (title, colour) in enumerate((("observed voxels, yellow (Fig. 20 style)",
                                          obs.astype(float)),
                                         ("confidence (Fig. 21 style)", conf))):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        sc = ax.scatter(pts[::3, 0], pts[::3, 1], pts[::3, 2], c=colour[::3], s=1,
                        cmap="coolwarm_r" if k else "viridis", vmin=0, vmax=1)
        for z in g["seams"]:
            rr = math.sqrt(max(float(g["radius"]) ** 2 - (z - g["center"][2]) ** 2, 0))
            a = np.linspace(0, 2 * np.pi, 100)
            ax.plot(g["center"][0] + rr * np.cos(a), g["center"][1] + rr * np.sin(a), z, "k-",
                    lw=0.8)
        ax.set_title(title)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_zlabel("z [m]")
        for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
            axis.set_major_locator(MaxNLocator(5))
        ax.set_box_aspect((1, 1, 1))
        if k:
            fig.colorbar(sc, ax=ax, shrink=0.6, label="confidence (1 = observed)")
    fig.suptitle(f"18.25 m virtual tank: {100 * virtual['observed_share']:.2f} % observed, "
                 f"seams from eq.10-11 (black)")
    fig.tight_layout()
    atomic_savefig(fig, folder / "fig21_grid_confidence.png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    files.append("fig21_grid_confidence.png")
    # batch: radius / centre error by diameter and outlier rate
    rows = batch_res["rows"]
    fig, axs = plt.subplots(1, 2, figsize=(10, 4))
    outl = sorted({r["outliers"] for r in rows})
    for k, key in enumerate(("dr_mm", "dc_mm")):
        for j, o in enumerate(outl):
            means, cis = [], []
            for d in DIAMETERS:
                v = np.array([r[key] for r in rows if r["diameter"] == d and r["outliers"] == o])
                v = np.abs(v) if key == "dr_mm" else v
                means.append(v.mean())
                cis.append(1.96 * v.std(ddof=1) / math.sqrt(len(v)) if len(v) > 1 else 0)
            axs[k].errorbar(np.array(DIAMETERS) + 0.2 * (j - 1), means, yerr=cis, fmt="o-",
                            capsize=3, label=f"{100 * o:.0f} % outliers")
        axs[k].set_xlabel("tank diameter [m]")
        axs[k].set_ylabel("|radius error| [mm]" if k == 0 else "centre error [mm]")
        axs[k].grid(alpha=0.3)
    axs[0].legend()
    fig.suptitle("batched tanks: mean with 95 % interval over placements, noise and seeds")
    fig.tight_layout()
    atomic_savefig(fig, folder / "batch_errors.png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    files.append("batch_errors.png")
    # Fig. 27: time split
    if "skipped" not in classic_res:
        fig, ax = plt.subplots(figsize=(6, 3))
        loc_p = search["locomotion_s"] / 60
        proc_p = (virtual["pipeline_s"] + search["wall_s"]) / 60
        ax.barh(["classic", "proposed (ds_jax)"], [classic_res["locomotion_min"], loc_p],
                label="locomotion")
        ax.barh(["classic", "proposed (ds_jax)"], [classic_res["processing_min"], proc_p],
                left=[classic_res["locomotion_min"], loc_p], label="processing")
        ax.set_xlabel("time [min]")
        ax.legend()
        ax.set_title("time split (Fig. 27 style)")
        fig.tight_layout()
        atomic_savefig(fig, folder / "fig27_time_split.png", dpi=110, bbox_inches="tight")
        plt.close(fig)
        files.append("fig27_time_split.png")
    return files


# ------------------------------------------------------------------------------ study


def _shell_m2(virtual: dict) -> str:
    """The observed share of the virtual tank's shell as an area (and the thesis's)."""
    area = 4 * math.pi * THESIS["radius_true"] ** 2
    return (f"{virtual['observed_share'] * area:.0f} m² of the {area:.0f} m² shell (thesis "
            f"{THESIS['proposed_observed'] / 100 * area:.0f} m²)")


def _ci(v) -> str:
    v = np.asarray(v, float)
    h = 1.96 * v.std(ddof=1) / math.sqrt(len(v)) if len(v) > 1 else float("nan")
    return f"{v.mean():.1f} ± {h:.1f}"


def tank_study(outdir, quick: bool = False, progress: bool = True):
    """Run every part (cached) and return ``(markdown, rows)``."""
    folder = pathlib.Path(outdir) / "tank"
    folder.mkdir(parents=True, exist_ok=True)
    s = {"quick": quick, "version": 2}
    v = _cached(folder, "virtual", s, lambda: virtual_tank(folder, quick),
                artefacts=("virtual_grid.npz",))
    se = _cached(folder, "search", s, lambda: observation_search(folder, quick))
    rm = _cached(folder, "room", s, lambda: real_room(folder, quick))
    # the binding's presence is part of the key: a part skipped without it is computed
    # once it is installed
    has_octomap = importlib.util.find_spec("octomap") is not None
    cl = _cached(folder, "classic", {**s, "octomap": has_octomap},
                 lambda: classic(folder, quick))
    tm = _cached(folder, "timing", s, lambda: timing(folder, quick))
    bt = _cached(folder, "batch", s, lambda: batch(folder, quick, progress))
    files = _figures(folder, v, bt, cl, se)

    c_th = np.array(THESIS["center"])

    proc_min = THESIS["total_min"] - THESIS["locomotion_min"]  # the thesis's processing
    thesis_c_err = float(np.linalg.norm(c_th - np.array([0, 0, THESIS["radius_true"]])))
    rows = [
        ("ch.3 §5 virtual tank radius [m] (true 9.125)", f"{THESIS['radius']:.3f}",
         f"{v['radius']:.4f}", "thesis error 0.22 % (it prints 0.021 %); ds_jax "
         f"{100 * abs(v['radius'] - 9.125) / 9.125:.3f} %, robust fit on fused points"),
        ("ch.3 §5 virtual tank centre [m]", "[0.098, -0.088, 9.037]",
         "[" + ", ".join(f"{x:.3f}" for x in v["center"]) + "]",
         f"centre error: thesis {1e3 * thesis_c_err:.0f} mm (if the true centre is [0, 0, "
         f"9.125]), ds_jax {v['center_error_mm']:.1f} mm"),
        ("ch.3 §6 real room (2.02 m square) as a sphere, radius [m]",
         f"{THESIS['room_radius']:.3f}", f"{rm['radius_geometric']:.3f}",
         f"simulated 2.02 m cube room, points within 0.25 m of two walls dropped, geometric "
         f"fit (kasa {rm['radius_kasa']:.3f}; robust {rm['radius_robust']:.1f} locks onto one "
         "wall: a room is not a sphere with outliers)"),
        ("ch.3 Table 3 observed area, proposed [%]", f"{THESIS['proposed_observed']:.2f}",
         f"{100 * v['observed_share']:.2f}", "voxels holding a fused point, from the "
         f"observation point, {_shell_m2(v)}; the thesis gives no rule for "
         "'observed' (ds_jax: a voxel with at least one fused point of the five Table 1 "
         "sources, ideal ray casting over their data-sheet fields of view)"
         + (f"; quick: sensors decimated ×{v['decimation']}" if quick else "")),
        ("ch.3 Table 3 predicted area, proposed [%]", f"{THESIS['predicted']:.2f}",
         f"{100 * (1 - v['observed_share']):.2f}", "every other voxel of the predicted grid"),
        ("ch.3 Table 3 distance travelled, proposed [m]", f"{THESIS['proposed_distance']:.3f}",
         f"{se['distance_m']:.3f}", "observation-point search "
         + ("reached the standard observation point" if se["status"] == "DONE" else
            f"did not reach the point ({se['reason']})")
         + f" in {se['n_motions']} motions; the path depends on the simulated bead "
         "geometry (10 cm × 2 cm: 3 cm beads are below the ToF's pixel size)"),
        ("ch.3 Fig. 27 locomotion time, proposed [min]", f"{THESIS['locomotion_min']:.2f}",
         f"{se['locomotion_s'] / 60:.2f}", "time model 0.05 m/s, 10°/s (assumed: the "
         "thesis gives no speeds)"),
        ("ch.3 Table 3 total time, proposed [min]", f"{THESIS['total_min']:.2f}",
         f"{(se['locomotion_s'] + se['wall_s'] + v['pipeline_s']) / 60:.2f}",
         f"locomotion + search image processing ({se['wall_s']:.1f} s) + pipeline "
         f"({v['pipeline_s']:.2f} s) on this machine. The thesis's total is mostly "
         f"processing: {proc_min:.2f} min after {THESIS['locomotion_min']:.2f} min of "
         f"locomotion, what its per-voxel fuzzy confidence at "
         f"{THESIS['fuzzy_s_per_voxel']} s per voxel takes for "
         f"{proc_min * 60 / THESIS['fuzzy_s_per_voxel']:,.0f} voxels (this grid: "
         f"{v['n_voxels']:,}); ds_jax computes every voxel in one call"),
    ]
    if "skipped" not in cl:
        rows += [
            ("ch.3 Table 3 distance travelled, classic [m]", f"{THESIS['classic_distance']:.3f}",
             f"{cl['distance_m']:.3f}", "calibrated: the per-scan processing time is chosen "
             "to give 52.006 m in 25 min" + (" (quick: 5 min of scanning, hence about a "
                                             "fifth of the distance)" if quick else "")),
            ("ch.3 Table 3 observed area, classic [%]", f"{THESIS['classic_observed']:.2f}",
             f"{100 * cl['observed_share']:.2f}", "real OctoMap, SR4000 10 m range; the "
             "thesis's 15.77 % matches a ~4 m useful range (see docs/tank.md)"),
        ]
    from ._grid import grid_size

    n10 = grid_size(5.0, 0.2)
    per_voxel = min(tm["grouped_s"], tm["scattered_s"]) / tm["n_voxels"]
    rows += [
        ("ch.3 §4.6 voxels of the 10 m tank", f"{THESIS['voxels_10m']}", f"{n10}",
         "corrected Alg.1 at vs = 0.2 m (`grid_size(5, 0.2)`)"),
        ("ch.3 §4.6 fuzzy confidence time per voxel [s]", "0.05",
         f"{per_voxel:.2e}", f"all {tm['n_voxels']} voxels of the 18.25 m grid in one "
         f"vectorised call on this machine: grouped {1e3 * tm['grouped_s']:.1f} ms, "
         f"scattered {1e3 * tm['scattered_s']:.1f} ms (the thesis times its evaluation per voxel)"),
    ]
    # batch table
    brows = bt["rows"]
    lines = ["| diameter [m] | outliers | tanks | \\|Δr\\| mm (mean ± 95 %) | Δc mm | "
             "observed % |", "|---|---|---|---|---|---|"]
    for d in DIAMETERS:
        for o in sorted({r["outliers"] for r in brows}):
            sel = [r for r in brows if r["diameter"] == d and r["outliers"] == o]
            lines.append(f"| {d} | {100 * o:.0f} % | {len(sel)} | "
                         f"{_ci([abs(r['dr_mm']) for r in sel])} | "
                         f"{_ci([r['dc_mm'] for r in sel])} | "
                         f"{_ci([100 * r['observed'] for r in sel])} |")
    tps = bt["tanks_per_s"]
    md = [
        "## Tank inspection (ch.3)", "",
        f"The 18.25 m virtual tank seen from the observation point by the five Table 1 "
        f"sources ({v['n_points']} valid points, fused to {v['n_fused']} by eq.1), the "
        f"robust sphere fit, eq.10-11 courses and the predicted grid of {v['n_voxels']} voxels "
        f"with their fuzzy confidence (pipeline {v['pipeline_s']:.2f} s after "
        f"{v['compile_s']:.0f} s of compilation).", "",
        *[f"![{f}](tank/{f})" for f in files], "",
        f"**Batch** ({len(brows)} tanks, sensors decimated ×{bt['decimation']}; "
        f"{'' if tps is None else f'{tps:.1f} tanks/s on this machine'}):", "",
        *lines, "",
        "Assumptions and settings: `ds_jax/tank/_pipeline.py` (seam position, z4 noise, "
        "observed-voxel rule), `ds_jax/tank/confidence.fll` (confidence model), "
        "`ds_jax/tank/_mapping.py` (classic baseline), `ds_jax/tank/_observation.py` "
        "(search). Cached parts: `tank/*.json`.",
    ]
    if "skipped" in cl:
        md += ["", (f"**The classic baseline (Table 3's classic column) was not run**: "
                    f"{cl['skipped']}. Install it with `pip install -e \".[octomap]\"`; a "
                    f"rerun on this folder then computes only that part.")]
    return "\n".join(md) + "\n", rows
