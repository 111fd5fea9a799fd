"""MATLAB ``.fis``: ``load_fis`` and ``write_fis`` against fuzzylite's own translations.

Oracles:
- the ``.fll`` fuzzylite wrote beside every ``.fis`` of fuzzylite-main (its FllExporter of
  the same engine; for ``original/*.fis``, the full-precision ``.fll`` its FisImporter
  made from the MATLAB/Octave file): every ``.fis`` must give that engine, term by term,
  rule by rule, exactly (the checks are pure Python, milliseconds);
- fuzzylite's reference outputs ``.fld`` (fuzzylite-main; for the MATLAB/Octave
  originals fuzzylite-5.1's, computed from the full-precision engines): evaluated for a
  set of engines covering every membership type, hedge code, method and exception;
- hand-written files with closed-form outputs.
Exceptions are explicit (``EXPECTED``), each with its reason, and each is checked to fail
for that reason.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from ds_jax import fuzzy
from ds_jax.fuzzy import FllError
from ds_jax.fuzzy._fis import format_fis, valid_name

from ..conftest import DATA, data_path

MAIN = DATA / "fuzzylite" / "fuzzylite-main"
V51 = DATA / "fuzzylite" / "fuzzylite-5.1"
TOL = 1e-6
TSK = ("Constant", "Linear", "Function")
WEIGHTED = ("WeightedAverage", "WeightedSum")

# relative path under fuzzylite-main -> why it cannot give fuzzylite's engine or .fld
EXPECTED = {
    "hybrid/ObstacleAvoidance.fis": "one DefuzzMethod for the whole system: fuzzylite's "
    "FisExporter wrote the first output's (centroid) for the Takagi-Sugeno output too",
    "hybrid/tipper.fis": "one DefuzzMethod for the whole system (as hybrid/ObstacleAvoidance)",
    "mamdani/Laundry.fis": "chained outputs: fuzzylite's FisExporter dropped the "
    "propositions on outputs, leaving rules without antecedent (refused)",
    "mamdani/SimpleDimmerChained.fis": "chained outputs (as mamdani/Laundry)",
    "mamdani/SimpleDimmerInverse.fis": "chained outputs (as mamdani/Laundry)",
    "takagi-sugeno/approximation.fis": "lock-previous of outputFx: .fis cannot hold it, so "
    "the .fld row where no rule fires (x = 10) holds the previous value, ours NaN",
    "original/mamdani/octave/mamdani_tip_calculator.fis": "AggMethod 'sum' (UnboundedSum, "
    "as fuzzylite's FisImporter reads it), where fuzzylite's example engine and .fld "
    "aggregate with AlgebraicSum",
    "original/takagi-sugeno/matlab/sltbu.fis": "Range = [-pi/4 pi/4] is a MATLAB expression "
    "(refused: the reader evaluates nothing); fuzzylite ships sltbu_fl instead",
    "original/takagi-sugeno/matlab/juggler.fis": "nine linear terms all named 'out1mf': "
    "MATLAB binds rules by position (our default), fuzzylite C++ by the first name "
    "(duplicate_terms='first' reproduces its .fld)",
    "original/tsukamoto/tsukamoto.fis": "qtfuzzylite's original has outputs A, B, C (B on "
    "range [0 1]); fuzzylite's example renamed them, set Sigmoids' range to [0.02 1] and "
    "added Concaves: A and C are compared with Ramps and ZSShapes",
}


def _all_fis():
    if not MAIN.exists():
        return [pytest.param("missing", id="no-data")]
    return [pytest.param(p.relative_to(MAIN).as_posix(), id=p.relative_to(MAIN).as_posix())
            for p in sorted(MAIN.rglob("*.fis"))]


def _reference(rel: str):
    """(fuzzylite's .fll of the engine, its .fld, resolution of the .fld)."""
    fll = MAIN / rel.replace(".fis", ".fll")
    base = rel.removeprefix("original/")
    if rel.startswith("original/") and ("/matlab/" in rel or "/octave/" in rel):
        return fll, V51 / base.replace(".fis", ".fld"), 200  # full precision (data README)
    fld = MAIN / base.replace(".fis", ".fld")
    beside = MAIN / base.replace(".fis", ".fll")
    res = re.findall(r"defuzzifier: +\w+ +(\d+)", beside.read_text(encoding="utf-8"))
    return fll, fld, int(res[0]) if res else 100


def _rules(S, P):
    """Every rule of the enabled blocks: (flattened antecedent, operators, consequents,
    weight); a chain of one operator is associative, so its shape is not compared."""
    out = []
    for b, w in zip(S.blocks, P.weights):
        if not b.enabled:
            continue
        for r, wt in zip(b.rules, np.asarray(w).tolist()):
            props, ops = [], set()

            def walk(n, props=props, ops=ops):
                if hasattr(n, "op"):
                    ops.add(n.op)
                    walk(n.left)
                    walk(n.right)
                else:
                    props.append((n.output, n.var, n.term, n.hedges))
            walk(r.antecedent)
            out.append((tuple(sorted(props)), tuple(sorted(ops)),
                        tuple((c.var, c.term, c.hedges) for c in r.consequents), wt))
    return out


def _canon(eng, resolution=True):
    """What decides an engine's outputs, with the equivalences the formats allow: an
    operator no rule uses, the implication and aggregation of weighted outputs, their
    Automatic vs resolved type; NaN spelled 'nan'."""
    S, P = eng.structure, eng.params
    num = lambda a: tuple("nan" if math.isnan(x) else x for x in np.ravel(a).tolist())
    rules = _rules(S, P)
    ops = {o for r in rules for o in r[1]}
    blocks = [b for b in S.blocks if b.enabled]
    integral = [v.defuzzifier not in WEIGHTED for v in S.outputs]

    def terms(v, vp):
        return tuple((t.name, t.kind, "".join(t.expr.text.split()) if t.expr else None,
                      num(p))
                     for t, p in zip(v.terms, vp.terms))

    ins = [(v.name, v.enabled, v.lock_range, num(vp.range), terms(v, vp))
           for v, vp in zip(S.inputs, P.inputs)]
    outs = []
    for v, vp, integ in zip(S.outputs, P.outputs, integral):
        kind = v.weighted_type
        if not integ and kind == "Automatic":
            kind = "TakagiSugeno" if v.terms and v.terms[0].kind in TSK else "Tsukamoto"
        outs.append((v.name, v.enabled, v.lock_range, v.lock_previous, num(vp.range),
                     num(vp.default), v.defuzzifier,
                     v.aggregation if integ else None,
                     v.resolution if integ and resolution else None,
                     None if integ else kind, terms(v, vp)))
    used = (sorted({b.conjunction for b in blocks}, key=str) if "and" in ops else None,
            sorted({b.disjunction for b in blocks}, key=str) if "or" in ops else None,
            sorted({b.implication for b in blocks}, key=str) if any(integral) else None)
    return ins, outs, rules, used


def _same(a, b) -> bool:
    """Equal, numbers to 1e-12 (the full-precision .fll of invkine and membrn have 13
    decimals where their .fis have 15 digits)."""
    if isinstance(a, tuple | list) and isinstance(b, tuple | list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float):
        return math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-12)
    return a == b


def _compare_fld(eng, fld, columns=None):
    """Max error / tolerance of each compared output column against the .fld."""
    names, data = fuzzy.read_fld(fld)
    n = len(eng.input_names)
    got = fuzzy.evaluate(eng, data[:, :n], nan_policy="propagate")
    columns = columns or {o: o for o in eng.output_names}
    worst = {}
    for ours, theirs in columns.items():
        j = eng.output_index(ours)
        g, r = got[:, j], data[:, names.index(theirs)]
        lo, hi = np.asarray(eng.params.outputs[j].range)
        tol = TOL * max(1.0, abs(hi - lo))
        same = (np.isnan(g) & np.isnan(r)) | (g == r)
        with np.errstate(invalid="ignore"):
            err = np.where(same, 0.0, np.abs(g - r))
        worst[ours] = float(np.where(np.isnan(err), np.inf, err).max() / tol)
    return worst


@pytest.mark.parametrize("rel", _all_fis())
def test_fis_gives_fuzzylites_engine(rel):
    """Every .fis of fuzzylite-main reads as the engine fuzzylite wrote beside it."""
    if rel == "missing":
        data_path("fuzzylite", "fuzzylite-main")
    fll, _, res = _reference(rel)
    path = MAIN / rel
    if rel in ("mamdani/Laundry.fis", "mamdani/SimpleDimmerChained.fis",
               "mamdani/SimpleDimmerInverse.fis"):
        with pytest.raises(FllError, match=r"\.fis: a rule needs at least one input code.*"
                           r"line \d+"):
            fuzzy.load_fis(path)
        return
    if rel.endswith("sltbu.fis"):
        with pytest.raises(FllError, match=r"sltbu\.fis: expected a number \(line 23, "
                           r"token '-pi/4'\)"):
            fuzzy.load_fis(path)
        return
    dup = "first" if rel.endswith("juggler.fis") else "index"
    ours = fuzzy.load_fis(path, default_resolution=res, duplicate_terms=dup)
    theirs = fuzzy.load_fll(fll, default_resolution=res, duplicate_terms="first")
    a, b = _canon(ours), _canon(theirs)
    if rel.startswith("hybrid/"):
        # one DefuzzMethod: the Mamdani outputs agree, the TS one does not; fuzzylite's
        # exporter drops lock-range, which tipper's inputs have
        assert a[1][0] == b[1][0] and a[1][1] != b[1][1]
        unlock = lambda ins: [i[:2] + i[3:] for i in ins]
        a, b = (unlock(a[0]), a[2]), (unlock(b[0]), b[2])
    elif rel == "takagi-sugeno/approximation.fis":  # lock-previous, not in the .fis
        assert [o[3] for o in a[1]] == [False] * 3
        assert [o[3] for o in b[1]] == [True, True, False]
        b[1][:2] = [o[:3] + (False,) + o[4:] for o in b[1][:2]]
    elif rel == "original/mamdani/octave/mamdani_tip_calculator.fis":
        assert [o[7] for o in a[1]] == ["UnboundedSum"] * 2  # 'sum', as fuzzylite reads it
        assert [o[7] for o in b[1]] == ["AlgebraicSum"] * 2  # fuzzylite's edited engine
        a = a[0], [o[:7] + (None,) + o[8:] for o in a[1]], a[2], a[3]
        b = b[0], [o[:7] + (None,) + o[8:] for o in b[1]], b[2], b[3]
    elif rel == "original/tsukamoto/tsukamoto.fis":  # fuzzylite's .fll is its edited example
        assert [o[0] for o in a[1]] == ["A", "B", "C"]
        a, b = a[0], b[0]
    assert _same(a, b), (a, b)


def test_fis_hedge_codes_and_names():
    """fuzzylite's codes: -2.3 is 'not extremely' of term 2; names lose '-' (validName)."""
    eng = fuzzy.load_fis(data_path("fuzzylite", "fuzzylite-main", "original", "mamdani",
                                   "octave", "investment_portfolio.fis"))
    assert eng.input_names == ("Age", "RiskTolerance")
    r = eng.structure.blocks[0].rules[2]
    assert r.antecedent.op == "and"
    assert (r.antecedent.left.term, r.antecedent.left.hedges) == (1, ("not", "extremely"))
    assert r.text == ("if Age is not extremely Old and RiskTolerance is not extremely Low "
                      "then PercentageInStocks is AboutFifty with 0.5")
    assert valid_name("Risk-Tolerance") == "RiskTolerance" and valid_name(" -") == "_"


# (rel, {our output: .fld column}) evaluated against the .fld: hedges and Einstein norms
# (investment_portfolio), function terms, 'any' and lock-previous (approximation), linear
# terms of 7 inputs (slcpp1), Sugeno with several outputs (sugeno_tip_calculator),
# Tsukamoto (tsukamoto) and two of the exceptions. Every MF type (AllTerms) is checked
# against fuzzylite's .fll above; that engine's FLL reproduces its .fld in test_parity.
FLD_CASES = [
    ("original/mamdani/octave/investment_portfolio.fis", None),
    ("original/takagi-sugeno/approximation.fis", None),
    ("original/takagi-sugeno/matlab/slcpp1.fis", None),
    ("takagi-sugeno/octave/sugeno_tip_calculator.fis", None),
    ("original/tsukamoto/tsukamoto.fis", {"A": "Ramps", "C": "ZSShapes"}),
    ("hybrid/tipper.fis", {"mTip": "mTip"}),
    ("original/takagi-sugeno/matlab/juggler.fis", None),
]


@pytest.mark.parametrize("rel,columns", FLD_CASES, ids=[c[0] for c in FLD_CASES])
def test_fis_reproduces_fld(rel, columns):
    _, fld, res = _reference(rel)
    data_path("fuzzylite")
    dup = "first" if rel.endswith("juggler.fis") else "index"
    eng = fuzzy.load_fis(MAIN / rel, default_resolution=res, duplicate_terms=dup)
    worst = _compare_fld(eng, fld, columns)
    assert max(worst.values()) <= 1.0, worst
    if rel == "hybrid/tipper.fis":  # the exception: its TS output became a centroid
        assert _compare_fld(eng, fld, {"tsTip": "tsTip"})["tsTip"] > 1e3


@pytest.mark.slow
@pytest.mark.parametrize("rel", _all_fis())
def test_every_fis_against_its_fld(rel, request):
    """The whole Done-when check: every .fis against its .fld (about two minutes of
    compiles on the 2-core CPU, so only with ``-m slow``); the exceptions of EXPECTED
    reproduce what their reason says they do."""
    if "slow" not in (request.config.getoption("markexpr") or ""):
        pytest.skip("evaluates every .fis (minutes): run with -m slow")
    if rel == "missing":
        data_path("fuzzylite", "fuzzylite-main")
    _, fld, res = _reference(rel)
    columns = None
    if rel in ("mamdani/Laundry.fis", "mamdani/SimpleDimmerChained.fis",
               "mamdani/SimpleDimmerInverse.fis") or rel.endswith("sltbu.fis"):
        with pytest.raises(FllError):
            fuzzy.load_fis(MAIN / rel)
        return
    dup = "first" if rel.endswith("juggler.fis") else "index"
    eng = fuzzy.load_fis(MAIN / rel, default_resolution=res, duplicate_terms=dup)
    if rel.startswith("hybrid/"):
        columns = {eng.output_names[0]: eng.output_names[0]}
    elif rel == "original/tsukamoto/tsukamoto.fis":
        columns = {"A": "Ramps", "C": "ZSShapes"}
    elif rel == "original/mamdani/octave/mamdani_tip_calculator.fis":
        eng = eng.with_operators(aggregation="AlgebraicSum")
    elif rel == "takagi-sugeno/approximation.fis":
        _, data = fuzzy.read_fld(fld)  # all rows but x = 10, where no rule fires
        got = fuzzy.evaluate(eng, data[:-1, :1], nan_policy="propagate")
        np.testing.assert_allclose(got, data[:-1, 1:], rtol=0, atol=2 * TOL)
        return
    worst = _compare_fld(eng, fld, columns)
    assert max(worst.values()) <= 1.0, worst


def test_juggler_binds_by_position_by_default():
    """MATLAB's meaning: the nine 'out1mf' terms are nine different conclusions; bound to
    the first by name (fuzzylite), every rule concludes term 0."""
    path = data_path("fuzzylite", "fuzzylite-main", "original", "takagi-sugeno", "matlab",
                     "juggler.fis")
    by_index = fuzzy.load_fis(path).structure.blocks[0].rules
    by_name = fuzzy.load_fis(path, duplicate_terms="first").structure.blocks[0].rules
    assert [r.consequents[0].term for r in by_index] == list(range(9))
    assert [r.consequents[0].term for r in by_name] == [0] * 9
    with pytest.raises(FllError, match="two terms named 'out1mf'"):
        fuzzy.load_fis(path, duplicate_terms="error")


# ---------------------------------------------------------------------------- writer

def _all_fll():
    out = []
    for ver in ("fuzzylite-6.0", "fuzzylite-main"):
        root = DATA / "fuzzylite" / ver
        for p in sorted(root.rglob("*.fll")) if root.exists() else ():
            rel = p.relative_to(root).as_posix()
            if not rel.startswith("original/"):
                out.append(pytest.param(ver, rel, id=f"{ver}/{rel}"))
    return out or [pytest.param("missing", "missing", id="no-data")]


# what write_fis must refuse in fuzzylite's examples, and the words naming it
REFUSED = {
    "hybrid/ObstacleAvoidance.fll": "defuzzifiers differ",
    "hybrid/tipper.fll": "locks its value in range",
    "mamdani/Laundry.fll": "a chained output",
    "mamdani/SimpleDimmerChained.fll": "resolutions differ",
    "mamdani/SimpleDimmerInverse.fll": "resolutions differ",
    "takagi-sugeno/approximation.fll": "locks its previous value",
}


@pytest.mark.parametrize("ver,rel", _all_fll())
def test_write_fis_round_trip(ver, rel):
    """Every engine of fuzzylite 6.0 and main written as .fis reads back as the same
    engine (so the same outputs), or is refused naming what .fis cannot hold."""
    if ver == "missing":
        data_path("fuzzylite")
    eng = fuzzy.load_fll(DATA / "fuzzylite" / ver / rel, duplicate_terms="first")
    if rel in REFUSED:
        with pytest.raises(ValueError, match=f"write_fis: .*{REFUSED[rel]}"):
            fuzzy.write_fis(eng)
        return
    text = fuzzy.write_fis(eng)
    res = [v.resolution for v in eng.structure.outputs if v.defuzzifier not in WEIGHTED]
    back = fuzzy.load_fis(text, default_resolution=res[0] if res else None)
    assert _canon(back) == _canon(eng)
    assert fuzzy.write_fis(back) == text


def test_round_trip_outputs_identical():
    """The outputs themselves, on fuzzylite's .fld inputs (Tsukamoto: every term kind
    with an inverse)."""
    fll = data_path("fuzzylite", "fuzzylite-main", "tsukamoto", "tsukamoto.fll")
    eng = fuzzy.load_fll(fll)
    back = fuzzy.load_fis(fuzzy.write_fis(eng))
    _, data = fuzzy.read_fld(fll.with_suffix(".fld"))
    x = data[:, :1]
    np.testing.assert_array_equal(fuzzy.evaluate(back, x, nan_policy="propagate"),
                                  fuzzy.evaluate(eng, x, nan_policy="propagate"))


TINY = """[System]
Name='tiny'
Type='mamdani'
AndMethod='min'
OrMethod='max'
ImpMethod='min'
AggMethod='max'
DefuzzMethod='centroid'

[Input1]
Name='x'
Range=[0 1]
NumMFs=2
MF1='lo':'trimf',[0 0 1]
MF2='hi':'trimf',[0 1 1]

[Output1]
Name='y'
Range=[0 1]
NumMFs=2
MF1='lo':'trimf',[0 0 1]
MF2='hi':'trimf',[0 1 1]

[Rules]
1, 1 (1) : 1
2, 2 (1) : 1
"""


@pytest.mark.parametrize("change,match", [
    ({"hedges": ("very", "not")}, "hedges \\['very', 'not'\\] have no .fis code"),
    ({"hedges": ("seldom", "very")}, "have no .fis code"),
    ({"lock_previous": True}, "locks its previous value"),
    ({"defuzzifier": "ExactCentroid"}, "defuzzified by ExactCentroid"),
    ({"height": 0.5}, "has height 0.5"),
    ({"name": "x-1"}, "would change on reading"),
    ({"mixed": True}, "mixes 'and' and 'or'"),
])
def test_write_fis_refuses(change, match):
    import dataclasses

    from ds_jax.fuzzy._structure import Operator, Proposition

    eng = fuzzy.load_fis(TINY)
    S, P = eng.structure, eng.params
    if "hedges" in change:
        b = S.blocks[0]
        r = b.rules[0]
        r = dataclasses.replace(r, antecedent=dataclasses.replace(r.antecedent,
                                                                  hedges=change["hedges"]))
        S = dataclasses.replace(S, blocks=(dataclasses.replace(b, rules=(r, b.rules[1])),))
    if "lock_previous" in change:
        S = dataclasses.replace(S, outputs=(dataclasses.replace(S.outputs[0],
                                                                lock_previous=True),))
    if "defuzzifier" in change:
        S = dataclasses.replace(S, outputs=(dataclasses.replace(S.outputs[0],
                                                                defuzzifier="ExactCentroid"),))
    if "height" in change:
        t = P.inputs[0].terms[0].copy()
        t[-1] = 0.5
        P = P._replace(inputs=(P.inputs[0]._replace(terms=(t, P.inputs[0].terms[1])),))
    if "name" in change:
        S = dataclasses.replace(S, inputs=(dataclasses.replace(S.inputs[0], name="x-1"),))
    if "mixed" in change:
        p = Proposition(False, 0, 0)
        ante = Operator("or", Operator("and", p, p), p)
        b = S.blocks[0]
        S = dataclasses.replace(S, blocks=(dataclasses.replace(
            b, rules=(dataclasses.replace(b.rules[0], antecedent=ante), b.rules[1])),))
    with pytest.raises(ValueError, match=f"write_fis: .*{match}"):
        format_fis(S, P)


# ---------------------------------------------------------------------------- reader

def test_tiny_by_hand():
    """Closed form: at x = 0.25 rule 1 fires 0.75 and rule 2 0.25 (min implication, max
    aggregation of two triangles); the centroid of that set on fuzzylite's grid."""
    eng = fuzzy.load_fis(TINY, default_resolution=1000)
    xs = (np.arange(1000) + 0.5) / 1000
    mu = np.maximum(np.minimum(0.75, 1 - xs), np.minimum(0.25, xs))
    want = float((mu * xs).sum() / mu.sum())
    assert fuzzy.evaluate(eng, [[0.25]])[0, 0] == pytest.approx(want, abs=1e-12)


SUGENO = """[System]
Name='s'
Type='sugeno'
AndMethod='prod'
OrMethod='max'
ImpMethod='prod'
AggMethod='max'
DefuzzMethod='wtaver'
[Input1]
Name='a'
Range=[0 1]
MF1='lo':'trimf',[0 0 1]
MF2='hi':'trimf',[0 1 1]
[Input2]
Name='b'
Range=[0 1]
MF1='lo':'trimf',[0 0 1]
[Output1]
Name='z'
Range=[0 1]
MF1='c':'constant',[10]
MF2='l':'linear',[2 3 1]
[Rules]
1 0, 1 (1) : 1
2 1, 1 (0.5) : 1
-1 0, 2 (1) : 2
"""


def test_sugeno_by_hand():
    """MATLAB's Sugeno (weighted average of every rule, whatever AggMethod says; 0 don't
    care; a negative code NOT; a weight): a = 0.2, b = 0.4 by hand."""
    eng = fuzzy.load_fis(SUGENO)
    assert eng.structure.outputs[0].aggregation is None
    a, b = 0.2, 0.4
    w = [1 - a, a * (1 - b) * 0.5, 1 - (1 - a)]  # prod conjunction, weight, not lo
    z = [10.0, 10.0, 2 * a + 3 * b + 1]
    want = sum(wi * zi for wi, zi in zip(w, z)) / sum(w)
    assert fuzzy.evaluate(eng, [[a, b]])[0, 0] == pytest.approx(want, abs=1e-12)


def test_matlab_layout_variants():
    """Spaces around '=', % and # comments, MATLAB's zero padding of parameters, repeated
    MF keys (in file order, as fuzzylite), fuzzylite's extension keys."""
    text = ("% a MATLAB comment\n[System]\nName = 'v' # trailing\nDisableStructuralChecks=0\n"
            "DefuzzMethod = 'centroid'"
            "\nAggMethod='max'\nImpMethod='min'\n[Input1]\nName = 'x'\nRange = [0 1]\n"
            "MF1='a':'gaussmf',[0.2 0.5 0 0]\nMF1='b':'gbellmf',[1 2 3 0]\n"
            "[Output1]\nName='y'\nRange=[0 1]\nDefault=0.5\nLockPrevious=0\nEnabled=1\n"
            "MF1='t':'trimf',[0 0.5 1 0]\n[Rules]\n1, 1 (1) : 1 % why\n")
    eng = fuzzy.load_fis(text)
    assert [t.name for t in eng.structure.inputs[0].terms] == ["a", "b"]
    np.testing.assert_array_equal(eng.params.inputs[0].terms[0], [0.5, 0.2, 1.0])
    np.testing.assert_array_equal(eng.params.inputs[0].terms[1], [3.0, 1.0, 2.0, 1.0])
    assert float(eng.params.outputs[0].default) == 0.5


@pytest.mark.parametrize("edit,match", [
    (("[System]", "[Sistem]"), r"not a \.fis file.*line 1"),
    (("MF2='hi':'trimf',[0 1 1]", "MF2='hi':'mymf',[0 1 1]"),
     r"unknown membership type.*line 15, token 'mymf'"),
    (("MF2='hi':'trimf',[0 1 1]", "MF2='hi':'trimf',[0 1]"),
     r"trimf term 'hi' expects 3 parameter.*line 15, token 'hi'"),
    (("MF2='hi':'trimf',[0 1 1]", "MF2='hi':'trimf',[0 1 1 5]"), "zero padding"),
    (("MF2='hi':'trimf',[0 1 1]", "MF2='hi':'trimf',[0 x 1]"),
     r"expected a number \(line 15, token 'x'\)"),
    (("2, 2 (1) : 1", "3, 2 (1) : 1"), r"names term #3 of variable 'x'.*line 26"),
    (("2, 2 (1) : 1", "2 1, 2 (1) : 1"), r"needs 1 input code.*line 26"),
    (("2, 2 (1) : 1", "2, 2 (1) : 3"), r"connection must be 1 \(and\) or 2.*line 26"),
    (("2, 2 (1) : 1", "2.7, 2 (1) : 1"), r"no hedge has the code \.7.*line 26"),
    (("2, 2 (1) : 1", "2, 2.99 (1) : 1"), "'any' .* not allowed in a consequent"),
    (("2, 2 (1) : 1", "2, 2 1 : 1"), "expected a rule row"),
    (("AndMethod='min'", "AndMethod='mymin'"), r"unknown AndMethod.*line 4, token 'mymin'"),
    (("DefuzzMethod='centroid'", "DefuzzMethod='cog'"), r"unknown DefuzzMethod.*line 8"),
    (("Range=[0 1]\nNumMFs=2\nMF1='lo':'trimf',[0 0 1]\nMF2='hi':'trimf',[0 1 1]\n\n[Out",
      "Range=[1 0]\nNumMFs=2\nMF1='lo':'trimf',[0 0 1]\nMF2='hi':'trimf',[0 1 1]\n\n[Out"),
     r"range of variable 'x' is reversed.*line 12"),
    (("Name='y'", "Name='x'"),
     r"variable name 'x' already used \(line 10\).*line 17, token 'x'"),
    (("[Rules]", "[Rulez]"), r"unknown section.*line 24"),
    (("Type='mamdani'", "Type='type2'"), "unknown Type"),
    (("Name='tiny'", "Nome='tiny'"), r"unknown key in \[System\].*line 2, token 'Nome'"),
])
def test_syntax_errors_name_line_and_token(edit, match):
    old, new = edit
    assert old in TINY
    with pytest.raises(FllError, match=match):
        fuzzy.load_fis(TINY.replace(old, new, 1))


def test_errors_name_the_file(tmp_path):
    p = tmp_path / "bad.fis"
    p.write_text(TINY.replace("2, 2 (1) : 1", "2, 5 (1) : 1"))
    with pytest.raises(FllError, match=r"bad\.fis: rule code 5 names term #5.*line 26, "
                       r"token '5'"):
        fuzzy.load_fis(p)


def test_arguments_checked():
    with pytest.raises(ValueError, match="semantics must be one of"):
        fuzzy.load_fis(TINY, semantics="matlab")
    with pytest.raises(ValueError, match="duplicate_terms must be one of"):
        fuzzy.load_fis(TINY, duplicate_terms="any")
    with pytest.raises(ValueError, match="default_resolution must be an int"):
        fuzzy.load_fis(TINY, default_resolution=0)
    with pytest.raises(TypeError, match="expected a str"):
        fuzzy.load_fis(3)
    assert fuzzy.load_fis(TINY, semantics="fuzzylite8").structure.outputs[0].resolution == 1000


def test_load_dispatches_on_suffix(tmp_path):
    eng = fuzzy.load_fis(TINY)
    for suffix in (".fis", ".FIS", ".fll"):
        p = tmp_path / f"e{suffix}"
        fuzzy.save(eng, p)
        assert _canon(fuzzy.load(p)) == _canon(eng)
    assert (tmp_path / "e.fll").read_text().startswith("Engine: tiny")
    for bad in ("e.txt", "e"):
        with pytest.raises(ValueError, match=r"unknown engine format .*\['.fll', '.fis', "
                           r"'.fcl'\]"):
            fuzzy.load(tmp_path / bad)
    with pytest.raises(TypeError, match="path must be a str or os.PathLike"):
        fuzzy.load(3)
    with pytest.raises(TypeError, match=r"load_fis \(.fis files\) takes no keyword 'dialect'"):
        fuzzy.load(tmp_path / "e.fis", dialect=5)


def test_fuzzylites_unclosed_binarymf_quote():
    """fuzzylite's FisExporter writes ``'binarymf,[...]`` (a quote missing); its importer,
    which drops quotes, reads it, and so does load_fis."""
    eng = fuzzy.load_fis(TINY.replace("MF2='hi':'trimf',[0 1 1]", "MF2='hi':'binarymf,[0.5 1]"))
    t = eng.structure.inputs[0].terms[1]
    assert (t.name, t.kind) == ("hi", "Binary")
    np.testing.assert_array_equal(eng.params.inputs[0].terms[1], [0.5, 1.0, 1.0])
    assert "MF2='hi':'binarymf',[0.5 1.0]" in fuzzy.write_fis(eng)


def test_weighted_aggregation_is_refused_only_where_it_counts():
    """fuzzylite 8 groups a weighted output's activations by its aggregation first; .fis
    (MATLAB) weighs every rule, so write_fis refuses that, and only under fuzzylite8."""
    import dataclasses

    for semantics, refused in (("fuzzylite6", False), ("fuzzylite8", True)):
        eng = fuzzy.load_fis(SUGENO, semantics=semantics)
        S = eng.structure
        S = dataclasses.replace(S, outputs=(dataclasses.replace(S.outputs[0],
                                                                aggregation="Maximum"),))
        if refused:
            with pytest.raises(ValueError, match="groups its activations by Maximum"):
                format_fis(S, eng.params)
        else:
            assert "DefuzzMethod='wtaver'" in format_fis(S, eng.params)
