"""The scripts of sims/ and training/ (issue 21 item 1): each one's ``--help`` works, none
imports a private module or name of ds_jax (read from its syntax tree), and smoke runs at
``--quick`` size:

* ``training/sweep_fuzzy_sets.py --quick`` in a fresh interpreter; oracle: the output at
  scale (1, 1) is the baseline (the grid's middle point) and the summary there is 0;
* ``sims/spatial_office.py`` and ``sims/fleet_batch.py`` on copies of the session's tiny
  report runs (``tiny_run``: the same sizes, so the cached parts are reused and nothing is
  recomputed — recomputing fails the test); oracle: Table II's counts are the cached
  events counted per horizon, and the success rate is the cached flights' records counted
  by hand.

The fleet, tank and tuning scripts fly or fit at sizes that take minutes; their ``--quick``
runs are left to the command line (their libraries are tested in their packages).
"""

from __future__ import annotations

import ast
import json
import pathlib
import runpy
import shutil
import subprocess
import sys

import numpy as np
import pytest

REPO = pathlib.Path(__file__).resolve().parents[1]
SCRIPTS = sorted(p.relative_to(REPO).as_posix() for folder in ("sims", "training")
                 for p in (REPO / folder).glob("*.py"))
#: NamedTuple methods (public API despite the underscore).
NAMEDTUPLE = {"_replace", "_asdict", "_fields", "_make"}


def test_the_layout_has_scripts():
    assert {"sims/fleet_batch.py", "sims/tank_batch.py", "sims/spatial_office.py",
            "training/distil_confidence.py"} <= set(SCRIPTS)


def test_help_from_the_shell():
    r = subprocess.run([sys.executable, "sims/tank_batch.py", "--help"], cwd=REPO,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.startswith("usage: tank_batch.py") and "--quick" in r.stdout


@pytest.mark.parametrize("script", SCRIPTS)
def test_help(script, capsys):
    """``main(["--help"])`` of every script (in this process: the imports are shared)."""
    with pytest.raises(SystemExit) as e:
        _main(script)(["--help"])
    assert e.value.code in (0, None)
    out = capsys.readouterr().out
    assert "usage:" in out and "--out" in out


@pytest.mark.parametrize("script", SCRIPTS)
def test_no_private_imports(script):
    tree = ast.parse((REPO / script).read_text(encoding="utf-8"))
    bad, ours = [], set()  # ours: the names the script binds to ds_jax modules and objects
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("ds_jax"):
            if any(part.startswith("_") for part in node.module.split(".")):
                bad.append(f"line {node.lineno}: from {node.module}")
            bad += [f"line {node.lineno}: {a.name}" for a in node.names
                    if a.name.startswith("_")]
            ours |= {a.asname or a.name for a in node.names}
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("ds_jax"):
                    ours.add(a.asname or a.name.split(".")[0])
                    if any(p.startswith("_") for p in a.name.split(".")):
                        bad.append(f"line {node.lineno}: import {a.name}")
    for node in ast.walk(tree):  # ds_jax_thing._private (NamedTuple methods are public)
        if (isinstance(node, ast.Attribute) and node.attr.startswith("_")
                and not node.attr.startswith("__") and node.attr not in NAMEDTUPLE):
            base = node.value
            while isinstance(base, ast.Attribute):
                base = base.value
            if isinstance(base, ast.Name) and base.id in ours:
                bad.append(f"line {node.lineno}: .{node.attr}")
    assert not bad, bad


def test_sweep_fuzzy_sets_quick(tmp_path):
    out = tmp_path / "sweep.npz"
    r = subprocess.run([sys.executable, "training/sweep_fuzzy_sets.py", "--quick",
                        "--no-progress", "--out", str(out)], cwd=REPO, capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    z = np.load(out)
    assert z["scales_a"].shape == (3,) and z["outputs"].shape[:2] == (3, 3)
    assert z["scales_a"][1] == pytest.approx(1.0) and z["scales_b"][1] == pytest.approx(1.0)
    np.testing.assert_allclose(z["outputs"][1, 1], z["baseline"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(z["summary"][1, 1], 0.0, atol=1e-12)
    assert (out.with_suffix(".png")).stat().st_size > 0


def _main(script):
    return runpy.run_path(str(REPO / script), run_name="script")["main"]


def _copy(src: pathlib.Path, dst: pathlib.Path, part: str) -> pathlib.Path:
    shutil.copytree(src / part, dst / part)
    return dst


def test_spatial_office_reuses_the_study_part(tiny_run, tmp_path, monkeypatch):
    from tests.test_reproduce import TINY

    rc, src = tiny_run("spatial")
    assert rc == 0
    out = _copy(src, tmp_path, "spatial")
    _, forbid = TINY["spatial"](monkeypatch)
    from ds_jax.spatial import study

    monkeypatch.setattr(study, "_sequence",
                        lambda *a, **k: pytest.fail("recomputed the office circuit"))
    forbid(monkeypatch)
    assert _main("sims/spatial_office.py")(["--quick", "--no-progress", "--out",
                                            str(out)]) == 0
    doc = json.loads((out / "office.json").read_text())
    events = json.loads((out / "spatial" / "office.json").read_text())["result"]["events"]
    for h in (0, 1, 3, 5):
        assert doc["table2"][str(h)]["count"] == sum(e["horizon"] == h for e in events)
    assert (out / "office_top_view.png").stat().st_size > 0


def test_fleet_batch_reuses_the_study_chunks(tiny_run, tmp_path, monkeypatch):
    from tests.test_reproduce import TINY

    rc, src = tiny_run("fleet")
    assert rc == 0
    out = tmp_path
    for f in (src / "fleet").glob("batch_*.json"):
        shutil.copy(f, out / f.name)
    _, forbid = TINY["fleet"](monkeypatch)
    forbid(monkeypatch)
    main = _main("sims/fleet_batch.py")
    assert main(["--quick", "--variants", "design,tuned", "--no-progress",
                 "--out", str(out)]) == 0
    doc = json.loads((out / "fleet_batch.json").read_text())
    for v in ("design", "tuned"):
        recs = doc[v]["records"]
        assert len(recs) == 2
        ok = sum(r["reached_goal"] and r["collisions"] == 0 and not r["diverged"] for r in recs)
        assert doc[v]["summary"]["success"][0] == pytest.approx(ok / len(recs))
    assert (out / "fleet_batch.png").stat().st_size > 0


def test_fleet_blend_margins_by_hand():
    margins = runpy.run_path(str(REPO / "sims/fleet_blend.py"), run_name="script")["margins"]
    s = {"n": 100, "success": (0.97, 0, 0), "any_collision": (0.03, 0, 0),
         "within_020": (0.75, 0, 0), "time_to_goal_s": (105.0, 1.96, 100)}  # mean_ci
    m = margins(s)
    assert m[0] == pytest.approx(0.02 / np.sqrt(0.97 * 0.03 / 100))
    assert m[1] == pytest.approx(-0.01 / np.sqrt(0.03 * 0.97 / 100))
    assert m[2] == pytest.approx(-0.05 / np.sqrt(0.75 * 0.25 / 100))
    assert m[3] == pytest.approx(5.0 / 1.0)  # the 95 % half width 1.96 is 1.96 se
    s["time_to_goal_s"] = (float("nan"), float("nan"), 0)  # no flight reached the goal
    assert margins(s)[3] == -np.inf
    s["any_collision"] = (0.0, 0, 0)  # a rate of 0: the se of one event in n, not 0
    assert margins(s)[1] == pytest.approx(0.02 / np.sqrt(1 / 100 / 100))


def test_fleet_blend_chooses_and_exports(tmp_path, monkeypatch):
    """The flights are replaced by records whose collisions fall with obstacle_radius and
    whose time grows with α: the candidate that meets all four targets is chosen, and the
    export reads back with its numbers."""
    from ds_jax import fleet
    from ds_jax.fleet import study

    flown_maps = []

    def fake_batch(folder, quick, variant, progress, n_courses, seed, settings, sp_memory):
        flown_maps.append(sp_memory)
        _, cfg, _ = settings
        bad = int(round(float(cfg.obstacle_radius) < 0.2)) * 10  # 10 % with a collision
        t = 100.0 + 20.0 * float(cfg.leader_wait_m)
        recs = [{"reached_goal": True, "collisions": int(i < bad), "diverged": False,
                 "max_distance_deviation_m": 0.1, "time_to_goal_s": t + (i % 2)}
                for i in range(n_courses)]
        for r in recs:
            for k in study.BATCH_FIELDS:
                r.setdefault(k, 0)
        return {"records": recs}

    monkeypatch.setattr(study, "batch", fake_batch)
    out = tmp_path / "fb"
    v3 = REPO / "sims/runs/fleet_learn_v3_mjx_cpu"
    main = _main("sims/fleet_blend.py")
    assert main(["--out", str(out), "--b", str(v3), "--alphas", "0", "--courses", "100",
                 "--config", "obstacle_radius=own,0.3", "--config",
                 "leader_wait_m=0.25,0.5",
                 "--seed", "2000000"]) == 0
    doc = json.loads((out / "blend.json").read_text())
    assert len(doc["candidates"]) == 4
    assert doc["chosen"]["config"] == {"obstacle_radius": 0.3, "leader_wait_m": 0.25}
    assert doc["chosen"]["targets_met"] == 4
    _, cfg, _ = fleet.load_learned(out / "mjx")
    assert float(cfg.obstacle_radius) == pytest.approx(0.3)
    # no --sp-memory: every candidate flies A's own map (A: the shipped variant), exported
    assert flown_maps == [study.variant_sp_memory("learned")] * 4
    assert fleet.learned_sp_memory(out / "mjx") == study.variant_sp_memory("learned")
    assert float(cfg.leader_wait_m) == pytest.approx(0.25)
    _, cfg_a, _ = study.learned_params()
    assert float(cfg.cube_half) == pytest.approx(float(cfg_a.cube_half))  # α = 0: A's
    with pytest.raises(SystemExit, match="2021"):
        main(["--out", str(out), "--b", str(v3), "--seed", "2021"])
    with pytest.raises(SystemExit, match="obstacle_radius"):
        main(["--out", str(out), "--b", str(v3), "--config", "obstacle_radius=0.9"])


@pytest.mark.parametrize("flag, value", [("--time-weight", "-5"), ("--margin-m", "nan")])
def test_fleet_learn_rejects_bad_fitness_weights(flag, value, tmp_path, capsys):
    main = _main("sims/fleet_learn.py")
    with pytest.raises(SystemExit) as e:
        main(["--out", str(tmp_path / "run"), flag, value])
    assert e.value.code == 2
    assert f"argument {flag}: expected a finite number >= 0" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()
