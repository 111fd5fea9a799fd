"""FCL (IEC 61131-7) reader and writer: ``fuzzy.load_fcl`` / ``fuzzy.write_fcl``.

Oracles:
- fuzzylite C++ main's 39 example engines as ``.fcl`` (written by its FclExporter), with the
  ``.fll`` and ``.fld`` beside them (../shared/data/fuzzylite/fuzzylite-main). Each ``.fcl``
  is read into exactly the engine (structure and bitwise parameters) that the ``.fll``
  gives; those ``.fll``/``.fld`` are byte-identical to fuzzylite-6.0's (tsukamoto's ``.fld``
  to fuzzylite-7.0-main's), whose parity test_parity.py checks; three engines are also
  evaluated here against their ``.fld`` directly, all 39 with ``-m slow``;
- fuzzylite's FclExporter output itself, token by token, for the writer;
- hand-written FLL equivalents of IEC-syntax engines (read by the FLL reader), and a hand
  calculation of a weighted singleton (COGS) engine;
- pyfuzzylite 8's Centroid default resolution for ``semantics="fuzzylite8"``.
"""

from __future__ import annotations

import dataclasses
import os
import pathlib
import re
import subprocess

import jax
import numpy as np
import pytest

from ds_jax import fuzzy
from ds_jax.fuzzy import FllError, _fll

from ..conftest import DATA, data_path

MAIN = DATA / "fuzzylite" / "fuzzylite-main"
TSK = ("Constant", "Linear", "Function")


def _rel_paths(root: pathlib.Path, suffix: str, skip_original=True):
    if not root.exists():
        return [pytest.param("missing", id="no-data")]
    return [pytest.param(p.relative_to(root).as_posix(), id=p.relative_to(root).as_posix())
            for p in sorted(root.rglob(f"*{suffix}"))
            if not (skip_original and "original" in p.parts)]


def _plain(S):
    """``S`` without what FCL does not keep: descriptions, a weighted type that FCL's
    COGS infers from the terms (TakagiSugeno when all are Constant/Linear/Function,
    Tsukamoto when none is) spelled Automatic, and the resolution of an output whose
    defuzzifier has no use for it."""
    def out(v):
        tsk = {t.kind in TSK for t in v.terms}
        inferred = "TakagiSugeno" if tsk == {True} else "Tsukamoto" if tsk == {False} else None
        wt = "Automatic" if v.weighted_type == inferred else v.weighted_type
        res = v.resolution if v.defuzzifier in _fll.INTEGRAL_DEFUZZIFIERS else 0
        return dataclasses.replace(v, weighted_type=wt, description="", resolution=res)

    return dataclasses.replace(
        S, description="", inputs=tuple(dataclasses.replace(v, description="") for v in S.inputs),
        outputs=tuple(out(v) for v in S.outputs),
        blocks=tuple(dataclasses.replace(b, description="") for b in S.blocks))


def _same_engine(a, b):
    assert _plain(a.structure) == _plain(b.structure)
    la, ta = jax.tree.flatten(a.params)
    lb, tb = jax.tree.flatten(b.params)
    assert ta == tb
    for x, y in zip(la, lb):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def _resolutions(fll_text: str) -> dict:
    """Output name -> resolution, as the .fll writes it (FCL has no resolution)."""
    return {m[0]: int(m[1]) for m in re.findall(
        r"OutputVariable: (\S+)(?:(?!OutputVariable:).)*?defuzzifier: \w+ (\d+)\n", fll_text,
        re.DOTALL)}


def _with_resolutions(eng, res: dict):
    outs = tuple(dataclasses.replace(v, resolution=res[v.name]) if v.name in res else v
                 for v in eng.structure.outputs)
    return eng.replace(structure=dataclasses.replace(eng.structure, outputs=outs))


def _main_pair(rel):
    fcl = data_path("fuzzylite", "fuzzylite-main", rel)
    fll = fcl.with_suffix(".fll")
    # fuzzylite C++ binds rules to the first of duplicate term names (juggler)
    got = fuzzy.load_fcl(fcl, duplicate_terms="first")
    got = _with_resolutions(got, _resolutions(fll.read_text(encoding="utf-8")))
    return got, fuzzy.load_fll(fll, duplicate_terms="first")


@pytest.mark.parametrize("rel", _rel_paths(MAIN, ".fcl"))
def test_fuzzylite_fcl_is_its_fll_engine(rel):
    if rel == "missing":
        data_path("fuzzylite", "fuzzylite-main")
    got, want = _main_pair(rel)
    # fuzzylite's FclExporter does not write an input's lock-range (hybrid/tipper.fll has
    # it); it cannot change the .fld, whose inputs fuzzylite takes inside the ranges
    S = want.structure
    unlocked = tuple(dataclasses.replace(v, lock_range=False) for v in S.inputs)
    _same_engine(got, want.replace(structure=dataclasses.replace(S, inputs=unlocked)))


FAST_FLD = ("takagi-sugeno/approximation.fcl", "mamdani/SimpleDimmerChained.fcl",
            "tsukamoto/tsukamoto.fcl")


def _fld_cases():
    """The three of FAST_FLD always; every other .fcl only with ``-m slow`` (each compiles
    its engine: about a minute for all on the 2-core CPU)."""
    return [p if p.values[0] in FAST_FLD or p.values[0] == "missing"
            else pytest.param(*p.values, id=p.id, marks=pytest.mark.slow)
            for p in _rel_paths(MAIN, ".fcl")]


@pytest.mark.parametrize("rel", _fld_cases())
def test_fuzzylite_fcl_reproduces_fld(rel, request):
    if rel == "missing":
        data_path("fuzzylite", "fuzzylite-main")
    if rel not in FAST_FLD and "slow" not in (request.config.getoption("markexpr") or ""):
        pytest.skip("the .fld check of every .fcl compiles each engine: run with -m slow")
    eng, _ = _main_pair(rel)
    names, data = fuzzy.read_fld(data_path("fuzzylite", "fuzzylite-main",
                                           rel.replace(".fcl", ".fld")))
    n = len(eng.input_names)
    assert names == [*eng.input_names, *eng.output_names]
    got, ref = fuzzy.evaluate(eng, data[:, :n], nan_policy="propagate"), data[:, n:]
    for j in range(ref.shape[1]):
        lo, hi = np.asarray(eng.params.outputs[j].range)
        same = (np.isnan(got[:, j]) & np.isnan(ref[:, j])) | (got[:, j] == ref[:, j])
        with np.errstate(invalid="ignore"):  # inf - inf where both are inf
            err = np.where(same, 0.0, np.abs(got[:, j] - ref[:, j]))
        assert np.nanmax(np.where(np.isnan(err), np.inf, err)) <= 1e-6 * max(1.0, hi - lo)


def _three_decimals(tok: str) -> str:
    try:
        return f"{float(tok):.3f}"
    except ValueError:
        return tok


def _tokens(text: str) -> list[str]:
    """Lines as tokens, numbers at fuzzylite's 3 decimals, ';' and comments dropped; in
    rules, parentheses (fuzzylite's files have none) and ``with 1.0`` too."""
    out = []
    for line in text.splitlines():
        if line.startswith("//") or not line.strip():
            continue
        spaced = line.replace(";", " ").replace("(", " ( ").replace(")", " ) ")
        toks = spaced.replace(",", " , ").split()
        toks = list(map(_three_decimals, toks))
        if toks[0] == "RULE":
            toks = [t for t in toks if t not in "()"]
            if toks[-2:] == ["with", "1.000"]:
                toks = toks[:-2]
        out.append(" ".join(toks))
    return out


@pytest.mark.parametrize("rel", _rel_paths(MAIN, ".fcl"))
def test_writer_writes_what_fuzzylite_writes(rel):
    if rel == "missing":
        data_path("fuzzylite", "fuzzylite-main")
    path = data_path("fuzzylite", "fuzzylite-main", rel)
    ref = path.read_text(encoding="utf-8")
    assert not any("(" in ln for ln in ref.splitlines() if ln.strip().startswith("RULE "))
    ours = fuzzy.write_fcl(fuzzy.load_fcl(path, duplicate_terms="first"))
    assert _tokens(ours) == _tokens(ref)
    assert fuzzy.write_fcl(fuzzy.load_fcl(path, duplicate_terms="first"),
                           fuzzylite_compatible=True) == ours


def _all_fll():
    out = []
    for ver in ("fuzzylite-6.0", "fuzzylite-main"):
        root = DATA / "fuzzylite" / ver
        out += [pytest.param(ver, p.relative_to(root).as_posix(),
                             id=f"{ver}/{p.relative_to(root).as_posix()}")
                for p in sorted(root.rglob("*.fll"))] if root.exists() else []
    return out or [pytest.param("missing", "missing", id="no-data")]


@pytest.mark.parametrize("ver,rel", _all_fll())
def test_every_fuzzylite_engine_round_trips(ver, rel):
    if ver == "missing":
        data_path("fuzzylite")
    for semantics in ("fuzzylite6", "fuzzylite8"):  # 8: other default resolution
        eng = fuzzy.load_fll(data_path("fuzzylite", ver, rel), duplicate_terms="first",
                             semantics=semantics)
        back = fuzzy.load_fcl(fuzzy.write_fcl(eng), duplicate_terms="first",
                              semantics=semantics)
        _same_engine(back, eng)


def _fuzzylite_cli():
    """fuzzylite C++'s command line (``DS_JAX_FUZZYLITE``: built from fuzzylite's sources,
    e.g. ``g++ -std=c++11 -I. $(find src -name '*.cpp') -o fuzzylite`` in a checkout of
    main at 13b3122), or skip."""
    cli = os.environ.get("DS_JAX_FUZZYLITE")
    if not cli or not os.access(cli, os.X_OK):
        pytest.skip("set DS_JAX_FUZZYLITE to a fuzzylite C++ command line to compare with")
    return cli


@pytest.mark.parametrize("ver,rel", _all_fll())
def test_fuzzylite_cli_reads_what_we_write_and_we_read_what_it_writes(ver, rel, tmp_path):
    cli = _fuzzylite_cli()
    if ver == "missing":
        data_path("fuzzylite")
    fll = data_path("fuzzylite", ver, rel)

    def run(src, fmt_in, dst, fmt_out):
        subprocess.run([cli, "-i", str(src), "-if", fmt_in, "-o", str(dst), "-of", fmt_out,
                        "-decimals", "17"], check=True, capture_output=True)

    # fuzzylite's importer reads COG as its default resolution, 1000, and has no FUZZIFY LOCK
    eng = fuzzy.load_fll(fll, duplicate_terms="first", default_resolution=1000,
                         semantics="fuzzylite8")
    S = eng.structure
    eng = eng.replace(structure=dataclasses.replace(
        S, inputs=tuple(dataclasses.replace(v, lock_range=False) for v in S.inputs),
        outputs=tuple(dataclasses.replace(v, resolution=1000) for v in S.outputs)))
    (tmp_path / "ours.fcl").write_text(fuzzy.write_fcl(eng, fuzzylite_compatible=True))
    run(tmp_path / "ours.fcl", "fcl", tmp_path / "theirs.fll", "fll")
    back = fuzzy.load_fll(tmp_path / "theirs.fll", duplicate_terms="first",
                          default_resolution=1000, semantics="fuzzylite8")
    _close_engines(back, eng)
    run(fll, "fll", tmp_path / "theirs.fcl", "fcl")  # and the other way
    got = _with_resolutions(fuzzy.load_fcl(tmp_path / "theirs.fcl", duplicate_terms="first"),
                            _resolutions(fll.read_text(encoding="utf-8")))
    want = fuzzy.load_fll(fll, duplicate_terms="first")
    S = want.structure
    _close_engines(got, want.replace(structure=dataclasses.replace(
        S, inputs=tuple(dataclasses.replace(v, lock_range=False) for v in S.inputs))))


def _close_engines(a, b):
    """Like _same_engine, for engines that went through fuzzylite's 17-decimal text:
    parameters to 1e-15 relative, Function formulas without their spaces (fuzzylite's
    importer drops them)."""
    def squeeze(S):
        def terms(v):
            return tuple(dataclasses.replace(t, expr=t.expr.text.replace(" ", ""))
                         if t.expr is not None else t for t in v.terms)
        return dataclasses.replace(
            S, inputs=tuple(dataclasses.replace(v, terms=terms(v)) for v in S.inputs),
            outputs=tuple(dataclasses.replace(v, terms=terms(v)) for v in S.outputs))

    assert squeeze(_plain(a.structure)) == squeeze(_plain(b.structure))
    la, ta = jax.tree.flatten(a.params)
    lb, tb = jax.tree.flatten(b.params)
    assert ta == tb
    for x, y in zip(la, lb):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-15, atol=0)


def test_round_trip_outputs_identical_under_both_semantics():
    path = data_path("fuzzylite", "fuzzylite-main", "mamdani", "SimpleDimmerChained.fll")
    for semantics in ("fuzzylite6", "fuzzylite8"):
        eng = fuzzy.load_fll(path, semantics=semantics)  # resolutions 200 and 500
        text = fuzzy.write_fcl(eng)
        assert text.count("RESOLUTION := ") == 2
        back = fuzzy.load_fcl(text, semantics=semantics)
        assert back.structure == eng.structure
        _same_engine(back, eng)
    x = np.linspace(0.0, 1.0, 23)[:, None]
    np.testing.assert_array_equal(fuzzy.evaluate(back, x, nan_policy="propagate"),
                                  fuzzy.evaluate(eng, x, nan_policy="propagate"))


def test_default_resolution_follows_semantics():
    text = ("FUNCTION_BLOCK r\nVAR_INPUT x : REAL; END_VAR\nVAR_OUTPUT y : REAL; END_VAR\n"
            "FUZZIFY x\nRANGE := (0 .. 1);\nTERM a := (0, 0) (1, 1);\nEND_FUZZIFY\n"
            "DEFUZZIFY y\nRANGE := (0 .. 1);\nTERM a := (0, 0) (1, 1);\nMETHOD : COG;\n"
            "ACCU : MAX;\nEND_DEFUZZIFY\nRULEBLOCK b\nACT : MIN;\n"
            "RULE 1 : IF x IS a THEN y IS a;\nEND_RULEBLOCK\nEND_FUNCTION_BLOCK\n")
    fl = pytest.importorskip("fuzzylite")
    six = fuzzy.load_fcl(text).structure.outputs[0].resolution
    eight = fuzzy.load_fcl(text, semantics="fuzzylite8").structure.outputs[0].resolution
    assert (six, eight) == (100, fl.Centroid().resolution)  # fuzzylite 6.0: 100
    assert fuzzy.load_fcl(text, default_resolution=7).structure.outputs[0].resolution == 7
    assert "RESOLUTION" not in fuzzy.write_fcl(fuzzy.load_fcl(text))
    with pytest.raises(ValueError, match="default_resolution"):
        fuzzy.load_fcl(text, default_resolution=0)
    with pytest.raises(ValueError, match="semantics"):
        fuzzy.load_fcl(text, semantics="fuzzylite7")


# ----------------------------------------------------------------------------- IEC syntax

IEC = """(* IEC 61131-7 style: upper-case keywords, ACCU in the rule block, OR implied by AND *)
FUNCTION_BLOCK tipper
VAR_INPUT
    service, food : REAL;   // two at once
END_VAR
VAR_OUTPUT
    tip : LREAL;
END_VAR
FUZZIFY service
    TERM poor := (0, 1) (4, 0);
    TERM good := (1, 0) (4, 1) (6, 1) (9, 0);
    TERM excellent := (6, 0) (9, 1);
    RANGE := (0 .. 10);
END_FUZZIFY
FUZZIFY food
    RANGE := (0 .. 10);
    TERM rancid := trapezoid 0 0 1 3;
    TERM delicious := (7, 0)
                      (9, 1);
END_FUZZIFY
DEFUZZIFY tip
    RANGE := (0 .. 30);
    TERM cheap := (0,0) (5,1) (10,0);
    TERM average := Triangle 10 15 20;
    TERM generous := Triangle 20 25 30 0.5;
    METHOD : CoG;
    DEFAULT := 0;
END_DEFUZZIFY
/* C comments too (jFuzzyLogic) */
OPTION
    vendor specific : skipped;
END_OPTION
RULEBLOCK No1
    AND : MIN;
    ACT : MIN;
    ACCU : MAX;
    RULE 1 : IF service IS poor OR food IS rancid THEN tip IS cheap;
    RULE 2 : IF service IS good
             THEN tip IS average;
    RULE 3 : IF service IS excellent AND NOT food IS rancid THEN tip IS VERY generous
             WITH 0.75;
    RULE 4 : if food is not delicious then tip is cheap
END_RULEBLOCK
END_FUNCTION_BLOCK
"""

IEC_AS_FLL = """Engine: tipper
InputVariable: service
  range: 0 10
  term: poor Discrete 0 1 4 0
  term: good Discrete 1 0 4 1 6 1 9 0
  term: excellent Discrete 6 0 9 1
InputVariable: food
  range: 0 10
  term: rancid Trapezoid 0 0 1 3
  term: delicious Discrete 7 0 9 1
OutputVariable: tip
  range: 0 30
  aggregation: Maximum
  defuzzifier: Centroid 100
  default: 0
  term: cheap Discrete 0 0 5 1 10 0
  term: average Triangle 10 15 20
  term: generous Triangle 20 25 30 0.5
RuleBlock: No1
  conjunction: Minimum
  disjunction: Maximum
  implication: Minimum
  rule: if service is poor or food is rancid then tip is cheap
  rule: if service is good then tip is average
  rule: if service is excellent and food is not rancid then tip is very generous with 0.75
  rule: if food is not delicious then tip is cheap
"""


def test_iec_syntax_is_the_hand_written_fll_engine():
    eng = fuzzy.load_fcl(IEC)
    _same_engine(eng, fuzzy.load_fll(IEC_AS_FLL))
    assert eng.structure == fuzzy.load_fll(IEC_AS_FLL).structure
    _same_engine(fuzzy.load_fcl(fuzzy.write_fcl(eng)), eng)
    # IEC 61131-7 pairs AND and OR by De Morgan: PROD's partner is ASUM, and back
    for declared, implied in (("AND : PROD", ("AlgebraicProduct", "AlgebraicSum")),
                              ("OR : ASUM", ("AlgebraicProduct", "AlgebraicSum")),
                              ("OR : BSUM", ("BoundedDifference", "BoundedSum"))):
        b = fuzzy.load_fcl(IEC.replace("AND : MIN", declared)).structure.blocks[0]
        assert (b.conjunction, b.disjunction) == implied


SINGLETONS = """FUNCTION_BLOCK s
VAR_INPUT x : REAL; END_VAR
VAR_OUTPUT y : REAL; z : REAL; END_VAR
FUZZIFY x
  RANGE := (0 .. 1);
  TERM low := (0, 1) (1, 0);
  TERM high := (0, 0) (1, 1);
END_FUZZIFY
DEFUZZIFY y
  TERM a := 0;
  TERM b := 10;
  METHOD : COGS;
  DEFAULT := 7;
END_DEFUZZIFY
DEFUZZIFY z
  TERM c := -2.5;
  METHOD : COGSS;
  DEFAULT := NC;
END_DEFUZZIFY
RULEBLOCK r
  RULE 1 : IF x IS low THEN y IS a, z IS c;
  RULE 2 : IF x IS high THEN y IS b WITH 0.5;
END_RULEBLOCK
END_FUNCTION_BLOCK
"""


def test_weighted_singletons_by_hand():
    eng = fuzzy.load_fcl(SINGLETONS)
    y, z = eng.structure.outputs
    assert (y.defuzzifier, z.defuzzifier, y.lock_previous, z.lock_previous) == (
        "WeightedAverage", "WeightedSum", False, True)
    assert float(eng.params.outputs[0].default) == 7.0
    assert np.isnan(eng.params.outputs[1].default)
    got = fuzzy.evaluate(eng, [[0.4], [0.8]])
    # x = 0.4: low 0.6, high 0.4 * weight 0.5 = 0.2 -> y = (0.6*0 + 0.2*10) / 0.8 = 2.5;
    # z = WeightedSum of c alone = 0.6 * -2.5. x = 0.8: y = 0.4*10 / (0.2 + 0.4)
    np.testing.assert_allclose(got, [[2.5, -1.5], [4.0 / 0.6, -0.5]], rtol=0, atol=1e-12)


# --------------------------------------------------------------------- errors and refusals

HEAD = "FUNCTION_BLOCK e\nVAR_INPUT x : REAL; END_VAR\nVAR_OUTPUT y : REAL; END_VAR\n"
BODY = ("FUZZIFY x\nRANGE := (0 .. 1);\nTERM a := (0, 0) (1, 1);\nEND_FUZZIFY\n"
        "DEFUZZIFY y\nTERM b := 1;\nMETHOD : COGS;\nEND_DEFUZZIFY\n"
        "RULEBLOCK r\nRULE 1 : IF x IS a THEN y IS b;\nEND_RULEBLOCK\nEND_FUNCTION_BLOCK\n")

BAD = [  # (text, line, token, part of the message)
    (HEAD + BODY.replace("RANGE := (0 .. 1)", "RANGE := (0 .. one)"), 5, "one",
     "expected a number"),
    (HEAD + BODY.replace("TERM a := (0, 0)", "TERM a := Trapezium 0 0"), 6, "Trapezium",
     "unknown term kind"),
    (HEAD + BODY.replace("(1, 1);", "(1 1);"), 6, "1", "expected points"),
    (HEAD + BODY.replace("FUZZIFY x\n", "FUZZIFY w\n", 1), 4, "w", "not declared"),
    (HEAD + BODY.replace("COGS", "CENTER"), 10, "CENTER", "unknown defuzzification"),
    (HEAD + BODY.replace("IF x IS a", "IF NOT (x IS a)"), 13, "NOT", "NOT before"),
    (HEAD + BODY.replace("IF x IS a THEN y IS b;", "IF x IS a\n THEN y IS c;"), 14, "c",
     "unknown term"),
    (HEAD + BODY.replace("END_RULEBLOCK\n", ""), 14, "END_FUNCTION_BLOCK",
     "expected END_RULEBLOCK"),
    (HEAD + BODY.replace("END_FUNCTION_BLOCK\n", ""), 14, "<end>", "END_FUNCTION_BLOCK is"),
    (HEAD + BODY + "FUNCTION_BLOCK f\n", 16, "FUNCTION_BLOCK", "one FUNCTION_BLOCK"),
    (HEAD + BODY.replace("RULEBLOCK r\n", "RULEBLOCK r\nACT : SUPREMUM;\n"), 13, "SUPREMUM",
     "unknown ACT"),
    (HEAD + BODY.replace("METHOD", "(* open\nMETHOD"), 10, "(*", "never closed"),
    (HEAD.replace("REAL", "BOOL", 1) + BODY, 2, "BOOL", "numeric type"),
    (HEAD + BODY.replace("DEFUZZIFY y\n", "DEFUZZIFY y\nDEFAULT := 0 | KEEP;\n"), 9, "KEEP",
     "NC"),
    (HEAD + BODY.replace("DEFUZZIFY y\n", "FUZZIFY y\n"), 8, "y", "use DEFUZZIFY"),
    (HEAD + BODY.replace("COGS", "COG"), 8, "y", "give RANGE := (lo .. hi)"),
]


@pytest.mark.parametrize("text,line,token,message", BAD, ids=[b[3] for b in BAD])
def test_errors_name_file_line_and_token(tmp_path, text, line, token, message):
    fuzzy.load_fcl(HEAD + BODY)  # the unbroken engine loads
    path = tmp_path / "bad.fcl"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(FllError) as info:
        fuzzy.load_fcl(path)
    e = info.value
    assert (e.line, e.token) == (line, token), str(e)
    assert str(path) in str(e) and f"line {line}" in str(e) and repr(token) in str(e)
    assert message in str(e)
    with pytest.raises(FllError) as info:  # as text: the same line and token, no file
        fuzzy.load_fcl(text)
    assert (info.value.line, info.value.token) == (line, token)


def test_names_that_start_like_keywords():
    text = ("FUNCTION_BLOCK e\nVAR_INPUT\nVAR1 : REAL;\nEND_VAR\nVAR_OUTPUT\nTERM2 : REAL;\n"
            "END_VAR\nFUZZIFY VAR1\nRANGE := (0 .. 1);\nTERM RULE3 := (0, 0) (1, 1);\n"
            "END_FUZZIFY\nDEFUZZIFY TERM2\nTERM b := 1;\nMETHOD : COGS;\nEND_DEFUZZIFY\n"
            "RULEBLOCK r\nRULE 1 : IF VAR1 IS RULE3\nTHEN TERM2 IS b;\nEND_RULEBLOCK\n"
            "END_FUNCTION_BLOCK\n")
    eng = fuzzy.load_fcl(text)
    assert (eng.input_names, eng.output_names) == (("VAR1",), ("TERM2",))
    assert eng.structure.inputs[0].terms[0].name == "RULE3"
    assert eng.n_rules == 1


def test_foreign_files_are_refused_without_quoting_them(tmp_path):
    path = tmp_path / "secret.fcl"
    path.write_text("password = hunter2\n", encoding="utf-8")
    with pytest.raises(FllError, match="not an FCL engine") as info:
        fuzzy.load_fcl(path)
    assert "hunter2" not in str(info.value)
    with pytest.raises(FileNotFoundError):
        fuzzy.load_fcl(tmp_path / "missing.fcl")
    with pytest.raises(TypeError):
        fuzzy.load_fcl(b"FUNCTION_BLOCK")


NEWER = """Engine: newer
hedge: twice HedgeFunction min(1, 2*x)
InputVariable: x
  range: 0 1
  term: a Arc 0 1
  term: b Binary 0.5 inf
  term: c SemiEllipse 0.2 0.8 0.9
OutputVariable: y
  range: 0 1
  aggregation: Maximum
  defuzzifier: Centroid 100
  term: lo Arc 1 0
  term: hi Binary 0.5 -inf
RuleBlock: r
  conjunction: TNormFunction a*b
  disjunction: Maximum
  implication: Minimum
  activation: First 2 0.1
  rule: if x is a and x is twice b then y is lo
  rule: if x is c or x is b then y is hi
"""


def test_fuzzylite8_additions():
    """pyfuzzylite 8's terms round-trip; its formula norms and hedges and its activation
    methods have no FCL spelling (fuzzylite's FCL knows General only): refused, each named."""
    with pytest.raises(ValueError) as info:
        fuzzy.write_fcl(fuzzy.load_fll(NEWER))
    for what in ("formula hedge 'twice'", "hedge 'twice' in rule 1",
                 "AND operator 'TNormFunction a*b'", "activation 'First'"):
        assert what in str(info.value)
    plain = fuzzy.load_fll(NEWER.replace("hedge: twice HedgeFunction min(1, 2*x)\n", "")
                           .replace("twice", "very").replace("TNormFunction a*b", "Minimum")
                           .replace("First 2 0.1", "General"), semantics="fuzzylite8")
    text = fuzzy.write_fcl(plain)
    assert "TERM b := Binary 0.5 inf;" in text
    _same_engine(fuzzy.load_fcl(text, semantics="fuzzylite8"), plain)


def test_writer_refuses_what_fcl_cannot_hold(tmp_path):
    eng = fuzzy.load_fcl(SINGLETONS)
    S = eng.structure
    tsu = dataclasses.replace(S.outputs[0], weighted_type="Tsukamoto")
    with pytest.raises(ValueError, match="WeightedAverage Tsukamoto of output 'y'"):
        fuzzy.write_fcl(eng.replace(structure=dataclasses.replace(
            S, outputs=(tsu,) + S.outputs[1:])))
    renamed = dataclasses.replace(S.inputs[0], name="x-1")
    with pytest.raises(ValueError, match="variable 'x-1'"):
        fuzzy.write_fcl(eng.replace(structure=dataclasses.replace(S, inputs=(renamed,))))
    tip = fuzzy.load_fcl(IEC, default_resolution=200)  # COG at 200: an extension
    text = fuzzy.write_fcl(tip, path=tmp_path / "tip.fcl")
    assert "RESOLUTION := 200;" in text
    assert (tmp_path / "tip.fcl").read_text(encoding="utf-8") == text
    assert fuzzy.load_fcl(tmp_path / "tip.fcl").structure == tip.structure
    with pytest.raises(ValueError, match="RESOLUTION 200 of 'tip'.*cannot read"):
        fuzzy.write_fcl(tip, fuzzylite_compatible=True)
    with pytest.raises(TypeError):
        fuzzy.write_fcl(IEC)


def test_descriptions_become_comments():
    eng = fuzzy.load_fll(IEC_AS_FLL.replace("Engine: tipper\n", "Engine: tipper\n"
                                            "description: tips (* not a comment *)\n"))
    S = eng.structure
    outs = (dataclasses.replace(S.outputs[0], description="two\nlines"),)
    text = fuzzy.write_fcl(eng.replace(structure=dataclasses.replace(S, outputs=outs)))
    assert "FUNCTION_BLOCK tipper\n// tips (* not a comment *)\n" in text
    assert "DEFUZZIFY tip\n  // two lines\n" in text
    assert fuzzy.load_fcl(text).structure == fuzzy.load_fll(IEC_AS_FLL).structure


def test_locks_and_enabled_flags_round_trip():
    text = (HEAD + BODY).replace("RANGE := (0 .. 1);", "RANGE := (0 .. 1);\nLOCK : RANGE;\n"
                                 "ENABLED : FALSE;").replace(
        "METHOD : COGS;", "METHOD : COGS;\nDEFAULT := 0.5 | NC;\nLOCK : RANGE;")
    eng = fuzzy.load_fcl(text)
    (x,), (y,) = eng.structure.inputs, eng.structure.outputs
    assert (x.lock_range, x.enabled, y.lock_range, y.lock_previous) == (True, False, True, True)
    assert float(eng.params.outputs[0].default) == 0.5
    out = fuzzy.write_fcl(eng)
    assert "LOCK : PREVIOUS | RANGE;" in out  # fuzzylite's importer keeps both flags
    assert fuzzy.load_fcl(out).structure == eng.structure
    with pytest.raises(ValueError, match="LOCK : RANGE of input 'x'"):
        fuzzy.write_fcl(eng, fuzzylite_compatible=True)
