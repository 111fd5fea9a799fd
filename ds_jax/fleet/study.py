"""The ch.4 study for ``ds-jax reproduce``: the thesis's flight on the Fig.14-like course,
then a batch over random courses and seeds.

Parts (each cached as JSON under ``outdir/fleet/``, written atomically; a rerun with the
same settings reuses finished parts, so an interrupted study resumes; the batch is cached
chunk by chunk):

* ``thesis_design``: the fleet as designed (``default_params()``, ``default_config()``) on
  :func:`~ds_jax.fleet.thesis_course` in **MJX** mode with the SR4000 sensor: paths in the
  X-Y and X-Z planes (Fig.14), boxplots of the four distance families (Fig.15: distances
  from the leader, from the middle, the right and the left worker to the others, sampled
  every 0.2 s), the distance deviation over time, and the metrics.
* ``thesis_tuned``: the same flight with the settings of :data:`TUNED` (what we changed to
  bring the fleet closer to the thesis's result; reasons there).
* ``thesis_starts_tuned``: the tuned flight from 8 starts jittered by 0.1 m, in one
  vmapped call (:func:`thesis_starts`): the distribution of the maximum deviation, since
  one flight's maximum is one sample.
* ``batch``: B random courses (``random_course``) × seeds, B = 1024 (full) or 16 (quick):
  success rate, collision rates (drone–drone, drone–obstacle), formation-error
  percentiles and time to goal with 95 % intervals. MJX on a GPU; on a CPU the kinematic
  mode with a decimated sensor (the physics and the sensor are stated in the table).

``fleet_study(outdir, quick)`` returns ``(markdown, rows)`` where rows are
``(quantity, thesis, ds_jax, note)`` for the report's headline table.
"""

from __future__ import annotations

import pathlib
import time

import numpy as np

from .._util import atomic_savefig, atomic_savez
from .._util import cached_json as _cached
from ..stats import mean_ci, wilson

#: The thesis's result (ch.4 §IV): no collision; worker–leader distances within 20 cm.
THESIS = {"max_deviation_m": 0.20, "collisions": 0}

#: Settings of the ``thesis_tuned`` run (everything else as designed). ``mf:`` entries scale
#: an engine variable's membership functions (every vertex and the range;
#: ``ds_jax.fleet._sweep``); ``memory_s`` is the obstacle memory of the deviation FIS
#: (``ds_jax.fleet._sim``). Found by hand from a diagnosis of the design's flight
#: (kinematic mode, the quick study's 88 × 72 sensor, then confirmed in MJX); why each:
#:
#: * ``mf:leader_position.out0`` 0.37 — the leader's vx sets (Table 2), i.e. its cruise
#:   speed 0.6775 -> 0.25 m/s. As designed the workers' top speed (the same Table 2 sets,
#:   §III-B) equals the leader's cruise speed: a worker that falls behind never catches up
#:   (max deviation 1.9 m). A worker must also *turn* to move sideways (it has no vy), so
#:   the leader must be slow next to the workers' 0.68 m/s and ±2.9 rad/s.
#: * ``mf:worker_vx.in0`` 0.6 — the worker's δe sets × 1/20 -> × 0.03: at 0.25 m/s a
#:   worker trails its slot by 0.07 m (0.15 m with the design's sets).
#: * ``mf:worker_wz.in0`` 0.6 — the worker's δa sets × 0.6: a stiffer heading loop; with
#:   the faster workers the loops after a disturbance stay small.
#: * ``mf:deviation.out0``/``out1`` 0.3 — the deviation FIS swings the formation by
#:   ±45° instead of ±150° (a 150° swing moves a 2.1 m slot by 4 m; the workers cut the
#:   arc); 45° is what puts the right worker into the leader's track past the column and
#:   lifts the back line over the wall.
#: * ``mf:deviation.in0`` 1.5 — its δe sets (Close up to 3.45 m, SoFar from 4.05 m):
#:   together with ``memory_s`` the rotation lasts until the back line, 1.5 m behind the
#:   leader, has passed the obstacle.
#: * ``memory_s`` 30 s — the deviation FIS keeps the last nearest obstacle after it left
#:   the SR4000's forward view (``ds_jax.fleet._sim`` docstring); without it the
#:   formation swings back into the column as soon as the leader is abreast of it.
#: * ``switch_distance`` 1.5 m, ``mf:obstacle_avoidance.out0``/``out1`` 0.5 — the leader
#:   hands over to the avoider closer to the obstacle and sidesteps/climbs at ≤ 0.47 m/s
#:   instead of 0.93 m/s (the workers follow lateral moves only by turning).
#: * ``mf:leader_position.out2`` 0.08 — the leader's position-control vz sets (Table 2)
#:   × 0.08: after climbing over an obstacle the leader sinks back slowly, so the back line
#:   1.5 m behind it is not pulled down onto the obstacle it is still passing (MJX: 7
#:   contact events with × 0.3, 3 with × 0.15; kinematic, with the two settings below: 2
#:   with × 0.15, 1 with × 0.1, 0 with × 0.08, the workers grazing the gate's tops).
#: * ``worker_heading_gate`` 1 — a worker turns before it drives (its vx × max(cos δa, 0);
#:   ``FleetConfig``): the thesis's single-input worker drives at the speed of δe whatever
#:   the bearing, so when its slot moves sideways it overshoots forwards. Kinematic, 44 × 36
#:   sensor: max deviation 0.79 -> 0.41 m alone.
#: * ``worker_lookahead_m`` 0.1 m — a worker turns towards the point 0.1 m ahead of its
#:   slot (``FleetConfig``): aimed at the slot itself its heading is hypersensitive close
#:   behind it and, with the gate, it stops and goes (0.07-0.55 m/s behind a 0.25 m/s
#:   leader). Thesis course, 8 starts jittered by 0.1 m, 88 × 72 sensor, float64, max
#:   deviation mean 0.295 -> 0.233 m in MJX (0.204 -> 0.180 m kinematic); 0.05 / 0.15 /
#:   0.2 / 0.3 m gave 0.261 / 0.246 / 0.287 / 0.366 m in MJX.
#: * ``worker_lateral_gain`` 0.5 /s — a worker also moves sideways, vy = 0.5 /s × its
#:   slot's lateral offset (``FleetConfig``; the thesis's workers have no vy and must turn
#:   to follow a slot that moves sideways). Thesis course, the same 8 jittered starts, MJX:
#:   max deviation mean 0.233 -> 0.192 m (88 × 72 sensor; gain 1 / 2 / 3: 0.186 / 0.196 /
#:   0.194 m) and, full SR4000, median 0.220 -> 0.190 m, worst 0.239 -> 0.212 m, 1 -> 6
#:   of 8 flights ≤ 0.20 m (gain 1: median 0.199 m, 4 of 8).
#: * ``deviation_rate_dps`` 6 °/s — the deviation angles move at most 6 °/s
#:   (``FlightConfig``), so the slots swing along their circle round the leader instead of
#:   jumping when the nearest obstacle changes (0.41 -> 0.17 m kinematic with the gate; MJX
#:   full sensor 1.17 -> 0.23 m with all three changes; 4-8 °/s gave 0.23-0.31 m).
#: * ``cube_half`` 0.6 m, ``escape_speed`` 0.5 m/s — a smaller security cube and a gentler
#:   slide: with the workers close to the leader's track the design's cube (0.75 m) fired
#:   on the neighbours and the 1 m/s slide itself threw the workers out of formation.
TUNED = {"mf:leader_position.out0": 0.37, "mf:leader_position.out2": 0.08,
         "worker_heading_gate": 1.0, "worker_lookahead_m": 0.1, "worker_lateral_gain": 0.5,
         "deviation_rate_dps": 6.0,
         "mf:worker_vx.in0": 0.6, "mf:worker_wz.in0": 0.6, "mf:deviation.out0": 0.3,
         "mf:deviation.out1": 0.3, "mf:deviation.in0": 1.5, "switch_distance": 1.5,
         "mf:obstacle_avoidance.out0": 0.5, "mf:obstacle_avoidance.out1": 0.5,
         "cube_half": 0.6, "escape_speed": 0.5, "memory_s": 30.0}

DRONES = ("leader", "middle", "left", "right")  # fleet order: leader, vd_cruiser rows


# ----------------------------------------------------------------------------- plots


def _obstacle_patches(ax, obstacles, plane: str):
    """Draws the used obstacle slots projected on ``plane`` ("xy" or "xz")."""
    import matplotlib.patches as mp

    kind = np.asarray(obstacles.kind)
    c = np.asarray(obstacles.center, float)
    h = np.asarray(obstacles.half_size, float)
    m = np.asarray(obstacles.mask, bool)
    j = 1 if plane == "xy" else 2
    for k in np.nonzero(m)[0]:
        if kind[k] == 1:
            ax.add_patch(mp.Circle((c[k, 0], c[k, j]), h[k, 0], color="0.55", alpha=0.6))
        else:
            ax.add_patch(mp.Rectangle((c[k, 0] - h[k, 0], c[k, j] - h[k, j]), 2 * h[k, 0],
                                      2 * h[k, j], color="0.55", alpha=0.6))


def plot_paths(log: dict, course: dict, path, title: str = ""):
    """Fig.14-like figure: every drone's path in the X-Y (top view) and X-Z (side view)
    planes, obstacles in grey, safe-mode samples marked. ``log``: FlightLog fields as numpy;
    ``course``: ``{"start", "goal", "obstacles"}``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pos = np.asarray(log["pos"], float)
    safe = np.asarray(log["safe"], bool)
    fig, axs = plt.subplots(2, 1, figsize=(12, 7.5), sharex=True)
    for ax, plane, j, lab in ((axs[0], "xy", 1, "Y [m]"), (axs[1], "xz", 2, "Z [m]")):
        _obstacle_patches(ax, course["obstacles"], plane)
        for i, name in enumerate(DRONES[:pos.shape[1]]):
            ax.plot(pos[:, i, 0], pos[:, i, j], lw=1.4, label=name)
        if safe.any():
            ax.plot(pos[safe, 0, 0], pos[safe, 0, j], ".", ms=3, color="k",
                    label="leader, safe (line) mode")
        g, s = np.asarray(course["goal"]), np.asarray(course["start"])
        ax.plot([s[0]], [s[j]], "g^", ms=8)
        ax.plot([g[0]], [g[j]], "r*", ms=12)
        ax.set_ylabel(lab)
        ax.grid(True, alpha=0.3)
        ax.set_aspect("equal", adjustable="datalim")
    axs[0].set_title("(A) X-Y plane (top view)" + (f" — {title}" if title else ""))
    axs[1].set_title("(C) X-Z plane (side view)")
    axs[1].set_xlabel("X [m]")
    axs[0].legend(fontsize=8, loc="upper right", ncol=5)
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=110)
    plt.close(fig)
    return path


def distance_families(distances) -> dict:
    """Fig.15's four families from ``distances (S, N, N)``: for each reference drone the
    distances to the three others, ``{reference: {other: (S,)}}``."""
    d = np.asarray(distances, float)
    n = d.shape[1]
    return {DRONES[r]: {DRONES[o]: d[:, r, o] for o in range(n) if o != r} for r in range(n)}


def plot_distances(log: dict, path, formation: dict | None = None, title: str = ""):
    """Fig.15-like boxplots: (A) from the leader to the workers, (B) from the middle,
    (C) the right and (D) the left worker to the others (0.2 s samples). ``formation``:
    ``{(ref, other): value}`` cruiser distances drawn as ticks."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fam = distance_families(log["distances"])
    order = [("leader", "A"), ("middle", "B"), ("right", "C"), ("left", "D")]
    fig, axs = plt.subplots(1, 4, figsize=(15, 4.2), sharey=True)
    for ax, (ref, letter) in zip(axs, order):
        if ref not in fam:
            continue
        others = list(fam[ref])
        ax.boxplot([fam[ref][o] for o in others], tick_labels=others, whis=1.5)
        if formation:
            for k, o in enumerate(others):
                v = formation.get((ref, o))
                if v is not None:
                    ax.plot([k + 0.6, k + 1.4], [v, v], "r--", lw=1)
        ax.set_title(f"({letter}) distances from the {ref}", fontsize=10)
        ax.grid(True, axis="y", alpha=0.3)
    axs[0].set_ylabel("distance [m]")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=110)
    plt.close(fig)
    return path


def plot_deviation(log: dict, path, limit: float = THESIS["max_deviation_m"], title=""):
    """Distance deviation of each worker over time, the 0.2 m line, transitions shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.asarray(log["time"], float)
    dev = np.asarray(log["deviation"], float)
    tr = np.asarray(log["transition"], bool)
    safe = np.asarray(log["safe"], bool)
    av = np.asarray(log["avoid"], float) > 0.5
    fig, ax = plt.subplots(figsize=(12, 3.8))
    for w in range(dev.shape[1]):
        ax.plot(t, dev[:, w], lw=1.2, label=DRONES[w + 1])
    ax.axhline(limit, color="r", ls="--", lw=1, label=f"thesis {limit:.2f} m")
    y = max(float(np.nanmax(dev)) if dev.size else 1.0, limit) * 1.05
    ax.fill_between(t, 0, y, where=tr, color="0.8", alpha=0.6, step="mid",
                    label="transition (excluded)")
    ax.fill_between(t, 0, y, where=safe & ~tr, color="C4", alpha=0.15, step="mid",
                    label="safe mode")
    ax.fill_between(t, 0, 0.03 * y, where=av, color="k", alpha=0.5, step="mid",
                    label="leader avoiding")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("| |w - L| - formation | [m]")
    ax.set_ylim(0, y)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, ncol=4)
    if title:
        ax.set_title(title)
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=110)
    plt.close(fig)
    return path


def formation_distances(cfg) -> dict:
    """Cruiser-formation distances ``{(ref, other): m}`` between all drones."""
    vd = np.concatenate([np.zeros((1, 3)), np.asarray(cfg.vd_cruiser, float)])
    n = vd.shape[0]
    return {(DRONES[a], DRONES[b]): float(np.linalg.norm(vd[a] - vd[b]))
            for a in range(n) for b in range(n) if a != b}


# ----------------------------------------------------------------------------- runs


#: The named controller variants of :func:`flight_settings` (and ``--variant``).
VARIANTS = ("design", "tuned", "learned")

#: Folder of the shipped ``learned`` variant (``engines/*.fll`` and ``config.json``).
LEARNED_DIR = pathlib.Path(__file__).resolve().parent / "learned"


def learned_params():
    """``(params, cfg, fcfg)`` of the shipped ``learned`` variant, read from
    :data:`LEARNED_DIR` by
    :func:`~ds_jax.fleet.load_learned` (float64 leaves under ``jax_enable_x64``, else
    float32).

    Since 2026-12-24 (fifth variant): ``sims/runs/fleet_map_v5_h100``, the fourth with
    ``FleetConfig.cube_half = 0.45`` m and the workers' obstacle map
    (``FlightSetup.sp_memory = 16384``, :func:`variant_sp_memory`), chosen by
    ``sims/fleet_blend.py`` on 1,024 validation courses in MJX (an H100). The fourth
    (``sims/runs/fleet_blend_v4_h200``): the engines and settings of the second run with
    ``FleetConfig.leader_wait_m = 0.12`` m, chosen on 256 validation courses. The second run
    (``sims/runs/fleet_learn_v2_cpu``): kinematic SNES on the
    2-core CPU (P = C = V = 8, 20 generations, ``FitnessWeights()``) from the first learned
    variant with the leader's vx universe at [0, 0.55] m/s (``sims/fleet_learn.py
    --base learned --leader-speed 0.55``), the mean of generation 15. The first learned
    variant (``sims/runs/fleet_learn_kinematic_h200``: SNES on an H200 from ``tuned``, P = C
    = 64, ``FITNESS_V1``) flew as slowly as ``tuned`` (docs/fleet.md)."""
    from ._learn import load_learned

    return load_learned(LEARNED_DIR)


def variant_sp_memory(name: str) -> int:
    """The ``FlightSetup.sp_memory`` a named variant flies with: the shipped ``learned``
    variant's (:func:`~ds_jax.fleet.learned_sp_memory` of :data:`LEARNED_DIR`), 0 (the
    thesis's self-preservation) for ``design`` and ``tuned``."""
    from ._learn import learned_sp_memory

    if name not in VARIANTS:
        raise ValueError(f"variant: expected one of {', '.join(VARIANTS)}, got {name!r}")
    return learned_sp_memory(LEARNED_DIR) if name == "learned" else 0


def flight_settings(name: str, overrides: dict | None = None):
    """``(params, cfg, fcfg)`` of a named variant, with optional extra ``overrides``.

    Args:
        name: ``"design"`` (the defaults), ``"tuned"`` (the defaults with :data:`TUNED`) or
            ``"learned"`` (:func:`learned_params`).
        overrides: ``{setting: value}`` applied on top by
            :func:`~ds_jax.fleet.apply_settings` (names: ``ds_jax.fleet._sweep.AXES``).

    Raises:
        ValueError: ``name`` is not one of :data:`VARIANTS`.
    """
    from ._config import default_config, default_params
    from ._sim import default_flight_config
    from ._sweep import apply_settings

    if name not in VARIANTS:
        raise ValueError(f"variant: expected one of {', '.join(VARIANTS)}, got {name!r}")
    if name == "learned":
        p, c, f = learned_params()
    else:
        p, c, f = default_params(), default_config(), default_flight_config()
    settings = dict(TUNED) if name == "tuned" else {}
    settings.update(overrides or {})
    if settings:
        p, c, f = apply_settings(p, c, f, list(settings), list(settings.values()))
    return p, c, f


def _course_dict(course):
    return {"start": np.asarray(course.start), "goal": np.asarray(course.goal),
            "obstacles": course.obstacles}


def fly_once(setup, course, variant: str = "design", seed: int = 0, overrides=None):
    """One flight: ``(metrics dict, log dict of numpy arrays, seconds of the call incl.
    compilation, the FleetConfig flown)``."""
    import jax

    from ._sim import cached_flight, metrics_dict

    fly = cached_flight(setup)
    p, c, f = flight_settings(variant)
    t0 = time.perf_counter()
    flight = fly(jax.random.key(seed), p, c, course, f)
    jax.block_until_ready(flight)
    first = time.perf_counter() - t0
    log = {k: np.asarray(v) for k, v in flight.log._asdict().items()}
    return metrics_dict(flight.metrics), log, first, c


def thesis_setup(sp_memory: int = 0):
    from ._sensing import SR4000
    from ._sim import FlightSetup

    # 260 s: the tuned leader cruises at 0.25 m/s and reaches the goal after ~200 s. The
    # full SR4000 and Pv field in both modes (until 2026-12-21 the quick study flew an
    # 88 x 72 sensor): the thesis's result is about its sensor, and the tuned flight takes
    # 33 s on the 2-core CPU (`ds-jax fleet fly`, compilation included). The same for the
    # quick and the full study, which therefore share these flights' caches.
    return FlightSetup(mode="mjx", horizon_s=260.0, sensor=SR4000, sp_memory=sp_memory)


def thesis_flight(folder: pathlib.Path, variant: str) -> dict:
    """The Fig.14 course in MJX mode; writes the figures and the log (npz)."""
    from ._scene import thesis_course

    setup = thesis_setup(variant_sp_memory(variant))
    course = thesis_course(setup.capacity)
    metrics, log, first, cfg = fly_once(setup, course, variant)
    atomic_savez(folder / f"thesis_{variant}_log.npz", compressed=True, **log)
    _figures_thesis(folder, variant, log, course, cfg)
    _, _, fcfg = flight_settings(variant)
    return {"metrics": metrics, "first_call_s": first, "setup": _setup_dict(setup),
            "variant": variant, "settings": TUNED if variant == "tuned" else {},
            "learned": settings_digest(learned_params()) if variant == "learned" else None,
            "flight_config": {k: float(v) for k, v in fcfg._asdict().items()}}


def thesis_starts(n: int = 8, seed: int = 7, jitter: float = 0.1, variant: str = "tuned",
                  settings=None, sp_memory: int | None = None) -> dict:
    """The Fig.14 course flown with a variant's settings (or explicit ``settings``, a
    ``(params, cfg, fcfg)`` triple) from ``n`` starts, each drone's start coordinates
    moved by ``jitter · U(-1, 1)`` m (keys ``split(key(seed), n)``), in one vmapped call:
    one flight's maximum deviation is one sample, this is its distribution.
    ``sp_memory``: ``FlightSetup.sp_memory`` (None: :func:`variant_sp_memory`)."""
    import jax
    import jax.numpy as jnp

    from ._scene import thesis_course
    from ._sim import cached_flight

    if sp_memory is None:
        sp_memory = variant_sp_memory(variant)
    setup = thesis_setup(sp_memory)._replace(log_positions=False)
    course = thesis_course(setup.capacity)
    courses = jax.tree.map(lambda x: jnp.broadcast_to(x, (n, *jnp.shape(x))), course)
    p, c, f = flight_settings(variant) if settings is None else settings
    f = f._replace(start_jitter=f.start_jitter * 0 + jitter)
    t0 = time.perf_counter()
    fl = cached_flight(setup).batch(jax.random.split(jax.random.key(seed), n), p, c,
                                    courses, f)
    jax.block_until_ready(fl)
    return {"records": _records(fl, n), "n": n, "seed": seed, "variant": variant,
            "jitter_m": jitter, "setup": _setup_dict(setup),
            "wall_s": time.perf_counter() - t0}


def thesis_artefacts(variant: str) -> tuple[str, ...]:
    """Files :func:`thesis_flight` writes (hashed in its cache: a missing, empty or changed
    one makes the rerun fly it again)."""
    return (f"thesis_{variant}_log.npz", f"fig14_paths_{variant}.png",
            f"fig15_distances_{variant}.png", f"deviation_{variant}.png")


def _figures_thesis(folder, variant, log, course, cfg):
    label = {"design": "as designed", "tuned": "tuned (study.TUNED)",
             "learned": "learned (fleet.learned_params)"}[variant]
    plot_paths(log, _course_dict(course), folder / f"fig14_paths_{variant}.png",
               f"MJX, {label}")
    plot_distances(log, folder / f"fig15_distances_{variant}.png", formation_distances(cfg),
                   f"Fig.15-like distance families (0.2 s samples), {label}; red: cruiser "
                   "formation")
    plot_deviation(log, folder / f"deviation_{variant}.png",
                   title=f"worker–leader distance deviation, {label}")


def _setup_dict(setup) -> dict:
    d = setup._asdict()
    d["sensor"] = dict(setup.sensor._asdict())
    if not setup.sp_memory:  # the key of every cache written before the fields existed
        for k in ("sp_memory", "sp_map_cell", "sp_map_reach"):
            del d[k]
    return d


#: Batch horizons [s] per variant (full, quick): the design's leader cruises at 0.68 m/s, the
#: tuned one at 0.25 m/s (30 m courses: ~45 s and ~125 s of flight plus the detours).
#: The learned variant (from ``tuned``; its leader cruises faster, about 100 s to the goal)
#: flies the tuned horizons.
HORIZONS = {"design": (90.0, 60.0), "tuned": (180.0, 170.0), "learned": (180.0, 170.0)}


def batch_setup(quick: bool, gpu: bool, variant: str = "design",
                sp_memory: int | None = None):
    """The batch study's :class:`~ds_jax.fleet.FlightSetup`: MJX with the full SR4000 on a
    GPU, else the kinematic model with a 44 × 36 sensor (``quick``: 16 cloud points, 24
    self-preservation vectors). ``sp_memory`` None: the variant's
    (:func:`variant_sp_memory`)."""
    from ._sensing import SR4000
    from ._sim import FlightSetup

    horizon = HORIZONS[variant][1 if quick and not gpu else 0]
    if sp_memory is None:
        sp_memory = variant_sp_memory(variant)
    if gpu:
        return FlightSetup(mode="mjx", horizon_s=horizon, log_positions=False,
                           sp_memory=sp_memory)
    if quick:
        return FlightSetup(mode="kinematic", horizon_s=horizon, n_face=2, sensing="sr4000",
                           sensor=SR4000._replace(n_h=44, n_v=36), n_points=16,
                           log_positions=False, sp_memory=sp_memory)
    return FlightSetup(mode="kinematic", horizon_s=horizon, n_face=4,
                       sensor=SR4000._replace(n_h=44, n_v=36), log_positions=False,
                       sp_memory=sp_memory)


#: Keys of the per-flight batch records.
BATCH_FIELDS = ("collisions", "collisions_drone", "collisions_obstacle", "floor_contacts",
                "max_distance_deviation_m", "max_distance_deviation_all_m",
                "deviation_p50_m", "deviation_p95_m", "deviation_p99_m", "reached_goal",
                "time_to_goal_s", "diverged", "safe_time_s", "obstacle_contact_leader",
                "obstacle_contact_workers")


def settings_digest(settings) -> str:
    """sha256 of a ``(params, cfg, fcfg)`` triple's numbers (float64 bytes, leaf order)."""
    import hashlib

    import jax

    h = hashlib.sha256()
    for x in jax.tree.leaves(settings):
        a = np.ascontiguousarray(np.asarray(x, np.float64))
        h.update(f"{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def batch(folder: pathlib.Path, quick: bool, variant: str = "design", progress=True,
          n_courses: int | None = None, chunk: int | None = None, seed: int = 2021,
          settings=None, sp_memory: int | None = None) -> dict:
    """B random courses × seeds (one vmapped program per chunk; chunks cached).

    ``settings``: an explicit ``(params, cfg, fcfg)`` (e.g. ``fleet.load_learned(DIR)`` of a
    learning run) flown instead of the variant's own; ``variant`` then gives the horizon
    and the cache's name, and the cache is keyed on the settings' numbers as well.
    ``sp_memory``: ``FlightSetup.sp_memory`` (None: the variant's,
    :func:`variant_sp_memory`; pass an export's :func:`~ds_jax.fleet.learned_sp_memory`
    with its ``settings``).
    """
    import jax

    from ._scene import random_course
    from ._sim import cached_flight, check_memory

    gpu = jax.default_backend() == "gpu"
    setup = batch_setup(quick, gpu, variant, sp_memory)
    b = n_courses or (16 if quick else 1024)
    chunk = chunk or (b if gpu else min(b, 16 if quick else 64))
    check_memory(setup, chunk, courses=b, what=f"batch ({b} courses in chunks of {chunk})")
    fly = cached_flight(setup)
    p, c, f = flight_settings(variant) if settings is None else settings
    f = f._replace(start_jitter=f.start_jitter * 0 + 0.1)
    keys = jax.random.split(jax.random.key(seed), 2 * b)
    ckeys, fkeys = keys[:b], keys[b:]
    courses = jax.vmap(lambda k: random_course(k, setup.capacity))(ckeys)
    records, wall, first = [], 0.0, None
    doc = {"setup": _setup_dict(setup), "variant": variant, "seed": seed, "b": b,
           "chunk": chunk, "version": 2}
    if settings is not None:
        doc["settings"] = settings_digest((p, c, f))
    for lo in range(0, b, chunk):
        hi = min(b, lo + chunk)

        def compute(lo=lo, hi=hi):
            idx = np.arange(lo, lo + chunk) % b  # pad the last chunk (same shape)
            sub = jax.tree.map(lambda x: x[idx], courses)
            t0 = time.perf_counter()
            fl = fly.batch(fkeys[idx], p, c, sub, f)
            jax.block_until_ready(fl)
            dt = time.perf_counter() - t0
            return {"records": _records(fl, hi - lo), "wall_s": dt}

        part = _cached(folder, f"batch_{variant}_{lo:05d}", doc, compute)
        records += part["records"]
        wall += part["wall_s"]
        first = part["wall_s"] if first is None else first
        if progress:
            print(f"  fleet batch {hi}/{b} ({part['wall_s']:.1f} s)", flush=True)
    return {"records": records, "setup": _setup_dict(setup), "b": b, "chunk": chunk,
            "wall_s": wall, "first_chunk_s": first, "device": jax.default_backend(),
            "physics": setup.mode}


def _records(fl, n: int) -> list[dict]:
    """The first ``n`` flights of a batched ``Flight`` as :data:`BATCH_FIELDS` records."""
    md = {k: np.asarray(v) for k, v in fl.metrics._asdict().items()}
    hit = np.asarray(fl.log.hit_obstacle)  # (B, samples, N): who touched
    md["obstacle_contact_leader"] = hit[:, :, 0].any(axis=1)
    md["obstacle_contact_workers"] = hit[:, :, 1:].any(axis=(1, 2))
    return [_record(md, i) for i in range(n)]


def _record(md: dict, i: int) -> dict:
    out = {}
    for k in BATCH_FIELDS:
        v = md[k][i]
        if v.dtype == bool:
            out[k] = bool(v)
        elif np.issubdtype(v.dtype, np.integer):
            out[k] = int(v)
        else:
            out[k] = float(v) if np.isfinite(v) else None
    return out


# ----------------------------------------------------------------------------- stats


def batch_summary(records) -> dict:
    n = len(records)

    def rate(pred):
        return wilson(sum(1 for r in records if pred(r)), n)

    out = {
        "n": n,
        "success": rate(lambda r: r["reached_goal"] and r["collisions"] == 0
                        and not r["diverged"]),
        "reached": rate(lambda r: r["reached_goal"]),
        "any_collision": rate(lambda r: r["collisions"] > 0),
        "drone_collision": rate(lambda r: r["collisions_drone"] > 0),
        "obstacle_collision": rate(lambda r: r["collisions_obstacle"] > 0),
        "leader_obstacle": rate(lambda r: r["obstacle_contact_leader"]),
        "worker_obstacle": rate(lambda r: r["obstacle_contact_workers"]),
        "diverged": rate(lambda r: r["diverged"]),
        "within_020": rate(lambda r: r["max_distance_deviation_m"] is not None
                           and r["max_distance_deviation_m"] <= THESIS["max_deviation_m"]),
    }
    for k in ("collisions_drone", "collisions_obstacle", "max_distance_deviation_m",
              "deviation_p50_m", "deviation_p95_m", "deviation_p99_m", "time_to_goal_s"):
        out[k] = mean_ci([r[k] for r in records])
    return out


def _rate(t):
    p, lo, hi = t
    return f"{100 * p:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}]"


def _mci(t, unit="", digits=3):
    m, h, n = t
    if n == 0:
        return "—"
    return f"{m:.{digits}f} ± {h:.{digits}f}{unit} (n = {n})"


def batch_table(summs: dict) -> list[str]:
    """Markdown lines of the batch table: one rate/mean column pair per entry of ``summs``
    (``{"design"|"tuned": batch_summary(...)}``), in that order."""
    def rate(v):
        return f"{100 * v[0]:.1f} %", f"[{100 * v[1]:.1f}, {100 * v[2]:.1f}] %"

    def mean(v):
        return f"{v[0]:.3f}", f"± {v[1]:.3f} (n = {v[2]})"

    head = " | ".join(f"{LABELS.get(v, v)} | 95 % interval" for v in summs)
    lines = [f"| quantity | {head} |", "|---|" + "---|---|" * len(summs)]
    for lab, key, fmt in (
            ("success (goal, no collision, no divergence)", "success", rate),
            ("reached the goal", "reached", rate),
            ("≥ 1 collision", "any_collision", rate),
            ("≥ 1 drone–drone collision", "drone_collision", rate),
            ("≥ 1 drone–obstacle collision", "obstacle_collision", rate),
            ("… of the leader", "leader_obstacle", rate),
            ("… of a worker", "worker_obstacle", rate),
            ("max deviation ≤ 0.20 m", "within_020", rate),
            ("diverged", "diverged", rate),
            ("drone–drone events per flight (mean over flights)", "collisions_drone", mean),
            ("drone–obstacle events per flight (mean over flights)", "collisions_obstacle",
             mean),
            ("max distance deviation [m] (mean over flights)", "max_distance_deviation_m",
             mean),
            ("deviation p50 [m] (mean over flights)", "deviation_p50_m", mean),
            ("deviation p95 [m] (mean over flights)", "deviation_p95_m", mean),
            ("deviation p99 [m] (mean over flights)", "deviation_p99_m", mean),
            ("time to goal [s] (mean over flights)", "time_to_goal_s", mean)):
        cells = [c for summ in summs.values() for c in fmt(summ[key])]
        lines.append(f"| {lab} | " + " | ".join(cells) + " |")
    return lines


# ----------------------------------------------------------------------------- study


#: Labels of the variants in figures and tables.
LABELS = {"design": "as designed", "tuned": "tuned", "learned": "learned"}


def plot_membership_change(before, after, path, names=("tuned", "learned")):
    """Every membership function of the eight ch.4 engines before (dashed) and after
    (solid): one row per engine, one panel per variable (inputs, then outputs).

    Args:
        before, after: :class:`~ds_jax.fleet.FleetParams` (e.g. of ``tuned`` and
            ``learned``).
        path: PNG file to write.
        names: legend names of ``before`` and ``after``.
    """
    from matplotlib.lines import Line2D

    from .._util import atomic_savefig
    from ..fuzzy._plot import _figure, _membership_fn, axis_label
    from ._config import ENGINES, _engines

    eng = _engines("product")
    rows = []
    for field in ENGINES:
        st = eng[field].structure
        a, b = getattr(before, field), getattr(after, field)
        rows.append((field, [(v, "in", pa, pb) for v, pa, pb in zip(st.inputs, a.inputs,
                                                                    b.inputs)]
                     + [(v, "out", pa, pb) for v, pa, pb in zip(st.outputs, a.outputs,
                                                                b.outputs)]))
    ncol = max(len(r[1]) for r in rows)
    fig = _figure(3.1 * ncol, 2.35 * len(rows) + 0.8)
    for r, (field, panels) in enumerate(rows):
        for c, (var, side, pa, pb) in enumerate(panels):
            ax = fig.add_subplot(len(rows), ncol, r * ncol + c + 1)
            lo = min(float(np.asarray(pa.range)[0]), float(np.asarray(pb.range)[0]))
            hi = max(float(np.asarray(pa.range)[1]), float(np.asarray(pb.range)[1]))
            xs = np.linspace(lo, hi, 301)
            for k, (t, ta, tb) in enumerate(zip(var.terms, pa.terms, pb.terms)):
                for tp, ls in ((ta, "--"), (tb, "-")):
                    ax.plot(xs, np.asarray(_membership_fn(t.kind)(np.asarray(tp, float), xs)),
                            ls=ls, color=f"C{k % 10}", lw=1.2)
            ax.set_ylim(-0.03, 1.08)
            ax.set_title(f"{field} {side} {var.name}", fontsize=8)
            ax.set_xlabel(axis_label(var), fontsize=7)
            ax.tick_params(labelsize=6)
            if c == 0:
                ax.set_ylabel("μ", fontsize=8)
    fig.legend([Line2D([], [], ls="--", color="k"), Line2D([], [], ls="-", color="k")],
               list(names), loc="upper left", fontsize=9)
    fig.suptitle(f"Membership functions of the eight ch.4 engines: {names[0]} (dashed) and "
                 f"{names[1]} (solid); colours: terms", fontsize=11)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    return atomic_savefig(fig, pathlib.Path(path), format="png", dpi=80)


def fleet_study(outdir, quick: bool = False, progress: bool = True):
    """Run every part (cached) and return ``(markdown, rows)``: the thesis course, the
    jittered starts and the random-course batch for the design, tuned and learned
    variants side by side, and the membership functions before and after learning."""
    import jax

    jax.config.update("jax_enable_x64", True)
    folder = pathlib.Path(outdir) / "fleet"
    folder.mkdir(parents=True, exist_ok=True)
    learned = learned_params()
    s = {"setup": _setup_dict(thesis_setup()), "version": 3, "tuned": TUNED}
    sl = dict(s, learned=settings_digest(learned))  # a new shipped variant: fly again
    spm = variant_sp_memory("learned")
    if spm:
        sl["sp_memory"] = spm
    runs = {}
    for variant in VARIANTS:
        if progress:
            print(f"  fleet: thesis course, MJX, {variant}", flush=True)
        runs[variant] = _cached(folder, f"thesis_{variant}", sl if variant == "learned" else s,
                                lambda v=variant: thesis_flight(folder, v),
                                artefacts=thesis_artefacts(variant))
    starts = {}
    for variant in ("tuned", "learned"):
        if progress:
            print(f"  fleet: thesis course, MJX, {variant}, 8 jittered starts", flush=True)
        starts[variant] = _cached(folder, f"thesis_starts_{variant}",
                                  sl if variant == "learned" else s,
                                  lambda v=variant: thesis_starts(variant=v))
    bts = {v: batch(folder, quick, v, progress) for v in VARIANTS}
    summs = {v: batch_summary(bt["records"]) for v, bt in bts.items()}
    plot_membership_change(flight_settings("tuned")[0], learned[0],
                           folder / "membership_tuned_learned.png")

    rows = []
    for variant, r in runs.items():
        m = r["metrics"]
        label = LABELS[variant]
        why = ("; as designed (the thesis's sets as printed) the workers top out at the "
               "leader's cruise speed, loop round their slots and the ±150° deviation FIS "
               "swings the formation: docs/fleet.md, 'Why the designed fleet misses'"
               if variant == "design" else "")
        excluded = m["excluded_time_s"] > 0
        rows += [
            (f"ch.4 §IV Fig.14 course ({label}, MJX): collisions", "0 (V-REP)",
             f"{m['collisions']}", f"drone–drone {m['collisions_drone']}, drone–obstacle "
             f"{m['collisions_obstacle']} contact events; reached goal: "
             f"{'yes' if m['reached_goal'] else 'no'}"
             + (f" in {m['time_to_goal_s']:.1f} s" if m['reached_goal'] else "")
             + (why if m["collisions"] else "")),
            (f"ch.4 §IV Fig.15 max worker–leader distance deviation ({label}) [m]", "≤ 0.20",
             f"{m['max_distance_deviation_m']:.3f}",
             ((f"outside {m['excluded_time_s']:.1f} s of cruiser↔line transitions"
               if excluded else "no transition to exclude: the whole flight")
              + f"; p50/p95 {m['deviation_p50_m']:.3f}/{m['deviation_p95_m']:.3f} m"
              + (why if m["max_distance_deviation_m"] > THESIS["max_deviation_m"] else ""))),
        ]
        if excluded:  # else the same number as the row above
            rows.append((f"ch.4 §IV Fig.15 max deviation, whole flight, no exclusion "
                         f"({label}) [m]", "≤ 0.20", f"{m['max_distance_deviation_all_m']:.3f}",
                         "every control period, transitions included"
                         + (why if m["max_distance_deviation_all_m"] > THESIS["max_deviation_m"]
                            else "")))
    sd, s_ok, s_col = {}, {}, {}
    for variant, st in starts.items():
        sd[variant] = np.array([r["max_distance_deviation_m"] for r in st["records"]])
        s_ok[variant] = int(np.sum(sd[variant] <= THESIS["max_deviation_m"]))
        s_col[variant] = sum(r["collisions"] > 0 for r in st["records"])
        rows.append(((f"ch.4 §IV Fig.15 max deviation over {st['n']} jittered starts "
                      f"({LABELS[variant]}) [m]"), "≤ 0.20 (one run)",
                     f"median {np.median(sd[variant]):.3f}, worst {sd[variant].max():.3f}",
                     (f"{s_ok[variant]} of {st['n']} flights ≤ 0.20 m; flights with a "
                      f"collision {s_col[variant]} of {st['n']}; starts jittered by "
                      f"{st['jitter_m']:g} m")))
    for v, summ in summs.items():
        bt, label = bts[v], LABELS[v]
        rows += [
            (f"ch.4 batch ({label}): success rate, {summ['n']} random courses",
             "— (one course)", _rate(summ["success"]),
             (f"reached goal, no collision, no divergence; {bt['physics']} physics on "
              f"{bt['device']}, horizon {bt['setup']['horizon_s']:.0f} s")),
            (f"ch.4 batch ({label}): flights with a collision, {summ['n']} random courses",
             "—", _rate(summ["any_collision"]),
             (f"drone–drone {_rate(summ['drone_collision'])}, drone–obstacle "
              f"{_rate(summ['obstacle_collision'])}")),
        ]

    lines = batch_table(summs)
    ms = {v: r["metrics"] for v, r in runs.items()}

    def each(fmt):
        return " | ".join(fmt(ms[v]) for v in VARIANTS)

    md = ["## Quadral-fuzzy fleet (ch.4)", "",
          ("The Fig.14-like course (`thesis_course`), MJX physics, the thesis's result "
           "against ours, for the three controller variants: as designed (the thesis's "
           "tables), tuned by hand (`study.TUNED`) and learned over random courses "
           "(`fleet.learned_params()`, docs/fleet.md):"), "",
          "| quantity | thesis (V-REP, §IV) | as designed | tuned | learned |",
          "|---|---|---|---|---|",
          "| collisions (drone–drone + drone–obstacle events) | 0 | "
          + each(lambda m: f"{m['collisions']} ({m['collisions_drone']} + "
                 f"{m['collisions_obstacle']})") + " |",
          "| max worker–leader distance deviation, outside cruiser↔line transitions [m] | "
          "≤ 0.20 | " + each(lambda m: f"{m['max_distance_deviation_m']:.3f} (excl. "
                             f"{m['excluded_time_s']:.0f} s)") + " |",
          "| the same over the whole flight, no exclusion [m] | ≤ 0.20 (\"a maximum of 20 "
          "centimeters\") | " + each(lambda m: f"{m['max_distance_deviation_all_m']:.3f}")
          + " |",
          "| deviation p50 / p95 [m] | — (Fig.15 boxplots) | "
          + each(lambda m: f"{m['deviation_p50_m']:.3f} / {m['deviation_p95_m']:.3f}") + " |",
          "| reached the goal | yes | " + each(
              lambda m: (f"yes, {m['time_to_goal_s']:.0f} s" if m["reached_goal"] else "no"))
          + " |", ""]
    for variant, r in runs.items():
        m = r["metrics"]
        st = r["setup"]
        label = {"design": "as designed",
                 "tuned": "tuned (`ds_jax.fleet.study.TUNED`: " + ", ".join(
                     f"`{k}` = {v:g}" for k, v in TUNED.items()) + ")",
                 "learned": "learned (`ds_jax.fleet.learned_params()`)"}[variant]
        md += [
            f"### The Fig.14-like course, {label}", "",
            (f"MJX physics ({st['substeps']} × {1e3 * st['dt']:.0f} ms per control period), "
             f"SR4000-like sensor {st['sensor']['n_h']} × {st['sensor']['n_v']} rays, "
             f"{st['n_points']} nearest cloud points, self-preservation field "
             f"{6 * st['n_face'] ** 2} vectors, safe-mode hold "
             f"{r['flight_config']['hold_s']:g} s, transitions "
             f"{r['flight_config']['transition_s']:g} s (first call "
             f"{r['first_call_s']:.0f} s incl. compilation)."), "",
            f"![paths](fleet/fig14_paths_{variant}.png)", "",
            f"![distances](fleet/fig15_distances_{variant}.png)", "",
            f"![deviation](fleet/deviation_{variant}.png)", "",
            f"Collisions {m['collisions']} (drone–drone {m['collisions_drone']}, "
            f"drone–obstacle {m['collisions_obstacle']}, floor {m['floor_contacts']}); "
            f"max distance deviation {m['max_distance_deviation_m']:.3f} m outside "
            f"transitions ({m['max_distance_deviation_all_m']:.3f} m including them; per "
            f"worker " + ", ".join(f"{x:.2f}" for x in m['max_deviation_per_worker_m'])
            + f" m); reached goal: {m['reached_goal']}"
            + (f" after {m['time_to_goal_s']:.1f} s" if m['reached_goal'] else "")
            + f"; safe mode {m['safe_time_s']:.1f} s, leader avoiding "
            f"{m['avoid_time_s']:.1f} s.", "",
        ]
    st0 = starts["tuned"]
    ss = st0["setup"]
    md += [
        f"### The Fig.14-like course from {st0['n']} jittered starts", "",
        (f"One flight's maximum is one sample: the same course and settings flown from "
         f"{st0['n']} starts, each drone's start coordinates moved by "
         f"{st0['jitter_m']:g} · U(-1, 1) m (keys `split(key({st0['seed']}), "
         f"{st0['n']})`), in one vmapped call per variant (sensor {ss['sensor']['n_h']} × "
         f"{ss['sensor']['n_v']} rays)."), "",
        ("| max deviation, outside transitions [m] | median | mean | worst | flights ≤ "
         "0.20 m | flights with a collision | p95 (mean) | call, incl. compilation |"),
        "|---|---|---|---|---|---|---|---|"]
    for variant, st in starts.items():
        d = sd[variant]
        md.append(
            f"| {LABELS[variant]} | {np.median(d):.3f} | {d.mean():.3f} | {d.max():.3f} | "
            f"{s_ok[variant]} / {st['n']} | {s_col[variant]} / {st['n']} | "
            f"{np.mean([r['deviation_p95_m'] for r in st['records']]):.3f} | "
            f"{st['wall_s']:.0f} s |")
    md += [""] + [f"Per start, {LABELS[v]} [m]: " + ", ".join(f"{x:.3f}" for x in sd[v]) + "."
                  for v in starts] + [""]
    bd = bts["design"]
    md += [
        f"### Batch: {summs['design']['n']} random courses × seeds", "",
        (f"{bd['physics']} physics on {bd['device']}, sensor "
         f"{bd['setup']['sensor']['n_h']} × {bd['setup']['sensor']['n_v']} rays, horizon "
         + ", ".join(f"{bts[v]['setup']['horizon_s']:.0f} s ({LABELS[v]})" for v in VARIANTS)
         + " (the tuned leader is 2.7× slower than the designed one), start jitter 0.1 m; "
         + ", ".join(f"{bts[v]['wall_s']:.0f} s" for v in VARIANTS)
         + f" of flying in chunks of {bd['chunk']} (first chunk incl. compilation "
         + ", ".join(f"{bts[v]['first_chunk_s']:.0f} s" for v in VARIANTS)
         + "). The same courses and seeds for all three. Rates with Wilson intervals, "
         "means with normal-approximation intervals."), "",
        *lines, "",
        ("Definitions (contact events, deviation, transitions, the safe-mode hold): "
         "`ds_jax/fleet/_sim.py`. Cached parts: `fleet/*.json`."), "",
        "### Membership functions before and after learning", "",
        ("Every fuzzy set of the eight engines, tuned (dashed, the learning's start) and "
         "learned (solid); the learning space and fitness are in docs/fleet.md."), "",
        "![membership functions, tuned and learned](fleet/membership_tuned_learned.png)", "",
    ]
    return "\n".join(md) + "\n", rows
