"""Executes every notebook in notebooks/ and fails on any cell error.

Each notebook runs in a fresh ``python3`` kernel (nbclient) with notebooks/ as its
working directory and a 120 s limit per cell. The kernel gets this process's environment
(so tests/conftest.py's XLA_FLAGS) plus ``DS_JAX_SHARED``, so the notebooks find the same
../shared/data as the tests (their data-dependent cells skip themselves when it is absent),
and the repository first on ``PYTHONPATH``, so they run this checkout's ``ds_jax``. The
notebooks of every system are expected (``EXPECTED``): a missing one fails.
Skips when nbformat / nbclient / ipykernel are not installed.
"""

from __future__ import annotations

import os
import pathlib
import time

import pytest

from tests.conftest import REPO, SHARED

NOTEBOOKS = sorted((REPO / "notebooks").glob("*.ipynb"))
CELL_TIMEOUT_S = 120

nbformat = pytest.importorskip("nbformat", reason="notebook tests need nbformat "
                               "(pip install nbformat nbclient ipykernel)")
nbclient = pytest.importorskip("nbclient", reason="notebook tests need nbclient "
                               "(pip install nbformat nbclient ipykernel)")
pytest.importorskip("ipykernel", reason="notebook tests need ipykernel for the python3 "
                    "kernel (pip install nbformat nbclient ipykernel)")


def _python3_kernel_available() -> bool:
    from jupyter_client.kernelspec import KernelSpecManager, NoSuchKernel

    try:
        KernelSpecManager().get_kernel_spec("python3")
    except NoSuchKernel:
        return False
    return True


#: One notebook per system (issue 7): fuzzy core, tank (+ distillation), fleet, DeepSpatial.
EXPECTED = ("01_fuzzy_engines_and_sweeps", "02_tank_prediction", "03_fleet_flight_and_sweeps",
            "04_deepspatial")


def test_notebooks_found():
    assert NOTEBOOKS, f"no notebooks in {REPO / 'notebooks'}"
    assert set(EXPECTED) <= {p.stem for p in NOTEBOOKS}


def test_notebooks_use_only_the_public_api():
    """No private module or name of ds_jax (``ds_jax._x``, ``ds_jax.pkg._x``, ``pkg._x``)."""
    import re

    private = re.compile(r"\bds_jax(\.\w+)*\._\w+|\b(fuzzy|tank|fleet|nets|spatial|edge|study)"
                         r"\._(?!_)\w+")
    for path in NOTEBOOKS:
        nb = nbformat.read(path, as_version=4)
        for cell in nb.cells:
            if cell.cell_type == "code":
                hits = [m.group(0) for m in private.finditer(cell.source)]
                assert not hits, f"{path.name} {cell.get('id')}: private names {hits}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs(path: pathlib.Path):
    if not _python3_kernel_available():
        pytest.skip("no 'python3' Jupyter kernel (pip install ipykernel)")
    nb = nbformat.read(path, as_version=4)
    # the committed notebooks carry no outputs (regenerate with notebooks/_make.py)
    stale = [c.get("id", i) for i, c in enumerate(nb.cells)
             if c.cell_type == "code" and (c.outputs or c.execution_count)]
    assert not stale, f"{path.name}: outputs not stripped in cells {stale}"
    env = dict(os.environ, DS_JAX_SHARED=str(SHARED))
    # the kernel imports ds_jax from this checkout (not from wherever it is installed)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO)] + [p for p in
                                                       env.get("PYTHONPATH", "").split(os.pathsep)
                                                       if p])
    env.pop("MPLBACKEND", None)  # the kernel's own inline backend draws the figures
    client = nbclient.NotebookClient(
        nb, timeout=CELL_TIMEOUT_S, kernel_name="python3", allow_errors=False,
        resources={"metadata": {"path": str(path.parent)}})
    t0 = time.perf_counter()
    client.execute(env=env)
    print(f"{path.name}: {time.perf_counter() - t0:.1f} s")
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs
              if o.output_type == "error"]
    assert not errors, f"{path.name}: {errors[0].ename}: {errors[0].evalue}"
