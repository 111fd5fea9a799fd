"""fuzzylite's tolerant comparisons and safe numerics, as jax.numpy functions.

fuzzylite compares reals with an absolute tolerance ``MACHEPS = 1e-6`` (``fl::Op::isEq``
and friends). Reproducing its outputs to 1e-6 needs the same comparisons, so every term,
norm and defuzzifier here uses these helpers. All are elementwise and safe under
``jit``/``vmap``/``grad``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax.numpy as jnp

MACHEPS = 1e-6


def is_eq(a, b):
    """``a == b`` within ``MACHEPS`` (fuzzylite ``Op::isEq``); False when either is NaN."""
    return (a == b) | (jnp.abs(a - b) < MACHEPS)


def is_lt(a, b):
    """``a < b`` and not ``is_eq(a, b)``."""
    return (a < b) & ~is_eq(a, b)


def is_le(a, b):
    """``a < b`` or ``is_eq(a, b)``."""
    return (a < b) | is_eq(a, b)


def is_gt(a, b):
    """``a > b`` and not ``is_eq(a, b)``."""
    return (a > b) & ~is_eq(a, b)


def is_ge(a, b):
    """``a > b`` or ``is_eq(a, b)``."""
    return (a > b) | is_eq(a, b)


class Comparisons(NamedTuple):
    """A set of the five comparisons, so code can run tolerant or exact."""

    lt: Callable
    le: Callable
    eq: Callable
    gt: Callable
    ge: Callable


TOL = Comparisons(is_lt, is_le, is_eq, is_gt, is_ge)
"""fuzzylite 6's tolerant comparisons (``Op::isLt``, ...)."""

EXACT = Comparisons(jnp.less, jnp.less_equal, jnp.equal, jnp.greater, jnp.greater_equal)
"""Plain IEEE comparisons, as pyfuzzylite 8 writes its terms (``x < a`` on arrays)."""


def safe_div(num, den):
    """``num / den`` with a denominator of 0 replaced by 1, so unused ``where`` branches
    produce neither NaN values nor NaN gradients."""
    ok = den != 0
    return jnp.where(ok, num / jnp.where(ok, den, 1.0), 0.0)


def bound(x, lo, hi):
    """fuzzylite ``Op::bound``: clip with tolerant comparisons; NaN stays NaN."""
    return jnp.where(is_gt(x, hi), hi, jnp.where(is_lt(x, lo), lo, x))
