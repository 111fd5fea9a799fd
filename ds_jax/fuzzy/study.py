"""The ch.4 fuzzy-controller study for ``ds-jax reproduce``: every controller of
:mod:`ds_jax.fuzzy.thesis` drawn as the thesis draws it.

For each controller: its membership functions (ch.4 Tables 1-3) and its control surfaces
(Figs. 4, 5, 8, 13) under both inference variants the chapter describes (product +
centre average, §III; Mamdani min/max + centroid, §II), with their difference.
:func:`fuzzy_study` writes the PNGs under ``outdir/fuzzy_controllers/`` and returns the
report's Markdown section.
"""

from __future__ import annotations

import pathlib
import re
import traceback
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from .._util import atomic_savefig
from ..reproduce import StudyFailed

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
    from . import thesis
    from ._plot import curve, surface_grid, surface_plan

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
    from . import _plot as P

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
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_savefig(fig, path, format="png", dpi=100, bbox_inches="tight")  # no label clipped
    lo, hi = P._range(prod.params.outputs[prod.output_index(out)])
    maxd = float(np.nanmax(np.abs(D))) if np.isfinite(D).any() else float("nan")
    zp = grids["product", out, free][-1]
    zm = grids["mamdani", out, free][-1]
    n_nan = int(np.isnan(zp).sum() + np.isnan(zm).sum())
    if n_nan:
        at += f" ({n_nan} NaN grid values ignored)"
    return {"what": what, "fixed": fx, "max": maxd, "pct": 100.0 * maxd / (hi - lo),
            "at": at, "prod": _span(zp), "mam": _span(zm)}


def fuzzy_study(outdir, quick: bool = False, progress: bool = True) -> str:
    """Membership plots, control surfaces (both inference variants) and their
    difference for every controller of :mod:`ds_jax.fuzzy.thesis`.

    Args:
        outdir: the report's folder; the figures go to ``outdir/fuzzy_controllers/``.
        quick: 21x21 grids and 101-point curves (else 41x41 and 401).
        progress: show a progress bar over the controllers.

    Returns:
        The Markdown section (links relative to ``outdir``).

    Raises:
        ds_jax.reproduce.StudyFailed: a controller failed (the others are in the section).
    """
    from tqdm.auto import tqdm

    from . import _plot as P
    from . import thesis

    sub = pathlib.Path(outdir) / "fuzzy_controllers"
    sub.mkdir(parents=True, exist_ok=True)
    n, n_curve = (21, 101) if quick else (41, 401)
    names = thesis.names()
    rows, body, failed = [], [], []
    with ThreadPoolExecutor(max_workers=2, thread_name_prefix="ds-jax-fuzzy") as pool:
        futures = [pool.submit(_controller_data, nm, n, n_curve) for nm in names]
        for nm, fut in tqdm(list(zip(names, futures)), desc="fuzzy controllers",
                            unit="controller", leave=False,
                            disable=not progress):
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



# --------------------------------------------------------------------------- learning

#: Optimiser steps of the Mackey-Glass fit (Jang 1993 trains 500 epochs).
FIT_STEPS = {"quick": 150, "full": 500}
#: Jang (1993), Table II: NDEI on the test half (ANFIS), and a back-propagation network's.
JANG_NDEI = {"anfis": 0.007, "backprop": 0.02}
#: Version of the fuzzy_fit study's cache (``fuzzy_fit/study.json``); bump when it changes.
FIT_CACHE_VERSION = 1


def _mackey_glass_fit(steps: int, learning_rate: float) -> dict:
    """genfis (2 Bell terms per input, 16 rules) + hybrid fit on Jang's 500 training pairs;
    NDEI on both halves."""
    from . import evaluate, fit, genfis, mackey_glass_pairs

    X, y = mackey_glass_pairs()
    Xtr, ytr, Xte, yte = X[:500], y[:500], X[500:], y[500:]
    eng = genfis(Xtr, ytr, n_terms=2, kind="Bell")
    res = fit(eng, Xtr, ytr, steps=steps, validation=0, learning_rate=learning_rate)

    def ndei(e, Xs, ys):
        return float(np.sqrt(np.mean((evaluate(e, Xs)[:, 0] - ys) ** 2)) / np.std(ys))

    return {"train_ndei": ndei(res.engine, Xtr, ytr), "test_ndei": ndei(res.engine, Xte, yte),
            "params": int(res.space.size), "rules": eng.n_rules, "steps": res.steps,
            "seconds": res.seconds}


def fit_study(outdir, quick: bool = False, progress: bool = True):
    """Jang's (1993) ANFIS experiment on the Mackey-Glass series with ``fuzzy.fit``: the
    headline rows (NDEI on the test and training halves beside the paper's 0.007).

    The result is cached in ``outdir/fuzzy_fit/study.json`` (keyed by its settings).

    Returns:
        ``(markdown section, rows)``.
    """
    from .._util import cached_json

    folder = pathlib.Path(outdir) / "fuzzy_fit"
    steps = FIT_STEPS["quick" if quick else "full"]
    key = {"version": FIT_CACHE_VERSION, "steps": steps, "learning_rate": 0.01,
           "n_terms": 2, "kind": "Bell"}
    r = cached_json(folder, "study", key, lambda: _mackey_glass_fit(steps, 0.01))
    quick_note = " (--quick; Jang: 500 epochs)" if quick else ""
    setting = (f"{r['rules']} rules, {r['params']} parameters, {r['steps']} hybrid steps "
               f"(least-squares consequents, Adam premises){quick_note}")
    rows = [("Jang (1993) ANFIS, Mackey-Glass x(t+6): NDEI on the test half",
             f"{JANG_NDEI['anfis']} (Jang 1993, not the thesis)", f"{r['test_ndei']:.4f}",
             (f"fuzzy.fit on fuzzy.genfis's engine; {setting}; Jang's back-propagation "
             f"network: {JANG_NDEI['backprop']}")),
            ("Jang (1993) ANFIS, Mackey-Glass x(t+6): NDEI on the training half", "—",
             f"{r['train_ndei']:.4f}", (f"same fit; {r['seconds']:.1f} s on this machine, "
                                       "compile included"))]
    md = ["## Learning from data: ANFIS on Mackey-Glass (Jang 1993)", "",
          ("Inputs x(t−18), x(t−12), x(t−6), x(t) → x(t+6) for t = 118…1117 of the "
          "Mackey-Glass series (τ = 17, x(0) = 1.2, RK4, `fuzzy.mackey_glass_pairs`); the "
          "first 500 pairs train, the last 500 test; 2 generalised bells per input "
          "(`fuzzy.genfis`), hybrid learning (`fuzzy.fit`). NDEI = RMSE / standard "
          "deviation of the target."), "",
          "| quantity | Jang (1993) | ds_jax |", "|---|---|---|",
          f"| NDEI, test half | {JANG_NDEI['anfis']} | {r['test_ndei']:.4f} |",
          f"| NDEI, training half | — | {r['train_ndei']:.4f} |",
          f"| parameters | 104 | {r['params']} |",
          f"| steps | 500 epochs | {r['steps']} |", ""]
    return "\n".join(md), rows
