"""MOT metrics (ds_jax.spatial._metrics, _cli_mot) on hand-counted sequences.

Every expected value below is counted by hand from the CLEAR-MOT definitions (Bernardin &
Stiefelhagen 2008) and IDF1 (Ristani et al. 2016); IDF1 is also checked against a brute-force
enumeration of all one-to-one trajectory matchings, and the thesis's share of tokens without
velocity against ch.5 Table 2.
"""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

from ds_jax.spatial import _cli_mot
from ds_jax.spatial._metrics import (
    MOTData,
    evaluate_mot,
    iou_matrix,
    mot_metrics,
    read_mot,
    tokens_without_velocity,
    write_mot,
)


def _rows(spec):
    """{frame: [(id, x), ...]} -> frames, ids, 1-D points (n, 1)."""
    f, i, x = [], [], []
    for fr, items in spec.items():
        for oid, pos in items:
            f.append(fr)
            i.append(oid)
            x.append([pos])
    return np.array(f), np.array(i), np.array(x, float).reshape(-1, 1)


def _run(gt, hyp, thr=0.5):
    return mot_metrics(*_rows(gt), *_rows(hyp), distance="euclidean", threshold=thr)


def test_swap_counts_two_switches_once():
    # o1 at 0, o2 at 3; h1/h2 follow them for 2 frames, then exchange objects for 2 frames
    gt = {t: [(1, 0.0), (2, 3.0)] for t in range(1, 5)}
    hyp = {1: [(1, 0.1), (2, 3.1)], 2: [(1, 0.0), (2, 3.0)],
           3: [(1, 3.2), (2, 0.2)], 4: [(1, 3.0), (2, 0.0)]}
    s = _run(gt, hyp)
    assert (s.num_switches, s.num_false_positives, s.num_misses) == (2, 0, 0)
    assert s.num_matches == 8 and s.num_objects == 8 and s.num_frames == 4
    assert s.mota == pytest.approx(1 - 2 / 8)
    assert s.motp == pytest.approx((0.1 + 0.1 + 0 + 0 + 0.2 + 0.2 + 0 + 0) / 8)
    # IDF1: every gt/hyp pair co-occurs in 2 frames -> IDTP = 4 of 8 + 8
    assert (s.idtp, s.idfp, s.idfn) == (4, 4, 4) and s.idf1 == pytest.approx(0.5)
    assert s.mostly_tracked == 2 and s.num_fragmentations == 0


def test_previous_match_is_kept_while_valid():
    # frame 2: h2 is nearer o1 than h1, but h1 is still within 0.5 -> keep (o1, h1), h2 FP
    gt = {1: [(1, 0.0)], 2: [(1, 0.0)], 3: [(1, 0.0)]}
    hyp = {1: [(1, 0.05)], 2: [(1, 0.4), (2, 0.1)], 3: [(1, 0.6), (2, 0.1)]}
    s = _run(gt, hyp)
    # frame 3: h1 leaves the gate (0.6) -> o1 takes h2: one switch
    assert (s.num_matches, s.num_false_positives, s.num_misses, s.num_switches) == (3, 2, 0, 1)
    assert s.motp == pytest.approx((0.05 + 0.4 + 0.1) / 3)
    assert s.mota == pytest.approx(1 - (0 + 2 + 1) / 3)
    assert s.precision == pytest.approx(3 / 5) and s.recall == pytest.approx(1.0)


def test_lost_and_recovered_with_new_id_is_a_switch():
    gt = {t: [(7, 0.0)] for t in range(1, 5)}
    hyp = {1: [(1, 0.0)], 2: [(1, 0.0)], 4: [(3, 0.0)]}  # missed in frame 3
    s = _run(gt, hyp)
    assert (s.num_misses, s.num_switches, s.num_false_positives) == (1, 1, 0)
    assert s.mota == pytest.approx(0.5)
    assert s.num_fragmentations == 1  # matched, matched, lost, matched
    assert (s.mostly_tracked, s.partially_tracked, s.mostly_lost) == (0, 1, 0)  # 3/4 < 80 %
    assert s.idtp == 2 and s.idf1 == pytest.approx(2 * 2 / (4 + 3))
    # the same id coming back after the gap is no switch
    s2 = _run(gt, {1: [(1, 0.0)], 2: [(1, 0.0)], 4: [(1, 0.0)]})
    assert s2.num_switches == 0 and s2.num_fragmentations == 1 and s2.idf1 == pytest.approx(
        6 / 7)


def test_hungarian_maximises_matches():
    # nearest-first would take (o1, h1) = 0.1 and leave o2 unmatched; Hungarian matches both
    gt = {1: [(1, 0.0), (2, 0.55)]}
    hyp = {1: [(1, 0.1), (2, -0.45)]}
    s = _run(gt, hyp)
    assert (s.num_matches, s.num_misses, s.num_false_positives) == (2, 0, 0)
    assert s.motp == pytest.approx(0.45)


def test_iou_distance_and_empty_frames():
    a = np.array([[0.0, 0.0, 10.0, 10.0]])
    assert iou_matrix(a, [[5.0, 0.0, 10.0, 10.0]])[0, 0] == pytest.approx(50 / 150)
    assert iou_matrix(a, [[2.0, 0.0, 10.0, 10.0]])[0, 0] == pytest.approx(80 / 120)
    assert iou_matrix(a, [[20.0, 0.0, 5.0, 5.0]])[0, 0] == 0.0
    assert np.isnan(iou_matrix([[0, 0, 0, 0]], [[0, 0, 0, 0]])[0, 0])
    # frame 1: IoU 1/3 < 0.5 -> FN + FP; frame 2: IoU 2/3 -> match; frame 3: hyp only (FP)
    s = mot_metrics([1, 2], [1, 1], np.vstack([a, a]), [1, 2, 3], [5, 5, 5],
                    [[5, 0, 10, 10], [2, 0, 10, 10], [0, 0, 10, 10]])
    assert (s.num_misses, s.num_false_positives, s.num_matches, s.num_frames) == (1, 2, 1, 3)
    assert s.motp == pytest.approx(1 - 80 / 120)
    assert s.mota == pytest.approx(1 - 3 / 2)
    lax = mot_metrics([1, 2], [1, 1], np.vstack([a, a]), [1, 2], [5, 5],
                      [[5, 0, 10, 10], [2, 0, 10, 10]], threshold=0.3)
    assert lax.num_matches == 2 and lax.num_switches == 0


def test_invariants_and_idf1_brute_force():
    rng = np.random.default_rng(2)
    for _ in range(10):
        gt = {t: [(g, g + 0.3 * rng.normal()) for g in range(3) if rng.random() < 0.8]
              for t in range(6)}
        hyp = {t: [(h, rng.integers(0, 3) + 0.2 * rng.normal()) for h in range(4)
                   if rng.random() < 0.6] for t in range(6)}
        if not any(gt.values()):
            continue
        s = _run(gt, hyp)
        assert s.num_matches + s.num_misses == s.num_objects
        assert s.num_matches + s.num_false_positives == s.num_predictions
        # IDF1 by enumerating every one-to-one map of gt ids to hyp ids (or to nothing)
        tp = {}
        for t, items in gt.items():
            for g, x in items:
                for h, y in hyp.get(t, []):
                    if abs(x - y) <= 0.5:
                        tp[g, h] = tp.get((g, h), 0) + 1
        gids = sorted({g for t in gt for g, _ in gt[t]})
        best = 0
        for perm in itertools.permutations(list(range(4)) + [None] * len(gids), len(gids)):
            best = max(best, sum(tp.get((g, h), 0) for g, h in zip(gids, perm, strict=True)
                                 if h is not None))
        assert s.idtp == best
        assert s.idf1 == pytest.approx(2 * best / (s.num_objects + s.num_predictions))


def test_tokens_without_velocity_reproduces_table_2():
    # ch.5 Table 2: (tokens, tokens with speed/direction/acceleration, error %)
    table = [(100, 94, 6.000), (247, 235, 4.858), (128, 122, 4.688), (227, 215, 5.286),
             (111, 110, 0.901), (185, 180, 2.703), (233, 221, 5.150), (355, 311, 12.394),
             (130, 126, 3.077), (152, 147, 3.289)]
    shares = []
    for n, ok, pct in table:
        hv = np.zeros(n, bool)
        hv[:ok] = True
        shares.append(100 * tokens_without_velocity(hv))
        assert shares[-1] == pytest.approx(pct, abs=5e-4)
    assert np.mean(shares) == pytest.approx(4.835, abs=5e-4)  # the mean of the percentages
    hv = np.array([[True, False], [False, False]])
    assert tokens_without_velocity(hv, mask=np.array([[True, True], [False, True]])) == 2 / 3
    with pytest.raises(ValueError, match="no tokens"):
        tokens_without_velocity(hv, mask=np.zeros((2, 2), bool))
    with pytest.raises(TypeError):
        tokens_without_velocity(np.ones(3))


# ------------------------------------------------------------------------ files and CLI


GT_TXT = """# frame, id, left, top, width, height, conf, x, y, z
1,1,0,0,10,10,1,0.0,0,0
1,2,50,0,10,10,1,3.0,0,0
2,1,0,0,10,10,1,0.0,0,0
2,2,50,0,10,10,1,3.0,0,0
3,1,0,0,10,10,1,0.0,0,0
3,2,50,0,10,10,1,3.0,0,0
"""
HYP_TXT = """1,11,1,0,10,10,0.9,0.1,0,0
1,12,50,0,10,10,0.8,3.0,0,0
2,11,0,0,10,10,0.9,0.0,0,0
2,12,51,0,10,10,0.8,3.1,0,0
3,12,0,0,10,10,0.9,0.0,0,0
3,13,80,0,10,10,0.5,9.0,0,0
"""


def test_read_write_round_trip(tmp_path):
    gt = read_mot(GT_TXT)
    assert gt.frame.tolist() == [1, 1, 2, 2, 3, 3] and gt.box.shape == (6, 4)
    p = tmp_path / "out" / "hyp.txt"
    write_mot(p, gt.frame, gt.id, gt.box, conf=gt.conf, xyz=gt.xyz)
    back = read_mot(p)
    for a, b in zip(gt, back, strict=True):
        np.testing.assert_allclose(a, b)
    six = read_mot("1 4 0 0 5 5\n")  # whitespace, 6 columns
    assert six.conf[0] == 1 and np.isnan(six.xyz).all()
    with pytest.raises(ValueError, match=":2:"):
        read_mot("1,1,0,0,1,1\n1,2,zero,0,1,1\n")
    with pytest.raises(ValueError, match="at least 6"):
        read_mot("1,1,0,0\n")
    with pytest.raises(ValueError, match="more than once"):
        read_mot("1,1,0,0,1,1\n1,1,5,5,1,1\n")
    with pytest.raises(ValueError, match="integers"):
        read_mot("1.5,1,0,0,1,1\n")
    with pytest.raises(FileNotFoundError):
        read_mot(tmp_path / "missing.txt")
    with pytest.raises(ValueError, match="x, y, z"):
        evaluate_mot(six, six, distance="euclidean")
    with pytest.raises(TypeError, match="MOTData"):
        evaluate_mot(GT_TXT, six)


def test_cli_iou_and_euclidean(tmp_path, capsys):
    g, h = tmp_path / "gt.txt", tmp_path / "hyp.txt"
    g.write_text(GT_TXT)
    h.write_text(HYP_TXT)
    out = tmp_path / "m.json"
    assert _cli_mot.main(["mot", str(g), str(h), "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    # hand count: frames 1-2 match (o1,h11), (o2,h12); frame 3: h12 jumps onto o1 (switch),
    # o2 missed, h13 false positive
    assert doc["num_switches"] == 1 and doc["num_misses"] == 1
    assert doc["num_false_positives"] == 1 and doc["num_matches"] == 5
    assert doc["mota"] == pytest.approx(1 - 3 / 6)
    assert doc["motp"] == pytest.approx(((1 - 90 / 110) + 0 + 0 + (1 - 90 / 110) + 0) / 5)
    # IDF1: (o1,h11) 2 frames, (o2,h12) 2 frames, (o1,h12) 1 -> IDTP = 4
    assert doc["idf1"] == pytest.approx(2 * 4 / 12)
    assert doc["distance"] == "iou" and doc["threshold"] == 0.5
    assert "mota" in capsys.readouterr().out
    out3 = tmp_path / "e.json"
    assert _cli_mot.main(["mot", str(g), str(h), "--distance", "euclidean", "--threshold",
                          "0.2", "--json", str(out3)]) == 0
    e = json.loads(out3.read_text())
    assert (e["num_switches"], e["num_misses"], e["num_false_positives"]) == (1, 1, 1)
    assert e["motp"] == pytest.approx((0.1 + 0 + 0 + 0.1 + 0) / 5)
    with pytest.raises(SystemExit) as ex:
        _cli_mot.main(["mot", str(tmp_path / "nope.txt"), str(h)])
    assert ex.value.code == 2
    assert "no such file" in capsys.readouterr().err
    bad = tmp_path / "bad.txt"
    bad.write_text("1,1,0,0\n")
    with pytest.raises(SystemExit):
        _cli_mot.main(["mot", str(bad), str(h)])
    assert "at least 6" in capsys.readouterr().err


def test_bad_input():
    # (a sequence without ground truth is no error since issue 23: tests/spatial/test_mot_events.py)
    with pytest.raises(ValueError, match="threshold"):
        mot_metrics([1], [1], [[0, 0, 1, 1]], [1], [1], [[0, 0, 1, 1]], threshold=1.5)
    with pytest.raises(ValueError, match="threshold"):
        mot_metrics([1], [1], [[0.0]], [1], [1], [[0.0]], distance="euclidean",
                    threshold=-1)
    with pytest.raises(ValueError, match="distance"):
        mot_metrics([1], [1], [[0, 0, 1, 1]], [1], [1], [[0, 0, 1, 1]], distance="giou")
    with pytest.raises(ValueError, match="equal length"):
        mot_metrics([1, 2], [1], [[0, 0, 1, 1]], [1], [1], [[0, 0, 1, 1]])
    with pytest.raises(ValueError, match="more than once"):
        mot_metrics([1, 1], [1, 1], [[0, 0, 1, 1]] * 2, [1], [1], [[0, 0, 1, 1]])
    # a callable distance (L1 on points) with a max-distance threshold
    s = mot_metrics([1], [1], [[0.0, 0.0]], [1], [2], [[0.3, 0.3]],
                    distance=lambda a, b: np.abs(a[:, None] - b[None]).sum(-1), threshold=0.6)
    assert s.num_matches == 1 and s.motp == pytest.approx(0.6)
    assert isinstance(read_mot(GT_TXT), MOTData)


# --------------------------------------------------- scale: gated, sparse association
#
# Oracle: a dense reference written out here (every pair's distance in one (n, m) matrix,
# the Hungarian on the whole frame, a dense IDF1 co-occurrence matrix), the textbook
# algorithm the gated implementation must reproduce, plus hand-counted large frames.

from scipy.optimize import linear_sum_assignment  # noqa: E402

from ds_jax.spatial import _metrics  # noqa: E402


def _dense_reference(gf, gi, gx, hf, hi, hx, dist, max_d):
    """(matches, misses, false positives, switches, Σ distance, IDTP), all dense."""
    gf, gi, hf, hi = map(np.asarray, (gf, gi, hf, hi))
    gu, hu = np.unique(gi), np.unique(hi)
    tp = np.zeros((gu.size, hu.size), int)
    last_h, last_o = {}, {}
    nm = fn = fp = sw = 0
    dsum = 0.0
    for fr in sorted(set(gf.tolist()) | set(hf.tolist())):
        ga, ha = np.flatnonzero(gf == fr), np.flatnonzero(hf == fr)
        D = dist(gx[ga], hx[ha]) if ga.size and ha.size else np.zeros((ga.size, ha.size))
        with np.errstate(invalid="ignore"):
            V = np.isfinite(D) & (D <= max_d)
        for a, b in zip(*np.nonzero(V), strict=True):
            tp[np.searchsorted(gu, gi[ga[a]]), np.searchsorted(hu, hi[ha[b]])] += 1
        used_g, used_h, pairs = set(), set(), []
        for a in range(ga.size):
            g = int(gi[ga[a]])
            h = last_h.get(g)
            if h is not None and last_o.get(h) == g:
                bs = [b for b in range(ha.size) if int(hi[ha[b]]) == h]
                if bs and V[a, bs[0]]:
                    pairs.append((a, bs[0]))
                    used_g.add(a)
                    used_h.add(bs[0])
        ra = [a for a in range(ga.size) if a not in used_g]
        rb = [b for b in range(ha.size) if b not in used_h]
        if ra and rb:
            sub = D[np.ix_(ra, rb)]
            vs = V[np.ix_(ra, rb)]
            big = 2.0 * (1.0 + (sub[vs].max() if vs.any() else 0.0)) * min(len(ra), len(rb))
            for r, c in zip(*linear_sum_assignment(np.where(vs, sub, big)), strict=True):
                if vs[r, c]:
                    a, b = ra[r], rb[c]
                    g, h = int(gi[ga[a]]), int(hi[ha[b]])
                    sw += int(g in last_h and last_h[g] != h)
                    pairs.append((a, b))
        for a, b in pairs:
            g, h = int(gi[ga[a]]), int(hi[ha[b]])
            last_h[g], last_o[h] = h, g
            dsum += D[a, b]
        nm += len(pairs)
        fn += ga.size - len(pairs)
        fp += ha.size - len(pairs)
    r, c = linear_sum_assignment(tp, maximize=True)
    return nm, fn, fp, sw, dsum, int(tp[r, c].sum())


def _random_sequence(rng, n_frames=5, boxes=True):
    ng, nh = int(rng.integers(1, 30)), int(rng.integers(1, 30))
    home = rng.uniform(0, 200, (ng, 2))
    gf, gi, gx, hf, hi, hx = [], [], [], [], [], []
    for t in range(n_frames):
        for g in range(ng):
            if rng.random() < 0.8:
                gf.append(t)
                gi.append(g)
                gx.append([*(home[g] + rng.normal(0, 2, 2)), *rng.uniform(8, 30, 2)])
        for h in range(nh):
            if rng.random() < 0.7:
                hf.append(t)
                hi.append(h)
                src = home[rng.integers(ng)] if rng.random() < 0.8 else rng.uniform(0, 200, 2)
                hx.append([*(src + rng.normal(0, 4, 2)), *rng.uniform(8, 30, 2)])
    gx, hx = np.array(gx).reshape(-1, 4), np.array(hx).reshape(-1, 4)
    if not boxes:
        gx, hx = gx[:, :2], hx[:, :2]
    return gf, gi, gx, hf, hi, hx


@pytest.mark.parametrize("paths", ["default", "gated+components", "sparse-lap"])
def test_gated_association_equals_dense_reference(monkeypatch, paths):
    if paths != "default":  # force the gating / component / sparse paths on small frames
        monkeypatch.setattr(_metrics, "DENSE_BLOCK", 1)
        monkeypatch.setattr(_metrics, "SMALL_ASSIGNMENT", 0)
    if paths == "sparse-lap":
        monkeypatch.setattr(_metrics, "DENSE_ASSIGNMENT", 0)
    rng = np.random.default_rng(11)
    for trial in range(24):
        kind = ("iou", "euclidean")[trial % 2]
        thr = (0.3, 0.6)[trial % 4 // 2] if kind == "iou" else 6.0
        args = _random_sequence(rng, boxes=kind == "iou")
        if not args[0]:
            continue
        dist = (lambda a, b: 1.0 - iou_matrix(a, b)) if kind == "iou" else (
            lambda a, b: np.sqrt(((a[:, None] - b[None]) ** 2).sum(-1)))
        nm, fn, fp, sw, dsum, idtp = _dense_reference(*args, dist,
                                                      1 - thr if kind == "iou" else thr)
        s = mot_metrics(*args, distance=kind, threshold=thr)
        assert (s.num_matches, s.num_misses, s.num_false_positives, s.num_switches,
                s.idtp) == (nm, fn, fp, sw, idtp), (paths, trial)
        if nm:
            assert s.motp == pytest.approx(dsum / nm, rel=1e-12)


def test_many_boxes_in_one_frame_never_build_a_dense_matrix():
    # 3000 boxes on a grid (10 px boxes 20 px apart: no two overlap) in ONE frame; the hyp
    # boxes are the same ids reversed, every odd one shifted by 1 px (IoU 90/110), every
    # even one moved far away. Hand count: 1500 matches, 1500 misses, 1500 false
    # positives, no switch, IDTP 1500. A dense (3000, 3000) float64 matrix alone is 72 MB.
    import tracemalloc

    n = 3000
    k = np.arange(n)
    gx = np.c_[(k % 55) * 20.0, (k // 55) * 20.0, np.full(n, 10.0), np.full(n, 10.0)]
    hx = gx.copy()
    hx[:, 0] += 1.0
    hx[::2, 1] += 1e5
    tracemalloc.start()
    try:
        s = mot_metrics(np.ones(n, int), k, gx, np.ones(n, int), k[::-1].copy(), hx)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert (s.num_matches, s.num_misses, s.num_false_positives, s.num_switches) == (
        1500, 1500, 1500, 0)
    assert s.idtp == 1500 and s.motp == pytest.approx(1 - 90 / 110)
    assert peak < 30e6, f"peak {peak / 1e6:.1f} MB: a dense (n, m) matrix was built"


def test_too_many_pairs_in_one_frame_is_refused(monkeypatch, tmp_path, capsys):
    # 200 identical boxes in gt and hyp: 200 * 200 = 40,000 valid pairs > the limit
    monkeypatch.setattr(_metrics, "MAX_PAIRS_PER_FRAME", 10_000)
    n = 200
    box = np.tile([0.0, 0.0, 10.0, 10.0], (n, 1))
    with pytest.raises(ValueError, match=r"frame 1: .*MAX_PAIRS_PER_FRAME"):
        mot_metrics(np.ones(n, int), np.arange(n), box, np.ones(n, int), np.arange(n), box)
    with pytest.raises(ValueError, match="MAX_PAIRS_PER_FRAME"):
        mot_metrics(np.ones(n, int), np.arange(n), box[:, :3], np.ones(n, int),
                    np.arange(n), box[:, :3], distance="euclidean", threshold=1.0)
    f = tmp_path / "stack.txt"
    f.write_text("".join(f"1,{i},0,0,10,10\n" for i in range(n)))
    with pytest.raises(SystemExit) as ex:
        _cli_mot.main(["mot", str(f), str(f)])
    assert ex.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "MAX_PAIRS_PER_FRAME" in err[0]
    # below the limit the same frame is fine: 200 matches
    monkeypatch.setattr(_metrics, "MAX_PAIRS_PER_FRAME", 40_000)
    s = mot_metrics(np.ones(n, int), np.arange(n), box, np.ones(n, int), np.arange(n), box)
    assert s.num_matches == n and s.idtp == n


from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_coord = st.integers(-20, 60).map(float)
_size = st.sampled_from([-3.0, 0.0, 0.5, 1.0, 4.0, 10.0, 25.0, np.nan, np.inf])
_boxes = st.lists(st.tuples(_coord, _coord, _size, _size), min_size=1, max_size=40)


@settings(max_examples=150, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(g=_boxes, h=_boxes, thr=st.sampled_from([0.05, 0.3, 0.5, 1 / 3, 1.0]))
def test_iou_gate_finds_exactly_the_dense_valid_pairs(g, h, thr):
    # integer boxes touch, nest and tie; NaN / inf / zero / negative sizes never match
    g, h = np.array(g, float), np.array(h, float)
    with np.errstate(invalid="ignore"):
        D = 1.0 - iou_matrix(g, h)
        want = np.argwhere(np.isfinite(D) & (D <= 1 - thr))
    a, b, d = _metrics._iou_pairs(g, h, 1 - thr, "frame 0")
    assert np.array_equal(np.c_[a, b], want)
    assert np.array_equal(d, D[a, b])  # bit-identical distances


# ------------------------------------------------- questionable rows (issue 18 item 13)


def test_read_mot_refuses_frames_and_ids_beyond_int64_precision(tmp_path):
    # 1e20 overflowed int64 silently (became -9223372036854775808); inf raised OverflowError
    p = tmp_path / "big.txt"
    p.write_text("1,1,0,0,10,10\n1e20,2,0,0,10,10\n")
    with pytest.raises(ValueError, match=r"big\.txt:2: frame 1e20 is out of range"):
        read_mot(p)
    with pytest.raises(ValueError, match=r"<text>:1: id 9007199254740993 is out of range"):
        read_mot("1,9007199254740993,0,0,10,10\n")
    assert read_mot("1,9007199254740992,0,0,10,10\n").id[0] == 2**53  # the largest
    with pytest.raises(ValueError, match=r"<text>:1: NaN or inf"):
        read_mot("inf,1,0,0,10,10\n")
    with pytest.raises(ValueError, match=r"<text>:1: NaN or inf"):
        read_mot("1,nan,0,0,10,10\n")
    with pytest.raises(ValueError, match=r"frames must be integers of magnitude <= 2\*\*53"):
        mot_metrics([1e20], [1], [[0, 0, 1, 1]], [1], [1], [[0, 0, 1, 1]])


def test_read_mot_warns_once_about_boxes_of_no_size(tmp_path):
    from ds_jax.spatial._io import DataWarning

    rows = ("1,1,0,0,10,0\n"  # zero height
            "1,2,0,0,-5,8\n"  # negative width
            "1,3,-1,-1,-1,-1,1,0.5,0,0\n"  # the 'no box' marker of write_mot: not counted
            "1,4,0,0,10,10\n")
    with pytest.warns(DataWarning, match=r"<text>: 2 box\(es\) of zero or negative width "
                                         r"or height \(the first on line 1\)") as rec:
        d = read_mot(rows)
    assert len(rec) == 1 and d.box.shape == (4, 4)  # one warning, the rows are kept
    # such a box never matches itself under IoU (hand count: only id 4 matches)
    s = evaluate_mot(d, d)
    assert s.num_matches == 1 and s.num_misses == 3
    with pytest.raises(ValueError, match=r"<text>:3: id 7 appears more than once in frame "
                                         r"2 \(first on line 1\)"):
        read_mot("2,7,0,0,1,1\n2,8,0,0,1,1\n2,7,5,5,1,1\n")
    only3d = read_mot("1,1,-1,-1,-1,-1,1,0,0,1\n")
    with pytest.raises(ValueError, match="IoU distance needs boxes"):
        evaluate_mot(only3d, only3d)


def test_cli_prints_each_data_warning_as_one_line(tmp_path, capsys):
    g = tmp_path / "gt.txt"
    g.write_text("1,1,0,0,10,10\n1,2,0,0,0,0\n")
    assert _cli_mot.main(["mot", str(g), str(g)]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"warning: {g}: 1 box(es) of zero or negative width or height (the first "
                   "on line 2); they never match under the IoU distance"] * 2
