"""Every headline row of the report that differs from the thesis says why (issue 21 item 4).

Rule (docs/README.md): a row whose ds_jax number differs from the thesis's by more than
``ds_jax.reproduce.TOLERANCE`` (relative; any difference when the thesis says 0; beyond the
bound when the thesis gives one, "≤ 0.20") carries a non-empty note; no note points at a
private module or shows a raw state name (a stray ``DONE``). The numbers are read back from
the reports' Markdown with this file's own parser (the oracle: the thesis and ds_jax cells as
a reader sees them), on the tiny report runs that tests/test_reproduce.py checks against the
studies (session fixture ``tiny_run``), plus a hand-made table for the rule itself.
"""

from __future__ import annotations

import re

import pytest

from ds_jax import reproduce
from tests.test_reproduce import TINY, _headline_table

NUMBER = re.compile(r"[-+]?(?:\d{1,3}(?:,\d{3})+|\d+)(?:\.\d+)?(?:[eE][-+]?\d+)?")


def _numbers(cell: str) -> list[float]:
    return [float(m.group().replace(",", "")) for m in NUMBER.finditer(cell)]


def differs(thesis: str, ours: str, tol: float) -> bool:
    """Whether the ds_jax cell's first number is off the thesis cell's beyond ``tol``
    (cells without numbers on either side: nothing to compare)."""
    t, o = _numbers(thesis), _numbers(ours)
    if not t or not o:
        return False
    t0, o0 = t[0], o[0]
    if re.match(r"\s*(≤|<=)", thesis):  # a bound: only exceeding it differs
        return o0 > t0 * (1 + tol)
    if t0 == 0:
        return o0 != 0
    return abs(o0 - t0) > tol * abs(t0)


def unexplained(rows, tol: float) -> list[str]:
    """Quantities of the rows beyond ``tol`` without a note."""
    return [q for q, th, ours, note in rows if differs(th, ours, tol) and not note.strip()]


def test_the_rule_on_a_hand_made_table():
    tol = 0.05
    rows = [("a", "9.105", "9.1014", ""),          # 0.04 %: agrees
            ("b", "3.82", "7.40", ""),             # differs, no note
            ("c", "21.42", "1.47", "why"),         # differs, explained
            ("d", "0 (V-REP)", "7", ""),           # thesis 0: any collision differs
            ("e", "≤ 0.20", "0.198", ""),          # within the bound
            ("f", "≤ 0.20", "1.634", ""),          # beyond it
            ("g", "—", "55.0 % [30, 70]", ""),     # no thesis number
            ("h", "268,705", "14,968", "")]        # thousands separators
    assert unexplained(rows, tol) == ["b", "d", "f", "h"]
    assert reproduce.TOLERANCE == pytest.approx(0.05)


@pytest.mark.parametrize("name", sorted(TINY))
def test_every_differing_headline_row_has_a_note(name, tiny_run):
    rc, out = tiny_run(name)
    md = (out / "report.md").read_text(encoding="utf-8")
    assert rc == 0, md[-2000:]
    rows = _headline_table(md)
    assert rows
    assert unexplained(rows, reproduce.TOLERANCE) == []
    for q, _th, _ours, note in rows:
        assert "ds_jax._" not in note, (q, note)  # private modules are no explanation
        assert not re.search(r"\b(DONE|FAILED|SEARCH_[A-Z]+)\b", note), (q, note)
