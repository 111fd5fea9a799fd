"""fuzzy.fit / genfis / param_space / make_loss / mackey_glass.

Oracles: finite differences (gradients), a hand-written numpy integrator (Mackey-Glass),
closed forms (MATLAB's ``peaks``, genfis's 0.5 crossings), the engine's own reference
parameters (recovery of a fuzzylite example from its outputs), pyfuzzylite (fitted FLL).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ds_jax import fuzzy

from ..conftest import data_path


def _peaks(x, y):  # MATLAB's peaks, closed form
    return (3 * (1 - x) ** 2 * np.exp(-x ** 2 - (y + 1) ** 2)
            - 10 * (x / 5 - x ** 3 - y ** 5) * np.exp(-x ** 2 - y ** 2)
            - np.exp(-(x + 1) ** 2 - y ** 2) / 3)


@pytest.fixture(scope="module")
def dimmer():
    return fuzzy.load_fll(data_path("fuzzylite", "fuzzylite-6.0", "mamdani", "SimpleDimmer.fll"))


def test_any_theta_is_a_valid_engine_and_zero_is_the_engine(dimmer):
    fp = fuzzy.load_fll(data_path("fuzzylite", "fuzzylite-main", "takagi-sugeno", "matlab",
                                  "fpeaks.fll"))
    for eng in (dimmer, fp):
        space = fuzzy.param_space(eng, trainable=("terms", "consequents", "weights"))
        same = space.to_params(np.zeros(space.size))
        for a, b in zip(jax.tree.leaves(same), jax.tree.leaves(eng.params)):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=0, atol=1e-12)
        rng = np.random.default_rng(0)
        for scale in (1.0, 1e3, 1e6):
            p = space.to_params(scale * rng.standard_normal(space.size))
            for var in list(p.inputs) + list(p.outputs):
                assert np.all(np.isfinite(np.asarray(var.range)))
            for var, vp in zip(eng.structure.inputs, p.inputs):
                for term, tp in zip(var.terms, vp.terms):
                    tp = np.asarray(tp)
                    # the FLL checker refuses unordered vertices; Bell widths/slopes > 0
                    fuzzy._terms.check_params(term.kind, term.name, tp)
                    if term.kind == "Bell":
                        assert tp[1] > 0 and tp[2] > 0
            assert all(np.all((np.asarray(w) >= 0) & (np.asarray(w) <= 1)) for w in p.weights)
            # and it writes/reads back as FLL
            fuzzy.load_fll(fuzzy.write_fll(eng, p))


def test_loss_gradient_matches_finite_differences(dimmer):
    rng = np.random.default_rng(1)
    X = rng.uniform(0.02, 0.98, (200, 1))
    y = fuzzy.evaluate(dimmer, X)
    loss, space = fuzzy.make_loss(dimmer, X, y)
    th = rng.uniform(-0.04, 0.04, space.size)
    g = np.asarray(jax.jit(jax.grad(loss))(jnp.asarray(th)))
    h = 1e-6
    fd = np.array([(loss(th + h * e) - loss(th - h * e)) / (2 * h) for e in np.eye(space.size)])
    np.testing.assert_allclose(g, fd, rtol=1e-4, atol=1e-8)
    assert float(loss(np.zeros(space.size))) == 0.0  # the engine reproduces itself


def test_mamdani_example_recovered_from_its_outputs(dimmer):
    rng = np.random.default_rng(1)
    space = fuzzy.param_space(dimmer)
    pert = dimmer.replace(params=space.to_params(rng.uniform(-0.04, 0.04, space.size)))
    X = rng.uniform(0.02, 0.98, (400, 1))
    grid = np.linspace(X.min(), X.max(), 201)[:, None]  # outside the data no rule may fire
    want = fuzzy.evaluate(dimmer, grid)
    assert np.abs(fuzzy.evaluate(pert, grid) - want).max() > 0.02
    res = fuzzy.fit(pert, X, fuzzy.evaluate(dimmer, X), steps=150, learning_rate=0.006,
                    validation=0.15, patience=None, segment=150, seeds=2)
    err = np.abs(fuzzy.evaluate(res.engine, grid) - want).max()
    assert err <= 1e-3  # of the output range [0, 1]
    val = res.history["validation"]
    assert val.shape == (2, 150) and val[res.best_seed, -1] < val[res.best_seed, 0]
    # the best of the vmapped seeds is kept
    assert res.loss == pytest.approx(np.nanmin(val), rel=1e-6, abs=1e-12)


def test_sweep_vmaps_the_batch_minor_function(dimmer):
    g = fuzzy.make_batched_inference(dimmer)
    space = fuzzy.param_space(dimmer)
    thetas = np.random.default_rng(3).uniform(-0.03, 0.03, (3, space.size))
    stacked = jax.vmap(space.to_params)(jnp.asarray(thetas))
    xs = np.linspace(0.05, 0.95, 7)[:, None]
    ys = np.asarray(jax.jit(jax.vmap(g, in_axes=(0, None)))(stacked, xs))
    # make_sweep: groups of chunk // N = 2 sets (the last group padded), and one group
    grouped = np.asarray(fuzzy.make_sweep(dimmer, chunk=14)(stacked, xs))
    whole = np.asarray(fuzzy.make_sweep(dimmer, chunk=0)(stacked, xs))
    assert grouped.shape == whole.shape == (3, 7, 1)
    for k, th in enumerate(thetas):  # one parameter set at a time, through evaluate
        want = fuzzy.evaluate(dimmer.replace(params=space.to_params(th)), xs)
        for got in (ys, grouped, whole):
            np.testing.assert_allclose(got[k], want, atol=1e-12)
    with pytest.raises(ValueError, match="same number"):
        fuzzy.make_sweep(dimmer)(stacked._replace(weights=(np.ones((2, 3)),)), xs)


def test_sweep_off_cpu_sums_by_reduction(dimmer, monkeypatch):
    """Off CPU the batch-minor grid Centroid sums its blocks with a reduction instead of a
    (2, g) x (g, batch) product: traced here with the backend reported as "gpu", the
    program has no dot_general and gives evaluate's values."""
    from ds_jax.fuzzy import _api

    space = fuzzy.param_space(dimmer)
    thetas = np.random.default_rng(4).uniform(-0.03, 0.03, (3, space.size))
    stacked = jax.vmap(space.to_params)(jnp.asarray(thetas))
    xs = np.linspace(0.05, 0.95, 7)[:, None]
    on_cpu = str(jax.make_jaxpr(fuzzy.make_sweep(dimmer, chunk=14))(stacked, xs))
    _api._sweep_fn.cache_clear()
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    try:
        sweep = fuzzy.make_sweep(dimmer, chunk=14)
        off_cpu = str(jax.make_jaxpr(sweep)(stacked, xs))
        got = np.asarray(sweep(stacked, xs))
    finally:
        monkeypatch.undo()
        _api._sweep_fn.cache_clear()
    assert "dot_general" in on_cpu and "dot_general" not in off_cpu
    for k, th in enumerate(thetas):
        want = fuzzy.evaluate(dimmer.replace(params=space.to_params(th)), xs)
        np.testing.assert_allclose(got[k], want, atol=1e-12)


def test_fpeaks_hybrid_fit_beats_matlab(tmp_path):
    """fpeaks.fll: MATLAB's ANFIS model of peaks, grid RMSE 0.274 on 41 x 41 in [-3, 3]^2;
    from its shape parameters perturbed by +-25 %, a short hybrid fit beats it."""
    fl = pytest.importorskip("fuzzylite")
    path = data_path("fuzzylite", "fuzzylite-main", "takagi-sugeno", "matlab", "fpeaks.fll")
    eng = fuzzy.load_fll(path)
    g = np.linspace(-3, 3, 41)
    G = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    z = _peaks(G[:, 0], G[:, 1])

    def rmse(e):
        return float(np.sqrt(np.mean((fuzzy.evaluate(e, G)[:, 0] - z) ** 2)))

    assert abs(rmse(eng) - 0.274) < 5e-4
    rng = np.random.default_rng(0)

    def shake(vp):  # the shape parameters, not the heights
        return vp._replace(terms=tuple(np.concatenate([t[:-1] * (1 + rng.uniform(
            -0.25, 0.25, t.size - 1)), t[-1:]]) for t in map(np.asarray, vp.terms)))

    pert = eng.replace(params=eng.params._replace(inputs=tuple(map(shake, eng.params.inputs))))
    assert rmse(pert) > 1.0
    X = rng.uniform(-3, 3, (300, 2))
    res = fuzzy.fit(pert, X, _peaks(X[:, 0], X[:, 1]), steps=100, learning_rate=0.01,
                    validation=0.15, segment=100)
    assert rmse(res.engine) <= 0.274
    # the FLL written back is read by pyfuzzylite with the same outputs
    out = tmp_path / "fitted.fll"
    fuzzy.write_fll(res.engine, path=out)
    back = fuzzy.load_fll(out)
    np.testing.assert_allclose(fuzzy.evaluate(back, G), fuzzy.evaluate(res.engine, G),
                               rtol=0, atol=1e-12)  # full precision
    fe = fl.FllImporter().from_file(str(out))
    for x1, x2 in G[::97]:
        fe.input_variable("in1").value, fe.input_variable("in2").value = x1, x2
        fe.process()
        want = float(np.asarray(fe.output_variable("out1").value).reshape(-1)[0])
        got = float(fuzzy.evaluate(back, [[x1, x2]])[0, 0])
        # pyfuzzylite 8 also fires rules below fuzzylite 6's 1e-6 threshold (ds_jax's
        # default semantics): their weight is < 1e-6 of the total
        assert abs(got - want) < 1e-5 * max(1.0, abs(want))


def test_mackey_glass_matches_an_independent_integrator():
    x = fuzzy.mackey_glass(60)
    # fine explicit Euler with the same history (x(t<0) = 0, x(0) = 1.2), tau = 17
    dt, lag = 0.001, 17000
    n = 60000
    e = np.zeros(n + 1 + lag)
    e[lag] = 1.2
    for i in range(n):
        xd = e[i]
        e[lag + i + 1] = e[lag + i] + dt * (0.2 * xd / (1 + xd ** 10) - 0.1 * e[lag + i])
    np.testing.assert_allclose(x, e[lag::1000], atol=1e-3)  # Euler: O(dt)
    X, y = fuzzy.mackey_glass_pairs()
    assert X.shape == (1000, 4) and y.shape == (1000,)
    s = fuzzy.mackey_glass(1123)
    np.testing.assert_array_equal(X[0], s[[100, 106, 112, 118]])
    assert y[-1] == s[1123]


def test_genfis_grid_partition():
    rng = np.random.default_rng(0)
    X = rng.uniform(-1, 3, (50, 2))
    eng = fuzzy.genfis(X, X[:, 0] * X[:, 1], n_terms=(2, 3))
    assert eng.n_rules == 6
    lo, hi = X[:, 1].min(), X[:, 1].max()
    mid = lo + (hi - lo) / 4  # halfway between the first two centres: both 0.5
    terms = eng.params.inputs[1].terms
    for t in terms[:2]:
        assert float(fuzzy.membership("Bell", t, mid)) == pytest.approx(0.5)
    assert fuzzy.param_space(eng).size == 2 * 3 + 3 * 3 + 6 * 3  # premises + consequents


@pytest.mark.parametrize("kwargs, match", [
    ({"steps": 0}, "steps"), ({"validation": 1.5}, "validation"), ({"batch_size": 10**6},
                                                                    "batch_size"),
    ({"trainable": ("nope",)}, "trainable"), ({"hybrid": True}, "hybrid"),
    ({"learning_rate": float("nan")}, "learning_rate")])
def test_fit_refuses_bad_arguments(dimmer, kwargs, match):
    X = np.linspace(0.1, 0.9, 20)[:, None]
    with pytest.raises(ValueError, match=match):
        fuzzy.fit(dimmer, X, fuzzy.evaluate(dimmer, X), **kwargs)


def test_fit_refuses_bad_data(dimmer):
    X = np.linspace(0.1, 0.9, 20)[:, None]
    with pytest.raises(ValueError, match="params"):
        fuzzy.fit(dimmer, X, np.zeros(20), params=dimmer.params._replace(weights=()))
    with pytest.raises(ValueError, match="rows"):
        fuzzy.fit(dimmer, X, np.zeros(19))
    with pytest.raises(ValueError, match="finite"):
        fuzzy.fit(dimmer, X, np.full(20, np.nan))
    with pytest.raises(ValueError, match="shape"):
        fuzzy.fit(dimmer, X, np.zeros((20, 2)))
    with pytest.raises(ValueError, match="constant"):
        fuzzy.genfis(np.ones((5, 1)), np.arange(5.0))


def test_minibatches_and_early_stopping():
    ts = fuzzy.load_fll(data_path("fuzzylite", "fuzzylite-6.0", "takagi-sugeno",
                                  "SimpleDimmer.fll"))
    rng = np.random.default_rng(4)
    X = rng.uniform(0.05, 0.95, (200, 1))
    y = fuzzy.evaluate(ts, X)
    space = fuzzy.param_space(ts)
    pert = ts.replace(params=space.to_params(rng.uniform(-0.05, 0.05, space.size)))
    # nothing can improve after the first least-squares solve: stops once patience runs out
    res = fuzzy.fit(pert, X, y, steps=400, learning_rate=0.0, patience=20, segment=20,
                    validation=0.2)
    assert res.steps == 40 and res.history["train"].shape == (1, 40)
    assert res.best_step < 20  # (later solves repeat the first one up to rounding)
    # minibatches of 32 rows, gradient on the premises only: the validation loss goes down
    premises = fuzzy.param_space(ts, trainable=("terms",))
    pert = ts.replace(params=premises.to_params(rng.uniform(-0.05, 0.05, premises.size)))
    res = fuzzy.fit(pert, X, y, steps=200, batch_size=32, learning_rate=0.003, patience=None,
                    segment=100, validation=0.2, trainable=("terms",))
    v = res.history["validation"][0]
    assert np.isfinite(res.history["train"]).all() and v[-1] < 0.5 * v[0]
