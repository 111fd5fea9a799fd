"""Inference engine: transformations, gradients, defuzzifiers, norms and fuzzylite semantics.

Oracles (per section): jit vs the eager step; vmap vs Python loops; ``jax.jacrev`` vs
central differences; an independent numpy implementation, written here, of fuzzylite 6's
defuzzifiers, norms and hedges; pyfuzzylite 8 (importorskip, not a CI dependency) on
the same engine text; scipy.integrate.quad for the exact centroid; hand-derived values
for the rule-firing semantics.

Compiles are the cost on a 2-core CPU, so every engine below is compiled once (module
cache) and most properties are read off a few shared multi-output engines.
"""

from __future__ import annotations

import functools
import itertools
import logging
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ds_jax import fuzzy
from ds_jax.fuzzy import _api, _engine, thesis

from ..conftest import data_path

NAN = math.nan
EPS = 1e-6  # fuzzylite's tolerance


def _eq(a, b):
    return a == b or abs(a - b) < EPS


def _le(a, b):
    return _eq(a, b) or a < b


def _lt(a, b):
    return not _eq(a, b) and a < b


def _gt(a, b):
    return not _eq(a, b) and a > b


def _ge(a, b):
    return _eq(a, b) or a > b


@functools.cache
def example(rel):
    """An example engine of fuzzylite 6.0 (skips when ../shared/data is missing)."""
    return fuzzy.load_fll(data_path("fuzzylite", "fuzzylite-6.0", rel))


@functools.cache
def inline(text):
    return fuzzy.load_fll(text)


def _ranges(eng):
    r = np.array([np.asarray(v.range, float) for v in eng.params.inputs])
    return r[:, 0], r[:, 1]


def _inputs(eng, n, seed=0, margin=0.02):
    lo, hi = _ranges(eng)
    u = np.random.default_rng(seed).uniform(margin, 1 - margin, (n, lo.size))
    return lo + u * (hi - lo)


def _pyfl_outputs(text, columns, x):
    """pyfuzzylite 8 outputs (N, len(columns)) for FLL ``text`` at inputs x (N, n_in)."""
    fl = pytest.importorskip("fuzzylite")
    eng = fl.FllImporter().from_string(text)
    for j, v in enumerate(eng.input_variables):
        v.value = x[:, j]
    eng.process()
    return np.stack([np.broadcast_to(np.asarray(eng.output_variable(c).value, float),
                                     (x.shape[0],)) for c in columns], axis=1)


# ---------------------------------------------------------------------------------------
# jit == eager, vmap == loop, no retrace
# ---------------------------------------------------------------------------------------

THREE = {"mamdani": "mamdani/SimpleDimmer.fll", "tipper": "mamdani/matlab/tipper.fll",
         "hybrid": "hybrid/tipper.fll"}


@pytest.mark.parametrize("which", list(THREE))
def test_jit_equals_eager_step(which):
    eng = example(THREE[which])
    params = fuzzy.cast_params(eng.params, jnp.float64)
    f = fuzzy.make_inference(eng)
    for x in _inputs(eng, 3, seed=1):
        y_jit = np.asarray(f(params, x))
        with jax.disable_jit():
            state = fuzzy.init_state(eng)
            new_state, y_eager = _engine.step(eng.structure, params, state, jnp.asarray(x))
        assert y_jit.shape == (len(eng.output_names),)
        np.testing.assert_allclose(y_jit, np.asarray(y_eager), rtol=0, atol=1e-12)
        np.testing.assert_array_equal(np.asarray(new_state.value), np.asarray(y_eager))
        assert np.all(np.isfinite(y_jit))


def _shift(eng, params, k):
    """A valid perturbation of ``params``: shape parameters shifted by k * 2% of their
    variable's range (order kept, heights untouched), rule weights scaled."""
    S = eng.structure

    def terms(var, vp):
        lo, hi = np.asarray(vp.range, float)
        out = []
        for term, p in zip(var.terms, vp.terms):
            p = np.array(p, float)
            n = p.size - 1 if fuzzy.KINDS[term.kind].has_height else p.size
            p[:n] += 0.02 * (hi - lo) * k
            out.append(p)
        return tuple(out)

    inputs = tuple(fuzzy.VariableParams(vp.range, terms(v, vp))
                   for v, vp in zip(S.inputs, params.inputs))
    outputs = tuple(fuzzy.OutputParams(vp.range, vp.default, terms(v, vp))
                    for v, vp in zip(S.outputs, params.outputs))
    weights = tuple(np.asarray(w, float) * (1 - 0.1 * k) for w in params.weights)
    return fuzzy.EngineParams(inputs, outputs, weights)


@pytest.fixture(scope="module")
def dimmer():
    eng = example(THREE["mamdani"])
    return eng, fuzzy.cast_params(eng.params, jnp.float64), _inputs(eng, 6, seed=2)


@pytest.fixture(scope="module")
def hybrid():
    eng = example(THREE["hybrid"])
    return eng, fuzzy.cast_params(eng.params, jnp.float64), _inputs(eng, 6, seed=2)


def test_vmap_over_inputs_equals_loop(dimmer):
    eng, params, xs = dimmer
    f = fuzzy.make_inference(eng)
    batched = np.asarray(jax.vmap(f, (None, 0))(params, xs))
    loop = np.stack([np.asarray(f(params, x)) for x in xs])
    assert batched.shape == (len(xs), 1)
    np.testing.assert_allclose(batched, loop, rtol=0, atol=1e-12)
    # evaluate is the same computation
    np.testing.assert_allclose(fuzzy.evaluate(eng, xs), loop, rtol=0, atol=1e-12)


def test_vmap_over_parameter_sets_equals_loop(dimmer):
    eng, params, xs = dimmer
    sets = [_shift(eng, params, k) for k in range(4)]
    stacked = jax.tree.map(lambda *a: jnp.stack(a), *sets)
    f = fuzzy.make_inference(eng)
    swept = np.asarray(jax.vmap(jax.vmap(f, (None, 0)), (0, None))(stacked, xs))
    loop = np.stack([fuzzy.evaluate(eng, xs, params=p) for p in sets])
    assert swept.shape == (4, len(xs), 1)
    np.testing.assert_allclose(swept, loop, rtol=0, atol=1e-12)
    assert np.ptp(loop, axis=0).max() > 1e-3  # the perturbations do change the outputs


def test_second_evaluate_does_not_compile(dimmer, caplog):
    eng, params, xs = dimmer
    fuzzy.evaluate(eng, xs)
    fn = _api._batched(eng.structure, eng.sequential)
    size = fn._cache_size()
    hits = _api._batched.cache_info().hits
    other = _inputs(eng, len(xs), seed=99)
    with caplog.at_level(logging.WARNING), jax.log_compiles():
        jax.jit(lambda v: v * 3.0)(jnp.ones(2))  # positive control: this one compiles
        control = [r for r in caplog.records if "Compiling" in r.getMessage()]
        caplog.clear()
        y1 = fuzzy.evaluate(eng, other)
        y2 = fuzzy.evaluate(eng, other, params=_shift(eng, params, 2))
        y3 = fuzzy.evaluate(eng, {n: other[:, j] for j, n in enumerate(eng.input_names)})
    compiles = [r.getMessage() for r in caplog.records if "Compiling" in r.getMessage()]
    assert control, "jax.log_compiles did not log; the check below would be vacuous"
    assert compiles == []
    assert fn._cache_size() == size
    assert _api._batched.cache_info().hits >= hits + 3
    assert not np.array_equal(y1, y2)
    np.testing.assert_array_equal(y1, y3)


# ---------------------------------------------------------------------------------------
# gradients vs central differences
# ---------------------------------------------------------------------------------------


def _get(tree, path):
    for k in path:
        tree = getattr(tree, k) if isinstance(k, str) else tree[k]
    return tree


def _set(tree, path, value):
    if not path:
        return value
    k, rest = path[0], path[1:]
    if isinstance(k, str):
        return tree._replace(**{k: _set(getattr(tree, k), rest, value)})
    if isinstance(tree, tuple):
        return tree[:k] + (_set(tree[k], rest, value),) + tree[k + 1:]
    arr = jnp.asarray(tree)
    return arr.at[k].set(_set(arr[k], rest, value))


# hybrid/tipper: outputs (mTip, tsTip). One compiled gradient serves every case: the
# scalar is mTip + tsTip, and each parameter below feeds the output named with it
# (input terms feed both).
GRAD_CASES = [
    ("input Triangle vertexB (service is good; both outputs)", ("inputs", 0, "terms", 1, 1)),
    ("input Trapezoid vertexB (food is delicious; both)", ("inputs", 1, "terms", 1, 1)),
    ("output Triangle vertexB under Centroid (mTip)", ("outputs", 0, "terms", 1, 1)),
    ("output Triangle vertexA under Centroid (mTip)", ("outputs", 0, "terms", 2, 0)),
    ("rule weight (mTip)", ("weights", 0, 2)),
    ("rule weight (tsTip)", ("weights", 1, 2)),
    ("TSK Constant (tsTip)", ("outputs", 1, "terms", 2, 0)),
]
# away from kinks: no clipping level equals a grid membership, no vertex on the grid
GRAD_POINTS = np.array([[6.13, 5.87], [3.71, 4.23]])


def _both(f):
    return lambda p, x: jnp.sum(f(p, x))


@pytest.fixture(scope="module")
def grads(hybrid):
    eng, params, _ = hybrid
    g = jax.jit(jax.grad(_both(fuzzy.make_inference(eng))))
    return [g(params, jnp.asarray(x)) for x in GRAD_POINTS]


@pytest.mark.parametrize("what,path", GRAD_CASES, ids=[c[0] for c in GRAD_CASES])
@pytest.mark.parametrize("point", range(len(GRAD_POINTS)))
def test_grad_matches_central_differences(hybrid, grads, what, path, point):
    eng, params, _ = hybrid
    f = _both(fuzzy.make_inference(eng))
    x = jnp.asarray(GRAD_POINTS[point])
    g = float(_get(grads[point], path))
    p0 = float(_get(params, path))

    def at(v):
        return float(f(_set(params, path, v), x))

    h = 1e-6
    mid, up, down = at(p0), at(p0 + h), at(p0 - h)
    fwd, bwd = (up - mid) / h, (mid - down) / h
    assert abs(fwd - bwd) <= 1e-4 * max(1.0, abs(fwd)), f"{what}: kink near the point"
    assert abs(g) > 1e-4, f"{what}: derivative {g} is too small to be meaningful"
    np.testing.assert_allclose(g, (up - down) / (2 * h), rtol=1e-5)


def test_grad_of_tsk_constant_is_normalised_weight(grads):
    # WeightedAverage: d tsTip / d c_k = (sum of the degrees of the rules onto term k) /
    # (sum of all degrees); rules (AlgebraicSum 'or', AlgebraicProduct 'and', weights
    # 1, 1, 0.5, 1) at service = 6.13, food = 5.87
    good, excellent = (7.5 - 6.13) / 2.5, (6.13 - 5) / 2.5
    rancid, delicious = (7.5 - 5.87) / 5, (5.87 - 2.5) / 5
    deg = {"cheap": rancid, "average": good,
           "generous": 0.5 * (excellent + delicious - excellent * delicious)
           + excellent * delicious}
    total = sum(deg.values())
    terms = grads[0].outputs[1].terms
    got = [float(terms[k][0]) for k in range(3)]
    np.testing.assert_allclose(got, [d / total for d in deg.values()], rtol=1e-12)


# ---------------------------------------------------------------------------------------
# integral defuzzifiers without an .fld reference
# ---------------------------------------------------------------------------------------

DEFUZZ = ["Bisector", "SmallestOfMaximum", "LargestOfMaximum", "MeanOfMaximum"]
RES = 200
DIMMER_IN = """InputVariable: x
  range: 0 1
  term: low Triangle -1 0 1
  term: high Triangle 0 1 2
InputVariable: z
  range: 0 1
  term: low Triangle -1 0 1
  term: high Triangle 0 1 2
"""
D_TERMS = {"L": (0.0, 0.2, 0.4), "M": (0.3, 0.45, 0.55, 0.7), "H": (0.6, 0.8, 1.0)}


def _term_lines(terms):
    kinds = {3: "Triangle", 4: "Trapezoid"}
    return "".join(f"  term: {n} {kinds[len(v)]} {' '.join(map(str, v))}\n"
                   for n, v in terms.items())


def _defuzz_text():
    t = "Engine: defuzzifiers\n" + DIMMER_IN
    for d in DEFUZZ:
        t += (f"OutputVariable: {d}\n  range: 0 1\n  aggregation: Maximum\n"
              f"  defuzzifier: {d} {RES}\n  default: nan\n" + _term_lines(D_TERMS))

    def cons(term):
        return " and ".join(f"{d} is {term}" for d in DEFUZZ)

    t += ("RuleBlock: rules\n  conjunction: Minimum\n  disjunction: none\n"
          "  implication: Minimum\n  activation: General\n"
          f"  rule: if x is low then {cons('L')}\n"
          f"  rule: if z is high then {cons('H')}\n"
          f"  rule: if x is high and z is low then {cons('M')}\n")
    return t


def _np_term(v, t):
    """Triangle / Trapezoid by interpolation (exact away from the vertices)."""
    ys = [0.0, 1.0, 0.0] if len(v) == 3 else [0.0, 1.0, 1.0, 0.0]
    return np.interp(t, v, ys)


def _np_defuzz_aggregate(x, z, t):
    w = {"L": 1 - x, "H": z, "M": min(x, 1 - z)}
    return np.max([np.minimum(_np_term(D_TERMS[k], t), w[k]) for k in w], axis=0), w


def fl6_bisector(mu, lo, hi):
    res = mu.size
    dx = (hi - lo) / res
    left = right = 0
    la = ra = 0.0
    xl, xr = lo, hi
    for _ in range(res):
        if _le(la, ra):
            xl = lo + (left + 0.5) * dx
            la += mu[left]
            left += 1
        else:
            xr = hi - (right + 0.5) * dx
            ra += mu[res - 1 - right]
            right += 1
    return (la * xr + ra * xl) / (la + ra)


def fl6_maximum(name, mu, lo, hi):
    res = mu.size
    dx = (hi - lo) / res
    ymax, xsm, xlg, same = -1.0, lo, hi, False
    for i in range(res):
        x, y = lo + (i + 0.5) * dx, mu[i]
        if name == "SmallestOfMaximum":
            if _gt(y, ymax):
                ymax, xsm = y, x
        elif name == "LargestOfMaximum":
            if _ge(y, ymax):
                ymax, xlg = y, x
        elif _gt(y, ymax):
            ymax, xsm, xlg, same = y, x, x, True
        elif same and _eq(y, ymax):
            xlg = x
        elif _lt(y, ymax):
            same = False
    return {"SmallestOfMaximum": xsm, "LargestOfMaximum": xlg}.get(name, 0.5 * (xsm + xlg))


def fl6_defuzzify(name, mu, lo, hi):
    return fl6_bisector(mu, lo, hi) if name == "Bisector" else fl6_maximum(name, mu, lo, hi)


@pytest.fixture(scope="module")
def defuzz():
    text = _defuzz_text()
    eng = inline(text)
    xs = np.random.default_rng(3).uniform(0.05, 0.95, (24, 2))
    xs[0] = [0.3, 0.7]  # two separate plateaus of equal height (L and H at 0.7)
    xs[1] = [0.6, 0.2]  # M alone on top, wide plateau
    return text, eng, xs, fuzzy.evaluate(eng, xs)


@pytest.mark.parametrize("name", DEFUZZ)
def test_defuzzifier_matches_numpy_fuzzylite6(defuzz, name):
    _, eng, xs, got = defuzz
    t = (np.arange(RES) + 0.5) / RES
    want = np.array([fl6_defuzzify(name, _np_defuzz_aggregate(x, z, t)[0], 0.0, 1.0)
                     for x, z in xs])
    np.testing.assert_allclose(got[:, eng.output_index(name)], want, rtol=0, atol=1e-9)


def test_mean_of_maximum_takes_the_first_plateau(defuzz):
    # fuzzylite 6: the midpoint of the first plateau of the maximum, not the mean of all
    # maximal points (pyfuzzylite 8 averages them: 0.5 here)
    _, eng, _, got = defuzz
    mom = got[0, eng.output_index("MeanOfMaximum")]
    # L = Triangle 0 .2 .4 clipped at 0.7: plateau [0.14, 0.26] -> grid midpoints
    np.testing.assert_allclose(mom, 0.2, atol=1.0 / RES)
    assert got[0, eng.output_index("SmallestOfMaximum")] < 0.15
    assert got[0, eng.output_index("LargestOfMaximum")] > 0.85


@pytest.mark.parametrize("name", DEFUZZ)
def test_defuzzifier_matches_pyfuzzylite(defuzz, name):
    text, eng, xs, got = defuzz
    want = _pyfl_outputs(text, [name], xs)[:, 0]
    # rows whose two highest activations tie: pyfuzzylite 8 averages all maxima
    w = np.array([sorted(_np_defuzz_aggregate(x, z, 0.0)[1].values()) for x, z in xs])
    keep = w[:, -1] - w[:, -2] > 1e-3
    assert keep.sum() >= 20
    g = got[keep, eng.output_index(name)]
    if name == "Bisector":
        # pyfuzzylite 8 returns the grid midpoint where the normalised cumulative area is
        # nearest 0.5; fuzzylite 6 interpolates between its last left and right
        # midpoints ((la*xr + ra*xl)/(la+ra)): both lie within one grid step dx
        np.testing.assert_allclose(g, want[keep], rtol=0, atol=1.0 / RES)
    else:
        np.testing.assert_allclose(g, want[keep], rtol=0, atol=1e-9)


# ---------------------------------------------------------------------------------------
# ExactCentroid
# ---------------------------------------------------------------------------------------

E_TERMS = {"A": (0.0, 0.3, 0.6), "B": (0.2, 0.45, 0.6, 0.9), "C": (0.5, 0.8, 1.0),
           "D": (0.75, 0.9, 1.0, 1.0)}
E_IMPL = {"yMin": "Minimum", "yProd": "AlgebraicProduct"}


def _exact_text():
    t = "Engine: exact\n" + DIMMER_IN
    for o in E_IMPL:
        t += (f"OutputVariable: {o}\n  range: 0 1\n  aggregation: Maximum\n"
              "  defuzzifier: Centroid 100\n  default: nan\n" + _term_lines(E_TERMS))
    for o, imp in E_IMPL.items():
        t += (f"RuleBlock: {o}\n  conjunction: Minimum\n  disjunction: Maximum\n"
              f"  implication: {imp}\n  activation: General\n"
              f"  rule: if x is low then {o} is A\n"
              f"  rule: if z is high then {o} is C\n"
              f"  rule: if x is high and z is low then {o} is B\n"
              f"  rule: if x is high or z is high then {o} is D with 0.6\n"
              f"  rule: if z is low then {o} is A with 0.5\n")
    return t


def _exact_weights(x, z):
    return {"A": max(1 - x, 0.5 * (1 - z)), "B": min(x, 1 - z), "C": z,
            "D": 0.6 * max(x, z)}


def _exact_aggregate(x, z, impl):
    w = _exact_weights(x, z)
    op = np.minimum if impl == "Minimum" else np.multiply

    def g(k, t):
        return float(op(_np_term(E_TERMS[k], t), w[k]))

    def f(t):
        return max(g(k, t) for k in w)

    # every kink of f: the vertices, the clipping crossings and the crossings of two
    # implied terms (f is linear between these, so quad is exact there)
    pts = {0.0, 1.0} | {v for vs in E_TERMS.values() for v in vs}
    if impl == "Minimum":
        for k, v in E_TERMS.items():
            ys = [0.0, 1.0, 0.0] if len(v) == 3 else [0.0, 1.0, 1.0, 0.0]
            for t0, t1, y0, y1 in zip(v[:-1], v[1:], ys[:-1], ys[1:]):
                if y0 != y1 and min(y0, y1) < w[k] < max(y0, y1):
                    pts.add(t0 + (w[k] - y0) * (t1 - t0) / (y1 - y0))
    knots = sorted(pts)
    for t0, t1 in itertools.pairwise(knots):
        for k in w:
            for m in w:
                d0, d1 = g(k, t0) - g(m, t0), g(k, t1) - g(m, t1)
                if k < m and d0 * d1 < 0:
                    pts.add(t0 + d0 / (d0 - d1) * (t1 - t0))
    return f, sorted(p for p in pts if 0.0 < p < 1.0)


@pytest.fixture(scope="module")
def exact():
    eng = inline(_exact_text())
    xs = np.random.default_rng(4).uniform(0.05, 0.95, (6, 2))
    got = fuzzy.evaluate(eng.with_defuzzifier("ExactCentroid"), xs)
    return eng, xs, got


def test_exact_centroid_works_with_rank_promotion_raise():
    eng = inline(_exact_text()).with_defuzzifier("ExactCentroid")
    assert jax.config.jax_numpy_rank_promotion == "raise"
    y = fuzzy.evaluate(eng, np.array([[0.3, 0.6]]))
    assert np.all(np.isfinite(y))


def test_exact_centroid_matches_fine_centroid(exact):
    eng, xs, got = exact
    fine = fuzzy.evaluate(eng.with_defuzzifier("Centroid", resolution=200000), xs)
    np.testing.assert_allclose(got, fine, rtol=0, atol=1e-8)


def test_exact_centroid_matches_quad(exact):
    from scipy.integrate import quad

    eng, xs, got = exact
    for o, impl in E_IMPL.items():
        for row, (x, z) in enumerate(xs):
            f, knots = _exact_aggregate(x, z, impl)
            kw = {"points": knots, "limit": 500, "epsabs": 1e-14, "epsrel": 1e-13}
            area = quad(f, 0.0, 1.0, **kw)[0]
            moment = quad(lambda t, f=f: t * f(t), 0.0, 1.0, **kw)[0]
            assert abs(got[row, eng.output_index(o)] - moment / area) <= 1e-9, (o, x, z)


def test_exact_centroid_refuses_unsupported_outputs():
    gauss = inline("""Engine: g
InputVariable: x
  range: 0 1
  term: a Triangle 0 0.5 1
OutputVariable: y
  range: 0 1
  aggregation: Maximum
  defuzzifier: Centroid 100
  term: t Triangle 0 0.5 1
  term: g Gaussian 0.5 0.1
RuleBlock: r
  implication: Minimum
  rule: if x is a then y is g
""")
    with pytest.raises(ValueError, match=r"ExactCentroid.*'y'.*\['g'\].*not piecewise linear"):
        gauss.with_defuzzifier("ExactCentroid")
    eng = inline(_exact_text())
    with pytest.raises(ValueError, match="aggregation AlgebraicSum is not Maximum"):
        eng.with_operators(aggregation="AlgebraicSum").with_defuzzifier("ExactCentroid")
    with pytest.raises(ValueError, match="implication"):
        eng.with_operators(implication="BoundedDifference").with_defuzzifier("ExactCentroid")
    with pytest.raises(ValueError, match="unknown defuzzifier 'Exact'"):
        eng.with_defuzzifier("Exact")
    with pytest.raises(ValueError, match="resolution must be an int"):
        eng.with_defuzzifier("Centroid", resolution=0)


# ---------------------------------------------------------------------------------------
# T-norms, S-norms and hedges
# ---------------------------------------------------------------------------------------


def _fl6_tnorm(name, a, b):
    if name == "Minimum":
        return min(a, b)
    if name == "AlgebraicProduct":
        return a * b
    if name == "BoundedDifference":
        return max(0.0, a + b - 1.0)
    if name == "DrasticProduct":
        return min(a, b) if _eq(max(a, b), 1.0) else 0.0
    if name == "EinsteinProduct":
        return (a * b) / (2.0 - (a + b - a * b))
    if name == "HamacherProduct":
        return 0.0 if _eq(a + b, 0.0) else (a * b) / (a + b - a * b)
    if name == "NilpotentMinimum":
        return min(a, b) if _gt(a + b, 1.0) else 0.0
    raise KeyError(name)


def _fl6_snorm(name, a, b):
    if name == "Maximum":
        return max(a, b)
    if name == "AlgebraicSum":
        return a + b - a * b
    if name == "BoundedSum":
        return min(1.0, a + b)
    if name == "DrasticSum":
        return max(a, b) if _eq(min(a, b), 0.0) else 1.0
    if name == "EinsteinSum":
        return (a + b) / (1.0 + a * b)
    if name == "HamacherSum":
        return 1.0 if _eq(a * b, 1.0) else (a + b - 2.0 * a * b) / (1.0 - a * b)
    if name == "NilpotentMaximum":
        return max(a, b) if _lt(a + b, 1.0) else 1.0
    if name == "NormalizedSum":  # fuzzylite 6.0 NormalizedSum.cpp
        return (a + b) / max(1.0, a + b)
    if name == "UnboundedSum":
        return a + b
    raise KeyError(name)


def _fl6_hedge(name, x):
    return {"not": 1.0 - x, "very": x * x, "somewhat": math.sqrt(x),
            "seldom": math.sqrt(0.5 * x) if _le(x, 0.5) else 1.0 - math.sqrt(0.5 * (1.0 - x)),
            "extremely": 2.0 * x * x if _le(x, 0.5) else 1.0 - 2.0 * (1.0 - x) * (1.0 - x),
            "any": 1.0}[name]


def _norm_params(table, kind):
    return list(table)


G = np.linspace(0.0, 1.0, 21)
A, B = np.meshgrid(G, G, indexing="ij")


@pytest.mark.parametrize("name", _norm_params(fuzzy.TNORMS, "t"))
def test_tnorm_formula(name):
    got = np.asarray(fuzzy.TNORMS[name](jnp.asarray(A), jnp.asarray(B)))
    want = np.vectorize(functools.partial(_fl6_tnorm, name))(A, B)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", _norm_params(fuzzy.SNORMS, "s"))
def test_snorm_formula(name):
    got = np.asarray(fuzzy.SNORMS[name](jnp.asarray(A), jnp.asarray(B)))
    want = np.vectorize(functools.partial(_fl6_snorm, name))(A, B)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", list(fuzzy.TNORMS))
def test_tnorm_identity_and_commutativity(name):
    t = fuzzy.TNORMS[name]
    g = jnp.asarray(G)
    np.testing.assert_allclose(np.asarray(t(g, jnp.ones_like(g))), G, atol=1e-12)
    np.testing.assert_allclose(np.asarray(t(jnp.zeros_like(g), g)), 0.0, atol=1e-12)
    a, b = jnp.asarray(A), jnp.asarray(B)
    np.testing.assert_allclose(np.asarray(t(a, b)), np.asarray(t(b, a)), atol=1e-12)


@pytest.mark.parametrize("name", list(fuzzy.SNORMS))
def test_snorm_identity_and_commutativity(name):
    s = fuzzy.SNORMS[name]
    g = jnp.asarray(G)
    np.testing.assert_allclose(np.asarray(s(g, jnp.zeros_like(g))), G, atol=1e-12)
    a, b = jnp.asarray(A), jnp.asarray(B)
    np.testing.assert_allclose(np.asarray(s(a, b)), np.asarray(s(b, a)), atol=1e-12)


@pytest.mark.parametrize("name", list(fuzzy.HEDGES))
def test_hedge_formula(name):
    got = np.asarray(fuzzy.HEDGES[name](jnp.asarray(G)))
    want = np.array([_fl6_hedge(name, x) for x in G])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


HEDGE_RULES = {  # output -> antecedent on input a (term hi: mu = a)
    "h_not": "a is not hi", "h_very": "a is very hi", "h_somewhat": "a is somewhat hi",
    "h_seldom": "a is seldom hi", "h_extremely": "a is extremely hi", "h_any": "a is any",
    "h_not_very": "a is not very hi", "h_very_not": "a is very not hi",
    "h_somewhat_seldom": "a is somewhat seldom hi",
}


def _norms_text():
    """One TSK engine: output c_T = T(a, b) (conjunction), d_S = S(a, b) (disjunction),
    h_* = hedged degree of a; each is WeightedSum of one rule onto Constant 1."""
    t = ("Engine: norms\nInputVariable: a\n  range: 0 1\n  term: hi Triangle 0 1 2\n"
         "InputVariable: b\n  range: 0 1\n  term: hi Triangle 0 1 2\n")
    outs = ([f"c_{n}" for n in fuzzy.TNORMS] + [f"d_{n}" for n in fuzzy.SNORMS]
            + list(HEDGE_RULES))
    for o in outs:
        t += (f"OutputVariable: {o}\n  range: -10 10\n  aggregation: none\n"
              "  defuzzifier: WeightedSum TakagiSugeno\n  default: 0\n  term: one Constant 1\n")
    block = ("RuleBlock: {name}\n  conjunction: {c}\n  disjunction: {d}\n  implication: none\n"
             "  activation: General\n  rule: if {ante} then {out} is one\n")
    for n in fuzzy.TNORMS:
        t += block.format(name=f"c{n}", c=n, d="none", ante="a is hi and b is hi",
                          out=f"c_{n}")
    for n in fuzzy.SNORMS:
        t += block.format(name=f"d{n}", c="none", d=n, ante="a is hi or b is hi",
                          out=f"d_{n}")
    for o, ante in HEDGE_RULES.items():
        t += block.format(name=o, c="none", d="none", ante=ante, out=o)
    return t, outs


# irregular vertices: no grid membership plus an input degree sums to ~1, where the
# tolerant (fuzzylite 6, ds_jax) and exact (pyfuzzylite) Nilpotent norms would differ
AGG_TERMS = {"A": (0.1037, 0.4213, 0.8129), "B": (0.3071, 0.5939, 0.7013, 0.9467)}


def _aggregation_text():
    """One Mamdani engine: g_S aggregates with S (AlgebraicProduct implication), i_T
    implies with T (Maximum aggregation); Centroid 100."""
    t = ("Engine: aggregation\nInputVariable: a\n  range: 0 1\n  term: hi Triangle 0 1 2\n"
         "InputVariable: b\n  range: 0 1\n  term: hi Triangle 0 1 2\n")
    outs = [f"g_{n}" for n in fuzzy.SNORMS] + [f"i_{n}" for n in fuzzy.TNORMS]
    for o in outs:
        agg = o[2:] if o.startswith("g_") else "Maximum"
        t += (f"OutputVariable: {o}\n  range: 0 1\n  aggregation: {agg}\n"
              "  defuzzifier: Centroid 100\n  default: nan\n" + _term_lines(AGG_TERMS))
    g = [o for o in outs if o.startswith("g_")]
    t += ("RuleBlock: g\n  conjunction: none\n  disjunction: none\n"
          "  implication: AlgebraicProduct\n  activation: General\n"
          "  rule: if a is hi then " + " and ".join(f"{o} is A" for o in g) + "\n"
          "  rule: if b is hi then " + " and ".join(f"{o} is B" for o in g) + "\n")
    for n in fuzzy.TNORMS:
        t += (f"RuleBlock: i{n}\n  conjunction: none\n  disjunction: none\n"
              f"  implication: {n}\n  activation: General\n"
              f"  rule: if a is hi then i_{n} is A\n  rule: if b is hi then i_{n} is B\n")
    return t, outs


# no pair sums to ~1 (fuzzylite's tolerant a+b > 1 vs pyfuzzylite's exact one); 0 and 1
# present for the drastic norms
NORM_GRID = np.array([0.0, 0.1, 0.3, 0.45, 0.6, 0.85, 1.0])


def _norm_inputs():
    a, b = np.meshgrid(NORM_GRID, NORM_GRID, indexing="ij")
    rnd = np.random.default_rng(5).uniform(0.02, 0.98, (12, 2))
    return np.concatenate([np.stack([a.ravel(), b.ravel()], 1), rnd])


@pytest.fixture(scope="module")
def norms_engine():
    text, outs = _norms_text()
    xs = _norm_inputs()
    return text, outs, xs, fuzzy.evaluate(inline(text), xs)


@pytest.fixture(scope="module")
def aggregation_engine():
    text, outs = _aggregation_text()
    xs = _norm_inputs()
    xs = xs[(xs[:, 0] > 0) | (xs[:, 1] > 0)]  # something fires
    return text, outs, xs, fuzzy.evaluate(inline(text), xs)


def test_norm_engine_outputs_are_the_norms(norms_engine):
    # the WeightedSum engine reads the antecedent degree off directly (below 1e-6: default)
    _, outs, xs, got = norms_engine
    for j, o in enumerate(outs):
        kind, name = o.split("_", 1)
        if kind == "c":
            want = [_fl6_tnorm(name, a, b) for a, b in xs]
        elif kind == "d":
            if name == "NormalizedSum":
                continue  # see test_norm_in_engine_matches_pyfuzzylite
            want = [_fl6_snorm(name, a, b) for a, b in xs]
        else:
            hedges = HEDGE_RULES[o].split()[2:-1] if o != "h_any" else ["any"]
            want = []
            for a, _ in xs:
                v = a
                for h in reversed(hedges):
                    v = _fl6_hedge(h, v)
                want.append(v)
        want = np.where(np.asarray(want) >= 1e-6, want, 0.0)
        np.testing.assert_allclose(got[:, j], want, rtol=0, atol=1e-12, err_msg=o)


ENGINE_NORMS = (
    [pytest.param("conjunction", n, id=f"conjunction-{n}") for n in fuzzy.TNORMS]
    + [pytest.param("disjunction", n, id=f"disjunction-{n}")
       for n in fuzzy.SNORMS]
    + [pytest.param("aggregation", n, id=f"aggregation-{n}")
       for n in fuzzy.SNORMS]
    + [pytest.param("implication", n, id=f"implication-{n}") for n in fuzzy.TNORMS])


@pytest.mark.parametrize("role,name", ENGINE_NORMS)
def test_norm_in_engine_matches_pyfuzzylite(norms_engine, aggregation_engine, role, name):
    prefix = {"conjunction": "c_", "disjunction": "d_", "aggregation": "g_",
              "implication": "i_"}[role]
    text, outs, xs, got = norms_engine if prefix in ("c_", "d_") else aggregation_engine
    col = prefix + name
    want = _pyfl_outputs(text, [col], xs)[:, 0]
    np.testing.assert_allclose(got[:, outs.index(col)], want, rtol=0, atol=1e-9)


@pytest.mark.parametrize("out", list(HEDGE_RULES))
def test_hedges_in_antecedents_match_pyfuzzylite(norms_engine, out):
    text, outs, xs, got = norms_engine
    want = _pyfl_outputs(text, [out], xs)[:, 0]
    np.testing.assert_allclose(got[:, outs.index(out)], want, rtol=0, atol=1e-9)


# ---------------------------------------------------------------------------------------
# fuzzylite semantics: firing threshold, defaults, weights, lock-range, chaining,
# lock-previous
# ---------------------------------------------------------------------------------------

SEMANTICS = """Engine: semantics
InputVariable: x
  range: 0 1
  term: up Triangle 0 1 2
  term: down Triangle -1 0 1
InputVariable: xl
  range: 0 1
  lock-range: true
  term: half Ramp 0 2
OutputVariable: below
  range: -10 10
  aggregation: none
  defuzzifier: WeightedAverage TakagiSugeno
  default: -1
  term: c Constant 0.7
OutputVariable: above
  range: -10 10
  aggregation: none
  defuzzifier: WeightedAverage TakagiSugeno
  default: -1
  term: c Constant 0.7
OutputVariable: nanout
  range: -10 10
  aggregation: none
  defuzzifier: WeightedAverage TakagiSugeno
  default: nan
  term: c Constant 0.7
OutputVariable: defout
  range: -10 10
  aggregation: none
  defuzzifier: WeightedAverage TakagiSugeno
  default: 0.25
  term: c Constant 0.7
OutputVariable: weighted
  range: -10 10
  aggregation: none
  defuzzifier: WeightedAverage TakagiSugeno
  default: nan
  term: a Constant 2
  term: b Constant -1
OutputVariable: clamped
  range: 0 1
  lock-range: true
  aggregation: none
  defuzzifier: WeightedAverage TakagiSugeno
  default: nan
  term: big Constant 1.5
  term: small Constant -0.5
OutputVariable: inclamp
  range: 0 1
  aggregation: none
  defuzzifier: WeightedAverage TakagiSugeno
  default: nan
  term: one Constant 1
  term: zero Constant 0
OutputVariable: chain1
  range: 0 1
  aggregation: none
  defuzzifier: WeightedSum TakagiSugeno
  default: 0
  term: one Constant 1
OutputVariable: chain2
  range: 0 10
  aggregation: none
  defuzzifier: WeightedSum TakagiSugeno
  default: -1
  term: k Constant 3
RuleBlock: main
  conjunction: Minimum
  disjunction: Maximum
  implication: none
  activation: General
  rule: if x is up then below is c with 5e-7
  rule: if x is up then above is c with 2e-6
  rule: if x is down then nanout is c
  rule: if x is down then defout is c
  rule: if x is up then weighted is a with 0.25
  rule: if x is down then weighted is b with 0.8
  rule: if x is up then clamped is big
  rule: if x is down then clamped is small
  rule: if xl is half then inclamp is one
  rule: if xl is not half then inclamp is zero
  rule: if x is up then chain1 is one with 0.5
RuleBlock: chained
  conjunction: none
  disjunction: none
  implication: none
  activation: General
  rule: if chain1 is one then chain2 is k
"""


@pytest.fixture(scope="module")
def semantics():
    eng = inline(SEMANTICS)
    xs = np.array([[1.0, 1.5], [0.3, 0.5], [0.1, -0.5], [0.0, 0.0]])
    return eng, xs, fuzzy.evaluate(eng, xs)


def _col(eng, got, name):
    return got[:, eng.output_index(name)]


def test_rule_below_threshold_does_not_fire(semantics):
    eng, _, got = semantics
    # degree = weight * mu(x): 5e-7 at x = 1 does not fire (fuzzylite: Op::isGt(d, 0.0)
    # with its 1e-6 tolerance) -> default; 2e-6 fires; 0.3 * 2e-6 = 6e-7 does not
    np.testing.assert_array_equal(_col(eng, got, "below"), [-1, -1, -1, -1])
    np.testing.assert_allclose(_col(eng, got, "above"), [0.7, -1, -1, -1], rtol=1e-15)


def test_no_rule_fired_gives_default_or_nan(semantics):
    eng, _, got = semantics
    nanout, defout = _col(eng, got, "nanout"), _col(eng, got, "defout")
    assert math.isnan(nanout[0]) and defout[0] == 0.25  # x = 1: 'down' is 0
    np.testing.assert_allclose(nanout[1:], 0.7, rtol=1e-15)
    np.testing.assert_allclose(defout[1:], 0.7, rtol=1e-15)


def test_rule_weight_multiplies_degree(semantics):
    eng, xs, got = semantics
    x = xs[:, 0]
    wa, wb = 0.25 * x, 0.8 * (1 - x)
    want = (2 * wa - 1 * wb) / (wa + wb)
    np.testing.assert_allclose(_col(eng, got, "weighted"), want, rtol=1e-14)


def test_output_lock_range_clamps(semantics):
    eng, xs, got = semantics
    raw = 1.5 * xs[:, 0] - 0.5 * (1 - xs[:, 0])
    np.testing.assert_allclose(_col(eng, got, "clamped"), np.clip(raw, 0, 1), atol=1e-15)
    assert raw[0] > 1 and raw[2] < 0


def test_input_lock_range_clamps_in_fuzzylite6(semantics):
    eng, xs, got = semantics
    # Ramp 0 2 at clip(xl, 0, 1): WeightedAverage of one/zero gives mu(xl) itself
    np.testing.assert_allclose(_col(eng, got, "inclamp"), np.clip(xs[:, 1], 0, 1) / 2,
                               atol=1e-15)


def _clamp_text(dialect):
    agg = "accumulation" if dialect == 5 else "aggregation"
    return ("Engine: clamp\nInputVariable: xl\n  range: 0 1\n  lock-range: true\n"
            "  term: half Ramp 0 2\nOutputVariable: y\n  range: 0 1\n"
            f"  {agg}: none\n  defuzzifier: WeightedAverage TakagiSugeno\n"
            "  term: one Constant 1\n  term: zero Constant 0\nRuleBlock: r\n"
            "  rule: if xl is half then y is one\n  rule: if xl is not half then y is zero\n")


def test_input_lock_range_is_ignored_in_fuzzylite5():
    # fuzzylite 5.x has no lock-range for inputs: Ramp 0 2 sees xl = 1.5 unclamped
    e5, e6 = inline(_clamp_text(5)), inline(_clamp_text(6))
    assert (e5.structure.dialect, e6.structure.dialect) == (5, 6)
    xs = np.array([[1.5], [0.5]])
    np.testing.assert_allclose(fuzzy.evaluate(e5, xs)[:, 0], [0.75, 0.25], atol=1e-15)
    np.testing.assert_allclose(fuzzy.evaluate(e6, xs)[:, 0], [0.5, 0.25], atol=1e-15)


def test_chained_output_in_antecedent(semantics):
    eng, xs, got = semantics
    # chain1 = WeightedSum of 0.5 * mu_up(x); 'chain1 is one' reads that activation degree
    x = xs[:, 0]
    np.testing.assert_allclose(_col(eng, got, "chain1"), np.where(x > 0, 0.5 * x, 0),
                               atol=1e-15)
    np.testing.assert_allclose(_col(eng, got, "chain2"), np.where(x > 0, 1.5 * x, -1),
                               atol=1e-15)


def test_chained_output_matches_pyfuzzylite(semantics):
    eng, xs, got = semantics
    want = _pyfl_outputs(SEMANTICS, ["chain1", "chain2", "weighted", "clamped"], xs)
    for j, c in enumerate(["chain1", "chain2", "weighted", "clamped"]):
        np.testing.assert_allclose(_col(eng, got, c), want[:, j], atol=1e-12, err_msg=c)


LOCK_PREVIOUS = """Engine: lockprev
InputVariable: x
  range: 0 1
  term: on Rectangle 0 0.5
OutputVariable: y
  range: 0 1
  lock-previous: true
  aggregation: none
  defuzzifier: WeightedAverage TakagiSugeno
  default: nan
  term: lin Linear 1 0
OutputVariable: z
  range: 0 1
  aggregation: none
  defuzzifier: WeightedAverage TakagiSugeno
  default: 5
  term: lin Linear 1 0
RuleBlock: r
  implication: none
  activation: General
  rule: if x is on then y is lin and z is lin
"""


def test_lock_previous_returns_previous_value_in_a_sequence():
    eng = inline(LOCK_PREVIOUS)
    assert eng.sequential
    xs = np.array([0.7, 0.2, 0.9, 0.95, 0.4, 0.6])
    got = fuzzy.evaluate(eng, xs[:, None])
    np.testing.assert_array_equal(got[:, 0], [NAN, 0.2, 0.2, 0.2, 0.4, 0.4])
    np.testing.assert_array_equal(got[:, 1], [5, 0.2, 5, 5, 0.4, 5])
    # the same through the stateful step
    step = fuzzy.make_step(eng)
    state = fuzzy.init_state(eng)
    p = fuzzy.cast_params(eng.params, jnp.float64)
    ys = []
    for x in xs:
        state, y = step(p, state, jnp.asarray([x]))
        ys.append(np.asarray(y))
    np.testing.assert_array_equal(np.stack(ys), got)


# ---------------------------------------------------------------------------------------
# thesis controllers
# ---------------------------------------------------------------------------------------

_THESIS: dict = {}


def _thesis_outputs(name, inference):
    if (name, inference) not in _THESIS:
        eng = thesis.load(name, inference)
        xs = _inputs(eng, 8, seed=thesis.names().index(name), margin=0.0)
        _THESIS[name, inference] = eng, xs, fuzzy.evaluate(eng, xs)
    return _THESIS[name, inference]


@pytest.mark.parametrize("inference", thesis.INFERENCES)
@pytest.mark.parametrize("name", thesis.names())
def test_thesis_controller_smoke(name, inference):
    eng, xs, y = _thesis_outputs(name, inference)
    assert y.shape == (8, len(eng.output_names))
    assert np.all(np.isfinite(y)), (name, inference, xs[~np.isfinite(y).all(1)])
    for j, v in enumerate(eng.params.outputs):
        lo, hi = np.asarray(v.range)
        assert np.all((y[:, j] >= lo - 1e-9) & (y[:, j] <= hi + 1e-9)), eng.output_names[j]


@pytest.mark.parametrize("name", thesis.names())
def test_thesis_product_and_mamdani_differ(name):
    _, xs, prod = _thesis_outputs(name, "product")
    _, xs2, mam = _thesis_outputs(name, "mamdani")
    np.testing.assert_array_equal(xs, xs2)
    assert np.abs(prod - mam).max() > 1e-6


# ---------------------------------------------------------------------------------------
# level-set centroid (centroid="levels") == fuzzylite's grid sum
# ---------------------------------------------------------------------------------------

LEVELS_TEXT = """Engine: levels
InputVariable: a
  range: 0 1
  term: lo Trapezoid -0.3 0 0.2 0.5
  term: mid Triangle 0.2 0.5 0.8
  term: hi Trapezoid 0.5 0.8 1 1.3
InputVariable: b
  range: 0 1
  term: lo Ramp 0.7 0.1
  term: hi Ramp 0.3 0.9
OutputVariable: y
  range: -1 2
  aggregation: Maximum
  defuzzifier: Centroid 333
  default: nan
  term: A Trapezoid -1 -0.8 -0.5 0.1
  term: B Triangle -0.2 0.4 0.9
  term: C Gaussian 0.8 0.3
  term: D Trapezoid 0.7 1.2 1.5 2 0.7
RuleBlock:
  conjunction: Minimum
  disjunction: Maximum
  implication: Minimum
  rule: if a is lo and b is lo then y is A
  rule: if a is lo and b is hi then y is B
  rule: if a is mid and b is lo then y is C
  rule: if a is mid and b is hi then y is B with 0.6
  rule: if a is hi or b is lo then y is D
  rule: if a is hi and b is hi then y is C
"""


def test_level_set_centroid_equals_grid_sum():
    """Oracle: the plain midpoint-rule grid sum (centroid="grid"), itself checked against
    fuzzylite's references in test_parity. The level-set tables must give the same sum."""
    eng = fuzzy.load_fll(LEVELS_TEXT)
    xs = np.random.default_rng(11).uniform(0, 1, (300, 2))
    xs[:20, 1] = 0.5  # ties between degrees
    grid = jax.vmap(fuzzy.make_inference(eng, centroid="grid"), (None, 0))(eng.params, xs)
    lev = jax.vmap(fuzzy.make_inference(eng, centroid="levels"), (None, 0))(eng.params, xs)
    np.testing.assert_allclose(np.asarray(lev), np.asarray(grid), rtol=0, atol=1e-12)
    # evaluate() switches to the level tables for large batches: same numbers
    big = np.tile(xs, (8, 1))
    np.testing.assert_allclose(fuzzy.evaluate(eng, big)[:300], np.asarray(grid), atol=1e-12)
    # and it is differentiable like the grid sum, at a point where no two output terms
    # have equal degrees (at ties the split of the gradient between them is arbitrary):
    # degrees there are B 0.28, C 0.5, D 0.5333
    x0 = np.array([0.66, 0.6])
    g_lev = jax.grad(lambda p: fuzzy.make_inference(eng, centroid="levels")(p, x0)[0])(
        eng.params)
    g_grid = jax.grad(lambda p: fuzzy.make_inference(eng, centroid="grid")(p, x0)[0])(
        eng.params)
    for a, b in zip(jax.tree.leaves(g_lev), jax.tree.leaves(g_grid)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=1e-9)
