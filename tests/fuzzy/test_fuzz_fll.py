"""Property-based fuzzing of the FLL and .fld readers: every input loads or raises FllError.

Inputs: random text and bytes; mutations of real engines (fuzzylite 6.0's examples, in
../shared/data, skipped when absent, and the packaged thesis controllers): tokens deleted,
duplicated or replaced, numbers replaced by extreme values, lines deleted, duplicated and
shuffled; the same for .fld data files. The contract (docs/fuzzy.md, "Limits and
checks"): ``load_fll``/``parse_fll``/``read_fld`` return an engine / a table or raise
``FllError`` -- never another exception type -- and they never compile (loading is pure
Python), so each example takes milliseconds. Whatever loads writes and loads back the same.
"""

from __future__ import annotations

import random

import jax
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ds_jax import fuzzy
from ds_jax.fuzzy import FllError, _fll, thesis

from ..conftest import DATA

FUZZ = settings(max_examples=150, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                       HealthCheck.function_scoped_fixture])

ROOT6 = DATA / "fuzzylite" / "fuzzylite-6.0"
MAX_BYTES = 12_000  # small engines only: each example must stay in milliseconds


def _fuzzylite_engines():
    if not ROOT6.exists():
        return []
    return [p.read_text(encoding="utf-8") for p in sorted(ROOT6.rglob("*.fll"))
            if p.stat().st_size <= MAX_BYTES]


def _fuzzylite_tables():
    if not ROOT6.exists():
        return []
    out = []
    for p in sorted(ROOT6.rglob("*.fld")):
        lines = p.read_text(encoding="utf-8").splitlines()
        out.append("\n".join(lines[:25]) + "\n")  # the header and a few rows
    return out


FUZZYLITE = _fuzzylite_engines()
THESIS = [thesis.path(n).read_text(encoding="utf-8") for n in thesis.names()]
TABLES = _fuzzylite_tables()

EXTREME = ["0", "-0", "1e308", "-1e308", "1.7976931348623157e308", "5e-324", "-5e-324",
           "1e999", "-1e999", "1e-999", "nan", "-nan", "inf", "-inf", "Infinity",
           "1" * 400, "0x10", "1e", ".", "-", "+", "1.2.3", "١", "1_000", "NaN", "INF",
           "10000001", "-1", "2147483648", "9" * 20]
JUNK = ["", "is", "if", "then", "and", "or", "with", "any", "very", "not", "(", ")", ":",
        "#", "term:", "rule:", "range:", "Engine:", "InputVariable:", "OutputVariable:",
        "RuleBlock:", "Triangle", "Discrete", "Function", "Linear", "Constant", "none",
        "General", "Centroid", "WeightedAverage", "TakagiSugeno", "\x00", "\ufffd", "é",
        "\t", "\r", "sin(", "^", "%"]


def _is_number(tok: str) -> bool:
    try:
        float(tok)
    except ValueError:
        return False
    return True


def _edit(seq, op, rng, pool):
    """Deletes (0), duplicates (1), swaps (2) or replaces (3) a random item, in place."""
    if not seq:
        return
    i, j = rng.randrange(len(seq)), rng.randrange(len(seq))
    if op == 0 and len(seq) > 1:
        del seq[i]
    elif op == 1:
        seq.insert(i, seq[j])
    elif op == 2:
        seq[i], seq[j] = seq[j], seq[i]
    else:
        seq[i] = rng.choice(pool)


def _mutate(text: str, seed: int, n: int) -> str:
    """``n`` random edits of ``text``; the first line (``Engine:``) stays first unless an
    edit of every line moves it (one in 40), so most mutants get past the header check."""
    rng = random.Random(seed)
    head, lines = text.splitlines()[:1], text.splitlines()[1:]
    for _ in range(n):
        op = rng.randrange(10)
        if op < 3:  # whole lines: delete, duplicate, swap
            _edit(lines, op, rng, lines)
        elif op == 3:  # shuffle a window of lines, or (rarely) every line
            if rng.randrange(4) == 0:
                lines = head + lines
                rng.shuffle(lines)
                head, lines = lines[:1], lines[1:]
            elif lines:
                i = rng.randrange(len(lines))
                window = lines[i:i + rng.randint(2, 8)]
                rng.shuffle(window)
                lines[i:i + len(window)] = window
        elif lines:
            i = rng.randrange(len(lines))
            toks = lines[i].split(" ")
            nums = [k for k, t in enumerate(toks) if _is_number(t)]
            if op < 6 and nums:  # a number becomes an extreme value
                toks[rng.choice(nums)] = rng.choice(EXTREME)
            elif op < 9:
                _edit(toks, op - 6, rng, toks)
            else:
                _edit(toks, 3, rng, JUNK + EXTREME)
            lines[i] = " ".join(toks)
    return "\n".join(head + lines) + "\n"


def _engine_or_fll_error(text):
    """``load_fll`` of ``text`` (always read as text: it has a newline)."""
    assert "\n" in text
    try:
        eng = fuzzy.load_fll(text)
    except FllError as e:
        assert isinstance(e.base, str) and (e.line is None or e.line >= 1)
        assert len(str(e)) < 2_000  # messages quote a short token, never a whole line
        return None
    assert isinstance(eng, fuzzy.Engine)
    return eng


def _round_trips(eng):
    text = fuzzy.write_fll(eng)
    back = fuzzy.load_fll(text)
    assert fuzzy.write_fll(back) == text
    la, ta = jax.tree.flatten(back.params)
    lb, tb = jax.tree.flatten(eng.params)
    assert ta == tb
    for x, y in zip(la, lb):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def _mutants(bases):
    if not bases:
        return st.nothing()
    return st.tuples(st.sampled_from(bases), st.integers(0, 2**32 - 1), st.integers(1, 8))


# ---------------------------------------------------------------------------------------
# FLL
# ---------------------------------------------------------------------------------------


def test_bases_load():
    assert THESIS
    for text in THESIS + FUZZYLITE:
        try:
            fuzzy.load_fll(text)
        except FllError as e:  # fuzzylite's juggler: duplicate term names, refused
            assert "duplicate term name" in str(e)
            fuzzy.load_fll(text, duplicate_terms="first")


@FUZZ
@given(st.text(max_size=400))
def test_random_text(text):
    _engine_or_fll_error(text + "\n")


@FUZZ
@given(st.text(st.characters(codec="utf-8"), max_size=300))
def test_random_text_after_engine_line(text):
    _engine_or_fll_error("Engine: fuzz\n" + text + "\n")


@FUZZ
@given(_mutants(THESIS))
def test_mutated_thesis_engines(case):
    eng = _engine_or_fll_error(_mutate(*case))
    if eng is not None:
        _round_trips(eng)


@FUZZ
@given(_mutants(FUZZYLITE))
def test_mutated_fuzzylite_engines(case):
    if not FUZZYLITE:
        pytest.skip("fuzzylite-6.0 examples not found")
    eng = _engine_or_fll_error(_mutate(*case))
    if eng is not None:
        _round_trips(eng)


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz") / "engine.fll"


@FUZZ
@given(st.binary(max_size=400), st.sampled_from(["", "Engine: b\n", "\ufeffEngine: b\n"]))
def test_random_bytes_in_a_file(scratch, data, head):
    """Files: random bytes (NUL, invalid UTF-8, CR line ends, a BOM) behind an optional
    Engine line; read as a path (os.PathLike and str) by load_fll, and by read_fld."""
    scratch.write_bytes(head.encode("utf-8") + data)
    for arg in (scratch, str(scratch)):
        try:
            eng = fuzzy.load_fll(arg)
        except FllError as e:
            assert "\x00" not in str(e)
            continue
        assert isinstance(eng, fuzzy.Engine)
    _table_or_fll_error(scratch)  # the same bytes as a data file


# ---------------------------------------------------------------------------------------
# .fld
# ---------------------------------------------------------------------------------------


def _table_or_fll_error(text):
    try:
        names, values = fuzzy.read_fld(text)
    except FllError:
        return
    assert isinstance(names, list) and all(isinstance(n, str) for n in names)
    assert values.dtype == np.float64 and values.ndim == 2
    if names:
        assert values.shape[1] == len(names)


@FUZZ
@given(st.text(max_size=300))
def test_fld_random_text(text):
    _table_or_fll_error(text + "\n")


@FUZZ
@given(st.lists(st.lists(st.sampled_from(EXTREME + ["x", "y", "#", "#@InputVariable: x;"]),
                         max_size=4), max_size=8))
def test_fld_number_soup(rows):
    _table_or_fll_error("\n".join(" ".join(r) for r in rows) + "\n")


@FUZZ
@given(_mutants(TABLES))
def test_mutated_fuzzylite_tables(case):
    if not TABLES:
        pytest.skip("fuzzylite-6.0 .fld files not found")
    _table_or_fll_error(_mutate(*case))


def test_limits_are_what_the_docs_say():
    """The numbers docs/fuzzy.md states."""
    assert (_fll.MAX_TEXT, _fll.MAX_FLD_TEXT) == (50_000_000, 200_000_000)
    assert (_fll.MAX_VARIABLES, _fll.MAX_TERMS, _fll.MAX_RULES) == (1_000, 10_000, 100_000)
    assert (_fll.MAX_PROPOSITIONS, _fll.MAX_HEDGES, _fll.MAX_PARENS) == (256, 32, 100)
    assert (_fll.MAX_RULE_LENGTH, _fll.MAX_RESOLUTION) == (100_000, 10_000_000)
