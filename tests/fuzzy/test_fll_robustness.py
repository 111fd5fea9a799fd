"""Bad input to the FLL reader, ``read_fld`` and ``evaluate`` (issue 18, items 6, 9-11).

Oracles: hand-computed Takagi-Sugeno outputs (one rule, or two rules with weights that
sum to 1, so the weighted average is written down directly); pyfuzzylite 8.0.6 (skipped
when absent) for what a duplicate term name and infinite Triangle vertices mean there;
the documented error contract (``FllError`` naming line and token; ``TypeError`` /
``ValueError`` naming the argument).
"""

from __future__ import annotations

import math
import os
import tracemalloc
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ds_jax import fuzzy
from ds_jax.fuzzy import FllError, _fll

# one input, a TSK output whose two terms share the name "a": the rule's value is the
# constant it binds to (0.2 first, 0.9 last) whatever the degree of "low"
DUP = """Engine: dup
InputVariable: x
  range: 0 1
  term: low Triangle -1 0 1
OutputVariable: y
  range: 0 1
  aggregation: none
  defuzzifier: WeightedAverage TakagiSugeno
  default: nan
  term: a Constant 0.2
  term: a Constant 0.9
RuleBlock: r
  implication: none
  activation: General
  rule: if x is low then y is a
"""
DUP_LINE = 11  # the second "term: a"

# open shoulders: low = Triangle -inf 0 1, high = Triangle 0 1 inf; y = high's degree
# wherever low + high = 1 (the weighted average of 0 and 1)
SHOULDERS = """Engine: shoulders
InputVariable: x
  range: -10 10
  term: low Triangle -inf 0 1
  term: high Triangle 0 1 inf
OutputVariable: y
  range: 0 1
  aggregation: none
  defuzzifier: WeightedAverage TakagiSugeno
  default: nan
  term: zero Constant 0
  term: one Constant 1
RuleBlock: r
  implication: none
  activation: General
  rule: if x is low then y is zero
  rule: if x is high then y is one
"""

TWO = """Engine: two
InputVariable: x
  range: 0 1
  term: low Triangle -1 0 1
  term: high Triangle 0 1 2
InputVariable: z
  range: 0 1
  term: low Triangle -1 0 1
OutputVariable: y
  range: 0 1
  aggregation: none
  defuzzifier: WeightedAverage TakagiSugeno
  default: nan
  term: a Constant 0.2
  term: b Constant 0.9
RuleBlock: r
  conjunction: Minimum
  implication: none
  activation: General
  rule: if x is low and z is low then y is a
  rule: if x is high then y is b
"""


def _error(text, **kw):
    with pytest.raises(FllError) as info:
        fuzzy.load_fll(text, **kw)
    return info.value


def _line_of(text, needle):
    return text.splitlines().index(needle) + 1


def _pyfuzzylite_y(text, x):
    fl = pytest.importorskip("fuzzylite")
    eng = fl.FllImporter().from_string(text)
    eng.input_variables[0].value = x
    eng.process()
    return float(np.asarray(eng.output_variables[0].value).reshape(-1)[0])


# ---------------------------------------------------------------------------------------
# item 6: duplicate names
# ---------------------------------------------------------------------------------------


def test_duplicate_term_name_is_refused_naming_variable_term_and_lines():
    e = _error(DUP)
    assert (e.line, e.token) == (DUP_LINE, "a")
    assert "duplicate term name 'a' in variable 'y'" in str(e)
    assert f"first on line {DUP_LINE - 1}" in str(e) and "duplicate_terms" in str(e)


@pytest.mark.parametrize("policy,want", [("first", 0.2), ("last", 0.9)])
def test_duplicate_terms_policy_binds_first_or_last(policy, want):
    eng = fuzzy.load_fll(DUP, duplicate_terms=policy)
    assert len(eng.structure.outputs[0].terms) == 2  # both terms are kept
    y = fuzzy.evaluate(eng, [[0.25], [0.5]])
    np.testing.assert_allclose(y[:, 0], [want, want], rtol=0, atol=1e-15)


def test_duplicate_terms_last_is_pyfuzzylite_8():
    got = fuzzy.evaluate(fuzzy.load_fll(DUP, duplicate_terms="last"), [[0.25]])[0, 0]
    assert got == pytest.approx(_pyfuzzylite_y(DUP, 0.25), abs=1e-12)


def test_duplicate_terms_argument_is_checked():
    with pytest.raises(ValueError, match="duplicate_terms must be one of"):
        fuzzy.load_fll(DUP, duplicate_terms="any")


@pytest.mark.parametrize("old,new,what", [
    ("InputVariable: z", "InputVariable: x", "duplicate variable name"),
    ("OutputVariable: y", "OutputVariable: x", "a name is both an input and an output"),
])
def test_duplicate_variable_names_give_the_line(old, new, what):
    text = TWO.replace(old, new)
    e = _error(text)
    assert (e.line, e.token) == (_line_of(TWO, old), "x")
    assert what in str(e) and "first declared on line 2" in str(e)


# ---------------------------------------------------------------------------------------
# item 9: ranges, non-finite numbers, NaN in the order check
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("old,new,token,what", [
    ("  range: 0 1\n  term: low Triangle -1 0 1\n  term: high", "  range: 1 0\n  term: low "
     "Triangle -1 0 1\n  term: high", "1 0", "range of variable 'x' is reversed"),
    ("OutputVariable: y\n  range: 0 1", "OutputVariable: y\n  range: 1 -1", "1 -1",
     "range of variable 'y' is reversed"),
    ("  range: 0 1\n  term: low Triangle -1 0 1\n  term: high", "  range: nan 1\n  term: low "
     "Triangle -1 0 1\n  term: high", "nan", "must be numbers, not nan"),
    ("Triangle -1 0 1\n  term: high", "Triangle 0 nan 1\n  term: high", "low",
     "nan parameter (#2)"),
    ("Triangle 0 1 2", "Triangle 0 1e999 2", "1e999", "out of the float64 range"),
    ("Constant 0.2", "Constant -1e999", "-1e999", "out of the float64 range"),
    ("Constant 0.2", "Constant inf", "a", "infinite parameter (#1)"),
    ("Triangle 0 1 2", "Triangle inf 1 2", "high", "infinite parameter (#1)"),
    ("Triangle 0 1 2", "Triangle 0 1 2 inf", "high", "infinite parameter (#4)"),
    ("Triangle 0 1 2", "Triangle 0 1 -inf", "high", "infinite parameter (#3)"),
    ("then y is b", "then y is b with nan", "nan", "weight must be a finite number"),
    ("then y is b", "then y is b with inf", "inf", "weight must be a finite number"),
    ("default: nan", "default: 1e999", "1e999", "out of the float64 range"),
])
def test_non_finite_and_reversed_numbers_are_refused(old, new, token, what):
    assert TWO.count(old) >= 1
    text = TWO.replace(old, new, 1)
    e = _error(text)
    assert e.token == token and what in str(e), str(e)
    assert e.line is not None


def test_equal_range_bounds_and_nan_default_still_load():
    # fuzzylite's juggler declares its TSK output's range as 0 0; default nan is fuzzylite's
    eng = fuzzy.load_fll(TWO.replace("OutputVariable: y\n  range: 0 1",
                                     "OutputVariable: y\n  range: 0 0"))
    assert math.isnan(float(eng.params.outputs[0].default))
    np.testing.assert_array_equal(eng.params.outputs[0].range, [0.0, 0.0])


@pytest.mark.parametrize("defuzzifier", ["Centroid 100", "Bisector", "MeanOfMaximum 50",
                                         "SmallestOfMaximum", "LargestOfMaximum"])
def test_integral_defuzzifier_needs_a_finite_output_range(defuzzifier):
    """fuzzylite's integral defuzzifiers give NaN for every input over an infinite range."""
    mamdani = TWO.replace("WeightedAverage TakagiSugeno", defuzzifier)
    text = mamdani.replace("OutputVariable: y\n  range: 0 1", "OutputVariable: y\n  range: 0 inf")
    e = _error(text)
    assert e.token == "y" and e.line == _line_of(text, "  range: 0 inf")
    assert "range is [0.0, inf]" in str(e)
    no_range = mamdani.replace("OutputVariable: y\n  range: 0 1\n", "OutputVariable: y\n")
    e = _error(no_range)  # fuzzylite's default range is -inf..inf
    assert e.line == _line_of(no_range, "OutputVariable: y") and "[-inf, inf]" in str(e)


def test_weighted_outputs_keep_infinite_ranges_and_with_defuzzifier_checks():
    eng = fuzzy.load_fll(TWO.replace("OutputVariable: y\n  range: 0 1\n", "OutputVariable: y\n"))
    np.testing.assert_array_equal(eng.params.outputs[0].range, [-np.inf, np.inf])
    with pytest.raises(ValueError, match="Centroid integrates over the range of output 'y'"):
        eng.with_defuzzifier("Centroid", 100)


@pytest.mark.parametrize("kind,params", [
    ("Ramp", "0 inf"), ("Discrete", "0 0 inf 1"), ("Gaussian", "0 inf"),
    ("Rectangle", "-inf 1"), ("Trapezoid", "0 1 2 3 -inf"), ("Linear", "inf 1"),
])
def test_infinite_parameters_outside_open_shoulders_are_refused(kind, params):
    text = TWO.replace("term: high Triangle 0 1 2", f"term: high {kind} {params}")
    if kind == "Linear":
        text = TWO.replace("term: b Constant 0.9", f"term: b Linear {params} 0")
    e = _error(text)
    assert "infinite parameter" in str(e) and e.token in ("high", "b")


def test_open_shoulders_load_and_evaluate_by_hand():
    eng = fuzzy.load_fll(SHOULDERS)
    np.testing.assert_array_equal(eng.params.inputs[0].terms[0][:3], [-math.inf, 0.0, 1.0])
    xs = np.array([[-5.0], [0.25], [0.75], [7.0]])
    # low = 1 left of 0 and (1 - x) on [0, 1]; high = x on [0, 1] and 1 right of 1
    want = np.array([0.0, 0.25, 0.75, 1.0])
    np.testing.assert_allclose(fuzzy.evaluate(eng, xs)[:, 0], want, rtol=0, atol=1e-15)
    assert _pyfuzzylite_y(SHOULDERS, -5.0) == pytest.approx(0.0, abs=1e-15)
    assert _pyfuzzylite_y(SHOULDERS, 7.0) == pytest.approx(1.0, abs=1e-15)
    tz = fuzzy.load_fll(SHOULDERS.replace("Triangle -inf 0 1", "Trapezoid -inf -inf 0 1"))
    np.testing.assert_allclose(fuzzy.evaluate(tz, xs)[:, 0], want, rtol=0, atol=1e-15)


def test_function_term_reading_an_unknown_variable_is_refused_at_load():
    text = TWO.replace("term: b Constant 0.9", "term: b Function 2 * x + z + w")
    e = _error(text)
    assert e.token == "w" and "Function term 'b' reads 'w'" in str(e)
    assert e.line == _line_of(text, "  term: b Function 2 * x + z + w")
    fuzzy.load_fll(TWO.replace("term: b Constant 0.9", "term: b Function 2 * x + z + y"))


def test_long_tokens_are_cut_in_messages():
    e = _error(TWO.replace("range: 0 1", "range: 0 " + "7e" * 50_000, 1))
    assert len(str(e)) < 300 and e.token == "7e" * 50_000 and "..." in str(e)


def test_hedge_and_rule_length_limits():
    hedges = " ".join(["very"] * (_fll.MAX_HEDGES + 1))
    e = _error(TWO.replace("if x is high then", f"if x is {hedges} high then"))
    assert f"more than {_fll.MAX_HEDGES} hedges" in str(e)
    fuzzy.load_fll(TWO.replace("if x is high then", f"if x is {' '.join(['very'] * 32)} "
                                                    "high then"))
    long_rule = "if " + " or ".join(["( x is high )"] * 10_000) + " then y is b"
    e = _error(TWO.replace("if x is high then y is b", long_rule))
    assert f"rule longer than {_fll.MAX_RULE_LENGTH:,} characters" in str(e)


# ---------------------------------------------------------------------------------------
# item 11: path or text
# ---------------------------------------------------------------------------------------


def test_one_line_text_is_text_not_a_path():
    eng = fuzzy.load_fll("InputVariable: x")  # no such file: the text itself
    assert eng.input_names == ("x",)
    e = _error("hello world")
    assert e.line == 1 and "the FLL text is not an FLL engine" in str(e)
    assert "hello" not in str(e)


def test_a_non_fll_file_is_named_never_quoted(tmp_path):
    p = tmp_path / "passwd"
    p.write_text("# users\nroot:x:0:0:Secret Person:/root:/bin/bash\n")
    for arg in (p, str(p)):
        e = _error(arg)
        assert str(p) in str(e) and e.line == 2 and e.token is None
        assert "is not an FLL engine" in str(e) and "should start with 'Engine:'" in str(e)
        assert "root" not in str(e).replace(str(tmp_path), "") and "Secret" not in str(e)


def test_str_paths_and_texts(tmp_path):
    p = tmp_path / "engine.txt"  # no .fll suffix: a path because it exists
    p.write_text(TWO)
    assert fuzzy.load_fll(str(p)).name == "two"
    with pytest.raises(FileNotFoundError, match="missing.fll") as info:
        fuzzy.load_fll(str(tmp_path / "missing.fll"))  # the suffix says path
    assert info.value.filename == str(tmp_path / "missing.fll")
    with pytest.raises(FileNotFoundError):
        fuzzy.load_fll(tmp_path / "missing")  # a PathLike is always a path
    with pytest.raises(IsADirectoryError) as info:
        fuzzy.load_fll(tmp_path)
    assert info.value.filename == str(tmp_path)
    with pytest.raises(IsADirectoryError):
        fuzzy.load_fll(str(tmp_path))
    with pytest.raises(TypeError, match="not bytes"):
        fuzzy.load_fll(TWO.encode())
    with pytest.raises(TypeError, match="got int"):
        fuzzy.load_fll(3)
    comments = tmp_path / "comments.fll"
    comments.write_text("# nothing but a comment\n\n")
    assert "empty or only comments" in str(_error(comments))


def test_binary_and_oversized_files_are_refused_without_reading_them(tmp_path, monkeypatch):
    p = tmp_path / "bin.fll"
    p.write_bytes(b"Engine: b\nInputVariable: x\n\x00\x01\x02")
    e = _error(p)
    assert "not a text file (a NUL byte on line 3)" in str(e) and str(p) in str(e)
    monkeypatch.setattr(_fll, "MAX_TEXT", 100)
    big = tmp_path / "big.fll"
    big.write_text(TWO)
    e = _error(big)
    assert f"{big} is larger than 100 bytes" in str(e)


@pytest.mark.skipif(not os.path.exists("/dev/zero"), reason="no /dev/zero")
def test_dev_zero_is_refused_at_once_in_bounded_memory():
    tracemalloc.start()
    try:
        for read in (fuzzy.load_fll, fuzzy.read_fld):
            with pytest.raises(FllError, match="/dev/zero is not a text file"):
                read("/dev/zero")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 16 * 2**20  # one 1 MiB chunk, not the stream


def test_read_fld_path_or_text_and_shapes(tmp_path):
    names, values = fuzzy.read_fld("x y")  # one line: text (no such file, no .fld suffix)
    assert names == ["x", "y"] and values.shape == (0, 2)
    names, values = fuzzy.read_fld("")
    assert names == [] and values.shape == (0, 0)
    names, values = fuzzy.read_fld("1 2\n3 4\n")
    np.testing.assert_array_equal(values, [[1, 2], [3, 4]])
    p = tmp_path / "t.fld"
    p.write_text("#@InputVariable: a; @OutputVariable: b;\n0.5 nan\n-inf 1\n")
    for arg in (p, str(p)):
        names, values = fuzzy.read_fld(arg)
        assert names == ["a", "b"]
        np.testing.assert_array_equal(values, [[0.5, np.nan], [-np.inf, 1.0]])
    with pytest.raises(IsADirectoryError):
        fuzzy.read_fld(tmp_path)
    with pytest.raises(FileNotFoundError):
        fuzzy.read_fld(str(tmp_path / "none.fld"))


@pytest.mark.parametrize("text,line,what", [
    ("1 2\n3\n", 2, "a row of 1 value(s); the first row has 2"),
    ("a b\n1 2 3\n", 2, "a row of 3 value(s); the header names 2 columns"),
    ("a\n1\n1e999\n", 3, "out of the float64 range"),
    ("a\n1\nfoo\n", 3, "expected a number"),
])
def test_read_fld_bad_rows_are_fll_errors(text, line, what):
    with pytest.raises(FllError) as info:
        fuzzy.read_fld(text)
    assert info.value.line == line and what in str(info.value)


# ---------------------------------------------------------------------------------------
# item 10: evaluate and the inference functions
# ---------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def two():
    return fuzzy.load_fll(TWO)


@pytest.fixture(scope="module")
def other():
    return fuzzy.load_fll(SHOULDERS)


def _two_by_hand(x, z):
    low_x, high_x, low_z = 1 - x, x, 1 - z
    w1, w2 = min(low_x, low_z), high_x
    return (0.2 * w1 + 0.9 * w2) / (w1 + w2)


@pytest.mark.parametrize("dtype", [jnp.int32, np.int64, "int8", bool, jnp.complex64, "foo"])
def test_evaluate_refuses_non_float_dtype(two, dtype):
    with pytest.raises(TypeError, match="dtype must be a floating dtype"):
        fuzzy.evaluate(two, [[0.25, 0.5]], dtype=dtype)


def test_evaluate_output_dtype_is_the_float_dtype(two):
    x = np.array([[0.25, 0.5], [0.75, 0.1]])
    want = [_two_by_hand(*r) for r in x]
    y64 = fuzzy.evaluate(two, x, dtype=jnp.float64)
    assert y64.dtype == np.float64
    np.testing.assert_allclose(y64[:, 0], want, rtol=1e-14)
    y32 = fuzzy.evaluate(two, x, dtype=jnp.float32)
    assert y32.dtype == np.float32
    np.testing.assert_allclose(y32[:, 0], want, rtol=1e-6)
    assert fuzzy.evaluate(two, np.zeros((0, 2)), dtype=jnp.float32).dtype == np.float32


@pytest.mark.parametrize("inputs", [
    np.array([[0.25 + 1e-3j, 0.5]]),
    [[0.25, 0.5 + 0j]],
    {"x": np.array([0.25 + 0j]), "z": [0.5]},
])
def test_evaluate_refuses_complex_inputs(two, inputs):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no ComplexWarning either: refused before casting
        with pytest.raises(TypeError, match="complex"):
            fuzzy.evaluate(two, inputs)


@pytest.mark.parametrize("inputs", [[["0.25", "0.5"]], np.array([[b"1", b"2"]]),
                                    [[0.25], [0.5, 0.1]], [[None, 0.5]]])
def test_evaluate_refuses_text_ragged_and_none(two, inputs):
    with pytest.raises(TypeError, match="must be real numbers"):
        fuzzy.evaluate(two, inputs)


@pytest.mark.parametrize("inputs,shapes", [
    ({"x": np.zeros((2, 3)), "z": np.zeros(6)}, "{'x': (2, 3), 'z': (6,)}"),
    ({"x": np.zeros((3, 1)), "z": np.zeros((3, 1))}, "{'x': (3, 1), 'z': (3, 1)}"),
    ({"x": 0.25, "z": [0.5]}, "{'x': (), 'z': (1,)}"),
])
def test_evaluate_dict_inputs_of_other_shapes_are_refused(two, inputs, shapes):
    with pytest.raises(ValueError, match="same length") as info:
        fuzzy.evaluate(two, inputs)
    assert shapes in str(info.value)


def test_evaluate_dict_inputs_of_one_shape(two):
    y = fuzzy.evaluate(two, {"z": [0.5, 0.1], "x": np.array([0.25, 0.75])})
    np.testing.assert_allclose(y[:, 0], [_two_by_hand(0.25, 0.5), _two_by_hand(0.75, 0.1)],
                               rtol=1e-14)
    y = fuzzy.evaluate(two, {"z": 0.5, "x": 0.25})  # scalars: one row
    np.testing.assert_allclose(y, [[_two_by_hand(0.25, 0.5)]], rtol=1e-14)


def test_params_of_another_engine_are_refused_naming_the_leaf(two, other):
    # the first leaf that differs: TWO's second input, where SHOULDERS has its output
    msg = (r"params do not fit engine 'two': expected leaf params\.inputs\[1\]\.range "
           r"\(shape \(2,\)\), found params\.outputs\[0\]\.range")
    x1, xs = jnp.array([0.25, 0.5]), jnp.array([[0.25, 0.5]])
    with pytest.raises(ValueError, match=msg):
        fuzzy.evaluate(two, xs, params=other.params)
    with pytest.raises(ValueError, match=msg):
        fuzzy.make_inference(two)(other.params, x1)
    with pytest.raises(ValueError, match=msg):
        fuzzy.make_batched_inference(two)(other.params, xs)
    with pytest.raises(ValueError, match=msg):
        fuzzy.make_step(two)(other.params, fuzzy.init_state(two), x1)


def test_params_leaf_shapes_and_dtypes_are_checked(two):
    p = two.params
    bad_w = p._replace(weights=(np.ones(3),))
    with pytest.raises(ValueError, match=r"params\.weights\[0\] of engine 'two' has shape "
                                         r"\(3,\), expected \(2,\)"):
        fuzzy.evaluate(two, [[0.25, 0.5]], params=bad_w)
    batched = jax.tree.map(lambda a: np.stack([a, a]), p)  # a sweep needs vmap
    with pytest.raises(ValueError, match=r"params\.inputs\[0\]\.range .* \(2, 2\), expected "
                                         r"\(2,\).*vmap"):
        fuzzy.make_inference(two)(batched, jnp.array([0.25, 0.5]))
    cplx = jax.tree.map(lambda a: np.asarray(a, np.complex128), p)
    with pytest.raises(TypeError, match="complex128; parameters must be real"):
        fuzzy.evaluate(two, [[0.25, 0.5]], params=cplx)
    with pytest.raises(ValueError, match="lacks leaf"):
        fuzzy.evaluate(two, [[0.25, 0.5]], params=p._replace(weights=()))


def test_vmapped_parameter_sweep_still_works_and_equals_a_loop(two):
    f = fuzzy.make_inference(two)
    consts = np.array([0.1, 0.3, 0.6])
    sweep = [two.params._replace(outputs=(two.params.outputs[0]._replace(
        terms=(np.array([c]), two.params.outputs[0].terms[1])),)) for c in consts]
    batched = jax.tree.map(lambda *a: jnp.stack(a), *sweep)
    x = jnp.array([0.25, 0.5])
    got = jax.vmap(f, in_axes=(0, None))(batched, x)[:, 0]
    w1, w2 = 0.5, 0.25  # min(1 - 0.25, 1 - 0.5) and 0.25
    np.testing.assert_allclose(got, (consts * w1 + 0.9 * w2) / (w1 + w2), rtol=1e-14)
    np.testing.assert_allclose(got, [f(p, x)[0] for p in sweep], rtol=0, atol=0)
