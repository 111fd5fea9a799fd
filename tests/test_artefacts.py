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
