"""pyfuzzylite 8's example engines reproduce their ``.fld`` under ``semantics="fuzzylite8"``.

Oracle: the ``.fld`` files shipped in pyfuzzylite 8.0.6's ``fuzzylite/examples``,
computed by pyfuzzylite from the engines of the ``.py`` files beside them. The ``.fll``
files there round parameters to 3 decimals (``terms/discrete.fll`` then misses its
``.fld``), so each engine is taken from its ``.py`` and written to FLL by pyfuzzylite's
own ``FllExporter`` at 17 decimals. Tolerance 1e-6 absolute, or 1e-6 of the output range
when the range exceeds 1 (as tests/fuzzy/test_parity.py).

The default run checks the engines where the two semantics differ (QUICK: those that
``"fuzzylite6"`` misses, and the fuzzylite 8 terms); ``-m slow`` checks all 61.
"""

from __future__ import annotations

import importlib
import pathlib

import numpy as np
import pytest

from ds_jax import fuzzy

TOL = 1e-6
QUICK = {"mamdani/laundry", "mamdani/matlab/tank", "mamdani/matlab/tipper1",
         "takagi_sugeno/matlab/invkine1", "takagi_sugeno/matlab/invkine2",
         "takagi_sugeno/matlab/tanksg", "terms/arc", "terms/binary", "terms/semi_ellipse",
         "terms/discrete"}


def _examples():
    try:
        import fuzzylite
    except ImportError:
        return [pytest.param(None, id="pyfuzzylite-missing")]
    root = pathlib.Path(fuzzylite.__file__).parent / "examples"
    return [pytest.param(p.relative_to(root).with_suffix("").as_posix(),
                         id=p.relative_to(root).as_posix()) for p in sorted(root.rglob("*.fld"))]


@pytest.mark.slow
@pytest.mark.parametrize("rel", _examples())
def test_example_reproduces_fld(rel, request):
    fl = pytest.importorskip("fuzzylite", reason="pyfuzzylite 8 (the oracle) not installed")
    if rel not in QUICK and "slow" not in (request.config.getoption("markexpr") or ""):
        pytest.skip("the same in both semantics: all 61 examples run with -m slow")
    mod = importlib.import_module("fuzzylite.examples." + rel.replace("/", "."))
    (cls,) = [v for v in vars(mod).values()
              if isinstance(v, type) and v.__module__ == mod.__name__]
    with fl.settings.context(decimals=17):
        text = fl.FllExporter().to_string(cls().engine)
    # pyfuzzylite binds rules to the last of duplicate term names; its resolution is 1000
    eng = fuzzy.load_fll(text, default_resolution=1000, duplicate_terms="last",
                         semantics="fuzzylite8")
    root = pathlib.Path(fl.__file__).parent / "examples"
    names, data = fuzzy.read_fld(root / f"{rel}.fld")
    n = len(eng.input_names)
    assert list(names) == [*eng.input_names, *eng.output_names]
    got = fuzzy.evaluate(eng, data[:, :n], nan_policy="propagate")
    for j in range(len(eng.output_names)):
        lo, hi = np.asarray(eng.params.outputs[j].range)
        tol = TOL * max(1.0, abs(hi - lo)) if np.isfinite(hi - lo) else TOL
        g, r = got[:, j], data[:, n + j]
        same = (np.isnan(g) & np.isnan(r)) | (np.isinf(g) & (g == r))
        err = np.where(same, 0.0, np.abs(g - r))
        err = np.where(np.isnan(err), np.inf, err)
        assert err.max() <= tol, (eng.output_names[j], float(err.max()),
                                  int(np.argmax(err)))
