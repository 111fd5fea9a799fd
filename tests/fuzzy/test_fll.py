"""FLL reader/writer: round trips, both dialects, resolutions, errors and fuzzing.

Oracles: the 39 example engines of fuzzylite 6.0 (round trip through ``write_fll``);
hand-written 5.x and 6.x texts of one engine; the error contract of ``load_fll``
(``FllError`` with ``line``/``token``) and of ``evaluate`` (``ValueError``); hypothesis
garbage and mutations of valid FLL (only ``Engine`` or ``FllError`` may come out).
"""

from __future__ import annotations

import dataclasses
import math
import random

import jax
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ds_jax import fuzzy
from ds_jax.fuzzy import FllError, _fll

from ..conftest import DATA, data_path

ROOT6 = ("fuzzylite", "fuzzylite-6.0")


def _examples():
    root = DATA.joinpath(*ROOT6)
    rels = sorted(p.relative_to(root).as_posix() for p in root.rglob("*.fll")) \
        if root.exists() else []
    return rels or ["no-data"]


EXAMPLES = _examples()

# write_fll renders rules canonically; Structure keeps the raw rule line, so these differ
# in Rule.text only (whitespace, 'with 1.0', '0.500', implicit parentheses)
RAW_TEXT_DIFFERS = {
    "hybrid/tipper.fll", "mamdani/Laundry.fll", "mamdani/octave/investment_portfolio.fll",
    "takagi-sugeno/approximation.fll", "takagi-sugeno/matlab/slbb.fll",
    "takagi-sugeno/matlab/slcp.fll",
}
# fuzzylite's own examples: juggler.fll has nine terms named out1mf, and its .fld is
# fuzzylite C++'s, which binds rules to the first of them
FIRST = {"duplicate_terms": "first"}


def _load_example(rel):
    if rel == "no-data":
        data_path(*ROOT6)
    return fuzzy.load_fll(data_path(*ROOT6, rel), **FIRST)


def _without_rule_text(structure):
    blocks = tuple(dataclasses.replace(b, rules=tuple(dataclasses.replace(r, text="")
                                                      for r in b.rules))
                   for b in structure.blocks)
    return dataclasses.replace(structure, blocks=blocks)


def _params_equal(a, b):
    la, ta = jax.tree.flatten(a)
    lb, tb = jax.tree.flatten(b)
    assert ta == tb
    for x, y in zip(la, lb):
        x, y = np.asarray(x), np.asarray(y)
        assert x.dtype == y.dtype and x.shape == y.shape
        np.testing.assert_array_equal(x, y)  # NaN == NaN here


def _names(eng):
    S = eng.structure
    return (eng.name, eng.input_names, eng.output_names,
            [[t.name for t in v.terms] for v in S.inputs + S.outputs],
            [b.name for b in S.blocks])


@pytest.mark.parametrize("rel", EXAMPLES)
def test_write_fll_round_trip(rel):
    eng = _load_example(rel)
    text = fuzzy.write_fll(eng)
    back = fuzzy.load_fll(text, **FIRST)
    assert _names(back) == _names(eng)
    assert _without_rule_text(back.structure) == _without_rule_text(eng.structure)
    _params_equal(back.params, eng.params)
    assert fuzzy.write_fll(back) == text  # the canonical text is a fixed point


@pytest.mark.parametrize("rel", EXAMPLES)
def test_write_fll_round_trip_structure_is_identical(rel):
    eng = _load_example(rel)
    assert fuzzy.load_fll(fuzzy.write_fll(eng), **FIRST).structure == eng.structure


@pytest.mark.parametrize("rel", ["mamdani/SimpleDimmer.fll", "takagi-sugeno/approximation.fll",
                                 "hybrid/tipper.fll"])
def test_write_fll_round_trip_evaluates_identically(rel):
    eng = _load_example(rel)
    back = fuzzy.load_fll(fuzzy.write_fll(eng))
    lo, hi = np.array([np.asarray(v.range) for v in eng.params.inputs]).T
    xs = lo + (hi - lo) * np.random.default_rng(0).uniform(0.01, 0.99, (20, lo.size))
    y, y2 = fuzzy.evaluate(eng, xs), fuzzy.evaluate(back, xs)
    assert np.isfinite(y).all()
    np.testing.assert_array_equal(y2, y)


def test_write_fll_to_path_and_dialect5(tmp_path):
    eng = fuzzy.load_fll(SIX)
    out = tmp_path / "e.fll"
    text = fuzzy.write_fll(eng, path=out)
    assert out.read_text(encoding="utf-8") == text == eng.to_fll()
    five = fuzzy.write_fll(eng, dialect=5)
    assert "accumulation: AlgebraicSum" in five and "activation: AlgebraicProduct" in five
    assert fuzzy.load_fll(five).structure == fuzzy.load_fll(FIVE).structure
    with pytest.raises(TypeError, match="must be a ds_jax.fuzzy.Engine"):
        fuzzy.write_fll(eng.structure)


# ---------------------------------------------------------------------------------------
# dialects and resolutions
# ---------------------------------------------------------------------------------------

_TERMS = """  term: low Triangle 0.000 0.250 0.500
  term: mid Triangle 0.250 0.500 0.750
  term: high Triangle 0.500 0.750 1.000
"""
_RULES = """  rule: if x is low and z is high then y is high
  rule: if x is mid or z is mid then y is mid
  rule: if x is high then y is low with 0.7
"""
_INPUTS = ("InputVariable: x\n  enabled: true\n  range: 0.000 1.000\n" + _TERMS
           + "InputVariable: z\n  enabled: true\n  range: 0.000 1.000\n" + _TERMS)
FIVE = ("Engine: dialect\n" + _INPUTS
        + "OutputVariable: y\n  enabled: true\n  range: 0.000 1.000\n"
        "  accumulation: AlgebraicSum\n  defuzzifier: Centroid 50\n  default: nan\n"
        "  lock-previous: false\n  lock-range: false\n" + _TERMS
        + "RuleBlock: \n  enabled: true\n  conjunction: Minimum\n  disjunction: Maximum\n"
        "  activation: AlgebraicProduct\n" + _RULES)
SIX = ("Engine: dialect\n" + _INPUTS
       + "OutputVariable: y\n  enabled: true\n  range: 0.000 1.000\n  lock-range: false\n"
       "  aggregation: AlgebraicSum\n  defuzzifier: Centroid 50\n  default: nan\n"
       "  lock-previous: false\n" + _TERMS
       + "RuleBlock: \n  enabled: true\n  conjunction: Minimum\n  disjunction: Maximum\n"
       "  implication: AlgebraicProduct\n  activation: General\n" + _RULES)


def test_both_dialects_read_the_same_engine():
    five, six = fuzzy.load_fll(FIVE), fuzzy.load_fll(SIX)
    assert (five.structure.dialect, six.structure.dialect) == (5, 6)
    for e in (five, six):
        assert e.structure.blocks[0].implication == "AlgebraicProduct"
        assert e.structure.outputs[0].aggregation == "AlgebraicSum"
    assert dataclasses.replace(five.structure, dialect=6) == six.structure
    _params_equal(five.params, six.params)
    xs = np.random.default_rng(1).uniform(0, 1, (20, 2))
    y5, y6 = fuzzy.evaluate(five, xs), fuzzy.evaluate(six, xs)
    assert np.isfinite(y6).all()
    np.testing.assert_array_equal(y5, y6)


@pytest.mark.parametrize("default", [None, 37, 1000])
def test_default_resolution_applies_when_the_line_has_none(default):
    text = SIX.replace("defuzzifier: Centroid 50", "defuzzifier: Centroid")
    kw = {} if default is None else {"default_resolution": default}
    assert fuzzy.load_fll(text, **kw).structure.outputs[0].resolution == (default or 100)
    # a stated resolution wins
    assert fuzzy.load_fll(SIX, **kw).structure.outputs[0].resolution == 50
    with pytest.raises(ValueError, match="default_resolution must be an int"):
        fuzzy.load_fll(text, default_resolution=0)


# ---------------------------------------------------------------------------------------
# load errors
# ---------------------------------------------------------------------------------------


def _error(text):
    with pytest.raises(FllError) as info:
        fuzzy.load_fll(text)
    return info.value


def test_syntax_error_names_line_and_token():
    lines = SIX.splitlines()
    n = lines.index("  range: 0.000 1.000") + 1
    lines[n - 1] = "  range: 0.000 abc"
    e = _error("\n".join(lines))
    assert (e.line, e.token) == (n, "abc")
    assert f"line {n}" in str(e) and "'abc'" in str(e) and "expected a number" in str(e)
    assert isinstance(e, ValueError)


@pytest.mark.parametrize("rule,token,what", [
    ("if w is low then y is high", "w", "unknown variable"),
    ("if x is medium then y is high", "medium", "unknown term of variable 'x'"),
    ("if x is low then q is high", "q", "unknown output variable"),
    ("if x is low then y is very", "<end>", "rule ends early"),
    ("if x is low y is high", "y", "expected 'and', 'or' or 'then'"),
    ("x is low then y is high", "x", "a rule starts with 'if'"),
    ("if x is low then y is high with 0.5 extra", "extra", "unexpected text after"),
])
def test_rule_errors_name_the_token(rule, token, what):
    text = SIX.replace("  rule: if x is high then y is low with 0.7", f"  rule: {rule}")
    e = _error(text)
    assert e.token == token and what in str(e)
    assert e.line == text.splitlines().index(f"  rule: {rule}") + 1


def test_and_or_need_conjunction_disjunction():
    e = _error(SIX.replace("conjunction: Minimum", "conjunction: none"))
    assert e.token == "and" and "conjunction is none" in str(e)
    e = _error(SIX.replace("disjunction: Maximum", "disjunction: none"))
    assert e.token == "or" and "disjunction is none" in str(e)


def test_term_out_of_order_names_the_term():
    text = SIX.replace("  term: mid Triangle 0.250 0.500 0.750",
                       "  term: mid Triangle 0.250 0.800 0.750", 1)
    e = _error(text)
    assert e.token == "mid" and "'mid'" in str(e) and "vertexB <= vertexC" in str(e)
    assert e.line == text.splitlines().index("  term: mid Triangle 0.250 0.800 0.750") + 1


@pytest.mark.parametrize("old,new,token,what", [
    ("  range: 0.000 1.000", "  range: 0.000", "0.000", "range needs two numbers"),
    ("Centroid 50", "Centroid 2.5", "2.5", "resolution must be an integer"),
    ("Centroid 50", "Centroid 100000000", "100000000", "resolution must be an integer"),
    ("Centroid 50", "Centroidal", "Centroidal", "unknown defuzzifier"),
    ("aggregation: AlgebraicSum", "aggregation: Sum", "Sum", "unknown S-norm"),
    ("  enabled: true", "  enabled: yes", "yes", "expected true or false"),
    ("  enabled: true", "  colour: red", "colour", "unknown key"),
    ("Triangle 0.000 0.250 0.500", "Triangel 0.000 0.250 0.500", "Triangel",
     "unknown term kind"),
    ("Triangle 0.000 0.250 0.500", "Triangle 0.000 0.250", "low", "expects 3 or 4"),
    ("activation: General", "activation: Fastest", "Fastest", "activation method"),
    ("InputVariable: z", "InputVariable: x", "x", "duplicate variable name"),
    ("OutputVariable: y", "OutputVariable: x", "x", "both an input and an output"),
])
def test_other_load_errors(old, new, token, what):
    e = _error(SIX.replace(old, new, 1))
    assert e.token == token and what in str(e), str(e)


def test_not_fll_and_missing_files():
    e = _error("# a comment\nhello\nworld\n")
    assert e.line == 2 and e.token is None and "hello" not in str(e)
    assert "is not an FLL engine" in str(e) and "should start with 'Engine:'" in str(e)
    e = _error("Engine: dialect".join(SIX.split("Engine: dialect")).replace(
        "Engine: dialect", "range: 0 1", 1))
    assert e.line == 1 and e.token is None and "is not an FLL engine" in str(e)
    with pytest.raises(FileNotFoundError, match="no_such_engine.fll"):
        fuzzy.load_fll("no_such_engine.fll")
    empty = fuzzy.load_fll("Engine: lonely")  # one line starting with Engine: is text
    assert empty.name == "lonely" and empty.input_names == ()


def _many_rules(n):
    head = SIX.split("  rule:")[0]
    return head + "".join("  rule: if x is low then y is high\n" for _ in range(n))


def test_rule_count_limit_refused_quickly():
    text = _many_rules(200_001)
    e = _error(text)
    assert f"more than {_fll.MAX_RULES} rules" in str(e)
    assert e.line == SIX.split("  rule:")[0].count("\n") + _fll.MAX_RULES + 1


def test_text_and_variable_limits_are_enforced():
    with pytest.raises(ValueError, match=f"longer than {_fll.MAX_TEXT}"):
        fuzzy.load_fll("Engine: big\n" + " " * _fll.MAX_TEXT)
    many = "Engine: v\n" + "".join(f"InputVariable: v{i}\n" for i in range(_fll.MAX_VARIABLES
                                                                          + 1))
    e = _error(many)
    assert f"more than {_fll.MAX_VARIABLES} variables" in str(e)


def test_deeply_nested_rule_is_an_fll_error():
    rule = "if " + "( " * 400 + "x is low" + " )" * 400 + " then y is high"
    e = _error(SIX.replace("  rule: if x is high then y is low with 0.7", f"  rule: {rule}"))
    assert "nested deeper than" in str(e)


def test_long_conjunction_chain_loads_or_is_refused():
    rule = "if " + " and ".join(["x is low"] * 1200) + " then y is high"
    try:
        fuzzy.load_fll(SIX.replace("  rule: if x is high then y is low with 0.7",
                                   f"  rule: {rule}"))
    except FllError:
        pass


# ---------------------------------------------------------------------------------------
# evaluate's input contract
# ---------------------------------------------------------------------------------------

TSK = """Engine: tsk
InputVariable: x
  range: 0 1
  term: low Triangle -1 0 1
  term: high Triangle 0 1 2
OutputVariable: y
  range: 0 1
  aggregation: none
  defuzzifier: WeightedAverage TakagiSugeno
  default: nan
  term: a Constant 0.2
  term: b Constant 0.9
RuleBlock: r
  implication: none
  activation: General
  rule: if x is low then y is a
  rule: if x is high then y is b
"""


def test_evaluate_rejects_bad_inputs_clearly():
    eng = fuzzy.load_fll(SIX)
    with pytest.raises(ValueError, match=r"shape \(N, 2\) for inputs \['x', 'z'\].*\(3, 3\)"):
        fuzzy.evaluate(eng, np.zeros((3, 3)))
    with pytest.raises(ValueError, match=r"shape \(N, 2\).*\(4,\)"):
        fuzzy.evaluate(eng, np.zeros(4))
    with pytest.raises(ValueError, match=r"unknown input name\(s\) \['w'\]"):
        fuzzy.evaluate(eng, {"x": [0.1], "z": [0.2], "w": [0.3]})
    with pytest.raises(ValueError, match=r"missing input\(s\) \['z'\]"):
        fuzzy.evaluate(eng, {"x": [0.1]})
    with pytest.raises(ValueError, match="same length"):
        fuzzy.evaluate(eng, {"x": [0.1, 0.2], "z": [0.2]})
    with pytest.raises(ValueError, match=r"NaN \(first at row 1, input 'z'\).*nan_policy"):
        fuzzy.evaluate(eng, [[0.1, 0.2], [0.3, math.nan]])
    with pytest.raises(ValueError, match="nan_policy must be"):
        fuzzy.evaluate(eng, [[0.1, 0.2]], nan_policy="omit")
    with pytest.raises(TypeError, match="numeric array"):
        fuzzy.evaluate(eng, [["a", "b"]])
    with pytest.raises(TypeError, match="must be a ds_jax.fuzzy.Engine"):
        fuzzy.evaluate(eng.structure, [[0.1, 0.2]])
    with pytest.raises(ValueError, match=r"unknown input 'w'; inputs are \['x', 'z'\]"):
        eng.input_index("w")
    assert fuzzy.evaluate(eng, np.zeros((0, 2))).shape == (0, 1)


def test_nan_policy_propagate_gives_fuzzylite_nan_or_default():
    eng = fuzzy.load_fll(TSK)
    xs = np.array([[0.25], [math.nan], [0.75]])
    y = fuzzy.evaluate(eng, xs, nan_policy="propagate")[:, 0]
    np.testing.assert_allclose(y[[0, 2]], [0.375, 0.725], rtol=1e-14)
    assert math.isnan(y[1])  # no rule fires on NaN and the default is nan
    out = eng.params.outputs[0]._replace(default=np.float64(0.5))
    p = eng.params._replace(outputs=(out,))
    y = fuzzy.evaluate(eng, xs, params=p, nan_policy="propagate")[:, 0]  # same compile
    assert y[1] == 0.5
    # a 1-input engine also takes a flat vector
    np.testing.assert_array_equal(fuzzy.evaluate(eng, xs[[0, 2], 0]), fuzzy.evaluate(
        eng, xs[[0, 2]]))


# ---------------------------------------------------------------------------------------
# fuzzing: only an Engine or an FllError may come out of load_fll
# ---------------------------------------------------------------------------------------

VALID = [SIX, TSK, """Engine: rich
description: hedges, weights, functions and a chain
InputVariable: a
  range: -1 1
  lock-range: true
  term: n Ramp 0 -1
  term: z Gaussian 0 0.3 0.9
  term: p Discrete 0 0 0.5 1 1 1
OutputVariable: f
  range: -2 2
  aggregation: none
  defuzzifier: WeightedAverage TakagiSugeno
  default: 0
  lock-previous: true
  term: lin Linear 2 0.5
  term: fn Function sin(a) + 2 ^ -a
OutputVariable: g
  range: 0 1
  lock-range: true
  aggregation: Maximum
  defuzzifier: MeanOfMaximum 300
  term: lo ZShape 0 0.6
  term: hi SShape 0.4 1
RuleBlock: b
  conjunction: AlgebraicProduct
  disjunction: BoundedSum
  implication: Minimum
  activation: General
  rule: if a is very n or a is not z then f is lin
  rule: if (a is p and a is somewhat z) or a is any then f is fn with 0.25
  rule: if f is lin then g is hi and g is very lo
"""]

VOCAB = ["if", "then", "and", "or", "with", "is", "not", "very", "any", "(", ")", ":",
         "Triangle", "Discrete", "Function", "Linear", "Constant", "Ramp", "0", "1", "-1",
         "0.5", "nan", "inf", "1e400", "x", "y", "z", "a", "f", "rule:", "term:", "range:",
         "#", "Engine:", "InputVariable:", "OutputVariable:", "RuleBlock:", "lock-range:",
         "true", "defuzzifier:", "Centroid", "WeightedAverage", "Tsukamoto", "aggregation:",
         "none", "activation:", "Minimum", "General", "implication:", "accumulation:",
         "Maximum", "default:", "sin(", "a)", "^", "10000001"]

FUZZ = settings(max_examples=200, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def test_fuzz_bases_are_valid():
    for text in VALID:
        assert isinstance(fuzzy.load_fll(text), fuzzy.Engine)


def _load_only_engine_or_fll_error(text):
    assert "\n" in text or text.lstrip().startswith("Engine:")
    try:
        eng = fuzzy.load_fll(text)
    except FllError:
        return None
    assert isinstance(eng, fuzzy.Engine)
    return eng


@FUZZ
@given(st.text(max_size=300), st.booleans())
def test_fuzz_garbage_text(garbage, prefix):
    _load_only_engine_or_fll_error(("Engine: " + garbage) if prefix else (garbage + "\n"))


@FUZZ
@given(st.lists(st.lists(st.sampled_from(VOCAB), min_size=1, max_size=8), max_size=20))
def test_fuzz_token_soup(lines):
    _load_only_engine_or_fll_error("Engine: soup\n" + "\n".join(" ".join(t) for t in lines))


def _edit(seq, op, rng):
    """Deletes (0), duplicates (1) or swaps (2) random items of ``seq`` in place."""
    i, j = rng.randrange(len(seq)), rng.randrange(len(seq))
    if op == 0 and len(seq) > 1:
        del seq[i]
    elif op == 1:
        seq.insert(i, seq[j])
    elif op == 2:
        seq[i], seq[j] = seq[j], seq[i]


@FUZZ
@given(st.sampled_from(VALID), st.integers(0, 2**32 - 1), st.integers(1, 6))
def test_fuzz_mutated_valid_fll(base, seed, n):
    rng = random.Random(seed)
    lines = base.splitlines()
    for _ in range(n):
        op = rng.randrange(8)
        if op < 3:
            _edit(lines, op, rng)
        else:
            i = rng.randrange(len(lines))
            toks = lines[i].split(" ")
            if op < 6:
                _edit(toks, op - 3, rng)
            else:
                toks[rng.randrange(len(toks))] = rng.choice(VOCAB)
            lines[i] = " ".join(toks)
    eng = _load_only_engine_or_fll_error("\n".join(lines) + "\n")
    if eng is not None:  # whatever loads, writes and loads back the same
        text = fuzzy.write_fll(eng)
        back = fuzzy.load_fll(text)
        assert fuzzy.write_fll(back) == text
        _params_equal(back.params, eng.params)
