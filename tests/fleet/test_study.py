"""The ch.4 study (ds_jax.fleet.study) and the ``fleet fly`` / ``fleet sweep`` CLI.

The study runs with tiny kinematic setups (its MJX sizes are for ``ds-jax reproduce``);
checked: rows and sections, the JSON caches (a second call recomputes nothing), the figure
files, the statistics against published Wilson intervals, and the CLI's files and errors.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from ds_jax.fleet import _cli, _sim, study
from ds_jax.fleet._sim import FlightSetup

TINY = FlightSetup(mode="kinematic", dt=0.01, substeps=5, horizon_s=1.0, n_face=1,
                   sensing="omniscient")
CLI_TINY = ["--mode", "kinematic", "--horizon", "1", "--sensing", "omniscient", "--n-face",
            "1", "--dt", "0.01", "--substeps", "5"]


def test_wilson_and_mean_ci():
    # Wilson 95 % intervals (Newcombe 1998, Table I): 5/10 -> 0.2366..0.7634,
    # 0/10 -> 0..0.2775, 10/10 -> 0.7225..1
    p, lo, hi = study.wilson(5, 10)
    assert (p, round(lo, 4), round(hi, 4)) == (0.5, 0.2366, 0.7634)
    assert [round(x, 4) for x in study.wilson(0, 10)[1:]] == [0.0, 0.2775]
    assert [round(x, 4) for x in study.wilson(10, 10)[1:]] == [0.7225, 1.0]
    m, h, n = study.mean_ci([1.0, 2.0, 3.0, None, float("inf")])
    assert (m, n) == (2.0, 3) and h == pytest.approx(1.96 * 1.0 / np.sqrt(3))


def test_distance_families():
    d = np.arange(16.0).reshape(1, 4, 4)
    fam = study.distance_families(d)
    assert list(fam) == ["leader", "middle", "left", "right"]
    assert {k: float(v[0]) for k, v in fam["right"].items()} == {"leader": 12.0,
                                                                 "middle": 13.0, "left": 14.0}


class _NoFlying:
    def batch(self, *a, **k):
        pytest.fail("recomputed a batched flight")


def test_fleet_study_quick_and_cached(tmp_path, monkeypatch):
    monkeypatch.setattr(study, "thesis_setup",
                        lambda sp_memory=0: TINY._replace(sp_memory=sp_memory))
    monkeypatch.setattr(study, "batch_setup", lambda quick, gpu, variant="design", sp_memory=None:
                        TINY._replace(log_positions=False))
    orig = study.batch
    monkeypatch.setattr(study, "batch", lambda folder, quick, variant="design", progress=True:
                        orig(folder, quick, variant, progress, n_courses=3, chunk=2))
    md, rows = study.fleet_study(tmp_path, quick=True, progress=False)
    assert "## Quadral-fuzzy fleet (ch.4)" in md and "Batch: 3 random courses" in md
    # three variants: 2 thesis-course rows each and a third (the whole flight) only when
    # transitions were excluded (else it repeats the second), 2 jittered-start rows, 2
    # batch rows each
    excluded = [json.loads((tmp_path / "fleet" / f"thesis_{v}.json").read_text())["result"][
        "metrics"]["excluded_time_s"] > 0 for v in ("design", "tuned", "learned")]
    n = 6 + sum(excluded)
    assert len(rows) == n + 8 and all(len(r) == 4 for r in rows)
    course = rows[:n]
    assert [r[0].split("(")[1].split(",")[0] for r in course if r[0].endswith("collisions")
            ] == ["as designed", "tuned", "learned"]
    whole = [r for r in course if "no exclusion" in r[0]]
    assert len(whole) == sum(excluded) and all(r[1] == "≤ 0.20" for r in whole)
    dev = [r for r in course if "max worker–leader distance deviation" in r[0]]
    assert len(dev) == 3 and all(r[1] == "≤ 0.20" for r in dev)
    for r, e in zip(dev, excluded):
        assert (r[3].startswith("outside") if e else
                r[3].startswith("no transition to exclude")), r
    assert "8 jittered starts (tuned)" in rows[n][0] and "(learned)" in rows[n + 1][0]
    assert [r[0].split(":")[0] for r in rows[n + 2:]] == ["ch.4 batch (as designed)"] * 2 + [
        "ch.4 batch (tuned)"] * 2 + ["ch.4 batch (learned)"] * 2
    assert "| quantity | thesis (V-REP, §IV) | as designed | tuned | learned |" in md
    assert "membership_tuned_learned.png" in md
    folder = tmp_path / "fleet"
    for f in ("thesis_design.json", "thesis_tuned.json", "thesis_learned.json",
              "thesis_starts_tuned.json", "thesis_starts_learned.json",
              "batch_design_00000.json", "batch_learned_00002.json",
              "batch_design_00002.json", "batch_tuned_00002.json", "fig14_paths_design.png",
              "fig14_paths_learned.png", "membership_tuned_learned.png",
              "fig15_distances_tuned.png", "deviation_design.png", "thesis_design_log.npz"):
        assert (folder / f).exists(), f
    doc = json.loads((folder / "thesis_design.json").read_text())
    assert doc["result"]["metrics"]["collisions"] == 0
    assert len(json.loads((folder / "batch_design_00002.json").read_text())["result"][
        "records"]) == 1
    # second call: everything from the caches (flying would fail now)
    stamps = {p.name: p.stat().st_mtime_ns for p in folder.glob("*.json")}
    monkeypatch.setattr(study, "fly_once", lambda *a, **k: pytest.fail("recomputed"))
    monkeypatch.setattr(_sim, "cached_flight", lambda setup: _NoFlying())
    md2, rows2 = study.fleet_study(tmp_path, quick=True, progress=False)
    assert rows2 == rows and md2 == md
    assert stamps == {p.name: p.stat().st_mtime_ns for p in folder.glob("*.json")}


def test_cli_fly_writes_metrics(tmp_path):
    out = tmp_path / "fly"
    rc = _cli.main(["fly", "--course", "thesis", "--out", str(out), *CLI_TINY])
    assert rc == 0
    doc = json.loads((out / "metrics.json").read_text())
    assert {"collisions", "max_distance_deviation_m", "reached_goal"} <= set(doc)
    assert isinstance(doc["reached_goal"], bool) and doc["reached_goal"] is False  # 1 s
    assert doc["collisions"] == 0 and doc["setup"]["mode"] == "kinematic"
    for f in ("log.npz", "fig14_paths.png", "fig15_distances.png", "deviation.png"):
        assert (out / f).exists()
    log = np.load(out / "log.npz")
    assert log["pos"].shape == (5, 4, 3)


def test_cli_fly_thesis_mjx(tmp_path):
    """The issue's command line: ``fleet fly --course thesis --mode mjx --out DIR`` (0.4 s
    of MJX flight, cheap sensing) writes metrics.json with the contract's keys; the
    deviation is recomputed from the logged positions with numpy."""
    out = tmp_path / "mjx"
    rc = _cli.main(["fly", "--course", "thesis", "--mode", "mjx", "--out", str(out),
                    "--horizon", "0.4", "--sensing", "omniscient", "--n-face", "1"])
    assert rc == 0
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["setup"]["mode"] == "mjx" and doc["course"] == "thesis"
    assert type(doc["collisions"]) is int and doc["collisions"] == 0
    assert doc["reached_goal"] is False  # 0.4 s of a 38 m course
    log = np.load(out / "log.npz")
    pos = log["pos"]
    assert pos.shape == (2, 4, 3) and np.all(np.isfinite(pos))
    vd = np.asarray(study.flight_settings(doc["variant"])[1].vd_cruiser, float)
    dev = np.abs(np.linalg.norm(pos[:, 1:] - pos[:, :1], axis=-1) - np.linalg.norm(vd, axis=1))
    # the metric is the max over every 50 ms period, the log holds the 0.2 s samples
    assert doc["max_distance_deviation_m"] >= dev.max() - 1e-9
    assert doc["max_distance_deviation_m"] < 0.05  # 0.4 s from rest: barely any lag
    for f in ("fig14_paths.png", "fig15_distances.png", "deviation.png"):
        assert (out / f).exists()


def test_cli_errors(tmp_path, capsys):
    with pytest.raises(SystemExit):
        _cli.main(["fly", "--course", "moon", "--out", str(tmp_path)])
    assert _cli.main(["fly", "--out", str(tmp_path), *CLI_TINY[:-4], "--dt", "0",
                      "--substeps", "5"]) == 2
    assert "dt" in capsys.readouterr().err
    assert _cli.main(["sweep", "--out", str(tmp_path), "--axis", "mf:nope=1"]) == 2
    with pytest.raises(SystemExit):
        _cli.main(["sweep", "--out", str(tmp_path), "--axis", "switch_distance"])


def test_cli_sweep(tmp_path):
    out = tmp_path / "sw"
    rc = _cli.main(["sweep", "--out", str(out), "--courses", "2", "--axis",
                    "switch_distance=1.5,2.5", *CLI_TINY])
    assert rc == 0
    doc = json.loads((out / "sweep.json").read_text())
    assert doc["axes"] == {"switch_distance": [1.5, 2.5]}
    assert np.shape(doc["collision_rate"]) == (2,)
    assert (out / "heatmaps.png").exists() and (out / "sweep.npz").exists()


def test_cli_batch_writes_summary_and_resumes(tmp_path, monkeypatch):
    """``fleet batch`` flies B courses in chunks, writes the records and a summary whose
    rates are recounted here from the records; a rerun takes every chunk from its cache."""
    monkeypatch.setattr(study, "batch_setup", lambda quick, gpu, variant="design", sp_memory=None:
                        TINY._replace(log_positions=False))
    out = tmp_path / "b"
    argv = ["batch", "--out", str(out), "--courses", "3", "--chunk", "2", "--variant", "design"]
    assert _cli.main(argv) == 0
    doc = json.loads((out / "batch.json").read_text())
    assert set(doc) == {"design"}
    recs, summ = doc["design"]["records"], doc["design"]["summary"]
    assert len(recs) == 3 and summ["n"] == 3 and doc["design"]["chunk"] == 2
    k = sum(r["reached_goal"] and r["collisions"] == 0 and not r["diverged"] for r in recs)
    assert summ["success"][0] == pytest.approx(k / 3)
    hit = sum(r["collisions"] > 0 for r in recs)
    assert summ["any_collision"][0] == pytest.approx(hit / 3)
    table = (out / "batch.md").read_text()
    assert table.startswith("| quantity | as designed | 95 % interval |")
    assert table.count("\n") == 2 + 16
    for who in ("leader", "workers"):
        k = sum(r[f"obstacle_contact_{who}"] for r in recs)
        key = "leader_obstacle" if who == "leader" else "worker_obstacle"
        assert summ[key][0] == pytest.approx(k / 3)
    stamps = {p.name: p.stat().st_mtime_ns for p in out.glob("batch_design_*.json")}
    assert sorted(stamps) == ["batch_design_00000.json", "batch_design_00002.json"]
    from ds_jax.fleet import _sim

    class NoFlying:
        def batch(self, *a):
            pytest.fail("recomputed")

    monkeypatch.setattr(_sim, "cached_flight", lambda setup: NoFlying())
    assert _cli.main(argv) == 0
    assert json.loads((out / "batch.json").read_text())["design"]["records"] == recs
    assert stamps == {p.name: p.stat().st_mtime_ns for p in out.glob("batch_design_*.json")}
