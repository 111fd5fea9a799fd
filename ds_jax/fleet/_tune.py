"""Gradient tuning of the fleet's membership functions through the closed loop (optax).

The tuned quantities are **MF scalings** (``ds_jax.fleet._sweep``: ``mf:<engine>.<in|out>
<i>`` multiplies every vertex and the range of one variable), parameterised as
``scale = exp(θ)`` so that a step can never reverse the order a ≤ b ≤ c ≤ d; a few
``FleetConfig``/``FlightConfig`` numbers (``switch_distance``, ``cube_half``, ...) may be
tuned as well, then ``value = value₀ · exp(θ)``. The flights use the **kinematic** physics
(differentiable) with ``switch="smooth"`` (the leader's switch as a sigmoid blend), and the
result is confirmed by flying the hard-switch loop in **MJX** mode.

Loss of one flight (``log`` samples every 0.2 s, :class:`LossWeights`)::

    L = w_dev · mean_{samples outside transitions, workers} deviation²           [m²]
      + w_clear · mean_{samples, drones} (relu(margin - gap_obstacle)²
                                          + relu(margin - gap_drone)²)         [m²]
      + w_goal · (leader-goal distance at the end / course length)²             [1]

The goal term keeps the optimiser from "holding formation" by not flying at all. The gaps
are conservative, computed from the logged centres with each drone as a sphere of its
rotor-tip radius (``Airframe.radius``, 0.352 m): obstacle gap = signed distance of the
centre to the obstacle − radius, drone gap = centre distance − 2·radius. (The physics
step's sphere-union clearances are exact but their derivative is not finite at some
configurations; the centre-based gaps are smooth.) The flight needs
``FlightSetup(log_positions=True)``.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ._quadrotor import FAR, point_obstacle_distance
from ._sweep import CONFIG_AXES, FLIGHT_AXES, apply_settings, check_axes


class LossWeights(NamedTuple):
    """Weights of the tuning loss (module docstring)."""

    deviation: float = 1.0
    clearance: float = 10.0
    goal: float = 1.0
    margin: float = 0.1  # m


DEFAULT_WEIGHTS = LossWeights()


class TuneResult(NamedTuple):
    names: tuple  # tuned quantities
    theta: np.ndarray  # (A,) final log factors
    values: dict  # name -> final value (scale for mf:, absolute for config fields)
    history: list  # loss per step (before each update), then the final loss
    grad_norms: list  # |∇θ L| per step


def flight_loss(flight, course, weights: LossWeights = DEFAULT_WEIGHTS, radius: float = 0.352):
    """Scalar loss of ONE flight (module docstring); ``radius`` m per drone."""
    log = flight.log
    if log.pos.shape[1] == 0:
        raise ValueError("flight: the loss needs logged positions "
                         "(FlightSetup(log_positions=True))")
    keep = (~log.transition).astype(log.deviation.dtype)  # (S,)
    dev2 = jnp.mean(log.deviation ** 2, axis=1)  # (S,)
    l_dev = jnp.sum(keep * dev2) / jnp.maximum(jnp.sum(keep), 1.0)
    m = weights.margin
    s, n = log.pos.shape[0], log.pos.shape[1]
    sd = jax.vmap(point_obstacle_distance, in_axes=(0, None))(log.pos.reshape(-1, 3),
                                                               course.obstacles)  # (S N, K)
    gap_o = jnp.min(sd, axis=1).reshape(s, n) - radius
    eye = jnp.eye(n, dtype=bool)[None]
    gap_d = jnp.where(eye, FAR, log.distances) - 2.0 * radius
    l_clear = (jnp.mean(jax.nn.relu(m - gap_o) ** 2)
               + jnp.mean(jnp.sum(jax.nn.relu(m - gap_d) ** 2, axis=2)))
    d = course.goal - course.start
    length = jnp.sqrt(jnp.sum(d * d))
    l_goal = (log.goal_distance[-1] / length) ** 2
    return weights.deviation * l_dev + weights.clearance * l_clear + weights.goal * l_goal


def _values(names, base_cfg, base_fcfg, theta):
    vals = []
    for j, n in enumerate(names):
        f = jnp.exp(theta[j])
        if n in CONFIG_AXES:
            vals.append(getattr(base_cfg, n) * f)
        elif n in FLIGHT_AXES:
            vals.append(getattr(base_fcfg, n) * f)
        else:
            vals.append(f)
    return vals


def make_loss(fly, names, weights: LossWeights = DEFAULT_WEIGHTS):
    """``loss(theta (A,), keys (B,), params, cfg, courses (B,), fcfg) -> ()``: the mean
    flight loss over the batch with the quantities ``names`` set from ``theta``."""
    names = tuple(names)

    def loss(theta, keys, params, cfg, courses, fcfg):
        p, c, f = apply_settings(params, cfg, fcfg, names, _values(names, cfg, fcfg, theta))
        flights = jax.vmap(fly.core, in_axes=(0, None, None, 0, None, None))(
            keys, p, c, courses, f, fly.low)
        per = jax.vmap(flight_loss, in_axes=(0, 0, None, None))(
            flights, courses, weights, fly.model.airframe.radius)
        return jnp.mean(per)

    return loss


def tune(fly, keys, params, cfg, courses, names, *, steps: int = 20, lr: float = 0.05,
         theta0=None, fcfg=None, weights: LossWeights = DEFAULT_WEIGHTS, progress=None):
    """Adam on ``θ`` (log factors of ``names``) through the closed loop of ``fly``.

    Args:
        fly: from ``make_flight`` — use ``FlightSetup(mode="kinematic", switch="smooth",
            remat=True)``.
        keys: (B,) flight keys; courses: a Course batch (B,).
        params, cfg: the starting settings; fcfg: FlightConfig (default).
        names: tuned quantities (``mf:`` scalings or config/flight fields).
        steps, lr: optimiser steps and Adam learning rate (on log factors).
        progress: optional ``callable(step, loss)``.

    Returns:
        :class:`TuneResult`; apply it with :func:`tuned_settings`.
    """
    import optax

    from ._config import check_config, check_params
    from ._sim import check_course, check_flight_config, default_flight_config

    if not fly.setup.log_positions:
        raise ValueError("fly: tuning needs FlightSetup(log_positions=True)")
    if fly.setup.mode != "kinematic":
        raise ValueError(f"fly: gradient tuning needs the kinematic mode (differentiable), "
                         f"got mode {fly.setup.mode!r}")
    if not isinstance(steps, int) or steps < 1:
        raise ValueError(f"steps: expected an int >= 1, got {steps!r}")
    if not (np.isfinite(lr) and lr > 0):
        raise ValueError(f"lr: expected a learning rate > 0, got {lr!r}")
    names = tuple(check_axes({n: [1.0] for n in names}))
    params = check_params(params)
    cfg = check_config(cfg)
    fcfg = default_flight_config() if fcfg is None else check_flight_config(fcfg)
    b = int(np.shape(keys)[0])
    courses = check_course(courses, fly.setup.capacity, lead=(b,))
    theta = jnp.zeros((len(names),), cfg.switch_distance.dtype) if theta0 is None else \
        jnp.asarray(theta0, cfg.switch_distance.dtype)
    if theta.shape != (len(names),):
        raise ValueError(f"theta0: expected shape ({len(names)},), got {theta.shape}")
    vg = _value_and_grad(fly, names, weights)
    opt = optax.adam(lr)
    state = opt.init(theta)
    history, norms = [], []
    for k in range(steps):
        val, g = vg(theta, keys, params, cfg, courses, fcfg)
        val = float(val)
        if not (np.isfinite(val) and bool(jnp.all(jnp.isfinite(g)))):
            raise FloatingPointError(f"tune: non-finite loss or gradient at step {k} "
                                     f"(loss {val}, gradient {np.asarray(g)})")
        history.append(val)
        norms.append(float(jnp.linalg.norm(g)))
        if progress:
            progress(k, val)
        upd, state = opt.update(g, state, theta)
        theta = optax.apply_updates(theta, upd)
    final, _ = vg(theta, keys, params, cfg, courses, fcfg)
    history.append(float(final))
    vals = _values(names, cfg, fcfg, theta)
    return TuneResult(names, np.asarray(theta), {n: float(v) for n, v in zip(names, vals)},
                      history, norms)


@functools.lru_cache(maxsize=8)
def _value_and_grad_cached(fly, names, weights):
    return jax.jit(jax.value_and_grad(make_loss(fly, names, weights)))


def _value_and_grad(fly, names, weights):
    return _value_and_grad_cached(fly, tuple(names), weights)


def tuned_settings(params, cfg, fcfg, result: TuneResult):
    """``(params, cfg, fcfg)`` with a :class:`TuneResult` applied."""
    return apply_settings(params, cfg, fcfg, result.names,
                          [result.values[n] for n in result.names])


def confirm(setup, params, cfg, course, fcfg=None, seed: int = 0):
    """Flies ``course`` with the given settings in the (hard-switch) ``setup`` — normally
    MJX — and returns its metrics as a dict."""
    from ._sim import cached_flight, metrics_dict

    fly = cached_flight(setup)
    f = fly(jax.random.key(seed), params, cfg, course, fcfg)
    return metrics_dict(f.metrics)
