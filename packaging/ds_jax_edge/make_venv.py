"""Builds a virtual environment holding only numpy, onnxruntime and ds_jax_edge.

The robot's install, reproduced on a workstation (used by tests/edge/test_edge_venv.py
and benchmarks/edge_bench.py)::

    python packaging/ds_jax_edge/make_venv.py /tmp/edge-venv
    /tmp/edge-venv/bin/python -m ds_jax.edge providers

numpy and onnxruntime come from wheels of this interpreter's installed versions in a
wheelhouse (``DS_JAX_WHEELHOUSE``, default ``~/.cache/ds_jax/wheelhouse``), downloaded
there once by ``pip download`` and installed ``--no-index --no-deps``; ds_jax_edge is the
wheel :mod:`_backend` builds from this checkout. Standard library only (plus pip).
"""

import importlib.util
import os
import pathlib
import subprocess
import sys
import tempfile

HERE = pathlib.Path(__file__).resolve().parent


class Unavailable(RuntimeError):
    """The wheels cannot be had (offline and not in the wheelhouse)."""


def wheelhouse() -> pathlib.Path:
    """The folder holding numpy and onnxruntime wheels of this interpreter's versions."""
    from importlib.metadata import version

    house = pathlib.Path(os.environ.get("DS_JAX_WHEELHOUSE",
                                        pathlib.Path.home() / ".cache" / "ds_jax" / "wheelhouse"))
    want = [f"{n}=={version(n)}" for n in ("numpy", "onnxruntime")]
    missing = [w for w in want if not list(house.glob(w.replace("==", "-") + "-*.whl"))]
    if missing:
        house.mkdir(parents=True, exist_ok=True)
        try:
            r = subprocess.run([sys.executable, "-m", "pip", "download", "--no-deps",
                                "--only-binary=:all:", "-q", "-d", str(house), *missing],
                               capture_output=True, text=True, timeout=240, check=False)
        except subprocess.TimeoutExpired:
            raise Unavailable(f"pip download of {missing} timed out (offline?)") from None
        if r.returncode != 0:
            raise Unavailable(f"cannot get wheels {missing} (offline?): "
                              f"{r.stderr.strip()[-300:]}")
    return house


def build_wheel(dest) -> pathlib.Path:
    """The ds_jax_edge wheel of this checkout, written to ``dest``."""
    spec = importlib.util.spec_from_file_location("ds_jax_edge_backend", HERE / "_backend.py")
    backend = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(backend)
    dest = pathlib.Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    return dest / backend.build_wheel(str(dest))


def make_venv(dest) -> pathlib.Path:
    """Creates the venv at ``dest``; returns its python.

    Raises:
        Unavailable: the numpy/onnxruntime wheels cannot be had.
        RuntimeError: venv creation or pip failed (its output in the message).
    """
    dest = pathlib.Path(dest)
    from importlib.metadata import version

    pip = tuple(int(v) for v in version("pip").split(".")[:2] if v.isdigit())
    if pip < (22, 3):
        raise Unavailable(f"pip >= 22.3 is needed (pip install --python), this is {pip}")
    house = wheelhouse()
    with tempfile.TemporaryDirectory() as tmp:
        whl = build_wheel(tmp)
        subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(dest)], check=True,
                       timeout=120)
        py = dest / "bin" / "python"
        r = subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "-q",
                            "--no-index", "--no-deps", "--find-links", str(house), "numpy",
                            "onnxruntime", str(whl)],
                           capture_output=True, text=True, timeout=240, check=False)
    if r.returncode != 0:
        raise RuntimeError(f"pip install into {dest} failed: {r.stderr[-2000:]}")
    return py


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: python packaging/ds_jax_edge/make_venv.py DEST")
    print(make_venv(sys.argv[1]))
