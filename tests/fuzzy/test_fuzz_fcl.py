"""Property-based fuzzing of the FCL reader: every input loads or raises FllError.

Inputs: random text and bytes; FCL keyword soup; mutations of fuzzylite C++ main's
``.fcl`` examples (in ../shared/data, left out when absent) and of test_fcl's IEC-syntax
engines: test_fuzz_fll's (tokens deleted, duplicated or replaced, numbers replaced by
extreme values, lines deleted, duplicated and shuffled) with FCL keywords and punctuation
dropped in, or only numbers replaced (extreme values, random floats), which keeps most
mutants loadable so the writer meets odd values. The contract
(docs/fuzzy.md, "FCL"): ``load_fcl`` returns an engine or raises ``FllError`` -- never
another exception type -- without compiling; whatever loads, ``write_fcl`` writes, and
the text loads back into the same engine (bitwise parameters) and writes the same text.
"""

from __future__ import annotations

import random
import re

import jax
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from ds_jax import fuzzy
from ds_jax.fuzzy import FllError

from ..conftest import DATA
from .test_fcl import IEC, SINGLETONS
from .test_fuzz_fll import EXTREME, FUZZ, MAX_BYTES, _mutants, _mutate

MAIN = DATA / "fuzzylite" / "fuzzylite-main"
FCL_JUNK = ["FUNCTION_BLOCK", "END_FUNCTION_BLOCK", "VAR_INPUT", "VAR_OUTPUT", "END_VAR",
            "FUZZIFY", "END_FUZZIFY", "DEFUZZIFY", "END_DEFUZZIFY", "RULEBLOCK",
            "END_RULEBLOCK", "OPTION", "TERM", "RANGE", "METHOD", "ACCU", "DEFAULT", "LOCK",
            "ENABLED", "RESOLUTION", "RULE", "AND", "OR", "ACT", "IF", "THEN", "IS", "NOT",
            "WITH", "NC", "|", ":=", ":", ";", "..", "(", ")", ",", "(*", "*)", "/*", "//",
            "COG", "COGS", "MAX", "MIN", "NONE", "REAL", "BOOL", "TRUE", "FALSE", "PREVIOUS",
            "%"]


def _fuzzylite_fcl():
    if not MAIN.exists():
        return []
    out = []
    for p in sorted(MAIN.rglob("*.fcl")):
        if p.stat().st_size <= MAX_BYTES:
            lines = p.read_text(encoding="utf-8").splitlines()
            out.append("\n".join(ln for ln in lines if not ln.startswith("//")) + "\n")
    return out


FUZZYLITE = _fuzzylite_fcl()
OURS = [IEC, SINGLETONS]


def _fcl_mutate(text, seed, n):
    """test_fuzz_fll's mutation, then (one time in two) an FCL keyword or sign put in a
    line."""
    text = _mutate(text, seed, n)
    rng = random.Random(seed + 1)
    lines = text.splitlines()
    if lines and rng.randrange(2):
        i = rng.randrange(len(lines))
        toks = lines[i].split(" ")
        toks.insert(rng.randrange(len(toks) + 1), rng.choice(FCL_JUNK + EXTREME))
        lines[i] = " ".join(toks)
    return "\n".join(lines) + "\n"


NUMBER = re.compile(r"(?<![\w.])-?\d+(?:\.\d+)?(?![\w.])")


def _number_mutate(text, seed, n):
    """``n`` numbers of ``text`` replaced by extreme values or other numbers: the layout
    stays, so most mutants load and exercise the writer on odd values."""
    rng = random.Random(seed)
    spans = [m.span() for m in NUMBER.finditer(text)]
    for a, b in sorted(rng.sample(spans, min(n, len(spans))), reverse=True):
        new = (rng.choice(EXTREME) if rng.randrange(3) == 0
               else repr(rng.uniform(-1e3, 1e3) if rng.randrange(2) else rng.random()))
        text = text[:a] + new + text[b:]
    return text


def _engine_or_fll_error(text, **kwargs):
    assert "\n" in text
    try:
        eng = fuzzy.load_fcl(text, **kwargs)
    except FllError as e:
        assert isinstance(e.base, str) and (e.line is None or e.line >= 1)
        assert len(str(e)) < 2_000  # a short token, never a whole line
        return None
    assert isinstance(eng, fuzzy.Engine)
    return eng


def _round_trips(eng, **kwargs):
    text = fuzzy.write_fcl(eng)
    back = fuzzy.load_fcl(text, **kwargs)
    assert back.structure == eng.structure
    assert fuzzy.write_fcl(back) == text
    la, ta = jax.tree.flatten(back.params)
    lb, tb = jax.tree.flatten(eng.params)
    assert ta == tb
    for x, y in zip(la, lb):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_bases_load():
    for text in OURS + FUZZYLITE:
        try:
            eng = fuzzy.load_fcl(text)
        except FllError as e:  # fuzzylite's juggler: duplicate term names, refused
            assert "duplicate term name" in str(e)
            eng = fuzzy.load_fcl(text, duplicate_terms="first")
        _round_trips(eng, duplicate_terms="first")


@FUZZ
@given(st.text(max_size=400))
def test_random_text(text):
    _engine_or_fll_error(text + "\n")


@FUZZ
@given(st.lists(st.sampled_from(FCL_JUNK + EXTREME + ["x", "y", "a", "\n"]), max_size=60))
def test_keyword_soup_after_function_block(words):
    eng = _engine_or_fll_error("FUNCTION_BLOCK fuzz\n" + " ".join(words) + "\n")
    if eng is not None:
        _round_trips(eng)


@FUZZ
@given(_mutants(OURS + FUZZYLITE), st.sampled_from([_fcl_mutate, _number_mutate]))
def test_mutated_engines(case, mutate):
    # duplicate_terms="first": fuzzylite's juggler (the IEC engines have no duplicates)
    eng = _engine_or_fll_error(mutate(*case), duplicate_terms="first")
    if eng is not None:
        _round_trips(eng, duplicate_terms="first")


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz_fcl") / "engine.fcl"


@FUZZ
@given(st.binary(max_size=400),
       st.sampled_from(["", "FUNCTION_BLOCK b\n", "\ufeffFUNCTION_BLOCK b\n"]))
def test_random_bytes_in_a_file(scratch, data, head):
    """Random bytes (NUL, invalid UTF-8, CR line ends, a BOM) behind an optional
    FUNCTION_BLOCK line, read as a path (os.PathLike and str)."""
    scratch.write_bytes(head.encode("utf-8") + data)
    for arg in (scratch, str(scratch)):
        try:
            eng = fuzzy.load_fcl(arg)
        except FllError as e:
            assert "\x00" not in str(e) and str(scratch) in str(e)
            continue
        assert isinstance(eng, fuzzy.Engine)
