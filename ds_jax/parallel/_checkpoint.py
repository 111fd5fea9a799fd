"""Per-chunk, per-process checkpoints of a :func:`~ds_jax.parallel.batch_map` study.

A checkpoint directory holds::

    meta.proc-000.json                 study hash + chunk layout, one per process
    chunk-00003.proc-000.npz           the rows process 0 computed for chunk 3 (its shard)
    chunk-00003.proc-000.json          sidecar: study hash, layout, chunk, sha256 of the .npz

Every file is written to a temporary name in the same directory, flushed, fsync'ed and
``os.replace``-d into place, and the ``.json`` sidecar is written after its ``.npz``: a
chunk counts as finished for a process only when its sidecar exists and the ``.npz`` it
names has the recorded sha256. A crash mid-write therefore loses at most the chunk being
written, and a lost host loses only its own shard files (the next run recomputes the
chunks it is missing). Archives are read with ``allow_pickle=False``.

The *study hash* covers what decides the results: the function (module, qualified name
and what its closure holds, see :func:`_describe`), the static keyword arguments,
``in_axes``, the user's ``config``, ``pad_value``, the x64 flag and every input leaf
(tree structure, path, dtype, shape and bytes). It cannot see a change of the function's
code: put a code version in ``config`` when that matters. A
directory written for another study is refused with a ``ValueError``; so is one written
with another chunk layout (rows per chunk, devices, processes), since shard files are
tied to the devices that computed them.
"""

from __future__ import annotations

import hashlib
import json
import pathlib
import re
import warnings

import numpy as np

from .._util import atomic_write

FORMAT = "ds_jax.parallel.checkpoint"
VERSION = 1
_CHUNK_RE = re.compile(r"^chunk-(\d{5,})\.proc-(\d{3,})\.(npz|json)$")


_ADDRESS_RE = re.compile(r" at 0x[0-9a-fA-F]+")


def _describe(v, depth: int = 0) -> str:
    """A text that names ``v`` the same way in every process and every run.

    Functions are named by module and qualified name plus what their closure cells hold
    (two closures of one factory over different engines differ), partials and jitted
    functions by what they wrap, arrays by dtype, shape and a sha256 of their bytes, other
    values by ``repr`` with memory addresses removed.
    """
    import functools
    import types

    if depth > 6:
        return "…"
    d = depth + 1
    if isinstance(v, functools.partial):
        kw = ", ".join(f"{k}={_describe(x, d)}" for k, x in sorted(v.keywords.items()))
        args = ", ".join(_describe(x, d) for x in v.args)
        return f"partial({_describe(v.func, d)}, ({args}), {kw})"
    if isinstance(v, (list, tuple)):
        return f"{type(v).__name__}({', '.join(_describe(x, d) for x in v)})"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k!r}: {_describe(x, d)}" for k, x in
                               sorted(v.items(), key=lambda kv: repr(kv[0]))) + "}"
    if ((isinstance(v, np.ndarray) or type(v).__module__.startswith("jax"))
            and hasattr(v, "shape") and hasattr(v, "dtype") and not callable(v)):
        a = np.ascontiguousarray(np.asarray(v))
        return f"array({a.dtype.str}, {a.shape}, {hashlib.sha256(a.tobytes()).hexdigest()})"
    if callable(v):
        inner = getattr(v, "__wrapped__", None)
        if inner is not None and inner is not v:
            return f"wraps({_describe(inner, d)})"
        mod = getattr(v, "__module__", None) or type(v).__module__
        name = getattr(v, "__qualname__", None) or type(v).__qualname__
        text = f"{mod}.{name}"
        if isinstance(v, types.FunctionType) and v.__closure__:
            cells = []
            for c in v.__closure__:
                try:
                    cells.append(_describe(c.cell_contents, d))
                except ValueError:  # empty cell
                    cells.append("<empty>")
            text += f"[{', '.join(cells)}]"
        return text
    return _ADDRESS_RE.sub(" at 0x?", repr(v))


def _update_text(h, text: str):
    b = text.encode("utf-8")
    h.update(len(b).to_bytes(8, "little"))
    h.update(b)


def study_hash(fn, static_items, in_axes, config, pad_value, x64, leaves_by_arg,
               treedefs) -> str:
    """sha256 (hex) of everything that decides a study's results (see module docstring).

    Args:
        fn: the per-instance function.
        static_items: sorted ``(name, value)`` pairs of the static keyword arguments.
        in_axes: tuple of 0/None per positional argument.
        config: user-supplied JSON-serialisable description (or None).
        pad_value: the padding value (None = edge padding).
        x64: whether ``jax_enable_x64`` is on.
        leaves_by_arg: per argument, a list of ``(path, numpy array)``.
        treedefs: per argument, the pytree structure.
    """
    h = hashlib.sha256()
    _update_text(h, f"{FORMAT}/{VERSION}")
    _update_text(h, _describe(fn))
    _update_text(h, _describe(tuple(static_items)))
    _update_text(h, repr(tuple(in_axes)))
    _update_text(h, json.dumps(config, sort_keys=True, default=repr))
    _update_text(h, repr(pad_value))
    _update_text(h, f"x64={bool(x64)}")
    for i, (leaves, td) in enumerate(zip(leaves_by_arg, treedefs)):
        _update_text(h, f"arg{i}:{td}")
        for path, a in leaves:
            a = np.ascontiguousarray(a)
            _update_text(h, f"{path}:{a.dtype.str}:{a.shape}")
            h.update(memoryview(a).cast("B"))
    return h.hexdigest()


def _file_sha256(path: pathlib.Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


_atomic_write = atomic_write


def _write_json(path: pathlib.Path, obj):
    text = json.dumps(obj, indent=1, sort_keys=True).encode("utf-8")
    _atomic_write(path, lambda fh: fh.write(text))


def _read_json(path: pathlib.Path) -> dict:
    try:
        with open(path, encoding="utf-8") as fh:
            obj = json.load(fh)
    except (OSError, ValueError) as e:
        raise ValueError(f"checkpoint file {path} is unreadable ({e}); delete it or use "
                         "another checkpoint_dir") from None
    if not isinstance(obj, dict) or obj.get("format") != FORMAT:
        raise ValueError(f"{path} is not a ds_jax.parallel checkpoint (format "
                         f"{obj.get('format') if isinstance(obj, dict) else None!r}); use "
                         "another checkpoint_dir")
    if obj.get("version") != VERSION:
        raise ValueError(f"{path} has checkpoint version {obj.get('version')!r}, this ds_jax "
                         f"reads version {VERSION}")
    return obj


class CheckpointStore:
    """Static description of one study's checkpoint directory (nothing cached on self).

    Args:
        directory: the checkpoint directory (created if missing).
        study: the study hash (:func:`study_hash`).
        layout: dict with ``batch``, ``n_chunks``, ``chunk_rows``, ``n_devices``,
            ``n_processes`` and ``n_leaves``.
        process: this process's index.
    """

    def __init__(self, directory, study: str, layout: dict, process: int):
        self.directory = pathlib.Path(directory)
        self.study = study
        self.layout = dict(layout)
        self.process = int(process)

    # ----------------------------------------------------------------------- names
    def _stem(self, chunk: int) -> str:
        return f"chunk-{chunk:05d}.proc-{self.process:03d}"

    def npz_path(self, chunk: int) -> pathlib.Path:
        return self.directory / f"{self._stem(chunk)}.npz"

    def json_path(self, chunk: int) -> pathlib.Path:
        return self.directory / f"{self._stem(chunk)}.json"

    # ----------------------------------------------------------------------- open
    def open(self, resume: bool):
        """Validates or creates ``meta.json``.

        Raises:
            ValueError: the directory holds another study's checkpoint, a checkpoint of
                another chunk layout, stray chunk files without ``meta.json``, or (with
                ``resume=False``) any checkpoint at all.
        """
        d = self.directory
        if d.exists() and not d.is_dir():
            raise ValueError(f"checkpoint_dir {d} exists and is not a directory")
        d.mkdir(parents=True, exist_ok=True)
        meta_path = d / f"meta.proc-{self.process:03d}.json"
        if meta_path.exists():
            meta = _read_json(meta_path)
            if meta.get("study") != self.study:
                raise ValueError(
                    f"checkpoint_dir {d} holds a checkpoint of a different study (hash "
                    f"{str(meta.get('study'))[:12]}…, this study {self.study[:12]}…): the "
                    "function, its static arguments, config or inputs changed. Delete the "
                    "directory or choose another checkpoint_dir.")
            if meta.get("layout") != self.layout:
                raise ValueError(
                    f"checkpoint_dir {d} was written with chunk layout {meta.get('layout')}, "
                    f"this run uses {self.layout}; rerun with the same devices, processes "
                    "and chunk_size, or use another checkpoint_dir.")
            if not resume:
                raise ValueError(f"checkpoint_dir {d} already holds a checkpoint of this "
                                 "study; pass resume=True to continue it, or delete it")
            return
        strays = [p.name for p in d.iterdir() if (m := _CHUNK_RE.match(p.name))
                  and int(m.group(2)) == self.process]
        if strays:
            raise ValueError(f"checkpoint_dir {d} holds chunk files ({strays[0]}, …) but no "
                             f"{meta_path.name}: refusing to mix them with this study; delete "
                             "them or use another checkpoint_dir")
        _write_json(meta_path, {"format": FORMAT, "version": VERSION, "study": self.study,
                                "layout": self.layout})

    # ----------------------------------------------------------------------- chunks
    def finished(self, chunk: int) -> bool:
        """Whether this process's shard of ``chunk`` is on disk and intact."""
        side = self.json_path(chunk)
        if not side.exists():
            return False
        meta = _read_json(side)
        if meta.get("study") != self.study or meta.get("layout") != self.layout:
            raise ValueError(f"checkpoint file {side} belongs to a different study or chunk "
                             "layout than the directory's meta file; delete the directory or "
                             "use another checkpoint_dir")
        npz = self.npz_path(chunk)
        if not npz.exists() or _file_sha256(npz) != meta.get("sha256"):
            warnings.warn(f"checkpoint shard {npz} is missing or corrupt; recomputing chunk "
                          f"{chunk}", RuntimeWarning, stacklevel=3)
            return False
        return True

    def save(self, chunk: int, starts, leaves):
        """Writes this process's rows of ``chunk``.

        Args:
            chunk: chunk index.
            starts: (n_local_devices,) chunk-local first row of each local shard.
            leaves: list of (n_local_rows, ...) arrays, the output leaves' local rows in the
                order of ``starts``.
        """
        arrays = {f"leaf_{i:04d}": np.asarray(a) for i, a in enumerate(leaves)}
        arrays["starts"] = np.asarray(starts, np.int64)
        npz = self.npz_path(chunk)
        _atomic_write(npz, lambda fh: np.savez(fh, **arrays))
        _write_json(self.json_path(chunk), {
            "format": FORMAT, "version": VERSION, "study": self.study,
            "layout": self.layout, "chunk": int(chunk), "process": self.process,
            "sha256": _file_sha256(npz)})

    def load(self, chunk: int, starts, shapes):
        """Reads this process's rows of ``chunk``; ``shapes``/dtypes are checked.

        Args:
            chunk: chunk index.
            starts: the expected chunk-local start rows of the local shards.
            shapes: list of ``(shape, dtype)`` expected per leaf.

        Returns:
            list of arrays, one per leaf.
        """
        npz = self.npz_path(chunk)
        try:
            with np.load(npz, allow_pickle=False) as z:
                got_starts = z["starts"]
                leaves = [z[f"leaf_{i:04d}"] for i in range(len(shapes))]
        except (OSError, KeyError, ValueError) as e:
            raise ValueError(f"checkpoint shard {npz} is unreadable ({e}); delete it to "
                             "recompute its chunk") from None
        if not np.array_equal(got_starts, np.asarray(starts, np.int64)):
            raise ValueError(f"checkpoint shard {npz} holds rows starting at "
                             f"{got_starts.tolist()}, this process expects "
                             f"{list(starts)}: the device layout changed")
        for i, (a, (shape, dtype)) in enumerate(zip(leaves, shapes)):
            if a.shape != tuple(shape) or a.dtype != np.dtype(dtype):
                raise ValueError(f"checkpoint shard {npz} leaf {i} has {a.dtype}{a.shape}, "
                                 f"expected {np.dtype(dtype)}{tuple(shape)}")
        return leaves
