"""Multi-object tracking metrics (numpy): CLEAR-MOT, IDF1, HOTA, the thesis's velocity-error share.

CLEAR-MOT (Bernardin & Stiefelhagen, "Evaluating multiple object tracking performance: the
CLEAR MOT metrics", EURASIP JIVP 2008). Per frame, in time order:

1. every ground-truth object ``o`` whose last correspondence ``(o, h)`` is still mutual
   (``h``'s last object is ``o``) keeps it when ``h`` is present and ``dist(o, h)`` is
   within the threshold (``continuity="motmetrics"``: py-motmetrics 1.4.0's rule, without
   the mutual condition, objects in row order);
2. the remaining objects and hypotheses are matched by the Hungarian algorithm
   (``scipy.optimize.linear_sum_assignment``) over the pairs within the threshold: first
   as many matches as possible, then the least total distance;
3. a match of step 2 whose object was last matched to another hypothesis (at any earlier
   frame, also across a gap where the object was missed; with ``max_switch_time`` only if
   the object was present at most that many frames before) is a mismatch (ID switch).

Unmatched objects are misses (FN), unmatched hypotheses false positives (FP);
``MOTA = 1 - (FN + FP + IDSW) / GT`` (GT = object instances over all frames),
``MODA = 1 - (FN + FP) / GT`` and
``MOTP = Σ d / matches`` in the distance's unit (``1 - IoU`` for boxes, metres for 3D points;
NaN when nothing matched; py-motmetrics' MOTP, TrackEval's is the mean IoU). Mostly
tracked / lost: matched in >= 80 % / < 20 % of the frames where the object is present;
fragmentations: a trajectory's matched runs minus one (it was lost and found again).
``num_matches`` counts every match including the switches: py-motmetrics calls that
``num_detections`` (also given) and its ``num_matches`` is ``num_detections - num_switches``.

Identity events (py-motmetrics 1.4.0): a step-2 match whose hypothesis was last matched to
another object is a TRANSFER (``num_transfer``); a switch to a hypothesis never matched
before is an ASCEND, a transfer of an object never matched before a MIGRATE. With
``events=True`` the per-frame log (:class:`MOTEvents`, :func:`write_mot_events`) lists them
in py-motmetrics' order. A sequence without ground truth is valid: every hypothesis is a
FP, and MOTA, MODA (-inf, or NaN with no hypothesis either), IDR and recall (NaN) follow
py-motmetrics' NumPy division; IDP and precision are 0 when there is no hypothesis
(py-motmetrics: NaN). Frames without any row count in ``num_frames`` when given
(``frames=``), as py-motmetrics counts every frame it is updated with.

HOTA (Luiten et al., IJCV 2021; TrackEval's definitions, :mod:`~ds_jax.spatial._hota`):
HOTA, DetA, AssA, LocA, DetRe, DetPr, AssRe, AssPr averaged over α = 0.05 … 0.95, per α in
``MOTSummary.hota_alpha``. Similarity: the IoU for boxes (every pair with IoU > 0 is kept,
not only those above the threshold); for distances ``max(0, 1 - d / threshold)``, so 3D
points score with ``threshold`` as the distance of zero similarity.

IDF1 (Ristani et al., "Performance measures and a data set for multi-target, multi-camera
tracking", ECCV-W 2016): a global one-to-one matching of ground-truth to hypothesis
trajectories that maximises IDTP, the number of frames where a matched pair is within the
threshold (equivalently minimises IDFN + IDFP); ``IDF1 = 2 IDTP / (GT + HYP)``, ``IDP =
IDTP / HYP``, ``IDR = IDTP / GT``.

Distances: ``"iou"`` on boxes ``(left, top, width, height)``: distance ``1 - IoU``, a pair
counts when ``IoU >= threshold`` (default 0.5); ``"euclidean"`` on 3D points: a pair counts
when the distance ``<= threshold`` (metres); or any callable ``f(gt (n, d), hyp (m, d)) ->
(n, m)`` distances with ``threshold`` as the largest distance that counts. NaN = no match.

Thesis measure (ch.5 Table 2): :func:`tokens_without_velocity`, the share of a dynamic
object's tokens that got no speed/direction/acceleration ("tokens with calculation error").

Sizes and memory: no (boxes per frame)² matrix is ever built. A frame's valid pairs
(finite distance within the threshold) are found by gating: for ``"iou"`` a sort-and-sweep
on the box extents lists the boxes that overlap (IoU > 0 needs overlap on both axes), for
``"euclidean"`` a k-d tree the points within the threshold; a callable is evaluated in row
blocks of :data:`DENSE_BLOCK` entries. Step 2 is solved per connected component of the
valid pairs (dense Hungarian up to :data:`DENSE_ASSIGNMENT` entries, else the sparse
LAPJVsp of :func:`scipy.sparse.csgraph.min_weight_full_bipartite_matching`), and IDF1's
co-occurrence counts are sparse (one entry per (gt id, hyp id) pair that ever matched
within the threshold), matched per component the same way. Memory is therefore linear in
the rows and in the valid pairs: about 25 bytes per valid pair of a frame, 16 per
co-occurring id pair; HOTA keeps its pairs (similarity > 0) of the whole sequence for
its second pass, about 190 bytes each at the peak (``hota=False`` skips them), and the
event log holds about 180 bytes per event when asked for. Limits (``ValueError`` beyond
them, exit status 2 from the CLI):
:data:`MAX_PAIRS_PER_FRAME` valid pairs in one frame (10 million, e.g. thousands of boxes
stacked on one spot), :data:`MAX_ID_PAIRS` co-occurring id pairs (20 million), frame and id
magnitudes up to 2**53. Time grows with the overlapping pairs (20,000 scattered boxes in
one frame: seconds on a 2-core CPU).

File format: MOTChallenge CSV rows ``frame, id, bb_left, bb_top, bb_width, bb_height, conf,
x, y, z`` (:func:`read_mot`; at least the first 6 columns; ``x, y, z`` are the 3D position
for the Euclidean distance, -1 when unused). No dependency on py-motmetrics (it fails under
NumPy 2).
"""

from __future__ import annotations

import array
import math
import pathlib
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from scipy.optimize import linear_sum_assignment

from .._util import atomic_text
from ._hota import HOTA_SCORES, HOTAResult, _HOTAPairs, similarity

DISTANCES = ("iou", "euclidean")
CONTINUITY = ("mutual", "motmetrics")  # step 1's rule (mot_metrics(continuity=))
MOSTLY_TRACKED = 0.8  # share of frames matched (>=)
MOSTLY_LOST = 0.2  # share of frames matched (<)
MAX_PAIRS_PER_FRAME = 10_000_000  # valid (gt, hyp) pairs in one frame (~0.5 GB); more: ValueError
MAX_ID_PAIRS = 20_000_000  # distinct co-occurring (gt id, hyp id) pairs (IDF1); more: ValueError
MAX_INDEX = 2**53  # |frame|, |id| (exact in float64, the reader's number type)
DENSE_BLOCK = 1 << 20  # distances evaluated at once (8 MB of float64)
DENSE_ASSIGNMENT = 4_000_000  # entries of a component solved densely (32 MB); else sparse
SMALL_ASSIGNMENT = 4096  # entries below which a frame is solved as one matrix, unsplit
COMPACT_EVERY = 4_000_000  # buffered IDF1 pair codes before they are merged


class MOTData(NamedTuple):
    """Rows of a MOTChallenge file (n rows)."""

    frame: np.ndarray  # (n,) int64
    id: np.ndarray  # (n,) int64
    box: np.ndarray  # (n, 4) left, top, width, height [pixels]
    conf: np.ndarray  # (n,) (1 when the file has no conf column)
    xyz: np.ndarray  # (n, 3) world / sensor position [m] (NaN when the file has none)


class MOTSummary(NamedTuple):
    """CLEAR-MOT and identity metrics of one sequence."""

    mota: float
    motp: float  # mean distance of the matches (1 - IoU, or metres)
    idf1: float
    idp: float
    idr: float
    idtp: int
    idfp: int
    idfn: int
    num_switches: int
    num_false_positives: int
    num_misses: int
    num_matches: int
    num_objects: int  # ground-truth instances over all frames
    num_predictions: int  # hypothesis instances over all frames
    num_frames: int
    num_unique_objects: int
    num_unique_predictions: int
    mostly_tracked: int
    partially_tracked: int
    mostly_lost: int
    num_fragmentations: int
    precision: float  # matches / predictions
    recall: float  # matches / objects
    moda: float  # 1 - (FN + FP) / GT
    num_detections: int  # py-motmetrics' num_detections: matches incl. switches (= num_matches)
    num_transfer: int  # a hypothesis matched to another object than it last was
    num_ascend: int  # a switch to a hypothesis never matched before
    num_migrate: int  # a transfer to an object never matched before
    hota: float  # HOTA and its parts: means over the 19 thresholds (TrackEval)
    deta: float
    assa: float
    loca: float
    detre: float
    detpr: float
    assre: float
    asspr: float
    hota_alpha: HOTAResult | None = None  # per threshold (None when hota=False)
    events: MOTEvents | None = None  # the event log (events=True)

    def as_dict(self) -> dict:
        """The scalar metrics (not ``hota_alpha``, ``events``) as floats and ints."""
        return {k: (float(v) if isinstance(v, float) else int(v))
                for k, v in self._asdict().items() if k not in ("hota_alpha", "events")}


EVENT_TYPES = ("MATCH", "SWITCH", "TRANSFER", "ASCEND", "MIGRATE", "MISS", "FP")


class MOTEvents(NamedTuple):
    """Per-frame event log in py-motmetrics' order (its ``mot_events`` without RAW rows): per
    frame the kept matches, then each new match as [ASCEND] [MIGRATE, TRANSFER] then MATCH or
    SWITCH, then MISS per unmatched object, FP per unmatched hypothesis (k events)."""

    frame: np.ndarray  # (k,) int64
    type: np.ndarray  # (k,) str, one of EVENT_TYPES
    oid: np.ndarray  # (k,) float64 object id (NaN for FP)
    hid: np.ndarray  # (k,) float64 hypothesis id (NaN for MISS)
    distance: np.ndarray  # (k,) float64 (NaN for MISS and FP)


# -------------------------------------------------------------------------- distances


def _extents(a):
    """``(x0, y0, x1, y1, area)`` of boxes ``(left, top, width, height)`` (rows of ``a``)."""
    return a[:, 0], a[:, 1], a[:, 0] + a[:, 2], a[:, 1] + a[:, 3], a[:, 2] * a[:, 3]


def _iou(ea, eb):
    """IoU of boxes given by :func:`_extents` tuples (broadcasting); union 0 gives NaN.
    The one formula of :func:`iou_matrix`, the sparse pair search and the pair distances."""
    ax0, ay0, ax1, ay1, aarea = ea
    bx0, by0, bx1, by1, barea = eb
    iw = np.clip(np.minimum(ax1, bx1) - np.maximum(ax0, bx0), 0, None)
    ih = np.clip(np.minimum(ay1, by1) - np.maximum(ay0, by0), 0, None)
    inter = iw * ih
    union = aarea + barea - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1.0), np.nan)


def iou_matrix(a, b):
    """IoU of boxes ``(left, top, width, height)``: ``a (n, 4)``, ``b (m, 4)`` -> ``(n, m)``.

    Zero-area pairs (union 0) give NaN.
    """
    a = np.asarray(a, dtype=float).reshape(-1, 4)
    b = np.asarray(b, dtype=float).reshape(-1, 4)
    with np.errstate(invalid="ignore", divide="ignore"):
        return _iou(tuple(e[:, None] for e in _extents(a)),
                    tuple(e[None, :] for e in _extents(b)))


def euclidean_matrix(a, b):
    """Euclidean distances ``a (n, d)``, ``b (m, d)`` -> ``(n, m)``."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    a = a.reshape(a.shape[0], -1) if a.size else a.reshape(0, b.shape[1] if b.ndim == 2 else 3)
    b = b.reshape(b.shape[0], -1) if b.size else b.reshape(0, a.shape[1])
    d = a[:, None, :] - b[None, :, :]
    return np.sqrt(np.sum(d * d, axis=-1))


def _distance_fn(distance, threshold):
    """(kind, f(gt, hyp) -> distances, largest distance that counts); kind is ``"iou"``,
    ``"euclidean"`` or ``"callable"``."""
    try:
        t = float(threshold)
    except (TypeError, ValueError):
        raise ValueError(f"threshold: expected a finite number, got {threshold!r}") from None
    if not np.isfinite(t):
        raise ValueError(f"threshold: expected a finite number, got {threshold!r}")
    if callable(distance):
        if t < 0:
            raise ValueError(f"threshold: expected a distance >= 0, got {t}")
        return "callable", distance, t
    if distance == "iou":
        if not 0.0 < t <= 1.0:
            raise ValueError(f"threshold: expected a minimum IoU in (0, 1], got {t}")
        return "iou", (lambda g, h: 1.0 - iou_matrix(g, h)), 1.0 - t
    if distance == "euclidean":
        if t < 0:
            raise ValueError(f"threshold: expected a distance >= 0 (metres), got {t}")
        return "euclidean", euclidean_matrix, t
    raise ValueError(f"distance: expected one of {DISTANCES} or a callable, got {distance!r}")


# ------------------------------------------------------------- gated candidate pairs
#
# A frame's distances are never held as one dense (n, m) matrix: only the valid pairs
# (finite distance <= the largest that counts) are kept, as three flat arrays sorted by
# (gt row, hyp row). Small frames and callables are evaluated in row blocks of at most
# DENSE_BLOCK entries; large frames under the built-in distances are gated first (IoU: a
# sort-and-sweep on the box extents finds the pairs that overlap; euclidean: a k-d tree
# finds the pairs within the threshold), so the work and memory grow with the number of
# overlapping pairs, not with n * m.


def _too_many_pairs(count, where):
    return ValueError(
        f"{where}: {count} pairs of ground-truth and hypothesis rows are within the "
        f"distance threshold, more than the limit of {MAX_PAIRS_PER_FRAME} per frame "
        "(MAX_PAIRS_PER_FRAME; e.g. thousands of boxes stacked on one spot); split the "
        "frame or raise the limit")


def _empty_pairs():
    return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, float)


def _finish_pairs(parts, where):
    if not parts:
        return _empty_pairs()
    a = np.concatenate([p[0] for p in parts])
    b = np.concatenate([p[1] for p in parts])
    d = np.concatenate([p[2] for p in parts])
    if a.size > MAX_PAIRS_PER_FRAME:
        raise _too_many_pairs(a.size, where)
    order = np.lexsort((b, a))
    return a[order], b[order], d[order]


def _blocked_pairs(fn, g, h, max_d, where):
    """Valid pairs by evaluating ``fn`` on row blocks of <= DENSE_BLOCK entries."""
    n, m = g.shape[0], h.shape[0]
    rows = max(1, DENSE_BLOCK // max(m, 1))
    parts, total = [], 0
    for s in range(0, n, rows):
        gb = g[s:s + rows]
        D = np.asarray(fn(gb, h), dtype=float)
        if D.shape != (gb.shape[0], m):
            raise ValueError(f"distance: returned shape {D.shape}, expected "
                             f"{(gb.shape[0], m)}")
        with np.errstate(invalid="ignore"):
            a, b = np.nonzero(np.isfinite(D) & (D <= max_d))
        total += a.size
        if total > MAX_PAIRS_PER_FRAME:
            raise _too_many_pairs(f"more than {total}", where)
        parts.append((a + s, b, D[a, b]))
    return _finish_pairs(parts, where)


def _ranges(starts, counts):
    """Concatenated ``arange(starts[k], starts[k] + counts[k])`` and the owner ``k`` of each."""
    owner = np.repeat(np.arange(counts.size), counts)
    first = np.cumsum(counts) - counts
    return np.repeat(starts, counts) + (np.arange(owner.size) - first[owner]), owner


def _iou_pairs(g, h, max_d, where):
    """Valid IoU pairs of boxes ``g (n, 4)``, ``h (m, 4)`` (left, top, width, height).

    A pair with IoU > 0 overlaps with positive length on both axes. On the axis with fewer
    such pairs, the overlapping intervals are enumerated exactly (an interval pair overlaps
    iff the hyp starts inside the gt interval, or the gt starts strictly inside the hyp
    interval: two searchsorted ranges), block by block, and the IoU of each is computed
    with the same float operations as :func:`iou_matrix`.
    """
    with np.errstate(over="ignore", invalid="ignore"):
        ext = []
        for x in (g, h):
            x0, y0, x1, y1, area = _extents(x)  # the same float operations as iou_matrix
            ok = np.isfinite(x0) & np.isfinite(y0) & np.isfinite(x1) & np.isfinite(y1) & \
                np.isfinite(area) & (x1 > x0) & (y1 > y0)
            k = np.flatnonzero(ok)
            ext.append((k, x0[k], y0[k], x1[k], y1[k], area[k]))
    gi, hi = ext[0][0], ext[1][0]
    if gi.size == 0 or hi.size == 0:
        return _empty_pairs()

    def plan(axis):
        a0, a1 = ext[0][1 + axis], ext[0][3 + axis]
        b0, b1 = ext[1][1 + axis], ext[1][3 + axis]
        ob = np.argsort(b0, kind="stable")
        bs = b0[ob]
        lo1 = np.searchsorted(bs, a0, "left")
        n1 = np.searchsorted(bs, a1, "left") - lo1
        oa = np.argsort(a0, kind="stable")
        as_ = a0[oa]
        lo2 = np.searchsorted(as_, b0, "right")
        n2 = np.maximum(np.searchsorted(as_, b1, "left") - lo2, 0)
        return int(n1.sum() + n2.sum()), (ob, lo1, n1, oa, lo2, n2)

    (c0, p0), (c1, p1) = plan(0), plan(1)
    axis = 0 if c0 <= c1 else 1
    ob, lo1, n1, oa, lo2, n2 = p0 if axis == 0 else p1
    (_, *ge), (_, *he) = ext  # extents (x0, y0, x1, y1, area) of the valid boxes
    # the other axis overlaps too (strictly) before the IoU is computed
    o = 1 - axis
    oth = ((ge[o], ge[o + 2]), (he[o], he[o + 2]))
    parts, total = [], 0

    def emit(ia, ib):
        nonlocal total
        (ga0, ga1), (hb0, hb1) = oth
        ov = np.maximum(ga0[ia], hb0[ib]) < np.minimum(ga1[ia], hb1[ib])
        ia, ib = ia[ov], ib[ov]
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            d = 1.0 - _iou(tuple(e[ia] for e in ge), tuple(e[ib] for e in he))
            keep = np.isfinite(d) & (d <= max_d)
        total += int(keep.sum())
        if total > MAX_PAIRS_PER_FRAME:
            raise _too_many_pairs(f"more than {total}", where)
        parts.append((gi[ia[keep]], hi[ib[keep]], d[keep]))

    # case 1: the hyp starts in [a0, a1) of the gt; case 2: the gt starts in (b0, b1)
    for lo, cnt, order, owner_is_gt in ((lo1, n1, ob, True), (lo2, n2, oa, False)):
        csum = np.cumsum(cnt)
        k = 0
        while k < cnt.size:
            stop = int(np.searchsorted(csum, (csum[k] - cnt[k]) + DENSE_BLOCK, "right"))
            stop = max(stop, k + 1)
            pos, own = _ranges(lo[k:stop], cnt[k:stop])
            if pos.size:
                other = order[pos]
                own = own + k
                if owner_is_gt:
                    emit(own, other)
                else:
                    emit(other, own)
            k = stop
    return _finish_pairs(parts, where)


def _euclidean_pairs(g, h, max_d, where):
    """Valid Euclidean pairs from a k-d tree query, distances recomputed as
    :func:`euclidean_matrix` computes them."""
    from scipy.spatial import cKDTree

    gi = np.flatnonzero(np.all(np.isfinite(g), axis=1))
    hi = np.flatnonzero(np.all(np.isfinite(h), axis=1))
    if gi.size == 0 or hi.size == 0:
        return _empty_pairs()
    tg, th = cKDTree(g[gi]), cKDTree(h[hi])
    r = max_d * (1.0 + 1e-9) + 1e-150  # a superset: exact distances are filtered below
    count = int(tg.count_neighbors(th, r))
    if count > MAX_PAIRS_PER_FRAME:
        raise _too_many_pairs(count, where)
    sd = tg.sparse_distance_matrix(th, r, output_type="ndarray")
    ia, ib = gi[sd["i"].astype(np.int64)], hi[sd["j"].astype(np.int64)]
    diff = g[ia] - h[ib]
    with np.errstate(over="ignore", invalid="ignore"):
        d = np.sqrt(np.sum(diff * diff, axis=-1))
        keep = np.isfinite(d) & (d <= max_d)
    return _finish_pairs([(ia[keep], ib[keep], d[keep])], where)


def _frame_pairs(kind, fn, g, h, max_d, where):
    """Valid pairs ``(a, b, d)`` of one frame, sorted by ``(a, b)`` (rows of ``g``, ``h``)."""
    n, m = g.shape[0], h.shape[0]
    if n == 0 or m == 0:
        return _empty_pairs()
    if kind == "callable" or n * m <= DENSE_BLOCK or g.shape[1] == 0:
        return _blocked_pairs(fn, g, h, max_d, where)
    if kind == "iou":
        return _iou_pairs(g, h, max_d, where)
    return _euclidean_pairs(g, h, max_d, where)


def _pair_distances(kind, g, h):
    """Distances of row pairs ``g[k]``, ``h[k]`` with the float operations of
    :func:`iou_matrix` (as ``1 - IoU``) or :func:`euclidean_matrix` (bit-identical)."""
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        if kind == "iou":
            return 1.0 - _iou(_extents(g), _extents(h))
        d = g - h
        return np.sqrt(np.sum(d * d, axis=-1))


def _small_frame_pairs(kind, gx, hx, g_by_f, h_by_f, max_d):
    """Valid pairs ``{frame: (a, b, d)}`` of every frame with ``n * m <= DENSE_BLOCK / 16``
    under a built-in distance, all pairs of many frames evaluated at once (chunks of about
    DENSE_BLOCK / 4 pairs, some 40 MB): the same pairs and distances as
    :func:`_frame_pairs`, without a Python call per frame."""
    if kind == "callable" or gx.shape[1] == 0:
        return {}
    sel = [(fr, ga, h_by_f[fr]) for fr, ga in g_by_f.items()
           if fr in h_by_f and ga.size * h_by_f[fr].size <= DENSE_BLOCK // 16]
    block = max(DENSE_BLOCK // 4, 1)
    out = {}
    sizes = np.array([ga.size * ha.size for _, ga, ha in sel], np.int64)
    ends = np.cumsum(sizes)
    i = 0
    while i < len(sel):
        j = max(int(np.searchsorted(ends, ends[i] - sizes[i] + block, "right")), i + 1)
        chunk = sel[i:j]
        n = np.array([c[1].size for c in chunk], np.int64)
        m = np.array([c[2].size for c in chunk], np.int64)
        nm = n * m
        owner = np.repeat(np.arange(len(chunk)), nm)
        q = np.arange(owner.size) - np.repeat(np.cumsum(nm) - nm, nm)
        mo = m[owner]
        ia = q // mo
        ib = q - ia * mo
        gr = np.concatenate([c[1] for c in chunk])[(np.cumsum(n) - n)[owner] + ia]
        hr = np.concatenate([c[2] for c in chunk])[(np.cumsum(m) - m)[owner] + ib]
        if kind == "iou":  # IoU > 0 needs overlap in x (max_d < 1): test that first
            g0, h0 = gx[gr, 0], hx[hr, 0]
            with np.errstate(invalid="ignore", over="ignore"):
                pre = np.flatnonzero(np.minimum(g0 + gx[gr, 2], h0 + hx[hr, 2])
                                     - np.maximum(g0, h0) > 0)
            owner, ia, ib, gr, hr = owner[pre], ia[pre], ib[pre], gr[pre], hr[pre]
        d = _pair_distances(kind, gx[gr], hx[hr])
        with np.errstate(invalid="ignore"):
            keep = np.flatnonzero(np.isfinite(d) & (d <= max_d))
        cnt = np.bincount(owner[keep], minlength=len(chunk))
        if cnt.size and cnt.max() > MAX_PAIRS_PER_FRAME:
            raise _too_many_pairs(int(cnt.max()), f"frame {chunk[int(np.argmax(cnt))][0]}")
        ia, ib, d = ia[keep], ib[keep], d[keep]
        bounds = np.r_[0, np.cumsum(cnt)]
        for k, c in enumerate(chunk):
            s, e = bounds[k], bounds[k + 1]
            out[c[0]] = (ia[s:e], ib[s:e], d[s:e])
        i = j
    return out


# ------------------------------------------------------------------------ assignment


def _components(ia, ib, nr, nc):
    """Connected-component label of each edge of a bipartite graph (nr + nc nodes)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    adj = coo_matrix((np.ones(ia.size, np.int8), (ia, ib + nr)), shape=(nr + nc, nr + nc))
    _, labels = connected_components(adj, directed=False)
    return labels[ia]


def _sparse_min_matching(ia, ib, cost, nr, nc):
    """Matching of least ``Σ cost`` over sparse edges ``(ia, ib)`` (every ``cost < 0``; a
    node may stay unmatched at no cost).

    The bipartite graph is completed with one dummy partner per node (cost 0) and a
    zero-cost edge between the dummies of every real edge's two ends, so that a full
    matching always exists and costs the same as the real edges it contains; scipy's
    LAPJVsp (:func:`scipy.sparse.csgraph.min_weight_full_bipartite_matching`) solves it in
    memory linear in the number of edges. Returns the indices of the matched real edges.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import min_weight_full_bipartite_matching

    k = ia.size
    r = np.concatenate([ia, np.arange(nr), nr + np.arange(nc), nr + ib])
    c = np.concatenate([ib, nc + np.arange(nr), np.arange(nc), nc + ia])
    w = np.concatenate([np.asarray(cost, float), np.zeros(nr + nc + k)])
    w = w + (1.0 - min(float(w.min()), 0.0))  # > 0 (explicit zeros are no edges)
    n = nr + nc
    rows, cols = min_weight_full_bipartite_matching(coo_matrix((w, (r, c)),
                                                               shape=(n, n)).tocsr())
    real = (rows < nr) & (cols < nc)
    codes = ia.astype(np.int64) * nc + ib
    order = np.argsort(codes)
    pos = np.searchsorted(codes[order], rows[real].astype(np.int64) * nc + cols[real])
    return order[pos]


def _match_frame(ia, ib, d):
    """CLEAR-MOT step 2 on the valid pairs ``(ia, ib, d)`` left after step 1: the most
    matches, then the least total distance. Solved per connected component of the pairs
    (dense Hungarian when the component's matrix has <= DENSE_ASSIGNMENT entries, else
    sparse), so no (n, m) matrix of the frame is built. Returns the matched pairs' indices.
    """
    if ia.size == 0:
        return np.zeros(0, np.int64)
    ur, ra = np.unique(ia, return_inverse=True)
    uc, rb = np.unique(ib, return_inverse=True)
    if ur.size * uc.size <= SMALL_ASSIGNMENT:  # a typical frame: one small matrix
        lab = np.zeros(ia.size, np.int64)
    else:
        lab = _components(ra, rb, ur.size, uc.size)
    order = np.argsort(lab, kind="stable")
    _, start, cnt = np.unique(lab[order], return_index=True, return_counts=True)
    chosen = [order[start[cnt == 1]]]  # a component of one pair: take it
    for s, c in zip(start[cnt > 1].tolist(), cnt[cnt > 1].tolist()):
        e = order[s:s + c]
        rr, ri = np.unique(ra[e], return_inverse=True)
        cc, ci = np.unique(rb[e], return_inverse=True)
        de = d[e]
        lo = min(float(de.min()), 0.0)  # negative callable distances: shift (same argmin)
        de = de - lo
        kmin = min(rr.size, cc.size)
        big = 2.0 * (1.0 + float(de.max())) * kmin
        if rr.size * cc.size <= DENSE_ASSIGNMENT:
            sub = np.full((rr.size, cc.size), big)
            sub[ri, ci] = de
            eidx = np.full((rr.size, cc.size), -1, np.int64)
            eidx[ri, ci] = e
            r, c_ = linear_sum_assignment(sub)
            got = eidx[r, c_]
            chosen.append(got[got >= 0])
        else:
            # most matches first: each match is worth 2 * big more than any distance
            chosen.append(e[_sparse_min_matching(ri, ci, de - 2.0 * big, rr.size, cc.size)])
    return np.concatenate(chosen)


def _best_matching(gi, hi, w):
    """Indices of the edges of a one-to-one matching of the largest ``Σ w`` over sparse
    edges ``(gi, hi)`` with weights ``w > 0``, solved per connected component (dense
    Hungarian up to :data:`DENSE_ASSIGNMENT` entries, else sparse LAPJVsp)."""
    if gi.size == 0:
        return np.zeros(0, np.int64)
    ur, ra = np.unique(gi, return_inverse=True)
    uc, rb = np.unique(hi, return_inverse=True)
    if ur.size * uc.size <= SMALL_ASSIGNMENT:
        lab = np.zeros(gi.size, np.int64)
    else:
        lab = _components(ra, rb, ur.size, uc.size)
    order = np.argsort(lab, kind="stable")
    _, start, cnt = np.unique(lab[order], return_index=True, return_counts=True)
    chosen = [order[start[cnt == 1]]]
    for s, c in zip(start[cnt > 1].tolist(), cnt[cnt > 1].tolist()):
        e = order[s:s + c]
        rr, ri = np.unique(ra[e], return_inverse=True)
        cc, ci = np.unique(rb[e], return_inverse=True)
        if rr.size * cc.size <= DENSE_ASSIGNMENT:
            sub = np.zeros((rr.size, cc.size))
            sub[ri, ci] = w[e]
            eidx = np.full((rr.size, cc.size), -1, np.int64)
            eidx[ri, ci] = e
            r, c_ = linear_sum_assignment(sub, maximize=True)
            got = eidx[r, c_]
            chosen.append(got[got >= 0])
        else:
            chosen.append(e[_sparse_min_matching(ri, ci, -w[e].astype(float), rr.size,
                                                 cc.size)])
    return np.concatenate(chosen)


def _max_weight_matching(gi, hi, w):
    """Largest ``Σ w`` of a one-to-one matching over sparse edges (IDF1's IDTP)."""
    return int(w[_best_matching(gi, hi, w)].sum())


class _PairCounter:
    """Sparse counts of (gt id, hyp id) co-occurrences within the threshold (IDF1)."""

    def __init__(self, n_hyp_ids):
        self.h = int(n_hyp_ids)
        self.codes = np.zeros(0, np.int64)
        self.counts = np.zeros(0, np.int64)
        self.buf: list[np.ndarray] = []
        self.buf_n = 0

    def add(self, g_idx, h_idx):
        if g_idx.size:
            self.buf.append(g_idx.astype(np.int64) * self.h + h_idx.astype(np.int64))
            self.buf_n += g_idx.size
            if self.buf_n > max(COMPACT_EVERY, self.codes.size):
                self._compact()

    def _compact(self):
        if not self.buf:
            return
        new = np.concatenate(self.buf)
        self.buf, self.buf_n = [], 0
        u, cnt = np.unique(new, return_counts=True)
        codes = np.concatenate([self.codes, u])
        counts = np.concatenate([self.counts, cnt.astype(np.int64)])
        u2, inv2 = np.unique(codes, return_inverse=True)
        if u2.size > MAX_ID_PAIRS:
            raise ValueError(
                f"IDF1: more than {MAX_ID_PAIRS} distinct (gt id, hyp id) pairs co-occur "
                "within the threshold (MAX_ID_PAIRS); the identity matching would not fit "
                "in memory")
        self.codes = u2
        self.counts = np.bincount(inv2, weights=counts, minlength=u2.size).astype(np.int64)

    def result(self):
        self._compact()
        return self.codes // self.h, self.codes % self.h, self.counts


def _lookup(codes, want):
    """Position of each of ``want`` in the sorted ``codes``, -1 where absent."""
    if codes.size == 0:
        return np.full(want.size, -1, np.int64)
    pos = np.minimum(np.searchsorted(codes, want), codes.size - 1)
    return np.where(codes[pos] == want, pos, -1)


# ---------------------------------------------------------------------------- metrics


def _check_rows(frames, ids, feats, name):
    f = np.asarray(frames)
    i = np.asarray(ids)
    x = np.asarray(feats, dtype=float)
    if f.ndim != 1 or i.shape != f.shape:
        raise ValueError(f"{name}: frames and ids must be 1-D of equal length, got {f.shape} "
                         f"and {i.shape}")
    if x.ndim != 2 or x.shape[0] != f.shape[0]:
        raise ValueError(f"{name}: features must be ({f.shape[0]}, d), got {x.shape}")
    for nm, a in (("frames", f), ("ids", i)):
        if a.size and not np.issubdtype(a.dtype, np.integer):
            try:
                v = a.astype(float)
            except (TypeError, ValueError):
                raise ValueError(f"{name}: {nm} must be integers, got {a.dtype}") from None
            if not (np.all(np.isfinite(v)) and np.all(v == np.round(v))):
                raise ValueError(f"{name}: {nm} must be integers")
            if np.max(np.abs(v)) > MAX_INDEX:
                raise ValueError(f"{name}: {nm} must be integers of magnitude <= 2**53 "
                                 f"({MAX_INDEX}), got {v[np.argmax(np.abs(v))]:g}")
    f = f.astype(np.int64)
    i = i.astype(np.int64)
    k = _first_duplicate(f, i)
    if k is not None:
        raise ValueError(f"{name}: id {k[1]} appears more than once in frame {k[0]}")
    return f, i, x


def _first_duplicate(f, i):
    """The smallest ``(frame, id)`` that occurs more than once, or None (one sort)."""
    order = np.lexsort((i, f))
    fs, is_ = f[order], i[order]
    dup = np.flatnonzero((fs[1:] == fs[:-1]) & (is_[1:] == is_[:-1]))
    return (int(fs[dup[0]]), int(is_[dup[0]])) if dup.size else None


def _frame_index(frames):
    order = np.argsort(frames, kind="stable")
    uf, start = np.unique(frames[order], return_index=True)
    bounds = np.append(start, order.size)
    return {int(fr): order[bounds[k]:bounds[k + 1]] for k, fr in enumerate(uf)}


def _quiet_div(a, b) -> float:
    """``a / b`` as py-motmetrics' ``quiet_divide`` (NumPy): ±inf for ``a / 0``, NaN for
    ``0 / 0``."""
    if b:
        return a / b
    return float("nan") if a == 0 else math.copysign(math.inf, a)


def _check_frames(frames, data_frames):
    """Sorted unique frame numbers of the sequence (``frames=`` of :func:`mot_metrics`)."""
    f = np.asarray(list(frames) if not isinstance(frames, np.ndarray) else frames)
    if f.ndim != 1:
        raise ValueError(f"frames: expected a 1-D sequence of frame numbers, got shape "
                         f"{f.shape}")
    if f.size and not np.issubdtype(f.dtype, np.integer):
        try:
            v = f.astype(float)
        except (TypeError, ValueError):
            raise ValueError(f"frames: expected integers, got {f.dtype}") from None
        if not (np.all(np.isfinite(v)) and np.all(v == np.round(v))):
            raise ValueError("frames: expected integers")
        if np.max(np.abs(v)) > MAX_INDEX:
            raise ValueError(f"frames: integers of magnitude <= 2**53 ({MAX_INDEX}) expected")
        f = v
    f = np.unique(f.astype(np.int64))
    missing = np.setdiff1d(data_frames, f)
    if missing.size:
        raise ValueError(f"frames: frame {int(missing[0])} has rows but is not in frames "
                         f"({missing.size} such frame(s))")
    return f


def mot_metrics(gt_frames, gt_ids, gt_features, hyp_frames, hyp_ids, hyp_features, *,
                distance: str | Callable = "iou", threshold: float = 0.5, frames=None,
                max_switch_time: float = math.inf, continuity: str = "mutual",
                hota: bool = True, events: bool = False) -> MOTSummary:
    """CLEAR-MOT, IDF1, identity events and HOTA of a hypothesis sequence against ground
    truth.

    Memory grows with the number of rows and of valid (gt, hyp) pairs per frame, never with
    (boxes per frame)²: see the module docstring ("Sizes and memory") for the gating and
    the limits :data:`MAX_PAIRS_PER_FRAME` and :data:`MAX_ID_PAIRS`.

    Args:
        gt_frames, gt_ids: (n,) integers (magnitude <= 2**53), one row per ground-truth
            object instance (n may be 0: a sequence without ground truth).
        gt_features: (n, d) boxes ``(left, top, width, height)`` for ``"iou"``, points for
            ``"euclidean"``, anything a callable distance takes.
        hyp_frames, hyp_ids, hyp_features: the same for the tracker's output.
        distance: ``"iou"`` | ``"euclidean"`` | callable (see the module docstring).
        threshold: minimum IoU (``"iou"``) or maximum distance (others; also HOTA's ``d0``).
        frames: the sequence's frame numbers, including frames without any row (they count
            in ``num_frames``, as py-motmetrics counts every frame it is given); every frame
            with rows must be in it. Default: the frames that have rows.
        max_switch_time: a new match of an object last matched to another hypothesis is a
            switch only if the object was present at most this many frames earlier
            (py-motmetrics' ``max_switch_time``; default: always).
        continuity: step 1's rule (module docstring). ``"mutual"``: an object keeps its
            last hypothesis only while that hypothesis's last object is still it (CLEAR-MOT:
            the mapping stays one-to-one). ``"motmetrics"``: py-motmetrics 1.4.0's rule, an
            object takes its last hypothesis back even after it was matched to another
            object (the first such object in row order wins); the two differ only then, e.g.
            TUD-Campus frame 66: one TRANSFER more under ``"mutual"``, nothing else.
        hota: also compute HOTA and its parts (TrackEval; :mod:`~ds_jax.spatial._hota`);
            False leaves them NaN (and skips the pairs with IoU below the threshold).
        events: also return the event log (:class:`MOTEvents`) in ``events``.

    Returns:
        :class:`MOTSummary`.

    Raises:
        ValueError: bad shapes, duplicate (frame, id) rows, bad threshold, frames or
        max_switch_time, more valid pairs in one frame than :data:`MAX_PAIRS_PER_FRAME`, or
        more distinct co-occurring id pairs than :data:`MAX_ID_PAIRS`.

    Example:
        >>> b = [[0, 0, 10, 10]]
        >>> s = mot_metrics([1, 2], [7, 7], b * 2, [1, 2], [3, 4], b * 2)
        >>> s.mota, s.num_switches, s.idf1
        (0.5, 1, 0.5)
    """
    kind, fn, max_d = _distance_fn(distance, threshold)
    try:
        mst = float(max_switch_time)
    except (TypeError, ValueError):
        raise ValueError(f"max_switch_time: expected a number of frames >= 0, got "
                         f"{max_switch_time!r}") from None
    if not mst >= 0:
        raise ValueError(f"max_switch_time: expected a number of frames >= 0, got {mst}")
    if continuity not in CONTINUITY:
        raise ValueError(f"continuity: expected one of {CONTINUITY}, got {continuity!r}")
    mutual = continuity == "mutual"
    gf, gi, gx = _check_rows(gt_frames, gt_ids, gt_features, "gt")
    hf, hi, hx = _check_rows(hyp_frames, hyp_ids, hyp_features, "hyp")
    if kind == "iou":
        for nm, x in (("gt", gx), ("hyp", hx)):
            if x.shape[1] != 4:
                raise ValueError(f"{nm}: the IoU distance needs (n, 4) boxes (left, top, "
                                 f"width, height), got {x.shape}")
    elif kind == "euclidean" and hf.size and gf.size and gx.shape[1] != hx.shape[1]:
        raise ValueError(f"hyp: points of dimension {hx.shape[1]}, but gt has "
                         f"{gx.shape[1]}")
    g_by_f, h_by_f = _frame_index(gf), _frame_index(hf)
    data_frames = np.asarray(sorted(set(g_by_f) | set(h_by_f)), np.int64)
    n_frames = (data_frames.size if frames is None else
                _check_frames(frames, data_frames).size)
    g_uid, g_inv = np.unique(gi, return_inverse=True)
    h_uid, h_inv = np.unique(hi, return_inverse=True)
    g_inv, h_inv = g_inv.reshape(-1), h_inv.reshape(-1)
    n_g, n_h = g_uid.size, h_uid.size
    tp = _PairCounter(n_h)  # IDF1 co-occurrences, sparse
    hp = _HOTAPairs(g_inv, h_inv) if hota else None
    # HOTA keeps every pair of similarity > 0 (IoU > 0): a superset of the CLEAR pairs
    gate = float(np.nextafter(1.0, 0.0)) if (hota and kind == "iou") else max_d
    # state per id index: the last hypothesis of an object, the last object of a hypothesis
    # (-1: never matched), the frame where an object was last present
    last_h = np.full(n_g, -1, np.int64)
    last_o = np.full(n_h, -1, np.int64)
    last_seen = np.zeros(n_g, np.int64)
    col_of = np.full(n_h, -1, np.int64)  # column of a hypothesis in the current frame
    matched = np.zeros(gf.size, bool)  # per gt row
    fn_n = fp_n = sw = nm = n_tr = n_asc = n_mig = 0
    dsum = 0.0
    empty = np.zeros(0, np.int64)
    log: list[tuple] = []
    small = _small_frame_pairs(kind, gx, hx, g_by_f, h_by_f, gate)
    for fr in data_frames.tolist():
        ga, ha = g_by_f.get(fr, empty), h_by_f.get(fr, empty)
        n, m = ga.size, ha.size
        gix, hix = g_inv[ga], h_inv[ha]
        pa, pb, pd = small.pop(fr) if fr in small else _frame_pairs(
            kind, fn, gx[ga], hx[ha], gate, f"frame {fr}")
        if hp is not None:
            sim = similarity(kind, pd, max_d)
            k = np.flatnonzero(sim > 0)
            hp.add(pa[k], pb[k], ga[pa[k]], ha[pb[k]], sim[k], n, m)
        if gate != max_d:
            k = np.flatnonzero(pd <= max_d)
            pa, pb, pd = pa[k], pb[k], pd[k]
        tp.add(gix[pa], hix[pb])
        mm = max(m, 1)
        codes = pa * mm + pb  # sorted, as the pairs are sorted by (a, b)
        g_used = np.zeros(n, bool)
        h_used = np.zeros(m, bool)
        col_of[hix] = np.arange(m)
        # 1. keep the previous correspondences that are still valid
        a1 = np.flatnonzero(last_h[gix] >= 0)
        hprev = last_h[gix[a1]]
        b1 = col_of[hprev]
        ok = b1 >= 0  # the hypothesis is present (col_of is reset after each frame)
        if mutual:
            ok &= last_o[hprev] == gix[a1]
        a1, b1 = a1[ok], b1[ok]
        k1 = _lookup(codes, a1 * mm + b1)
        ok = k1 >= 0
        a1, b1, k1 = a1[ok], b1[ok], k1[ok]
        if not mutual and a1.size:  # two objects may claim one hypothesis: the first wins
            first = np.sort(np.unique(b1, return_index=True)[1])
            a1, b1, k1 = a1[first], b1[first], k1[first]
        g_used[a1] = True
        h_used[b1] = True
        if events:
            log += [(fr, "MATCH", g, h, d) for g, h, d in
                    zip(gi[ga[a1]].tolist(), hi[ha[b1]].tolist(), pd[k1].tolist())]
        rest = ~g_used[pa] & ~h_used[pb]
        k2 = np.zeros(0, np.int64)
        if np.any(rest):  # 2. Hungarian on the rest, per connected component
            e = np.flatnonzero(rest)
            k2 = np.sort(e[_match_frame(pa[e], pb[e], pd[e])])
            for k in k2.tolist():
                a, b = int(pa[k]), int(pb[k])
                g, h = int(gix[a]), int(hix[b])
                # 3. mismatch: py-motmetrics' SWITCH (and ASCEND), TRANSFER (and MIGRATE)
                lh, lo = int(last_h[g]), int(last_o[h])
                switch = lh >= 0 and lh != h and fr - int(last_seen[g]) <= mst
                ascend = switch and lo < 0
                transfer = lo >= 0 and lo != g
                migrate = transfer and lh < 0
                sw += switch
                n_asc += ascend
                n_tr += transfer
                n_mig += migrate
                if events:
                    ev = (int(gi[ga[a]]), int(hi[ha[b]]), float(pd[k]))
                    log += [(fr, t, *ev) for t, on in (("ASCEND", ascend),
                            ("MIGRATE", migrate), ("TRANSFER", transfer),
                            ("SWITCH" if switch else "MATCH", True)) if on]
            g_used[pa[k2]] = True
            h_used[pb[k2]] = True
        ka = np.concatenate([k1, k2])
        last_h[gix[pa[ka]]] = hix[pb[ka]]
        last_o[hix[pb[ka]]] = gix[pa[ka]]
        dsum += float(pd[k1].sum()) + float(pd[k2].sum())
        matched[ga[pa[ka]]] = True
        last_seen[gix] = fr
        col_of[hix] = -1
        nm += ka.size
        fn_n += n - ka.size
        fp_n += m - ka.size
        if events:
            log += [(fr, "MISS", g, math.nan, math.nan) for g in gi[ga[~g_used]].tolist()]
            log += [(fr, "FP", math.nan, h, math.nan) for h in hi[ha[~h_used]].tolist()]

    n_gt, n_hyp = int(gf.size), int(hf.size)
    idtp = _max_weight_matching(*tp.result())
    present = np.bincount(g_inv, minlength=n_g)
    ratio = np.bincount(g_inv, weights=matched, minlength=n_g) / np.maximum(present, 1)
    mt = int(np.sum(ratio >= MOSTLY_TRACKED))
    ml = int(np.sum(ratio < MOSTLY_LOST))
    pt = n_g - mt - ml
    order = np.lexsort((gf, g_inv))  # rows per object in frame order
    s, o = matched[order], g_inv[order]
    new_run = s & np.r_[True, (o[1:] != o[:-1]) | ~s[:-1]] if s.size else s
    runs = np.bincount(o[new_run], minlength=n_g)
    frag = int(np.sum(np.maximum(runs - 1, 0)))
    if hp is not None:
        hres = hp.result(MAX_ID_PAIRS)
        hm = hres.means()
    else:
        hres, hm = None, dict.fromkeys(HOTA_SCORES, math.nan)
    ev = None
    if events:
        ev = MOTEvents(frame=np.asarray([r[0] for r in log], np.int64),
                       type=np.asarray([r[1] for r in log], dtype="<U8"),
                       oid=np.asarray([r[2] for r in log], float),
                       hid=np.asarray([r[3] for r in log], float),
                       distance=np.asarray([r[4] for r in log], float))
    return MOTSummary(
        mota=1.0 - _quiet_div(fn_n + fp_n + sw, n_gt),
        motp=dsum / nm if nm else float("nan"),
        idf1=_quiet_div(2.0 * idtp, n_gt + n_hyp), idp=idtp / n_hyp if n_hyp else 0.0,
        idr=_quiet_div(float(idtp), n_gt), idtp=idtp, idfp=n_hyp - idtp, idfn=n_gt - idtp,
        num_switches=sw, num_false_positives=fp_n, num_misses=fn_n, num_matches=nm,
        num_objects=n_gt, num_predictions=n_hyp, num_frames=int(n_frames),
        num_unique_objects=int(n_g), num_unique_predictions=int(n_h),
        mostly_tracked=mt, partially_tracked=pt, mostly_lost=ml, num_fragmentations=frag,
        precision=nm / n_hyp if n_hyp else 0.0, recall=_quiet_div(float(nm), n_gt),
        moda=1.0 - _quiet_div(fn_n + fp_n, n_gt), num_detections=nm, num_transfer=n_tr,
        num_ascend=n_asc, num_migrate=n_mig, **hm, hota_alpha=hres, events=ev)


def write_mot_events(path, events: MOTEvents) -> None:
    """Write an event log as CSV ``frame,type,oid,hid,distance`` (empty where absent)."""
    if not isinstance(events, MOTEvents):
        raise TypeError(f"events: expected a MOTEvents, got {type(events).__name__}")

    def num(v, fmt):
        return "" if not math.isfinite(v) else format(v, fmt)

    lines = ["frame,type,oid,hid,distance"]
    lines += [f"{f},{t},{num(o, '.0f')},{num(h, '.0f')},{num(d, '.17g')}"
              for f, t, o, h, d in zip(events.frame.tolist(), events.type.tolist(),
                                       events.oid.tolist(), events.hid.tolist(),
                                       events.distance.tolist(), strict=True)]
    p = pathlib.Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    atomic_text(p, "\n".join(lines) + "\n")


def evaluate_mot(gt: MOTData, hyp: MOTData, *, distance: str | Callable = "iou",
                 threshold: float = 0.5, **options) -> MOTSummary:
    """:func:`mot_metrics` of two :class:`MOTData` (boxes for ``"iou"``, ``xyz`` for
    ``"euclidean"``; a callable distance gets the boxes); ``options``: ``frames``,
    ``max_switch_time``, ``hota``, ``events`` of :func:`mot_metrics`."""
    for name, d in (("gt", gt), ("hyp", hyp)):
        if not isinstance(d, MOTData):
            raise TypeError(f"{name}: expected a MOTData, got {type(d).__name__}")
    if distance == "euclidean":
        for name, d in (("gt", gt), ("hyp", hyp)):
            if d.frame.size and (not np.all(np.isfinite(d.xyz)) or np.all(d.xyz == -1)):
                raise ValueError(f"{name}: the Euclidean distance needs finite x, y, z columns "
                                 "(8-10); this file has none or only -1 (2D MOTChallenge)")
        gfeat, hfeat = gt.xyz, hyp.xyz
    else:
        if distance == "iou":
            for name, d in (("gt", gt), ("hyp", hyp)):
                if d.frame.size and np.all(d.box == -1):
                    raise ValueError(f"{name}: the IoU distance needs boxes (columns 3-6); "
                                     "this file has only -1 (no box): use the euclidean "
                                     "distance on x, y, z")
        gfeat, hfeat = gt.box, hyp.box
    return mot_metrics(gt.frame, gt.id, gfeat, hyp.frame, hyp.id, hfeat, distance=distance,
                       threshold=threshold, **options)


def tokens_without_velocity(has_velocity, mask=None) -> float:
    """ch.5 Table 2's error share: tokens without speed/direction/acceleration / all tokens.

    Args:
        has_velocity: bool array (any shape), e.g. ``SyntaxResult.has_velocity`` of a
            sequence of a dynamic object's tokens.
        mask: same shape, the tokens that count (e.g. ``SyntaxResult.dynamic``); default all.

    Returns:
        The share in [0, 1] (ch.5 reports it in %, 4.835 % on average).

    Raises:
        ValueError: no tokens, or shapes differ.
    """
    hv = np.asarray(has_velocity)
    if hv.dtype != bool:
        raise TypeError(f"has_velocity: expected a bool array, got {hv.dtype}")
    m = np.ones(hv.shape, bool) if mask is None else np.asarray(mask)
    if m.shape != hv.shape or m.dtype != bool:
        raise ValueError(f"mask: expected a bool array of shape {hv.shape}, got {m.dtype} "
                         f"{m.shape}")
    n = int(m.sum())
    if n == 0:
        raise ValueError("no tokens to count (mask is all False or empty)")
    return float(np.sum(m & ~hv)) / n


# -------------------------------------------------------------------------------- io


def read_mot(source) -> MOTData:
    """Read a MOTChallenge CSV file (a path, or the text itself when it has a newline).

    Rows ``frame, id, bb_left, bb_top, bb_width, bb_height[, conf[, x, y, z]]``; commas or
    whitespace separate values; blank lines and ``#`` comments are skipped. Missing columns:
    ``conf`` = 1, ``x, y, z`` = NaN. Columns past the 10th are ignored. (MOT16/17 ground
    truth puts class and visibility in columns 8-9: do not use ``"euclidean"`` on those.)
    Frame and id are integers of magnitude <= 2**53 (exact in float64). A box of zero or
    negative width or height is kept, with one :class:`~ds_jax.spatial._io.DataWarning` per
    file giving the count and the first line (such a box never matches under ``"iou"``);
    the box ``-1, -1, -1, -1`` (no box, as :func:`write_mot` writes for 3D-only rows) is
    not counted. Plain files (comma-separated rows of 6-10 numbers, all alike, without
    comments or questionable rows) are parsed by NumPy's C reader (about 4x faster), the
    rest line by line; both give the same data.

    Raises:
        FileNotFoundError: no such file. ValueError: a malformed row, NaN or inf, a
        non-integer or out-of-range frame or id (file, line and value named), duplicate
        (frame, id).
    """
    from ._io import DataWarning, _read_lines, _require_file

    if isinstance(source, pathlib.Path) or (isinstance(source, str) and "\n" not in source):
        p = _require_file(source, "file")
        lines, where = _read_lines(p), str(p)
    elif isinstance(source, str):
        lines, where = source.splitlines(), "<text>"
    else:
        raise TypeError(f"source: expected a path or the file's text, got "
                        f"{type(source).__name__}")
    fast = _read_mot_fast(lines)
    if fast is not None:
        return fast
    buf = array.array("d")
    line_of: list[int] = []
    n_bad, first_bad = 0, 0
    for ln, line in enumerate(lines, 1):
        s = line.split("#", 1)[0].strip()
        if not s:
            continue
        toks = [t for t in s.replace(",", " ").split() if t]
        try:
            vals = [float(t) for t in toks]
        except ValueError:
            raise ValueError(f"{where}:{ln}: not a row of numbers: {line.strip()[:80]!r}") \
                from None
        if len(vals) < 6:
            raise ValueError(f"{where}:{ln}: expected at least 6 columns (frame, id, bb_left, "
                             f"bb_top, bb_width, bb_height), got {len(vals)}")
        vals = vals[:10]
        if not all(math.isfinite(v) for v in vals):
            raise ValueError(f"{where}:{ln}: NaN or inf in a row")
        for name, v, tok in (("frame", vals[0], toks[0]), ("id", vals[1], toks[1])):
            if v != round(v):
                raise ValueError(f"{where}:{ln}: frame and id must be integers, got "
                                 f"{name} {tok[:40]!r}")
            try:
                exact = int(tok)  # an integer literal: its exact value, not the float's
            except ValueError:
                exact = v
            if abs(exact) > MAX_INDEX:
                raise ValueError(f"{where}:{ln}: {name} {tok[:40]} is out of range (integers "
                                 f"of magnitude <= 2**53 = {MAX_INDEX})")
        if (vals[4] <= 0 or vals[5] <= 0) and vals[2:6] != [-1.0, -1.0, -1.0, -1.0]:
            n_bad += 1
            first_bad = first_bad or ln
        buf.extend(vals + [math.nan] * (10 - len(vals)))
        line_of.append(ln)
    if n_bad:
        import warnings

        warnings.warn(f"{where}: {n_bad} box(es) of zero or negative width or height (the "
                      f"first on line {first_bad}); they never match under the IoU distance",
                      DataWarning, stacklevel=2)
    a = np.frombuffer(buf, dtype=float).reshape(-1, 10) if len(buf) else np.zeros((0, 10))
    data = _mot_data(a)
    if _first_duplicate(data.frame, data.id) is not None:  # name the lines (slower)
        key = np.stack([data.frame, data.id], axis=1)
        _, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
        dup = np.flatnonzero(first[inv.reshape(-1)] != np.arange(key.shape[0]))
        if dup.size:
            k = int(dup[0])
            raise ValueError(f"{where}:{line_of[k]}: id {data.id[k]} appears more than once "
                             f"in frame {data.frame[k]} (first on line "
                             f"{line_of[int(first[inv.reshape(-1)[k]])]})")
    return data


def _mot_data(a) -> MOTData:
    """MOTData of parsed rows ``a (n, 10)`` (NaN for missing columns)."""
    conf = np.where(np.isnan(a[:, 6]), 1.0, a[:, 6])
    return MOTData(frame=a[:, 0].astype(np.int64), id=a[:, 1].astype(np.int64),
                   box=a[:, 2:6].copy(), conf=conf, xyz=a[:, 7:10].copy())


def _read_mot_fast(lines) -> MOTData | None:
    """:func:`read_mot`'s result for a plain file (comma-separated rows of 6-10 numbers,
    all alike, no comments, nothing questionable) parsed by NumPy's C reader; None for
    anything else, which the line-by-line reader then parses (and explains)."""
    import io
    import warnings

    if not lines:
        return None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            a = np.loadtxt(io.StringIO("\n".join(lines)), delimiter=",", comments=None,
                           ndmin=2, dtype=float)
    except (ValueError, UserWarning):
        return None
    if a.shape[0] == 0 or a.shape[1] < 6 or not np.all(np.isfinite(a)):
        return None
    a = a[:, :10]
    fi = a[:, :2]
    if np.any(fi != np.round(fi)) or np.any(np.abs(fi) >= MAX_INDEX):
        return None  # (the exact integer check is the slow reader's)
    box = a[:, 2:6]
    if np.any(((box[:, 2] <= 0) | (box[:, 3] <= 0)) & ~np.all(box == -1, axis=1)):
        return None  # the slow reader's warning names the line
    if a.shape[1] < 10:
        a = np.concatenate([a, np.full((a.shape[0], 10 - a.shape[1]), np.nan)], axis=1)
    data = _mot_data(a)
    return None if _first_duplicate(data.frame, data.id) is not None else data


def write_mot(path, frame, ids, box=None, *, conf=None, xyz=None) -> None:
    """Write MOTChallenge rows ``frame, id, bb_left, bb_top, bb_width, bb_height, conf, x, y,
    z`` (box -1 when None, conf 1, xyz -1 when None); e.g. a tracker's ``det_id`` per frame."""
    f = np.asarray(frame).reshape(-1)
    n = f.size
    i = np.asarray(ids).reshape(-1)
    b = np.full((n, 4), -1.0) if box is None else np.asarray(box, dtype=float).reshape(n, 4)
    c = np.ones(n) if conf is None else np.asarray(conf, dtype=float).reshape(n)
    x = np.full((n, 3), -1.0) if xyz is None else np.asarray(xyz, dtype=float).reshape(n, 3)
    if i.shape != (n,):
        raise ValueError(f"ids: expected {n} values, got {i.shape}")
    lines = [f"{int(f[k])},{int(i[k])},{b[k, 0]:.6g},{b[k, 1]:.6g},{b[k, 2]:.6g},{b[k, 3]:.6g},"
             f"{c[k]:.6g},{x[k, 0]:.9g},{x[k, 1]:.9g},{x[k, 2]:.9g}" for k in range(n)]
    p = pathlib.Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    atomic_text(p, "\n".join(lines) + ("\n" if lines else ""))
