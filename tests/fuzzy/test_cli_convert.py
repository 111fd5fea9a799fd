"""``ds-jax fuzzy convert IN OUT`` and ``fuzzy eval|plot`` on .fis files (issue 20, item 5).

Oracles: the centroid of a two-rule engine computed by hand on fuzzylite's grid
(midpoints of ``resolution`` cells, as tests/fuzzy/test_fis.py); fuzzylite's example
engine for a refusal. Errors: exit status 2 and one line ``ds-jax: error: ...`` naming the
file, and nothing written.
"""

from __future__ import annotations

import numpy as np
import pytest

from ds_jax.cli import main

from .test_fis import TINY

CHAINED = """Engine: chained
InputVariable: x
  range: 0 1
  term: lo Triangle 0 0 1
OutputVariable: y
  range: 0 1
  aggregation: Maximum
  defuzzifier: Centroid 100
  term: lo Triangle 0 0 1
OutputVariable: z
  range: 0 1
  aggregation: Maximum
  defuzzifier: Centroid 100
  term: lo Triangle 0 0 1
RuleBlock:
  implication: Minimum
  rule: if x is lo then y is lo
  rule: if y is lo then z is lo
"""


def _centroid(x, resolution):
    """TINY at input x: rule 1 fires 1 - x on 'lo', rule 2 x on 'hi' (min, max)."""
    g = (np.arange(resolution) + 0.5) / resolution
    mu = np.maximum(np.minimum(1 - x, 1 - g), np.minimum(x, g))
    return float((mu * g).sum() / mu.sum())


def _error_line(capsys, argv) -> str:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    assert err.startswith("ds-jax: error: "), err
    return err


def _eval(capsys, path, *rest) -> float:
    assert main(["fuzzy", "eval", str(path), "--inputs", "0.25", *rest]) == 0
    out = capsys.readouterr().out.split()
    assert out[0] == "y"
    return float(out[1])


@pytest.fixture()
def tiny(tmp_path):
    p = tmp_path / "tiny.fis"
    p.write_text(TINY)
    return p


def test_eval_reads_fis_with_the_semantics_default_resolution(tiny, capsys):
    """.fis has no resolution: fuzzylite 6's default 100, fuzzylite 8's 1000, or given."""
    assert _eval(capsys, tiny) == pytest.approx(_centroid(0.25, 100), abs=1e-12)
    got = _eval(capsys, tiny, "--semantics", "fuzzylite8")
    assert got == pytest.approx(_centroid(0.25, 1000), abs=1e-12)
    assert abs(_centroid(0.25, 1000) - _centroid(0.25, 100)) > 1e-7  # a real difference


def test_convert_fis_to_fll_and_back(tiny, tmp_path, capsys):
    fll, fis = tmp_path / "tiny.fll", tmp_path / "again.fis"
    assert main(["fuzzy", "convert", str(tiny), str(fll)]) == 0
    assert capsys.readouterr().out.strip() == str(fll)
    text = fll.read_text()
    assert text.startswith("Engine: tiny") and "defuzzifier: Centroid 100" in text
    assert _eval(capsys, fll) == pytest.approx(_centroid(0.25, 100), abs=1e-12)
    assert main(["fuzzy", "convert", str(fll), str(fis)]) == 0
    assert "note: .fis holds no resolution" not in capsys.readouterr().err  # 100: default
    assert main(["fuzzy", "convert", str(fis), str(tmp_path / "third.fis")]) == 0
    assert (tmp_path / "third.fis").read_text() == fis.read_text()


def test_convert_notes_a_lost_resolution(tiny, tmp_path, capsys):
    fll = tmp_path / "r.fll"
    assert main(["fuzzy", "convert", str(tiny), str(fll), "--resolution", "200"]) == 0
    capsys.readouterr()
    assert main(["fuzzy", "convert", str(fll), str(tmp_path / "r.fis")]) == 0
    err = capsys.readouterr().err
    assert "read" in err and "back with --resolution 200" in err


def test_convert_refuses_what_fis_cannot_hold(tmp_path, capsys):
    src, out = tmp_path / "chained.fll", tmp_path / "chained.fis"
    src.write_text(CHAINED)
    err = _error_line(capsys, ["fuzzy", "convert", str(src), str(out)])
    assert err.startswith(f"ds-jax: error: {out}: write_fis: rule 2")
    assert "reads output 'y' (a chained output)" in err
    assert not out.exists()


def test_convert_errors_name_the_file(tiny, tmp_path, capsys):
    err = _error_line(capsys, ["fuzzy", "convert", str(tiny), str(tmp_path / "x.txt")])
    assert "unknown engine format '.txt'" in err and "'.fis'" in err
    bad = tmp_path / "bad.fis"
    bad.write_text(TINY.replace("2, 2 (1) : 1", "2, 2 (1) : 7"))
    err = _error_line(capsys, ["fuzzy", "convert", str(bad), str(tmp_path / "b.fll")])
    assert f"{bad}: the connection must be 1 (and) or 2 (or) (line 26, token '7')" in err
    err = _error_line(capsys, ["fuzzy", "eval", str(tmp_path / "none.fis"), "--inputs", "1"])
    assert err == f"ds-jax: error: {tmp_path / 'none.fis'}: no such file"
    err = _error_line(capsys, ["fuzzy", "convert", str(tiny), str(tmp_path)])
    assert "is a directory" in err


def test_duplicate_terms_index_is_for_fis_only(tiny, tmp_path, capsys):
    assert _eval(capsys, tiny, "--duplicate-terms", "index") == pytest.approx(
        _centroid(0.25, 100), abs=1e-12)
    fll = tmp_path / "t.fll"
    assert main(["fuzzy", "convert", str(tiny), str(fll)]) == 0
    capsys.readouterr()
    err = _error_line(capsys, ["fuzzy", "eval", str(fll), "--inputs", "0.25",
                               "--duplicate-terms", "index"])
    assert f"{fll}: duplicate_terms must be one of" in err


def test_plot_reads_fis(tiny, tmp_path, capsys):
    assert main(["fuzzy", "plot", str(tiny), "--out", str(tmp_path / "figs"),
                 "--grid", "5"]) == 0
    pngs = capsys.readouterr().out.split()
    assert pngs and all(p.endswith(".png") for p in pngs)
