"""Files the edge CLI reads and writes: input/output tables (CSV, NPY) and TUM RGB-D lists.

numpy and the standard library only.

Tables: ``.npy`` holds an (N, n) array; ``.csv`` holds rows of numbers separated by commas
(or whitespace), optionally under a header line of column names, ``#`` lines skipped. A
header lets the columns come in any order: they are matched to the model's inputs by
name.

TUM RGB-D folders (Sturm et al. 2012), as ``ds-jax spatial run`` reads them
(:func:`ds_jax.spatial.open_tum_rgbd`): ``rgb.txt`` and ``depth.txt`` with lines
``timestamp filename`` (``#`` comments; a repeated timestamp keeps its first line),
colour and depth paired one-to-one by nearest timestamp at most 0.02 s apart (greedy from
the smallest difference, ties to the lower indices), depth PNG 16-bit with 5000 units per
metre. tests/edge/test_edge_cli.py checks the pairs against ``open_tum_rgbd``.
"""

from __future__ import annotations

import math
import pathlib
import re

import numpy as np

from .._util import atomic_text, atomic_write

TUM_DEPTH_SCALE = 5000.0  # units per metre
ASSOCIATE_MAX_DIFFERENCE = 0.02  # s
_SPLIT = re.compile(r"[,\s]+")


# ----------------------------------------------------------------------------- tables


def _number(s: str) -> float:
    return float(s)  # accepts nan, inf


def read_table(path, names) -> np.ndarray:
    """Reads an input table for a model whose inputs are ``names``.

    Args:
        path: ``.npy`` (N, n) or (n,) numbers, or ``.csv`` (optional header of names).
        names: the model's input names, in column order.

    Returns:
        float64 (N, len(names)), columns in the model's order.

    Raises:
        FileNotFoundError: no such file. ValueError: unreadable file, a header that does
        not name the inputs, rows of the wrong length, or text that is not a number.
    """
    path = pathlib.Path(path)
    if not path.is_file():
        raise FileNotFoundError(2, "no such input file", str(path))
    names = list(names)
    if path.suffix.lower() == ".npy":
        try:
            arr = np.load(path, allow_pickle=False)
        except (ValueError, OSError, EOFError) as e:
            raise ValueError(f"{path}: not a readable .npy file ({e})") from None
        if arr.dtype.kind not in "biuf":
            raise ValueError(f"{path}: expected numbers, got dtype {arr.dtype}")
        arr = np.atleast_2d(arr.astype(np.float64))
        if arr.ndim != 2 or arr.shape[1] != len(names):
            raise ValueError(f"{path}: expected shape (N, {len(names)}) for inputs {names}, "
                             f"got {arr.shape}")
        return arr
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not a text CSV file (not UTF-8)") from None
    rows, order = [], None
    for k, line in enumerate(lines, 1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        cells = [c for c in _SPLIT.split(s) if c]
        if order is None and not rows:
            try:
                [_number(c) for c in cells]
            except ValueError:  # a header line
                missing = [n for n in names if n not in cells]
                if missing or len(set(cells)) != len(cells):
                    raise ValueError(f"{path}:{k}: header {cells} must name each input "
                                     f"{names} once (missing {missing})") from None
                order = [cells.index(n) for n in names]
                width = len(cells)
                continue
        want = width if order is not None else len(names)
        if len(cells) != want:
            raise ValueError(f"{path}:{k}: expected {want} values, got {len(cells)}")
        try:
            vals = [_number(c) for c in cells]
        except ValueError:
            raise ValueError(f"{path}:{k}: not a row of numbers: {s!r}") from None
        rows.append(vals if order is None else [vals[i] for i in order])
    return np.asarray(rows, np.float64).reshape(-1, len(names))


def write_table(path, y, names) -> pathlib.Path:
    """Writes outputs ``y`` (N, n) as ``.npy`` or ``.csv`` (header of ``names``; ``nan``
    where a fuzzy output fired no rule), atomically."""
    path = pathlib.Path(path)
    y = np.asarray(y)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".npy":
        atomic_write(path, lambda fh: np.save(fh, y))
    else:
        atomic_text(path, ",".join(names) + "\n" + "".join(
            ",".join(repr(float(v)) for v in row) + "\n" for row in y))
    return path


# ----------------------------------------------------------------------- TUM folders


def read_tum_list(path):
    """``rgb.txt``/``depth.txt`` -> (timestamps (N,) float64 s, file names)."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise FileNotFoundError(2, "no such file", str(path))
    stamps, files, seen = [], [], set()
    for k, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(),
                             1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts = _SPLIT.split(s)
        if len(parts) < 2:
            raise ValueError(f"{path}:{k}: expected 'timestamp filename', got {s!r}")
        try:
            t = float(parts[0])
        except ValueError:
            raise ValueError(f"{path}:{k}: timestamp {parts[0]!r} is not a number") from None
        if not math.isfinite(t):
            raise ValueError(f"{path}:{k}: timestamp must be finite, got {parts[0]!r}")
        if t not in seen:
            seen.add(t)
            stamps.append(t)
            files.append(parts[1])
    return np.asarray(stamps, np.float64), files


def associate(a, b, max_difference: float = ASSOCIATE_MAX_DIFFERENCE):
    """One-to-one nearest-time pairs of two timestamp lists -> (idx_a, idx_b), by ``a``."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    diff = np.abs(a[:, None] - b[None, :])
    ia, ib = np.nonzero(diff <= max_difference)
    order = np.lexsort((ib, ia, diff[ia, ib]))
    used_a, used_b, pairs = set(), set(), []
    for i, j in zip(ia[order].tolist(), ib[order].tolist()):
        if i not in used_a and j not in used_b:
            used_a.add(i)
            used_b.add(j)
            pairs.append((i, j))
    pairs.sort()
    return (np.array([p[0] for p in pairs], int), np.array([p[1] for p in pairs], int))


def tum_frames(folder, max_difference: float = ASSOCIATE_MAX_DIFFERENCE):
    """The frames of a TUM RGB-D folder: a list of (timestamp s, rgb path, depth path),
    the colour image's timestamp, in time order.

    Raises:
        FileNotFoundError: folder, list or a listed image missing. ValueError: malformed
        lists or no pair within ``max_difference``.
    """
    folder = pathlib.Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(2, "no such RGB-D folder", str(folder))
    t_rgb, f_rgb = read_tum_list(folder / "rgb.txt")
    t_dep, f_dep = read_tum_list(folder / "depth.txt")
    ia, ib = associate(t_rgb, t_dep, max_difference)
    if ia.size == 0:
        raise ValueError(f"{folder}: no colour/depth pair within {max_difference} s "
                         f"({len(t_rgb)} colour, {len(t_dep)} depth entries)")
    frames = [(float(t_rgb[i]), folder / f_rgb[i], folder / f_dep[j]) for i, j in zip(ia, ib)]
    for _, rp, dp in frames:
        for p in (rp, dp):
            if not p.is_file():
                raise FileNotFoundError(2, "image listed but missing", str(p))
    return sorted(frames, key=lambda f: f[0])
