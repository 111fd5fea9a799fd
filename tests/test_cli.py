"""The ``ds-jax`` command line, run in-process through ``ds_jax.cli.main`` (so JAX compiles
are shared with the rest of the session).

Oracle for ``fuzzy eval``: a 1-input, 2-rule Mamdani engine whose centroid is computed
here with numpy's midpoint rule (fuzzylite's Centroid: ``resolution`` midpoints over the
output range). ``reproduce --quick`` runs once per module (module-scoped fixture).
"""

from __future__ import annotations

import re
import sys

import numpy as np
import pytest

from ds_jax import __version__
from ds_jax.cli import main
from ds_jax.fuzzy import read_fld, thesis

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

TINY = """\
Engine: tiny
InputVariable: x
  enabled: true
  range: 0.000 1.000
  term: low Triangle 0.000 0.000 1.000
  term: high Triangle 0.000 1.000 1.000
OutputVariable: y
  enabled: true
  range: 0.000 10.000
  aggregation: Maximum
  defuzzifier: Centroid 100
  default: nan
  term: small Triangle 0.000 2.500 5.000
  term: big Triangle 4.000 7.500 10.000
RuleBlock: rules
  conjunction: Minimum
  implication: Minimum
  rule: if x is low then y is small
  rule: if x is high then y is big
"""

TWO_INPUTS = """\
Engine: pair
InputVariable: a
  range: -1.000 1.000
  term: neg Ramp 0.000 -1.000
  term: pos Ramp 0.000 1.000
InputVariable: b
  range: 0.000 2.000
  term: near Trapezoid 0.000 0.000 0.500 1.500
  term: far Trapezoid 0.500 1.500 2.000 2.000
OutputVariable: z
  range: -1.000 1.000
  defuzzifier: Centroid 50
  default: 0.000
  term: left Triangle -1.000 -0.500 0.000
  term: zero Triangle -0.500 0.000 0.500
  term: right Triangle 0.000 0.500 1.000
RuleBlock: rules
  conjunction: Minimum
  implication: Minimum
  rule: if a is neg and b is near then z is left
  rule: if a is pos and b is near then z is right
  rule: if b is far then z is zero
"""


def _tri(x, a, b, c):
    return np.clip(np.minimum((x - a) / (b - a), (c - x) / (c - b)), 0.0, 1.0)


def _tiny_centroid(x: float, resolution: int = 100) -> float:
    """fuzzylite's Centroid of TINY at input x, by the midpoint rule."""
    low, high = 1.0 - x, x  # the two input triangles
    lo, hi = 0.0, 10.0
    dy = (hi - lo) / resolution
    y = lo + (np.arange(resolution) + 0.5) * dy
    mu = np.maximum(np.minimum(low, _tri(y, 0.0, 2.5, 5.0)),
                    np.minimum(high, _tri(y, 4.0, 7.5, 10.0)))
    return float(np.sum(y * mu) / np.sum(mu))


@pytest.fixture()
def tiny(tmp_path):
    p = tmp_path / "tiny.fll"
    p.write_text(TINY)
    return p


def _error_line(capsys, argv) -> str:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err
    assert len(err.splitlines()) == 1, err
    assert err.startswith("ds-jax: error: "), err
    return err


def test_version(capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"ds-jax {__version__}"


def test_version_does_not_import_jax():
    """``ds-jax --version`` answers without building the subcommands (no jax import)."""
    import subprocess

    code = ("import sys; from ds_jax.cli import main; rc = main(['--version']); "
            "print('jax' in sys.modules, rc)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == ["ds-jax", __version__, "False", "0"]


def test_eval_matches_hand_computed_centroid(tiny, tmp_path, capsys):
    out = tmp_path / "res.fld"
    rc = main(["fuzzy", "eval", str(tiny), "--inputs", "0.3", "--inputs", "0.8",
               "--out", str(out)])
    assert rc == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].split() == ["y"]
    printed = [float(s) for s in lines[1:]]
    want = [_tiny_centroid(0.3), _tiny_centroid(0.8)]
    np.testing.assert_allclose(printed, want, rtol=1e-9)
    names, values = read_fld(out)  # full precision in the file
    assert names == ["x", "y"]
    np.testing.assert_allclose(values[:, 0], [0.3, 0.8])
    np.testing.assert_allclose(values[:, 1], want, rtol=1e-12, atol=1e-12)


def test_eval_inputs_files_float32_and_negative_values(tiny, tmp_path, capsys):
    # two rows everywhere: the compile of the test above is reused (float64)
    want = [_tiny_centroid(0.3), _tiny_centroid(0.8)]
    tables = {"in.fld": "x\n0.3\n0.8\n", "in.csv": "# comment\n0.3,\n0.8,\n",
              "in.txt": "0.3\n0.8\n"}
    for name, text in tables.items():
        (tmp_path / name).write_text(text)
        assert main(["fuzzy", "eval", str(tiny), "--inputs-file", str(tmp_path / name)]) == 0
        lines = capsys.readouterr().out.strip().splitlines()
        assert lines[0].split() == ["y"], name
        np.testing.assert_allclose([float(s) for s in lines[1:]], want, rtol=1e-9)
    assert main(["fuzzy", "eval", str(tiny), "--inputs-file", str(tmp_path / "in.fld"),
                 "--float32"]) == 0
    z32 = [float(s) for s in capsys.readouterr().out.strip().splitlines()[1:]]
    np.testing.assert_allclose(z32, want, rtol=1e-5)
    # a negative value (argparse would take it for an option); below the range no rule
    # fires, so y is its default, nan
    assert main(["fuzzy", "eval", str(tiny), "--inputs", "-0.2", "--inputs", "0.3"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[1].strip() == "nan"
    np.testing.assert_allclose(float(lines[2]), want[0], rtol=1e-9)


def test_eval_bad_file_names_the_line(tmp_path, capsys):
    bad = tmp_path / "bad.fll"
    bad.write_text(TINY.replace("  term: high Triangle 0.000 1.000 1.000\n",
                                "  term: high Triangle 0.000 one 1.000\n", 1))
    err = _error_line(capsys, ["fuzzy", "eval", str(bad), "--inputs", "0.5"])
    assert "line 6" in err and "bad.fll" in err


def test_eval_missing_file_and_wrong_row(tiny, tmp_path, capsys):
    err = _error_line(capsys, ["fuzzy", "eval", str(tmp_path / "nope.fll"), "--inputs", "1"])
    assert "nope.fll" in err
    err = _error_line(capsys, ["fuzzy", "eval", str(tiny), "--inputs", "0.1,0.2"])
    assert "expected 1 value" in err
    err = _error_line(capsys, ["fuzzy", "eval", str(tiny), "--inputs-file",
                               str(tmp_path / "none.csv")])
    assert "none.csv" in err


def _is_png(path) -> bool:
    data = path.read_bytes()
    return data[:8] == PNG_MAGIC and len(data) > 5000


def test_fuzzy_plot_writes_pngs(tmp_path, capsys):
    pair = tmp_path / "pair.fll"
    pair.write_text(TWO_INPUTS)
    out = tmp_path / "plots"
    assert main(["fuzzy", "plot", str(pair), "--out", str(out), "--grid", "11"]) == 0
    printed = capsys.readouterr().out.split()
    expected = {"pair_terms.png", "pair_z_a_b.png"}  # z's rules read a and b together
    assert {p.name for p in out.iterdir()} == expected
    assert sorted(printed) == sorted(str(out / n) for n in expected)
    for name in expected:
        assert _is_png(out / name), name


@pytest.fixture(scope="module")
def quick_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    rc = main(["reproduce", "--only", "fuzzy_controllers", "--out", str(out)])
    return rc, out


def test_reproduce_unknown_study_is_usage_error(capsys):
    with pytest.raises(SystemExit) as e:
        main(["reproduce", "--only", "nonsense"])
    assert e.value.code == 2
    assert "nonsense" in capsys.readouterr().err


def test_reproduce_help_lists_every_study(capsys):
    from ds_jax import reproduce

    with pytest.raises(SystemExit) as e:
        main(["reproduce", "--help"])
    assert e.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    assert ", ".join(reproduce.names()) in text and "fleet" in reproduce.names()


def test_fleet_is_mounted(capsys, tmp_path):
    """``ds-jax fleet fly|sweep|batch`` reach ds_jax.fleet's commands; their value errors become
    one ``ds-jax: error:`` line and exit status 2."""
    for action, flag in (("fly", "--course"), ("sweep", "--axis"), ("batch", "--courses")):
        with pytest.raises(SystemExit) as e:
            main(["fleet", action, "--help"])
        assert e.value.code == 0
        assert flag in capsys.readouterr().out
    with pytest.raises(SystemExit) as e:
        main(["fleet", "fly", "--out", str(tmp_path / "fly"), "--mode", "kinematic",
              "--jitter", "-1"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("ds-jax: error: --jitter") and err.count("\n") == 1
    with pytest.raises(SystemExit) as e:
        main(["fleet", "fly"])  # --out is required (argparse)
    assert e.value.code == 2


def test_reproduce_quick(quick_report):
    rc, out = quick_report
    text = (out / "report.md").read_text(encoding="utf-8")
    assert "| quantity | thesis | ds_jax | note |" in text
    html = (out / "report.html").read_text(encoding="utf-8")
    assert html.startswith("<!DOCTYPE html>") and "data:image/png;base64," in html
    assert rc == 0, text[-3000:]
    assert "FAILED" not in text
    for name in thesis.names():
        assert f"`{name}`" in text, name
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert len(links) >= 2 * len(thesis.names())
    for link in links:
        assert _is_png(out / link), link
    # one summary row per surface, with a finite max |product - mamdani|
    rows = [r for r in text.splitlines() if r.startswith("| `")]
    assert {r.split("`")[1] for r in rows} == set(thesis.names())
    for r in rows:
        assert float(r.split("|")[6]) >= 0.0, r


# ------------------------------------------------------------------ ds-jax spatial ate|rpe


def test_spatial_ate_rpe_reproduce_evo(tmp_path):
    """The command-line contract against evo 1.38.1's numbers (evo_reference_results.txt)."""
    import json

    from .conftest import data_path

    d = data_path("external", "trajectories-tum")
    gt, est = d / "freiburg1_xyz-groundtruth.txt", d / "freiburg1_xyz-rgbdslam.txt"
    assert main(["spatial", "ate", str(gt), str(est), "--align", "se3",
                 "--json", str(tmp_path / "ate.json")]) == 0
    ate = json.loads((tmp_path / "ate.json").read_text())
    for k, v in {"rmse": 0.013470, "mean": 0.012024, "median": 0.011183, "max": 0.034760}.items():
        assert abs(ate[k] - v) <= 1e-4, k
    assert main(["spatial", "rpe", str(gt), str(est), "--delta", "1", "--align", "se3",
                 "--json", str(tmp_path / "rpe.json")]) == 0
    rpe = json.loads((tmp_path / "rpe.json").read_text())
    assert abs(rpe["rmse"] - 0.005764) <= 1e-4 and abs(rpe["mean"] - 0.004816) <= 1e-4


def test_spatial_missing_file_is_one_line_error(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["spatial", "ate", str(tmp_path / "nope.txt"), str(tmp_path / "nope2.txt")])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("ds-jax: error:") and "Traceback" not in err
