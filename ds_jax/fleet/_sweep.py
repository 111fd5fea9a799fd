"""Parameter sweeps of the quadral-fuzzy fleet: a grid of controller settings × a batch of
courses flown in ONE compiled program (``jax.vmap`` over settings of ``jax.vmap`` over
flights), summarised as collision rates and formation errors (heatmaps).

Swept quantities (:data:`AXES`; any number of them, their Cartesian product is the grid):

- ``switch_distance``, ``cube_half``, ``escape_speed``, ``safe_distance``,
  ``worker_heading_gate``, ``worker_lookahead_m``, ``worker_lateral_gain``, ``leader_wait_m``
  — fields of :class:`~ds_jax.fleet.FleetConfig`
  (metres, m/s, 1);
- ``hold_s``, ``memory_s``, ``deviation_rate_dps`` — the safe-mode hold, the deviation
  FIS's obstacle memory (s) and the rate limit of the applied deviation angles (deg/s;
  may be inf) of :class:`~ds_jax.fleet._sim.FlightConfig`;
- ``mf:<field>.<in|out><i>`` — an **MF scaling**: every membership-function vertex and the
  range of input (``in``) or output (``out``) variable ``i`` of engine ``<field>`` (a
  :class:`~ds_jax.fleet.FleetParams` field) multiplied by the value (heights untouched;
  a positive factor keeps a ≤ b ≤ c ≤ d). E.g. ``mf:deviation.out0`` scales the δyaw
  amplitude of the formation deviation FIS (Fig.13A), ``mf:worker_vx.out0`` the worker's
  speed sets, ``mf:worker_vx.in0`` its distance sets (a smaller factor = a stiffer worker).

Written for ONE grid point and ONE flight; the batching is at the edge (STYLE 6-7).
"""

from __future__ import annotations

import functools
import itertools
import re
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._util import atomic_savefig
from ..fuzzy import KINDS
from ._config import ENGINES, FleetConfig, FleetParams, _engines, float_dtype

CONFIG_AXES = ("switch_distance", "cube_half", "escape_speed", "safe_distance",
               "worker_heading_gate", "worker_lookahead_m", "worker_lateral_gain",
               "leader_wait_m")
FLIGHT_AXES = ("hold_s", "memory_s", "deviation_rate_dps")
AXES = CONFIG_AXES + FLIGHT_AXES + ("mf:<field>.<in|out><i>",)
_MF = re.compile(r"^mf:([a-z_]+)\.(in|out)(\d+)$")


# --------------------------------------------------------------------------- MF scaling


def parse_mf(name: str):
    """``"mf:deviation.out0"`` -> ``("deviation", "out", 0)``; ValueError when malformed or
    the engine has no such variable."""
    m = _MF.match(name)
    if not m:
        raise ValueError(f"axis {name!r}: expected 'mf:<field>.<in|out><i>' (e.g. "
                         f"'mf:deviation.out0')")
    field, io, i = m.group(1), m.group(2), int(m.group(3))
    if field not in ENGINES:
        raise ValueError(f"axis {name!r}: unknown engine field {field!r}; expected one of "
                         f"{list(ENGINES)}")
    s = _engines("product")[field].structure
    vars_ = s.inputs if io == "in" else s.outputs
    if not 0 <= i < len(vars_):
        raise ValueError(f"axis {name!r}: engine {field!r} has {len(vars_)} {io}put "
                         f"variable(s)")
    return field, io, i


@functools.cache
def _has_height(field: str, io: str, i: int):
    s = _engines("product")[field].structure
    v = (s.inputs if io == "in" else s.outputs)[i]
    return tuple(bool(KINDS[t.kind].has_height) for t in v.terms)


def scale_variable(params: FleetParams, field: str, io: str, i: int, factor) -> FleetParams:
    """``params`` with the MF vertices and range of one variable multiplied by ``factor``
    (a traced scalar is fine: jit/vmap/grad through it). Heights are kept."""
    ep = getattr(params, field)
    heights = _has_height(field, io, i)
    group = ep.inputs if io == "in" else ep.outputs
    var = group[i]
    terms = []
    for t, h in zip(var.terms, heights):
        if h:
            terms.append(jnp.concatenate([t[:-1] * factor, t[-1:]]))
        else:
            terms.append(t * factor)
    rng = var.range * factor
    lo, hi = jnp.minimum(rng[0], rng[1]), jnp.maximum(rng[0], rng[1])
    var = var._replace(terms=tuple(terms), range=jnp.stack([lo, hi]))
    group = tuple(var if k == i else g for k, g in enumerate(group))
    ep = ep._replace(inputs=group) if io == "in" else ep._replace(outputs=group)
    return params._replace(**{field: ep})


def apply_settings(params: FleetParams, cfg: FleetConfig, fcfg, names, values):
    """``(params, cfg, fcfg)`` with each axis ``names[j]`` set to (or, for ``mf:`` axes,
    scaled by) ``values[j]``; ``values`` may be traced."""
    for name, v in zip(names, values):
        if name in CONFIG_AXES:
            cfg = cfg._replace(**{name: jnp.asarray(v, getattr(cfg, name).dtype)})
        elif name in FLIGHT_AXES:
            fcfg = fcfg._replace(**{name: jnp.asarray(v, getattr(fcfg, name).dtype)})
        else:
            params = scale_variable(params, *parse_mf(name), v)
    return params, cfg, fcfg


def check_axes(axes: dict) -> dict:
    """Validates ``{name: values}``; returns ``{name: float64 numpy (n,)}``."""
    if not isinstance(axes, dict) or not axes:
        raise ValueError("axes: expected a non-empty dict {axis name: values}")
    from ._config import check_config, default_config
    from ._sim import check_flight_config, default_flight_config

    out = {}
    for name, vals in axes.items():
        if name not in CONFIG_AXES + FLIGHT_AXES:
            parse_mf(name)
        v = np.asarray(vals, float).reshape(-1)
        if v.size == 0:
            raise ValueError(f"axes[{name!r}]: expected a non-empty list of finite numbers")
        if name.startswith("mf:"):
            if not np.all(np.isfinite(v) & (v > 0)):
                raise ValueError(f"axes[{name!r}]: MF scale factors must be finite and > 0, "
                                 f"got {v}")
        else:  # the configuration's own validators: one table of constraints
            for x in v:
                try:
                    if name in CONFIG_AXES:
                        check_config(default_config()._replace(**{name: x}))
                    else:
                        check_flight_config(default_flight_config()._replace(**{name: x}))
                except ValueError as e:
                    raise ValueError(f"axes[{name!r}]: {e}") from None
        out[name] = v
    return out


# --------------------------------------------------------------------------- the sweep


class SweepResult(NamedTuple):
    """Per grid point (shape ``G = n_1 × ... × n_A`` over the axes, in ``axes`` order)."""

    axes: dict  # name -> (n_a,) values
    collision_rate: np.ndarray  # G, share of flights with >= 1 collision
    success_rate: np.ndarray  # G, reached goal, no collision, not diverged
    deviation_p95_m: np.ndarray  # G, mean over flights of the 95th percentile deviation
    max_deviation_m: np.ndarray  # G, mean over flights of the max deviation (no transitions)
    first_avoid_s: np.ndarray  # G, mean first-avoidance time (inf where never)
    time_to_goal_s: np.ndarray  # G, mean over the flights that reached the goal (nan: none)
    metrics: dict  # name -> array (G..., B) of every FlightMetrics field


def make_sweep(fly, names):
    """``run(keys (B,), params, cfg, courses (B,), fcfg, values (P, A)) -> FlightMetrics``
    with fields of shape (P, B): one jitted program, vmapped over the P grid points and the B
    flights. ``fly`` comes from :func:`ds_jax.fleet._sim.make_flight`."""
    names = tuple(names)

    def one_point(keys, params, cfg, courses, fcfg, low, values):
        p, c, f = apply_settings(params, cfg, fcfg, names, values)
        flights = jax.vmap(fly.core, in_axes=(0, None, None, 0, None, None))(
            keys, p, c, courses, f, low)
        return flights.metrics

    run = jax.jit(jax.vmap(one_point, in_axes=(None, None, None, None, None, None, 0)))

    def sweep_run(keys, params, cfg, courses, fcfg, values):
        return run(keys, params, cfg, courses, fcfg, fly.low, jnp.asarray(values,
                                                                         float_dtype()))

    return sweep_run


@functools.lru_cache(maxsize=16)
def _cached_sweep(fly, names):
    return make_sweep(fly, names)


def grid_values(axes: dict) -> np.ndarray:
    """(P, A) Cartesian product of the axes' values (first axis slowest)."""
    return np.asarray(list(itertools.product(*axes.values())), float).reshape(
        -1, len(axes))


def sweep(fly, keys, params, cfg, courses, axes: dict, fcfg=None) -> SweepResult:
    """Flies every course (batch B) at every grid point of ``axes`` in one compiled call.

    Args:
        fly: from ``make_flight`` (its setup fixes physics, sensing, horizon).
        keys: (B,) keys; courses: a :class:`~ds_jax.fleet.Course` batch (B,).
        params, cfg: the base settings; ``fcfg``: base FlightConfig (default).
        axes: ``{name: values}`` (module docstring for the names).

    Returns:
        :class:`SweepResult`; grids have shape ``tuple(len(v) for v in axes.values())``.

    Example:
        >>> res = sweep(fly, keys, params, cfg, courses,
        ...             {"switch_distance": [1.5, 2.5], "mf:deviation.out0": [0.5, 1.0]})
        >>> res.collision_rate.shape
        (2, 2)
    """
    from . import _sim
    from ._config import check_config, check_params
    from ._sim import check_course, check_flight_config, default_flight_config

    axes = check_axes(axes)
    b = int(np.shape(keys)[0])
    params = check_params(params)
    cfg = check_config(cfg)
    fcfg = default_flight_config() if fcfg is None else check_flight_config(fcfg)
    courses = check_course(courses, fly.setup.capacity, lead=(b,))
    run = _cached_sweep(fly, tuple(axes))
    vals = grid_values(axes)
    _sim.check_memory(fly.setup, len(vals) * b, fields=_sim.SWEEP_LOG_FIELDS, what="sweep")
    m = run(keys, params, cfg, courses, fcfg, vals)
    shape = tuple(len(v) for v in axes.values())
    md = {k: np.asarray(v).reshape(shape + np.shape(v)[1:]) for k, v in m._asdict().items()}
    col = md["collisions"] > 0
    ok = md["reached_goal"] & ~col & ~md["diverged"]
    reached = md["reached_goal"]
    cnt = reached.sum(-1)
    tsum = np.where(reached, md["time_to_goal_s"], 0.0).sum(-1)
    tmean = np.where(cnt > 0, tsum / np.maximum(cnt, 1), np.nan)
    return SweepResult(
        axes=axes, collision_rate=col.mean(-1), success_rate=ok.mean(-1),
        deviation_p95_m=md["deviation_p95_m"].mean(-1),
        max_deviation_m=md["max_distance_deviation_m"].mean(-1),
        first_avoid_s=md["first_avoid_time_s"].mean(-1), time_to_goal_s=tmean, metrics=md)


# --------------------------------------------------------------------------- plots


def plot_heatmaps(result: SweepResult, path, title: str = ""):
    """Heatmaps of collision rate and p95 formation error over the first two axes (mean
    over the others; a single axis is drawn as one row). Writes ``path`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(result.axes)
    grids = {"collision rate": result.collision_rate,
             "formation error p95 [m]": result.deviation_p95_m,
             "success rate": result.success_rate}
    fig, axs = plt.subplots(1, len(grids), figsize=(5.2 * len(grids), 4.2))
    for ax, (label, g) in zip(axs, grids.items()):
        g = np.asarray(g, float)
        if g.ndim == 1:
            g = g[None, :]
            ylab, yv = "", [0]
            xlab, xv = names[0], result.axes[names[0]]
        else:
            g = g.reshape(g.shape[0], g.shape[1], -1).mean(-1).T
            xlab, xv = names[0], result.axes[names[0]]
            ylab, yv = names[1], result.axes[names[1]]
        im = ax.imshow(g, origin="lower", aspect="auto", cmap="viridis")
        ax.set_xticks(range(len(xv)), [f"{v:g}" for v in xv])
        ax.set_yticks(range(len(yv)), [f"{v:g}" for v in yv] if ylab else [""])
        ax.set_xlabel(xlab)
        ax.set_ylabel(ylab)
        for (r, c), v in np.ndenumerate(g):
            ax.text(c, r, f"{v:.2f}", ha="center", va="center", color="w", fontsize=8)
        ax.set_title(label)
        fig.colorbar(im, ax=ax, shrink=0.8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=110)
    plt.close(fig)
    return path
