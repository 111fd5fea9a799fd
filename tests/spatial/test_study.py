"""The DeepSpatial study runs end to end, its rows are computed, and its cache is reused.

The study runs once per session at the tiny size that tests/test_reproduce.py uses too
(``spatial_tiny_dir`` in tests/conftest.py); here it is called again on that folder, from
its caches."""

import math
import re

import pytest

from ds_jax.spatial.study import THESIS, spatial_study
from ds_jax.stats import mean_interval
from tests.conftest import tiny_spatial_settings


@pytest.fixture()
def tiny(monkeypatch):
    tiny_spatial_settings(monkeypatch)


@pytest.fixture()
def study(spatial_tiny_dir, tiny):
    md, rows = spatial_study(spatial_tiny_dir, quick=True, progress=False)
    return spatial_tiny_dir, md, rows


def _numbers(text):
    return [float(x) for x in re.findall(r"-?\d+\.?\d*", text)]


def test_rows_nonempty_and_finite(study):
    _, _md, rows = study
    assert len(rows) >= 8
    for quantity, thesis, ours, note in rows:
        assert quantity and isinstance(note, str)
        assert ours != thesis, quantity  # computed, never copied
        nums = _numbers(ours)
        assert nums and all(math.isfinite(v) for v in nums), (quantity, ours)


def test_tracker_vs_matcher_present(study):
    out, md, rows = study
    q = [r[0] for r in rows]
    assert any("MOTA ours vs thesis" in x for x in q)
    assert any("IDF1 ours vs thesis" in x for x in q)
    assert any("HOTA (3D) ours vs thesis" in x for x in q)
    assert "| HOTA (3D) | DetA (3D) | AssA (3D) |" in md
    assert any("velocity error ours vs thesis" in x for x in q)
    for label in ("ours (Kalman) | on", "ours (Kalman) | off", "thesis matcher (ch.6) | on",
                  "thesis matcher (ch.6) | off"):
        assert label in md
    assert (out / "spatial" / "mot_bars.png").stat().st_size > 0
    assert (out / "spatial" / "office_top_view.png").stat().st_size > 0
    # MOTA and IDF1 are in their ranges
    mota, idf1 = (_numbers({r[0]: r[2] for r in rows}[k])
                  for k in ("MOTA ours vs thesis matcher (ego on)",
                            "IDF1 ours vs thesis matcher (ego on)"))
    assert all(v <= 1.0 for v in mota + idf1) and all(0.0 <= v for v in idf1)
    hota = _numbers({r[0]: r[2] for r in rows}["HOTA (3D) ours vs thesis matcher (ego on)"])
    assert len(hota) == 2 and all(0.0 <= v <= 1.0 for v in hota)


def test_cache_reused(study, monkeypatch):
    from ds_jax.spatial import study as module

    out, _md, rows = study
    files = sorted((out / "spatial").glob("*.json"))
    assert files
    stamps = {f: f.stat().st_mtime_ns for f in files}
    monkeypatch.setattr(module, "score", lambda *a, **k: pytest.fail("recomputed a scene"))
    _md2, rows2 = spatial_study(out, quick=True, progress=False)
    assert rows2 == rows
    assert {f: f.stat().st_mtime_ns for f in files} == stamps


def test_mean_interval_against_closed_form():
    m, _lo, hi = mean_interval([1.0, 2.0, 3.0, float("nan")])
    assert m == pytest.approx(2.0)
    assert hi - m == pytest.approx(1.96 * 1.0 / math.sqrt(3))
    assert THESIS["table2"][3][0] == 26


def test_common_velocity_error_uses_only_shared_tokens():
    from ds_jax.spatial.study import common_velocity_error

    a = {"vel_tokens": [(0, 0, 0.1), (0, 1, 0.5), (1, 0, 0.3), (2, 2, 9.0)]}
    b = {"vel_tokens": [(0, 1, 0.2), (1, 0, 0.6), (3, 0, 7.0)]}
    ea, eb, n = common_velocity_error(a, b)
    assert n == 2  # tokens (0, 1) and (1, 0)
    assert math.isclose(ea, (0.5 + 0.3) / 2) and math.isclose(eb, (0.2 + 0.6) / 2)
    ea, eb, n = common_velocity_error(a, {"vel_tokens": []})
    assert n == 0 and math.isnan(ea) and math.isnan(eb)
