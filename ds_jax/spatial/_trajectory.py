"""Trajectory error metrics: ATE (absolute trajectory error) and RPE (relative pose error).

Definitions follow Sturm et al. (IROS 2012, the TUM RGB-D benchmark) as implemented by
evo (Grupp 2017), so the numbers reproduce ``evo_ape tum GT EST -a [--pose_relation R]``
and ``evo_rpe tum GT EST --delta D --delta_unit {f,m,d,r} [--pose_relation R] [--all_pairs]``
(checked to 1e-9 against evo 1.38.1 on the TUM trajectories of
``shared/data/external/trajectories-tum``):

association  for every stamp of the SHORTER trajectory, the nearest stamp of the other
             (``|Δt| <= max_difference``, 0.01 s); not one-to-one (as evo). KITTI files have
             no stamps: both must hold the same number of poses, paired by index.
alignment    ``"se3"``: rotation R and translation t minimising Σ|p_gt - (R p_est + t)|²
             (Umeyama 1991 without scale, = Horn 1987); ``"sim3"``: with a scale s;
             ``"none"``. Computed on the associated positions, applied to the estimate.
error pose   ATE: ``E_i = P_i⁻¹ Q_i``; RPE: ``E_i = (Q_i⁻¹ Q_j)⁻¹ (P_i⁻¹ P_j)`` for a pose
             pair (i, j); Q = ground truth, P = (aligned) estimate.
relation     what is measured of E_i (evo's ``--pose_relation``): ``trans_part`` |t(E_i)| m
             (ATE: |p_est - p_gt|); ``rot_part`` ‖R(E_i) - I‖_F; ``full`` ‖E_i - I₄‖_F
             (both unitless); ``angle_rad`` / ``angle_deg`` the rotation angle of R(E_i),
             ``atan2(|vee(R - Rᵀ)|/2, (tr R - 1)/2)``.
RPE pairs    delta in frames (``"f"``): ``(0, Δ), (Δ, 2Δ), ...`` or every ``(i, i+Δ)`` with
             ``all_pairs``; in metres (``"m"``): consecutive pairs where the path length
             walked since the last pair's end first reaches Δ, or with ``all_pairs`` for
             every i the j whose path length from i is nearest Δ, kept if within
             ``delta_tol·Δ``; in degrees/radians (``"d"``/``"r"``): the same with the
             summed angles between successive poses, or with ``all_pairs`` every (i, j)
             whose direct angle is within Δ ± ``delta_tol·Δ``. Pairs are picked on the
             (aligned) ESTIMATE, as evo does, unless ``pairs_from_reference``.
statistics   rmse, mean, median, std (population, ddof 0), min, max, in the relation's unit.

Host-side numpy: these are evaluation tools, not traced code. Memory is linear in the
number of poses (the all-pairs angle search works in blocks and stops beyond ``MAX_RPE_PAIRS``
pairs; its time is quadratic, as evo's).
"""

from __future__ import annotations

import math
import os
from typing import NamedTuple

import numpy as np

from ._io import Trajectory, check_poses
from ._traj_io import read_trajectory

ALIGNMENTS = ("se3", "sim3", "none")
POSE_RELATIONS = ("trans_part", "rot_part", "full", "angle_deg", "angle_rad")
DELTA_UNITS = ("f", "m", "d", "r")  # frames, metres, degrees, radians (evo's --delta_unit)
UNITS = {"trans_part": "m", "rot_part": "", "full": "", "angle_deg": "deg", "angle_rad": "rad"}
TRAJ_MAX_DIFFERENCE = 0.01  # s, evo's default t_max_diff
DELTA_TOL = 0.1  # relative, evo's default rel_delta_tol (all-pairs search only)
MAX_RPE_PAIRS = 20_000_000  # pose pairs of one RPE (32 bytes each kept: 640 MB at most)
_BLOCK = 1 << 21  # pose pairs per block of the all-pairs angle search (16 MiB of float64)
_CHUNK = 1 << 18  # pose pairs per chunk of error poses (4 x 32 MiB of 4x4 matrices)


class ErrorStats(NamedTuple):
    """Summary of per-pose errors (in the unit of the pose relation: m, deg, rad or none)."""

    rmse: float
    mean: float
    median: float
    std: float
    min: float
    max: float

    @classmethod
    def from_errors(cls, errors) -> ErrorStats:
        e = np.asarray(errors, dtype=np.float64).reshape(-1)
        if e.size == 0:
            raise ValueError("errors: no values to summarise")
        return cls(rmse=float(np.sqrt(np.mean(e * e))), mean=float(np.mean(e)),
                   median=float(np.median(e)), std=float(np.std(e)),
                   min=float(np.min(e)), max=float(np.max(e)))

    def as_dict(self) -> dict:
        return {k: float(v) for k, v in self._asdict().items()}


class TrajectoryError(NamedTuple):
    """Result of :func:`ate` / :func:`rpe`."""

    stats: ErrorStats
    errors: np.ndarray  # (M,) one per associated pose (ATE) or pose pair (RPE), in `unit`
    timestamps: np.ndarray  # (M,) s: the estimate's stamp (ATE) / the pair's first (RPE)
    rotation: np.ndarray  # (3, 3) alignment rotation applied to the estimate
    translation: np.ndarray  # (3,) alignment translation, metres
    scale: float  # alignment scale (1 unless "sim3")
    unit: str = "m"  # "m", "deg", "rad" or "" (rot_part, full)
    pose_relation: str = "trans_part"
    reference: Trajectory | None = None  # the associated ground truth (N poses)
    estimate: Trajectory | None = None  # the associated estimate after alignment (N poses)
    pairs: np.ndarray | None = None  # (M, 2) RPE pose pairs (i, j), indices into the above


def _as_trajectory(x, name: str, file_format: str = "auto") -> tuple[Trajectory, str]:
    if isinstance(x, Trajectory):
        ts = np.asarray(x.timestamps, dtype=np.float64)
        P = check_poses(x.poses, f"{name}.poses")
        if ts.shape != (len(P),) or not np.all(np.isfinite(ts)):
            raise ValueError(f"{name}.timestamps: expected ({len(P)},) finite seconds, got "
                             f"{ts.shape}")
        if len(P) == 0:
            raise ValueError(f"{name}: empty trajectory")
        return Trajectory(ts, P), "array"
    if isinstance(x, (str, os.PathLike)):
        return read_trajectory(x, file_format)
    raise TypeError(f"{name}: expected a Trajectory or a trajectory file path (TUM, KITTI or "
                    f"EuRoC), got {type(x).__name__}")


def _load_pair(reference, estimate, file_format: str):
    ref, f_ref = _as_trajectory(reference, "reference", file_format)
    est, f_est = _as_trajectory(estimate, "estimate", file_format)
    if "kitti" in (f_ref, f_est):
        if f_ref != f_est:
            raise ValueError(f"KITTI pose files have no timestamps: reference ({f_ref}) and "
                             f"estimate ({f_est}) must both be KITTI files")
        if len(ref.timestamps) != len(est.timestamps):
            raise ValueError(f"KITTI pose files are paired pose by pose, but {reference} has "
                             f"{len(ref.timestamps)} poses and {estimate} has "
                             f"{len(est.timestamps)}")
    return ref, est


def associate_trajectories(reference, estimate, max_difference: float = TRAJ_MAX_DIFFERENCE,
                           offset: float = 0.0, file_format: str = "auto"
                           ) -> tuple[Trajectory, Trajectory]:
    """Pairs the poses of two trajectories by timestamp (evo's rule, see module docstring).

    Args:
        reference, estimate: :class:`Trajectory` or trajectory file paths.
        max_difference: seconds. offset: seconds added to the estimate's stamps.
        file_format: of files: ``"auto"``, ``"tum"``, ``"kitti"`` or ``"euroc"``
            (:func:`read_trajectory`).

    Returns:
        (reference, estimate) reduced to the matched poses, in the shorter one's order.

    Raises:
        ValueError: no stamps match; two KITTI files of different lengths.
    """
    ref, est = _load_pair(reference, estimate, file_format)
    if not (isinstance(max_difference, (int, float)) and math.isfinite(max_difference)
            and max_difference >= 0):
        raise ValueError(f"max_difference: expected a number >= 0 seconds, got "
                         f"{max_difference!r}")
    t_ref, t_est = ref.timestamps, est.timestamps + float(offset)
    est_longer = len(t_est) > len(t_ref)
    short, long_ = (t_ref, t_est) if est_longer else (t_est, t_ref)
    order = np.argsort(long_, kind="stable")
    ls = long_[order]
    pos = np.searchsorted(ls, short)
    lo = np.clip(pos - 1, 0, len(ls) - 1)
    hi = np.clip(pos, 0, len(ls) - 1)
    # nearest; on a tie the earlier index in the long list (as np.argmin over it)
    d_lo, d_hi = np.abs(ls[lo] - short), np.abs(ls[hi] - short)
    pick_sorted = np.where((d_hi < d_lo) | ((d_hi == d_lo) & (order[hi] < order[lo])), hi, lo)
    idx_long = order[pick_sorted]
    keep = np.abs(long_[idx_long] - short) <= max_difference
    idx_short = np.nonzero(keep)[0]
    idx_long = idx_long[keep]
    if idx_short.size == 0:
        names = [str(x) if isinstance(x, (str, os.PathLike)) else w
                 for x, w in ((reference, "reference"), (estimate, "estimate"))]
        hint = ""
        for (a, b), (na, nb) in (((t_ref, t_est), names), ((t_est, t_ref), names[::-1])):
            ra, rb = abs(float(np.median(a))), abs(float(np.median(b)))
            if rb > 0 and 1e8 < ra / rb < 1e10:
                hint = (f"; the stamps of {na} look like nanoseconds, those of {nb} like "
                        "seconds (read EuRoC files as 'euroc', or divide by 1e9)")
        raise ValueError(f"no matching timestamps between {names[0]} and {names[1]} within "
                         f"{max_difference} s (offset {offset} s){hint}")
    i_ref, i_est = (idx_short, idx_long) if est_longer else (idx_long, idx_short)
    return (Trajectory(ref.timestamps[i_ref], ref.poses[i_ref]),
            Trajectory(est.timestamps[i_est], est.poses[i_est]))


def umeyama_alignment(source, target, with_scale: bool = False):
    """Least-squares similarity ``target ≈ s R source + t`` (Umeyama 1991).

    Args:
        source, target: (N, 3) corresponding points, N >= 3. For collinear points the
            rotation about the line is not unique; the SVD solution returned still
            minimises the residual, so the aligned errors are well defined.
        with_scale: estimate s (else s = 1, the rigid Horn/Kabsch solution).

    Returns:
        R (3, 3) proper rotation, t (3,), s float.
    """
    X = np.asarray(source, dtype=np.float64)
    Y = np.asarray(target, dtype=np.float64)
    if X.ndim != 2 or X.shape[1] != 3 or X.shape != Y.shape:
        raise ValueError(f"source/target: expected two (N, 3) arrays, got {X.shape} and "
                         f"{Y.shape}")
    if len(X) < 3:
        raise ValueError(f"alignment needs at least 3 corresponding positions, got {len(X)}")
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(Y))):
        raise ValueError("source/target: positions must be finite")
    mx, my = X.mean(axis=0), Y.mean(axis=0)
    Xc, Yc = X - mx, Y - my
    var_x = np.mean(np.sum(Xc * Xc, axis=1))
    cov = Yc.T @ Xc / len(X)
    U, d, Vt = np.linalg.svd(cov)
    if with_scale and not var_x > 0:
        raise ValueError("sim3 alignment is undefined: the source positions are all equal")
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2, 2] = -1.0
    R = U @ S @ Vt
    s = float(np.trace(np.diag(d) @ S) / var_x) if with_scale else 1.0
    t = my - s * R @ mx
    return R, t, s


def _check_align(align):
    if align not in ALIGNMENTS:
        raise ValueError(f"align: expected one of {ALIGNMENTS}, got {align!r}")


def _aligned(ref: Trajectory, est: Trajectory, align: str):
    if align == "none":
        return est.poses, np.eye(3), np.zeros(3), 1.0
    R, t, s = umeyama_alignment(est.poses[:, :3, 3], ref.poses[:, :3, 3],
                                with_scale=align == "sim3")
    P = est.poses.copy()
    P[:, :3, :3] = R[None] @ est.poses[:, :3, :3]
    P[:, :3, 3] = s * est.poses[:, :3, 3] @ R.T + t[None]
    return P, R, t, s


def _check_relation(pose_relation):
    if pose_relation not in POSE_RELATIONS:
        raise ValueError(f"pose_relation: expected one of {POSE_RELATIONS}, got "
                         f"{pose_relation!r}")


def _relative(A, B):
    """A⁻¹ B for stacks of rigid transforms (N, 4, 4)."""
    Ri = np.swapaxes(A[:, :3, :3], 1, 2)
    out = np.zeros_like(A)
    out[:, :3, :3] = Ri @ B[:, :3, :3]
    out[:, :3, 3] = np.einsum("nij,nj->ni", Ri, B[:, :3, 3] - A[:, :3, 3])
    out[:, 3, 3] = 1.0
    return out


def rotation_angle(R) -> np.ndarray:
    """Rotation angles (radians, in [0, π]) of rotation matrices (..., 3, 3).

    ``atan2(|vee(R - Rᵀ)| / 2, (tr R - 1) / 2)``: accurate near 0 and near π alike
    (``arccos`` of the trace alone loses half the digits of small angles).
    """
    R = np.asarray(R, dtype=np.float64)
    s = 0.5 * np.sqrt((R[..., 2, 1] - R[..., 1, 2]) ** 2 + (R[..., 0, 2] - R[..., 2, 0]) ** 2
                      + (R[..., 1, 0] - R[..., 0, 1]) ** 2)
    c = 0.5 * (R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2] - 1.0)
    return np.arctan2(s, c)


def _measure(E, pose_relation: str) -> np.ndarray:
    """The pose relation of error poses E (M, 4, 4)."""
    if pose_relation == "trans_part":
        return np.linalg.norm(E[:, :3, 3], axis=1)
    if pose_relation == "rot_part":
        return np.linalg.norm(E[:, :3, :3] - np.eye(3), axis=(1, 2))
    if pose_relation == "full":
        return np.linalg.norm(E - np.eye(4), axis=(1, 2))
    angle = rotation_angle(E[:, :3, :3])
    return np.rad2deg(angle) if pose_relation == "angle_deg" else angle


def ate(reference, estimate, align: str = "se3", max_difference: float = TRAJ_MAX_DIFFERENCE,
        offset: float = 0.0, *, pose_relation: str = "trans_part",
        file_format: str = "auto") -> TrajectoryError:
    """Absolute trajectory error (evo ``evo_ape ... [-a | -as] [--pose_relation R]``).

    Args:
        reference: ground truth, :class:`Trajectory` or trajectory file path.
        estimate: estimated trajectory, same types.
        align: ``"se3"`` (default, rigid), ``"sim3"`` (with scale) or ``"none"``.
        max_difference: association tolerance, seconds. offset: added to the estimate's
            stamps, seconds.
        pose_relation: ``"trans_part"`` (default, metres), ``"rot_part"``, ``"full"``,
            ``"angle_deg"`` or ``"angle_rad"`` (module docstring).
        file_format: of files given by path: ``"auto"``, ``"tum"``, ``"kitti"``, ``"euroc"``.

    Returns:
        :class:`TrajectoryError`; ``stats`` in ``unit``.

    Example:
        >>> T = Trajectory(np.arange(4.0), np.tile(np.eye(4), (4, 1, 1)))
        >>> ate(T, T, align="none").stats.rmse
        0.0
    """
    _check_align(align)
    _check_relation(pose_relation)
    ref, est = associate_trajectories(reference, estimate, max_difference, offset, file_format)
    P, R, t, s = _aligned(ref, est, align)
    if pose_relation == "trans_part":
        e = np.linalg.norm(P[:, :3, 3] - ref.poses[:, :3, 3], axis=1)
    else:
        e = _measure(_relative(P, ref.poses), pose_relation)
    return TrajectoryError(ErrorStats.from_errors(e), e, est.timestamps.copy(), R, t, s,
                           UNITS[pose_relation], pose_relation, ref,
                           Trajectory(est.timestamps, P))


# ------------------------------------------------------------------- RPE pose pairs


def _consecutive(steps: np.ndarray, delta: float) -> np.ndarray:
    """Pairs (start, end) of consecutive stretches whose summed steps first reach delta.

    steps[k] is the amount between poses k and k+1; the sum restarts at 0 after each pair
    (summed in order, one float at a time, as evo does, so ties resolve alike)."""
    ends, acc = [], 0.0
    for k, v in enumerate(steps.tolist(), 1):
        acc += v
        if acc >= delta:
            ends.append(k)
            acc = 0.0
    idx = np.array([0] + ends, dtype=np.int64)
    return np.stack([idx[:-1], idx[1:]], axis=1)


def _nearest_path_pairs(positions: np.ndarray, delta: float, tol: float) -> np.ndarray:
    """For every i the first j > i minimising |(d_j - d_i) - delta| (d: path length from
    the start), kept if that is <= tol. d is non-decreasing, so a vectorised binary
    search finds it in O(N log N) with evo's arithmetic."""
    n = len(positions)
    d = np.concatenate(([0.0], np.cumsum(np.linalg.norm(positions[:-1] - positions[1:],
                                                        axis=1))))
    i = np.arange(n - 1)

    def first_at_least(target_of_i):
        # first j in (i, n) with (d_j - d_i) - delta >= target, else n
        lo, hi = i + 1, np.full(n - 1, n)
        while np.any(lo < hi):
            mid = (lo + hi) // 2
            go = lo < hi
            val = (d[np.minimum(mid, n - 1)] - d[i]) - delta
            right = go & (val < target_of_i)
            lo = np.where(right, mid + 1, lo)
            hi = np.where(go & ~right, mid, hi)
        return lo

    a = first_at_least(np.zeros(n - 1))  # first j with g >= 0
    cand_hi = np.minimum(a, n - 1)
    g_hi = np.where(a < n, np.abs((d[cand_hi] - d[i]) - delta), np.inf)
    has_lo = a - 1 > i
    b = np.maximum(a - 1, i + 1)
    g_b = (d[b] - d[i]) - delta
    first_lo = np.where(has_lo, first_at_least(g_b), b)  # first j with g == g(a-1)
    g_lo = np.where(has_lo, np.abs(g_b), np.inf)
    j = np.where(g_lo <= g_hi, first_lo, cand_hi)
    g = np.minimum(g_lo, g_hi)
    keep = g <= tol
    return np.stack([i[keep], j[keep]], axis=1)


def _angle_pairs(R: np.ndarray, delta: float, tol: float) -> np.ndarray:
    """Every (i, j > i) whose direct rotation angle is within [delta - tol, delta + tol];
    O(N²) time in blocks of rows (bounded memory), i-major like evo."""
    n = len(R)
    flat = R.reshape(n, 9)
    rows = max(1, _BLOCK // max(n, 1))
    # angle in [lo, hi] <=> cos(angle) = (tr R_iᵀR_j - 1)/2 in [cos hi, cos lo] (no arccos:
    # one float block per step)
    lo, hi = max(delta - tol, 0.0), delta + tol
    c_max = math.cos(lo) if lo > 0 else np.inf
    c_min = math.cos(hi) if hi < math.pi else -np.inf
    out, total = [], 0
    for i0 in range(0, n - 1, rows):
        i1 = min(n - 1, i0 + rows)
        c = flat[i0:i1] @ flat.T  # tr(R_iᵀ R_j)
        c -= 1.0
        c *= 0.5
        ok = c <= c_max
        ok &= c >= c_min
        ok &= np.arange(n)[None, :] > np.arange(i0, i1)[:, None]
        ii, jj = np.nonzero(ok)
        out.append(np.stack([ii + i0, jj], axis=1))
        total += len(ii)
        if total > MAX_RPE_PAIRS:
            raise ValueError(f"the all-pairs angle search finds more than {MAX_RPE_PAIRS:,} "
                             f"pose pairs (after {i1} of {n} poses): use a larger delta, a "
                             "smaller delta_tol or consecutive pairs")
    return np.concatenate(out) if out else np.zeros((0, 2), np.int64)


def _check_delta(delta, delta_unit):
    if delta_unit not in DELTA_UNITS:
        raise ValueError(f"delta_unit: expected one of {DELTA_UNITS} (frames, metres, degrees, "
                         f"radians), got {delta_unit!r}")
    if delta_unit == "f":
        if isinstance(delta, bool) or not isinstance(delta, (int, np.integer)) or delta < 1:
            raise ValueError(f"delta: expected an int >= 1 (frames), got {delta!r}")
        return int(delta)
    bad = isinstance(delta, bool) or not isinstance(delta, (int, float, np.integer,
                                                            np.floating))
    if bad or not math.isfinite(delta) or delta <= 0:
        raise ValueError(f"delta: expected a number > 0 ({delta_unit}), got {delta!r}")
    top = {"d": 180.0, "r": math.pi}.get(delta_unit)
    if top is not None and delta > top:
        raise ValueError(f"delta: a rotation angle is at most {top:g} ({delta_unit}), got "
                         f"{delta!r}")
    return float(delta)


def rpe_pairs(poses, delta=1, delta_unit: str = "f", all_pairs: bool = False,
              delta_tol: float = DELTA_TOL) -> np.ndarray:
    """Pose pairs (i, j) of an RPE, picked on ``poses`` (evo's ``id_pairs_from_delta``).

    Args:
        poses: (N, 4, 4) rigid transforms (the estimate, as evo, or the reference).
        delta: frames (int >= 1), metres (> 0), degrees (0..180] or radians (0..π].
        delta_unit: ``"f"``, ``"m"``, ``"d"`` or ``"r"``.
        all_pairs: every pair with the delta (module docstring), not only consecutive ones.
        delta_tol: relative tolerance of the all-pairs search for metre/angle deltas.

    Returns:
        (M, 2) int64 indices, possibly M = 0.
    """
    P = check_poses(poses, "poses")
    delta = _check_delta(delta, delta_unit)
    if not (isinstance(delta_tol, (int, float)) and math.isfinite(delta_tol)
            and delta_tol >= 0):
        raise ValueError(f"delta_tol: expected a number >= 0, got {delta_tol!r}")
    n = len(P)
    if n < 2:
        return np.zeros((0, 2), np.int64)
    if delta_unit == "f":
        i = np.arange(n - delta) if all_pairs else np.arange(0, n - delta, delta)
        return np.stack([i, i + delta], axis=1).astype(np.int64)
    if delta_unit == "m":
        if all_pairs:
            return _nearest_path_pairs(P[:, :3, 3], delta, delta * delta_tol)
        return _consecutive(np.linalg.norm(P[1:, :3, 3] - P[:-1, :3, 3], axis=1), delta)
    scale = math.pi / 180.0 if delta_unit == "d" else 1.0
    if all_pairs:
        return _angle_pairs(P[:, :3, :3], delta * scale, delta * delta_tol * scale)
    steps = rotation_angle(np.swapaxes(P[:-1, :3, :3], 1, 2) @ P[1:, :3, :3])
    return _consecutive(steps, delta * scale)


def rpe(reference, estimate, delta=1, align: str = "none", all_pairs: bool = False,
        max_difference: float = TRAJ_MAX_DIFFERENCE, offset: float = 0.0, *,
        delta_unit: str = "f", pose_relation: str = "trans_part",
        delta_tol: float = DELTA_TOL, pairs_from_reference: bool = False,
        file_format: str = "auto") -> TrajectoryError:
    """Relative pose error (evo ``evo_rpe ... --delta D --delta_unit U --pose_relation R``).

    Args:
        reference, estimate: :class:`Trajectory` or trajectory file paths.
        delta: the pair distance: frames (int >= 1, counted in associated poses), metres of
            path, or degrees / radians of rotation, as ``delta_unit`` says.
        align: as in :func:`ate` (``"se3"`` cannot change RPE; ``"sim3"`` rescales it).
        all_pairs: every pair with the delta instead of consecutive ones (module docstring).
        max_difference, offset: association, seconds.
        delta_unit: ``"f"`` (default), ``"m"``, ``"d"`` or ``"r"``.
        pose_relation: as in :func:`ate`.
        delta_tol: relative tolerance of the all-pairs search for m/d/r deltas (0.1).
        pairs_from_reference: pick the pairs on the ground truth, not on the (aligned)
            estimate (evo's ``--pairs_from_reference``; gives other numbers).
        file_format: of files given by path (:func:`read_trajectory`).

    Returns:
        :class:`TrajectoryError` with one error per pose pair; ``pairs`` holds them.

    Raises:
        ValueError: bad arguments, or a delta that leaves no pose pair.
    """
    _check_align(align)
    _check_relation(pose_relation)
    delta = _check_delta(delta, delta_unit)
    ref, est = associate_trajectories(reference, estimate, max_difference, offset, file_format)
    n = len(ref.timestamps)
    if delta_unit == "f" and n <= delta:
        raise ValueError(f"delta {delta} needs more than {delta} associated poses, got {n}")
    P, R, t, s = _aligned(ref, est, align)
    pairs = rpe_pairs(ref.poses if pairs_from_reference else P, delta, delta_unit,
                      all_pairs, delta_tol)
    if len(pairs) == 0:
        raise ValueError(f"delta {delta} ({delta_unit}) leaves no pose pair among {n} "
                         "associated poses: try a smaller delta"
                         + (" or a larger delta_tol" if all_pairs else ""))
    i = pairs[:, 0]
    e = np.empty(len(pairs))
    for c in range(0, len(pairs), _CHUNK):  # bounded memory for many (all-pairs) pairs
        a, b = pairs[c:c + _CHUNK, 0], pairs[c:c + _CHUNK, 1]
        E = _relative(_relative(ref.poses[a], ref.poses[b]), _relative(P[a], P[b]))
        e[c:c + _CHUNK] = _measure(E, pose_relation)
    return TrajectoryError(ErrorStats.from_errors(e), e, est.timestamps[i].copy(), R, t, s,
                           UNITS[pose_relation], pose_relation, ref,
                           Trajectory(est.timestamps, P), pairs)
