"""Large engines (issue 18 item 3): the array form of the step and the packed parameters.

Engines with many rules or terms are evaluated by selections (gathers), segment maxima and
scans over blocks of terms instead of one traced operation per rule and per term, so the
compiled program does not grow with them; above ``_engine.UNROLL_MAX`` terms in a
variable the entry points also pack the term parameters (``_packed``).

Oracles:
* fuzzylite 6.0's own ``.fld`` reference outputs of every example engine, evaluated with
  the array form forced on everywhere (``UNROLL_MAX = SLICES_MAX = 0``): every rule form,
  hedge, term kind and defuzzifier through the new code;
* pyfuzzylite 8.0.6 on generated engines of 600 rules and 40-80 terms per variable
  (Mamdani with Maximum / AlgebraicSum aggregation, Takagi-Sugeno and Tsukamoto with one
  rule per output term, where fuzzylite 6 and 8 agree);
* the size of the lowered program (StableHLO lines), equal for 100 and 10,000 rules and
  for 100 and 5,000 terms.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ds_jax import fuzzy
from ds_jax.fuzzy import _api, _engine, _packed

from ..conftest import DATA, data_path
from .test_parity import RESOLUTION, TOL, _fll_for

CACHES = (_api._single, _api._batch_fn, _api._batched, _api._stepper)


@pytest.fixture
def array_form(monkeypatch):
    """Every engine through the array form: packed terms, gathers, scans."""
    for c in CACHES:
        c.cache_clear()
    monkeypatch.setattr(_engine, "UNROLL_MAX", 0)
    monkeypatch.setattr(_engine, "SLICES_MAX", 0)
    yield
    for c in CACHES:
        c.cache_clear()


def _fld_cases():
    root = DATA / "fuzzylite" / "fuzzylite-6.0"
    if not root.exists():
        return [pytest.param("missing", id="no-data")]
    return [pytest.param(f.relative_to(root).as_posix(), id=f.relative_to(root).as_posix())
            for f in sorted(root.rglob("*.fld"))
            if f.relative_to(root).as_posix() != "tsukamoto/tsukamoto.fld"]


@pytest.mark.parametrize("rel", _fld_cases())
def test_array_form_reproduces_fld(rel, array_form):
    if rel == "missing":
        data_path("fuzzylite", "fuzzylite-6.0")
    fll, fld = _fll_for("fuzzylite-6.0", rel)
    eng = fuzzy.load_fll(fll, default_resolution=RESOLUTION["fuzzylite-6.0"],
                         duplicate_terms="first")
    assert _engine.large(eng.structure)
    names, data = fuzzy.read_fld(fld)
    n_in = len(eng.input_names)
    x, ref = data[:, :n_in], data[:, n_in:]
    got = fuzzy.evaluate(eng, x, nan_policy="propagate")
    if not eng.sequential:  # the one-sample form too, on every 16th row
        f = jax.vmap(fuzzy.make_inference(eng), in_axes=(None, 0))
        p = fuzzy.cast_params(eng.params, jnp.float64 if jax.config.jax_enable_x64 else
                              jnp.float32)
        one = np.asarray(f(p, jnp.asarray(x[::16], p.inputs[0].range.dtype)))
        np.testing.assert_allclose(one, got[::16], rtol=0, atol=TOL * 10, equal_nan=True)
    for j in range(ref.shape[1]):
        lo, hi = np.asarray(eng.params.outputs[j].range)
        tol = TOL * max(1.0, abs(hi - lo))
        g, r = got[:, j], ref[:, j]
        same = (np.isnan(g) & np.isnan(r)) | (np.isinf(g) & (g == r))
        err = np.where(same, 0.0, np.abs(g - r))
        err = np.where(np.isnan(err), np.inf, err)
        assert err.max() <= tol, (eng.output_names[j], err.max(), int(np.argmax(err)))


def _triangle(c, w):
    return f"Triangle {c - w:.9f} {c:.9f} {c + w:.9f}"


def _trapezoid(c, w):
    return f"Trapezoid {c - w:.9f} {c - w / 3:.9f} {c + w / 3:.9f} {c + w:.9f}"


def large_fll(n_rules, n_terms, kind="mamdani", seed=0, hedges=True, trees=True,
              aggregation="Maximum", implication="Minimum"):
    """FLL text of a generated engine: 2 inputs of ``n_terms`` Triangle/Trapezoid terms,
    ``n_rules`` random rules (and-chains, or-chains and mixed trees, with hedges), one
    output: Mamdani with ``n_terms`` terms, or Takagi-Sugeno / Tsukamoto with one output
    term per rule (so fuzzylite 6 and pyfuzzylite 8 agree on it)."""
    rng = np.random.default_rng(seed)
    c = np.linspace(0.0, 1.0, n_terms)
    w = 1.5 / max(n_terms - 1, 1)
    lines = ["Engine: large"]
    for i in range(2):
        lines += [f"InputVariable: in{i}", "  enabled: true", "  range: 0.000 1.000",
                  "  lock-range: false"]
        lines += [f"  term: t{t} " + (_triangle if t % 3 else _trapezoid)(c[t], w)
                  for t in range(n_terms)]
    lines += ["OutputVariable: out", "  enabled: true", "  range: 0.000 1.000",
              "  lock-range: false", "  default: nan", "  lock-previous: false"]
    if kind == "mamdani":
        lines += [f"  aggregation: {aggregation}", "  defuzzifier: Centroid 100"]
        lines += [f"  term: o{t} " + (_triangle if t % 2 else _trapezoid)(c[t], w)
                  for t in range(n_terms)]
    else:
        lines += ["  aggregation: none",
                  f"  defuzzifier: WeightedAverage "
                  f"{'TakagiSugeno' if kind == 'ts' else 'Tsukamoto'}"]
        for r in range(n_rules):
            a, b = rng.uniform(0.05, 0.95, 2)
            if kind == "ts":
                lines.append(f"  term: o{r} Constant {a:.9f}" if r % 2 else
                             f"  term: o{r} Linear {a - 0.5:.9f} {b - 0.5:.9f} {a * b:.9f}")
            else:
                lo, hi = min(a, b), max(a, b) + 0.01
                lines.append(f"  term: o{r} Ramp {lo:.9f} {hi:.9f}" if r % 2 else
                             f"  term: o{r} Ramp {hi:.9f} {lo:.9f}")  # rising, falling
    lines += ["RuleBlock: rb", "  enabled: true", "  conjunction: Minimum",
              "  disjunction: Maximum",
              f"  implication: {implication if kind == 'mamdani' else 'none'}",
              "  activation: General"]
    words = ["", "", "very ", "somewhat ", "not "] if hedges else [""]

    def prop(i):
        return f"in{i} is {words[rng.integers(len(words))]}t{rng.integers(n_terms)}"

    for r in range(n_rules):
        form = rng.integers(3) if trees else 0
        if form == 0:
            ante = f"{prop(0)} and {prop(1)}"
        elif form == 1:
            ante = f"{prop(0)} or {prop(1)}"
        else:
            ante = f"({prop(0)} and {prop(1)}) or {prop(0)}"
        concl = f"o{rng.integers(n_terms) if trees else r % n_terms}" if kind == "mamdani" \
            else f"o{r}"
        lines.append(f"  rule: if {ante} then out is {concl}")
    return "\n".join(lines) + "\n"


def _pyfuzzylite(text, xs):
    fl = pytest.importorskip("fuzzylite", reason="pyfuzzylite 8 (the oracle) not installed")
    eng = fl.FllImporter().from_string(text)
    out = []
    for x in xs:
        for v, xi in zip(eng.input_variables, x):
            v.value = float(xi)
        eng.process()
        out.append([float(np.asarray(v.value).reshape(-1)[0]) for v in eng.output_variables])
    return np.asarray(out, float)


XS = np.random.default_rng(5).random((24, 2))


@pytest.mark.parametrize("kind,agg,impl", [
    ("mamdani", "Maximum", "Minimum"),
    ("mamdani", "AlgebraicSum", "AlgebraicProduct"),
    ("ts", None, None),
    ("tsukamoto", None, None),
])
def test_large_engine_matches_pyfuzzylite(kind, agg, impl):
    text = large_fll(600, 40, kind, aggregation=agg or "Maximum",
                     implication=impl or "Minimum")
    eng = fuzzy.load_fll(text)
    assert _engine.large(eng.structure) and eng.n_rules == 600
    ref = _pyfuzzylite(text, XS)
    got = fuzzy.evaluate(eng, XS, nan_policy="propagate")
    one = np.asarray(jax.vmap(fuzzy.make_inference(eng), in_axes=(None, 0))(
        eng.params, jnp.asarray(XS)))
    assert np.isfinite(ref).sum() >= 12  # most rows fire rules
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9, equal_nan=True)
    np.testing.assert_allclose(one, ref, rtol=0, atol=1e-9, equal_nan=True)


def _program_lines(text, batched=True):
    eng = fuzzy.load_fll(text)
    xs = jnp.zeros((8, 2))
    p = _packed.pack_params(eng.structure, eng.params)
    if batched:
        fn = jax.jit(_api._rows(eng.structure, 4))
    else:
        one = _api._single.__wrapped__(eng.structure).__wrapped__  # the jitted inner function
        fn = jax.jit(lambda q, x: jax.vmap(one, in_axes=(None, 0))(q, x))
    return fn.lower(p, xs).as_text().count("= stablehlo.")  # operations


@pytest.mark.parametrize("batched", [True, False], ids=["batch-minor", "one-sample"])
def test_program_size_independent_of_rules_and_terms(batched):
    """The lowered program of 10,000 rules has the operations of that of 100 rules, and 5,000
    terms per variable give the program of 50 (and-chains; the number of distinct rule
    forms and hedges is what the program grows with)."""
    small = _program_lines(large_fll(100, 50, hedges=False, trees=False), batched)
    many_rules = _program_lines(large_fll(10_000, 50, hedges=False, trees=False), batched)
    many_terms = _program_lines(large_fll(100, 5_000, hedges=False, trees=False), batched)
    # no growth (up to the padding of the last block of terms: a few operations); the
    # 5,000-term engine has fewer, since its 100 rules each conclude another term
    assert abs(many_rules - small) <= 0.02 * small
    assert many_terms <= 1.02 * small


def test_packed_params_vmap_and_grad():
    """Under a user's vmap and grad the params are packed in the trace: a sweep equals the
    loop, and the gradient matches central differences."""
    eng = fuzzy.load_fll(large_fll(200, 40, seed=3))
    g = fuzzy.make_batched_inference(eng)
    fires = np.isfinite(fuzzy.evaluate(eng, XS, nan_policy="propagate")[:, 0])
    xs = jnp.asarray(XS[fires])  # rows where a rule fires (else the output is NaN)
    assert xs.shape[0] >= 12
    scale = jnp.asarray([1.0, 0.97, 1.03])

    def scaled(s):  # every term of input 0 scaled by s, every rule weight by s / 1.05
        ins = list(eng.params.inputs)
        ins[0] = ins[0]._replace(terms=tuple(jnp.asarray(t) * s for t in ins[0].terms))
        return eng.params._replace(inputs=tuple(ins), weights=tuple(
            jnp.asarray(w) * s / 1.05 for w in eng.params.weights))

    swept = jax.vmap(lambda s: g(scaled(s), xs))(scale)
    for k, s in enumerate(scale):
        np.testing.assert_allclose(swept[k], g(scaled(s), xs), rtol=0, atol=1e-12,
                                   equal_nan=True)

    def loss(s):  # through the weights only (the input terms' gradient is sweep-tested)
        return jnp.sum(g(jax.lax.stop_gradient(scaled(1.01))._replace(
            weights=scaled(s).weights), xs))

    s0, h = 1.01, 1e-6
    fd = (loss(s0 + h) - loss(s0 - h)) / (2 * h)
    assert np.isfinite(float(jax.grad(loss)(s0)))
    np.testing.assert_allclose(float(jax.grad(loss)(s0)), float(fd), rtol=1e-4, atol=1e-6)


def test_exact_centroid_refuses_many_terms():
    eng = fuzzy.load_fll(large_fll(100, 80, hedges=False, trees=False))
    with pytest.raises(ValueError, match="at most 64"):
        eng.with_defuzzifier("ExactCentroid")
