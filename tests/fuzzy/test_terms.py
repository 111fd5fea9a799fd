"""Membership functions (``ds_jax.fuzzy.KINDS``) against fuzzylite's definitions.

Oracles:
- an independent scalar re-implementation, written here, of fuzzylite 6.0's C++
  ``Term::membership`` definitions (fuzzylite.com docs / the 6.0 sources), including
  fuzzylite's absolute 1e-6 tolerant comparisons (``Op::isEq`` and friends), so the
  comparison holds on the vertices too; tolerance 1e-12;
- pyfuzzylite 8 term objects where importable (not a CI dependency); pyfuzzylite
  compares exactly (no 1e-6 tolerance), so points within 1e-5 of a breakpoint are left
  out; tolerance 1e-9;
- hypothesis properties (range, monotonicity, NaN) and Tsukamoto inverse round trips.
"""

from __future__ import annotations

import math

import jax
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ds_jax import fuzzy
from ds_jax.fuzzy._terms import check_params

INF = math.inf
NAN = math.nan
EPS = 1e-6  # fuzzylite's fl::fuzzylite::macheps

# ---------------------------------------------------------------------------------------
# fuzzylite 6.0 re-implementation (scalar Python; one function per C++ membership)
# ---------------------------------------------------------------------------------------


def _eq(a, b):
    return a == b or abs(a - b) < EPS


def _lt(a, b):
    return not _eq(a, b) and a < b


def _le(a, b):
    return _eq(a, b) or a < b


def _gt(a, b):
    return not _eq(a, b) and a > b


def _ge(a, b):
    return _eq(a, b) or a > b


def _triangle(p, x):
    a, b, c, h = p
    if _lt(x, a) or _gt(x, c):
        return h * 0.0
    if _eq(x, b):
        return h * 1.0
    if _lt(x, b):
        return h * 1.0 if a == -INF else h * (x - a) / (b - a)
    return h * 1.0 if c == INF else h * (c - x) / (c - b)


def _trapezoid(p, x):
    a, b, c, d, h = p
    if _lt(x, a) or _gt(x, d):
        return h * 0.0
    if _lt(x, b):
        return h * 1.0 if a == -INF else h * min(1.0, (x - a) / (b - a))
    if _le(x, c):
        return h * 1.0
    if _lt(x, d):
        return h * 1.0 if d == INF else h * (d - x) / (d - c)
    return h * 1.0 if d == INF else h * 0.0


def _rectangle(p, x):
    s, e, h = p
    return h * 1.0 if _ge(x, s) and _le(x, e) else h * 0.0


def _ramp(p, x):
    s, e, h = p
    if _eq(s, e):
        return h * 0.0
    if _lt(s, e):
        if _le(x, s):
            return h * 0.0
        if _ge(x, e):
            return h * 1.0
        return h * (x - s) / (e - s)
    if _ge(x, s):
        return h * 0.0
    if _le(x, e):
        return h * 1.0
    return h * (s - x) / (s - e)


def _gaussian(p, x):
    m, s, h = p
    return h * math.exp(-(x - m) * (x - m) / (2.0 * s * s))


def _gaussian_product(p, x):
    ma, sa, mb, sb, h = p
    a = b = 1.0
    if _lt(x, ma):
        a = math.exp(-(x - ma) * (x - ma) / (2.0 * sa * sa))
    if _gt(x, mb):
        b = math.exp(-(x - mb) * (x - mb) / (2.0 * sb * sb))
    return h * a * b


def _bell(p, x):
    c, w, s, h = p
    return h / (1.0 + abs((x - c) / w) ** (2.0 * s))


def _logistic(z):
    return 1.0 / (1.0 + math.exp(z)) if z < 700 else 0.0


def _sigmoid(p, x):
    i, s, h = p
    return h * _logistic(-s * (x - i))


def _sigmoid_difference(p, x):
    left, rising, falling, right, h = p
    a = _logistic(-rising * (x - left))
    b = _logistic(-falling * (x - right))
    return h * abs(a - b)


def _sigmoid_product(p, x):
    left, rising, falling, right, h = p
    return h * _logistic(-rising * (x - left)) * _logistic(-falling * (x - right))


def _sshape01(s, e, x):
    if _le(x, s):
        return 0.0
    if _le(x, 0.5 * (s + e)):
        return 2.0 * ((x - s) / (e - s)) ** 2
    if _lt(x, e):
        return 1.0 - 2.0 * ((x - e) / (e - s)) ** 2
    return 1.0


def _zshape01(s, e, x):
    if _le(x, s):
        return 1.0
    if _le(x, 0.5 * (s + e)):
        return 1.0 - 2.0 * ((x - s) / (e - s)) ** 2
    if _lt(x, e):
        return 2.0 * ((x - e) / (e - s)) ** 2
    return 0.0


def _sshape(p, x):
    return p[2] * _sshape01(p[0], p[1], x)


def _zshape(p, x):
    return p[2] * _zshape01(p[0], p[1], x)


def _pishape(p, x):
    a, b, c, d, h = p
    return h * _sshape01(a, b, x) * _zshape01(c, d, x)


def _spike(p, x):
    c, w, h = p
    return h * math.exp(-abs(10.0 / w * (x - c)))


def _cosine(p, x):
    c, w, h = p
    if _lt(x, c - 0.5 * w) or _gt(x, c + 0.5 * w):
        return h * 0.0
    return h * 0.5 * (1.0 + math.cos(2.0 / w * math.pi * (x - c)))


def _concave(p, x):
    i, e, h = p
    if _le(i, e):
        if _lt(x, e):
            return h * (e - i) / (2.0 * e - i - x)
    elif _gt(x, e):
        return h * (i - e) / (i - 2.0 * e + x)
    return h * 1.0


def _discrete(p, x):
    # fuzzylite 6.0: bounds, std::lower_bound, tolerant hit of the lower bound, Op::scale
    h = p[-1]
    xs, ys = list(p[:-1][0::2]), list(p[:-1][1::2])
    if _le(x, xs[0]):
        return h * ys[0]
    if _ge(x, xs[-1]):
        return h * ys[-1]
    k = next(i for i, v in enumerate(xs) if not v < x)  # lower_bound
    if _eq(x, xs[k]):
        return h * ys[k]
    j = next(i for i, v in enumerate(xs) if x < v)  # upper_bound
    lo = k - 1
    return h * ((x - xs[lo]) / (xs[j] - xs[lo]) * (ys[j] - ys[lo]) + ys[lo])


def _constant(p, x):
    return p[0]


REFERENCE = {
    "Triangle": _triangle, "Trapezoid": _trapezoid, "Rectangle": _rectangle, "Ramp": _ramp,
    "Gaussian": _gaussian, "GaussianProduct": _gaussian_product, "Bell": _bell,
    "Sigmoid": _sigmoid, "SigmoidDifference": _sigmoid_difference,
    "SigmoidProduct": _sigmoid_product, "SShape": _sshape, "ZShape": _zshape,
    "PiShape": _pishape, "Spike": _spike, "Cosine": _cosine, "Concave": _concave,
    "Discrete": _discrete, "Constant": _constant,
}


def reference(kind, p, xs):
    """fuzzylite 6.0 at each x, in IEEE float64 (x/0 = inf, as in C++)."""
    f = REFERENCE[kind]
    p = [np.float64(v) for v in np.asarray(p)]
    with np.errstate(all="ignore"):
        return np.array([NAN if math.isnan(x) else f(p, np.float64(x))
                         for x in np.ravel(xs)], dtype=float)


# parameters as written in an .fll line (height optional)
CASES = {
    "Triangle": [(0, 1, 2), (-1, 0.5, 3, 0.7), (0, 0, 1), (0, 1, 1), (-INF, 0, 1),
                 (0, 1, INF)],
    "Trapezoid": [(0, 1, 2, 3), (-2, 0, 0, 2, 0.6), (0, 0, 1, 2), (0, 1, 2, 2),
                  (-INF, -INF, 0, 1), (0, 1, INF, INF)],
    "Rectangle": [(0, 1), (-1, 2, 0.4)],
    "Ramp": [(0, 1), (1, 0), (-1, 2, 0.5), (0.5, 0.5)],
    "Gaussian": [(0, 1), (1, 0.3, 0.8)],
    "GaussianProduct": [(0, 1, 1, 0.5), (1, 0.5, 0, 1), (0, 0.3, 0.5, 0.2, 0.9)],
    "Bell": [(0, 1, 2), (1, 0.5, 1.5, 0.7), (0, 2, 0.5)],
    "Sigmoid": [(0, 5), (1, -3, 0.6), (0, 0)],
    "SigmoidDifference": [(-1, 5, 5, 1), (0, 3, -2, 1, 0.7)],
    "SigmoidProduct": [(-1, 5, -5, 1), (0, 2, -3, 2, 0.8)],
    "SShape": [(0, 1), (-1, 2, 0.5), (0.5, 0.5)],
    "ZShape": [(0, 1), (-1, 2, 0.5)],
    "PiShape": [(0, 1, 2, 3), (-1, 0, 0, 1, 0.6), (0, 1, 1, 2)],
    "Spike": [(0, 1), (1, 0.5, 0.3)],
    "Cosine": [(0, 1), (1, 2, 0.5)],
    "Concave": [(0, 1), (1, 0), (0.5, 0.5), (-1, 2, 0.5)],
    "Discrete": [(0, 0, 1, 1, 2, 0), (0, 0.2, 0.5, 1, 1, 0.5, 3, 0, 0.8), (1, 0.3),
                 (2, 0, 0, 1, 1, 0.5)],  # the last is unsorted: sorted at load time
    "Constant": [(0.3,), (-2,)],
}

PARAM_CASES = [pytest.param(k, c, id=f"{k}-{i}") for k, cs in CASES.items()
               for i, c in enumerate(cs)]


def _grid(values):
    """A fixed-size grid (one shape, so eager jax ops compile once) with the vertices
    and their floating-point neighbours."""
    finite = [float(v) for v in values if math.isfinite(v)]
    extra = np.concatenate([finite, np.nextafter(finite, INF), np.nextafter(finite, -INF)])
    pad = np.full(3 * 9 - extra.size, -4.0)
    return np.concatenate([np.linspace(-4.0, 5.0, 361), extra, pad])


# the public function, jitted: one compile per (kind, len(p), x shape), far cheaper than
# eager dispatch on this 2-core CPU
_mem = jax.jit(fuzzy.membership, static_argnums=0)


def _p(kind, values):
    return check_params(kind, "t", values)


def test_cases_cover_every_kind_with_a_membership_function():
    with_mf = {k for k, v in fuzzy.KINDS.items() if v.membership is not None}
    # kinds fuzzylite 6 does not have: tests/fuzzy/test_semantics.py checks them against
    # pyfuzzylite 8 in both semantics
    assert set(CASES) == with_mf - {"Arc", "Binary", "SemiEllipse"}
    # Linear and Function need the engine's inputs
    assert {k for k, v in fuzzy.KINDS.items() if v.membership is None} == {"Linear",
                                                                              "Function"}


@pytest.mark.parametrize("kind,values", PARAM_CASES)
def test_membership_matches_fuzzylite6_definition(kind, values):
    p = _p(kind, values)
    xs = _grid(values)
    got = np.asarray(_mem(kind, p, xs))
    want = reference(kind, p, xs)
    assert got.shape == xs.shape
    err = np.abs(got - want)
    worst = int(np.argmax(err))
    assert err.max() <= 1e-12, f"x={xs[worst]!r} got {got[worst]!r} want {want[worst]!r}"


def _breakpoints(kind, p):
    p = np.asarray(p, float)
    if kind == "Discrete":
        return p[:-1][0::2]
    if kind == "Cosine":
        return np.array([p[0], p[0] - 0.5 * p[1], p[0] + 0.5 * p[1]])
    if kind in ("SShape", "ZShape"):
        return np.array([p[0], p[1], 0.5 * (p[0] + p[1])])
    if kind == "PiShape":
        return np.concatenate([p[:4], [0.5 * (p[0] + p[1]), 0.5 * (p[2] + p[3])]])
    n = len(fuzzy.KINDS[kind].params)
    return p[:n]


# pyfuzzylite 8 deliberately differs on these degenerate shapes (NaN for a Ramp with
# start == end; Concave with inflection == end is 0 right of the end), fuzzylite 6 not
PYFL_SKIP = {("Ramp", (0.5, 0.5)), ("Concave", (0.5, 0.5))}


@pytest.mark.parametrize("kind,values", PARAM_CASES)
def test_membership_matches_pyfuzzylite(kind, values):
    fl = pytest.importorskip("fuzzylite")
    if (kind, values) in PYFL_SKIP:
        pytest.skip("pyfuzzylite 8 defines this degenerate shape differently")
    p = _p(kind, values)
    cls = getattr(fl, kind)
    if kind == "Constant":
        term = cls("t", float(p[0]))
    elif kind == "Discrete":
        term = cls("t", [float(v) for v in p[:-1]], float(p[-1]))
        if list(values[:-1:2]) != sorted(values[:-1:2]):
            pytest.skip("pyfuzzylite needs sorted Discrete pairs")
    else:
        term = cls("t", *[float(v) for v in p])
    xs = _grid(values)
    bp = _breakpoints(kind, p)
    bp = bp[np.isfinite(bp)]
    keep = np.ones(xs.shape, bool)
    if bp.size:
        keep = np.min(np.abs(xs[:, None] - bp[None, :]), axis=1) > 1e-5
    got = np.asarray(_mem(kind, p, xs))[keep]
    want = np.broadcast_to(np.asarray(term.membership(xs), float), xs.shape)[keep]
    xs = xs[keep]
    err = np.abs(got - want)
    worst = int(np.argmax(err))
    assert err.max() <= 1e-9, f"x={xs[worst]!r} got {got[worst]!r} want {want[worst]!r}"


def test_membership_broadcasts_over_any_shape():
    p = _p("Triangle", (0, 1, 2))
    x = np.linspace(-1, 3, 12).reshape(3, 4)
    got = np.asarray(_mem("Triangle", p, x))
    assert got.shape == (3, 4)
    np.testing.assert_allclose(got.ravel(), reference("Triangle", p, x.ravel()), atol=1e-15)


def test_constant_ignores_nan_input_like_fuzzylite():
    assert float(fuzzy.membership("Constant", _p("Constant", (0.3,)), NAN)) == 0.3


@pytest.mark.parametrize("kind,values", [("Gaussian", (0, 0)), ("Spike", (0, 0)),
                                         ("Bell", (0, 0, 2)),
                                         ("GaussianProduct", (0, 0, 1, 1))])
def test_zero_width_terms_are_zero_away_from_centre(kind, values):
    x = np.array([-1.0, -0.5, 2.5])
    want = reference(kind, _p(kind, values), x)
    # left of the centre every one of them is exp(-inf) = 0 (GaussianProduct's right
    # half has sd 1 here, so only its left side is degenerate)
    np.testing.assert_array_equal(want[:2], 0.0)
    np.testing.assert_array_equal(np.asarray(fuzzy.membership(kind, _p(kind, values), x)),
                                  want)


def test_bell_negative_slope_at_centre():
    p = _p("Bell", (0, 1, -1))
    assert reference("Bell", p, [0.0])[0] == 0.0
    assert float(fuzzy.membership("Bell", p, 0.0)) == 0.0


# ---------------------------------------------------------------------------------------
# check_params
# ---------------------------------------------------------------------------------------


def test_check_params_appends_default_height_and_sorts_discrete():
    np.testing.assert_array_equal(_p("Triangle", (0, 1, 2)), [0, 1, 2, 1.0])
    np.testing.assert_array_equal(_p("Triangle", (0, 1, 2, 0.5)), [0, 1, 2, 0.5])
    np.testing.assert_array_equal(_p("Constant", (3,)), [3.0])
    np.testing.assert_array_equal(_p("Discrete", (2, 0, 0, 1, 1, 0.5)),
                                  [0, 1, 1, 0.5, 2, 0, 1.0])
    np.testing.assert_array_equal(_p("Discrete", (2, 0, 0, 1, 0.7)), [0, 1, 2, 0, 0.7])


def test_check_params_order_error_names_the_term():
    with pytest.raises(ValueError, match=r"'peak'.*Triangle.*vertexA <= vertexB"):
        check_params("Triangle", "peak", [2, 1, 3])
    with pytest.raises(ValueError, match=r"'tz'.*vertexC <= vertexD"):
        check_params("Trapezoid", "tz", [0, 1, 3, 2])
    with pytest.raises(ValueError, match=r"'r'.*start <= end"):
        check_params("Rectangle", "r", [1, 0])


@pytest.mark.parametrize("kind,values,expect", [
    ("Triangle", [0, 1], r"'t' \(Triangle\) expects 3 or 4 \(with height\)"),
    ("Triangle", [0, 1, 2, 3, 4], r"expects 3 or 4 .*got 5"),
    ("Gaussian", [0], r"expects 2 or 3"),
    ("Constant", [1, 2], r"'t' \(Constant\) expects 1 parameters"),
    ("Discrete", [1], r"'t' \(Discrete\) needs at least one x y pair"),
])
def test_check_params_wrong_count(kind, values, expect):
    with pytest.raises(ValueError, match=expect):
        check_params(kind, "t", values)


def test_unknown_kind_lists_the_known_ones():
    with pytest.raises(ValueError, match=r"unknown term kind 'Triangel'.*Triangle"):
        check_params("Triangel", "t", [0, 1, 2])
    with pytest.raises(ValueError, match="need the engine"):
        fuzzy.membership("Linear", np.array([1.0]), 0.5)


# ---------------------------------------------------------------------------------------
# hypothesis properties
# ---------------------------------------------------------------------------------------


_coord = st.floats(-10, 10, allow_nan=False, allow_infinity=False)
_width = st.floats(0.01, 5.0)
_height = st.floats(0.1, 1.5)
_slope = st.floats(-20.0, 20.0)


_distinct2 = st.tuples(_coord, _coord).filter(lambda t: abs(t[0] - t[1]) > 1e-5)


def _sorted(n):
    return st.lists(_coord, min_size=n, max_size=n).map(sorted)


def _discrete_values(draw):
    xs = draw(st.lists(_coord, min_size=2, max_size=5, unique=True).map(sorted))
    ys = draw(st.lists(st.floats(0, 1), min_size=len(xs), max_size=len(xs)))
    return [v for xy in zip(xs, ys) for v in xy]


@st.composite
def shaped_terms(draw, kinds=None):
    kind = draw(st.sampled_from(kinds or sorted(SHAPED)))
    if kind == "Discrete":
        values = _discrete_values(draw)
    else:
        values = draw(SHAPED[kind])
    h = draw(_height)
    return kind, check_params(kind, "t", list(values) + [h]), h


SHAPED = {
    "Triangle": _sorted(3), "Trapezoid": _sorted(4), "Rectangle": _sorted(2),
    "Ramp": _distinct2, "Gaussian": st.tuples(_coord, _width),
    "GaussianProduct": st.tuples(_coord, _width, _coord, _width),
    "Bell": st.tuples(_coord, _width, st.floats(0.1, 5.0)),
    "Sigmoid": st.tuples(_coord, _slope),
    "SigmoidDifference": st.tuples(_coord, _slope, _slope, _coord),
    "SigmoidProduct": st.tuples(_coord, _slope, _slope, _coord),
    "SShape": _sorted(2), "ZShape": _sorted(2), "PiShape": _sorted(4),
    "Spike": st.tuples(_coord, _width), "Cosine": st.tuples(_coord, _width),
    # inflection == end within 1e-6 is fuzzylite's tolerant "increasing" case with a
    # (tiny) negative value left of the end
    "Concave": _distinct2, "Discrete": None,
}

_xs = st.lists(st.floats(-20, 20, allow_nan=False), min_size=32, max_size=32).map(np.array)

_SETTINGS = settings(max_examples=150, deadline=None, derandomize=True,
                     suppress_health_check=[HealthCheck.too_slow])


def _away(kind, p, xs, band=2e-6):
    """Mask of the xs farther than ``band`` from every breakpoint: inside fuzzylite's 1e-6
    tolerance bands its own (reproduced) memberships may step slightly outside [0, h]
    (e.g. Triangle 0 1e-6 1 at x = -5e-7 is -0.5 in fuzzylite 6 too)."""
    bp = _breakpoints(kind, p)
    return np.min(np.abs(xs[:, None] - bp[None, :]), axis=1) > band


@_SETTINGS
@given(shaped_terms(), _xs)
def test_membership_is_finite_and_within_height(term, xs):
    kind, p, h = term
    mu = np.asarray(_mem(kind, p, xs))[_away(kind, p, xs)]
    assert np.all(np.isfinite(mu)), (kind, p, xs)
    assert np.all(mu >= 0.0) and np.all(mu <= h * (1 + 1e-12)), (kind, p, mu.min(), mu.max())


@_SETTINGS
@given(shaped_terms(), _xs)
def test_nan_input_gives_nan(term, xs):
    kind, p, _ = term
    xs = xs.copy()
    xs[::3] = NAN
    mu = np.asarray(_mem(kind, p, xs))
    assert np.all(np.isnan(mu[::3]))
    assert not np.any(np.isnan(np.delete(mu, np.s_[::3])))


def _edge(lo, hi, n=33):
    return np.linspace(lo, hi, n)


@_SETTINGS
@given(shaped_terms(["Triangle", "Trapezoid"]))
def test_triangle_trapezoid_edges_are_monotone(term):
    kind, p, _ = term
    if kind == "Triangle":
        rise, fall = (p[0], p[1]), (p[1], p[2])
    else:
        rise, fall = (p[0], p[1]), (p[2], p[3])
    up = np.asarray(_mem(kind, p, _edge(*rise)))
    down = np.asarray(_mem(kind, p, _edge(*fall)))
    assert np.all(np.diff(up) >= -1e-12), (p, up)
    assert np.all(np.diff(down) <= 1e-12), (p, down)


@_SETTINGS
@given(shaped_terms(["Ramp", "SShape", "ZShape", "Sigmoid", "Concave"]), _xs)
def test_shoulders_are_monotone(term, xs):
    kind, p, _ = term
    xs = np.sort(xs)
    mu = np.asarray(_mem(kind, p, xs))[_away(kind, p, xs)]
    increasing = {"Ramp": p[0] < p[1], "SShape": True, "ZShape": False,
                  "Sigmoid": p[1] >= 0, "Concave": p[0] <= p[1]}[kind]
    d = np.diff(mu) if increasing else -np.diff(mu)
    assert np.all(d >= -1e-12), (kind, p, xs, mu)


# ---------------------------------------------------------------------------------------
# Tsukamoto inverses
# ---------------------------------------------------------------------------------------

MONOTONIC = [("Ramp", (0.2, 0.9)), ("Ramp", (0.9, 0.2)), ("Sigmoid", (0.5, 12.0)),
             ("Sigmoid", (0.5, -7.0)), ("SShape", (0.1, 0.8)), ("ZShape", (0.1, 0.8)),
             ("Concave", (0.3, 0.7)), ("Concave", (0.7, 0.3))]
W = np.linspace(0.01, 0.99, 99)


def _inv(kind, p, w):
    return np.asarray(jax.jit(fuzzy.KINDS[kind].tsukamoto)(p, w, 0.0, 1.0))


def test_tsukamoto_kinds():
    assert {k for k, v in fuzzy.KINDS.items() if v.tsukamoto is not None} == {
        "Ramp", "Sigmoid", "SShape", "ZShape", "Concave", "Arc"}


@pytest.mark.parametrize("kind,values", MONOTONIC)
def test_tsukamoto_inverse_round_trip(kind, values):
    p = _p(kind, values)
    z = _inv(kind, p, W)
    assert np.all(np.isfinite(z))
    back = np.asarray(_mem(kind, p, z))
    np.testing.assert_allclose(back, W, rtol=0, atol=1e-9)


@pytest.mark.parametrize("kind,values", MONOTONIC)
def test_tsukamoto_inverse_matches_pyfuzzylite(kind, values):
    fl = pytest.importorskip("fuzzylite")
    p = _p(kind, values)
    z = _inv(kind, p, W)
    want = getattr(fl, kind)("t", *values).tsukamoto(W)
    np.testing.assert_allclose(z, want, rtol=0, atol=1e-9)


@pytest.mark.parametrize("kind,values", MONOTONIC[::2])
def test_tsukamoto_inverse_round_trip_with_height(kind, values):
    h = 0.5
    p = _p(kind, list(values) + [h])
    w = W[W < h]
    z = _inv(kind, p, w)
    np.testing.assert_allclose(np.asarray(_mem(kind, p, z)), w, atol=1e-9)
