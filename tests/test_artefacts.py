"""Issue 18 items 7 and 14 end to end for ``ds-jax reproduce``: the report files' modes and
atomic writes, the ``--out`` lock against a live second run, and a run killed with
SIGKILL (its lock file left behind) resumed by the next one.

Oracles: ``open()``'s mode under the umask, the pid of the subprocess that holds the lock,
and the report text the studies return.
"""

from __future__ import annotations

import os
import signal
import stat
import subprocess
import sys
import textwrap

import pytest

from ds_jax import cli, reproduce
from ds_jax._util import LOCK_NAME, ArtefactWarning
from ds_jax.reproduce import Study


def _study(name, text):
    return Study(name, name.title(), lambda outdir, quick: f"## {name}\n\n{text}\n")


def test_reports_are_written_with_the_umask_mode_and_no_leftovers(tmp_path):
    old = os.umask(0o022)
    try:
        rc = reproduce.run(tmp_path, quick=True, studies=[_study("a", "alpha")],
                           progress=False)
    finally:
        os.umask(old)
    assert rc == 0
    assert sorted(f.name for f in tmp_path.iterdir()) == ["report.html", "report.md"]
    for f in tmp_path.iterdir():
        assert stat.S_IMODE(f.stat().st_mode) == 0o644, f.name  # was mkstemp's 0600
    assert "alpha" in (tmp_path / "report.md").read_text(encoding="utf-8")


_HOLD = """
import sys, time
from ds_jax._util import output_lock
with output_lock(sys.argv[1]):
    print("held", flush=True)
    time.sleep(120)
"""


def test_a_second_reproduce_on_one_out_is_refused(tmp_path, capsys):
    out = tmp_path / "out"
    p = subprocess.Popen([sys.executable, "-c", _HOLD, str(out)], stdout=subprocess.PIPE,
                         text=True)
    try:
        assert p.stdout.readline().strip() == "held"
        with pytest.raises(SystemExit) as e:
            cli.main(["reproduce", "--out", str(out), "--only", "tank"])
        assert e.value.code == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("ds-jax: error: ")
        assert f"in use by pid {p.pid}" in err
        assert sorted(f.name for f in out.iterdir()) == [LOCK_NAME]  # nothing written
    finally:
        p.kill()
        p.wait()


_KILLED = textwrap.dedent("""
    import os, signal, sys
    from ds_jax import reproduce
    from ds_jax.reproduce import Study

    def first(outdir, quick):
        return "## first\\n\\ndone\\n"

    def dies(outdir, quick):
        (outdir / "partial.txt").write_text("x")
        os.kill(os.getpid(), signal.SIGKILL)  # kill -9 in the middle of the run

    reproduce.run(sys.argv[1], quick=True, progress=False,
                  studies=[Study("first", "First", first), Study("dies", "Dies", dies)])
""")


def test_a_run_killed_with_sigkill_is_taken_over_by_the_next(tmp_path):
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, "-c", _KILLED, str(out)], capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == -signal.SIGKILL
    assert (out / LOCK_NAME).exists()  # left behind by the dead run
    md = (out / "report.md").read_text(encoding="utf-8")
    assert "## first" in md  # the report as of the last finished study, complete
    with pytest.warns(ArtefactWarning, match="stale lock of pid"):
        rc = reproduce.run(out, quick=True, studies=[_study("again", "resumed")],
                           progress=False)
    assert rc == 0 and "resumed" in (out / "report.md").read_text(encoding="utf-8")
    assert not (out / LOCK_NAME).exists()


def test_library_writers_replace_files_atomically(tmp_path, monkeypatch):
    """``write_fll(path=)``, ``write_tum_trajectory``, ``write_redwood_log`` and
    ``write_mot`` write a temporary file and rename it: when the rename fails (a kill at
    that moment) the old file is intact and no temporary file is left (they wrote in place
    before, so the old content was gone)."""
    import numpy as np

    from ds_jax import _util, fuzzy, spatial

    eng = fuzzy.load_fll("Engine: e\nInputVariable: x\n  range: 0 1\n  term: a Triangle 0 0.5 1\n")
    traj = spatial.Trajectory(np.array([0.0, 1.0]), np.tile(np.eye(4), (2, 1, 1)))
    writers = {
        "e.fll": lambda p: fuzzy.write_fll(eng, path=p),
        "t.txt": lambda p: spatial.write_tum_trajectory(p, traj),
        "r.log": lambda p: spatial.write_redwood_log(p, np.tile(np.eye(4), (2, 1, 1))),
        "m.txt": lambda p: spatial.write_mot(p, np.array([1]), np.array([1]),
                                             np.array([[0.0, 0.0, 1.0, 1.0]])),
    }

    def broken_replace(src, dst):
        raise OSError("killed at the rename")

    for name, write in writers.items():
        target = tmp_path / name
        target.write_text("old\n")
        monkeypatch.setattr(_util.os, "replace", broken_replace)
        with pytest.raises(OSError, match="killed at the rename"):
            write(target)
        monkeypatch.undo()
        assert target.read_text() == "old\n", name
        assert sorted(f.name for f in tmp_path.iterdir() if f.name.startswith(".")) == [], name
        write(target)  # and a normal write replaces it
        assert target.read_text() != "old\n", name
