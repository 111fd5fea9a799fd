"""Batch-minor inference (``make_batched_inference``, ``evaluate``) == vmap(make_inference).

Oracle: ``jax.vmap`` of the single-sample ``make_inference``, itself checked against
fuzzylite's own ``.fld`` references (test_parity) and pyfuzzylite (test_engine). The
batch-minor path runs the same operations on (..., batch) arrays; only the grid sum of
the Centroid runs in another order, so float64 results agree to TOL = 1e-12 (absolute,
times the output range where it exceeds 1, as in test_parity). Every fuzzylite example
engine that test_parity discovers (grid centroid), the bench80 benchmark FIS and both
inferences of every thesis controller (grid and level-set centroids) are compared, NaN
rows included, with chunks small enough that the batch spans several chunks and a padded
last one.
"""

from __future__ import annotations

import dataclasses
import functools
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ds_jax import fuzzy
from ds_jax.fuzzy import _api, _engine, thesis

from .test_engine import LEVELS_TEXT, LOCK_PREVIOUS
from .test_parity import RESOLUTION, _cases, _fll_for

TOL = 1e-12
CHUNK = 8  # rows per chunk in these tests: N rows span several chunks, the last padded
BENCH80 = pathlib.Path(__file__).resolve().parents[2] / "benchmarks" / "fis" / "bench80.fll"


def _methods(eng):
    has_centroid = any(v.defuzzifier == "Centroid" for v in eng.structure.outputs)
    return ("grid", "levels") if has_centroid else ("grid",)


def _rows(eng, n, seed, ref_x=None):
    """n rows over each input's range widened by 10% (out-of-range values reach the
    lock-range clamps), then rows with one NaN input each and an all-NaN row; or rows
    of ``ref_x`` (reference inputs) instead of the random ones."""
    lo = np.array([float(v.range[0]) for v in eng.params.inputs])
    hi = np.array([float(v.range[1]) for v in eng.params.inputs])
    lo, hi = np.where(np.isfinite(lo), lo, -10.0), np.where(np.isfinite(hi), hi, 10.0)
    if ref_x is None:
        u = np.random.default_rng(seed).uniform(-0.1, 1.1, (n, lo.size))
        x = lo + u * (hi - lo)
    else:
        x = ref_x[np.linspace(0, len(ref_x) - 1, n).astype(int)]
    nan = np.tile(x[:1], (lo.size + 1, 1))
    for j in range(lo.size):
        nan[j, j] = np.nan
    nan[-1] = np.nan
    return np.concatenate([x, nan])


def _tol(eng):
    return np.array([TOL * max(1.0, abs(float(v.range[1]) - float(v.range[0])))
                     for v in eng.params.outputs])


def _assert_same(got, want, tol, what):
    got, want = np.asarray(got), np.asarray(want)
    assert got.shape == want.shape, what
    same_special = (np.isnan(got) & np.isnan(want)) | (np.isinf(got) & (got == want))
    with np.errstate(invalid="ignore"):
        err = np.where(same_special, 0.0, np.abs(got - want))
    err = np.where(np.isnan(err), np.inf, err)
    bad = err > tol
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise AssertionError(f"{what}: max error {err.max():.3g} at row {r} output {c}: "
                             f"got {got[r, c]!r} want {want[r, c]!r}")


@functools.cache
def _vmapped(eng):
    """The oracle: jit(vmap(make_inference(eng))) (grid centroid)."""
    return jax.jit(jax.vmap(fuzzy.make_inference(eng), in_axes=(None, 0)))


def _compare(eng, xs, what, methods=None, chunk=CHUNK):
    """Batch-minor grid and level-set inference vs the vmapped grid inference (the level
    sum is the grid sum in another order: test_engine's level-set test), in one compile."""
    g = {m: fuzzy.make_batched_inference(eng, centroid=m, chunk=chunk)
         for m in methods or _methods(eng)}
    f = jax.vmap(fuzzy.make_inference(eng), in_axes=(None, 0))
    both = jax.jit(lambda p, x: (f(p, x), {m: gm(p, x) for m, gm in g.items()}))
    want, got = both(fuzzy.cast_params(eng.params, jnp.float64), jnp.asarray(xs, jnp.float64))
    for m in g:
        _assert_same(got[m], want, _tol(eng)[None], f"{what} [{m}]")


# ---------------------------------------------------------------------------------------
# registry: every engine == its vmapped single-sample inference
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("ver,rel", _cases())
def test_fuzzylite_engine_batched_equals_vmap(ver, rel):
    if ver == "missing":
        from ..conftest import data_path

        data_path("fuzzylite")
    fll, fld = _fll_for(ver, rel)
    eng = fuzzy.load_fll(fll, default_resolution=RESOLUTION[ver], duplicate_terms="first")
    _, data = fuzzy.read_fld(fld)
    # the reference inputs of the .fld (a grid over the ranges) plus NaN rows
    xs = _rows(eng, 21, 0, ref_x=data[:, : len(eng.input_names)])
    # the grid centroid only: the batch-minor level search does not depend on the term
    # kinds or rules; it is compared on the thesis controllers, bench80 and below
    _compare(eng, xs, f"{ver}/{rel}", methods=("grid",))


@pytest.mark.parametrize("inference", thesis.INFERENCES)
@pytest.mark.parametrize("name", thesis.names())
def test_thesis_controller_batched_equals_vmap(name, inference):
    eng = thesis.load(name, inference)
    _compare(eng, _rows(eng, 29, thesis.names().index(name)), f"{name}/{inference}")


@pytest.fixture(scope="module")
def bench80():
    return fuzzy.load_fll(BENCH80)


def test_bench80_batched_equals_vmap(bench80):
    eng = bench80
    assert eng.n_rules == 80 and _engine.batch_minor_supported(eng.structure)
    x = jnp.asarray(_rows(eng, 37, 1))
    want = _vmapped(eng)(eng.params, x)
    for m in ("grid", "levels"):
        got = fuzzy.make_batched_inference(eng, m, chunk=CHUNK)(eng.params, x)
        _assert_same(got, want, _tol(eng)[None], f"bench80 [{m}]")


def test_bench80_float32_matches_float64_oracle(bench80):
    """float32 runs in float32 (no silent promotion) and agrees with the float64 vmap
    oracle to float32 rounding of a 1000-point grid sum."""
    eng = bench80
    x = _rows(eng, 40, 3)[:40]
    want = np.asarray(_vmapped(eng)(eng.params, jnp.asarray(x, jnp.float64)))
    for m in ("grid", "levels"):
        got = fuzzy.make_batched_inference(eng, m, chunk=16)(
            fuzzy.cast_params(eng.params, jnp.float32), jnp.asarray(x, jnp.float32))
        assert got.dtype == jnp.float32
        np.testing.assert_allclose(np.asarray(got), want, rtol=0, atol=2e-5, err_msg=m)


# ---------------------------------------------------------------------------------------
# forms with their own batch-minor code: other defuzzifiers and aggregations, fallbacks
# ---------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def levels_engine():
    return fuzzy.load_fll(LEVELS_TEXT)


@pytest.mark.parametrize("defuzzifier", ["Bisector", "MeanOfMaximum", "SmallestOfMaximum",
                                         "LargestOfMaximum", "CenterAverage"])
def test_other_defuzzifiers_batched_equal_vmap(levels_engine, defuzzifier):
    eng = levels_engine.with_defuzzifier(defuzzifier)
    xs = _rows(eng, 19, 4)
    _compare(eng, xs, defuzzifier)
    if defuzzifier in _engine.SCAN_DEFUZZIFIERS:
        # the entry points vmap these (per-chunk loops over the grid gain nothing); the
        # batch-minor step itself still gives the same values
        assert not _engine.batch_minor_supported(eng.structure)
        S = eng.structure
        y = jax.jit(lambda p, x: _engine.step(S, p, _engine.init_state(S, x.dtype), x)[1])(
            eng.params, jnp.asarray(xs).T).T
        _assert_same(y, _vmapped(eng)(eng.params, jnp.asarray(xs)), _tol(eng)[None],
                     f"{defuzzifier} batch-minor step")


def test_non_maximum_aggregation_batched_equals_vmap(levels_engine):
    # AlgebraicSum aggregation and product implication: the generic grid aggregate
    eng = levels_engine.with_operators(aggregation="AlgebraicSum",
                                       implication="AlgebraicProduct")
    _compare(eng, _rows(eng, 19, 5), "AlgebraicSum")


def test_ties_between_degrees_batched_equals_vmap(levels_engine):
    xs = _rows(levels_engine, 30, 6)
    xs[:12, 1] = 0.5  # b is lo and b is hi both 0.5: equal degrees, the rank tie-break
    xs[12:18] = [[0.2, 0.7], [0.5, 0.1], [0.8, 0.9], [0.0, 0.0], [1.0, 1.0], [0.35, 0.5]]
    _compare(levels_engine, xs, "ties")


def test_exact_centroid_falls_back_to_vmap(bench80):
    eng = bench80.with_defuzzifier("ExactCentroid")
    assert not _engine.batch_minor_supported(eng.structure)
    p, x = eng.params, jnp.asarray(_rows(eng, 9, 7))
    got = fuzzy.make_batched_inference(eng, chunk=4)(p, x)
    want = jax.vmap(fuzzy.make_inference(eng), (None, 0))(p, x)
    _assert_same(got, want, _tol(eng)[None], "ExactCentroid")


def test_lock_previous_engine():
    """make_batched_inference is stateless (every row a fresh engine, as make_inference);
    evaluate keeps the sequential scan for lock-previous engines."""
    eng = fuzzy.load_fll(LOCK_PREVIOUS)
    assert eng.sequential
    xs = np.array([0.7, 0.2, 0.9, np.nan, 0.95, 0.4, 0.6])[:, None]
    p = eng.params
    got = fuzzy.make_batched_inference(eng, chunk=3)(p, jnp.asarray(xs))
    want = jax.vmap(fuzzy.make_inference(eng), (None, 0))(p, jnp.asarray(xs))
    _assert_same(got, want, TOL, "lock-previous stateless")
    seq = fuzzy.evaluate(eng, xs, nan_policy="propagate")
    step, state, loop = fuzzy.make_step(eng), fuzzy.init_state(eng), []
    for x in xs:
        state, y = step(p, state, jnp.asarray(x))
        loop.append(np.asarray(y))
    np.testing.assert_array_equal(seq, np.stack(loop))
    assert not np.array_equal(np.asarray(got), seq, equal_nan=True)  # the scan is used


def test_evaluate_uses_the_batched_path(levels_engine):
    eng = levels_engine
    small = _rows(eng, 40, 8)[:40]
    big = np.tile(small, (_api.LEVELS_MIN_BATCH // 40 + 1, 1))
    p = eng.params
    _assert_same(fuzzy.evaluate(eng, small),
                 _vmapped(eng)(p, jnp.asarray(small)), TOL * 3, "evaluate grid")
    got = fuzzy.evaluate(eng, big)  # N >= LEVELS_MIN_BATCH: the level-set centroid
    _assert_same(got[:40], _vmapped(eng)(p, jnp.asarray(small)), TOL * 3,
                 "evaluate levels")
    np.testing.assert_allclose(got, np.tile(got[:40], (len(big) // 40, 1)), rtol=0, atol=TOL)


# ---------------------------------------------------------------------------------------
# transformations: jit == eager, no retrace, vmap over parameters, grad
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("method", ["grid", "levels"])
def test_jit_equals_eager(levels_engine, method):
    eng = levels_engine
    S = dataclasses.replace(eng.structure, centroid_method=method)
    xs = jnp.asarray(_rows(eng, 5, 9))  # 8 rows: chunks of 3, the last padded
    jitted = fuzzy.make_batched_inference(eng, method, chunk=3)(eng.params, xs)
    with jax.disable_jit():
        eager = _api._rows(S, 3)(eng.params, xs)
    np.testing.assert_allclose(np.asarray(jitted), np.asarray(eager), rtol=0, atol=TOL)


def test_second_call_does_not_retrace(levels_engine, monkeypatch):
    eng = levels_engine
    traces = []
    real = _engine.step

    def counting(*a, **k):
        traces.append(1)
        return real(*a, **k)

    monkeypatch.setattr(_engine, "step", counting)
    S = dataclasses.replace(eng.structure, centroid_method="levels")
    g = _api._batch_fn.__wrapped__(S, 4)  # a fresh jitted function, not the cached one
    xs = _rows(eng, 10, 10)
    y1 = g(eng.params, jnp.asarray(xs))
    n = len(traces)
    assert n >= 1
    y2 = g(fuzzy.cast_params(eng.params, jnp.float64), jnp.asarray(xs[::-1].copy()))
    assert len(traces) == n  # same shapes and dtypes: no second trace
    np.testing.assert_allclose(np.asarray(y2), np.asarray(y1)[::-1], rtol=0, atol=TOL)
    # and the public cache hands back the same compiled function
    assert fuzzy.make_batched_inference(eng, "levels", chunk=4) is \
        fuzzy.make_batched_inference(eng, "levels", chunk=4)


def test_vmap_over_parameter_sets(levels_engine):
    eng = levels_engine
    p0 = fuzzy.cast_params(eng.params, jnp.float64)
    p1 = p0._replace(weights=tuple(w * 0.7 for w in p0.weights))
    stacked = jax.tree.map(lambda a, b: jnp.stack([a, b]), p0, p1)
    xs = jnp.asarray(_rows(eng, 11, 11))
    g = fuzzy.make_batched_inference(eng, "levels", chunk=CHUNK)
    swept = jax.vmap(g, in_axes=(0, None))(stacked, xs)
    for k, p in enumerate((p0, p1)):
        _assert_same(swept[k], _vmapped(eng)(p, xs), TOL, f"set {k}")
    assert float(jnp.nanmax(jnp.abs(swept[0] - swept[1]))) > 1e-3


def test_grad_equals_vmap_grad(levels_engine):
    """Differentiable like make_inference: the gradient w.r.t. every parameter of the
    batched grid and level-set forms equals the vmapped grid inference's, at inputs where
    no two output terms have equal degrees (at ties the split between them is arbitrary)."""
    eng = levels_engine
    xs = jnp.asarray([[0.66, 0.6], [0.31, 0.22], [0.47, 0.83]])
    f = jax.vmap(fuzzy.make_inference(eng), (None, 0))
    fns = [f] + [fuzzy.make_batched_inference(eng, m, chunk=2) for m in ("grid", "levels")]
    grads = jax.jit(lambda p: [jax.grad(lambda q, h=h: jnp.sum(h(q, xs)))(p) for h in fns])(
        eng.params)
    want = jax.tree.leaves(grads[0])
    assert any(float(jnp.max(jnp.abs(a))) > 0 for a in want)
    for m, got in zip(("grid", "levels"), grads[1:]):
        for a, b in zip(jax.tree.leaves(got), want):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=0, atol=1e-9,
                                       err_msg=m)


# ---------------------------------------------------------------------------------------
# bad input
# ---------------------------------------------------------------------------------------


def test_bad_input(levels_engine):
    eng = levels_engine
    with pytest.raises(TypeError, match="ds_jax.fuzzy.Engine"):
        fuzzy.make_batched_inference("engine.fll")
    with pytest.raises(ValueError, match="centroid must be one of"):
        fuzzy.make_batched_inference(eng, centroid="exact")
    for bad in (-1, 2.5, True, "8"):
        with pytest.raises(ValueError, match="chunk must be"):
            fuzzy.make_batched_inference(eng, chunk=bad)
    g = fuzzy.make_batched_inference(eng, chunk=CHUNK)
    for shape in ((5, 3), (5,), (2, 5, 2)):
        with pytest.raises(ValueError, match=r"xs must have shape \(N, 2\)"):
            g(eng.params, jnp.zeros(shape))
    assert g(eng.params, jnp.zeros((0, 2))).shape == (0, 1)
