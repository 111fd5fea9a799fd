"""Identity events, MODA, empty frames, sequences without ground truth, max_switch_time, the
event log and the ``mot`` CLI's new keys (ds_jax.spatial._metrics, _cli_mot).

Oracle: py-motmetrics 1.4.0 run under NumPy 1.23.5 (it fails on NumPy 2 via ``np.asfarray``)
by ``benchmarks/mot_oracles.py motmetrics GT HYP [options] --events OUT.csv`` (see its
docstring for the environment): ``MOTAccumulator(max_switch_time=...)`` updated frame by
frame with ``distances.iou_matrix(max_iou=1 - threshold)`` or the square root of
``distances.norm2squared_matrix(max_d2=threshold**2)``, the metrics of
``metrics.create().compute``, the events without RAW rows. Values transcribed below. The
``continuity="mutual"`` default differs from py-motmetrics 1.4.0 only where an object takes
back a hypothesis that has since been matched to another object; those expectations are
derived by hand from the CLEAR-MOT rule (noted where they occur).
"""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from ds_jax.spatial import (
    MOTEvents,
    _cli_mot,
    evaluate_mot,
    mot_metrics,
    read_mot,
    write_mot_events,
)

from ._mot_data import sha256, tud

# mot_oracles.py motmetrics motmetrics/data/SEQ/gt.txt motmetrics/data/SEQ/test.txt
MM_TUD = {
    "TUD-Campus": {
        "num_frames": 71,
        "num_switches": 7,
        "num_false_positives": 13,
        "num_misses": 150,
        "num_detections": 209,
        "num_objects": 359,
        "num_transfer": 2,
        "num_ascend": 7,
        "num_migrate": 2,
        "mota": 0.5264623955431755,
        "motp": 0.2772010846394618,
        "idf1": 0.5576592082616179,
        "num_fragmentations": 7,
    },
    "TUD-Stadtmitte": {
        "num_frames": 179,
        "num_switches": 7,
        "num_false_positives": 45,
        "num_misses": 452,
        "num_detections": 704,
        "num_objects": 1156,
        "num_transfer": 5,
        "num_ascend": 4,
        "num_migrate": 2,
        "mota": 0.5640138408304498,
        "motp": 0.34590429554400914,
        "idf1": 0.6446194225721785,
        "num_fragmentations": 6,
    },
}
# sha256 of py-motmetrics' event log (non-RAW rows, in its order) as lines
# "frame,type,oid,hid,distance" (ids as integers, distance to 6 decimals, empty when NaN)
MM_EVENTS_SHA = {
    "TUD-Campus": (383, "42939d859082f6886a8c73d85cfe5c02de67c5c94e140fe68c70d4eb4dc92c23"),
    "TUD-Stadtmitte": (1212, "8673650dfaab9353c72e81ca3ddca08ca04fa43c089dbf048043c3bfe9016631"),
}
# TrackEval (12c8791) CLEAR on the same sequences (mot_oracles.py trackeval): MODA
TE_MODA = {"TUD-Campus": 0.5459610027855153, "TUD-Stadtmitte": 0.5700692041522492}


def _canonical(ev: MOTEvents) -> str:
    def f(v, d):
        return "" if math.isnan(v) else f"{v:.{d}f}"

    return "".join(
        f"{fr},{t},{f(o, 0)},{f(h, 0)},{f(d, 6)}\n"
        for fr, t, o, h, d in zip(
            ev.frame.tolist(),
            ev.type.tolist(),
            ev.oid.tolist(),
            ev.hid.tolist(),
            ev.distance.tolist(),
            strict=True,
        )
    )


def _points(rows):
    """[(frame, id, x)] -> MOTData with 3D points (x, 0, 0) and no box."""
    if not rows:
        return read_mot("# no rows\n")
    return read_mot("".join(f"{f},{i},-1,-1,-1,-1,1,{x},0,0\n" for f, i, x in rows))


def _log(ev: MOTEvents):
    return [
        (int(f), str(t), None if math.isnan(o) else int(o), None if math.isnan(h) else int(h))
        for f, t, o, h in zip(ev.frame, ev.type, ev.oid, ev.hid, strict=True)
    ]


@pytest.fixture(scope="module")
def tud_mm():
    return {
        s: (tud(s), evaluate_mot(*tud(s), continuity="motmetrics", events=True)) for s in MM_TUD
    }


@pytest.mark.parametrize("seq", list(MM_TUD))
def test_tud_identity_events_and_log_match_motmetrics(tud_mm, seq):
    _, s = tud_mm[seq]
    d = s.as_dict()
    for k, v in MM_TUD[seq].items():
        assert d[k] == pytest.approx(v, abs=1e-12), k
    # ds_jax's num_matches is py-motmetrics' num_detections (matches + switches)
    assert d["num_matches"] == d["num_detections"]
    n, digest = MM_EVENTS_SHA[seq]
    assert len(s.events.frame) == n and sha256(_canonical(s.events)) == digest
    # MODA = 1 - (FN + FP) / GT of py-motmetrics' counts; TrackEval's CLEAR gives the same
    want = (
        1
        - (MM_TUD[seq]["num_misses"] + MM_TUD[seq]["num_false_positives"])
        / MM_TUD[seq]["num_objects"]
    )
    assert s.moda == pytest.approx(want, abs=1e-12)
    assert s.moda == pytest.approx(TE_MODA[seq], abs=1e-12)


def test_tud_default_continuity_differs_only_by_one_transfer(tud_mm):
    # hand analysis of py-motmetrics' log: at frame 66 of TUD-Campus object 5 re-takes
    # hypothesis 11, which object 8 held at frame 65. py-motmetrics keeps (5, 11) in step 1
    # (a MATCH); under the mutual rule the pair is not kept (11's last object is 8), the
    # Hungarian step matches it again and it is a TRANSFER. Nothing else changes.
    (gt, hyp), ref = tud_mm["TUD-Campus"]
    s = evaluate_mot(gt, hyp, events=True)
    a, b = s.as_dict(), ref.as_dict()
    assert {
        k for k in a if a[k] != b[k] and not (isinstance(a[k], float) and abs(a[k] - b[k]) < 1e-12)
    } == {"num_transfer"}
    assert (a["num_transfer"], b["num_transfer"]) == (3, 2)
    extra = [e for e in _log(s.events) if e not in _log(ref.events)]
    assert extra == [(66, "TRANSFER", 5, 11)]


def test_empty_frames_count_as_motmetrics(tud_mm):
    # mot_oracles.py motmetrics ... TUD-Campus --frames 99: num_frames 99, the rest unchanged
    (gt, hyp), ref = tud_mm["TUD-Campus"]
    s = evaluate_mot(gt, hyp, continuity="motmetrics", frames=range(1, 100))
    assert s.num_frames == 99
    assert s._replace(num_frames=71, hota_alpha=None, events=None) == ref._replace(
        hota_alpha=None, events=None
    )
    with pytest.raises(ValueError, match="frame 71 has rows but is not in frames"):
        evaluate_mot(gt, hyp, frames=range(1, 71))


# e1 (points on the x axis, threshold 0.5, frames 1..5, frame 4 empty):
#   f1 o1@0 h1@0; f2 o2@0 h1@0.1; f3 o1@5 o2@0, h2@5.2 h1@0; f5 o1@5 h1@5.1
E1_GT = [(1, 1, 0), (2, 2, 0), (3, 1, 5), (3, 2, 0), (5, 1, 5)]
E1_HYP = [(1, 1, 0), (2, 1, 0.1), (3, 2, 5.2), (3, 1, 0), (5, 1, 5.1)]
# mot_oracles.py motmetrics e1_gt.txt e1_hyp.txt --distance euclidean --threshold 0.5
#   --frames 5 [--max-switch-time 1] --events ev.csv
E1_LOG = [
    (1, "MATCH", 1, 1),
    (2, "MIGRATE", 2, 1),
    (2, "TRANSFER", 2, 1),
    (2, "MATCH", 2, 1),
    (3, "MATCH", 2, 1),
    (3, "ASCEND", 1, 2),
    (3, "SWITCH", 1, 2),
    (5, "TRANSFER", 1, 1),
    (5, "SWITCH", 1, 1),
]
E1_LOG_MST1 = [
    (1, "MATCH", 1, 1),
    (2, "MIGRATE", 2, 1),
    (2, "TRANSFER", 2, 1),
    (2, "MATCH", 2, 1),
    (3, "MATCH", 2, 1),
    (3, "MATCH", 1, 2),
    (5, "TRANSFER", 1, 1),
    (5, "MATCH", 1, 1),
]


@pytest.mark.parametrize("continuity", ["mutual", "motmetrics"])
def test_transfer_ascend_migrate_and_max_switch_time(continuity):
    g, h = _points(E1_GT), _points(E1_HYP)
    s = evaluate_mot(
        g,
        h,
        distance="euclidean",
        threshold=0.5,
        frames=range(1, 6),
        continuity=continuity,
        events=True,
    )
    assert _log(s.events) == E1_LOG
    assert (s.num_frames, s.num_switches, s.num_transfer, s.num_ascend, s.num_migrate) == (
        5,
        2,
        2,
        1,
        1,
    )
    assert (s.mota, s.idf1) == pytest.approx((0.6, 0.6)) and s.num_detections == 5
    assert s.motp == pytest.approx(0.07999999999999996, abs=1e-12)
    assert s.events.distance[:4] == pytest.approx([0, 0.1, 0.1, 0.1])
    m = evaluate_mot(
        g,
        h,
        distance="euclidean",
        threshold=0.5,
        frames=range(1, 6),
        continuity=continuity,
        max_switch_time=1,
        events=True,
    )
    assert _log(m.events) == E1_LOG_MST1
    assert (m.num_switches, m.num_transfer, m.num_ascend, m.num_migrate, m.mota) == (
        0,
        2,
        0,
        1,
        1.0,
    )


# e2: f1 o1@0 o2@10, h1@0 h2@10; f2 o2@0.4, h1@0.2; f3 o1@0 o2@0.3, h1@0.1 (threshold 0.5)
E2_GT = [(1, 1, 0), (1, 2, 10), (2, 2, 0.4), (3, 1, 0), (3, 2, 0.3)]
E2_HYP = [(1, 1, 0), (1, 2, 10), (2, 1, 0.2), (3, 1, 0.1)]


def test_stale_correspondence_mutual_and_motmetrics():
    g, h = _points(E2_GT), _points(E2_HYP)
    mm = evaluate_mot(
        g, h, distance="euclidean", threshold=0.5, continuity="motmetrics", events=True
    )
    # mot_oracles.py motmetrics e2_gt.txt e2_hyp.txt --distance euclidean --threshold 0.5
    assert _log(mm.events) == [
        (1, "MATCH", 1, 1),
        (1, "MATCH", 2, 2),
        (2, "TRANSFER", 2, 1),
        (2, "SWITCH", 2, 1),
        (3, "MATCH", 1, 1),
        (3, "MISS", 2, None),
    ]
    assert mm.motp == pytest.approx(0.07500000000000001, abs=1e-12)
    assert (mm.num_switches, mm.num_transfer, mm.num_misses, mm.idf1) == pytest.approx(
        (1, 1, 1, 2 / 3)
    )
    # hand (CLEAR-MOT's one-to-one mapping): at frame 3 h1's last object is o2, so o2
    # keeps h1 (0.2 away) and o1 is missed
    mu = evaluate_mot(g, h, distance="euclidean", threshold=0.5, events=True)
    assert _log(mu.events)[4:] == [(3, "MATCH", 2, 1), (3, "MISS", 1, None)]
    assert mu.motp == pytest.approx((0 + 0 + 0.2 + 0.2) / 4)


def test_sequence_without_ground_truth_as_motmetrics():
    # mot_oracles.py motmetrics empty.txt h3.txt --frames 4 (h3: 3 boxes in frames 1 and 3)
    none = read_mot("# no rows\n")
    hyp = read_mot("1,5,0,0,10,10\n3,5,0,0,10,10\n3,6,50,0,10,10\n")
    s = evaluate_mot(none, hyp, frames=range(1, 5), events=True)
    assert (s.num_frames, s.num_false_positives, s.num_objects, s.num_detections) == (4, 3, 0, 0)
    assert s.mota == -math.inf and s.moda == -math.inf
    assert math.isnan(s.idr) and math.isnan(s.recall) and math.isnan(s.motp)
    assert (s.idf1, s.idp, s.precision, s.mostly_lost) == (0.0, 0.0, 0.0, 0)
    assert _log(s.events) == [(1, "FP", None, 5), (3, "FP", None, 5), (3, "FP", None, 6)]
    # neither ground truth nor hypotheses: py-motmetrics gives NaN MOTA, IDF1, IDP, IDR,
    # precision, recall; ds_jax keeps IDP = precision = 0 without hypotheses (documented)
    e = evaluate_mot(none, none, frames=range(1, 5))
    assert e.num_frames == 4 and all(math.isnan(v) for v in (e.mota, e.idf1, e.idr, e.recall))
    assert (e.idp, e.precision) == (0.0, 0.0)


def test_cli_json_keys_events_and_frames(tmp_path, capsys):
    gt, hyp = tmp_path / "gt.txt", tmp_path / "hyp.txt"
    gt.write_text("".join(f"{f},{i},-1,-1,-1,-1,1,{x},0,0\n" for f, i, x in E1_GT))
    hyp.write_text("".join(f"{f},{i},-1,-1,-1,-1,1,{x},0,0\n" for f, i, x in E1_HYP))
    out, ev = tmp_path / "m.json", tmp_path / "ev.csv"
    assert (
        _cli_mot.main(
            [
                "mot",
                str(gt),
                str(hyp),
                "--distance",
                "euclidean",
                "--threshold",
                "0.5",
                "--frames",
                "5",
                "--json",
                str(out),
                "--events",
                str(ev),
            ]
        )
        == 0
    )
    d = json.loads(out.read_text())
    for k in (
        "hota",
        "deta",
        "assa",
        "loca",
        "detre",
        "detpr",
        "assre",
        "asspr",
        "moda",
        "num_transfer",
        "num_ascend",
        "num_migrate",
        "num_detections",
        "mota",
        "motp",
        "idf1",
        "num_switches",
        "num_matches",
    ):
        assert k in d, k
    assert (d["num_frames"], d["num_transfer"], d["num_ascend"], d["num_migrate"]) == (5, 2, 1, 1)
    assert len(d["hota_alpha"]["alpha"]) == 19 and d["max_switch_time"] is None
    rows = list(csv.DictReader(ev.open()))
    assert [(int(r["frame"]), r["type"], int(r["oid"]), int(r["hid"])) for r in rows] == E1_LOG
    assert "num_transfer" in capsys.readouterr().out
    # a sequence without ground truth: MOTA -inf is written as null
    empty = tmp_path / "empty.txt"
    empty.write_text("")
    assert (
        _cli_mot.main(["mot", str(empty), str(hyp), "--distance", "euclidean", "--json", str(out)])
        == 0
    )
    assert json.loads(out.read_text())["mota"] is None


def test_bad_options():
    g, h = _points(E1_GT), _points(E1_HYP)
    kw = {"distance": "euclidean", "threshold": 0.5}
    with pytest.raises(ValueError, match="max_switch_time"):
        evaluate_mot(g, h, max_switch_time=-1, **kw)
    with pytest.raises(ValueError, match="max_switch_time"):
        evaluate_mot(g, h, max_switch_time="soon", **kw)
    with pytest.raises(ValueError, match="continuity"):
        evaluate_mot(g, h, continuity="sticky", **kw)
    with pytest.raises(ValueError, match="frames: expected integers"):
        evaluate_mot(g, h, frames=[1.5, 2], **kw)
    with pytest.raises(ValueError, match="frames: expected a 1-D"):
        evaluate_mot(g, h, frames=np.ones((2, 2)), **kw)
    with pytest.raises(TypeError, match="MOTEvents"):
        write_mot_events("x.csv", [])
    s = mot_metrics([1], [1], [[0.0]], [1], [1], [[0.0]], distance="euclidean", threshold=1)
    assert s.events is None and s.num_transfer == 0


def test_fast_reader_equals_the_line_reader(monkeypatch):
    # read_mot parses plain files with NumPy's C reader and anything else line by line; on
    # random rows with awkward tokens the fast path, where it answers, gives the line
    # reader's MOTData exactly (the reference here), and leaves the rest to it
    from ds_jax.spatial import _metrics

    toks = ["1", "-1", "0", "3.5", "1e3", "007", "+4", " 5", "1.", ".5", "9007199254740993",
            "9007199254740991", "nan", "inf", "1_0", "", "1e-400", "-0", "4.9e-324"]
    rng = np.random.default_rng(0)
    answered = 0
    for _ in range(400):
        ncol = int(rng.integers(5, 12))
        lines = [",".join(toks[int(rng.integers(len(toks)))] if rng.random() < 0.3
                          else str(int(rng.integers(1, 9))) for _ in range(ncol))
                 for _ in range(int(rng.integers(1, 5)))]
        fast = _metrics._read_mot_fast(lines)
        if fast is None:
            continue
        answered += 1
        with monkeypatch.context() as m:
            m.setattr(_metrics, "_read_mot_fast", lambda lines: None)
            slow = read_mot("\n".join(lines) + "\n")
        for a, b in zip(fast, slow, strict=True):
            assert np.array_equal(a, b, equal_nan=True), lines
    assert answered > 20
