"""``ds-jax fuzzy eval|plot`` on bad files (issue 18, items 11 and 16).

Contract: every problem with the engine or the inputs file ends the program with exit
status 2 and one line ``ds-jax: error: ...`` on stderr naming the file and what is wrong
with it (empty, missing, a directory, binary, not FLL, too large), never a traceback and
never the content of a file that is not FLL. Oracle for the values: the DUP engine's
output is the constant its rule binds to (0.2 first, 0.9 last; tests/fuzzy/
test_fll_robustness.py), computed by hand.
"""

from __future__ import annotations

import os
import time

import pytest

from ds_jax.cli import main
from ds_jax.fuzzy import _fll

from .test_fll_robustness import DUP, TWO


@pytest.fixture()
def engine(tmp_path):
    p = tmp_path / "two.fll"
    p.write_text(TWO)
    return p


def _error_line(capsys, argv) -> str:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert "Traceback" not in err and captured.out == ""
    assert len(err.splitlines()) == 1, err
    assert err.startswith("ds-jax: error: "), err
    return err


def _eval(engine, *rest):
    return ["fuzzy", "eval", str(engine), *rest]


def test_empty_inputs_file(engine, tmp_path, capsys):
    p = tmp_path / "empty.csv"
    p.write_text("")
    err = _error_line(capsys, _eval(engine, "--inputs-file", str(p)))
    assert err == f"ds-jax: error: {p}: the inputs file is empty"
    p.write_text("  \n\n")
    assert "is empty" in _error_line(capsys, _eval(engine, "--inputs-file", str(p)))
    p.write_text("# only a comment\nx z\n")
    err = _error_line(capsys, _eval(engine, "--inputs-file", str(p)))
    assert "no data rows" in err


def test_missing_and_directory_inputs_files(engine, tmp_path, capsys):
    err = _error_line(capsys, _eval(engine, "--inputs-file", str(tmp_path / "none.csv")))
    assert err == f"ds-jax: error: {tmp_path / 'none.csv'}: no such file"
    err = _error_line(capsys, _eval(engine, "--inputs-file", str(tmp_path)))
    assert err == f"ds-jax: error: {tmp_path}: is a directory, not an inputs file"


@pytest.mark.skipif(not os.path.exists("/dev/zero"), reason="no /dev/zero")
def test_dev_zero_inputs_file_and_engine_are_refused_at_once(engine, capsys):
    t0 = time.perf_counter()
    err = _error_line(capsys, _eval(engine, "--inputs-file", "/dev/zero"))
    assert "/dev/zero is not a text file (a NUL byte on line 1)" in err
    err = _error_line(capsys, ["fuzzy", "eval", "/dev/zero", "--inputs", "0.5,0.5"])
    assert "/dev/zero is not a text file" in err and "not found" not in err
    assert time.perf_counter() - t0 < 5.0  # one 1 MiB chunk each, not the endless stream


def test_binary_and_oversized_inputs_files(engine, tmp_path, capsys, monkeypatch):
    p = tmp_path / "data.bin"
    p.write_bytes(b"x z\n0.1 0.2\n\x00\xff")
    err = _error_line(capsys, _eval(engine, "--inputs-file", str(p)))
    assert "not a text file (a NUL byte on line 3)" in err
    monkeypatch.setattr(_fll, "MAX_FLD_TEXT", 10)
    p.write_text("x z\n0.1 0.2\n")
    err = _error_line(capsys, _eval(engine, "--inputs-file", str(p)))
    assert f"{p} is larger than 10 bytes" in err


def test_ragged_inputs_file_names_the_line(engine, tmp_path, capsys):
    p = tmp_path / "rows.txt"
    p.write_text("0.1 0.2\n0.3\n")
    err = _error_line(capsys, _eval(engine, "--inputs-file", str(p)))
    assert str(p) in err and "line 2" in err and "a row of 1 value(s)" in err


def test_engine_file_problems_each_have_their_own_line(tmp_path, capsys):
    row = ["--inputs", "0.5,0.5"]
    err = _error_line(capsys, ["fuzzy", "eval", str(tmp_path / "nope.fll"), *row])
    assert err == f"ds-jax: error: {tmp_path / 'nope.fll'}: no such file"
    err = _error_line(capsys, ["fuzzy", "eval", str(tmp_path), *row])
    assert err == f"ds-jax: error: {tmp_path}: is a directory, not an FLL file"
    passwd = tmp_path / "passwd"
    passwd.write_text("root:x:0:0:Secret Person:/root:/bin/bash\n")
    err = _error_line(capsys, ["fuzzy", "eval", str(passwd), *row])
    assert f"{passwd} is not an FLL engine" in err and "(line 1)" in err
    assert "root" not in err.replace(str(tmp_path), "") and "Secret" not in err
    for action in (["fuzzy", "plot", str(passwd), "--out", str(tmp_path / "figs")],):
        assert "is not an FLL engine" in _error_line(capsys, action)
    assert not (tmp_path / "figs").exists()


def test_bad_numbers_in_inputs(engine, capsys):
    err = _error_line(capsys, _eval(engine, "--inputs", "1e999,0.5"))
    assert "--inputs #1: '1e999' is not a number" in err and "float64 range" in err
    err = _error_line(capsys, _eval(engine, "--inputs", "0.5,1_0"))
    assert "'1_0' is not a number" in err


def test_duplicate_terms_flag(tmp_path, capsys):
    p = tmp_path / "dup.fll"
    p.write_text(DUP)
    err = _error_line(capsys, ["fuzzy", "eval", str(p), "--inputs", "0.25"])
    assert "duplicate term name 'a' in variable 'y'" in err and "line 11" in err
    for policy, want in (("first", 0.2), ("last", 0.9)):
        assert main(["fuzzy", "eval", str(p), "--inputs", "0.25", "--duplicate-terms",
                     policy]) == 0
        lines = capsys.readouterr().out.split()
        assert lines[0] == "y" and float(lines[1]) == pytest.approx(want, abs=1e-12)


def test_out_is_written_whole_and_a_directory_is_refused(engine, tmp_path, capsys):
    out = tmp_path / "res.fld"
    assert main(_eval(engine, "--inputs", "0.25,0.5", "--out", str(out))) == 0
    capsys.readouterr()
    lines = out.read_text().splitlines()
    assert lines[0].split() == ["x", "z", "y"]
    x, z, y = map(float, lines[1].split())
    assert (x, z) == (0.25, 0.5)
    w1, w2 = 0.5, 0.25  # min(1 - 0.25, 1 - 0.5) for rule 1, 0.25 for rule 2
    assert y == pytest.approx((0.2 * w1 + 0.9 * w2) / (w1 + w2), abs=1e-15)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res.fld", "two.fll"]  # no temp
    err = _error_line(capsys, _eval(engine, "--inputs", "0.25,0.5", "--out", str(tmp_path)))
    assert err == f"ds-jax: error: --out {tmp_path}: is a directory; give a file name"
