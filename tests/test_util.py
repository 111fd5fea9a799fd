"""ds_jax._util: atomic JSON parts of the studies and the argparse types."""

import argparse
import json

import numpy as np
import pytest

from ds_jax._util import (
    atomic_json,
    atomic_write,
    cached_json,
    positive_float,
    positive_int,
    standalone_main,
)


def test_atomic_json_leaves_no_temporary_and_converts_numpy(tmp_path):
    p = tmp_path / "a" / "b.json"
    atomic_json(p, {"x": np.float32(1.5), "n": np.int64(3), "ok": np.bool_(True),
                    "v": np.arange(3)})
    assert json.loads(p.read_text()) == {"x": 1.5, "n": 3, "ok": True, "v": [0, 1, 2]}
    assert [f.name for f in p.parent.iterdir()] == ["b.json"]


def test_atomic_json_failure_keeps_the_old_file(tmp_path):
    p = tmp_path / "part.json"
    atomic_json(p, {"old": 1})

    with pytest.raises(ValueError):  # a circular structure: json refuses it mid-write
        cyc = []
        cyc.append(cyc)
        atomic_json(p, {"new": cyc})
    assert json.loads(p.read_text()) == {"old": 1}
    assert [f.name for f in tmp_path.iterdir()] == ["part.json"]


def test_cached_json_reuses_recomputes_and_survives_truncation(tmp_path):
    calls = []

    def compute(v):
        def f():
            calls.append(v)
            return {"value": np.float64(v)}
        return f

    assert cached_json(tmp_path, "p", {"a": 1}, compute(1.0)) == {"value": 1.0}
    assert cached_json(tmp_path, "p", {"a": 1}, compute(2.0)) == {"value": 1.0}
    assert calls == [1.0]  # the second call read the file
    assert cached_json(tmp_path, "p", {"a": 2}, compute(3.0)) == {"value": 3.0}
    (tmp_path / "p.json").write_text('{"_key": "')  # an interrupted foreign writer
    assert cached_json(tmp_path, "p", {"a": 2}, compute(4.0)) == {"value": 4.0}
    assert calls == [1.0, 3.0, 4.0]


@pytest.mark.parametrize("text", ["0", "-3", "1.5", "x", ""])
def test_positive_int_rejects(text):
    with pytest.raises(argparse.ArgumentTypeError, match="positive integer"):
        positive_int(text)


@pytest.mark.parametrize("text", ["0", "-1e-3", "nan", "inf", "abc"])
def test_positive_float_rejects(text):
    with pytest.raises(argparse.ArgumentTypeError):
        positive_float(text)


def test_types_accept():
    assert positive_int("7") == 7
    assert positive_float("2.5e-3") == 2.5e-3


def test_atomic_write_interrupted_mid_write_keeps_the_old_file(tmp_path):
    p = tmp_path / "w.bin"
    atomic_write(p, lambda fh: fh.write(b"old"))

    def half(fh):
        fh.write(b"new, half writ")
        raise KeyboardInterrupt  # the user stops the run mid-write

    with pytest.raises(KeyboardInterrupt):
        atomic_write(p, half)
    assert p.read_bytes() == b"old"
    assert [f.name for f in tmp_path.iterdir()] == ["w.bin"]


def test_standalone_main_turns_errors_into_one_line(capsys, tmp_path):
    def add(sub):
        sub.add_parser("go").add_argument("path")

    def handle(args):
        return len(open(args.path).read())

    (tmp_path / "a.txt").write_text("abc")
    assert standalone_main(["go", str(tmp_path / "a.txt")], "prog", "d", add, handle, "c") == 3
    with pytest.raises(SystemExit) as e:
        standalone_main(["go", str(tmp_path / "missing")], "prog", "d", add, handle, "c")
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("prog: error: ") and "missing: no such file" in err
    assert err.count("\n") == 1
