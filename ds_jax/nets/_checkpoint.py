"""Pickle-free, atomic files for MLP parameters and training checkpoints.

Both formats are ``.npz`` archives (``numpy.savez``, read back with
``allow_pickle=False``) holding plain numeric arrays plus one ``uint8`` array,
``__ds_jax_header__``, the UTF-8 JSON header::

    {"format": "ds_jax.nets.mlp", "version": 1, "sizes": [4, 6, 1],
     "activation": "tanh", "dtype": "float32", "meta": {...}}

    {"format": "ds_jax.nets.checkpoint", "version": 1, "step": 1200, "meta": {...},
     "treedef": "PyTreeDef(...)", "leaves": [{"path": "[0].mu.layers[0].w",
     "shape": [4, 6], "dtype": "float32", "key_impl": null}, ...]}

Writes go to a temporary file in the target's directory, are flushed and fsync'ed, and
then ``os.replace``-d over the target, so a crash never leaves a half-written file under
the real name. Readers turn every way a file can be wrong (truncated, not a zip, a
foreign ``.npz``, another ds_jax format, a newer version, shapes that disagree with the
header or with ``like``) into a ``ValueError`` that names the file and the problem.
"""

from __future__ import annotations

import itertools
import json
import pathlib
import zipfile
from collections.abc import Mapping

import jax
import jax.numpy as jnp
import numpy as np

from .._util import atomic_write
from ._mlp import ACTIVATIONS, Dense, MLPParams, Normaliser, check_params

HEADER_KEY = "__ds_jax_header__"
MLP_FORMAT = "ds_jax.nets.mlp"
MLP_VERSION = 1
CHECKPOINT_FORMAT = "ds_jax.nets.checkpoint"
CHECKPOINT_VERSION = 1
FLOAT_DTYPES = ("float16", "float32", "float64")
MAX_HEADER_BYTES = 64 * 1024 * 1024  # refuse absurd headers instead of parsing them


# ----------------------------------------------------------------------------- helpers


def _json_meta(meta, what="meta") -> dict:
    if meta is None:
        return {}
    if not isinstance(meta, Mapping):
        raise TypeError(f"{what} must be a mapping of JSON-serialisable values or None, got "
                        f"{type(meta).__name__}")
    try:
        text = json.dumps(dict(meta))
    except (TypeError, ValueError) as e:
        raise TypeError(f"{what} must be JSON-serialisable (str/int/float/bool/None, lists "
                        f"and dicts of them): {e}") from None
    return json.loads(text)


def _atomic_savez(path, header: dict, arrays: dict) -> pathlib.Path:
    """Writes ``arrays`` plus the JSON ``header`` to ``path`` atomically."""
    path = pathlib.Path(path)
    if path.is_dir():
        raise ValueError(f"path {str(path)!r} is a directory; give a file name")
    parent = path.parent if str(path.parent) else pathlib.Path(".")
    if not parent.is_dir():
        raise FileNotFoundError(f"directory {str(parent)!r} does not exist")
    blob = np.frombuffer(json.dumps(header).encode("utf-8"), dtype=np.uint8)
    payload = {HEADER_KEY: blob, **arrays}
    atomic_write(path, lambda fh: np.savez(fh, **payload))
    return path


def _read_npz(path, fmt: str, max_version: int, loader_hint: str):
    """(header, arrays) of a ds_jax archive of format ``fmt``; ValueError otherwise."""
    path = pathlib.Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no such file: {str(path)!r}")
    if path.is_dir():
        raise ValueError(f"{str(path)!r} is a directory, not a {fmt} file")
    with open(path, "rb") as fh:
        magic = fh.read(4)
    if magic != b"PK\x03\x04":
        raise ValueError(f"{str(path)!r} is not a {fmt} file: not an .npz (zip) archive "
                         f"(starts with {magic!r}; empty, truncated or another format)")
    try:
        with np.load(path, allow_pickle=False) as z:
            names = list(z.files)
            if HEADER_KEY not in names:
                raise _Foreign(f"no {HEADER_KEY!r} entry (an .npz not written by ds_jax; "
                               f"entries: {names[:8]})")
            raw = z[HEADER_KEY]
            if raw.dtype != np.uint8 or raw.ndim != 1 or raw.size > MAX_HEADER_BYTES:
                raise _Foreign("its header entry is not a UTF-8 byte array")
            arrays = {k: z[k] for k in names if k != HEADER_KEY}
    except _Foreign as e:
        raise ValueError(f"{str(path)!r} is not a {fmt} file: {e}") from None
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError,
            RuntimeError) as e:  # RuntimeError: zipfile's unsupported-compression error
        raise ValueError(f"{str(path)!r} is not a readable {fmt} file (truncated or "
                         f"corrupt: {type(e).__name__}: {e})") from None
    try:
        header = json.loads(raw.tobytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"{str(path)!r}: the ds_jax header is not valid JSON ({e})") from None
    if not isinstance(header, dict) or "format" not in header or "version" not in header:
        raise ValueError(f"{str(path)!r}: the ds_jax header lacks 'format'/'version'")
    if header["format"] != fmt:
        raise ValueError(f"{str(path)!r} is a {header['format']!r} file, not {fmt!r}"
                         f"{loader_hint}")
    ver = header["version"]
    if not isinstance(ver, int) or isinstance(ver, bool) or ver < 1:
        raise ValueError(f"{str(path)!r}: invalid format version {ver!r}")
    if ver > max_version:
        raise ValueError(f"{str(path)!r} has {fmt} format version {ver}; this ds_jax reads "
                         f"versions <= {max_version} (written by a newer ds_jax?)")
    return header, arrays


class _Foreign(Exception):
    pass


# ---------------------------------------------------------------------- MLP parameters


def _layer_keys(k):
    return f"layer{k}_w", f"layer{k}_b"


def save_params(path, params: MLPParams, meta=None) -> pathlib.Path:
    """Writes MLP parameters to ``path`` (``.npz`` + JSON header, atomically, no pickle).

    Args:
        path: target file (written exactly as named; ``.npz`` is conventional).
        params: :class:`~ds_jax.nets.MLPParams`.
        meta: optional JSON-serialisable mapping stored in the header (e.g. training
            data description, losses).

    Returns:
        The path written.
    """
    check_params(params)
    meta = _json_meta(meta)
    leaves = jax.tree.leaves(params)
    dtype = np.result_type(*[np.asarray(a).dtype for a in leaves])
    if dtype.name not in FLOAT_DTYPES:
        raise ValueError(f"params must be float16/32/64 arrays, got dtype {dtype}")
    arrays = {}
    for k, layer in enumerate(params.layers):
        kw, kb = _layer_keys(k)
        arrays[kw] = np.asarray(layer.w, dtype)
        arrays[kb] = np.asarray(layer.b, dtype)
    for side, norm in (("x", params.x_norm), ("y", params.y_norm)):
        arrays[f"{side}_mean"] = np.asarray(norm.mean, dtype)
        arrays[f"{side}_scale"] = np.asarray(norm.scale, dtype)
    for name, a in arrays.items():
        if not np.isfinite(a).all():
            raise ValueError(f"params contain non-finite values (in {name}); refusing to "
                             "save a broken network")
    from .. import __version__

    header = {"format": MLP_FORMAT, "version": MLP_VERSION, "sizes": list(params.sizes),
              "activation": params.activation, "dtype": dtype.name,
              "ds_jax_version": __version__, "meta": meta}
    return _atomic_savez(path, header, arrays)


def load_params(path) -> tuple[MLPParams, dict]:
    """Reads MLP parameters written by :func:`save_params`.

    Returns:
        ``(params, meta)``: :class:`~ds_jax.nets.MLPParams` of numpy arrays in the stored
        dtype, and the header's ``meta`` dict.

    Raises:
        FileNotFoundError: ``path`` does not exist.
        ValueError: truncated/corrupt file, not a ds_jax MLP file, newer format version,
            or arrays that disagree with the header.
    """
    header, arrays = _read_npz(path, MLP_FORMAT, MLP_VERSION,
                               "; use ds_jax.nets.load_checkpoint for checkpoints")
    where = f"{str(path)!r}"
    try:
        sizes = [int(s) for s in header["sizes"]]
        activation, dtype = header["activation"], header["dtype"]
        meta = header.get("meta", {})
    except (KeyError, TypeError, ValueError) as e:
        raise ValueError(f"{where}: malformed MLP header ({type(e).__name__}: {e})") from None
    if len(sizes) < 2 or min(sizes) < 1:
        raise ValueError(f"{where}: header sizes {sizes} are not (n_in, ..., n_out)")
    if activation not in ACTIVATIONS:
        raise ValueError(f"{where}: unknown activation {activation!r} (known: "
                         f"{sorted(ACTIVATIONS)})")
    if dtype not in FLOAT_DTYPES:
        raise ValueError(f"{where}: unsupported dtype {dtype!r}")
    expected = {}
    for k, (n_in, n_out) in enumerate(itertools.pairwise(sizes)):
        kw, kb = _layer_keys(k)
        expected[kw], expected[kb] = (n_in, n_out), (n_out,)
    for side, n in (("x", sizes[0]), ("y", sizes[-1])):
        expected[f"{side}_mean"] = expected[f"{side}_scale"] = (n,)
    missing = sorted(set(expected) - set(arrays))
    extra = sorted(set(arrays) - set(expected))
    if missing or extra:
        raise ValueError(f"{where}: arrays do not match the header sizes {sizes} "
                         f"(missing {missing}, unexpected {extra})")
    for name, shape in expected.items():
        a = arrays[name]
        if a.shape != shape:
            raise ValueError(f"{where}: array {name} has shape {a.shape}, the header sizes "
                             f"{sizes} need {shape}")
        if a.dtype.name != dtype:
            raise ValueError(f"{where}: array {name} has dtype {a.dtype}, header says {dtype}")
        if not np.isfinite(a).all():
            raise ValueError(f"{where}: array {name} contains non-finite values")
    if np.any(arrays["x_scale"] == 0) or np.any(arrays["y_scale"] == 0):
        raise ValueError(f"{where}: a normaliser has zero scale")
    layers = tuple(Dense(arrays[_layer_keys(k)[0]], arrays[_layer_keys(k)[1]])
                   for k in range(len(sizes) - 1))
    params = MLPParams(layers, Normaliser(arrays["x_mean"], arrays["x_scale"]),
                       Normaliser(arrays["y_mean"], arrays["y_scale"]), activation)
    return params, meta


# ------------------------------------------------------------------------- checkpoints


def _is_key(leaf) -> bool:
    dt = getattr(leaf, "dtype", None)
    return dt is not None and jax.dtypes.issubdtype(dt, jax.dtypes.prng_key)


def save_checkpoint(path, pytree, step: int, meta=None) -> pathlib.Path:
    """Writes a pytree of arrays (e.g. ``(params, opt_state)`` with optax states) atomically.

    Leaves may be jax/numpy arrays, Python numbers or typed PRNG keys
    (``jax.random.key``); ``None`` and empty nodes (optax ``EmptyState``) hold no leaves.

    Args:
        path: target file.
        pytree: the training state.
        step: the training step (int >= 0), returned by :func:`load_checkpoint`.
        meta: optional JSON-serialisable mapping (config, losses so far, ...).

    Returns:
        The path written.
    """
    if isinstance(step, bool) or not isinstance(step, (int, np.integer)) or step < 0:
        raise TypeError(f"step must be an int >= 0, got {step!r}")
    meta = _json_meta(meta)
    flat, treedef = jax.tree_util.tree_flatten_with_path(pytree)
    arrays, leaves = {}, []
    for i, (kp, leaf) in enumerate(flat):
        name = jax.tree_util.keystr(kp)
        impl = None
        if _is_key(leaf):
            impl = str(jax.random.key_impl(leaf))
            arr = np.asarray(jax.random.key_data(leaf))
        else:
            try:
                arr = np.asarray(leaf)
            except Exception as e:  # noqa: BLE001 - any unconvertible leaf
                raise TypeError(f"checkpoint leaf {name} ({type(leaf).__name__}) is not an "
                                f"array: {e}") from None
            if arr.dtype == object or arr.dtype.kind not in "biufc":
                raise TypeError(f"checkpoint leaf {name} must be numeric, got "
                                f"{type(leaf).__name__} with dtype {arr.dtype}")
        arrays[f"leaf{i:05d}"] = arr
        leaves.append({"path": name, "shape": list(arr.shape), "dtype": arr.dtype.name,
                       "key_impl": impl})
    from .. import __version__

    header = {"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, "step": int(step),
              "meta": meta, "treedef": str(treedef), "leaves": leaves,
              "ds_jax_version": __version__}
    return _atomic_savez(path, header, arrays)


def load_checkpoint(path, like, *, cast: bool = False):
    """Reads a checkpoint written by :func:`save_checkpoint` into the structure of ``like``.

    Args:
        path: the checkpoint file.
        like: a pytree with the expected structure (e.g. a freshly initialised
            ``(params, opt_state)``); only its structure, shapes and dtypes are used.
        cast: if True, numeric leaves are cast to ``like``'s dtypes (e.g. a float32 run
            resumed under float64); by default a dtype difference is an error.

    Returns:
        ``(pytree, step, meta)``: leaves as jax arrays where ``like`` has jax arrays,
        numpy arrays where it has numpy arrays, Python numbers where it has numbers.

    Raises:
        ValueError: unreadable/foreign file, or leaves whose paths, shapes or dtypes do
            not match ``like``.
    """
    header, arrays = _read_npz(path, CHECKPOINT_FORMAT, CHECKPOINT_VERSION,
                               "; use ds_jax.nets.load_params for MLP parameter files")
    where = f"{str(path)!r}"
    try:
        step, meta, stored = int(header["step"]), header.get("meta", {}), header["leaves"]
        stored = [(str(s["path"]), tuple(int(d) for d in s["shape"]), str(s["dtype"]),
                   s.get("key_impl")) for s in stored]
    except (KeyError, TypeError, ValueError) as e:
        raise ValueError(f"{where}: malformed checkpoint header ({type(e).__name__}: "
                         f"{e})") from None
    flat, treedef = jax.tree_util.tree_flatten_with_path(like)
    paths = [jax.tree_util.keystr(kp) for kp, _ in flat]
    if len(stored) != len(flat) or [s[0] for s in stored] != paths:
        mine = [s[0] for s in stored]
        diff = next((i for i, (a, b) in enumerate(zip(mine, paths)) if a != b),
                    min(len(mine), len(paths)))
        raise ValueError(
            f"{where}: tree structure differs from `like`: the file has {len(mine)} leaves, "
            f"like has {len(paths)}; first difference at leaf {diff}: file "
            f"{mine[diff] if diff < len(mine) else '<none>'!s}, like "
            f"{paths[diff] if diff < len(paths) else '<none>'!s}")
    out = []
    for i, ((kp, ref), (name, shape, dtype, impl)) in enumerate(zip(flat, stored)):
        key = f"leaf{i:05d}"
        if key not in arrays:
            raise ValueError(f"{where}: array for leaf {name} is missing (corrupt file)")
        arr = arrays[key]
        if arr.shape != shape or arr.dtype.name != dtype:
            raise ValueError(f"{where}: leaf {name} is {arr.dtype}{list(arr.shape)} but the "
                             f"header says {dtype}{list(shape)} (corrupt file)")
        if _is_key(ref):
            if impl is None:
                raise ValueError(f"{where}: leaf {name} is a PRNG key in `like` but plain "
                                 "data in the file")
            key_arr = jax.random.wrap_key_data(jnp.asarray(arr), impl=impl)
            if key_arr.shape != ref.shape:
                raise ValueError(f"{where}: leaf {name} has key shape {key_arr.shape}, like "
                                 f"has {ref.shape}")
            out.append(key_arr)
            continue
        if impl is not None:
            raise ValueError(f"{where}: leaf {name} is a PRNG key in the file but not in "
                             "`like`")
        ref_arr = np.asarray(ref)
        if arr.shape != ref_arr.shape:
            raise ValueError(f"{where}: leaf {name} has shape {arr.shape} in the file, "
                             f"{ref_arr.shape} in like")
        if arr.dtype != ref_arr.dtype:
            if not cast:
                raise ValueError(f"{where}: leaf {name} has dtype {arr.dtype} in the file, "
                                 f"{ref_arr.dtype} in like (pass cast=True to convert)")
            arr = arr.astype(ref_arr.dtype)
        if isinstance(ref, jax.Array):
            out.append(jnp.asarray(arr, dtype=ref.dtype))
        elif isinstance(ref, np.ndarray):
            out.append(arr)
        elif isinstance(ref, (bool, int, float, complex)):
            out.append(type(ref)(arr.item()))
        else:  # numpy scalar or another array-like: numpy of the same dtype
            out.append(np.asarray(arr, dtype=ref_arr.dtype))
    return jax.tree_util.tree_unflatten(treedef, out), step, meta
