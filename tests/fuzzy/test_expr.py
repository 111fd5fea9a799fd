"""Tests for the safe fuzzylite ``Function`` formula parser (ds_jax.fuzzy._expr)."""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ds_jax.fuzzy._errors import FllError
from ds_jax.fuzzy._expr import (
    MAX_DEPTH,
    MAX_LENGTH,
    Expression,
    _format_number,
    parse_expression,
)

# Tolerances below are for float64; the flag only has to be set before arrays are made.
jax.config.update("jax_enable_x64", True)

INF, NAN = math.inf, math.nan

# --------------------------------------------------------------------------------------
# Parity against an independent oracle: expected values computed with Python's math
# module, written out by hand (never by evaluating the formula text).
# --------------------------------------------------------------------------------------

PARITY = [
    # (formula, env, expected)
    ("sin(inputX)/inputX", {"inputX": 0.7}, math.sin(0.7) / 0.7),
    ("fabs(a-b)", {"a": 1.25, "b": 3.5}, 2.25),
    ("abs(-3.5)", {}, 3.5),
    ("2^3^2", {}, 2.0 ** (3.0**2)),  # right associative: 512
    ("(2^3)^2", {}, 64.0),
    ("-2^2", {}, -4.0),  # ^ binds tighter than unary minus
    ("(-2)^2", {}, 4.0),
    ("2^-1", {}, 0.5),
    ("2 ^ 0.5 ^ 2", {}, 2.0**0.25),
    ("-x^2", {"x": 3.0}, -9.0),
    ("10 % 3", {}, 1.0),
    ("-7 % 3", {}, math.fmod(-7.0, 3.0)),  # C fmod: sign of dividend -> -1
    ("7 % -3", {}, math.fmod(7.0, -3.0)),
    ("fmod(-7.5, 2)", {}, math.fmod(-7.5, 2.0)),
    ("atan2(1, -1)", {}, math.atan2(1.0, -1.0)),
    ("max(1, min(2, 3))", {}, 2.0),
    ("gt(2,1) and lt(2,1)", {}, 0.0),
    ("gt(2,1) or lt(2,1)", {}, 1.0),
    ("eq(1, 1) + neq(1, 2) + ge(2, 2) + le(3, 2) + lt(1, 2) + gt(1, 1)", {}, 4.0),
    ("round(2.5)", {}, 3.0),
    ("round(-2.5)", {}, -3.0),
    ("round(-0.5)", {}, -1.0),
    ("round(0.49999999999999994)", {}, 0.0),
    ("round(1.4999)", {}, 1.0),
    ("pi*e", {}, math.pi * math.e),
    ("1 + 2 * 3", {}, 7.0),
    ("(1 + 2) * 3", {}, 9.0),
    ("1 - 2 - 3", {}, -4.0),
    ("8 / 4 / 2", {}, 1.0),
    ("2 * 3 ^ 2", {}, 18.0),
    ("- 3 ^ 2 * 2", {}, -18.0),
    ("1 or 0 and 0", {}, 1.0),  # and binds tighter than or
    ("(1 or 0) and 0", {}, 0.0),
    ("2 - 2 or 0", {}, 0.0),  # + - bind tighter than or
    ("0.5 and -3", {}, 1.0),  # nonzero is true
    ("!0 * 3", {}, 3.0),  # unary ! binds tighter than *
    ("!3 + not 0 + not 0.5", {}, 1.0),
    ("+-+1", {}, -1.0),
    ("exp(1) - e", {}, math.exp(1.0) - math.e),
    ("expm1(1e-10) + log1p(1e-10)", {}, math.expm1(1e-10) + math.log1p(1e-10)),
    ("log(e) + log10(1000)", {}, 1.0 + 3.0),
    ("sqrt(2)", {}, math.sqrt(2.0)),
    ("cosh(0.5) - sinh(0.5) + tanh(0.3)", {}, math.cosh(0.5) - math.sinh(0.5) + math.tanh(0.3)),
    ("acos(0.3) + asin(0.3) + atan(2)", {}, math.acos(0.3) + math.asin(0.3) + math.atan(2.0)),
    ("acosh(2) * asinh(2) / atanh(0.5)", {}, math.acosh(2.0) * math.asinh(2.0) / math.atanh(0.5)),
    ("tan(1) - cos(2)", {}, math.tan(1.0) - math.cos(2.0)),
    ("ceil(-1.5) * 10 + floor(-1.5)", {}, -10.0 - 2.0),
    ("pow(2, 10)", {}, 1024.0),
    (".5 + 1e-3 + 2.5E+2", {}, 0.5 + 0.001 + 250.0),
    ("x.y_1 * 2", {"x.y_1": 3.0}, 6.0),
    ("  ( 1 +\t2 )\n* 3 ", {}, 9.0),
    ("a*exp(-(x-b)^2/(2*c^2))", {"a": 2.0, "b": 0.5, "c": 0.3, "x": 0.1},
     2.0 * math.exp(-((0.1 - 0.5) ** 2) / (2 * 0.3**2))),
]  # fmt: skip

IEEE = [
    ("1/0", INF),
    ("-1/0", -INF),
    ("0/0", NAN),
    ("sqrt(-1)", NAN),
    ("log(0)", -INF),
    ("fmod(1, 0)", NAN),
    ("1 % 0", NAN),
    ("0^-1", INF),
    ("(-8)^(1/3)", NAN),
    ("max(0/0, 1) + min(2, 0/0)", 3.0),  # C fmax/fmin ignore NaN
    ("atanh(1)", INF),
]


def _close(actual: float, expected: float) -> bool:
    if math.isnan(expected):
        return math.isnan(actual)
    return math.isclose(actual, expected, rel_tol=1e-12, abs_tol=1e-12)


@pytest.mark.parametrize(("formula", "env", "expected"), PARITY, ids=[p[0] for p in PARITY])
def test_parity_with_math_oracle(formula, env, expected):
    value = parse_expression(formula)(env)
    assert isinstance(value, jax.Array)
    assert value.dtype == jnp.float64
    assert _close(float(value), expected), (formula, float(value), expected)


@pytest.mark.parametrize(("formula", "expected"), IEEE, ids=[p[0] for p in IEEE])
def test_ieee_semantics_do_not_raise(formula, expected):
    assert _close(float(parse_expression(formula)({})), expected)


def test_round_half_away_from_zero_elementwise():
    x = jnp.array([2.5, -2.5, 0.5, -0.5, 1.5, -0.3, 0.49999999999999994, 1e300, INF, -INF, NAN])
    out = np.asarray(parse_expression("round(x)")({"x": x}))
    expected = [3.0, -3.0, 1.0, -1.0, 2.0, -0.0, 0.0, 1e300, INF, -INF, NAN]
    np.testing.assert_array_equal(out, expected)
    assert math.copysign(1.0, out[5]) == -1.0  # C round(-0.3) is -0.0


def test_broadcasting_and_integer_inputs():
    expr = parse_expression("x * 10 + y - z")
    # same-rank operands (tests/conftest.py sets jax_numpy_rank_promotion="raise")
    out = expr({"x": jnp.arange(3.0)[:, None], "y": np.arange(4)[None, :], "z": 0.5})
    assert out.shape == (3, 4)
    expected = np.arange(3.0)[:, None] * 10 + np.arange(4.0)[None, :] - 0.5
    np.testing.assert_allclose(out, expected)
    # integer inputs are promoted to float (fuzzylite works in doubles)
    assert float(parse_expression("x ^ -1 + x / 4")({"x": 2})) == 0.5 + 0.5


def test_variables_order_no_duplicates_no_constants():
    expr = parse_expression("b + a * b + pi + e + c - sin(a)")
    assert expr.variables == ("b", "a", "c")
    assert parse_expression("pi * e").variables == ()


def test_unknown_variable_at_evaluation():
    expr = parse_expression("x + yy")
    with pytest.raises(FllError) as info:
        expr({"x": 1.0})
    assert str(info.value) == "unknown variable 'yy' in formula 'x + yy'"


def test_expression_is_frozen_and_hashable():
    a, b = parse_expression("sin(x) + 1"), parse_expression("sin(x) + 1")
    assert a == b and hash(a) == hash(b)
    assert a != parse_expression("sin(x) + 2")
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.text = "other"  # type: ignore[misc]
    assert isinstance(a, Expression) and "x" in repr(a)


# --------------------------------------------------------------------------------------
# JAX transformations
# --------------------------------------------------------------------------------------

TRANSFORM_FORMULAS = [
    "sin(x)/x",
    "x^3 - 2*x + exp(-x^2)",
    "atan2(x, 2) * log1p(x) + sqrt(x) * max(x, 0.5)",
    "round(x) + gt(x, 1) + (x and 1) - x % 0.3",
]


def _evaluate(expr: Expression, x):
    return expr({"x": x})


@pytest.mark.parametrize("formula", TRANSFORM_FORMULAS)
def test_jit_matches_eager(formula):
    expr = parse_expression(formula)
    jitted = jax.jit(_evaluate, static_argnums=0)
    for x in (0.3, 1.0, 1.7):
        assert float(jitted(expr, x)) == pytest.approx(float(expr({"x": x})), rel=1e-14)
    # a second, equal Expression reuses the cache (hashable static argument)
    assert float(jitted(parse_expression(formula), 1.0)) == pytest.approx(
        float(expr({"x": 1.0})), rel=1e-14
    )
    closed = jax.jit(lambda x: expr({"x": x}))
    assert float(closed(1.3)) == pytest.approx(float(expr({"x": 1.3})), rel=1e-14)


@pytest.mark.parametrize("formula", TRANSFORM_FORMULAS)
def test_vmap_matches_python_loop(formula):
    expr = parse_expression(formula)
    xs = jnp.linspace(0.1, 2.9, 7)
    batched = jax.vmap(lambda x: expr({"x": x}))(xs)
    looped = [float(expr({"x": float(x)})) for x in xs]
    np.testing.assert_allclose(np.asarray(batched), looped, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize(
    ("formula", "x0"),
    [("sin(x)/x", 1.0), ("x^3 - 2*x + exp(-x^2)", 0.7), (TRANSFORM_FORMULAS[2], 1.3)],
)
def test_grad_matches_finite_differences(formula, x0):
    expr = parse_expression(formula)
    grad = float(jax.grad(lambda x: expr({"x": x}))(x0))
    h = 1e-6
    fd = (float(expr({"x": x0 + h})) - float(expr({"x": x0 - h}))) / (2 * h)
    assert math.isfinite(grad)
    assert grad == pytest.approx(fd, rel=1e-6, abs=1e-8)


def test_grad_of_sinc_at_one_is_exact():
    grad = jax.grad(lambda x: parse_expression("sin(x)/x")({"x": x}))(1.0)
    assert float(grad) == pytest.approx(math.cos(1.0) - math.sin(1.0), rel=1e-14)


# --------------------------------------------------------------------------------------
# Round trip
# --------------------------------------------------------------------------------------

ROUND_TRIP = [p[0] for p in PARITY] + [p[0] for p in IEEE] + [
    "a - (b - c)", "(a - b) - c", "a / (b * c)", "a ^ (b ^ c)", "(a ^ b) ^ c", "-(a + b)",
    "-a ^ b", "(-a) ^ b", "!(a or b) and c", "a or b and c", "(a or b) and c", "not not a",
    "a % (b % c)", "2^-x", "2 ^ (-x) * 3", "1e-05 * 0.1 + 1e16 + 123456789012345680000.0",
]  # fmt: skip


@pytest.mark.parametrize("formula", ROUND_TRIP)
def test_round_trip(formula):
    expr = parse_expression(formula)
    again = parse_expression(expr.to_string())
    assert again._ast == expr._ast
    assert again.variables == expr.variables
    assert again.to_string() == expr.to_string()  # canonical form is a fixed point
    assert len(expr.to_string()) <= len(formula)
    env = {name: 0.37 + 0.1 * i for i, name in enumerate(expr.variables)}
    assert _close(float(again(env)), float(expr(env)))


@pytest.mark.parametrize(
    ("formula", "canonical"),
    [
        ("-( x+1 )^2 + not y", "-(x+1)^2+!y"),
        ("((a))*(b+c)", "a*(b+c)"),
        ("a - (b - c) - (d + e)", "a-(b-c)-(d+e)"),
        ("(2 ^ 3) ^ (4 ^ 5)", "(2^3)^4^5"),
        ("2 ^ (-3) * 4", "2^-3*4"),
        ("(x) and (not y) or z", "x and!y or z"),
        ("max( 1.50 , 2E2 ) + 0.1 + 1000 + 1.0e-4", "max(1.5,200)+.1+1e3+1e-4"),
    ],
)
def test_to_string_is_canonical_and_compact(formula, canonical):
    assert parse_expression(formula).to_string() == canonical


@given(st.floats(min_value=0.0, allow_nan=False, allow_infinity=False))
@settings(max_examples=300, deadline=None)
def test_number_format_is_exact_and_shortest(value):
    text = _format_number(value)
    assert float(text) == value
    assert parse_expression(text)._ast == (("num", value),)
    tidy_repr = repr(value).replace("e+", "e").replace("e-0", "e-").removesuffix(".0")
    assert len(text) <= len(tidy_repr)


# --------------------------------------------------------------------------------------
# Errors
# --------------------------------------------------------------------------------------

MALFORMED = [
    "", "   ", "(", ")", "(1", "1)", "((1)", "(1))", "()", "1 2", "x y", "sin(1) x",
    "1 +", "* 2", "1 + * 2", "and 1", "1 and", "1 not 2", "foo(1)", "pi(1)", "sin()",
    "sin(1, 2)", "max(1)", "max(1, )", "max(, 1)", "max(1, 2, 3)", "a, b", "(1, 2)", "sin",
    "1.2.3", "1e", "1e+", ".", "1_000", "2x", "1e999", "1 + $", "x == 1", "x # 1", "x²",
    "\u00e9", "1 +\x00",
]  # fmt: skip


@pytest.mark.parametrize("formula", MALFORMED)
def test_malformed_formulas_raise_fll_error(formula):
    with pytest.raises(FllError):
        parse_expression(formula)


def test_error_names_unknown_function():
    with pytest.raises(FllError, match="unknown function 'foo'") as info:
        parse_expression("foo(1)")
    assert info.value.token == "foo"


def test_error_names_unexpected_character():
    with pytest.raises(FllError, match="unexpected character") as info:
        parse_expression("1 + $")
    assert info.value.token == "$"
    assert "'$'" in str(info.value)


def test_error_messages_are_specific():
    with pytest.raises(FllError, match="wrong number of arguments to 'max'"):
        parse_expression("max(1)")
    with pytest.raises(FllError, match="unbalanced parentheses"):
        parse_expression("(1 + 2")
    with pytest.raises(FllError, match="unbalanced parentheses"):
        parse_expression("1 + 2)")
    with pytest.raises(FllError, match="empty formula"):
        parse_expression(" ")
    with pytest.raises(FllError, match="bad number") as info:
        parse_expression("3 * 1.2.3")
    assert info.value.token == "1.2.3"
    with pytest.raises(FllError) as info:
        parse_expression("1 2")
    assert info.value.token == "2"


def test_non_string_input_raises_fll_error():
    with pytest.raises(FllError):
        parse_expression(None)  # type: ignore[arg-type]


def test_length_limit():
    parse_expression("1" + " " * (MAX_LENGTH - 1))
    with pytest.raises(FllError, match="longer than"):
        parse_expression("1" + " " * MAX_LENGTH)


def test_nesting_limit():
    ok = "(" * MAX_DEPTH + "x" + ")" * MAX_DEPTH
    assert float(parse_expression(ok)({"x": 2.0})) == 2.0
    with pytest.raises(FllError, match="nesting"):
        parse_expression("(" * (MAX_DEPTH + 1) + "x" + ")" * (MAX_DEPTH + 1))
    with pytest.raises(FllError, match="nesting"):
        parse_expression("sin(" * (MAX_DEPTH + 1) + "x" + ")" * (MAX_DEPTH + 1))
    with pytest.raises(FllError):  # unbalanced and far too deep: still a clean error
        parse_expression("(" * (MAX_LENGTH // 2))


@pytest.mark.parametrize(
    ("formula", "expected"),
    [
        ("+".join(["1"] * 5000), 5000.0),  # long left-associative chain
        ("^".join(["1"] * 5000), 1.0),  # long right-associative chain
        ("-" * 9999 + "1", -1.0),  # long unary chain
        ("!" * 999 + "-" * 1000 + "1", 0.0),
    ],
    ids=["sum-chain", "power-chain", "minus-chain", "not-minus-chain"],
)
def test_long_flat_formulas_need_no_recursion(formula, expected):
    expr = parse_expression(formula)
    assert float(expr({})) == expected
    again = parse_expression(expr.to_string())
    assert again._ast == expr._ast
    assert hash(again) != hash(expr) or again.text == expr.text or again != expr


# --------------------------------------------------------------------------------------
# Property-based robustness: any input either parses or raises FllError
# --------------------------------------------------------------------------------------

SOUP_TOKENS = [
    "(", ")", "+", "-", "*", "/", "^", "%", ",", " ", "!", ".", "0", "1", "2", "9", "2.5",
    ".5", "1e3", "1e", "E", "a", "b", "c", "x", "y", "z", "_", "sin", "pow", "max", "round",
    "and", "or", "not", "pi", "e", "foo", "$",
]  # fmt: skip


def _check_parse_or_fll_error(text: str) -> None:
    try:
        expr = parse_expression(text)
    except FllError:
        return
    rendered = expr.to_string()
    assert len(rendered) <= len(text), (text, rendered)
    again = parse_expression(rendered)
    assert again._ast == expr._ast, (text, rendered)
    value = expr({name: 1.5 for name in expr.variables})
    assert isinstance(value, jax.Array)


_settings = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@_settings
@given(st.text(max_size=40))
def test_random_text_parses_or_raises_fll_error(text):
    _check_parse_or_fll_error(text)


@_settings
@given(st.lists(st.sampled_from(SOUP_TOKENS), max_size=25), st.sampled_from(["", " "]))
def test_token_soup_parses_or_raises_fll_error(tokens, separator):
    _check_parse_or_fll_error(separator.join(tokens))


@settings(max_examples=100, deadline=None)
@given(st.recursive(
    st.one_of(
        st.sampled_from(["x", "y", "pi", "e", "0", "1", "2.5", ".5", "3e-2"]),
    ),
    lambda inner: st.one_of(
        st.tuples(inner, st.sampled_from(["+", "-", "*", "/", "%", "^", " and ", " or "]), inner)
        .map(lambda t: f"({t[0]}{t[1]}{t[2]})"),
        st.tuples(st.sampled_from(["-", "+", "!", "not "]), inner).map("".join),
        st.tuples(st.sampled_from(["sin", "sqrt", "round", "abs"]), inner)
        .map(lambda t: f"{t[0]}({t[1]})"),
        st.tuples(st.sampled_from(["pow", "max", "atan2", "gt"]), inner, inner)
        .map(lambda t: f"{t[0]}({t[1]}, {t[2]})"),
    ),
    max_leaves=8,
))  # fmt: skip
def test_generated_valid_formulas_round_trip(text):
    expr = parse_expression(text)
    again = parse_expression(expr.to_string())
    assert again._ast == expr._ast
    env = {"x": 0.8, "y": -1.7}
    a, b = float(expr(env)), float(again(env))
    assert (math.isnan(a) and math.isnan(b)) or a == b


_LEAVES = st.sampled_from(
    [("0", 0.0), ("1", 1.0), ("2.5", 2.5), (".5", 0.5), ("3e-1", 0.3), ("x", 0.8), ("pi", math.pi)]
)


def _combine(inner):
    arith = {"+": lambda a, b: a + b, "-": lambda a, b: a - b, "*": lambda a, b: a * b}
    logic = {
        " and ": lambda a, b: float(a != 0 and b != 0),
        " or ": lambda a, b: float(a != 0 or b != 0),
    }
    calls2 = {"max": max, "min": min, "atan2": math.atan2, "lt": lambda a, b: float(a < b)}
    calls1 = {"sin": math.sin, "abs": abs, "tanh": math.tanh, "floor": math.floor}

    def binary(ops):
        return st.tuples(inner, st.sampled_from(sorted(ops)), inner).map(
            lambda t: (f"({t[0][0]}{t[1]}{t[2][0]})", ops[t[1]](t[0][1], t[2][1]))
        )

    return st.one_of(
        binary(arith),
        binary(logic),
        inner.map(lambda a: (f"-{a[0]}", -a[1])),
        inner.map(lambda a: (f"!{a[0]}", float(a[1] == 0))),
        st.tuples(st.sampled_from(sorted(calls1)), inner).map(
            lambda t: (f"{t[0]}({t[1][0]})", float(calls1[t[0]](t[1][1])))
        ),
        st.tuples(st.sampled_from(sorted(calls2)), inner, inner).map(
            lambda t: (f"{t[0]}({t[1][0]}, {t[2][0]})", float(calls2[t[0]](t[1][1], t[2][1])))
        ),
    )


@settings(max_examples=100, deadline=None)
@given(st.recursive(_LEAVES, _combine, max_leaves=10))
def test_random_formulas_match_math_oracle(case):
    text, expected = case
    value = float(parse_expression(text)({"x": 0.8}))
    assert math.isclose(value, expected, rel_tol=1e-9, abs_tol=1e-9), (text, value, expected)
