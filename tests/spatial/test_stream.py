"""Per-frame pipeline and CLI (ds_jax.spatial._stream, ds_jax.spatial._cli_frame).

Oracles: the real Kinect frame of five people (PCL test data, 1.8-2.7 m from the camera);
the Redwood trajectory's velocities from ``velocities_from_poses`` (a separate module)
for the stream's egomotion; synthetic scenes with known walker speeds, a still walker seen
from a moving robot (speed 0 with egomotion, the robot's speed without), a walker heading
at the sensor (collision at the 3 s horizon by ch.6 eq.9-10), and CLEAR-MOT of the tracks
against the rendered ground truth.
"""

from __future__ import annotations

import argparse
import json
import math

import cv2
import jax
import numpy as np
import pytest

from ds_jax.spatial import _cli_frame
from ds_jax.spatial._egomotion import velocities_from_poses
from ds_jax.spatial._io import Frame, Intrinsics, open_redwood
from ds_jax.spatial._lexical import Tokens
from ds_jax.spatial._metrics import evaluate_mot, read_mot
from ds_jax.spatial._scene import DetectorModel, Walker, ballistic_path, make_scene, robot_path
from ds_jax.spatial._stream import (
    KalmanTracker,
    SensorMotion,
    SyntaxTracker,
    SyntheticSequence,
    iter_sequence,
    read_jsonl,
    run_sequence,
)

from ..conftest import data_path

KINECT = ("525", "525", "319.5", "239.5")
KIN = Intrinsics(100.0, 100.0, 79.5, 59.5, 160, 120)
PERFECT = DetectorModel(miss_rate=0.0, fp_rate=0.0, box_noise_px=0.0)
TOKEN_FIELDS = {"class", "class_id", "probability", "box", "center", "width", "height",
                "position", "position_sensor", "n_valid", "hist_peak", "hist_sum",
                "life_time", "dynamic", "alive"}
TRACK_FIELDS = {"id", "track_age", "velocity", "speed", "direction", "acceleration",
                "predictions", "collision", "alert"}
S = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def _parser():
    p = argparse.ArgumentParser(prog="test")
    sub = p.add_subparsers(dest="cmd", required=True)
    _cli_frame.add_parsers(sub)
    return p


def _run_cli(*argv):
    args = _parser().parse_args(list(argv))
    return _cli_frame.handle(args)


@pytest.fixture(scope="module")
def model():
    return str(data_path("models", "yolov3-tiny", "yolov3-tiny.onnx"))


# ------------------------------------------------------------------- the frame CLI


def test_frame_cli_on_the_kinect_frame(tmp_path, model, capsys):
    d = data_path("external", "rgbd-people-pcl")
    out = tmp_path / "tokens.json"
    rc = _run_cli("frame", "--rgb", str(d / "five_people_rgb.png"),
                  "--depth", str(d / "five_people_depth_mm.png"), "--depth-scale", "1000",
                  "--intrinsics", *KINECT, "--model", model, "--json", str(out))
    assert rc == 0
    toks = json.loads(out.read_text())
    assert isinstance(toks, list) and toks
    assert all(TOKEN_FIELDS <= set(t) for t in toks)
    people = [t for t in toks if t["class"] == "person"]
    z = [t["position"][2] for t in people if t["position"] is not None]
    assert sum(1.8 <= v <= 2.7 for v in z) >= 4, z
    for t in people:
        x0, y0, x1, y1 = t["box"]
        assert 0 <= x0 < x1 <= 640 and 0 <= y0 < y1 <= 480
        assert 0 < t["probability"] <= 1 and t["dynamic"] and t["alive"]
        # the camera frame and the sensor frame (x_s = z, y_s = -x, z_s = -y) agree
        np.testing.assert_allclose(t["position_sensor"], S @ np.array(t["position"]),
                                   atol=2e-6)
    assert "person" in capsys.readouterr().out


# --------------------------------------------------------------------- the run CLI


def test_run_cli_on_the_redwood_folder(tmp_path, model):
    folder = data_path("rgbd", "open3d_testdata", "RGBD")
    out = tmp_path / "run.jsonl"
    mot = tmp_path / "hyp.txt"
    rc = _run_cli("run", str(folder), "--model", model, "--out", str(out), "--egomotion",
                  "groundtruth", "--no-progress", "--mot", str(mot))
    assert rc == 0
    lines = out.read_text().splitlines()
    assert len(lines) == 5
    recs = [json.loads(ln) for ln in lines]
    assert [r["frame"] for r in recs] == list(range(5))
    np.testing.assert_allclose([r["time"] for r in recs], np.arange(5) / 30.0, atol=1e-6)
    for r in recs:
        assert {"frame", "time", "timestamp", "source", "sensor", "n_tokens", "record", "stop",
                "tokens"} <= set(r)
        assert r["n_tokens"] == len(r["tokens"])
        for t in r["tokens"]:
            assert TOKEN_FIELDS | TRACK_FIELDS <= set(t)
            if t["predictions"] is not None:
                assert set(t["predictions"]) == {"1", "3", "5"}
            assert set(t["collision"]) == {"0", "1", "3", "5"}
    # egomotion: the Redwood trajectory's velocities, camera axes -> sensor axes
    seq = open_redwood(folder)
    ego = velocities_from_poses(seq.groundtruth.poses, seq.groundtruth.timestamps)
    for i in range(1, 5):
        np.testing.assert_allclose(recs[i]["sensor"]["linear"],
                                   S @ np.asarray(ego.linear[i - 1]), atol=1e-5)
        np.testing.assert_allclose(recs[i]["sensor"]["angular"],
                                   S @ np.asarray(ego.angular[i - 1]), atol=1e-5)
    assert recs[0]["sensor"]["linear"] == [0.0, 0.0, 0.0]
    n_tracked = sum(t["id"] is not None for r in recs for t in r["tokens"])
    assert len(read_mot(mot).frame) == n_tracked

    # RGB-D visual odometry instead of the trajectory: within 0.08 m/s (about 2.5 mm per
    # frame at 30 Hz); no tracker: no tracking fields
    odo = list(iter_sequence(folder, model, egomotion="odometry", tracker="none"))
    for i in range(1, 5):
        assert odo[i]["sensor"]["motion_ok"]
        np.testing.assert_allclose(odo[i]["sensor"]["linear"],
                                   S @ np.asarray(ego.linear[i - 1]), atol=0.08)
    assert all(not (TRACK_FIELDS & set(t)) for r in odo for t in r["tokens"])
    assert odo[0]["stop"] is None


def test_run_cli_writes_a_video_of_three_frames(tmp_path, model):
    folder = data_path("rgbd", "open3d_testdata", "RGBD")
    vid = tmp_path / "run.mp4"
    rc = _run_cli("run", str(folder), "--model", model, "--out", str(tmp_path / "r.jsonl"),
                  "--no-progress", "--max-frames", "3", "--video", str(vid))
    assert rc == 0
    recs = [json.loads(ln) for ln in (tmp_path / "r.jsonl").read_text().splitlines()]
    seq = open_redwood(folder)
    h, w = seq[0].rgb.shape[:2]
    if vid.is_file():  # mp4v available: read it back with OpenCV
        cap = cv2.VideoCapture(str(vid))
        n = 0
        while True:
            ok, f = cap.read()
            if not ok:
                break
            n += 1
            assert f.shape[:2] == (h, w + h)
        cap.release()
        assert n == 3
        assert abs(cv2.VideoCapture(str(vid)).get(cv2.CAP_PROP_FPS) - 30.0) < 0.5
    else:  # no codec: PNG frames, the first equal to the composed image
        from ds_jax.spatial import compose

        files = sorted((tmp_path / "run_frames").glob("frame_*.png"))
        assert len(files) == 3
        back = cv2.cvtColor(cv2.imread(str(files[0])), cv2.COLOR_BGR2RGB)
        np.testing.assert_array_equal(back, compose(seq[0].rgb, recs[0]))


# ----------------------------------------------------------------------- bad input


def _write_pair(folder, rgb_hw=(24, 32), depth_hw=(24, 32), depth_dtype=np.uint16):
    folder.mkdir(parents=True, exist_ok=True)
    rgb = folder / "rgb.png"
    dep = folder / "depth.png"
    cv2.imwrite(str(rgb), np.full(rgb_hw + (3,), 128, np.uint8))
    cv2.imwrite(str(dep), np.full(depth_hw, 100, depth_dtype))
    return str(rgb), str(dep)


def test_frame_cli_bad_input(tmp_path, model, capsys):
    rgb, dep = _write_pair(tmp_path)
    base = ["--depth-scale", "1000", "--intrinsics", "30", "30", "15.5", "11.5"]
    out = str(tmp_path / "o.json")
    with pytest.raises(FileNotFoundError) as e:
        _run_cli("frame", "--rgb", str(tmp_path / "missing.png"), "--depth", dep, *base,
                 "--model", model, "--json", out)
    assert e.value.filename.endswith("missing.png")
    with pytest.raises(FileNotFoundError) as e:
        _run_cli("frame", "--rgb", rgb, "--depth", dep, *base,
                 "--model", str(tmp_path / "none.onnx"), "--json", out)
    assert e.value.filename.endswith("none.onnx")
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"this is not an onnx model")
    with pytest.raises(ValueError, match="could not load"):
        _run_cli("frame", "--rgb", rgb, "--depth", dep, *base, "--model", str(bad),
                 "--json", out)
    small_rgb, big_dep = _write_pair(tmp_path / "mismatch", rgb_hw=(24, 32), depth_hw=(48, 64))
    with pytest.raises(ValueError, match="size mismatch"):
        _run_cli("frame", "--rgb", small_rgb, "--depth", big_dep, *base, "--model", model,
                 "--json", out)
    r8, d8 = _write_pair(tmp_path / "eight", depth_dtype=np.uint8)
    with pytest.raises(ValueError, match="16-bit"):
        _run_cli("frame", "--rgb", r8, "--depth", d8, *base, "--model", model, "--json", out)
    with pytest.raises(ValueError, match="FX, FY > 0"):
        _run_cli("frame", "--rgb", rgb, "--depth", dep, "--depth-scale", "1000",
                 "--intrinsics", "0", "30", "15.5", "11.5", "--model", model, "--json", out)
    with pytest.raises(ValueError, match="principal point"):
        _run_cli("frame", "--rgb", rgb, "--depth", dep, "--depth-scale", "1000",
                 "--intrinsics", "30", "30", "319.5", "239.5", "--model", model,
                 "--json", out)
    with pytest.raises(SystemExit):  # argparse: a confidence outside [0, 1)
        _run_cli("frame", "--rgb", rgb, "--depth", dep, *base, "--model", model,
                 "--conf", "1.5", "--json", out)
    with pytest.raises(SystemExit):  # argparse: a non-positive depth scale
        _run_cli("frame", "--rgb", rgb, "--depth", dep, "--depth-scale", "0",
                 "--intrinsics", "30", "30", "15.5", "11.5", "--model", model, "--json", out)
    # standalone entry: one error line, exit status 2
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:
        _cli_frame.main(["frame", "--rgb", str(tmp_path / "missing.png"), "--depth", dep,
                         *base, "--model", model, "--json", out])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "missing.png: no such file" in err[0]


def test_run_cli_bad_input(tmp_path, model):
    out = str(tmp_path / "o.jsonl")
    with pytest.raises(FileNotFoundError):
        _run_cli("run", str(tmp_path / "nope"), "--model", model, "--out", out)
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="unknown RGB-D folder layout"):
        _run_cli("run", str(tmp_path / "empty"), "--model", model, "--out", out,
                 "--no-progress")
    folder = data_path("rgbd", "open3d_testdata", "RGBD")
    with pytest.raises(FileNotFoundError):
        _run_cli("run", str(folder), "--model", model, "--out", out, "--egomotion",
                 str(tmp_path / "traj.txt"))
    with pytest.raises(FileNotFoundError):
        _run_cli("run", str(folder), "--model", str(tmp_path / "m.onnx"), "--out", out)
    with pytest.raises(SystemExit):
        _run_cli("run", str(folder), "--model", model, "--out", out, "--tracker", "magic")
    with pytest.raises(ValueError, match="intrinsics"):
        run_sequence([Frame(np.zeros((4, 4, 3), np.uint8), np.ones((4, 4), np.float32), 0.0)],
                     detections=[(np.zeros((0, 4)), np.zeros(0), np.zeros(0, int))],
                     progress=False)
    with pytest.raises(ValueError, match="model"):
        run_sequence([Frame(np.zeros((4, 4, 3), np.uint8), np.ones((4, 4), np.float32), 0.0)],
                     intrinsics=(4.0, 4.0, 1.5, 1.5), progress=False)
    with pytest.raises(ValueError, match="tracker"):
        run_sequence([Frame(np.zeros((4, 4, 3), np.uint8), np.ones((4, 4), np.float32), 0.0)],
                     intrinsics=(4.0, 4.0, 1.5, 1.5), tracker="magic", progress=False,
                     detections=[(np.zeros((0, 4)), np.zeros(0), np.zeros(0, int))])


def test_run_skips_a_corrupt_frame(capsys):
    rgb = np.zeros((4, 4, 3), np.uint8)
    good = [Frame(rgb, np.ones((4, 4), np.float32), 0.1 * i) for i in range(4)]
    frames = list(good)
    frames[2] = Frame(rgb, np.ones((4, 5), np.float32), 0.2)  # depth/image size mismatch
    det = [(np.array([[0.5, 0.5, 3.5, 3.5]]), np.array([0.9]), np.array([0]))] * 4
    s = run_sequence(frames, detections=det, intrinsics=(4.0, 4.0, 1.5, 1.5), progress=False)
    assert s.n_frames == 3 and s.skipped == (2,)
    assert "skipping frame 2" in capsys.readouterr().err
    recs = list(iter_sequence(frames, detections=det, intrinsics=(4.0, 4.0, 1.5, 1.5)))
    assert [r["frame"] for r in recs] == [0, 1, 3]
    with pytest.raises(ValueError, match=r"source\[2\]"):
        run_sequence(frames, detections=det, intrinsics=(4.0, 4.0, 1.5, 1.5),
                     progress=False, on_error="raise")
    with pytest.raises(ValueError, match="on_error"):
        run_sequence(good, detections=det, intrinsics=(4.0, 4.0, 1.5, 1.5), progress=False,
                     on_error="ignore")


# ------------------------------------------------------------- synthetic sequences


def _crossing_scene():
    """Robot driving +x at 0.3 m/s; A stands at (5, 1.5); B crosses (3, -1.2) -> +y at 0.6."""
    a = Walker(ballistic_path((5.0, 1.5), (0.0, 0.0)), color=(0.9, 0.2, 0.2))
    b = Walker(ballistic_path((3.0, -1.2), (0.0, 0.6)), color=(0.2, 0.3, 0.9))
    return make_scene([a, b], robot=robot_path([0.0], [0.3], [0.0]), capacity=3,
                      room=((-2.0, -6.0, 0.0), (12.0, 6.0, 3.0)))


TIMES = np.arange(20) * 0.1


@pytest.fixture(scope="module")
def crossing(tmp_path_factory):
    seq = SyntheticSequence(_crossing_scene(), TIMES, KIN, detector=PERFECT)
    d = tmp_path_factory.mktemp("stream")
    summary = run_sequence(seq, out_jsonl=d / "run.jsonl", egomotion="groundtruth",
                           with_truth=True, mot_out=d / "hyp.txt", progress=True)
    seq.write_mot_truth(d / "gt.txt")
    return seq, summary, read_jsonl(d / "run.jsonl"), d


def _track_of(recs, truth_id):
    """Per frame, the token whose box best overlaps the truth instance's box."""
    out = []
    for r in recs:
        tb = next((t["box"] for t in r["truth"] if t["id"] == truth_id), None)
        best, best_iou = None, 0.3
        for t in r["tokens"]:
            if tb is None:
                break
            a, b = np.array(t["box"]), np.array(tb)
            iw = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
            ih = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
            inter = iw * ih
            iou = inter / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter)
            if iou > best_iou:
                best, best_iou = t, iou
        out.append(best)
    return out


def test_synthetic_stream_tracks_and_speeds(crossing):
    _, summary, recs, _ = crossing
    assert summary.n_frames == len(TIMES) == len(recs)
    assert summary.n_tokens == sum(r["n_tokens"] for r in recs)
    for k, true_speed in ((0, 0.0), (1, 0.6)):  # A stands, B walks at 0.6 m/s
        toks = _track_of(recs, k)
        assert all(t is not None for t in toks), k
        ids = {t["id"] for t in toks}
        assert len(ids) == 1 and None not in ids, (k, ids)  # one identity throughout
        late = [t["speed"] for t in toks[-6:]]
        assert all(s is not None for s in late)
        np.testing.assert_allclose(late, true_speed, atol=0.12)
        assert all(TOKEN_FIELDS | TRACK_FIELDS <= set(t) for t in toks)
        np.testing.assert_allclose([t["life_time"] for t in toks], TIMES, atol=1e-6)
    # B's heading over the ground, in the sensor frame: +y (left), atan2 = +90°
    b_dir = [t["direction"] for t in _track_of(recs, 1)[-6:]]
    np.testing.assert_allclose(b_dir, math.pi / 2, atol=0.25)
    # the sensor's velocity: 0.3 m/s forward (sensor x), no rotation
    for r in recs[1:]:
        np.testing.assert_allclose(r["sensor"]["linear"], [0.3, 0.0, 0.0], atol=1e-9)
        np.testing.assert_allclose(r["sensor"]["angular"], 0.0, atol=1e-9)
    # predictions follow ch.6 eq.9-10 (corrected): P + d(T)·(cos D, sin D, 0)
    t = _track_of(recs, 1)[-1]
    for h in (1.0, 3.0, 5.0):
        a = t["acceleration"] or 0.0
        d = t["speed"] * h + a * h * h / 2
        if t["speed"] * a < 0:
            tau = min(h, -t["speed"] / a)
            d = t["speed"] * tau + a * tau * tau / 2
        want = np.array(t["position_sensor"]) + d * np.array(
            [math.cos(t["direction"]), math.sin(t["direction"]), 0.0])
        np.testing.assert_allclose(t["predictions"][f"{h:g}"], want, atol=1e-5)
    # B walks across, not towards the robot: no alert
    assert not any(r["stop"] for r in recs)


def test_still_walker_seems_to_move_without_egomotion(crossing):
    seq, _, _, _ = crossing
    recs = list(iter_sequence(seq, egomotion="none", with_truth=True))
    late = [t["speed"] for t in _track_of(recs, 0)[-6:]]
    np.testing.assert_allclose(late, 0.3, atol=0.1)  # the robot's own speed
    assert all(r["sensor"]["linear"] == [0.0, 0.0, 0.0] for r in recs)


def test_synthetic_stream_mot_against_truth(crossing):
    _, _, _, d = crossing
    summary = evaluate_mot(read_mot(d / "gt.txt"), read_mot(d / "hyp.txt"))
    assert summary.num_switches == 0
    assert summary.mota >= 0.9
    assert summary.idf1 >= 0.9


def test_collision_alert_for_a_walker_heading_at_the_sensor(tmp_path):
    # robot still; C walks straight at it from 3.5 m at 0.8 m/s. Its token lies ≈ r = 0.25 m
    # nearer than its axis, at P = 3.25 - 0.8 t; the 3 s forecast P - 2.4 (ch.6 eq.9-10) is
    # within 0.5 m of the sensor for 0.44 < t < 1.69 s, the 1 s forecast and "now" are not
    c = Walker(ballistic_path((3.5, 0.0), (-0.8, 0.0)))
    sc = make_scene([c], capacity=3, room=((-2.0, -6.0, 0.0), (12.0, 6.0, 3.0)))
    seq = SyntheticSequence(sc, TIMES, KIN, detector=PERFECT)
    recs = list(iter_sequence(seq, egomotion="groundtruth"))
    late = [r["tokens"][0] for r in recs[8:16]]
    assert all(t["collision"]["3"] and t["alert"] for t in late)
    assert all(r["record"] and r["stop"] for r in recs[8:16])
    assert not any(t["collision"]["0"] for t in late)  # not yet within 0.5 m now
    np.testing.assert_allclose([t["speed"] for t in late], 0.8, atol=0.1)
    np.testing.assert_allclose([abs(t["direction"]) for t in late], math.pi, atol=0.1)


def test_syntax_tracker_stream_and_adapter(crossing):
    seq, _, _, _ = crossing
    recs = list(iter_sequence(seq, egomotion="groundtruth", tracker="syntax",
                              with_truth=True))
    b = _track_of(recs, 1)
    # ch.6 matcher: 0.035 < displacement < 0.15 m per frame; B moves 0.06 m per 0.1 s
    assert len({t["id"] for t in b[1:]}) == 1
    np.testing.assert_allclose([t["speed"] for t in b[3:]], 0.6, atol=0.15)

    # the adapter on hand-made tokens: a token 0.1 m further after 0.5 s keeps its id
    trk = SyntaxTracker()
    k = 32  # the stream's default capacity: the compiled steps are shared

    def tokens(x):
        z = np.zeros(k)
        return Tokens(class_id=np.zeros(k, np.int32), prob=np.ones(k), center=np.zeros((k, 2)),
                      width=z, height=z, position=np.zeros((k, 3)),
                      position_sensor=np.array([[x, 0.0, 0.0]] + [[9.0, 9.0, 0.0]] * (k - 1)),
                      valid3d=np.ones(k, bool), n_valid=np.ones(k, np.int32),
                      hist_peak=np.zeros(k, np.int32), hist_sum=np.ones(k, np.int32),
                      life_time=z, mask=np.arange(k) == 0)

    still = SensorMotion(0.0, 0.0, np.eye(4), np.zeros(3), np.zeros(3), True)
    t0 = trk.update(tokens(2.0), still, 0.0)
    t1 = trk.update(tokens(2.1), still._replace(time=0.5, dt=0.5), 0.5)
    assert t0.track_id[0] == t1.track_id[0] == 0 and t1.track_id[1] == -1
    assert bool(t1.has_velocity[0]) and t1.speed[0] == pytest.approx(0.2)
    kal = KalmanTracker()
    k0 = kal.update(tokens(2.0), still, 0.0)
    k1 = kal.update(tokens(2.1), still._replace(time=0.5, dt=0.5), 0.5)
    assert k0.track_id[0] == k1.track_id[0] >= 0 and k1.track_id[1] == -1
    kal.reset()
    assert kal.update(tokens(5.0), still, 0.0).track_id[0] == 0


def test_synthetic_sequence_frames_and_errors():
    seq = SyntheticSequence(_crossing_scene(), TIMES[:3], KIN, detector=PERFECT,
                            depth_rel_std=0.01)
    f = seq[1]
    assert isinstance(f, Frame) and f.rgb.shape == (120, 160, 3) and f.depth.dtype == np.float32
    assert f.timestamp == pytest.approx(0.1)
    clean = seq.rendered(1).depth
    ok = clean > 0
    rel = f.depth[ok] / clean[ok] - 1
    assert 0.005 < np.std(rel) < 0.015
    boxes, _, _, mask = seq.detections(1)
    assert mask[:2].all() and not mask[2:].any()
    np.testing.assert_allclose(boxes[:2], seq.truth(1).box[:2])
    assert len(seq[0:2]) == 2 and len(seq) == 3
    gt = seq.groundtruth
    np.testing.assert_allclose(gt.poses[2][:3, 3], [0.06, 0.0, 0.8], atol=1e-12)
    with pytest.raises(IndexError):
        seq[3]
    with pytest.raises(ValueError, match="times"):
        SyntheticSequence(_crossing_scene(), [0.0, 0.0], KIN)
    with pytest.raises(TypeError, match="Intrinsics"):
        SyntheticSequence(_crossing_scene(), [0.0], (1.0, 1.0, 1.0, 1.0))
    with pytest.raises(ValueError, match="egomotion"):
        list(iter_sequence([seq[0]], detections=[seq.detections(0)],
                           intrinsics=(100.0, 100.0, 79.5, 59.5), egomotion="groundtruth"))
    with pytest.raises(ValueError, match="timestamp"):
        list(iter_sequence([seq[1], seq[0]], detections=[seq.detections(1), seq.detections(0)],
                           intrinsics=(100.0, 100.0, 79.5, 59.5)))
    assert jax.tree_util.tree_structure(seq.truth(0)) is not None
