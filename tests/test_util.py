"""ds_jax._util: atomic files (modes, figures), verified cached parts, the output lock and
the argparse types."""

import argparse
import hashlib
import json
import os
import socket
import stat
import subprocess
import sys
import warnings

import numpy as np
import pytest

from ds_jax._util import (
    LOCK_NAME,
    ArtefactWarning,
    OutputLockedError,
    atomic_json,
    atomic_savefig,
    atomic_savez,
    atomic_text,
    atomic_write,
    cached_json,
    current_umask,
    output_lock,
    positive_float,
    positive_int,
    settings_key,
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


# ------------------------------------------------------------- file modes (issue 18 item 14)


@pytest.fixture
def umask():
    """Sets the process umask for one test (restored afterwards)."""
    old = os.umask(0o022)
    os.umask(old)

    def set_(mask):
        os.umask(mask)

    yield set_
    os.umask(old)


@pytest.mark.parametrize("mask, want", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_atomic_write_gives_the_mode_open_would_give(tmp_path, umask, mask, want):
    umask(mask)
    p = tmp_path / "r.json"
    atomic_json(p, {"a": 1})
    assert stat.S_IMODE(p.stat().st_mode) == want  # 0o666 & ~umask, not mkstemp's 0600
    with open(tmp_path / "ref.txt", "w") as fh:  # the oracle: what open() makes
        fh.write("x")
    assert stat.S_IMODE((tmp_path / "ref.txt").stat().st_mode) == want
    assert current_umask() == mask


# ------------------------------------------------------ atomic figures (issue 18 item 14)


def _interrupted_savefig(self, fname, *args, **kwargs):
    """A savefig killed half-way: writes a PNG signature, then the run is stopped."""
    if hasattr(fname, "write"):
        fname.write(b"\x89PNG\r\n")
    else:
        with open(fname, "wb") as fh:
            fh.write(b"\x89PNG\r\n")
    raise KeyboardInterrupt


def _draw_fuzzy(path):
    from ds_jax.fuzzy import _plot

    fig = _plot._figure(2, 2)
    fig.add_subplot().plot([0, 1], [1, 0])
    _plot._save(fig, path)


def _draw_fleet(path):
    from ds_jax.fleet import study

    log = {"time": np.arange(3) * 0.2, "deviation": np.full((3, 3), 0.1),
           "transition": np.zeros(3, bool), "safe": np.zeros(3, bool),
           "avoid": np.zeros(3)}
    study.plot_deviation(log, path)


def _draw_util(path):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(2, 2))
    fig.add_subplot().plot([0, 1], [0, 1])
    atomic_savefig(fig, path, dpi=50)


@pytest.mark.parametrize("draw", [_draw_util, _draw_fuzzy, _draw_fleet])
def test_figures_are_written_atomically(tmp_path, umask, monkeypatch, draw):
    umask(0o022)
    p = tmp_path / "fig.png"
    draw(p)
    good = p.read_bytes()
    assert good[:8] == b"\x89PNG\r\n\x1a\n" and len(good) > 100
    assert stat.S_IMODE(p.stat().st_mode) == 0o644
    from matplotlib.figure import Figure

    monkeypatch.setattr(Figure, "savefig", _interrupted_savefig)
    with pytest.raises(KeyboardInterrupt):
        draw(p)
    assert p.read_bytes() == good  # the old figure, not a truncated one
    assert [f.name for f in tmp_path.iterdir()] == ["fig.png"]  # no temporary left


def test_atomic_savez_keeps_the_name_and_round_trips(tmp_path):
    p = tmp_path / "log"  # numpy alone would write log.npz
    atomic_savez(p, compressed=True, a=np.arange(4), b=np.eye(2))
    assert [f.name for f in tmp_path.iterdir()] == ["log"]
    with np.load(p) as z:
        np.testing.assert_array_equal(z["a"], np.arange(4))
        np.testing.assert_array_equal(z["b"], np.eye(2))
    atomic_text(tmp_path / "t.md", "héllo\n")
    assert (tmp_path / "t.md").read_bytes() == "héllo\n".encode()


# -------------------------------------------- cached parts verify hashes (issue 18 item 12)


def _part(folder, calls, value, write_fig=True):
    def compute():
        calls.append(value)
        if write_fig:
            (folder / "fig.png").write_bytes(b"png:" + str(value).encode())
        return {"value": value}
    return compute


def test_cached_json_recomputes_a_hand_edited_result(tmp_path):
    calls = []
    assert cached_json(tmp_path, "p", {"a": 1}, _part(tmp_path, calls, 1.0, False)) == \
        {"value": 1.0}
    doc = json.loads((tmp_path / "p.json").read_text())
    assert doc["result_sha256"] == hashlib.sha256(
        json.dumps({"value": 1.0}, sort_keys=True).encode()).hexdigest()
    doc["result"]["value"] = 0.0  # edited by hand, key kept
    (tmp_path / "p.json").write_text(json.dumps(doc))
    with pytest.warns(ArtefactWarning, match="does not match its sha256"):
        got = cached_json(tmp_path, "p", {"a": 1}, _part(tmp_path, calls, 2.0, False))
    assert got == {"value": 2.0} and calls == [1.0, 2.0]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a verified part: reused without a word
        assert cached_json(tmp_path, "p", {"a": 1}, _part(tmp_path, calls, 3.0)) == \
            {"value": 2.0}
    assert calls == [1.0, 2.0]


@pytest.mark.parametrize("damage, why", [
    (lambda p: p.unlink(), "missing"),
    (lambda p: p.write_bytes(b""), "empty"),
    (lambda p: p.write_bytes(b"png:edited"), "does not match"),
])
def test_cached_json_regenerates_a_damaged_artefact(tmp_path, damage, why):
    calls = []
    cached_json(tmp_path, "p", {"a": 1}, _part(tmp_path, calls, 1.0), artefacts=("fig.png",))
    doc = json.loads((tmp_path / "p.json").read_text())
    assert doc["artefacts"] == {"fig.png": hashlib.sha256(b"png:1.0").hexdigest()}
    damage(tmp_path / "fig.png")
    with pytest.warns(ArtefactWarning, match=why):
        cached_json(tmp_path, "p", {"a": 1}, _part(tmp_path, calls, 2.0),
                    artefacts=("fig.png",))
    assert calls == [1.0, 2.0]
    assert (tmp_path / "fig.png").read_bytes() == b"png:2.0"


def test_cached_json_distrusts_a_file_without_hashes_and_checks_its_own_artefacts(tmp_path):
    calls = []
    key = settings_key({"a": 1})
    (tmp_path / "p.json").write_text(json.dumps({"_key": key, "settings": {"a": 1},
                                                 "result": {"value": 9.0}}))
    with pytest.warns(ArtefactWarning, match="no content hash"):
        assert cached_json(tmp_path, "p", {"a": 1}, _part(tmp_path, calls, 1.0, False)) == \
            {"value": 1.0}
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # other settings: recomputed silently
        cached_json(tmp_path, "p", {"a": 2}, _part(tmp_path, calls, 2.0, False))
    assert calls == [1.0, 2.0]
    with pytest.raises(ValueError, match="missing or empty"):  # compute forgot its figure
        cached_json(tmp_path, "q", {}, _part(tmp_path / "nowhere", calls, 3.0, False),
                    artefacts=("nope.png",))
    assert not (tmp_path / "q.json").exists()


# ------------------------------------------------------------ output lock (issue 18 item 7)

_HOLD = """
import sys, time
from ds_jax._util import output_lock
with output_lock(sys.argv[1]):
    print("held", flush=True)
    time.sleep(120)
"""


@pytest.fixture
def holder(tmp_path):
    """A live process holding the lock of ``tmp_path / "out"``."""
    p = subprocess.Popen([sys.executable, "-c", _HOLD, str(tmp_path / "out")],
                         stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "held"
        yield p
    finally:
        p.kill()
        p.wait()


def test_output_lock_refuses_a_folder_held_by_a_live_process(tmp_path, holder):
    with pytest.raises(OutputLockedError, match=f"in use by pid {holder.pid} on "
                                                f"{socket.gethostname()}") as e:
        with output_lock(tmp_path / "out"):
            pass
    assert e.value.holder["pid"] == holder.pid
    assert isinstance(e.value, OSError) and "\n" not in str(e.value)


def test_output_lock_takes_over_after_the_holder_is_killed(tmp_path, holder):
    lock = tmp_path / "out" / LOCK_NAME
    assert json.loads(lock.read_text())["pid"] == holder.pid
    holder.kill()  # kill -9: the lock file stays behind, its flock dies with the process
    holder.wait()
    assert lock.exists()
    with pytest.warns(ArtefactWarning, match=f"stale lock of pid {holder.pid}"):
        with output_lock(tmp_path / "out") as got:
            assert json.loads(got.read_text())["pid"] == os.getpid()
    assert not lock.exists()


def test_output_lock_nests_in_one_process_and_cleans_up(tmp_path):
    d = tmp_path / "new" / "out"
    with output_lock(d) as lock:
        assert lock == d / LOCK_NAME and lock.exists()
        with output_lock(d):
            assert lock.exists()
        assert lock.exists()  # the outer block still holds it
        mine = json.loads(lock.read_text())
        assert mine["pid"] == os.getpid() and mine["host"] == socket.gethostname()
    assert list(d.iterdir()) == []
    with pytest.raises(RuntimeError):  # released on an exception too
        with output_lock(d):
            raise RuntimeError
    assert list(d.iterdir()) == []
