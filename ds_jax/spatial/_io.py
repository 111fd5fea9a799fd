"""RGB-D stream input and trajectory files for DeepSpatial (thesis ch.5-6).

The thesis reads its RGB-D stream live from a RealSense D435i through ROS (ch.6 §II-A) and
its egomotion from a T265 tracking camera (ch.6 §II-B.1). Here the same data come from
folders and text files in two public layouts:

TUM RGB-D (Sturm et al. 2012, https://cvg.cit.tum.de/data/datasets/rgbd-dataset/file_formats)
    ``rgb.txt`` and ``depth.txt``: lines ``timestamp filename`` (``#`` starts a comment);
    colour PNG 8-bit, depth PNG 16-bit with 5000 units per metre, 0 = no depth. Colour and
    depth are paired by nearest timestamp (:func:`associate`, the greedy one-to-one rule of
    TUM's ``associate.py``, at most ``max_difference`` = 0.02 s apart). A
    ``groundtruth.txt`` beside them is read as the ground-truth trajectory.
Redwood / Open3D test data
    ``color/*.jpg|png`` and ``depth/*.png`` (16-bit, millimetres) paired by file stem;
    ``trajectory.log`` (Redwood ``.log``: a line ``i i i+1`` then the 4x4 camera-to-world
    matrix) is read as the ground truth. The layout has no timestamps: frame ``i`` gets
    ``i / frame_rate`` (30 Hz by default, the rate of the ICL-NUIM/Redwood renderings).

Trajectories are :class:`Trajectory` (timestamps + 4x4 camera-to-world poses); files in TUM
format ``timestamp tx ty tz qx qy qz qw`` (Hamilton quaternion, scalar last) and Redwood
``.log`` are read and written here. Everything in this module is host-side numpy/OpenCV:
it only feeds the JAX code.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import pathlib
import re
from collections.abc import Iterator, Sequence
from typing import NamedTuple

import numpy as np

from .._util import atomic_text

PathLike = str | os.PathLike

TUM_DEPTH_SCALE = 5000.0  # depth PNG units per metre (TUM RGB-D)
REDWOOD_DEPTH_SCALE = 1000.0  # depth PNG units per metre (Redwood / Open3D: millimetres)
REDWOOD_FRAME_RATE = 30.0  # Hz, assumed: the Redwood layout stores no timestamps
ASSOCIATE_MAX_DIFFERENCE = 0.02  # s, TUM associate.py default
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
_ROT_TOL = 1e-5  # |RᵀR - I| accepted for poses read from files (4-6 decimal quaternions)
_INT64_MAX = 2**63 - 1


class DataWarning(UserWarning):
    """A reader kept going past questionable rows (each reader warns once per file, with a
    count): rows of an already seen TUM timestamp dropped, MOT boxes of zero or negative
    size kept (they never match under the IoU distance)."""


@contextlib.contextmanager
def data_warnings_as_lines(stream=None):
    """Within the block, each :class:`DataWarning` is printed at once as one line
    ``warning: ...`` on ``stream`` (default ``sys.stderr``) instead of Python's two-line
    format (the CLIs use it); other warnings are shown as usual."""
    import sys
    import warnings

    with warnings.catch_warnings():
        shown = warnings.showwarning
        warnings.simplefilter("always", DataWarning)

        def show(message, category, filename, lineno, file=None, line=None):
            if issubclass(category, DataWarning):
                print(f"warning: {' '.join(str(message).split())}", file=stream or sys.stderr)
            else:
                shown(message, category, filename, lineno, file, line)

        warnings.showwarning = show
        yield


def _is_file(path: pathlib.Path) -> bool:
    """``path.is_file()`` that answers False for names the OS rejects (too long, NUL)."""
    try:
        return path.is_file()
    except (OSError, ValueError):
        return False


def _require_file(path: PathLike, what: str) -> pathlib.Path:
    """The path of an existing regular file, else FileNotFoundError (missing) or
    ValueError (a directory, device or unusable name), naming the path."""
    p = pathlib.Path(path)
    if _is_file(p):
        return p
    try:
        exists = p.exists()
    except (OSError, ValueError):
        exists = False
    if exists:
        raise ValueError(f"{p}: not a regular file (a directory or device); expected a "
                         f"{what}")
    raise FileNotFoundError(2, f"no such {what}", str(p))


def _read_lines(path: pathlib.Path) -> list[str]:
    """The file's lines, decoded as UTF-8 (undecodable bytes become U+FFFD)."""
    try:
        return path.read_bytes().decode("utf-8", errors="replace").splitlines()
    except OSError as e:
        raise ValueError(f"{path}: cannot be read ({e.strerror or e})") from None


def _warn_dropped(path, n_dup: int, first_line: int, what: str) -> None:
    if n_dup:
        import warnings

        warnings.warn(f"{path}: {n_dup} {what} with an already seen timestamp dropped (the "
                      f"first on line {first_line}); the earliest row of each timestamp is "
                      "kept", DataWarning, stacklevel=3)


# ------------------------------------------------------------------------ intrinsics


class Intrinsics(NamedTuple):
    """Pinhole camera intrinsics (pixels) of a colour image of ``width`` x ``height``.

    ``distortion`` holds the OpenCV radial-tangential coefficients ``(k1, k2, p1, p2, k3)``
    for reference only: nothing in ds_jax undistorts (the TUM fr1/fr2 images are
    distorted as published; the fr3 and Redwood images are not).

    Example:
        >>> float(Intrinsics.preset("tum_fr3").matrix[0, 0])
        535.4
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int = 640
    height: int = 480
    distortion: tuple = (0.0, 0.0, 0.0, 0.0, 0.0)

    @property
    def matrix(self) -> np.ndarray:
        """The 3x3 camera matrix K (float64)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @classmethod
    def preset(cls, name: str) -> Intrinsics:
        """A named preset: ``"redwood"``, ``"primesense"``, ``"tum_fr1"``, ``"tum_fr2"``,
        ``"tum_fr3"`` (see :data:`INTRINSICS_PRESETS`)."""
        key = str(name).lower().replace("-", "_")
        if key not in INTRINSICS_PRESETS:
            raise ValueError(f"unknown intrinsics preset {name!r}; expected one of "
                             f"{sorted(INTRINSICS_PRESETS)}")
        return INTRINSICS_PRESETS[key]

    def check(self, name: str = "intrinsics") -> Intrinsics:
        """Raises ValueError unless focal lengths are positive and sizes positive ints."""
        vals = (self.fx, self.fy, self.cx, self.cy)
        if not all(isinstance(v, (int, float, np.floating, np.integer)) and math.isfinite(v)
                   for v in vals):
            raise ValueError(f"{name}: fx, fy, cx, cy must be finite numbers, got {vals}")
        if self.fx <= 0 or self.fy <= 0:
            raise ValueError(f"{name}: focal lengths must be > 0, got fx={self.fx} "
                             f"fy={self.fy}")
        for k in ("width", "height"):
            v = getattr(self, k)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 1:
                raise ValueError(f"{name}: {k} must be a positive int, got {v!r}")
        if len(tuple(self.distortion)) != 5:
            raise ValueError(f"{name}: distortion must have 5 coefficients (k1 k2 p1 p2 k3)")
        return self


# PrimeSense/Kinect defaults of OpenNI and ROS (also the Redwood renderings' camera).
# TUM values from the dataset's file-formats page (calibrated colour cameras; fr3 images
# are published undistorted, so its distortion is zero).
INTRINSICS_PRESETS: dict[str, Intrinsics] = {
    "redwood": Intrinsics(525.0, 525.0, 319.5, 239.5),
    "primesense": Intrinsics(525.0, 525.0, 319.5, 239.5),
    "tum_fr1": Intrinsics(517.306408, 516.469215, 318.643040, 255.313989, 640, 480,
                          (0.262383, -0.953104, -0.005358, 0.002628, 1.163314)),
    "tum_fr2": Intrinsics(520.908620, 521.007327, 325.141442, 249.701764, 640, 480,
                          (0.231222, -0.784899, -0.003257, -0.000105, 0.917205)),
    "tum_fr3": Intrinsics(535.4, 539.2, 320.1, 247.6),
}


# ---------------------------------------------------------------------------- frames


class Frame(NamedTuple):
    """One registered RGB-D frame."""

    rgb: np.ndarray  # (H, W, 3) uint8, RGB channel order
    depth: np.ndarray  # (H, W) float32 metres; 0 or NaN = no depth
    timestamp: float  # seconds


def check_frame(frame, name: str = "frame") -> Frame:
    """Validates a :class:`Frame` (types, shapes, matching sizes, depth >= 0)."""
    if not isinstance(frame, Frame):
        raise TypeError(f"{name}: expected a ds_jax.spatial Frame, got {type(frame).__name__}")
    rgb, depth = frame.rgb, frame.depth
    if not isinstance(rgb, np.ndarray) or rgb.dtype != np.uint8 or rgb.ndim != 3 \
            or rgb.shape[2] != 3:
        raise ValueError(f"{name}.rgb: expected a (H, W, 3) uint8 array, got "
                         f"{getattr(rgb, 'shape', None)} {getattr(rgb, 'dtype', type(rgb))}")
    if not isinstance(depth, np.ndarray) or depth.dtype != np.float32 or depth.ndim != 2:
        raise ValueError(f"{name}.depth: expected a (H, W) float32 array of metres, got "
                         f"{getattr(depth, 'shape', None)} "
                         f"{getattr(depth, 'dtype', type(depth))}")
    if depth.shape != rgb.shape[:2]:
        raise ValueError(f"{name}: depth is {depth.shape[1]}x{depth.shape[0]} but rgb is "
                         f"{rgb.shape[1]}x{rgb.shape[0]} (width x height)")
    if np.any(depth < 0) or np.any(np.isinf(depth)):
        raise ValueError(f"{name}.depth: depths must be >= 0 and finite (0 or NaN = invalid)")
    t = frame.timestamp
    if not isinstance(t, (int, float, np.floating, np.integer)) or not math.isfinite(t):
        raise ValueError(f"{name}.timestamp: expected a finite number of seconds, got {t!r}")
    return frame


def read_frame(rgb_path: PathLike, depth_path: PathLike, depth_scale: float,
               timestamp: float = 0.0) -> Frame:
    """Reads one colour image and one 16-bit depth PNG into a :class:`Frame`.

    Args:
        rgb_path: 8-bit colour image (PNG/JPEG; grey images are expanded to 3 channels).
        depth_path: single-channel uint16 PNG, ``depth_scale`` units per metre, 0 = invalid.
        depth_scale: units per metre (5000 TUM, 1000 Redwood).
        timestamp: seconds.

    Raises:
        FileNotFoundError: a file is missing. ValueError: unreadable image, depth not
        single-channel uint16, or the two images differ in size.
    """
    import cv2

    if not (isinstance(depth_scale, (int, float)) and math.isfinite(depth_scale)
            and depth_scale > 0):
        raise ValueError(f"depth_scale: expected a positive number of units per metre, "
                         f"got {depth_scale!r}")
    rgb_path = _require_file(rgb_path, "image file")
    depth_path = _require_file(depth_path, "image file")
    bgr = cv2.imread(str(rgb_path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError(f"{rgb_path}: not a readable image (unknown format?)")
    raw = cv2.imread(str(depth_path), cv2.IMREAD_UNCHANGED)
    if raw is None:
        raise ValueError(f"{depth_path}: not a readable image (unknown format?)")
    if raw.dtype != np.uint16 or raw.ndim != 2:
        raise ValueError(f"{depth_path}: expected a single-channel 16-bit depth PNG, got "
                         f"{raw.dtype} with shape {raw.shape} (unknown depth format)")
    if raw.shape != bgr.shape[:2]:
        raise ValueError(f"size mismatch: depth {depth_path} is {raw.shape[1]}x{raw.shape[0]}"
                         f" but colour {rgb_path} is {bgr.shape[1]}x{bgr.shape[0]}")
    rgb = np.ascontiguousarray(bgr[:, :, ::-1])
    depth = (raw.astype(np.float32) / np.float32(depth_scale)).astype(np.float32)
    return Frame(rgb=rgb, depth=depth, timestamp=float(timestamp))


# ------------------------------------------------------------------------- TUM lists


def read_tum_list(path: PathLike) -> tuple[np.ndarray, list[str]]:
    """Reads a TUM ``rgb.txt``/``depth.txt``: ``timestamp filename`` per line.

    Blank lines and lines starting with ``#`` are skipped; extra columns are ignored.
    A line whose timestamp is already on an earlier line is dropped (the first is kept, as
    the nearest-time association would pick it), with one :class:`DataWarning` per file
    giving the count and the first such line.

    Returns:
        timestamps: (N,) float64 seconds, in file order. filenames: N relative paths.

    Raises:
        FileNotFoundError: no such file. ValueError: a line that is not ``timestamp
        filename`` or a non-finite timestamp (file, line and value named).
    """
    path = _require_file(path, "file")
    stamps, names = [], []
    seen: set[float] = set()
    n_dup, first_dup = 0, 0
    for k, line in enumerate(_read_lines(path), 1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts = re.split(r"[,\s]+", s)
        if len(parts) < 2:
            raise ValueError(f"{path}:{k}: expected 'timestamp filename', got {s!r}")
        try:
            t = float(parts[0])
        except ValueError:
            raise ValueError(f"{path}:{k}: timestamp {parts[0]!r} is not a number") from None
        if not math.isfinite(t):
            raise ValueError(f"{path}:{k}: timestamp must be finite, got {parts[0]!r}")
        if t in seen:
            n_dup += 1
            first_dup = first_dup or k
            continue
        seen.add(t)
        stamps.append(t)
        names.append(parts[1])
    _warn_dropped(path, n_dup, first_dup, "line(s)")
    return np.asarray(stamps, dtype=np.float64), names


def associate(stamps_a, stamps_b, max_difference: float = ASSOCIATE_MAX_DIFFERENCE,
              offset: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """One-to-one association of two timestamp lists by nearest time (TUM ``associate.py``).

    Every pair with ``|a - (b + offset)| <= max_difference`` is a candidate; candidates are
    taken greedily from the smallest difference up (ties: lower index in ``a``, then in
    ``b``), skipping any whose ``a`` or ``b`` is already used. (TUM's script uses a strict
    ``<``; the two differ only on exact equality.)

    Args:
        stamps_a: (N,) seconds. stamps_b: (M,) seconds. max_difference: seconds (>= 0).
        offset: seconds added to ``stamps_b``.

    Returns:
        idx_a, idx_b: (K,) int arrays of matched indices, sorted by ``stamps_a``.
    """
    a = np.asarray(stamps_a, dtype=np.float64).reshape(-1)
    b = np.asarray(stamps_b, dtype=np.float64).reshape(-1) + float(offset)
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise ValueError("associate: timestamps must be finite")
    if not (math.isfinite(max_difference) and max_difference >= 0):
        raise ValueError(f"max_difference: expected a number >= 0 seconds, got "
                         f"{max_difference!r}")
    if a.size == 0 or b.size == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    order_b = np.argsort(b, kind="stable")
    bs = b[order_b]
    lo = np.searchsorted(bs, a - max_difference, side="left")
    hi = np.searchsorted(bs, a + max_difference, side="right")
    counts = hi - lo
    ia = np.repeat(np.arange(a.size), counts)
    first = np.repeat(np.cumsum(counts) - counts, counts)  # position of each group's start
    ib_sorted = np.repeat(lo, counts) + (np.arange(ia.size) - first)
    ib = order_b[ib_sorted]
    diff = np.abs(a[ia] - b[ib])
    keep = diff <= max_difference
    ia, ib, diff = ia[keep], ib[keep], diff[keep]
    order = np.lexsort((ib, ia, diff))
    used_a = np.zeros(a.size, dtype=bool)
    used_b = np.zeros(b.size, dtype=bool)
    out_a, out_b = [], []
    for i, j in zip(ia[order].tolist(), ib[order].tolist()):
        if not used_a[i] and not used_b[j]:
            used_a[i] = used_b[j] = True
            out_a.append(i)
            out_b.append(j)
    out_a = np.asarray(out_a, dtype=np.int64)
    out_b = np.asarray(out_b, dtype=np.int64)
    srt = np.lexsort((out_a, a[out_a])) if out_a.size else np.zeros(0, dtype=np.int64)
    return out_a[srt], out_b[srt]


# ---------------------------------------------------------------------- trajectories


class Trajectory(NamedTuple):
    """Timestamped camera poses (camera-to-world, metres)."""

    timestamps: np.ndarray  # (N,) float64 seconds
    poses: np.ndarray  # (N, 4, 4) float64 camera-to-world


def quaternion_to_matrix(q) -> np.ndarray:
    """Rotation matrices from Hamilton quaternions ``(qx, qy, qz, qw)`` (scalar last).

    The quaternions are normalised first (TUM files store 4-6 decimals).

    Args:
        q: (..., 4). Returns: (..., 3, 3) float64.
    """
    q = np.asarray(q, dtype=np.float64)
    if q.shape[-1:] != (4,):
        raise ValueError(f"q: expected shape (..., 4) (qx, qy, qz, qw), got {q.shape}")
    if not np.all(np.isfinite(q)):
        raise ValueError("q: quaternions must be finite and non-zero")
    m = np.max(np.abs(q), axis=-1, keepdims=True)  # scale first: no overflow / underflow
    qs = q / np.where(m > 0, m, 1.0)
    n = m * np.linalg.norm(qs, axis=-1, keepdims=True)
    if np.any(n < 1e-12):
        raise ValueError("q: quaternions must be finite and non-zero")
    x, y, z, w = np.moveaxis(qs / np.linalg.norm(qs, axis=-1, keepdims=True), -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def matrix_to_quaternion(R) -> np.ndarray:
    """Hamilton quaternions ``(qx, qy, qz, qw)`` with ``qw >= 0`` from rotation matrices.

    Shepperd's method (the largest of ``qw², qx², qy², qz²`` picks the branch), so it is
    exact to rounding everywhere including 180° rotations.

    Args:
        R: (..., 3, 3) proper rotations. Returns: (..., 4) unit quaternions.
    """
    R = np.asarray(R, dtype=np.float64)
    if R.shape[-2:] != (3, 3):
        raise ValueError(f"R: expected shape (..., 3, 3), got {R.shape}")
    if not np.all(np.isfinite(R)):
        raise ValueError("R: rotation matrices must be finite")
    m = R.reshape(-1, 3, 3)
    out = np.empty((m.shape[0], 4))
    for k, r in enumerate(m):
        tr = r[0, 0] + r[1, 1] + r[2, 2]
        cand = np.array([tr, r[0, 0], r[1, 1], r[2, 2]])
        i = int(np.argmax(cand))
        if i == 0:
            w = 0.5 * math.sqrt(max(1.0 + tr, 0.0))
            q = [(r[2, 1] - r[1, 2]) / (4 * w), (r[0, 2] - r[2, 0]) / (4 * w),
                 (r[1, 0] - r[0, 1]) / (4 * w), w]
        elif i == 1:
            x = 0.5 * math.sqrt(max(1.0 + r[0, 0] - r[1, 1] - r[2, 2], 0.0))
            q = [x, (r[0, 1] + r[1, 0]) / (4 * x), (r[0, 2] + r[2, 0]) / (4 * x),
                 (r[2, 1] - r[1, 2]) / (4 * x)]
        elif i == 2:
            y = 0.5 * math.sqrt(max(1.0 - r[0, 0] + r[1, 1] - r[2, 2], 0.0))
            q = [(r[0, 1] + r[1, 0]) / (4 * y), y, (r[1, 2] + r[2, 1]) / (4 * y),
                 (r[0, 2] - r[2, 0]) / (4 * y)]
        else:
            z = 0.5 * math.sqrt(max(1.0 - r[0, 0] - r[1, 1] + r[2, 2], 0.0))
            q = [(r[0, 2] + r[2, 0]) / (4 * z), (r[1, 2] + r[2, 1]) / (4 * z), z,
                 (r[1, 0] - r[0, 1]) / (4 * z)]
        q = np.asarray(q)
        q /= np.linalg.norm(q)
        out[k] = -q if q[3] < 0 else q
    return out.reshape(R.shape[:-2] + (4,))


def pose_matrix(t, q) -> np.ndarray:
    """4x4 poses from translations ``t`` (..., 3) and quaternions ``q`` (..., 4) xyzw."""
    t = np.asarray(t, dtype=np.float64)
    R = quaternion_to_matrix(q)
    if t.shape[-1:] != (3,) or t.shape[:-1] != R.shape[:-2]:
        raise ValueError(f"t: expected shape {R.shape[:-2] + (3,)}, got {t.shape}")
    T = np.zeros(R.shape[:-2] + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def check_poses(poses, name: str = "poses", tol: float = _ROT_TOL) -> np.ndarray:
    """Validates (N, 4, 4) rigid transforms; returns them as float64."""
    P = np.asarray(poses, dtype=np.float64)
    if P.ndim != 3 or P.shape[1:] != (4, 4):
        raise ValueError(f"{name}: expected shape (N, 4, 4), got {P.shape}")
    if not np.all(np.isfinite(P)):
        raise ValueError(f"{name}: poses must be finite")
    if np.max(np.abs(P[:, 3, :] - np.array([0.0, 0.0, 0.0, 1.0])), initial=0.0) > 1e-9:
        raise ValueError(f"{name}: last row of every pose must be [0, 0, 0, 1]")
    R = P[:, :3, :3]
    err = np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)[None])
    if err.size and err.max() > tol:
        k = int(np.argmax(err.reshape(len(P), -1).max(axis=1)))
        raise ValueError(f"{name}[{k}]: rotation block is not orthonormal "
                         f"(|RᵀR - I| = {err[k].max():.2e} > {tol:g})")
    if R.size and np.min(np.linalg.det(R)) <= 0:
        raise ValueError(f"{name}: rotation blocks must have determinant +1")
    return P


def read_tum_trajectory(path: PathLike) -> Trajectory:
    """Reads a TUM trajectory file ``timestamp tx ty tz qx qy qz qw`` (``#`` comments).

    Separators may be spaces, tabs or commas. Quaternions are normalised. A row whose
    timestamp is already on an earlier row is dropped (the first is kept: evo's nearest-stamp
    association picks the first of equal stamps too, so results against the longer
    trajectory are unchanged, and a duplicated pose is no longer counted twice), with one
    :class:`DataWarning` per file giving the count and the first such line (TUM's own
    ``fr2/desk`` ground truth has one).

    Raises:
        FileNotFoundError; ValueError naming the line for a malformed row, a zero
        quaternion (norm < 1e-12), or no poses.
    """
    path = _require_file(path, "trajectory file")
    rows = []
    seen: set[float] = set()
    n_dup, first_dup = 0, 0
    for k, line in enumerate(_read_lines(path), 1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts = [p for p in re.split(r"[,\s]+", s) if p]
        if len(parts) != 8:
            raise ValueError(f"{path}:{k}: expected 8 values 'timestamp tx ty tz qx qy qz "
                             f"qw', got {len(parts)}")
        try:
            vals = [float(p) for p in parts]
        except ValueError:
            raise ValueError(f"{path}:{k}: not a row of numbers: {s!r}") from None
        if not all(math.isfinite(v) for v in vals):
            raise ValueError(f"{path}:{k}: values must be finite: {s!r}")
        qmax = max(abs(v) for v in vals[4:])
        if qmax == 0 or qmax * math.sqrt(sum((v / qmax) ** 2 for v in vals[4:])) < 1e-12:
            raise ValueError(f"{path}:{k}: zero quaternion")
        if vals[0] in seen:
            n_dup += 1
            first_dup = first_dup or k
            continue
        seen.add(vals[0])
        rows.append(vals)
    if not rows:
        raise ValueError(f"{path}: no poses (expected lines 'timestamp tx ty tz qx qy qz qw')")
    _warn_dropped(path, n_dup, first_dup, "pose row(s)")
    a = np.asarray(rows, dtype=np.float64)
    return Trajectory(timestamps=a[:, 0].copy(), poses=pose_matrix(a[:, 1:4], a[:, 4:8]))


def write_tum_trajectory(path: PathLike, trajectory: Trajectory) -> pathlib.Path:
    """Writes ``trajectory`` as a TUM file (full float precision, one header comment)."""
    ts, P = _check_trajectory(trajectory, "trajectory")
    q = matrix_to_quaternion(P[:, :3, :3])
    path = pathlib.Path(path)
    lines = ["# timestamp tx ty tz qx qy qz qw"]
    for t, T, qq in zip(ts, P, q):
        lines.append(" ".join(repr(float(v)) for v in (t, *T[:3, 3], *qq)))
    atomic_text(path, "\n".join(lines) + "\n")
    return path


def read_redwood_log(path: PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Reads a Redwood ``.log`` trajectory: blocks of a metadata line (3 ints, ``i i i+1``
    for a camera trajectory) and 4 rows of the 4x4 camera-to-world matrix.

    Returns:
        meta: (N, 3) int64. poses: (N, 4, 4) float64.

    Raises:
        FileNotFoundError: no such file. ValueError: not blocks of 5 lines, a metadata line
        that is not 3 int64 integers, a matrix row that is not 4 numbers, or a matrix that is
        not a finite rigid transform (line or block named).
    """
    path = _require_file(path, ".log file")
    lines = [(k, ln.strip()) for k, ln in enumerate(_read_lines(path), 1) if ln.strip()]
    if not lines or len(lines) % 5:
        raise ValueError(f"{path}: expected blocks of 5 lines (metadata + 4 matrix rows), "
                         f"got {len(lines)} non-empty lines")
    meta, poses = [], []
    for b in range(0, len(lines), 5):
        k, head = lines[b]
        parts = head.split()
        try:
            m = [int(p) for p in parts]
        except ValueError:
            m = []
        if len(m) != 3:
            raise ValueError(f"{path}:{k}: expected a metadata line of 3 integers, got "
                             f"{head!r}")
        if max(abs(v) for v in m) > _INT64_MAX:
            raise ValueError(f"{path}:{k}: metadata integers must fit in int64 (|v| < 2**63),"
                             f" got {head!r}")
        rows = []
        for k2, row in lines[b + 1:b + 5]:
            try:
                r = [float(p) for p in row.split()]
            except ValueError:
                r = []
            if len(r) != 4:
                raise ValueError(f"{path}:{k2}: expected 4 numbers of a matrix row, got "
                                 f"{row!r}")
            rows.append(r)
        meta.append(m)
        poses.append(rows)
    P = check_poses(np.asarray(poses), f"{path}")
    return np.asarray(meta, dtype=np.int64), P


def write_redwood_log(path: PathLike, poses, meta=None) -> pathlib.Path:
    """Writes (N, 4, 4) poses as a Redwood ``.log`` (metadata ``i i i+1`` by default)."""
    P = check_poses(poses, "poses")
    if meta is None:
        meta = np.stack([np.arange(len(P)), np.arange(len(P)), np.arange(len(P)) + 1], 1)
    meta = np.asarray(meta)
    if meta.shape != (len(P), 3) or not np.issubdtype(meta.dtype, np.integer):
        raise ValueError(f"meta: expected ({len(P)}, 3) integers, got {meta.shape} "
                         f"{meta.dtype}")
    out = []
    for m, T in zip(meta, P):
        out.append(" ".join(str(int(v)) for v in m))
        out.extend(" ".join(repr(float(v)) for v in row) for row in T)
    path = pathlib.Path(path)
    atomic_text(path, "\n".join(out) + "\n")
    return path


def _check_trajectory(trajectory, name: str) -> tuple[np.ndarray, np.ndarray]:
    if not isinstance(trajectory, Trajectory):
        raise TypeError(f"{name}: expected a Trajectory, got {type(trajectory).__name__}")
    ts = np.asarray(trajectory.timestamps, dtype=np.float64)
    P = check_poses(trajectory.poses, f"{name}.poses")
    if ts.shape != (len(P),) or not np.all(np.isfinite(ts)):
        raise ValueError(f"{name}.timestamps: expected ({len(P)},) finite seconds, got "
                         f"{ts.shape}")
    return ts, P


# ------------------------------------------------------------------------- sequences


@dataclasses.dataclass(frozen=True, eq=False)
class RGBDSequence(Sequence[Frame]):
    """A lazily read RGB-D sequence: indexing or iterating reads the images from disk.

    Holds only the (static) file lists; make one with :func:`open_tum_rgbd`,
    :func:`open_redwood` or :func:`open_rgbd`.
    """

    rgb_paths: tuple  # N pathlib.Path
    depth_paths: tuple  # N pathlib.Path
    timestamps: np.ndarray  # (N,) float64 seconds (the colour image's for TUM)
    depth_scale: float  # depth units per metre
    layout: str  # "tum" or "redwood"
    groundtruth: Trajectory | None = None  # camera-to-world poses, if the folder has them

    def __len__(self) -> int:
        return len(self.rgb_paths)

    def __getitem__(self, i):
        if isinstance(i, slice):
            idx = range(*i.indices(len(self)))
            return [self[j] for j in idx]
        n = len(self)
        if not isinstance(i, (int, np.integer)):
            raise TypeError(f"index: expected an int or slice, got {type(i).__name__}")
        if i < -n or i >= n:
            raise IndexError(f"frame index {i} out of range for {n} frames")
        i = int(i) % n
        return read_frame(self.rgb_paths[i], self.depth_paths[i], self.depth_scale,
                          float(self.timestamps[i]))

    def __iter__(self) -> Iterator[Frame]:
        for i in range(len(self)):
            yield self[i]


def _require_dir(folder: PathLike) -> pathlib.Path:
    folder = pathlib.Path(folder)
    try:
        ok = folder.is_dir()
    except (OSError, ValueError):
        ok = False
    if not ok:
        raise FileNotFoundError(2, "no such RGB-D folder", str(folder))
    return folder


def _require_files(paths, what: str):
    missing = [str(p) for p in paths if not _is_file(p)]
    if missing:
        more = f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""
        raise FileNotFoundError(2, f"{what} listed but missing{more}", missing[0])


def open_tum_rgbd(folder: PathLike, max_difference: float = ASSOCIATE_MAX_DIFFERENCE,
                  depth_scale: float = TUM_DEPTH_SCALE) -> RGBDSequence:
    """Opens a TUM RGB-D folder (``rgb.txt``, ``depth.txt``, optional ``groundtruth.txt``).

    Colour and depth images are associated one-to-one by nearest timestamp within
    ``max_difference`` seconds (:func:`associate`); frame timestamps are the colour ones.

    Raises:
        FileNotFoundError: folder, list or a listed image missing. ValueError: malformed
        lists or no colour/depth pair within ``max_difference``.
    """
    folder = _require_dir(folder)
    t_rgb, f_rgb = read_tum_list(folder / "rgb.txt")
    t_dep, f_dep = read_tum_list(folder / "depth.txt")
    ia, ib = associate(t_rgb, t_dep, max_difference)
    if ia.size == 0:
        raise ValueError(f"{folder}: no colour/depth pair within {max_difference} s "
                         f"({len(t_rgb)} colour, {len(t_dep)} depth entries)")
    rgb = tuple(folder / f_rgb[i] for i in ia)
    dep = tuple(folder / f_dep[j] for j in ib)
    _require_files(rgb, "colour image")
    _require_files(dep, "depth image")
    gt_path = folder / "groundtruth.txt"
    gt = read_tum_trajectory(gt_path) if _is_file(gt_path) else None
    return RGBDSequence(rgb, dep, t_rgb[ia].copy(), float(depth_scale), "tum", gt)


def open_redwood(folder: PathLike, depth_scale: float = REDWOOD_DEPTH_SCALE,
                 frame_rate: float = REDWOOD_FRAME_RATE) -> RGBDSequence:
    """Opens a Redwood/Open3D RGB-D folder (``color/``, ``depth/``, optional
    ``trajectory.log``). Images pair by file stem; frame ``i`` (in stem order) gets
    timestamp ``i / frame_rate``.

    Raises:
        FileNotFoundError: folder or sub-folder missing. ValueError: no images, stems that
        do not pair up, or a ``trajectory.log`` with a different number of poses.
    """
    folder = _require_dir(folder)
    if not (isinstance(frame_rate, (int, float)) and math.isfinite(frame_rate)
            and frame_rate > 0):
        raise ValueError(f"frame_rate: expected a positive number of Hz, got {frame_rate!r}")
    cdir, ddir = folder / "color", folder / "depth"
    for d in (cdir, ddir):
        if not d.is_dir():
            raise FileNotFoundError(2, "Redwood layout needs color/ and depth/ folders",
                                    str(d))
    col = {p.stem: p for p in sorted(cdir.iterdir()) if p.suffix.lower() in IMAGE_SUFFIXES}
    dep = {p.stem: p for p in sorted(ddir.iterdir()) if p.suffix.lower() == ".png"}
    if not col or not dep:
        raise ValueError(f"{folder}: no images (expected color/*.jpg|png and depth/*.png)")
    if set(col) != set(dep):
        only_c = sorted(set(col) - set(dep))[:3]
        only_d = sorted(set(dep) - set(col))[:3]
        raise ValueError(f"{folder}: colour and depth file names do not pair up "
                         f"(colour only: {only_c}, depth only: {only_d})")
    stems = sorted(col)
    ts = np.arange(len(stems), dtype=np.float64) / float(frame_rate)
    gt = None
    log = folder / "trajectory.log"
    if _is_file(log):
        _, P = read_redwood_log(log)
        if len(P) != len(stems):
            raise ValueError(f"{log}: {len(P)} poses for {len(stems)} frames")
        gt = Trajectory(ts.copy(), P)
    return RGBDSequence(tuple(col[s] for s in stems), tuple(dep[s] for s in stems), ts,
                        float(depth_scale), "redwood", gt)


def open_rgbd(folder: PathLike, layout: str = "auto", **kwargs) -> RGBDSequence:
    """Opens an RGB-D folder; ``layout`` ``"auto"`` picks ``"tum"`` when ``rgb.txt`` and
    ``depth.txt`` exist, ``"redwood"`` when ``color/`` and ``depth/`` exist."""
    folder = _require_dir(folder)
    if layout == "auto":
        if _is_file(folder / "rgb.txt") and _is_file(folder / "depth.txt"):
            layout = "tum"
        elif (folder / "color").is_dir() and (folder / "depth").is_dir():
            layout = "redwood"
        else:
            raise ValueError(f"{folder}: unknown RGB-D folder layout (expected rgb.txt + "
                             "depth.txt (TUM) or color/ + depth/ (Redwood))")
    if layout == "tum":
        return open_tum_rgbd(folder, **kwargs)
    if layout == "redwood":
        return open_redwood(folder, **kwargs)
    raise ValueError(f"layout: expected 'auto', 'tum' or 'redwood', got {layout!r}")
