"""T-norms, S-norms and hedges of fuzzylite 6, elementwise in jax.numpy.

Each norm is a pure function ``(a, b) -> c`` on arrays in [0, 1]. Names are fuzzylite's.
"""

from __future__ import annotations

from collections.abc import Callable

import jax.numpy as jnp

from ._ops import is_eq, is_gt, is_le, is_lt, safe_div


def _drastic_product(a, b):
    return jnp.where(is_eq(jnp.maximum(a, b), 1.0), jnp.minimum(a, b), 0.0)


def _hamacher_product(a, b):
    return jnp.where(a + b != 0.0, safe_div(a * b, a + b - a * b), 0.0)


def _nilpotent_minimum(a, b):
    return jnp.where(is_gt(a + b, 1.0), jnp.minimum(a, b), 0.0)


def _drastic_sum(a, b):
    return jnp.where(is_eq(jnp.minimum(a, b), 0.0), jnp.maximum(a, b), 1.0)


def _hamacher_sum(a, b):
    return jnp.where(a * b != 1.0, safe_div(a + b - 2.0 * a * b, 1.0 - a * b), 1.0)


def _nilpotent_maximum(a, b):
    return jnp.where(is_lt(a + b, 1.0), jnp.maximum(a, b), 1.0)


TNORMS: dict[str, Callable] = {
    "Minimum": jnp.minimum,
    "AlgebraicProduct": lambda a, b: a * b,
    "BoundedDifference": lambda a, b: jnp.maximum(0.0, a + b - 1.0),
    "DrasticProduct": _drastic_product,
    "EinsteinProduct": lambda a, b: (a * b) / (2.0 - (a + b - a * b)),
    "HamacherProduct": _hamacher_product,
    "NilpotentMinimum": _nilpotent_minimum,
}
"""fuzzylite's T-norms by name: conjunction and implication operators."""

SNORMS: dict[str, Callable] = {
    "Maximum": jnp.maximum,
    "AlgebraicSum": lambda a, b: a + b - a * b,
    "BoundedSum": lambda a, b: jnp.minimum(1.0, a + b),
    "DrasticSum": _drastic_sum,
    "EinsteinSum": lambda a, b: (a + b) / (1.0 + a * b),
    "HamacherSum": _hamacher_sum,
    "NilpotentMaximum": _nilpotent_maximum,
    "NormalizedSum": lambda a, b: (a + b) / jnp.maximum(1.0, a + b),
    "UnboundedSum": lambda a, b: a + b,
}
"""fuzzylite's S-norms by name: disjunction and aggregation operators."""


def _seldom(x):
    return jnp.where(is_le(x, 0.5), jnp.sqrt(0.5 * x), 1.0 - jnp.sqrt(0.5 * (1.0 - x)))


def _extremely(x):
    return jnp.where(is_le(x, 0.5), 2.0 * x * x, 1.0 - 2.0 * (1.0 - x) * (1.0 - x))


HEDGES: dict[str, Callable] = {
    "not": lambda x: 1.0 - x,
    "very": lambda x: x * x,
    "somewhat": jnp.sqrt,
    "seldom": _seldom,
    "extremely": _extremely,
    "any": lambda x: jnp.ones_like(x),
}
"""fuzzylite's hedges by name. ``any`` is special-cased in propositions (see engine)."""


def tnorm(name: str) -> Callable:
    """The T-norm called ``name``; ValueError listing the known ones otherwise."""
    try:
        return TNORMS[name]
    except KeyError:
        raise ValueError(f"unknown T-norm {name!r}; expected one of {sorted(TNORMS)}") from None


def snorm(name: str) -> Callable:
    """The S-norm called ``name``; ValueError listing the known ones otherwise."""
    try:
        return SNORMS[name]
    except KeyError:
        raise ValueError(f"unknown S-norm {name!r}; expected one of {sorted(SNORMS)}") from None
