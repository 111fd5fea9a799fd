"""fuzzy.explain against pyfuzzylite 8's rule activation degrees and aggregated sets."""

from __future__ import annotations

import numpy as np
import pytest

from ds_jax import fuzzy

from ..conftest import data_path

fl = pytest.importorskip("fuzzylite")

CASES = ["mamdani/SimpleDimmer.fll", "mamdani/ObstacleAvoidance.fll",
         "takagi-sugeno/approximation.fll", "takagi-sugeno/SimpleDimmer.fll",
         "tsukamoto/tsukamoto.fll"]


@pytest.mark.parametrize("rel", CASES)
def test_rule_degrees_match_pyfuzzylite(rel):
    path = data_path("fuzzylite", "fuzzylite-6.0", *rel.split("/"))
    eng = fuzzy.load_fll(path)
    fe = fl.FllImporter().from_file(str(path))
    rng = np.random.default_rng(0)
    for _ in range(3):
        x = [rng.uniform(*np.asarray(v.range)) for v in eng.params.inputs]
        for name, v in zip(eng.input_names, x):
            fe.input_variable(name).value = v
        fe.process()
        ex = fuzzy.explain(eng, x)
        want = [float(r.activation_degree) for b in fe.rule_blocks for r in b.rules]
        got = [r.degree for r in ex.rules]
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
        for o in eng.output_names:
            s = ex.sets[o]
            ov = fe.output_variable(o)
            assert s.value == pytest.approx(float(np.asarray(ov.value).reshape(-1)[0]),
                                            abs=1e-9, nan_ok=True)
            if s.aggregated is not None:
                agg = np.asarray(ov.fuzzy.membership(s.grid), np.float64).reshape(-1)
                np.testing.assert_allclose(s.aggregated, agg, atol=1e-12)
            fired = [r for r in ex.rules if r.fired and o in r.shares]
            if fired:
                assert sum(r.shares[o] for r in fired) == pytest.approx(1.0)


def test_explain_table_and_errors():
    eng = fuzzy.load_fll(data_path("fuzzylite", "fuzzylite-6.0", "mamdani", "SimpleDimmer.fll"))
    ex = fuzzy.explain(eng, {"Ambient": 0.3})
    # by hand: DARK(0.3) = (0.5 - 0.3) / 0.25 = 0.8, MEDIUM(0.3) = 0.05 / 0.25 = 0.2
    assert [round(r.degree, 12) for r in ex.rules] == [0.8, 0.2, 0.0]
    assert [r.fired for r in ex.rules] == [True, True, False]
    text = ex.table()
    assert "if Ambient is DARK then Power is HIGH" in text and "0.8000" in text
    with pytest.raises(ValueError, match="shape"):
        fuzzy.explain(eng, [0.1, 0.2])
    with pytest.raises(ValueError, match="unknown input"):
        fuzzy.explain(eng, {"x": 0.1})


def test_cli_explain(capsys):
    from ds_jax.cli import main

    path = data_path("fuzzylite", "fuzzylite-6.0", "mamdani", "SimpleDimmer.fll")
    assert main(["fuzzy", "explain", str(path), "--inputs", "0.3", "--fired"]) == 0
    out = capsys.readouterr().out
    assert "Power = 0.689655" in out  # pyfuzzylite 8 gives 0.68965517 at 0.3
    assert "BRIGHT" not in out  # --fired: the rule that did not fire is left out
    with pytest.raises(SystemExit) as e:
        main(["fuzzy", "explain", str(path), "--inputs", "0.3,0.4"])
    assert e.value.code == 2


def test_cli_plot_inputs_draws_the_activated_sets(tmp_path):
    from ds_jax.cli import main

    path = data_path("fuzzylite", "fuzzylite-6.0", "takagi-sugeno", "SimpleDimmer.fll")
    assert main(["fuzzy", "plot", str(path), "--out", str(tmp_path), "--inputs", "0.3"]) == 0
    png = tmp_path / "SimpleDimmer_activation.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
