"""Plots of fuzzy engines: membership functions, control surfaces and curves.

matplotlib is imported lazily (only when a plot is drawn) and used through its
object-oriented API with the Agg canvas, so no pyplot state or GUI backend is involved
and ``import ds_jax.fuzzy`` stays free of matplotlib.

Example:
    >>> from ds_jax.fuzzy import thesis
    >>> from ds_jax.fuzzy._plot import plot_engine
    >>> eng = thesis.load("leader_position")
    >>> paths = plot_engine(eng, "out", "leader_position")      # doctest: +SKIP
"""

from __future__ import annotations

import functools
import itertools
import math
import os
import pathlib
import re
import textwrap
from collections.abc import Mapping

import numpy as np

from ._api import Engine, evaluate
from ._structure import EngineParams, Operator, Proposition
from ._terms import membership

NOT_DRAWN = ("Linear", "Function")  # need the engine's inputs: no curve over the variable
TERM_POINTS = 801

_UNITS = [  # (regex on the description, short unit for axis labels)
    (r"\bm/s\b", "m/s"),
    (r"\brad/s\b", "rad/s"),
    (r"\bdeg(?:rees?)?\b", "°"),
    (r"\brad(?:ians?)?\b", "rad"),
    (r"\b(?:metres?|meters?)\b", "m"),
    (r"\bseconds?\b", "s"),
]


# --------------------------------------------------------------------------- helpers

@functools.cache
def _membership_fn(kind: str):
    """``membership(kind, p, x)`` jitted per kind: one small compile per kind, then fast
    (eager dispatch of its dozen jnp ops per term is ~100x slower)."""
    import jax

    return jax.jit(functools.partial(membership, kind))


def _figure(width, height):
    """A matplotlib Figure on an Agg canvas (no pyplot, thread-safe)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path) -> pathlib.Path:
    """Renders ``fig`` as PNG to a temporary file beside ``path`` and renames it over
    ``path`` (``ds_jax._util.atomic_savefig``: a kill leaves no 0-byte figure)."""
    from .._util import atomic_savefig

    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return atomic_savefig(fig, path, format="png", dpi=100)


def _params(engine: Engine, params: EngineParams | None) -> EngineParams:
    return engine.params if params is None else params


def _variable(engine: Engine, name: str):
    """(is_output, index, static variable) of the input or output called ``name``."""
    if name in engine.input_names:
        i = engine.input_names.index(name)
        return False, i, engine.structure.inputs[i]
    if name in engine.output_names:
        i = engine.output_names.index(name)
        return True, i, engine.structure.outputs[i]
    raise ValueError(f"unknown variable {name!r}; inputs are {list(engine.input_names)}, "
                     f"outputs are {list(engine.output_names)}")


def _range(vp, name: str | None = None) -> tuple[float, float]:
    """(minimum, maximum) of a variable; with ``name``, ValueError unless both finite."""
    r = np.asarray(vp.range, dtype=np.float64)
    lo, hi = float(r[0]), float(r[1])
    if name is not None and not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
        raise ValueError(f"variable {name!r} needs a finite range to be drawn, got "
                         f"[{lo}, {hi}]")
    return lo, hi


def unit(description: str) -> str:
    """The unit named in a variable's description (``"m/s"``, ``"°"``, ...), or ``""``."""
    text = re.sub(r"\([^)]*\)", "", description or "")
    for pat, short in _UNITS:
        if re.search(pat, text):
            return short
    return ""


def axis_label(var, short: bool = True, width: int = 48) -> str:
    """Axis label of a variable: ``name [unit]`` (short) or ``name: description`` (long,
    the description's parenthetical references dropped, wrapped to ``width``)."""
    u = unit(var.description)
    if short:
        return f"{var.name} [{u}]" if u else var.name
    desc = re.sub(r"\s*\([^)]*\)", "", var.description or "").strip(" ,;")
    text = f"{var.name}: {desc}" if desc else var.name
    if u and not desc:
        text += f" [{u}]"
    return "\n".join(textwrap.wrap(text, width)) or var.name


def _check_input(engine: Engine, name: str) -> int:
    return engine.input_index(name)


def _base_row(engine: Engine, params: EngineParams, fixed: Mapping | None) -> np.ndarray:
    """Input vector with ``fixed[name]`` or the middle of each input's range."""
    fixed = dict(fixed or {})
    unknown = [k for k in fixed if k not in engine.input_names]
    if unknown:
        raise ValueError(f"fixed names unknown input(s) {unknown}; inputs are "
                         f"{list(engine.input_names)}")
    row = []
    for name, vp in zip(engine.input_names, params.inputs):
        lo, hi = _range(vp)
        row.append(float(fixed[name]) if name in fixed else 0.5 * (lo + hi))
    return np.asarray(row, dtype=np.float64)


def fixed_values(engine: Engine, free, fixed: Mapping | None = None,
                 params: EngineParams | None = None) -> dict[str, float]:
    """The values at which the inputs not in ``free`` are held by the surface plots."""
    p = _params(engine, params)
    row = _base_row(engine, p, fixed)
    return {n: float(v) for n, v in zip(engine.input_names, row) if n not in free}


def _fixed_text(engine: Engine, free, fixed, params) -> str:
    vals = fixed_values(engine, free, fixed, params)
    return ", ".join(f"{k} = {v:g}" for k, v in vals.items())


# --------------------------------------------------------------------------- terms

def _draw_terms(ax, var, vp, is_output: bool):
    lo, hi = _range(vp, var.name)
    xs = np.linspace(lo, hi, TERM_POINTS)
    skipped = []
    drawn = 0
    for term, p in zip(var.terms, vp.terms):
        if term.kind in NOT_DRAWN:
            skipped.append(f"{term.name} ({term.kind})")
            continue
        p = np.asarray(p, dtype=np.float64)
        if term.kind == "Constant":
            v = float(p[0])
            ax.vlines(v, 0.0, 1.0, colors=f"C{drawn % 10}", lw=2.0)
            ax.plot([v], [1.0], "o", color=f"C{drawn % 10}", label=f"{term.name} = {v:g}")
        else:
            mu = np.asarray(_membership_fn(term.kind)(p, xs), dtype=np.float64)
            ax.plot(xs, mu, color=f"C{drawn % 10}", lw=1.8, label=term.name)
        drawn += 1
    consts = [float(np.asarray(p)[0]) for term, p in zip(var.terms, vp.terms)
              if term.kind == "Constant"]
    ax.set_xlim(min([lo] + consts), max([hi] + consts))
    ax.set_ylim(-0.03, 1.08)
    ax.set_ylabel("membership μ")
    ax.set_xlabel(axis_label(var, short=False))
    ax.grid(True, alpha=0.3)
    role = "output" if is_output else "input"
    ax.set_title(f"{role} {var.name}  ∈ [{lo:g}, {hi:g}]", fontsize=11)
    if skipped:
        note = "not drawn (depend on the inputs):\n" + "\n".join(
            textwrap.wrap(", ".join(skipped), 40))
        ax.text(0.5, 0.5, note, transform=ax.transAxes, ha="center", va="center",
                fontsize=9, color="0.3",
                bbox={"boxstyle": "round", "fc": "0.95", "ec": "0.7"})
    if drawn:
        ax.legend(fontsize=8, loc="best", framealpha=0.85,
                  ncol=2 if drawn > 5 else 1)


def plot_terms(engine: Engine, path, params: EngineParams | None = None,
               title: str | None = None) -> pathlib.Path:
    """Draws every term of every variable (inputs, then outputs), one panel per variable.

    Ordinary terms are evaluated with :func:`ds_jax.fuzzy.membership` over the
    variable's range; Constant output terms are drawn as stems at their value;
    Linear and Function terms (which depend on the inputs) are listed in a note.

    Args:
        engine: the engine.
        path: PNG file to write.
        params: parameters to draw instead of ``engine.params``.
        title: figure title (default: the engine's name).

    Returns:
        The path written.
    """
    p = _params(engine, params)
    S = engine.structure
    panels = ([(v, vp, False) for v, vp in zip(S.inputs, p.inputs)]
              + [(v, vp, True) for v, vp in zip(S.outputs, p.outputs)])
    if not panels:
        raise ValueError(f"engine {engine.name!r} has no variables to draw")
    ncols = min(3, len(panels))
    nrows = math.ceil(len(panels) / ncols)
    fig = _figure(5.2 * ncols, 3.9 * nrows + 0.6)
    for k, (var, vp, is_out) in enumerate(panels):
        ax = fig.add_subplot(nrows, ncols, k + 1)
        _draw_terms(ax, var, vp, is_out)
    fig.suptitle(title or f"{engine.name}: membership functions", fontsize=13)
    fig.tight_layout()
    return _save(fig, path)


# --------------------------------------------------------------------------- surfaces

def surface_grid(engine: Engine, output: str, x_input: str, y_input: str,
                 fixed: Mapping | None = None, n: int = 41,
                 params: EngineParams | None = None):
    """One output over an n×n grid of two inputs, in ONE batched ``evaluate`` call.

    Returns:
        ``(X, Y, Z)``, each (n, n): ``X[i, j]`` the j-th value of ``x_input``,
        ``Y[i, j]`` the i-th value of ``y_input``, ``Z`` the output there.
    """
    if x_input == y_input:
        raise ValueError(f"x_input and y_input must differ, got {x_input!r} twice")
    if not isinstance(n, int) or n < 2:
        raise ValueError(f"n must be an int >= 2, got {n!r}")
    p = _params(engine, params)
    io = engine.output_index(output)
    ix, iy = _check_input(engine, x_input), _check_input(engine, y_input)
    (xlo, xhi), (ylo, yhi) = _range(p.inputs[ix], x_input), _range(p.inputs[iy], y_input)
    X, Y = np.meshgrid(np.linspace(xlo, xhi, n), np.linspace(ylo, yhi, n))
    rows = np.tile(_base_row(engine, p, fixed), (n * n, 1))
    rows[:, ix] = X.ravel()
    rows[:, iy] = Y.ravel()
    Z = evaluate(engine, rows, params)[:, io].reshape(n, n)
    return X, Y, np.asarray(Z, dtype=np.float64)


def curve(engine: Engine, output: str, x_input: str, fixed: Mapping | None = None,
          n: int = 201, params: EngineParams | None = None):
    """One output along one input (others fixed), in one batched ``evaluate`` call.

    Returns:
        ``(x, y)``, each (n,).
    """
    if not isinstance(n, int) or n < 2:
        raise ValueError(f"n must be an int >= 2, got {n!r}")
    p = _params(engine, params)
    io = engine.output_index(output)
    ix = _check_input(engine, x_input)
    lo, hi = _range(p.inputs[ix], x_input)
    x = np.linspace(lo, hi, n)
    rows = np.tile(_base_row(engine, p, fixed), (n, 1))
    rows[:, ix] = x
    y = evaluate(engine, rows, params)[:, io]
    return x, np.asarray(y, dtype=np.float64)


def draw_surface(fig, position, engine: Engine, output: str, x_input: str, y_input: str,
                 X, Y, Z, title: str | None = None, cmap: str = "viridis",
                 zlim=None, colorbar: bool = True):
    """Draws a 3-D surface of ``Z`` on ``fig`` at subplot ``position`` (e.g. ``(1, 3, 1)``);
    returns the axes."""
    ax = fig.add_subplot(*position, projection="3d")
    Zm = np.ma.masked_invalid(Z)
    lo = float(np.nanmin(Z)) if np.isfinite(Z).any() else 0.0
    hi = float(np.nanmax(Z)) if np.isfinite(Z).any() else 1.0
    if zlim is not None:
        lo, hi = zlim
    if hi <= lo:
        lo, hi = lo - 0.5, hi + 0.5
    surf = ax.plot_surface(X, Y, Zm, cmap=cmap, vmin=lo, vmax=hi, rstride=1, cstride=1,
                           linewidth=0.15, edgecolor=(0, 0, 0, 0.25), antialiased=True)
    ax.set_zlim(lo, hi)
    _, _, xv = _variable(engine, x_input)
    _, _, yv = _variable(engine, y_input)
    _, _, zv = _variable(engine, output)
    ax.set_xlabel(axis_label(xv), labelpad=6)
    ax.set_ylabel(axis_label(yv), labelpad=6)
    ax.set_zlabel(axis_label(zv), labelpad=6)
    ax.tick_params(labelsize=8)
    ax.view_init(elev=28, azim=-130)
    ax.set_box_aspect(None, zoom=0.88)  # room for the z label
    if title:
        ax.set_title(title, fontsize=11)
    if colorbar:
        fig.colorbar(surf, ax=ax, shrink=0.6, pad=0.12, label=axis_label(zv))
    return ax


def draw_difference(fig, position, engine: Engine, x_input: str, y_input: str, X, Y, D,
                    title: str | None = None, label: str = "difference"):
    """Draws ``D`` as a filled contour with a symmetric diverging colour scale; returns
    the axes."""
    ax = fig.add_subplot(*position)
    m = float(np.nanmax(np.abs(D))) if np.isfinite(D).any() else 0.0
    m = m if m > 0 else 1e-12
    levels = np.linspace(-m, m, 21)
    cs = ax.contourf(X, Y, np.ma.masked_invalid(D), levels=levels, cmap="RdBu_r",
                     extend="neither")
    _, _, xv = _variable(engine, x_input)
    _, _, yv = _variable(engine, y_input)
    ax.set_xlabel(axis_label(xv))
    ax.set_ylabel(axis_label(yv))
    if title:
        ax.set_title(title, fontsize=11)
    fig.colorbar(cs, ax=ax, label=label, format="%.3g")
    return ax


def plot_surface(engine: Engine, output: str, x_input: str, y_input: str, path,
                 fixed: Mapping | None = None, n: int = 41,
                 params: EngineParams | None = None, title: str | None = None):
    """3-D control surface of ``output`` over ``x_input`` × ``y_input`` (like ch.4
    Figs. 4, 5, 13), computed on an n×n grid in one batched ``evaluate`` call.

    Args:
        engine: the engine.
        output: output variable to draw.
        x_input, y_input: the two inputs spanning the grid (each over its range).
        path: PNG file to write.
        fixed: values of the other inputs (default: the middle of their range).
        n: grid points per axis.
        params: parameters to use instead of ``engine.params``.
        title: figure title (default: engine and output names, and the fixed inputs).

    Returns:
        ``(X, Y, Z)`` as :func:`surface_grid`.
    """
    X, Y, Z = surface_grid(engine, output, x_input, y_input, fixed, n, params)
    fig = _figure(7.2, 5.8)
    if title is None:
        title = f"{engine.name}: {output}({x_input}, {y_input})"
        fx = _fixed_text(engine, (x_input, y_input), fixed, params)
        if fx:
            title += f"\nfixed: {fx}"
    draw_surface(fig, (1, 1, 1), engine, output, x_input, y_input, X, Y, Z, title=title)
    fig.subplots_adjust(left=0.02, right=0.9, bottom=0.05, top=0.9)
    _save(fig, path)
    return X, Y, Z


def plot_curve(engine: Engine, output: str, x_input: str, path,
               fixed: Mapping | None = None, n: int = 201,
               params: EngineParams | None = None, title: str | None = None):
    """Control curve of ``output`` along ``x_input`` (single-input engines, or one
    input with the others fixed), in one batched ``evaluate`` call.

    Returns:
        ``(x, y)`` as :func:`curve`.
    """
    x, y = curve(engine, output, x_input, fixed, n, params)
    fig = _figure(6.4, 4.4)
    ax = fig.add_subplot(1, 1, 1)
    ax.plot(x, y, lw=2.0)
    _, _, xv = _variable(engine, x_input)
    _, _, yv = _variable(engine, output)
    ax.set_xlabel(axis_label(xv, short=False, width=60))
    ax.set_ylabel(axis_label(yv))
    ax.grid(True, alpha=0.3)
    if title is None:
        title = f"{engine.name}: {output}({x_input})"
        fx = _fixed_text(engine, (x_input,), fixed, params)
        if fx:
            title += f"\nfixed: {fx}"
    ax.set_title(title, fontsize=11)
    fig.tight_layout()
    _save(fig, path)
    return x, y


# --------------------------------------------------------------------------- engine

def _antecedent_inputs(node) -> set[int]:
    if isinstance(node, Proposition):
        return set() if node.output else {node.var}
    if isinstance(node, Operator):
        return _antecedent_inputs(node.left) | _antecedent_inputs(node.right)
    return set()


def output_inputs(engine: Engine, output: str):
    """Which inputs the rules concluding ``output`` read.

    Returns:
        ``(used, pairs)``: the input names read by any such rule (engine order), and the
        input pairs read together by at least one such rule (engine order within and
        across pairs). Disabled rule blocks are ignored.
    """
    io = engine.output_index(output)
    used: set[int] = set()
    pairs: set[tuple[int, int]] = set()
    for block in engine.structure.blocks:
        if not block.enabled:
            continue
        for rule in block.rules:
            if not any(c.var == io for c in rule.consequents):
                continue
            ins = _antecedent_inputs(rule.antecedent)
            used |= ins
            pairs |= set(itertools.combinations(sorted(ins), 2))
    names = engine.input_names
    return ([names[i] for i in sorted(used)],
            [(names[a], names[b]) for a, b in sorted(pairs)])


def surface_plan(engine: Engine) -> list[tuple[str, tuple[str, ...]]]:
    """What :func:`plot_engine` draws per output: ``(output, (x, y))`` surfaces for the
    input pairs its rules read together, or ``(output, (x,))`` curves when they read one
    input only. Inputs read by the output's rules but never together give all pairs."""
    plan = []
    for out in engine.output_names:
        used, pairs = output_inputs(engine, out)
        if len(used) == 1:
            plan.append((out, (used[0],)))
            continue
        if not pairs and len(used) >= 2:
            pairs = list(itertools.combinations(used, 2))
        plan.extend((out, pr) for pr in pairs)
    return plan


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name)


# --------------------------------------------------------------------------- activation

def plot_activation(engine: Engine, x, path, params: EngineParams | None = None
                    ) -> pathlib.Path:
    """Draws what each output was computed from at input ``x`` (:func:`explain`): the
    activated set of every fired rule and their aggregate (filled) on the defuzzifier's
    grid, the value as a vertical line; for weighted defuzzifiers a stem per activation
    at its value ``z`` with its degree as height. One panel per enabled output."""
    from ._explain import explain

    ex = explain(engine, x, params)
    outs = list(ex.sets.values())
    fig = _figure(7.0, 2.8 * max(1, len(outs)))
    for k, s in enumerate(outs):
        ax = fig.add_subplot(max(1, len(outs)), 1, k + 1)
        fired = [i for i, d in enumerate(s.degrees) if d > 0]
        if s.aggregated is not None:
            for j, i in enumerate(fired):
                b, r = s.rules[i]
                ax.plot(s.grid, s.activated[i], lw=1.2, color=f"C{j % 10}",
                        label=f"rule {b}.{r} → {s.terms[i]} ({s.degrees[i]:.3g})")
            ax.fill_between(s.grid, s.aggregated, color="0.5", alpha=0.35, label="aggregated")
        elif s.z is not None:
            for j, i in enumerate(fired):
                b, r = s.rules[i]
                ax.vlines(s.z[i], 0.0, s.degrees[i], colors=f"C{j % 10}", lw=2.0)
                ax.plot([s.z[i]], [s.degrees[i]], "o", color=f"C{j % 10}",
                        label=f"rule {b}.{r}: z = {s.z[i]:.3g} ({s.degrees[i]:.3g})")
        if math.isfinite(s.value):
            ax.axvline(s.value, color="k", lw=1.5, ls="--", label=f"{s.name} = {s.value:.4g}")
        ax.set_ylim(-0.03, 1.08)
        ax.set_ylabel("membership μ")
        ax.set_title(f"output {s.name} ({s.defuzzifier})", fontsize=11)
        ax.grid(True, alpha=0.3)
        if len(fired) <= 12:
            ax.legend(fontsize=7, loc="best", framealpha=0.85)
    ins = ", ".join(f"{k} = {v:g}" for k, v in ex.inputs.items())
    fig.suptitle(f"{engine.name}: {ins}", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def plot_engine(engine: Engine, outdir, stem: str, n: int = 41,
                params: EngineParams | None = None) -> list[pathlib.Path]:
    """Terms PNG plus a surface (or curve) per output and per input pair its rules read.

    Files: ``{stem}_terms.png``, ``{stem}_{output}_{x}_{y}.png`` and
    ``{stem}_{output}_{x}.png`` (curves) in ``outdir`` (created).

    Returns:
        The paths written, terms first.
    """
    outdir = pathlib.Path(outdir)
    os.makedirs(outdir, exist_ok=True)
    stem = _safe(stem)
    paths = [plot_terms(engine, outdir / f"{stem}_terms.png", params)]
    for out, free in surface_plan(engine):
        name = "_".join(_safe(s) for s in (stem, out) + free) + ".png"
        if len(free) == 2:
            plot_surface(engine, out, free[0], free[1], outdir / name, n=n, params=params)
        else:
            plot_curve(engine, out, free[0], outdir / name, n=max(n, 101), params=params)
        paths.append(outdir / name)
    return paths
