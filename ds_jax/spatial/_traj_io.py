"""Trajectory files in the KITTI and EuRoC layouts, and one reader for all three formats.

KITTI odometry pose files (Geiger et al. 2012)
    one pose per line, the first three rows of the 4x4 camera-to-world matrix, row-major,
    12 numbers separated by blanks. No timestamps: pose ``i`` gets ``i`` as its stamp
    (frame index), so two KITTI files are paired pose by pose; like evo, the two files of
    one evaluation must then hold the same number of poses.
EuRoC MAV (Burri et al. 2016)
    ``state_groundtruth_estimate0/data.csv``: comma-separated, ``#`` header, columns
    ``timestamp [ns], p_x, p_y, p_z [m], q_w, q_x, q_y, q_z`` then velocities and biases
    (ignored). Estimates written in the same layout (at least those 8 columns) read alike.
    Stamps are nanoseconds, divided by 1e9 as evo does; the quaternion is scalar FIRST.
TUM RGB-D
    ``timestamp tx ty tz qx qy qz qw`` (scalar last), read by :func:`read_tum_trajectory`.

The KITTI and EuRoC readers stream the file: memory is 8 bytes per number kept (about
100 bytes per pose) whatever the file holds, and a line longer than ``MAX_LINE_BYTES`` is
refused. A malformed row raises ``ValueError`` naming file and line; a stamp already seen
in the file drops the row with one :class:`DataWarning` per file (the TUM reader's rule).
"""

from __future__ import annotations

import array
import math
import re

import numpy as np

from ._io import (
    PathLike,
    Trajectory,
    _require_file,
    _warn_dropped,
    check_poses,
    pose_matrix,
    read_tum_trajectory,
)

TRAJECTORY_FORMATS = ("tum", "kitti", "euroc")
MAX_LINE_BYTES = 1 << 16  # a trajectory row is < 1 KiB; longer lines are not trajectories
NS_STAMP = 1e12  # a first column at least this large is nanoseconds (EuRoC), not seconds
_SPLIT = re.compile(r"[,\s]+")


def _data_lines(path):
    """Yields ``(line number, stripped text)`` of the non-blank, non-comment lines, one at a
    time (bounded memory); undecodable bytes become U+FFFD."""
    try:
        with open(path, "rb") as fh:
            k = 0
            while raw := fh.readline(MAX_LINE_BYTES + 1):
                k += 1
                if len(raw) > MAX_LINE_BYTES:
                    raise ValueError(f"{path}:{k}: line longer than {MAX_LINE_BYTES} bytes; "
                                     "not a trajectory file")
                s = raw.decode("utf-8", errors="replace").strip()
                if k == 1:
                    s = s.removeprefix("\ufeff").strip()  # a UTF-8 byte-order mark
                if s and not s.startswith("#"):
                    yield k, s
    except OSError as e:
        raise ValueError(f"{path}: cannot be read ({e.strerror or e})") from None


def _numbers(path, k: int, s: str, parts: list[str]) -> list[float]:
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        raise ValueError(f"{path}:{k}: not a row of numbers: {s[:200]!r}") from None
    if not all(math.isfinite(v) for v in vals):
        raise ValueError(f"{path}:{k}: values must be finite: {s[:200]!r}")
    return vals


def read_kitti_trajectory(path: PathLike) -> Trajectory:
    """Reads a KITTI pose file (12 numbers a line: the 3x4 top of each pose matrix).

    Args:
        path: the file; ``#`` lines and blank lines are skipped.

    Returns:
        :class:`Trajectory` with ``timestamps = 0, 1, ..., N-1`` (frame indices: the format
        has none) and the (N, 4, 4) poses as written (not re-orthonormalised, as evo).

    Raises:
        FileNotFoundError; ValueError naming the line for a row without 12 finite numbers
        or whose rotation block is not a rotation (|RᵀR - I| > 1e-5 or det <= 0), or for a
        file without poses.
    """
    path = _require_file(path, "KITTI pose file")
    vals, lines = array.array("d"), array.array("q")
    for k, s in _data_lines(path):
        parts = s.split()
        if len(parts) != 12:
            raise ValueError(f"{path}:{k}: expected 12 values (the 3x4 pose matrix, row-major), "
                             f"got {len(parts)}")
        vals.extend(_numbers(path, k, s, parts))
        lines.append(k)
    if not lines:
        raise ValueError(f"{path}: no poses (expected lines of 12 numbers, the 3x4 pose "
                         "matrix)")
    n = len(lines)
    P = np.zeros((n, 4, 4))
    P[:, :3, :] = np.frombuffer(vals, dtype=np.float64).reshape(n, 3, 4)
    P[:, 3, 3] = 1.0
    _check_rows(path, P, lines)
    return Trajectory(np.arange(n, dtype=np.float64), P)


def _check_rows(path, P, lines) -> None:
    """check_poses with the error naming the file line of the offending pose."""
    try:
        check_poses(P, "poses")
    except ValueError as e:
        m = re.match(r"poses\[(\d+)\]: (.*)", str(e))
        if m:
            raise ValueError(f"{path}:{lines[int(m.group(1))]}: {m.group(2)}") from None
        R = P[:, :3, :3]
        k = int(np.argmin(np.linalg.det(R)))
        raise ValueError(f"{path}:{lines[k]}: rotation block has determinant "
                         f"{np.linalg.det(R[k]):.3g}, expected +1") from None


def read_euroc_trajectory(path: PathLike) -> Trajectory:
    """Reads an EuRoC MAV ground-truth ``data.csv`` (or an estimate in its first 8 columns).

    Args:
        path: comma-separated ``t[ns], px, py, pz, qw, qx, qy, qz[, ...]``; ``#`` lines skipped.

    Returns:
        :class:`Trajectory`: stamps in seconds (``t / 1e9``), camera/body-to-world poses;
        quaternions normalised.

    Raises:
        FileNotFoundError; ValueError naming the line for a row with fewer than 8 numbers,
        a number of columns that changes, a non-finite value or a zero quaternion, or for a
        file without poses.
    """
    path = _require_file(path, "EuRoC trajectory file")
    vals = array.array("d")
    seen: set[float] = set()
    n_cols, n_dup, first_dup = 0, 0, 0
    for k, s in _data_lines(path):
        parts = [p.strip() for p in s.split(",")]
        if parts[-1] == "":
            parts.pop()  # a trailing comma
        if len(parts) < 8:
            raise ValueError(f"{path}:{k}: expected at least 8 comma-separated values "
                             f"'timestamp[ns],px,py,pz,qw,qx,qy,qz', got {len(parts)}")
        if n_cols and len(parts) != n_cols:
            raise ValueError(f"{path}:{k}: {len(parts)} columns, but the first row has "
                             f"{n_cols}")
        n_cols = len(parts)
        row = _numbers(path, k, s, parts[:8])
        if max(abs(v) for v in row[4:8]) < 1e-12:
            raise ValueError(f"{path}:{k}: zero quaternion")
        t = row[0] / 1e9
        if t in seen:
            n_dup += 1
            first_dup = first_dup or k
            continue
        seen.add(t)
        row[0] = t
        vals.extend(row)
    if not vals:
        raise ValueError(f"{path}: no poses (expected lines 'timestamp[ns],px,py,pz,qw,qx,qy,qz')")
    _warn_dropped(path, n_dup, first_dup, "pose row(s)")
    a = np.frombuffer(vals, dtype=np.float64).reshape(-1, 8)
    wxyz = a[:, 4:8]
    return Trajectory(a[:, 0].copy(), pose_matrix(a[:, 1:4], np.roll(wxyz, -1, axis=1)))


def detect_trajectory_format(path: PathLike) -> str:
    """Tells ``"tum"``, ``"kitti"`` or ``"euroc"`` from the first data line of a file.

    12 numbers: KITTI. Comma-separated with more than 8 values, or with 8 whose first is
    at least 1e12 (nanoseconds): EuRoC. 8 values: TUM. (An 8-column comma file with
    stamps in seconds is read as TUM, scalar-last; pass the format when it is not.)

    Raises:
        FileNotFoundError; ValueError naming the line when no rule fits or the file holds
        no data line.
    """
    path = _require_file(path, "trajectory file")
    for k, s in _data_lines(path):
        parts = [p for p in _SPLIT.split(s) if p]
        if len(parts) == 12 and "," not in s:
            return "kitti"
        if "," in s and len(parts) >= 8:
            if len(parts) > 8:
                return "euroc"
            try:
                return "euroc" if abs(float(parts[0])) >= NS_STAMP else "tum"
            except ValueError:
                pass
        elif len(parts) == 8:
            return "tum"
        raise ValueError(f"{path}:{k}: not a trajectory row: expected 8 values (TUM "
                         f"'timestamp tx ty tz qx qy qz qw'), 12 (KITTI 3x4 pose) or at least 8 "
                         f"comma-separated (EuRoC 'timestamp[ns],px,py,pz,qw,qx,qy,qz'), got "
                         f"{len(parts)}: {s[:120]!r}")
    raise ValueError(f"{path}: no poses (no data line)")


_READERS = {"tum": read_tum_trajectory, "kitti": read_kitti_trajectory,
            "euroc": read_euroc_trajectory}


def read_trajectory(path: PathLike, file_format: str = "auto") -> tuple[Trajectory, str]:
    """Reads a trajectory file in TUM, KITTI or EuRoC format.

    Args:
        path: the file. file_format: ``"auto"`` (:func:`detect_trajectory_format`),
            ``"tum"``, ``"kitti"`` or ``"euroc"``.

    Returns:
        (trajectory, the format read). KITTI trajectories are stamped with frame indices.

    Example:
        >>> traj, fmt = read_trajectory("groundtruth.txt")      # doctest: +SKIP
    """
    if file_format not in ("auto",) + TRAJECTORY_FORMATS:
        raise ValueError(f"file_format: expected 'auto' or one of {TRAJECTORY_FORMATS}, got "
                         f"{file_format!r}")
    fmt = detect_trajectory_format(path) if file_format == "auto" else file_format
    return _READERS[fmt](path), fmt
