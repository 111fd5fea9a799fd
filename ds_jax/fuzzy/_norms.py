"""T-norms, S-norms and hedges of fuzzylite 6, elementwise in jax.numpy.

Each norm is a pure function ``(a, b) -> c`` on arrays in [0, 1]. Names are fuzzylite's.
Formula-defined norms (pyfuzzylite 8's ``TNormFunction``/``SNormFunction``) are named by
their text, ``"TNormFunction <formula in a and b>"``, and formula-defined hedges
(``HedgeFunction``) by ``(name, formula in x)`` pairs; the formulas go through the
project's own parser (``_expr``), never ``eval``.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import jax.numpy as jnp

from ._expr import Expression, parse_expression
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


FUNCTION_NORMS = {"T-norm": "TNormFunction", "S-norm": "SNormFunction"}
HEDGE_FUNCTION = "HedgeFunction"


@functools.lru_cache(maxsize=512)
def formula(text: str, allowed: tuple[str, ...]) -> Expression:
    """The parsed ``text``, whose variables must be among ``allowed``; ValueError
    (or FllError for a syntax error) naming what is wrong."""
    expr = parse_expression(text)
    bad = [v for v in expr.variables if v not in allowed]
    if bad:
        raise ValueError(f"formula {text!r} reads {bad[0]!r}; it may read only "
                         f"{' and '.join(allowed)}")
    return expr


def _broadcast(out, *args):
    shape = jnp.broadcast_shapes(*(jnp.shape(a) for a in args))
    return jnp.broadcast_to(out, shape)


def _norm(name: str, what: str, table: dict) -> Callable:
    fn_name = FUNCTION_NORMS[what]
    head, _, rest = name.partition(" ")
    if head == fn_name and rest.strip():
        expr = formula(rest.strip(), ("a", "b"))
        return lambda a, b: _broadcast(expr({"a": a, "b": b}), a, b)
    try:
        return table[name]
    except KeyError:
        raise ValueError(f"unknown {what} {name!r}; expected one of {sorted(table)} or "
                         f"'{fn_name} <formula in a and b>'") from None


def tnorm(name: str) -> Callable:
    """The T-norm called ``name`` (or ``"TNormFunction <formula>"``); ValueError listing
    the known ones otherwise."""
    return _norm(name, "T-norm", TNORMS)


def snorm(name: str) -> Callable:
    """The S-norm called ``name`` (or ``"SNormFunction <formula>"``); ValueError listing
    the known ones otherwise."""
    return _norm(name, "S-norm", SNORMS)


def hedge_table(custom: tuple = ()) -> dict[str, Callable]:
    """``HEDGES`` plus the formula hedges ``custom`` (``(name, formula in x)`` pairs)."""
    if not custom:
        return HEDGES
    table = dict(HEDGES)
    for name, text in custom:
        expr = formula(text, ("x",))
        table[name] = lambda x, e=expr: _broadcast(e({"x": x}), x)
    return table
