"""The shipped ``learned`` fleet variant (ds_jax/fleet/learned, ``fleet.learned_params()``,
``--variant learned``).

Oracles: an independent read of the shipped ``.fll`` files with ``ds_jax.fuzzy.load_fll`` and
of ``config.json`` with ``json``; the run folder the files were copied from (byte for byte);
the tuned variant (the learned one must differ from it); argparse's own parsing.
"""

from __future__ import annotations

import argparse
import json
import pathlib

import jax
import numpy as np
import pytest

from ds_jax import fleet
from ds_jax.fleet import _cli, study
from ds_jax.fleet._config import ENGINES
from ds_jax.fleet._sim import FlightSetup
from ds_jax.fuzzy import load_fll

PKG = pathlib.Path(fleet.__file__).resolve().parent / "learned"
RUN = pathlib.Path(__file__).resolve().parents[2] / "sims" / "runs" / "fleet_map_v5_h100"
LEARNED = fleet.learned_params()
# a 2 s kinematic flight, omniscient sensing, 6 Pv vectors (compiles in seconds on a CPU)
TINY = FlightSetup(mode="kinematic", dt=0.01, substeps=5, horizon_s=2.0, n_face=1,
                   sensing="omniscient")


def leaves(tree):
    return [np.asarray(x, float) for x in jax.tree.leaves(tree)]


def test_shipped_files_are_the_runs_export():
    names = sorted(p.name for p in (PKG / "engines").glob("*.fll"))
    assert names == sorted(f"{n}.fll" for n in ENGINES.values())
    assert (PKG / "__init__.py").is_file()  # a package: setuptools' find + package-data
    if not RUN.is_dir():
        pytest.skip("sims/runs not in this checkout")
    for rel in ["config.json"] + [f"engines/{n}" for n in names]:
        assert (PKG / rel).read_bytes() == (RUN / rel).read_bytes(), rel


def test_learned_params_match_an_independent_read():
    p, c, f = LEARNED
    for field, name in ENGINES.items():
        ref = load_fll(PKG / "engines" / f"{name}.fll").params
        got = getattr(p, field)
        assert jax.tree.structure(got) == jax.tree.structure(ref), field
        for a, b in zip(leaves(got), leaves(ref)):
            np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7, err_msg=field)
    doc = json.loads((PKG / "config.json").read_text())
    for part, val in (("FleetConfig", c), ("FlightConfig", f)):
        for k, v in doc[part].items():
            np.testing.assert_allclose(np.asarray(getattr(val, k), float), np.asarray(v, float),
                                       rtol=1e-6, err_msg=f"{part}.{k}")
    fleet.check_params(p)
    fleet.check_config(c)
    fleet.check_flight_config(f)
    # flight_settings("learned") is the same, overrides go on top
    p2, c2, _ = study.flight_settings("learned", {"switch_distance": 2.5})
    assert all(np.array_equal(a, b) for a, b in zip(leaves(p2), leaves(p)))
    assert float(c2.switch_distance) == 2.5 and float(c.switch_distance) != 2.5


def test_learned_differs_from_tuned():
    pt, ct, _ = study.flight_settings("tuned")
    pl, cl, _ = LEARNED
    diff = max(float(np.max(np.abs(a - b))) for a, b in zip(leaves(pl), leaves(pt)))
    assert diff > 1e-4  # at least one membership vertex moved
    assert float(cl.switch_distance) != pytest.approx(float(ct.switch_distance), abs=1e-6)


def test_unknown_variant_is_a_value_error():
    with pytest.raises(ValueError, match="design, tuned, learned.*'nope'"):
        study.flight_settings("nope")
    assert set(study.HORIZONS) == set(study.VARIANTS)
    assert study.HORIZONS["learned"] == study.HORIZONS["tuned"]


def _parser():
    p = argparse.ArgumentParser(prog="ds-jax fleet")
    sub = p.add_subparsers(dest="fleet_command", required=True)
    _cli.add_parsers(sub)
    return p


@pytest.mark.parametrize("argv", [["fly", "--out", "d", "--variant", "learned"],
                                  ["batch", "--out", "d", "--variant", "learned"],
                                  ["sweep", "--out", "d", "--variant", "learned"]])
def test_cli_parses_variant_learned(argv):
    assert _parser().parse_args(argv).variant == "learned"


def test_cli_rejects_unknown_variant(capsys):
    with pytest.raises(SystemExit) as e:
        _parser().parse_args(["fly", "--out", "d", "--variant", "nope"])
    assert e.value.code == 2 and "learned" in capsys.readouterr().err


@pytest.mark.parametrize("choice, expected", [("both", ["design", "tuned"]),
                                               ("all", ["design", "tuned", "learned"]),
                                               ("learned", ["learned"])])
def test_batch_variant_groups(tmp_path, monkeypatch, choice, expected):
    flown = []

    def fake_batch(folder, quick, variant, **kw):
        flown.append(variant)
        return {"records": [], "b": 0, "physics": "kinematic", "device": "cpu",
                "wall_s": 0.0, "first_chunk_s": 0.0}

    monkeypatch.setattr(study, "batch", fake_batch)
    monkeypatch.setattr(study, "batch_summary", lambda records: {})
    monkeypatch.setattr(study, "batch_table", lambda summs: list(summs))
    args = _parser().parse_args(["batch", "--out", str(tmp_path), "--variant", choice])
    assert _cli._batch(args) == 0
    assert flown == expected
    assert list(json.loads((tmp_path / "batch.json").read_text())) == expected


def test_short_learned_flight_is_finite():
    metrics, log, _, cfg = study.fly_once(TINY, fleet.thesis_course(), "learned")
    assert float(cfg.switch_distance) == pytest.approx(float(LEARNED[1].switch_distance))
    assert np.isfinite(log["pos"]).all() and log["pos"].shape[0] > 0
    assert not metrics["diverged"]
    assert np.isfinite(metrics["max_distance_deviation_all_m"])
    assert metrics["collisions"] == 0


def test_variant_sp_memory_is_the_shipped_configs(tmp_path):
    doc = json.loads((PKG / "config.json").read_text())
    want = doc.get("FlightSetup", {}).get("sp_memory", 0)
    assert study.variant_sp_memory("learned") == want == fleet.learned_sp_memory(PKG)
    assert study.variant_sp_memory("tuned") == study.variant_sp_memory("design") == 0
    assert study.batch_setup(True, False, "learned").sp_memory == want
    assert study.batch_setup(True, False, "learned", sp_memory=0).sp_memory == 0
    assert study.thesis_setup(want).sp_memory == want
    with pytest.raises(ValueError, match="variant"):
        study.variant_sp_memory("nope")
    # an export carries it; one without the block (every export before it existed) is 0
    p, c, f = LEARNED
    fleet.export_learned(tmp_path / "a", p, c, f, sp_memory=512)
    fleet.export_learned(tmp_path / "b", p, c, f)
    assert fleet.learned_sp_memory(tmp_path / "a") == 512
    assert fleet.learned_sp_memory(tmp_path / "b") == 0
    assert "FlightSetup" not in json.loads((tmp_path / "b" / "config.json").read_text())
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="sp_memory"):
            fleet.export_learned(tmp_path / "c", p, c, f, sp_memory=bad)
    doc = json.loads((tmp_path / "a" / "config.json").read_text())
    doc["FlightSetup"]["sp_memory"] = "many"
    (tmp_path / "a" / "config.json").write_text(json.dumps(doc))
    with pytest.raises(ValueError, match="sp_memory"):
        fleet.learned_sp_memory(tmp_path / "a")


def test_cli_sp_memory_defaults_to_the_variants(capsys):
    args = _parser().parse_args(["fly", "--out", "d", "--variant", "learned"])
    assert _cli._setup(args).sp_memory == study.variant_sp_memory("learned")
    args = _parser().parse_args(["fly", "--out", "d", "--variant", "learned",
                                 "--sp-memory", "0"])
    assert _cli._setup(args).sp_memory == 0
    assert _cli._setup(args).sp_map_reach == 4
    args = _parser().parse_args(["fly", "--out", "d", "--sp-memory", "64", "--sp-map-reach", "5"])
    assert (_cli._setup(args).sp_memory, _cli._setup(args).sp_map_reach) == (64, 5)
    with pytest.raises(SystemExit):
        _parser().parse_args(["fly", "--out", "d", "--sp-memory", "-3"])
    assert "--sp-memory" in capsys.readouterr().err


@pytest.mark.parametrize("field, value", [("sp_memory", -1), ("sp_memory", 2.0),
                                          ("sp_map_reach", -1), ("sp_map_cell", 0.0),
                                          ("sp_map_cell", float("nan"))])
def test_bad_map_setup_is_a_value_error(field, value):
    with pytest.raises(ValueError, match=f"setup.{field}"):
        fleet.make_flight(TINY._replace(**{field: value}))


def test_a_cube_beyond_the_maps_reach_is_a_value_error():
    p, c, f = LEARNED
    # √2 · 0.45 + 0.116 = 0.752 m: 3 cells of 0.25 m fall 2 mm short, 4 cover it
    need = 2 ** 0.5 * float(c.cube_half) + float(c.obstacle_radius)
    assert 0.75 < need <= 1.0
    fly = fleet.make_flight(TINY._replace(sp_memory=64, sp_map_reach=3))
    with pytest.raises(ValueError, match="raise sp_map_reach to 4"):
        fly(jax.random.key(0), p, c, fleet.thesis_course(TINY.capacity), f)
    assert fleet.FlightSetup().sp_map_reach == 4
