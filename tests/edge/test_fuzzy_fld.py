"""Exported fuzzylite-6.0 example engines reproduce fuzzylite's own outputs (.fld).

Oracle: the .fld files of fuzzylite 6.0 (C++), computed by fuzzylite itself, read with
``ds_jax.fuzzy.read_fld`` (no ds_jax inference involved). The ONNX model runs in float32,
so the tolerance is 1e-5 of max(1, output range, |reference|): the last term matters
for invkine1/invkine2, whose linear consequents extrapolate to |y| ~ 700 far outside
their declared [0, 3.1] range (there the float32 rounding of the inputs alone moves y by
~3e-4).

Engines that cannot be exported, and why (``EXPECTED_UNSUPPORTED``):

- mamdani/Laundry: MeanOfMaximum defuzzifier (a sequential tolerant scan; not exported).
- takagi-sugeno/approximation: a Function term and lock-previous outputs (stateful).

The 6.0 Tsukamoto reference is the pre-fix one (tests/fuzzy/test_parity.py): only its
Ramps column is compared; the full engine is compared with the fixed fuzzylite-7.0
reference. There the Sigmoid/S-shape inverses are ill-conditioned in float32: where a
rule's degree rounds to 1.0 (Bell terms at 1 - 4e-15), ``z = inflection - ln(1/w - 1) /
slope`` is infinite in float32 and finite in fuzzylite's float64 (208 of 1024 rows of
Sigmoids, 33 of ZSShapes; ``ds_jax.fuzzy.evaluate`` in float32 gives the same infinities).
Those rows are compared with evaluate in float32, all others with fuzzylite.
"""

from __future__ import annotations

import numpy as np
import pytest

from ds_jax import edge, fuzzy

from ..conftest import DATA, data_path
from . import _fuzzy_util as U

ROOT = ("fuzzylite", "fuzzylite-6.0")
EXPECTED_UNSUPPORTED = {
    "mamdani/Laundry.fld": "cannot export defuzzifier MeanOfMaximum",
    "takagi-sugeno/approximation.fld": "cannot export",
}
PARTIAL = {"tsukamoto/tsukamoto.fld": ["Ramps"]}


def _cases():
    root = DATA.joinpath(*ROOT)
    if not root.exists():
        return [pytest.param("missing", id="no-data")]
    return [pytest.param(p.relative_to(root).as_posix(), id=p.relative_to(root).as_posix())
            for p in sorted(root.rglob("*.fld"))]


def _check(fll, fld, cols_by_name=None):
    eng = fuzzy.load_fll(fll, default_resolution=100, duplicate_terms="first")  # juggler
    names, data = fuzzy.read_fld(fld)
    n_in = len(eng.input_names)
    assert list(names) == list(eng.input_names + eng.output_names)
    x, ref = data[:, :n_in], data[:, n_in:]
    got = U.run(U.session(eng), x)
    cols = None if cols_by_name is None else [eng.output_index(c) for c in cols_by_name]
    U.assert_parity(eng, got, ref, x, cols=cols)


@pytest.mark.parametrize("rel", _cases())
def test_exported_engine_reproduces_fld(rel):
    root = data_path(*ROOT)
    fld = root / rel
    fll = fld.with_suffix(".fll")
    if rel in EXPECTED_UNSUPPORTED:
        eng = fuzzy.load_fll(fll, default_resolution=100)
        why = edge.exportable(eng)
        assert why is not None and EXPECTED_UNSUPPORTED[rel] in why
        with pytest.raises(ValueError, match=EXPECTED_UNSUPPORTED[rel]):
            edge.export_engine(eng, "never-written.onnx")
        return
    _check(fll, fld, PARTIAL.get(rel))


def test_tsukamoto_matches_fixed_reference():
    root = data_path("fuzzylite", "fuzzylite-7.0-main", "tsukamoto")
    eng = fuzzy.load_fll(root / "tsukamoto.fll", default_resolution=100)
    _, data = fuzzy.read_fld(root / "tsukamoto.fld")
    x, ref = data[:, :1], data[:, 1:]
    got = U.run(U.session(eng), x)
    e32 = U.oracle(eng, x, dtype=np.float32)
    with np.errstate(invalid="ignore"):
        f32_ok = (np.abs(e32 - ref) / U.scale(eng, ref) <= U.TOL) | (e32 == ref)
    assert f32_ok[:, eng.output_index("Ramps")].all()
    assert (~f32_ok).sum() <= 250  # the ill-conditioned rows described above
    U.assert_parity(eng, np.where(f32_ok, got, np.nan), np.where(f32_ok, ref, np.nan), x)
    U.assert_parity(eng, got, e32, x)


def test_exported_file_reproduces_fld_through_edge_runtime(tmp_path):
    """The full path (file + manifest + EdgeModel) on a hybrid engine."""
    root = data_path(*ROOT, "hybrid")
    eng = fuzzy.load_fll(root / "tipper.fll", default_resolution=100)
    path, _ = edge.export_engine(eng, tmp_path / "tipper.onnx", probe=False)
    _, data = fuzzy.read_fld(root / "tipper.fld")
    x, ref = data[:, :2], data[:, 2:]
    got = edge.EdgeModel(path).run(x, nan_policy="propagate")
    U.assert_parity(eng, got, ref, x)
