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


def tiny_spatial_settings(monkeypatch):
    """Shrinks the quick DeepSpatial study (two 2 s scenes at 96 × 72, a short office lap)
    through ``monkeypatch``: tests/spatial/test_study.py and tests/test_reproduce.py read
    the same tiny run (:func:`spatial_tiny_dir`)."""
    from ds_jax.spatial import study

    orig = study.settings

    def tiny(quick):
        cfg = orig(True)
        cfg.update(n_scenes=2, duration_s=2.0, width=96, height=72, office_laps=1,
                   office_fps=2.0, office_length=2.0, office_width=1.0, office_people=2,
                   odometry_frames=4)
        return cfg

    monkeypatch.setattr(study, "settings", tiny)


@pytest.fixture(scope="session")
def spatial_tiny_dir(tmp_path_factory):
    """A folder holding the tiny DeepSpatial study's cached parts (``spatial/*.json``),
    computed once per session (:func:`tiny_spatial_settings`)."""
    from ds_jax.spatial.study import spatial_study

    out = tmp_path_factory.mktemp("spatial_tiny")
    with pytest.MonkeyPatch.context() as m:
        tiny_spatial_settings(m)
        spatial_study(out, quick=True, progress=False)
    return out


#: Studies whose tiny report run starts from a session run above.
SHARED_RUNS = {"tank": "tank_quick_dir", "spatial": "spatial_tiny_dir"}


@pytest.fixture(scope="session")
def tiny_run(tmp_path_factory, request):
    """``tiny_run(name) -> (status, folder)``: one tiny ``reproduce.run`` of study ``name``
    (sizes from ``tests.test_reproduce.TINY``), run once per session: tests/test_reproduce.py
    and tests/test_report_notes.py read the same reports."""
    from ds_jax import reproduce
    from tests.test_reproduce import TINY

    done = {}

    def get(name):
        if name not in done:
            if name in SHARED_RUNS:
                out = request.getfixturevalue(SHARED_RUNS[name])
            else:
                out = tmp_path_factory.mktemp(f"reproduce_{name}")
            with pytest.MonkeyPatch.context() as m:
                TINY[name](m)
                rc = reproduce.run(out, quick=True, studies=reproduce.select(name),
                                   progress=False)
            done[name] = (rc, out)
        return done[name]

    return get


# --------------------------------------------------------------------------- parallel workers
# The suite runs on two pytest-xdist workers (pyproject addopts: -n 2 --dist loadgroup).
# Each test module stays on one worker, so its module fixtures (compiled flights, studies)
# are built once; the modules that read the session's shared study runs
# (tank_quick_dir, spatial_tiny_dir, tiny_run) form one group, so those runs are built once too.
SHARED_GROUPS = {"tests/test_reproduce.py": "studies", "tests/tank/test_study.py": "studies",
                 "tests/spatial/test_study.py": "studies", "tests/test_report_notes.py": "studies",
                 "tests/test_scripts.py": "studies"}


def pytest_collection_modifyitems(config, items):
    if not config.pluginmanager.hasplugin("xdist"):
        return
    for item in items:
        module = item.nodeid.split("::")[0]
        item.add_marker(pytest.mark.xdist_group(SHARED_GROUPS.get(module, module)))


# --------------------------------------------------------------------------- XLA memory maps
# Every compiled XLA:CPU program holds a few memory mappings; the whole suite compiles
# thousands of programs in one process, and past the kernel's vm.max_map_count (65,530 by
# default) LLVM's allocator fails and the process dies with a segmentation fault inside a
# later compile. Between test modules, once the process holds more than MAP_SHARE of that
# limit, the compiled programs are dropped (jax.clear_caches()); tests that share compiled
# functions do so within a module, so this costs a few recompiles, not behaviour.
MAP_SHARE = 0.4
_MAPS = {"max": 0, "clears": 0}


def _map_count() -> int:
    try:
        with open("/proc/self/maps", "rb") as fh:
            return sum(1 for _ in fh)
    except OSError:  # not Linux
        return 0


def _map_limit() -> int:
    try:
        return int(pathlib.Path("/proc/sys/vm/max_map_count").read_text())
    except (OSError, ValueError):
        return 0


@pytest.fixture(scope="module", autouse=True)
def _bounded_memory_maps():
    yield
    n = _map_count()
    _MAPS["max"] = max(_MAPS["max"], n)
    limit = _map_limit()
    if limit and n > MAP_SHARE * limit:
        import gc

        jax.clear_caches()
        gc.collect()
        _MAPS["clears"] += 1


def pytest_terminal_summary(terminalreporter):
    if _MAPS["max"]:
        terminalreporter.write_line(
            f"memory maps: at most {_MAPS['max']} between modules (limit {_map_limit()}); "
            f"compiled programs dropped {_MAPS['clears']} time(s)")
