"""``semantics="fuzzylite6" | "fuzzylite8"``: the static switch and every difference it makes.

Oracles: pyfuzzylite 8.0.6 (``fuzzylite``, importorskip: not a CI dependency) for
``"fuzzylite8"``, its engines built from the same FLL text (or, for formula norms and
hedges, from pyfuzzylite objects); hand calculations for ``"fuzzylite6"`` where noted.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ds_jax import fuzzy
from ds_jax.fuzzy import _terms

SMALL = """Engine: e
InputVariable: x
  range: 0 1
  term: low Triangle 0 0 1
  term: high Triangle 0 1 1
OutputVariable: y
  range: 0 1
  aggregation: Maximum
  defuzzifier: Centroid 100
  term: low Triangle 0 0 1
  term: high Triangle 0 1 1
RuleBlock:
  implication: Minimum
  rule: if x is low then y is low
  rule: if x is high then y is high
"""


def _pyfl():
    return pytest.importorskip("fuzzylite", reason="pyfuzzylite 8 (the oracle) not installed")


def _pyfl_eval(fe, xs, vector=True):
    """pyfuzzylite engine ``fe`` at the rows ``xs`` (n, n_inputs): (n, n_outputs)."""
    if vector:
        for i, v in enumerate(fe.input_variables):
            v.value = xs[:, i]
        fe.process()
        return np.stack([np.broadcast_to(o.value, (len(xs),)) for o in fe.output_variables], 1)
    out = []
    for row in xs:  # activation methods other than General take one sample at a time
        for i, v in enumerate(fe.input_variables):
            v.value = row[i]
        fe.process()
        out.append([float(np.asarray(o.value).reshape(-1)[-1]) for o in fe.output_variables])
    return np.asarray(out)


def _same(got, ref, tol=1e-9):
    got, ref = np.asarray(got, float), np.asarray(ref, float)
    assert np.array_equal(np.isnan(got), np.isnan(ref)), (got, ref)
    ok = ~np.isnan(ref)
    assert np.abs(got[ok] - ref[ok]).max(initial=0.0) <= tol, np.abs(got[ok] - ref[ok]).max()


def test_semantics_is_static_and_validated():
    e6 = fuzzy.load_fll(SMALL)
    e8 = fuzzy.load_fll(SMALL, semantics="fuzzylite8")
    assert e6.structure.semantics == "fuzzylite6"
    assert e8.structure.semantics == "fuzzylite8"
    assert e6.structure != e8.structure  # a different static jit key
    assert e6.with_semantics("fuzzylite8").structure == e8.structure
    for bad in ("fuzzylite7", "", None, 8):
        with pytest.raises(ValueError, match="semantics must be one of"):
            fuzzy.load_fll(SMALL, semantics=bad)
    with pytest.raises(ValueError, match="semantics"):
        e6.with_semantics("fl8")


@pytest.mark.parametrize("semantics", fuzzy.SEMANTICS)
def test_jit_vmap_grad_under_both(semantics):
    eng = fuzzy.load_fll(SMALL, semantics=semantics)
    f = jax.jit(fuzzy.make_inference(eng))
    xs = jnp.array([[0.25], [0.5], [0.75]])
    ys = jax.vmap(f, in_axes=(None, 0))(eng.params, xs)
    # symmetric engine: y(0.5) is the centre of the range (hand calculation)
    assert abs(float(ys[1, 0]) - 0.5) < 1e-9
    assert float(ys[0, 0]) < 0.5 < float(ys[2, 0])
    g = jax.grad(lambda p: f(p, xs[0])[0])(eng.params)
    assert all(np.isfinite(np.asarray(leaf)).all() for leaf in jax.tree.leaves(g))
    batched = fuzzy.make_batched_inference(eng)(eng.params, xs)
    _same(batched, ys, 1e-12)


# ------------------------------------------------------------------ weighted grouping

TSK = """Engine: tsk
InputVariable: x
  range: 0 1
  term: low Triangle 0 0 1
  term: high Triangle 0 1 1
"""
TSK_OUT = """OutputVariable: y{k}
  range: 0 1
  aggregation: {agg}
  defuzzifier: {defuzz} {kind}
  default: nan
  term: a {a}
  term: b {b}
RuleBlock: r{k}
  implication: none
  activation: General
  rule: if x is low then y{k} is a
  rule: if x is high then y{k} is a
  rule: if x is high then y{k} is b with {w}
"""
XS = np.linspace(0.0, 1.0, 11)[:, None]
WEIGHTED = [(agg, d) for agg in ("Maximum", "none", "AlgebraicSum")
            for d in ("WeightedAverage", "WeightedSum")]


def _tsk(kind, a, b, w, cases):
    return TSK + "".join(TSK_OUT.format(k=k, agg=agg, defuzz=d, kind=kind, a=a, b=b, w=w)
                         for k, (agg, d) in enumerate(cases))


def test_weighted_groups_activations_per_term():
    fl = _pyfl()
    text = _tsk("TakagiSugeno", "Constant 0.2", "Constant 0.9", 0.5, WEIGHTED)
    ref = _pyfl_eval(fl.FllImporter().from_string(text), XS)
    got8 = fuzzy.evaluate(fuzzy.load_fll(text, semantics="fuzzylite8"), XS)
    _same(got8, ref)
    # fuzzylite 6: every activation its own (w, z) (hand calculation)
    lo, hi = 1.0 - XS[:, 0], XS[:, 0]
    num = 0.2 * lo + 0.2 * hi + 0.9 * 0.5 * hi
    den = lo + hi + 0.5 * hi
    got6 = fuzzy.evaluate(fuzzy.load_fll(text), XS)
    for k, (agg, d) in enumerate(WEIGHTED):
        _same(got6[:, k], num / den if d == "WeightedAverage" else num, 1e-12)
        if agg == "Maximum":
            assert np.abs(got8[:, k] - got6[:, k]).max() > 1e-2  # the difference is real


def test_tsukamoto_groups_and_sshape_inverse_outside_height():
    fl = _pyfl()
    # a rule weight of 1.5 takes the degree of 'b' above its height: NaN in pyfuzzylite 8
    text = _tsk("Tsukamoto", "SShape 0.1 0.9", "ZShape 0.2 0.8", 1.5, WEIGHTED[:2])
    ref = _pyfl_eval(fl.FllImporter().from_string(text), XS)
    assert np.isnan(ref).any() and not np.isnan(ref).all()
    _same(fuzzy.evaluate(fuzzy.load_fll(text, semantics="fuzzylite8"), XS), ref)
    assert not np.isnan(fuzzy.evaluate(fuzzy.load_fll(text), XS)).any()  # fl6 clamps


@pytest.mark.parametrize("kind,params", [("SShape", (0.1, 0.9, 0.8)), ("ZShape", (0.2, 0.7, 1.0)),
                                         ("Arc", (0.2, 0.8, 0.9)), ("Arc", (0.8, 0.1, 1.0))])
def test_tsukamoto_inverses(kind, params):
    fl = _pyfl()
    y = np.linspace(-0.5, 1.5, 41)
    ref = getattr(fl, kind)("t", *params).tsukamoto(y)
    got = _terms.tsukamoto_fn(kind, "fuzzylite8")(np.array(params), y, 0.0, 1.0)
    _same(got, ref, 1e-12)
    if kind in ("SShape", "ZShape"):  # fuzzylite 6 clamps: the ends of the term
        got6 = np.asarray(_terms.tsukamoto_fn(kind, "fuzzylite6")(np.array(params), y, 0, 1))
        assert np.isfinite(got6).all()
        assert np.allclose(got6[y > params[2]], params[1] if kind == "SShape" else params[0])


# ------------------------------------------------------------------ terms

TERMS = [
    ("Triangle", (0.2, 0.5, 0.8)), ("Triangle", (0.2, 0.2, 0.8)), ("Trapezoid", (0.1, 0.3, 0.5, 0.9)),
    ("Rectangle", (0.3, 0.6)), ("Ramp", (0.2, 0.7)), ("Ramp", (0.7, 0.2)), ("Ramp", (0.5, 0.5)),
    ("SShape", (0.2, 0.8)), ("ZShape", (0.2, 0.8)), ("PiShape", (0.1, 0.3, 0.6, 0.9)),
    ("Cosine", (0.5, 0.4)), ("Concave", (0.4, 0.6)), ("Concave", (0.6, 0.4)),
    ("GaussianProduct", (0.3, 0.1, 0.6, 0.2)), ("Bell", (0.5, 0.2, 2.0)),
    ("Arc", (0.2, 0.8)), ("Arc", (0.8, 0.2)), ("Binary", (0.5, np.inf)), ("Binary", (0.5, -np.inf)),
    ("Binary", (0.4, 0.9)), ("SemiEllipse", (0.2, 0.7)), ("SemiEllipse", (0.7, 0.2)),
]


@pytest.mark.parametrize("kind,params", TERMS, ids=[f"{k}{p}" for k, p in TERMS])
def test_term_memberships_vs_pyfuzzylite(kind, params):
    fl = _pyfl()
    # the break points themselves and points 1e-7 beside them, where fuzzylite 6's
    # tolerant comparisons answer otherwise
    fin = [p for p in params if np.isfinite(p)]
    pts = np.resize(fin, 4)  # a fixed shape: one compile of each operation for all kinds
    x = np.concatenate([np.linspace(-0.2, 1.2, 57), pts, pts + 1e-7, pts - 1e-7, [np.nan]])
    for height in (1.0, 0.7):
        ref = getattr(fl, kind)("t", *params, height).membership(x)
        got = fuzzy.membership(kind, np.array([*params, height]), x, semantics="fuzzylite8")
        _same(got, ref, 1e-12)
    # fuzzylite 6 spellings agree away from the 1e-6 neighbourhoods of the break points
    far = np.all(np.abs(x[:, None] - np.asarray(fin)[None]) > 1e-5, axis=1) & ~np.isnan(x)
    got6 = fuzzy.membership(kind, np.array([*params, 0.7]), x[far])
    if kind == "Ramp" and params[0] == params[1]:
        assert np.all(np.asarray(got6) == 0.0) and np.isnan(ref).all()  # fl6 0, fl8 NaN
    else:
        _same(got6, ref[far], 1e-12)


def test_discrete_interpolates_as_numpy_in_fl8():
    fl = _pyfl()
    pts = [0.0, 0.0, 0.3, 1.0, 0.3000004, 0.2, 1.0, 0.5]
    x = np.array([0.1, 0.3, 0.3000001, 0.3000002, 0.3000004, 0.7, 1.5, -1.0])
    ref = fl.Discrete("d", fl.Discrete.to_xy(pts[0::2], pts[1::2])).membership(x)
    got = fuzzy.membership("Discrete", np.array(pts + [1.0]), x, semantics="fuzzylite8")
    _same(got, ref, 1e-12)


# ------------------------------------------------------------------ integral defuzzifiers

MAMDANI = """Engine: m
InputVariable: x
  range: 0 1
  term: low Triangle 0 0 0.6
  term: high Triangle 0.4 1 1
"""
MAMDANI_OUT = """OutputVariable: y{k}
  range: 0 1
  aggregation: Maximum
  defuzzifier: {defuzz} 200
  default: {default}
  term: a Trapezoid 0 0.1 0.3 0.5
  term: b {b}
RuleBlock: r{k}
  implication: Minimum
  activation: General
  rule: if x is low then y{k} is a
  rule: if x is high then y{k} is b
"""
INTEGRAL = ["Bisector", "SmallestOfMaximum", "LargestOfMaximum", "MeanOfMaximum", "Centroid"]


@pytest.mark.parametrize("b,default", [("Rectangle 0.6 0.9", "nan"), ("Ramp 0.5 0.5", "0.25")])
def test_integral_defuzzifiers_and_nan_sets(b, default):
    fl = _pyfl()
    # Ramp 0.5 0.5 is NaN everywhere in pyfuzzylite 8, so where rule 2 fires the set is
    # all NaN: the maxima defuzzifiers and the Bisector give NaN, then the default
    text = MAMDANI + "".join(MAMDANI_OUT.format(k=k, defuzz=d, b=b, default=default)
                             for k, d in enumerate(INTEGRAL))
    xs = np.linspace(0.0, 1.0, 21)[:, None]
    ref = _pyfl_eval(fl.FllImporter().from_string(text), xs)
    _same(fuzzy.evaluate(fuzzy.load_fll(text, semantics="fuzzylite8"), xs), ref, 1e-9)


# ------------------------------------------------------------------ activation methods

ACT = """Engine: a
InputVariable: x
  range: 0 1
  term: t0 Triangle 0 0 0.5
  term: t1 Triangle 0 0.3 0.7
  term: t2 Triangle 0.2 0.5 0.8
  term: t3 Triangle 0.4 0.7 1
  term: t4 Triangle 0.5 1 1
"""
ACT_OUT = """OutputVariable: y{k}
  range: 0 1
  aggregation: Maximum
  defuzzifier: Centroid 100
  default: nan
  term: c0 Triangle 0 0.1 0.3
  term: c1 Triangle 0.2 0.3 0.5
  term: c2 Triangle 0.4 0.5 0.6
  term: c3 Triangle 0.5 0.7 0.8
  term: c4 Triangle 0.7 0.9 1
RuleBlock: r{k}
  conjunction: Minimum
  implication: Minimum
  activation: {act}
  rule: if x is t0 then y{k} is c0
  rule: if x is t1 then y{k} is c1
  rule: if x is t2 then y{k} is c2 with 0.8
  rule: if x is t3 then y{k} is c3
  rule: if x is t4 then y{k} is c4
"""
ACTIVATIONS = ["First", "First 2 0.3", "Last 2 0", "Highest 2", "Lowest 2", "Proportional",
               "Threshold >= 0.4", "Threshold != 0.5", "Threshold < 0.6"]


def _act(acts):
    return ACT + "".join(ACT_OUT.format(k=k, act=a) for k, a in enumerate(acts))


def test_activation_methods_vs_pyfuzzylite():
    fl = _pyfl()
    text = _act(ACTIVATIONS)
    xs = np.linspace(0.0, 1.0, 23)[:, None]
    ref = _pyfl_eval(fl.FllImporter().from_string(text), xs, vector=False)
    eng = fuzzy.load_fll(text, semantics="fuzzylite8")
    _same(fuzzy.evaluate(eng, xs), ref, 1e-9)
    assert fuzzy.load_fll(fuzzy.write_fll(eng), semantics="fuzzylite8").structure == eng.structure


def test_activation_highest_fl6_hand_calculation():
    # TSK constants: Highest 1 gives the constant of the rule of largest degree
    text = """Engine: h
InputVariable: x
  range: 0 1
  term: low Ramp 1 0
  term: high Ramp 0 1
OutputVariable: y
  range: 0 10
  aggregation: none
  defuzzifier: WeightedAverage TakagiSugeno
  term: a Constant 2
  term: b Constant 7
RuleBlock:
  activation: Highest 1
  rule: if x is low then y is a
  rule: if x is high then y is b
"""
    xs = np.array([[0.1], [0.4], [0.6], [0.9]])
    _same(fuzzy.evaluate(fuzzy.load_fll(text), xs)[:, 0], [2, 2, 7, 7], 1e-12)


@pytest.mark.parametrize("bad,match", [("First 1", "two parameters"), ("Highest x", "number"),
                                       ("Threshold => 0.1", "comparator"),
                                       ("Fastest", "unknown activation"),
                                       ("Proportional 1", "no parameters")])
def test_activation_errors(bad, match):
    with pytest.raises(fuzzy.FllError, match=match):
        fuzzy.load_fll(_act([bad]))


# ------------------------------------------------------------------ formula norms, hedges

FORMULA = """Engine: f
{hedge}InputVariable: x
  range: 0 1
  term: low Triangle 0 0 0.7
  term: mid Triangle 0.1 0.5 0.9
  term: high Triangle 0.3 1 1
InputVariable: z
  range: 0 1
  term: low Ramp 1 0
  term: high Ramp 0 1
OutputVariable: y
  range: 0 1
  aggregation: {agg}
  defuzzifier: Centroid 100
  default: nan
  term: a Triangle 0 0.2 0.4
  term: b Trapezoid 0.3 0.4 0.6 0.8
  term: c Triangle 0.6 0.9 1
RuleBlock: r
  conjunction: {conj}
  disjunction: {disj}
  implication: {impl}
  activation: General
  rule: if x is {h} low and z is high then y is a
  rule: if x is mid or z is low then y is b
  rule: if x is high and z is {h} high then y is c
"""
EXT = FORMULA.format(hedge="hedge: cube HedgeFunction x^3\n", agg="SNormFunction a+b-a*b",
                     conj="TNormFunction a*b", disj="SNormFunction max(a,b)",
                     impl="TNormFunction a*b", h="cube")


@pytest.mark.parametrize("semantics", fuzzy.SEMANTICS)
def test_formula_norms_and_hedges_vs_pyfuzzylite(semantics):
    fl = _pyfl()
    std = FORMULA.format(hedge="", agg="AlgebraicSum", conj="Minimum", disj="Maximum",
                         impl="Minimum", h="very")
    fe = fl.FllImporter().from_string(std)
    blk = fe.rule_block(0)
    blk.conjunction = fl.NormFunction(fl.Function.create("c", "a*b"))
    blk.disjunction = fl.NormFunction(fl.Function.create("d", "max(a,b)"))
    blk.implication = fl.NormFunction(fl.Function.create("i", "a*b"))
    fe.output_variable(0).aggregation = fl.NormFunction(fl.Function.create("g", "a+b-a*b"))
    cube = fl.HedgeFunction(fl.Function.create("cube", "x^3"))
    for rule in blk.rules:  # 'very' stands where the rules of EXT say 'cube'
        for node in (rule.antecedent.expression.left, rule.antecedent.expression.right):
            if node.hedges:
                node.hedges = [cube]
    xs = np.random.default_rng(0).uniform(0.0, 1.0, (25, 2))
    ref = _pyfl_eval(fe, xs, vector=False)
    eng = fuzzy.load_fll(EXT, semantics=semantics)
    # fuzzylite 6 drops activations below 1e-6 (Rule::trigger), pyfuzzylite 8 keeps them
    _same(fuzzy.evaluate(eng, xs), ref, 1e-9 if semantics == "fuzzylite8" else 1e-6)
    text = fuzzy.write_fll(eng)
    assert "hedge: cube HedgeFunction x^3" in text and "TNormFunction a*b" in text
    again = fuzzy.load_fll(text, semantics=semantics)
    assert again.structure == eng.structure
    # an engine without them writes plain fuzzylite FLL
    plain = fuzzy.write_fll(fuzzy.load_fll(std))
    assert "Function" not in plain and "hedge:" not in plain


@pytest.mark.parametrize("text,match", [
    (EXT.replace("TNormFunction a*b", "TNormFunction a*c", 1), "may read only a and b"),
    (EXT.replace("SNormFunction max(a,b)", "TNormFunction max(a,b)"), "unknown S-norm"),
    (EXT.replace("HedgeFunction x^3", "HedgeFunction y^3"), "may read only x"),
    (EXT.replace("hedge: cube", "hedge: very"), "hedge name is taken"),
    (EXT.replace("HedgeFunction x^3", "HedgeFunction x^"), "cube"),
    (EXT.replace("hedge: cube HedgeFunction x^3\n", "") + "hedge: cube HedgeFunction x\n",
     "right after 'Engine:'"),
])
def test_formula_errors_name_line_and_token(text, match):
    with pytest.raises(fuzzy.FllError, match=match) as err:
        fuzzy.load_fll(text)
    assert err.value.line is not None


# ------------------------------------------------------------------ Function constants

@pytest.mark.parametrize("formula", ["~x^2", "x+inf", "~(x-1)*2", "2^~x", "nan*x+1", "~x*~x",
                                     "max(x,inf)-inf", "x*~inf", "x**2*3", "2**~x"])
def test_function_constants_and_tilde_vs_pyfuzzylite(formula):
    fl = _pyfl()
    want = float(fl.Function.create("f", formula).evaluate({"x": 1.5}))
    got = float(fuzzy.parse_expression(formula)({"x": 1.5}))
    assert (np.isnan(want) and np.isnan(got)) or got == want


@pytest.mark.parametrize("semantics", fuzzy.SEMANTICS)
def test_function_term_with_constants_in_an_engine(semantics):
    text = SMALL.replace("term: high Triangle 0 1 1\nRuleBlock", "term: high Function "
                         "min(~x*~1, inf) + 0*nan^0\nRuleBlock")
    eng = fuzzy.load_fll(text, semantics=semantics)
    mu = fuzzy.evaluate(eng, [[1.0]])  # 'high' is min(x, inf) + 0 = x: the hand value
    ref = fuzzy.evaluate(fuzzy.load_fll(SMALL, semantics=semantics), [[1.0]])
    _same(mu, ref, 1e-9)


# ------------------------------------------------------------------ ONNX export refuses

def test_onnx_export_refuses_what_it_cannot_compute():
    from ds_jax.edge import _fuzzy_onnx

    arc = SMALL.replace("term: high Triangle 0 1 1\nRuleBlock", "term: high Arc 0 1\nRuleBlock")
    cases = [
        (fuzzy.load_fll(SMALL, semantics="fuzzylite8"), "semantics 'fuzzylite8'"),
        (fuzzy.load_fll(SMALL.replace("implication: Minimum", "implication: Minimum\n"
                                      "  activation: Highest 1")), r"activation only"),
        (fuzzy.load_fll(arc), "cannot export term Arc"),
        (fuzzy.load_fll(SMALL.replace("implication: Minimum", "implication: TNormFunction a*b")),
         "cannot export T-norm 'TNormFunction a\\*b'"),
        (fuzzy.load_fll(EXT), "cannot export"),
    ]
    for eng, match in cases:
        with pytest.raises(ValueError, match=match):
            _fuzzy_onnx.engine_graph(eng)
    _fuzzy_onnx.engine_graph(fuzzy.load_fll(SMALL))  # the plain engine still exports


def test_large_engine_forms_vs_pyfuzzylite():
    # more than UNROLL_MAX terms and activations per output: the packed-term, segment and
    # scanned forms of the engine, under fuzzylite8
    fl = _pyfl()
    rng = np.random.default_rng(1)
    c = np.linspace(0.0, 1.0, 40)
    lines = ["Engine: big", "InputVariable: x", "  range: 0 1"]
    lines += [f"  term: i{k} Triangle {v - 0.05:.6f} {v:.6f} {v + 0.05:.6f}" for k, v in enumerate(c)]
    outs = [("WeightedAverage", "none", lambda k: f"Constant {rng.uniform():.6f}"),
            ("WeightedAverage Tsukamoto", "AlgebraicSum",
             lambda k: f"Ramp {rng.uniform(0, 0.4):.6f} {rng.uniform(0.6, 1):.6f}"),
            ("Centroid 200", "Maximum", lambda k: f"Triangle {k / 36:.6f} {(k + 0.5) / 36:.6f} "
                                                  f"{(k + 1) / 36:.6f}")]
    for j, (defuzz, agg, term) in enumerate(outs):
        lines += [f"OutputVariable: y{j}", "  range: 0 1", f"  aggregation: {agg}",
                  f"  defuzzifier: {defuzz}", "  default: nan"]
        lines += [f"  term: o{k} {term(k)}" for k in range(36)]
    for j in range(len(outs)):
        lines += [f"RuleBlock: r{j}", "  conjunction: Minimum", "  implication: Minimum",
                  "  activation: General"]
        lines += [f"  rule: if x is i{r % 40} then y{j} is o{rng.integers(36)} with "
                  f"{rng.uniform(0.3, 1):.4f}" for r in range(80)]
    text = "\n".join(lines) + "\n"
    xs = np.linspace(0.0, 1.0, 57)[:, None]
    ref = _pyfl_eval(fl.FllImporter().from_string(text), xs)
    _same(fuzzy.evaluate(fuzzy.load_fll(text, semantics="fuzzylite8"), xs), ref, 1e-12)
