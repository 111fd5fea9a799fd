"""Property-based fuzzing of the MATLAB ``.fis`` reader: every input loads or raises FllError.

Inputs: random text and bytes; mutations (the FLL fuzzer's ``_mutate``: lines and tokens
deleted, duplicated, swapped, replaced by extreme numbers and junk) of fuzzylite-main's
``.fis`` files, exported and MATLAB/Octave originals (../shared/data, skipped when
absent), and of a hand-written engine with every section. The contract (docs/fuzzy.md):
``load_fis`` returns an engine or raises ``FllError`` -- never another exception type,
and never compiles (pure Python, milliseconds). Whatever loads is written by
``write_fis`` or refused with a ValueError, and what is written reads back to the same
text.
"""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from ds_jax import fuzzy
from ds_jax.fuzzy import FllError

from ..conftest import DATA
from .test_fuzz_fll import EXTREME, FUZZ, JUNK, MAX_BYTES, _mutants, _mutate

ROOT = DATA / "fuzzylite" / "fuzzylite-main"
HAND = """[System]
Name='hand'
Type='sugeno'
AndMethod='prod'
OrMethod='probor'
ImpMethod='prod'
AggMethod='sum'
DefuzzMethod='wtaver'

[Input1]
Name='a'
Range=[-1 1]
NumMFs=3
MF1='n':'gbellmf',[0.5 2 -1]
MF2='z':'gauss2mf',[0.2 -0.1 0.2 0.1]
MF3='p':'dsigmf',[10 0 10 0.5]

[Input2]
Name='b'
Range=[0 10]
NumMFs=2
MF1='lo':'pimf',[0 1 3 5]
MF2='hi':'psigmf',[2 5 -2 9]

[Output1]
Name='y'
Range=[0 1]
NumMFs=2
MF1='c':'constant',[0.25]
MF2='l':'linear',[0.1 -0.2 0.3]

[Rules]
1 1, 1 (1) : 1
-2.2 0, 2 (0.5) : 2
3.05 2.3, 1 (1) : 1
0.99 -1, -2 (1) : 2
"""


def _bases():
    out = [HAND]
    if ROOT.exists():
        out += [p.read_text(encoding="utf-8") for p in sorted(ROOT.rglob("*.fis"))
                if p.stat().st_size <= MAX_BYTES]
    return out


BASES = _bases()
FIS_JUNK = JUNK + ["[System]", "[Input1]", "[Output1]", "[Rules]", "[Input9]", "=", "'",
                   "''", "[", "]", ",", "(", ")", "%", "//", "MF1=", "'trimf'", "'linear'",
                   "'function'", "0.99", "-0.99", "1.4", ": 1", ": 2", "(1)", "NaN"]


def _engine_or_fll_error(text):
    assert "\n" in text
    try:
        eng = fuzzy.load_fis(text)
    except FllError as e:
        assert isinstance(e.base, str) and (e.line is None or e.line >= 1)
        assert len(str(e)) < 2_000
        return None
    assert isinstance(eng, fuzzy.Engine)
    return eng


def _written_back(eng):
    """write_fis writes it or names what it cannot hold; what it writes is a fixed point."""
    try:
        text = fuzzy.write_fis(eng)
    except ValueError as e:
        assert str(e).startswith("write_fis: ")
        return
    assert fuzzy.write_fis(fuzzy.load_fis(text)) == text


def test_bases_load_and_write():
    for text in BASES:
        try:
            eng = fuzzy.load_fis(text, duplicate_terms="first")
        except FllError as e:  # test_fis.EXPECTED: chained outputs, MATLAB expressions
            assert "at least one input code" in str(e) or "'-pi/4'" in str(e)
            continue
        _written_back(eng)
    assert len(BASES) > 1 or not ROOT.exists()


@FUZZ
@given(st.text(max_size=400))
def test_random_text(text):
    _engine_or_fll_error(text + "\n")


@FUZZ
@given(st.text(st.characters(codec="utf-8"), max_size=300))
def test_random_text_after_system(text):
    _engine_or_fll_error("[System]\n" + text + "\n")


@FUZZ
@given(st.lists(st.sampled_from(FIS_JUNK + EXTREME), max_size=12),
       st.sampled_from(["[System]", "[Input1]", "[Output1]", "[Rules]"]))
def test_token_soup_in_a_section(tokens, section):
    head = HAND.split(section)[0] + section + "\n"
    eng = _engine_or_fll_error(head + " ".join(tokens) + "\n")
    if eng is not None:
        _written_back(eng)


@FUZZ
@given(_mutants(BASES))
def test_mutated_engines(case):
    eng = _engine_or_fll_error(_mutate(*case))
    if eng is not None:
        _written_back(eng)


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz_fis") / "engine.fis"


@FUZZ
@given(st.binary(max_size=400), st.sampled_from(["", "[System]\n", "\ufeff[System]\n"]))
def test_random_bytes_in_a_file(scratch, data, head):
    """Files: random bytes (NUL, invalid UTF-8, CR line ends, a BOM), read as a path."""
    scratch.write_bytes(head.encode("utf-8") + data)
    for arg in (scratch, str(scratch)):
        try:
            eng = fuzzy.load_fis(arg)
        except FllError as e:
            assert "\x00" not in str(e)
            continue
        assert isinstance(eng, fuzzy.Engine)
