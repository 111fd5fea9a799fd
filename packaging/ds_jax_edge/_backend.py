"""PEP 517 backend of ``ds_jax_edge``: a wheel of the edge runtime, from the ds_jax tree.

Standard library only, so ``pip wheel ./packaging/ds_jax_edge`` needs no network and no
build dependency. The wheel holds :data:`RUNTIME_FILES` (the modules ``ds_jax.edge``'s
runtime imports, as the package ``ds_jax``) and the console script ``ds-jax-edge``. tests/edge/test_edge_venv.py installs it into a
virtual environment holding only numpy and onnxruntime and checks that nothing else is
imported; tests/edge/test_edge_cli.py runs ``vermin`` over these files (minimum 3.8).

Only ``build_wheel`` is provided (no sdist: the wheel is built from a checkout).
"""

import base64
import hashlib
import pathlib
import re
import zipfile

ROOT = pathlib.Path(__file__).resolve().parents[2]
NAME = "ds_jax_edge"
REQUIRES_PYTHON = ">=3.8"
REQUIRES = ["numpy>=1.23"]  # tested: 1.23.5 and 2.4.6
EXTRAS = {"cpu": ["onnxruntime>=1.13"], "gpu": ["onnxruntime-gpu>=1.13"]}  # opset 17
RUNTIME_FILES = (
    "ds_jax/__init__.py",
    "ds_jax/_util.py",
    "ds_jax/edge/__init__.py",
    "ds_jax/edge/__main__.py",
    "ds_jax/edge/_files.py",
    "ds_jax/edge/_png.py",
    "ds_jax/edge/_replay.py",
    "ds_jax/edge/_runtime.py",
    "ds_jax/edge/_spatial.py",
    "ds_jax/spatial/__init__.py",
    "ds_jax/spatial/_darknet.py",
    "ds_jax/spatial/_detector.py",
    "ds_jax/spatial/coco.names",
)
"""The files of the edge runtime, relative to the repository root."""


def version() -> str:
    text = (ROOT / "ds_jax" / "__init__.py").read_text(encoding="utf-8")
    m = re.search(r'^__version__ = "([^"]+)"', text, re.MULTILINE)
    if m is None:
        raise RuntimeError("no __version__ in ds_jax/__init__.py")
    return m.group(1)


def _metadata(ver: str) -> str:
    lines = ["Metadata-Version: 2.1", f"Name: {NAME}", f"Version: {ver}",
             ("Summary: ds_jax's on-device runtime: exported fuzzy controllers, nets and "
              "the DeepSpatial pipeline on numpy + onnxruntime (no JAX)"),
             "License: MIT", f"Requires-Python: {REQUIRES_PYTHON}"]
    lines += [f"Requires-Dist: {r}" for r in REQUIRES]
    for extra, reqs in EXTRAS.items():
        lines.append(f"Provides-Extra: {extra}")
        lines += [f'Requires-Dist: {r}; extra == "{extra}"' for r in reqs]
    return "\n".join(lines) + "\n"


def _record_line(arc: str, data: bytes) -> str:
    digest = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()
    return f"{arc},sha256={digest},{len(data)}"


def wheel_contents(ver: str) -> dict:
    """Archive name -> bytes of the wheel (RECORD last)."""
    files = {}
    for rel in RUNTIME_FILES:
        files[rel] = (ROOT / rel).read_bytes()
    info = f"{NAME}-{ver}.dist-info"
    files[f"{info}/METADATA"] = _metadata(ver).encode()
    files[f"{info}/WHEEL"] = (b"Wheel-Version: 1.0\nGenerator: ds_jax_edge _backend\n"
                              b"Root-Is-Purelib: true\nTag: py3-none-any\n")
    files[f"{info}/entry_points.txt"] = (b"[console_scripts]\n"
                                         b"ds-jax-edge = ds_jax.edge.__main__:main\n")
    files[f"{info}/top_level.txt"] = b"ds_jax\n"
    record = [_record_line(a, d) for a, d in files.items()] + [f"{info}/RECORD,,"]
    files[f"{info}/RECORD"] = ("\n".join(record) + "\n").encode()
    return files


def build_wheel(wheel_directory, config_settings=None, metadata_directory=None):
    ver = version()
    name = f"{NAME}-{ver}-py3-none-any.whl"
    out = pathlib.Path(wheel_directory) / name
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zf:
        for arc, data in wheel_contents(ver).items():
            info = zipfile.ZipInfo(arc, date_time=(2020, 1, 1, 0, 0, 0))
            info.external_attr = 0o644 << 16
            info.compress_type = zipfile.ZIP_DEFLATED
            zf.writestr(info, data)
    return name


def get_requires_for_build_wheel(config_settings=None):
    return []
