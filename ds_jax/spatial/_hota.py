"""HOTA (Luiten et al., "HOTA: a higher order metric for evaluating multi-object tracking",
IJCV 2021) with TrackEval's definitions, on the sparse per-frame pairs of
:func:`~ds_jax.spatial._metrics.mot_metrics`.

Similarity ``S`` of a (ground truth, hypothesis) pair: the IoU for boxes; for distances
(3D points, a callable) ``S = max(0, 1 - d / d0)`` with ``d0`` the ``threshold`` of
:func:`~ds_jax.spatial._metrics.mot_metrics` (a pair at distance ``d`` counts for
``α <= 1 - d / d0``; ``d0 = 0``: ``S = 1`` for ``d = 0``, else 0). Only pairs with
``S > 0`` are kept: every other pair contributes nothing to TrackEval's sums.

For one sequence (TrackEval ``HOTA.eval_sequence``):

1. per frame, ``S_iou = S / (Σ_row S + Σ_col S - S)``; ``A(g, h) = Σ_t S_iou / (n_g + n_h -
   Σ_t S_iou)`` over all frames (``n_g``, ``n_h``: frames where the id is present);
2. per frame, the one-to-one matching of the largest ``Σ A(g, h) · S`` (Hungarian); at each
   ``α`` in :data:`HOTA_ALPHAS` (0.05, 0.10, …, 0.95) a matched pair with ``S >= α`` is a
   TP, the rest of the frame's rows FN / FP; ``LocA`` sums the TPs' ``S``;
3. per ``α``, with ``c(g, h)`` the TPs of a pair: ``AssA = Σ c² / (n_g + n_h - c) / TP``,
   ``AssRe = Σ c² / n_g / TP``, ``AssPr = Σ c² / n_h / TP``, ``DetA = TP / (TP + FN + FP)``,
   ``DetRe = TP / (TP + FN)``, ``DetPr = TP / (TP + FP)``, ``LocA = Σ S / TP`` (1 when no
   TP), ``HOTA = sqrt(DetA · AssA)`` (TrackEval's ``max(1, ·)`` guards on every divisor).

The scores are the means over the 19 ``α``. Sequences combine as TrackEval's
``combine_sequences`` does (:func:`combine_hota`): TP, FN, FP summed per ``α``; AssA, AssRe,
AssPr and LocA averaged weighted by each sequence's TP.

Frames of at most :data:`~ds_jax.spatial._metrics.SMALL_ASSIGNMENT` pairs are solved as
the frame's full matrix by ``scipy.optimize.linear_sum_assignment``, as TrackEval does (same
choice among equal-score matchings); larger ones per connected component of the pairs.
Memory: 40 bytes per kept pair are held over the whole sequence (both passes need them);
the peak while the scores are computed is about 190 bytes per kept pair (measured: 61,971
pairs of a 1,000-frame, 50-object sequence, 11.7 MB over ``hota=False``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.optimize import linear_sum_assignment

HOTA_ALPHAS = np.arange(0.05, 0.99, 0.05)  # TrackEval's localisation thresholds (19)
_EPS = np.finfo(float).eps


class HOTAResult(NamedTuple):
    """HOTA and its parts per localisation threshold (TrackEval's fields); every array is
    ``(19,)``, one entry per :data:`HOTA_ALPHAS`."""

    alpha: np.ndarray  # (19,) localisation thresholds
    hota: np.ndarray  # (19,) sqrt(DetA · AssA)
    deta: np.ndarray  # (19,) TP / (TP + FN + FP)
    assa: np.ndarray  # (19,) association accuracy
    loca: np.ndarray  # (19,) mean similarity of the TPs
    detre: np.ndarray  # (19,) TP / (TP + FN)
    detpr: np.ndarray  # (19,) TP / (TP + FP)
    assre: np.ndarray  # (19,) association recall
    asspr: np.ndarray  # (19,) association precision
    tp: np.ndarray  # (19,) int
    fn: np.ndarray  # (19,) int
    fp: np.ndarray  # (19,) int

    def means(self) -> dict:
        """``{"hota": …, "deta": …, …}``: each score averaged over the 19 thresholds."""
        return {k: float(np.mean(getattr(self, k))) for k in HOTA_SCORES}


#: The per-threshold scores of :class:`HOTAResult` (``means()``'s keys), in report order.
HOTA_SCORES = ("hota", "deta", "assa", "loca", "detre", "detpr", "assre", "asspr")


def _final(tp, fn, fp, assa, assre, asspr, loca) -> HOTAResult:
    deta = tp / np.maximum(1, tp + fn + fp)
    return HOTAResult(alpha=HOTA_ALPHAS.copy(), hota=np.sqrt(deta * assa), deta=deta, assa=assa,
                      loca=loca, detre=tp / np.maximum(1, tp + fn),
                      detpr=tp / np.maximum(1, tp + fp), assre=assre, asspr=asspr,
                      tp=tp.astype(np.int64), fn=fn.astype(np.int64), fp=fp.astype(np.int64))


def combine_hota(results) -> HOTAResult:
    """HOTA of several sequences together, as TrackEval's ``combine_sequences``: TP, FN and
    FP summed per threshold, AssA / AssRe / AssPr / LocA averaged weighted by TP.

    Raises:
        TypeError: an item is not a :class:`HOTAResult`. ValueError: no results.
    """
    rs = list(results)
    if not rs:
        raise ValueError("results: expected at least one HOTAResult")
    for r in rs:
        if not isinstance(r, HOTAResult):
            raise TypeError(f"results: expected HOTAResult items, got {type(r).__name__}")
    tp = sum(r.tp for r in rs).astype(float)
    fn = sum(r.fn for r in rs).astype(float)
    fp = sum(r.fp for r in rs).astype(float)

    def wav(name):
        return sum(getattr(r, name) * r.tp for r in rs) / np.maximum(1.0, tp)

    loca = np.maximum(1e-10, sum(r.loca * r.tp for r in rs)) / np.maximum(1e-10, tp)
    return _final(tp, fn, fp, wav("assa"), wav("assre"), wav("asspr"), loca)


class _HOTAPairs:
    """Collects the kept pairs of each frame during the CLEAR-MOT pass; :meth:`result` runs
    HOTA's two passes on them."""

    def __init__(self, gt_idx, hyp_idx):
        """``gt_idx`` / ``hyp_idx``: the id index (0..ids-1) of every gt / hyp row."""
        self.g_idx = np.asarray(gt_idx, np.int64)
        self.h_idx = np.asarray(hyp_idx, np.int64)
        self.nh = int(self.h_idx.max()) + 1 if self.h_idx.size else 1
        self.frames: list[tuple] = []  # (a, b, gt rows, hyp rows, sim, n, m), frames with pairs

    def add(self, a, b, g_rows, h_rows, sim, n, m):
        """One frame: local rows ``a`` (gt) / ``b`` (hyp), their rows in the whole sequence,
        the similarity ``S > 0`` of each pair."""
        if a.size:
            self.frames.append((a, b, g_rows, h_rows, sim, n, m))

    def result(self, max_id_pairs) -> HOTAResult:
        from ._metrics import SMALL_ASSIGNMENT, _best_matching

        gc = np.bincount(self.g_idx).astype(float) if self.g_idx.size else np.zeros(0)
        hc = np.bincount(self.h_idx, minlength=self.nh).astype(float)
        nal = HOTA_ALPHAS.size
        m_codes, m_sims = [], []
        if self.frames:
            g_rows = np.concatenate([f[2] for f in self.frames])
            h_rows = np.concatenate([f[3] for f in self.frames])
            sim = np.concatenate([f[4] for f in self.frames])
            # pass 1: S_iou per frame (a row's sum is its frame's), summed per id pair
            rs = np.bincount(g_rows, weights=sim, minlength=self.g_idx.size)
            cs = np.bincount(h_rows, weights=sim, minlength=self.h_idx.size)
            den = rs[g_rows] + cs[h_rows] - sim
            w = np.where(den > _EPS, sim / np.where(den > _EPS, den, 1.0), 0.0)
            codes = self.g_idx[g_rows] * self.nh + self.h_idx[h_rows]
            u, inv = np.unique(codes, return_inverse=True)
            if u.size > max_id_pairs:
                raise ValueError(
                    f"HOTA: more than {max_id_pairs} distinct (gt id, hyp id) pairs overlap "
                    "(MAX_ID_PAIRS); the global alignment would not fit in memory")
            pmc = np.bincount(inv, weights=w, minlength=u.size)
            align = pmc / (gc[u // self.nh] + hc[u % self.nh] - pmc)
            score_all = align[inv] * sim
            start = 0
            for a, b, _, _, _, n, m in self.frames:  # pass 2: matching per frame
                sl = slice(start, start + a.size)
                start += a.size
                score = score_all[sl]
                if n * m <= SMALL_ASSIGNMENT:  # the frame's full matrix, as TrackEval
                    full = np.zeros((n, m))
                    full[a, b] = score
                    edge = np.full((n, m), -1, np.int64)
                    edge[a, b] = np.arange(a.size)
                    k = edge[linear_sum_assignment(full, maximize=True)]
                    k = k[k >= 0]
                else:
                    k = _best_matching(a, b, score)
                m_codes.append(codes[sl][k])
                m_sims.append(sim[sl][k])
        mc_codes = np.concatenate(m_codes) if m_codes else np.zeros(0, np.int64)
        ms = np.concatenate(m_sims) if m_sims else np.zeros(0)
        thr = HOTA_ALPHAS - _EPS  # TrackEval: S >= alpha - eps
        srt = np.sort(ms)
        first = np.searchsorted(srt, thr, side="left")  # the TPs at each alpha: srt[first:]
        tp = (srt.size - first).astype(float)
        csum = np.concatenate([[0.0], np.cumsum(srt)])
        loca = np.maximum(1e-10, csum[-1] - csum[first]) / np.maximum(1e-10, tp)
        u, inv = np.unique(mc_codes, return_inverse=True)
        cnt = np.stack([np.bincount(inv, weights=ms >= t, minlength=u.size) for t in thr],
                       axis=1) if u.size else np.zeros((0, nal))
        g, h = gc[u // self.nh][:, None], hc[u % self.nh][:, None]
        c2 = cnt * cnt
        div = np.maximum(1.0, tp)
        assa = (c2 / np.maximum(1.0, g + h - cnt)).sum(0) / div
        assre = (c2 / np.maximum(1.0, g)).sum(0) / div
        asspr = (c2 / np.maximum(1.0, h)).sum(0) / div
        return _final(tp, self.g_idx.size - tp, self.h_idx.size - tp, assa, assre, asspr,
                      loca)


def similarity(kind: str, d, d0: float):
    """HOTA similarity of distances ``d`` (see the module docstring): ``1 - d`` for
    ``"iou"`` (d = 1 - IoU), else ``min(1, max(0, 1 - d / d0))``."""
    d = np.asarray(d, float)
    if kind == "iou":
        return 1.0 - d
    if d0 > 0:
        return np.clip(1.0 - d / d0, 0.0, 1.0)
    return np.where(d <= 0, 1.0, 0.0)
