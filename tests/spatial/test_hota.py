"""HOTA and its parts (ds_jax.spatial._hota through mot_metrics) against TrackEval.

Oracle: TrackEval (github.com/JonathonLuiten/TrackEval at commit 12c8791, the official HOTA
code), run under NumPy 1.23.5 because it fails on NumPy >= 1.24. Every TrackEval value below
was produced by ``benchmarks/mot_oracles.py`` (see its docstring for the environment):

* boxes: ``mot_oracles.py trackeval --trackeval TRACKEVAL NAME:GT:HYP:LENGTH ...``, i.e.
  TrackEval's own MOTChallenge2DBox loader (BENCHMARK MOT15), IoU similarity, its HOTA;
* 3D points: ``mot_oracles.py trackeval3d --trackeval TRACKEVAL GT HYP D0``, TrackEval's
  ``HOTA.eval_sequence`` on the similarity ``max(0, 1 - d / D0)``.

Means are over TrackEval's 19 thresholds; transcribed to 12 decimals, checked to 1e-10 (the
issue asks for 1e-4). The closed-form cases are counted by hand from the HOTA definitions.
"""

from __future__ import annotations

import numpy as np
import pytest

from ds_jax.spatial import (
    HOTA_ALPHAS,
    HOTAResult,
    _metrics,
    combine_hota,
    evaluate_mot,
    mot_metrics,
    read_mot,
)

from ._mot_data import sha256, tud, walkers_3d

KEYS = ("hota", "deta", "assa", "loca", "detre", "detpr", "assre", "asspr")

# mot_oracles.py trackeval ... TUD-Campus:gt.txt:test.txt:71 TUD-Stadtmitte:gt.txt:test.txt:179
# (py-motmetrics 1.4.0's motmetrics/data/TUD-*/gt.txt and test.txt)
TUD = {
    "TUD-Campus": {
        "hota": 0.391397437845,
        "deta": 0.418047030143,
        "assa": 0.369120681208,
        "loca": 0.770052227022,
        "detre": 0.441577481308,
        "detpr": 0.714082503556,
        "assre": 0.383224913943,
        "asspr": 0.754049776587,
        "tp": [222, 222, 222, 222, 222, 219, 217, 215, 213, 207, 199,
               178, 148, 121, 91, 61, 30, 3, 0],
    },
    "TUD-Stadtmitte": {
        "hota": 0.397849016993,
        "deta": 0.392267572369,
        "assa": 0.408840751811,
        "loca": 0.737521177178,
        "detre": 0.413130577308,
        "detpr": 0.637622092615,
        "assre": 0.449219009263,
        "asspr": 0.631203323676,
        "tp": [747, 746, 744, 742, 737, 730, 725, 714, 698, 687, 648,
               516, 335, 213, 92, 0, 0, 0, 0],
    },
    "combined": {  # TrackEval's COMBINED_SEQ of the two
        "hota": 0.399957091288,
        "deta": 0.397683291242,
        "assa": 0.412449529845,
        "loca": 0.732480258066,
        "detre": 0.41987146083,
        "detpr": 0.655103257629,
        "assre": 0.450664647512,
        "asspr": 0.692210501451,
    },
}

# Hand-made box sequences (frame, id, left, top, width, height). H1: two people crossing,
# the tracker swaps their ids at frame 5, misses one, gives a new id at frame 7, two false
# positives. H2: three heavily overlapping boxes (10 px apart, 30 px wide), ids rotated at
# frame 5, one miss: the global alignment decides the per-frame matching.
H1_GT = """1,1,16,20,20,40 1,2,64,22,20,40 2,1,22,20,20,40 2,2,58,22,20,40 3,1,28,20,20,40
3,2,52,22,20,40 4,1,34,20,20,40 4,2,46,22,20,40 5,1,40,20,20,40 5,2,40,22,20,40
6,1,46,20,20,40 6,2,34,22,20,40 7,1,52,20,20,40 7,2,28,22,20,40 8,1,58,20,20,40
8,2,22,22,20,40"""
H1_HYP = """1,11,17.6,21.1,20,40 1,12,61.0,18.9,21,39 2,11,23.2,22.8,20,40 2,12,55.6,19.7,21,39
2,14,151.7,5,15,30 3,12,51.8,21.3,21,39 4,11,32.8,16.5,20,40 4,12,45.6,20.4,21,39
5,12,39.1,20.3,20,40 5,11,41.5,23.0,21,39 6,12,47.9,16.1,20,40 6,11,35.2,22.3,21,39
6,14,152.8,5,15,30 7,12,55.5,16.1,20,40 7,13,30.6,20.0,21,39 8,12,59.0,22.1,20,40
8,13,24.8,25.5,21,39"""
H2_GT = """1,1,1,10,30,60 1,2,11,10,30,60 1,3,21,10,30,60 2,1,2,10,30,60 2,2,12,10,30,60
2,3,22,10,30,60 3,1,3,10,30,60 3,2,13,10,30,60 3,3,23,10,30,60 4,1,4,10,30,60
4,2,14,10,30,60 4,3,24,10,30,60 5,1,5,10,30,60 5,2,15,10,30,60 5,3,25,10,30,60
6,1,6,10,30,60 6,2,16,10,30,60 6,3,26,10,30,60"""
H2_HYP = """1,20,2.3,13.6,30,60 1,21,11.0,7.3,30,60 1,22,17.6,10.0,30,60 2,20,4.5,9.5,30,60
2,21,13.8,6.3,30,60 2,22,26.7,9.7,30,60 3,20,6.3,12.3,30,60 3,21,15.8,8.8,30,60
3,22,19.1,9.6,30,60 4,20,2.3,9.0,30,60 4,22,28.9,8.1,30,60 5,21,7.8,6.7,30,60
5,22,15.9,8.5,30,60 5,20,22.4,8.9,30,60 6,21,10.3,10.8,30,60 6,22,16.2,13.0,30,60
6,20,26.0,6.1,30,60"""
# mot_oracles.py trackeval ... H1:h1_gt.txt:h1_hyp.txt:8 H2:h2_gt.txt:h2_hyp.txt:6 (the
# rows above, one per line, with ",1,-1,-1,-1" appended)
HAND = {
    "H1": {
        "hota": 0.415268728356,
        "deta": 0.610264722731,
        "assa": 0.286672625968,
        "loca": 0.797941070906,
        "detre": 0.717105263158,
        "detpr": 0.674922600619,
        "assre": 0.377764121843,
        "asspr": 0.514942404087,
        "tp": [15] * 11 + [14, 13, 10, 8, 6, 2, 0, 0],
    },
    "H2": {
        "hota": 0.479750473537,
        "deta": 0.743894573634,
        "assa": 0.313541520077,
        "loca": 0.830843920513,
        "detre": 0.769005847953,
        "detpr": 0.814241486068,
        "assre": 0.443459752322,
        "asspr": 0.46596620227,
        "tp": [17] * 13 + [16, 12, 8, 5, 1, 0],
    },
    "combined": {
        "hota": 0.448909258527,
        "deta": 0.675249595594,
        "assa": 0.303853559702,
        "loca": 0.813636909084,
        "detre": 0.744582043344,
        "detpr": 0.744582043344,
        "assre": 0.417689490022,
        "asspr": 0.49375260875,
    },
}
# mot_oracles.py trackeval3d ... p3_gt.txt p3_hyp.txt D0 on walkers_3d() (sha256 below)
WALKERS_SHA = "e8f19e43f97a9c833cd2ae4be59a4a19bb45a026acef87adf9fa7c89cd25044f"
WALKERS = {
    1.0: {
        "hota": 0.556806859102,
        "deta": 0.618498037931,
        "assa": 0.501893765923,
        "loca": 0.814514802079,
        "detre": 0.683684210526,
        "detpr": 0.743135011442,
        "assre": 0.564461094923,
        "asspr": 0.649137563811,
    },
    0.4: {
        "hota": 0.275859568878,
        "deta": 0.296149815017,
        "assa": 0.258196800327,
        "loca": 0.687724307125,
        "detre": 0.382631578947,
        "detpr": 0.415903890160,
        "assre": 0.332557297060,
        "asspr": 0.380741757260,
    },
}


def _rows(text):
    return read_mot("\n".join(r + ",1,-1,-1,-1" for r in text.split()) + "\n")


def _check(result: HOTAResult, want: dict):
    got = result.means()
    for k in KEYS:
        assert got[k] == pytest.approx(want[k], abs=1e-10), k
    if "tp" in want:
        assert result.tp.tolist() == want["tp"]
        assert np.all(result.tp + result.fn == result.tp[0] + result.fn[0])


@pytest.fixture(scope="module")
def tud_results():
    return {s: evaluate_mot(*tud(s)) for s in ("TUD-Campus", "TUD-Stadtmitte")}


@pytest.mark.parametrize("seq", ["TUD-Campus", "TUD-Stadtmitte"])
def test_tud_matches_trackeval(tud_results, seq):
    s = tud_results[seq]
    _check(s.hota_alpha, TUD[seq])
    assert s.hota == pytest.approx(TUD[seq]["hota"], abs=1e-10)  # the summary's means
    assert s.asspr == pytest.approx(TUD[seq]["asspr"], abs=1e-10)
    assert np.array_equal(s.hota_alpha.alpha, HOTA_ALPHAS) and HOTA_ALPHAS.size == 19


def test_tud_combined_as_trackeval(tud_results):
    _check(combine_hota([r.hota_alpha for r in tud_results.values()]), TUD["combined"])


def test_tud_component_and_sparse_paths_match_trackeval(monkeypatch):
    # every frame solved per connected component, sparse LAPJVsp instead of the dense matrix
    gt, hyp = tud("TUD-Campus")
    monkeypatch.setattr(_metrics, "SMALL_ASSIGNMENT", 0)
    monkeypatch.setattr(_metrics, "DENSE_ASSIGNMENT", 0)
    monkeypatch.setattr(_metrics, "DENSE_BLOCK", 1)  # the IoU sweep instead of dense blocks
    _check(evaluate_mot(gt, hyp).hota_alpha, TUD["TUD-Campus"])


def test_hand_made_box_sequences_match_trackeval():
    res = []
    for name, g, h in (("H1", H1_GT, H1_HYP), ("H2", H2_GT, H2_HYP)):
        r = evaluate_mot(_rows(g), _rows(h)).hota_alpha
        _check(r, HAND[name])
        res.append(r)
    _check(combine_hota(res), HAND["combined"])


@pytest.mark.parametrize("d0", [1.0, 0.4])
def test_3d_points_match_trackeval_on_distance_similarity(d0):
    g, h = walkers_3d()
    assert sha256(g + h) == WALKERS_SHA  # the very input TrackEval saw
    s = evaluate_mot(read_mot(g), read_mot(h), distance="euclidean", threshold=d0)
    _check(s.hota_alpha, WALKERS[d0])


def test_closed_form_localisation():
    # one object, one hypothesis, IoU 80 / 120 = 2/3 in all 5 frames: a TP at the 13
    # thresholds 0.05 ... 0.65, nothing above; DetA = AssA = HOTA = 1 there, 0 elsewhere;
    # LocA = 2/3 where there are TPs and 1 (TrackEval's value without TP) elsewhere
    f = np.arange(1, 6)
    s = mot_metrics(
        f,
        np.ones(5, int),
        np.tile([0, 0, 100, 100], (5, 1)),
        f,
        np.full(5, 7),
        np.tile([20, 0, 100, 100], (5, 1)),
    )
    assert s.hota_alpha.tp.tolist() == [5] * 13 + [0] * 6
    assert s.hota == pytest.approx(13 / 19) and s.deta == pytest.approx(13 / 19)
    assert s.assa == pytest.approx(13 / 19) and s.detpr == pytest.approx(13 / 19)
    assert s.loca == pytest.approx((13 * 2 / 3 + 6) / 19)


def test_closed_form_association():
    # one object over 4 frames, identical boxes; hypothesis 5 covers frames 1-2, 6 frames
    # 3-4. Per threshold: TP 4; each pair c = 2, c² / (n_o + n_h - c) = 4 / (4 + 2 - 2) = 1
    # -> AssA = (1 + 1) / 4 = 0.5, AssRe = (4/4 + 4/4) / 4 = 0.5, AssPr = (4/2 + 4/2) / 4 = 1,
    # HOTA = sqrt(1 * 0.5)
    f = np.arange(1, 5)
    box = np.tile([0, 0, 10, 10], (4, 1))
    s = mot_metrics(f, np.ones(4, int), box, f, np.array([5, 5, 6, 6]), box)
    assert (s.deta, s.loca, s.assa, s.assre, s.asspr) == pytest.approx((1, 1, 0.5, 0.5, 1))
    assert s.hota == pytest.approx(np.sqrt(0.5))


def test_empty_tracker_and_empty_ground_truth_as_trackeval():
    # TrackEval (mot_oracles.py trackeval, H1 with an empty tracker file, and an empty gt
    # file with H1's tracker): HOTA, DetA, AssA, DetRe, DetPr, AssRe, AssPr 0, LocA 1;
    # FN = 16 (resp. FP = 17) at every threshold
    want = {
        "hota": 0,
        "deta": 0,
        "assa": 0,
        "loca": 1,
        "detre": 0,
        "detpr": 0,
        "assre": 0,
        "asspr": 0,
    }
    none = read_mot("# no rows\n")
    a = evaluate_mot(_rows(H1_GT), none).hota_alpha
    b = evaluate_mot(none, _rows(H1_HYP)).hota_alpha
    _check(a, want)
    _check(b, want)
    assert a.fn.tolist() == [16] * 19 and b.fp.tolist() == [17] * 19


def test_hota_off_and_bad_input():
    g = _rows(H1_GT)
    s = evaluate_mot(g, _rows(H1_HYP), hota=False)
    assert s.hota_alpha is None and np.isnan(s.hota)
    assert s.mota == evaluate_mot(g, _rows(H1_HYP)).mota  # CLEAR-MOT does not depend on it
    with pytest.raises(ValueError, match="results"):
        combine_hota([])
    with pytest.raises(TypeError, match="HOTAResult"):
        combine_hota([s])
