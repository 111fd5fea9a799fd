"""The ch.3 study at its small default size: every headline row filled by a computation."""

from __future__ import annotations

import json
import math

import pytest

from ds_jax.tank.study import THESIS, tank_study


@pytest.fixture(scope="module")
def study(tank_quick_dir):
    out = tank_quick_dir  # computed once per session (tests/conftest.py)
    md, rows = tank_study(out, quick=True, progress=False)
    return out, md, rows


def _num(text):
    return float(str(text).strip("[]").split(",")[0])


def test_rows_are_computed_not_copied(study):
    out, md, rows = study
    assert len(rows) >= 10
    for quantity, thesis, ours, note in rows:
        assert ours not in ("", None), quantity
        assert math.isfinite(_num(ours)), quantity
        assert str(ours) != str(thesis), quantity  # never the thesis value copied over


def test_virtual_tank_against_truth(study):
    out, _, _ = study
    v = json.loads((out / "tank" / "virtual.json").read_text())["result"]
    # oracle: the simulated truth (radius 9.125 m, centre [0, 0, 9.125])
    assert abs(v["radius"] - THESIS["radius_true"]) < 0.05
    assert v["center_error_mm"] < 60
    assert 0.01 < v["observed_share"] < 0.2


def test_parts_are_cached_and_resume(study):
    out, _, rows = study
    before = {p.name: p.stat().st_mtime_ns for p in (out / "tank").glob("*.json")}
    _, rows2 = tank_study(out, quick=True, progress=False)  # everything cached: fast
    after = {p.name: p.stat().st_mtime_ns for p in (out / "tank").glob("*.json")}
    assert before == after
    assert [r[:3] for r in rows2] == [r[:3] for r in rows]
    for png in ("fig21_grid_confidence.png", "batch_errors.png"):
        assert (out / "tank" / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_classic_part_skipped_without_octomap_is_not_reused(study, tmp_path, monkeypatch):
    """Without the binding the classic rows are left out (and the report says why); the
    skipped part is cached under its own key, so once the binding is importable again a
    rerun on the same folder gets the real part back, not the skip."""
    import importlib.util
    import shutil

    from ds_jax.tank import study as tank_mod

    out, _, rows = study
    if not any("classic" in r[0] for r in rows):
        pytest.skip("octomap-python not installed here")
    work = tmp_path / "out"
    shutil.copytree(out, work)
    real = importlib.util.find_spec

    def no_octomap(name, *a, **k):
        if name == "octomap":
            return None
        return real(name, *a, **k)

    monkeypatch.setattr(importlib.util, "find_spec", no_octomap)
    monkeypatch.setattr(tank_mod, "classic", lambda folder, quick: {"skipped": "no binding"})
    md, rows_off = tank_study(work, quick=True, progress=False)
    assert not any("classic" in r[0] for r in rows_off)
    assert "classic baseline (Table 3's classic column) was not run" in md
    monkeypatch.undo()
    _, rows_on = tank_study(work, quick=True, progress=False)  # the cached full part again
    assert [r[:3] for r in rows_on] == [r[:3] for r in rows]
