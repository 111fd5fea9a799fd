"""Test configuration shared by the whole suite.

float64 is on for parity with fuzzylite references; rank promotion raises so silent
broadcasting bugs surface. Tests that need ../shared/data skip when it is absent.
"""

import os
import pathlib

# XLA's CPU backend optimisations cost most of the suite's compile time and change
# results only at rounding level (checked: reproduce grids agree to 3e-14); tests run
# hundreds of small compiles, so they use level 0. Benchmarks never set this.
os.environ.setdefault("XLA_FLAGS", "--xla_backend_optimization_level=0")

import jax
import pytest

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")

REPO = pathlib.Path(__file__).resolve().parents[1]
SHARED = pathlib.Path(os.environ.get("DS_JAX_SHARED", REPO.parent / "shared"))
DATA = SHARED / "data"


def data_path(*parts) -> pathlib.Path:
    """Path under ../shared/data, or skip the test with the reason."""
    p = DATA.joinpath(*parts)
    if not p.exists():
        pytest.skip(f"external test data not found: {p} (set DS_JAX_SHARED or provide "
                    "../shared/data)")
    return p


@pytest.fixture(scope="session")
def tank_quick_dir(tmp_path_factory):
    """A folder holding the quick ch.3 study's cached parts (``tank/*.json``), computed once
    per session: tests/tank/test_study.py and tests/test_reproduce.py read the same run
    (the study takes minutes on 2 cores)."""
    from ds_jax.tank.study import tank_study

    out = tmp_path_factory.mktemp("tank_quick")
    tank_study(out, quick=True, progress=False)
    return out
