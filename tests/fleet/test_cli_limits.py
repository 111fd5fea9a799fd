"""Issue 18 items 5, 7 and 14 for the fleet: sizes refused before anything is allocated,
the ``--out`` lock, and the files' modes.

Oracles: the FlightLog's bytes counted by hand from its field list (4 drones, float64: 42
floats and 19 bools per sample), the real log's shapes from ``jax.eval_shape`` of the
flight's core (nothing is run), and ``open()``'s mode under the umask.
"""

from __future__ import annotations

import os
import stat
import subprocess
import sys

import jax
import numpy as np
import pytest

from ds_jax import cli
from ds_jax.fleet import _cli, _sim
from ds_jax.fleet._sensing import SR4000
from ds_jax.fleet._sim import FlightSetup

CLI_TINY = ["--mode", "kinematic", "--horizon", "1", "--sensing", "omniscient", "--n-face",
            "1", "--dt", "0.01", "--substeps", "5"]


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert err.startswith("ds-jax: error: ")
    return err


# ------------------------------------------------------------------------ the estimate


def test_log_bytes_counts_every_field_of_the_log():
    s = FlightSetup(mode="kinematic", horizon_s=2.0, sensor=SR4000._replace(n_h=8, n_v=6),
                    n_points=8, n_face=2)
    # by hand, N = 4 drones, W = 3 workers: floats time 1, pos 12, avoid 1, deviation 3,
    # distances 16, clearances 4 + 4, goal_distance 1 = 42; bools safe, safe_detected,
    # transition 3 + hits 3 x 4 + sp_active 4 = 19
    assert s.n_logs == 10
    assert _sim.log_bytes(s, itemsize=8) == 10 * (42 * 8 + 19)
    assert _sim.log_bytes(s._replace(log_positions=False), itemsize=4) == 10 * (30 * 4 + 19)
    assert _sim.log_bytes(s, fields=_sim.SWEEP_LOG_FIELDS, itemsize=8) == 10 * (3 * 8 + 1)
    # the real log: shapes of the traced flight (x64 is on in the suite)
    from ds_jax import fleet

    fly = _sim.make_flight(s)
    out = jax.eval_shape(fly.core, jax.random.key(0), fleet.default_params(),
                         fleet.default_config(), fleet.thesis_course(),
                         _sim.default_flight_config(), fly.low)
    real = sum(int(np.prod(a.shape)) * a.dtype.itemsize for a in jax.tree.leaves(out.log))
    assert real == _sim.log_bytes(s)


def test_check_memory_refuses_above_the_budget(monkeypatch):
    s = FlightSetup(mode="kinematic", horizon_s=2.0)
    one = _sim.log_bytes(s)
    monkeypatch.setattr(_sim, "memory_budget", lambda: 10 * one)
    assert _sim.check_memory(s, 10) == 10 * one
    with pytest.raises(ValueError, match=r"batch: 11 flight\(s\) of horizon_s 2 s"):
        _sim.check_memory(s, 11, what="batch")
    with pytest.raises(ValueError, match="and 1 courses"):
        _sim.check_memory(s, 10, courses=1)
    # the workers' obstacle map counts: a float64 point and a flag per slot and flight
    m = s._replace(sp_memory=one // 25)
    assert _sim.check_memory(m, 5) == 5 * (one + 25 * (one // 25))
    with pytest.raises(ValueError, match="log buffers and obstacle maps"):
        _sim.check_memory(m, 6)


def test_memory_budget_is_half_the_physical_memory():
    ram = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    assert 0 < _sim.memory_budget() <= ram * _sim.MEMORY_FRACTION
    assert _sim.MEMORY_FRACTION == 0.5


def test_check_setup_refuses_a_horizon_whose_log_cannot_fit():
    # 1e9 s: 5e9 samples of 355 bytes = 1.8 TB (the RESOURCE_EXHAUSTED)
    with pytest.raises(ValueError, match=r"5000000000 log samples .* need about 1\.7\de\+03 GB"):
        _sim.check_setup(FlightSetup(horizon_s=1e9))
    with pytest.raises(ValueError, match="need about"):
        _sim.make_flight(FlightSetup(mode="kinematic", horizon_s=1e9))


# ------------------------------------------------------------------------- the CLI


def test_fly_with_a_huge_horizon_exits_2_with_one_line(tmp_path, capsys):
    out = tmp_path / "fly"
    with pytest.raises(SystemExit) as e:
        cli.main(["fleet", "fly", "--out", str(out), "--horizon", "1e9"])
    assert e.value.code == 2
    err = _one_error_line(capsys)
    assert "log buffers" in err and "GB" in err
    assert not out.exists()  # refused before the folder was made


def test_sweep_and_batch_sizes_are_refused(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["fleet", "sweep", "--out", str(tmp_path / "s"), "--courses", "10000000000",
                  *CLI_TINY])
    assert e.value.code == 2
    assert "sweep: 90000000000 flight(s)" in _one_error_line(capsys)
    assert not (tmp_path / "s").exists()
    with pytest.raises(SystemExit) as e:
        cli.main(["fleet", "batch", "--out", str(tmp_path / "b"), "--courses",
                  "1000000000000", "--quick"])
    assert e.value.code == 2
    err = _one_error_line(capsys)
    assert "batch (1000000000000 courses in chunks of" in err
    assert not list((tmp_path / "b").glob("batch_*.json"))


# ---------------------------------------------------------------- lock and file modes

_HOLD = """
import sys, time
from ds_jax._util import output_lock
with output_lock(sys.argv[1]):
    print("held", flush=True)
    time.sleep(120)
"""


@pytest.mark.parametrize("command", ["fly", "sweep", "batch"])
def test_a_second_run_on_one_out_is_refused(tmp_path, capsys, command):
    out = tmp_path / "out"
    p = subprocess.Popen([sys.executable, "-c", _HOLD, str(out)], stdout=subprocess.PIPE,
                         text=True)
    try:
        assert p.stdout.readline().strip() == "held"
        argv = {"fly": ["fly", *CLI_TINY], "sweep": ["sweep", "--courses", "1", *CLI_TINY],
                "batch": ["batch", "--courses", "1", "--quick"]}[command]
        with pytest.raises(SystemExit) as e:
            cli.main(["fleet", *argv, "--out", str(out)])
        assert e.value.code == 2
        assert f"in use by pid {p.pid}" in _one_error_line(capsys)
        assert sorted(f.name for f in out.iterdir()) == [".ds_jax.lock"]
    finally:
        p.kill()
        p.wait()


def test_fly_writes_atomic_files_with_the_umask_mode(tmp_path):
    old = os.umask(0o022)
    try:
        out = tmp_path / "fly"
        assert _cli.main(["fly", "--course", "thesis", "--out", str(out), *CLI_TINY]) == 0
    finally:
        os.umask(old)
    names = sorted(f.name for f in out.iterdir())
    assert names == ["deviation.png", "fig14_paths.png", "fig15_distances.png", "log.npz",
                     "metrics.json"]  # no temporaries, no lock left
    for f in out.iterdir():
        assert stat.S_IMODE(f.stat().st_mode) == 0o644, f.name
        assert f.stat().st_size > 0
    with np.load(out / "log.npz") as z:
        assert z["pos"].shape == (5, 4, 3)
