"""Parity with fuzzylite's own reference outputs (.fld) for every example engine.

Oracle: the .fld files shipped with fuzzylite 5.1, 6.0 and 7.0 (C++), computed by
fuzzylite itself. Tolerance: 1e-6 absolute, or 1e-6 of the output range when the range
exceeds 1 (DESIGN.md). References known to be wrong are listed in KNOWN_WRONG with the
reason (docs/fuzzy.md repeats it).
"""

from __future__ import annotations

import numpy as np
import pytest

from ds_jax import fuzzy

from ..conftest import DATA, data_path

TOL = 1e-6

# (version, relative path) -> reason the reference must not be matched
KNOWN_WRONG = {
    ("fuzzylite-6.0", "tsukamoto/tsukamoto.fld"):
        "pre-fix Tsukamoto: 6.0 inverted Sigmoid/SShape/ZShape/Concave wrongly; the fixed "
        "reference is fuzzylite-7.0-main/tsukamoto (matched); Ramps column still compared",
    ("fuzzylite-5.1", "tsukamoto/tsukamoto.fld"):
        "pre-fix Tsukamoto (as 6.0); Ramps column still compared",
}
PARTIAL_COLUMNS = {"tsukamoto/tsukamoto.fld": ["Ramps"]}

RESOLUTION = {"fuzzylite-5.1": 200, "fuzzylite-6.0": 100, "fuzzylite-7.0-main": 100}


def _cases():
    out = []
    for ver in RESOLUTION:
        root = DATA / "fuzzylite" / ver
        if not root.exists():
            continue
        for fld in sorted(root.rglob("*.fld")):
            rel = fld.relative_to(root).as_posix()
            out.append(pytest.param(ver, rel, id=f"{ver}/{rel}"))
    if not out:
        out.append(pytest.param("missing", "missing", id="no-data"))
    return out


def _fll_for(ver, rel):
    root = data_path("fuzzylite", ver)
    fll = root / rel.replace(".fld", ".fll")
    if ver == "fuzzylite-5.1" and ("matlab/" in rel or "octave/" in rel):
        # the exported 5.1 .fll round parameters to 3 decimals; the .fld were computed from
        # the full-precision engines in original/ (data/README.md)
        fll = root / "original" / rel.replace(".fld", ".fll")
    return fll, root / rel


@pytest.mark.parametrize("ver,rel", _cases())
def test_reproduces_fld(ver, rel):
    if ver == "missing":
        data_path("fuzzylite")
    fll, fld = _fll_for(ver, rel)
    # fuzzylite C++ (whose .fld these are) binds rules to the first of duplicate term names
    eng = fuzzy.load_fll(fll, default_resolution=RESOLUTION[ver], duplicate_terms="first")
    names, data = fuzzy.read_fld(fld)
    n_in = len(eng.input_names)
    assert list(names[:n_in]) == list(eng.input_names)
    assert list(names[n_in:]) == list(eng.output_names)
    x, ref = data[:, :n_in], data[:, n_in:]
    got = fuzzy.evaluate(eng, x, nan_policy="propagate")
    cols = list(range(ref.shape[1]))
    if (ver, rel) in KNOWN_WRONG:
        keep = PARTIAL_COLUMNS[rel]
        cols = [eng.output_index(k) for k in keep]
    for j in cols:
        lo, hi = np.asarray(eng.params.outputs[j].range)
        tol = TOL * max(1.0, abs(hi - lo))
        g, r = got[:, j], ref[:, j]
        same_special = (np.isnan(g) & np.isnan(r)) | (np.isinf(g) & (g == r))
        err = np.where(same_special, 0.0, np.abs(g - r))
        err = np.where(np.isnan(err), np.inf, err)
        worst = int(np.argmax(err))
        assert err.max() <= tol, (
            f"{eng.output_names[j]}: max error {err.max():.3g} > {tol:.3g} at row {worst} "
            f"x={x[worst]} got {g[worst]!r} want {r[worst]!r}")


def test_known_wrong_references_really_differ():
    """The pre-fix Tsukamoto references disagree with the fixed one (so the exclusion is
    about the reference, not about us)."""
    _, old = fuzzy.read_fld(data_path("fuzzylite", "fuzzylite-6.0", "tsukamoto",
                                      "tsukamoto.fld"))
    _, new = fuzzy.read_fld(data_path("fuzzylite", "fuzzylite-7.0-main", "tsukamoto",
                                      "tsukamoto.fld"))
    n = min(len(old), len(new))
    with np.errstate(invalid="ignore"):
        diff = np.nanmax(np.abs(old[:n, 3] - new[:n, 3]))
    assert diff > 0.1
