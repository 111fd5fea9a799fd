"""``ds-jax reproduce``: regenerates the thesis's results into a Markdown report
(``report.md``) and its self-contained HTML twin (``report.html``, figures embedded).

The report is a sequence of *studies*. A study is a function ``(outdir, quick) -> str``
(or ``-> (str, rows)``) that writes its files under ``outdir`` (normally in
``outdir/<study name>/``) and returns a Markdown section whose links are relative to
``outdir``; ``rows`` are ``(quantity, thesis, ds_jax, note)`` tuples collected into the
report's first table (``quantity | thesis | ds_jax | note``). Studies run in the order of
:data:`STUDIES`; one that raises is reported in the report (with its traceback) and the
others still run; :func:`run` then returns a non-zero status. A study that produced part
of its output before failing raises :class:`StudyFailed` carrying that partial section.

Every headline row must carry a value computed by the study (:func:`check_rows`: a row
with an empty ds_jax cell marks the study FAILED). The studies cache their finished parts
under ``outdir`` (JSON keyed by their settings), so rerunning ``run`` on the same folder
resumes an interrupted run and recomputes nothing that finished.

Add a study by writing the function and appending a :class:`Study` to :data:`STUDIES`.
"""

from __future__ import annotations

import dataclasses
import datetime
import pathlib
import platform
import time
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from ._util import atomic_text, cached_json, output_lock

REPORT = "report.md"

#: Whether the running studies show their own progress (set by :func:`run`).
_PROGRESS = [True]


class StudyFailed(Exception):
    """Raised by a study that wrote part of its section before something failed.

    Attributes:
        section: the Markdown written so far (failures described in it).
    """

    def __init__(self, message: str, section: str):
        super().__init__(message)
        self.section = section


@dataclasses.dataclass(frozen=True)
class Study:
    """A named step of the report: ``func(outdir, quick) -> markdown section``."""

    name: str
    title: str
    func: Callable[[pathlib.Path, bool], str]


# =========================================================================== fuzzy

#: Thesis figure of each (controller, output, x input, y input) surface.
FIGURES = {
    ("leader_position", "vx", "de", "da"): "Fig. 4A",
    ("leader_position", "wz", "de", "da"): "Fig. 4B",
    ("leader_position", "vz", "de", "dz"): "Fig. 4C",
    ("obstacle_avoidance", "vz", "de", "dz"): "Fig. 5B",
    ("obstacle_avoidance", "vy", "de", "dy"): "Fig. 5C",
    ("deviation", "dyaw", "de", "dy"): "Fig. 13A",
    ("deviation", "dpitch", "de", "dz"): "Fig. 13B",
    ("self_preservation_linear", "possibility", "de", "vx"): "Fig. 8A",
    ("self_preservation_linear", "possibility", "da", "vx"): "Fig. 8B",
    ("self_preservation_angular", "possibility", "de", "wz"): "Fig. 8C",
    ("self_preservation_angular", "possibility", "da", "wz"): "Fig. 8D",
}

#: Thesis source of each controller's membership functions.
TABLES = {
    "leader_position": "Table 1 (inputs) and Table 2 (outputs)",
    "obstacle_avoidance": "Table 3",
    "deviation": "Table 3 (inputs); outputs per §III-D.3 (five triangles on [-150°, 150°])",
    "self_preservation_linear": "Table 3 (de, vx) and Table 1 (da) sets, per §III-C",
    "self_preservation_angular": "Table 3 (de), Table 1 (da) and Table 2 (wz) sets, per §III-C",
    "worker_vx": "Tables 1-2 rescaled to the worker universes (§III-B)",
    "worker_vz": "Tables 1-2 rescaled to the worker universes (§III-B)",
    "worker_wz": "Tables 1-2 rescaled to the worker universes (§III-B)",
}

_FUZZY_INTRO = """\
The ch.4 controllers (`ds_jax.fuzzy.thesis`, one `.fll` file each) drawn as the thesis
draws them:

* **Membership functions** — the fuzzy sets of every input and output, i.e. ch.4
  Tables 1–3 drawn (leader position control: Tables 1–2; obstacle avoidance and formation
  deviation: Table 3; self-preservation and worker controllers reuse those sets).
* **Control surfaces** — each output over the input pair its rules read, like ch.4
  Fig. 4 (leader position control: vx, wz over (de, da), vz over (de, dz)), Fig. 5
  (obstacle avoidance: vz over (de, dz), vy over (de, dy)), Fig. 8 (self-preservation
  possibility maps) and Fig. 13 (formation deviation: dyaw over (de, dy), dpitch over
  (de, dz)). Inputs not on the axes are held at the middle of their range (stated in
  each caption). Single-input worker controllers are drawn as curves (the thesis only
  shows their block diagram, Fig. 6).

Each surface is computed with **both inference variants the chapter describes**:

* **product** — §III: "product inference engine with center average defuzzifier"
  (AlgebraicProduct conjunction and implication, CenterAverage defuzzifier);
* **mamdani** — §II: fuzzylite defaults per [32] (Minimum conjunction/implication,
  Maximum disjunction/aggregation, Centroid defuzzifier), exactly what the `.fll` files say.

The third panel of each figure is the difference product − mamdani; its largest absolute
value is listed in the table below (also as % of the output's range).
"""


def _fmt(v: float) -> str:
    return "nan" if not np.isfinite(v) else f"{v:.4g}"


def _span(a) -> str:
    return f"[{_fmt(np.nanmin(a))}, {_fmt(np.nanmax(a))}]"


def _figure_of(name, engine, out, free) -> str:
    import re

    fig = FIGURES.get((name, out) + tuple(free))
    if fig:
        return fig
    if len(free) == 1:
        return "— (Fig. 6: block diagram only)"
    desc = engine.structure.outputs[engine.output_index(out)].description
    m = re.search(r"Fig\.\s*(\d+[A-D]?)", desc)
    return f"cf. Fig. {m.group(1)} (these axes not published)" if m else "— (not published)"


def _controller_data(name: str, n: int, n_curve: int):
    """Loads both variants of controller ``name`` and computes all its grids (runs in a
    worker thread: the XLA compiles overlap with the plotting of other controllers)."""
    from .fuzzy import thesis
    from .fuzzy._plot import curve, surface_grid, surface_plan

    engines = {inf: thesis.load(name, inf) for inf in thesis.INFERENCES}
    plan = surface_plan(engines["product"])
    grids = {}
    for inf, eng in engines.items():
        for out, free in plan:
            if len(free) == 2:
                grids[inf, out, free] = surface_grid(eng, out, free[0], free[1], n=n)
            else:
                grids[inf, out, free] = curve(eng, out, free[0], n=n_curve)
    return engines, plan, grids


def _comparison_figure(name, engines, out, free, grids, path, thesis_fig=None):
    """One PNG: product surface | mamdani surface | difference (or two curve panels)."""
    from .fuzzy import _plot as P

    prod, mam = engines["product"], engines["mamdani"]
    fixed = P.fixed_values(prod, free)
    fx = ", ".join(f"{k} = {v:g}" for k, v in fixed.items())
    what = f"{out}({', '.join(free)})"
    zv = prod.structure.outputs[prod.output_index(out)]
    if len(free) == 2:
        X, Y, Zp = grids["product", out, free]
        _, _, Zm = grids["mamdani", out, free]
        D = Zp - Zm
        both = np.concatenate([Zp.ravel(), Zm.ravel()])
        both = both[np.isfinite(both)]
        zlim = (float(both.min()), float(both.max())) if both.size else None
        fig = P._figure(19.5, 6.0)
        P.draw_surface(fig, (1, 3, 1), prod, out, free[0], free[1], X, Y, Zp, zlim=zlim,
                       title="product inference + centre average (§III)", colorbar=False)
        P.draw_surface(fig, (1, 3, 2), mam, out, free[0], free[1], X, Y, Zm, zlim=zlim,
                       title="Mamdani min/max + centroid (§II)", colorbar=False)
        P.draw_difference(fig, (1, 3, 3), prod, free[0], free[1], X, Y, D,
                          title="difference product − mamdani",
                          label=f"Δ{P.axis_label(zv)}")
        sup = f"{name}: {what}" + (f"   (fixed: {fx})" if fx else "")
        fig.suptitle(sup + (f"   — cf. thesis {thesis_fig}" if thesis_fig else ""),
                     fontsize=14)
        fig.subplots_adjust(left=0.01, right=0.96, bottom=0.08, top=0.88, wspace=0.12)
        where = np.unravel_index(np.nanargmax(np.abs(D)), D.shape) if np.isfinite(D).any() \
            else None
        at = (f"{free[0]} = {X[where]:.3g}, {free[1]} = {Y[where]:.3g}"
              if where is not None else "—")
    else:
        x, yp = grids["product", out, free]
        _, ym = grids["mamdani", out, free]
        D = yp - ym
        xv = prod.structure.inputs[prod.input_index(free[0])]
        fig = P._figure(12.5, 4.6)
        ax = fig.add_subplot(1, 2, 1)
        ax.plot(x, yp, lw=2.0, label="product + centre average (§III)")
        ax.plot(x, ym, lw=2.0, ls="--", label="Mamdani min/max + centroid (§II)")
        ax.set_xlabel(P.axis_label(xv, short=False, width=60))
        ax.set_ylabel(P.axis_label(zv))
        ax.set_title("control curve", fontsize=11)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=9)
        ax2 = fig.add_subplot(1, 2, 2)
        ax2.plot(x, D, color="C3", lw=1.8)
        ax2.axhline(0.0, color="0.5", lw=0.8)
        ax2.set_xlabel(P.axis_label(xv, short=False, width=60))
        ax2.set_ylabel(f"Δ{P.axis_label(zv)}")
        ax2.set_title("difference product − mamdani", fontsize=11)
        ax2.grid(True, alpha=0.3)
        fig.suptitle(f"{name}: {what}", fontsize=13)
        fig.tight_layout()
        i = int(np.nanargmax(np.abs(D))) if np.isfinite(D).any() else None
        at = f"{free[0]} = {x[i]:.3g}" if i is not None else "—"
    P._save(fig, path)
    lo, hi = P._range(prod.params.outputs[prod.output_index(out)])
    maxd = float(np.nanmax(np.abs(D))) if np.isfinite(D).any() else float("nan")
    zp = grids["product", out, free][-1]
    zm = grids["mamdani", out, free][-1]
    n_nan = int(np.isnan(zp).sum() + np.isnan(zm).sum())
    if n_nan:
        at += f" ({n_nan} NaN grid values ignored)"
    return {"what": what, "fixed": fx, "max": maxd, "pct": 100.0 * maxd / (hi - lo),
            "at": at, "prod": _span(zp), "mam": _span(zm)}


def fuzzy_controllers(outdir: pathlib.Path, quick: bool) -> str:
    """Membership plots, control surfaces (both inference variants) and their
    difference for every controller of ``ds_jax.fuzzy.thesis``."""
    from tqdm.auto import tqdm

    from .fuzzy import _plot as P
    from .fuzzy import thesis

    sub = pathlib.Path(outdir) / "fuzzy_controllers"
    sub.mkdir(parents=True, exist_ok=True)
    n, n_curve = (21, 101) if quick else (41, 401)
    names = thesis.names()
    rows, body, failed = [], [], []
    with ThreadPoolExecutor(max_workers=2, thread_name_prefix="ds-jax-fuzzy") as pool:
        futures = [pool.submit(_controller_data, nm, n, n_curve) for nm in names]
        for nm, fut in tqdm(list(zip(names, futures)), desc="fuzzy controllers",
                            unit="controller", leave=False):
            try:
                engines, plan, grids = fut.result()
                prod = engines["product"]
                terms = P.plot_terms(prod, sub / f"{nm}_terms.png",
                                     title=f"{nm}: membership functions "
                                           f"({TABLES.get(nm, 'see the .fll file')})")
                part = [f"### `{nm}`\n", f"{prod.structure.description}\n",
                        f"Membership functions — {TABLES.get(nm, 'see the .fll file')}:\n",
                        (f"![{nm} membership functions]"
                         f"({terms.relative_to(outdir).as_posix()})\n")]
                for out, free in plan:
                    png = sub / ("_".join((nm, out) + free) + ".png")
                    fig = _figure_of(nm, prod, out, free)
                    r = _comparison_figure(nm, engines, out, free, grids, png,
                                           fig if fig.startswith("Fig.") else None)
                    rows.append((nm, r, fig))
                    cap = f"{r['what']} — thesis {fig}"
                    if r["fixed"]:
                        cap += f"; fixed {r['fixed']}"
                    part.append(f"{cap}:\n\n![{nm} {r['what']}]"
                                f"({png.relative_to(outdir).as_posix()})\n")
                body.append("\n".join(part))
            except Exception:  # noqa: BLE001 - one broken controller must not hide the others
                failed.append(nm)
                body.append(f"### `{nm}`\n\n**FAILED**:\n\n```\n"
                            f"{traceback.format_exc().rstrip()}\n```\n")
    table = [("| controller | surface | thesis | product range | mamdani range | "
              "max abs(product − mamdani) | % of output range | at |"),
             "|---|---|---|---|---|---|---|---|"]
    for nm, r, fig in rows:
        table.append(f"| `{nm}` | {r['what']} | {fig} | {r['prod']} | {r['mam']} | "
                     f"{_fmt(r['max'])} | {r['pct']:.1f} % | {r['at']} |")
    grid = f"{n}×{n} grids, {n_curve}-point curves"
    section = "\n".join([
        "## Fuzzy controllers of ch.4\n", _FUZZY_INTRO,
        (f"Grid: {grid}{' (--quick)' if quick else ''}; Mamdani centroid resolution as in "
         "the files.\n"),
        "\n".join(table) + "\n",
        *body,
    ])
    if failed:
        raise StudyFailed(f"controllers failed: {failed}", section)
    return section


# =========================================================================== tank


def tank(outdir: pathlib.Path, quick: bool):
    """ch.3: the virtual tank, the real room, Table 3, timing and a batch of tanks."""
    from .tank.study import tank_study

    return tank_study(outdir, quick=quick, progress=_PROGRESS[0])


# =========================================================================== distil

#: Version of the distil study's cache (``distil/study.json``); bump when its rows change.
DISTIL_VERSION = 1


def _net_seconds_per_voxel(params, x, repeats: int = 5) -> float:
    """Best-of-``repeats`` wall time of the jitted net on every row of ``x``, per row."""
    import jax

    from .nets import mlp_apply

    f = jax.jit(mlp_apply)
    jax.block_until_ready(f(params, x))  # compile
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(f(params, x))
        best = min(best, time.perf_counter() - t0)
    return best / x.shape[0]


def distil(outdir: pathlib.Path, quick: bool):
    """ch.3 §4.6: the confidence FIS distilled into the thesis's 4-6-1 net on the
    40-experiment data set (quick: 2 tanks at 0.4 m voxels, 8 epochs); MSE per split and
    the net's time per voxel. Cached in ``distil/study.json`` (a rerun trains nothing)."""
    from . import _cli_distil as D
    from .nets import load_params

    folder = pathlib.Path(outdir) / "distil"
    folder.mkdir(parents=True, exist_ok=True)
    seeds = 2 if quick else 4
    key = {"quick": bool(quick), "seeds": seeds, "version": DISTIL_VERSION,
           "dataset": dict(D.QUICK_DATASET) if quick else {},
           "train": dict(D.QUICK_TRAIN) if quick else {}}

    def compute():
        from tqdm.auto import tqdm

        from .nets import TrainConfig

        epochs = (TrainConfig(**D.QUICK_TRAIN) if quick else TrainConfig()).epochs
        with tqdm(total=epochs, desc="distil", unit="epoch", leave=False,
                  disable=not _PROGRESS[0]) as bar:
            m = D.distil(folder, seed=0, quick=quick, seeds=seeds, figures=True, onnx=False,
                         on_checkpoint=lambda n, _st: bar.update(n - bar.n))
        params, _ = load_params(folder / "confidence_mlp.npz")
        ds, _ = D.load_or_build_dataset(folder / "dataset.npz",
                                        D.DatasetConfig(**(D.QUICK_DATASET if quick else {})))
        res = {k: m[k] for k in ("train_mse", "val_mse", "test_mse", "architecture",
                                 "counts", "best_seed", "epochs_trained", "timing")}
        res["net_s_per_voxel"] = _net_seconds_per_voxel(params, np.asarray(ds.x))
        res["figures"] = sorted(p.name for p in folder.glob("fig1*.png"))
        return res

    # the figures are hashed with the result: a missing, empty or edited one (or an edited
    # study.json) trains again
    res = cached_json(folder, "study", key, compute, artefacts=lambda r: r["figures"])
    ours = res["counts"]["ours"]
    arch = res["architecture"]
    net = "-".join(str(n) for n in arch["sizes"])
    dcfg = D.DatasetConfig(**key["dataset"])
    tanks = " and ".join(f"{d:g}" for d in dcfg.diameters)
    setting = (f"quick: {tanks} m tanks at {dcfg.voxel_size:g} m voxels, "
               f"{res['epochs_trained']} epochs" if quick else
               f"the thesis's {len(dcfg.experiments)} experiments at {dcfg.voxel_size:g} m "
               f"voxels, {res['epochs_trained']} epochs")
    split_note = (f"{ours['rows']} rows of unobserved voxels ({setting}); 70/15/15 split; "
                  f"Adam, best of {seeds} vmapped seeds")
    rows = [(f"ch.3 §4.6 ANN ({net}, {arch['activation']}) MSE, {label}",
             f"{D.THESIS_MSE[k]:.2e}", f"{res[k]:.2e}", split_note)
            for k, label in (("train_mse", "train"), ("val_mse", "validation"),
                             ("test_mse", "test"))]
    th = D.THESIS_COUNTS
    count_note = (f"{ours['experiments']} experiments ({setting}); train/val/test "
                  f"{ours['train']:,}/{ours['val']:,}/{ours['test']:,} (thesis "
                  f"{th['train']:,}/{th['val']:,}/{th['test']:,}: its counts are "
                  "inconsistent, see `ds_jax._cli_distil`)")
    rows.append(("ch.3 §4.6 distillation data set: rows (unobserved voxels)",
                 f"{th['rows']:,}", f"{ours['rows']:,}", count_note))
    time_note = (f"jitted net on all {ours['rows']} rows in one call, best of 5, this "
                 "machine (fuzzy: see the tank rows)")
    rows.append(("ch.3 §4.6 ANN time per voxel [s]", f"{D.THESIS_SECONDS_PER_VOXEL['net']}",
                 f"{res['net_s_per_voxel']:.2e}", time_note))
    md = ["## Distillation of the confidence FIS (ch.3 §4.6)", "",
          (f"The per-voxel fuzzy confidence (`ds_jax/tank/confidence.fll`) distilled into the "
           f"thesis's {net} {arch['activation']} net ({arch['n_params']} parameters) with "
           f"`ds_jax.nets.fit_mlp` ({setting}; training "
           f"{res['timing']['train_seconds']:.0f} s incl. compilation). Same as `ds-jax "
           f"distil{' --quick' if quick else ''} --seeds {seeds}`."), "",
          "| split | thesis MSE | ds_jax MSE |", "|---|---|---|"]
    for k, label in (("train_mse", "train"), ("val_mse", "validation"), ("test_mse", "test")):
        md.append(f"| {label} | {D.THESIS_MSE[k]:.2e} | {res[k]:.2e} |")
    md.append("")
    for f in res["figures"]:
        md += [f"![{f}](distil/{f})", ""]
    return "\n".join(md), rows


# =========================================================================== fleet


def fleet(outdir: pathlib.Path, quick: bool):
    """ch.4: the fleet on the Fig.14-like course (as designed and tuned), then a batch of
    random courses; thesis: no collision, worker-leader distance deviation <= 20 cm."""
    from .fleet.study import fleet_study

    return fleet_study(outdir, quick=quick, progress=_PROGRESS[0])


# =========================================================================== spatial


def spatial(outdir: pathlib.Path, quick: bool):
    """ch.5-6: synthetic scenes, thesis matcher vs our tracker, Table II, egomotion."""
    from .spatial.study import spatial_study

    return spatial_study(outdir, quick=quick, progress=_PROGRESS[0])


#: The studies of the report, in order.
STUDIES: list[Study] = [
    Study("fuzzy_controllers", "Fuzzy controllers of ch.4 (Tables 1-3, Figs. 4, 5, 8, 13)",
          fuzzy_controllers),
    Study("tank", "Tank inspection of ch.3 (sphere fit, layout, grid, confidence, Table 3)",
          tank),
    Study("distil", "Distillation of the confidence FIS into the 4-6-1 net (ch.3 §4.6)",
          distil),
    Study("fleet", "Quadral-fuzzy fleet of ch.4 (Fig. 14-15 course, collisions, distance "
          "deviation, random-course batch)", fleet),
    Study("spatial", "DeepSpatial of ch.5-6 (tokens, tracking, prediction, Table II)", spatial),
]


# =========================================================================== runner

#: Cells of the ds_jax column that mean "no value" (a study must never leave one).
EMPTY_CELLS = ("", "-", "–", "—", "nan", "none", "n/a")


def check_rows(name: str, rows) -> list[tuple[str, str, str, str]]:
    """The headline rows of study ``name`` as 4-tuples of strings.

    Raises:
        TypeError: ``rows`` is not a sequence of ``(quantity, thesis, ds_jax, note)``.
        ValueError: a row's quantity or ds_jax cell is empty (``EMPTY_CELLS``), naming it.
    """
    if isinstance(rows, (str, bytes)) or not hasattr(rows, "__iter__"):
        raise TypeError(f"rows of study {name!r}: expected a sequence of (quantity, thesis, "
                        f"ds_jax, note) tuples, got {type(rows).__name__}")
    out, empty = [], []
    for i, r in enumerate(rows):
        if isinstance(r, (str, bytes)) or not hasattr(r, "__len__") or len(r) != 4:
            raise TypeError(f"rows of study {name!r}: row {i} is {r!r}; expected a "
                            "(quantity, thesis, ds_jax, note) tuple")
        q, th, ours, note = ("" if c is None else str(c) for c in r)
        if q.strip() == "" or ours.strip().lower() in EMPTY_CELLS:
            empty.append(q or f"row {i}")
        out.append((q, th, ours, note))
    if empty:
        raise ValueError(f"rows of study {name!r}: empty ds_jax cell in {empty}")
    return out


def _cell(c) -> str:
    return str(c).replace("|", "\\|").replace("\n", " ")


def _headline(rows) -> str:
    """The report's first table: every thesis number beside ds_jax's."""
    lines = ["## Thesis numbers and ds_jax\n", "| quantity | thesis | ds_jax | note |",
             "|---|---|---|---|"]
    for q, th, ours, note in rows:
        lines.append("| " + " | ".join(_cell(c) for c in (q, th, ours, note)) + " |")
    if not rows:
        lines.append("| (no study has produced numbers yet) | | | |")
    return "\n".join(lines) + "\n"


def _header(quick: bool, results) -> str:
    import jax

    from . import __version__

    lines = [
        "# ds_jax reproduction report\n",
        "Teixeira (UTFPR 2021), reproduced with ds_jax.\n",
        f"- generated: {datetime.datetime.now().isoformat(timespec='seconds')}",
        f"- mode: {'quick (--quick)' if quick else 'full'}",
        (f"- ds_jax {__version__}, jax {jax.__version__} ({jax.default_backend()}, "
         f"x64 {'on' if jax.config.jax_enable_x64 else 'off'}), numpy {np.__version__}, "
         f"Python {platform.python_version()}\n"),
        "| study | status | time |",
        "|---|---|---|",
    ]
    for st, status, secs in results:
        lines.append(f"| [{st.title}](#{st.name}) | {status} | "
                     f"{'' if secs is None else f'{secs:.1f} s'} |")
    return "\n".join(lines) + "\n"


def names() -> list[str]:
    """The names of :data:`STUDIES`, in report order."""
    return [st.name for st in STUDIES]


def select(only: str | Sequence[str] | None) -> list[Study]:
    """The studies named in ``only`` (comma-separated or a list; None = all), in report
    order, each once.

    Raises:
        ValueError: an unknown or empty name, listing the known ones.
    """
    if only is None:
        return list(STUDIES)
    if not isinstance(only, str) and not (isinstance(only, Sequence)
                                          and all(isinstance(n, str) for n in only)):
        raise TypeError(f"only: expected a comma-separated string or a list of study "
                        f"names, got {type(only).__name__}")
    parts = only.split(",") if isinstance(only, str) else list(only)
    wanted = [n.strip() for n in parts]
    known = names()
    bad = [n for n in wanted if n not in known]
    if bad or not wanted:
        what = ", ".join(repr(n) for n in bad) if bad else "(nothing)"
        raise ValueError(f"only: unknown study {what}; expected comma-separated names from: "
                         f"{', '.join(known)}")
    return [st for st in STUDIES if st.name in wanted]


def run(outdir="reproduce-out", quick: bool = False,
        studies: Sequence[Study] | None = None, progress: bool = True) -> int:
    """Runs the studies and writes ``outdir/report.md`` and its self-contained HTML twin
    ``outdir/report.html`` (both rewritten after every study, so a crash keeps what was
    done). The studies cache their parts under ``outdir``: a rerun reuses them.

    The folder holds ``.ds_jax.lock`` while the studies run (:func:`ds_jax._util.output_lock`):
    a second run on it is refused. Both reports are written atomically.

    Returns:
        0 when every study succeeded, 1 otherwise.

    Raises:
        ds_jax._util.OutputLockedError: another live run holds ``outdir``.
    """
    from tqdm.auto import tqdm

    outdir = pathlib.Path(outdir)
    with output_lock(outdir):  # one run per folder: two would mix their parts
        studies = list(STUDIES if studies is None else studies)
        results = [(st, "pending", None) for st in studies]
        sections: list[str] = []
        headline: list[tuple] = []

        def write():
            text = (_header(quick, results) + "\n" + _headline(headline) + "\n"
                    + "\n".join(sections))
            atomic_text(outdir / REPORT, text)
            atomic_text(outdir / HTML_REPORT, markdown_to_html(text, outdir))

        write()
        ok = True
        _PROGRESS[0] = bool(progress)
        bar = tqdm(studies, desc="reproduce", unit="study", disable=not progress)
        for k, st in enumerate(bar):
            bar.set_postfix_str(st.name)
            t0 = time.perf_counter()
            anchor = f'<a id="{st.name}"></a>\n\n'
            try:
                md = st.func(outdir, quick)
                status = "ok"
                if isinstance(md, tuple):
                    md, rows = md
                    try:
                        headline.extend(check_rows(st.name, rows))
                    except (TypeError, ValueError) as e:
                        headline.extend(tuple(r) for r in rows if len(r) == 4)
                        md = f"{md}\n\n**Study `{st.name}` FAILED**: {e}\n"
                        status = "**FAILED**"
            except StudyFailed as e:
                md = (f"{e.section}\n\n**Study `{st.name}` FAILED**: {e}\n")
                status = "**FAILED**"
            except Exception:  # noqa: BLE001 - reported in the report, the others still run
                md = (f"## {st.title}\n\n**Study `{st.name}` FAILED**:\n\n```\n"
                      f"{traceback.format_exc().rstrip()}\n```\n")
                status = "**FAILED**"
            ok &= status == "ok"
            results[k] = (st, status, time.perf_counter() - t0)
            sections.append(anchor + md)
            write()
        bar.close()
        return 0 if ok else 1


# =========================================================================== HTML

HTML_REPORT = "report.html"

_MIME = {".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg",
         ".gif": "image/gif", ".svg": "image/svg+xml"}

_CSS = """\
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;max-width:1200px;
margin:2em auto;padding:0 1em;line-height:1.45;color:#222}
table{border-collapse:collapse;margin:1em 0;font-size:.92em}
th,td{border:1px solid #bbb;padding:.25em .5em;vertical-align:top}
th{background:#eee}tr:nth-child(even) td{background:#f8f8f8}
code{background:#f2f2f2;padding:0 .2em;border-radius:3px}
pre{background:#f2f2f2;padding:.6em;overflow-x:auto}pre code{background:none;padding:0}
img{max-width:100%;height:auto}"""

#: One inline token: a code span, an image, or a link (in that order of precedence).
_INLINE = None
_ANCHOR = None


def _inline_re():
    import re

    global _INLINE, _ANCHOR
    if _INLINE is None:
        _INLINE = re.compile(r"(?P<code>`+)(?P<ctext>.+?)(?P=code)"
                             r"|!\[(?P<alt>[^\]]*)\]\((?P<src>[^)\s]+)\)"
                             r"|\[(?P<text>[^\]]+)\]\((?P<href>[^)\s]+)\)")
        _ANCHOR = re.compile(r'^<a id="[A-Za-z0-9_\-]+"></a>$')
    return _INLINE


def _emphasis(escaped: str) -> str:
    import re

    escaped = re.sub(r"\*\*(?=\S)(.+?)(?<=\S)\*\*", r"<strong>\1</strong>", escaped)
    escaped = re.sub(r"(?<![\w*])\*(?=[^\s*])(.+?)(?<=[^\s*])\*(?![\w*])", r"<em>\1</em>",
                     escaped)
    return re.sub(r"(?<![\w])_(?=\S)([^_]+?)(?<=\S)_(?![\w])", r"<em>\1</em>", escaped)


def _data_uri(src: str, base: pathlib.Path | None) -> str:
    """``src`` as a ``data:`` URI when it names an image file under ``base``, else itself."""
    import base64
    import urllib.parse

    if base is None or "://" in src or src.startswith(("data:", "#", "/")):
        return src
    path = base / urllib.parse.unquote(src)
    mime = _MIME.get(path.suffix.lower())
    if mime is None or not path.is_file():
        return src
    return f"data:{mime};base64,{base64.b64encode(path.read_bytes()).decode('ascii')}"


def _inline(text: str, base: pathlib.Path | None) -> str:
    """Markdown inline markup (code spans, images, links, ``**bold**``, ``*em*``/``_em_``,
    ``\\|``) to HTML, everything else escaped."""
    import html

    out, pos = [], 0
    for m in _inline_re().finditer(text):
        out.append(_emphasis(html.escape(text[pos:m.start()].replace("\\|", "|"),
                                         quote=False)))
        if m.group("code"):
            code = m.group("ctext").strip().replace("\\|", "|")
            out.append(f"<code>{html.escape(code, quote=False)}</code>")
        elif m.group("src") is not None:
            src = _data_uri(m.group("src"), base)
            out.append(f'<img src="{html.escape(src)}" alt="{html.escape(m.group("alt"))}">')
        else:
            out.append(f'<a href="{html.escape(m.group("href"))}">'
                       f'{_inline(m.group("text"), base)}</a>')
        pos = m.end()
    out.append(_emphasis(html.escape(text[pos:].replace("\\|", "|"), quote=False)))
    return "".join(out)


def table_cells(line: str) -> list[str]:
    """The cells of one Markdown table row (``\\|`` is a literal bar inside a cell)."""
    import re

    s = line.strip().removeprefix("|")
    if s.endswith("|") and not s.endswith("\\|"):
        s = s[:-1]
    return [c.strip() for c in re.split(r"(?<!\\)\|", s)]


def _is_table_rule(line: str) -> bool:
    import re

    return bool(re.fullmatch(r"\s*\|?\s*:?-{3,}:?\s*(\|\s*:?-{3,}:?\s*)*\|?\s*", line))


def markdown_to_html(text: str, base=None, title: str = "ds_jax reproduction report") -> str:
    """A self-contained HTML page of the Markdown subset the report uses: ATX headings,
    pipe tables, paragraphs, flat ``*``/``-``/``1.`` lists, fenced code, inline code,
    images, links, bold/italic and ``<a id="..."></a>`` anchors.

    Images whose path (relative to the folder ``base``) names a PNG/JPEG/GIF/SVG file
    are embedded as base64 ``data:`` URIs, so the page needs no other file; with
    ``base=None`` image paths are kept as they are.
    """
    import html
    import re

    if not isinstance(text, str):
        raise TypeError(f"text: expected the Markdown as str, got {type(text).__name__}")
    base = None if base is None else pathlib.Path(base)
    _inline_re()
    lines = text.splitlines()
    body: list[str] = []
    para: list[str] = []
    used_ids: set[str] = set()

    def flush():
        if para:
            body.append(f"<p>{_inline(' '.join(s.strip() for s in para), base)}</p>")
            para.clear()

    item = re.compile(r"^\s*([*+-]|\d+[.)])\s+(.*)$")
    i = 0
    while i < len(lines):
        line = lines[i]
        s = line.strip()
        if s.startswith("```"):
            flush()
            j = i + 1
            while j < len(lines) and not lines[j].strip().startswith("```"):
                j += 1
            code = "\n".join(lines[i + 1:j])
            body.append(f"<pre><code>{html.escape(code, quote=False)}</code></pre>")
            i = j + 1
            continue
        if not s:
            flush()
            i += 1
            continue
        if _ANCHOR.match(s):
            flush()
            body.append(s)
            i += 1
            continue
        h = re.match(r"^(#{1,6})\s+(.*?)\s*#*\s*$", s)
        if h:
            flush()
            n = len(h.group(1))
            slug = re.sub(r"[^a-z0-9]+", "-", h.group(2).lower()).strip("-") or "section"
            k, sid = 1, slug
            while sid in used_ids:
                k += 1
                sid = f"{slug}-{k}"
            used_ids.add(sid)
            body.append(f'<h{n} id="{sid}">{_inline(h.group(2), base)}</h{n}>')
            i += 1
            continue
        if s.startswith("|") and i + 1 < len(lines) and _is_table_rule(lines[i + 1]):
            flush()
            rows = ["<table>", "<thead><tr>" + "".join(
                f"<th>{_inline(c, base)}</th>" for c in table_cells(s)) + "</tr></thead>",
                "<tbody>"]
            j = i + 2
            while j < len(lines) and lines[j].strip().startswith("|"):
                rows.append("<tr>" + "".join(f"<td>{_inline(c, base)}</td>"
                                             for c in table_cells(lines[j])) + "</tr>")
                j += 1
            body.append("\n".join(rows + ["</tbody></table>"]))
            i = j
            continue
        m = item.match(line)
        if m and not para:
            ordered = m.group(1)[0].isdigit()
            items: list[list[str]] = []
            j = i
            while j < len(lines):
                mj = item.match(lines[j])
                if mj and (mj.group(1)[0].isdigit()) == ordered:
                    items.append([mj.group(2)])
                elif lines[j].strip() and lines[j][:1].isspace() and items:
                    items[-1].append(lines[j].strip())  # continuation line
                else:
                    break
                j += 1
            tag = "ol" if ordered else "ul"
            body.append(f"<{tag}>" + "".join(f"<li>{_inline(' '.join(it), base)}</li>"
                                             for it in items) + f"</{tag}>")
            i = j
            continue
        para.append(line)
        i += 1
    flush()
    return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            f"<title>{html.escape(title)}</title>\n<style>\n{_CSS}\n</style>\n</head>\n"
            "<body>\n" + "\n".join(body) + "\n</body>\n</html>\n")
