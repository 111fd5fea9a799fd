"""RGB-D folder readers, intrinsics, trajectory files (ds_jax.spatial._io).

Oracles: images written here with cv2.imwrite and compared pixel for pixel; scipy's
Rotation for quaternion <-> matrix; a brute-force greedy association written out in the
test; the raw numbers of the shared Redwood trajectory.log.
"""

from __future__ import annotations

import itertools

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ds_jax.spatial._io import (
    INTRINSICS_PRESETS,
    Frame,
    Intrinsics,
    RGBDSequence,
    Trajectory,
    associate,
    check_frame,
    check_poses,
    matrix_to_quaternion,
    open_redwood,
    open_rgbd,
    open_tum_rgbd,
    pose_matrix,
    quaternion_to_matrix,
    read_frame,
    read_redwood_log,
    read_tum_list,
    read_tum_trajectory,
    write_redwood_log,
    write_tum_trajectory,
)
from tests.conftest import data_path

H, W = 6, 8
RNG = np.random.default_rng(7)


# ------------------------------------------------------------------- tiny TUM folder


def _write_tum(folder, rgb_stamps, depth_stamps, comment=True):
    (folder / "rgb").mkdir(parents=True)
    (folder / "depth").mkdir()
    imgs, deps = [], []
    lines_r = ["# color images", "# timestamp filename"] if comment else []
    lines_d = ["# depth maps"] if comment else []
    for k, t in enumerate(rgb_stamps):
        bgr = RNG.integers(0, 256, (H, W, 3), dtype=np.uint8)
        name = f"rgb/{t:.6f}.png"
        assert cv2.imwrite(str(folder / name), bgr)
        imgs.append(bgr)
        lines_r.append(f"{t:.6f} {name}")
    for k, t in enumerate(depth_stamps):
        raw = RNG.integers(0, 20000, (H, W), dtype=np.uint16)
        raw[0, :3] = 0  # invalid pixels
        name = f"depth/{t:.6f}.png"
        assert cv2.imwrite(str(folder / name), raw)
        deps.append(raw)
        lines_d.append(f"{t:.6f} {name}")
    (folder / "rgb.txt").write_text("\n".join(lines_r) + "\n\n")
    (folder / "depth.txt").write_text("\n".join(lines_d) + "\n")
    return imgs, deps


def test_tum_folder_round_trip(tmp_path):
    t_rgb = [100.0, 100.033, 100.066]
    # depth 2 is 0.025 s from every colour image: unmatched; depth 0..1 within 0.02 s
    t_dep = [100.005, 100.045, 100.091]
    imgs, deps = _write_tum(tmp_path, t_rgb, t_dep)
    seq = open_tum_rgbd(tmp_path)
    assert isinstance(seq, RGBDSequence) and seq.layout == "tum" and seq.groundtruth is None
    # rgb 0 <-> depth 0 (5 ms), rgb 1 <-> depth 1 (12 ms); rgb 2: nearest depth is 25 ms
    assert len(seq) == 2
    np.testing.assert_array_equal(seq.timestamps, [100.0, 100.033])
    for k, f in enumerate(seq):
        assert isinstance(f, Frame)
        np.testing.assert_array_equal(f.rgb, imgs[k][:, :, ::-1])  # BGR on disk -> RGB
        assert f.depth.dtype == np.float32 and f.rgb.dtype == np.uint8
        np.testing.assert_array_equal(f.depth, (deps[k].astype(np.float32) /
                                                np.float32(5000.0)))
        assert np.all(f.depth[0, :3] == 0)
        assert f.timestamp == t_rgb[k]
    f_last = seq[-1]
    assert f_last.timestamp == t_rgb[1]
    assert [f.timestamp for f in seq[0:2]] == t_rgb[:2]
    with pytest.raises(IndexError):
        seq[2]
    with pytest.raises(TypeError):
        seq["0"]
    # a looser tolerance pairs the third image too; auto layout detection finds TUM
    seq3 = open_rgbd(tmp_path, max_difference=0.03)
    assert len(seq3) == 3 and seq3.layout == "tum"


def test_tum_groundtruth_and_list_parsing(tmp_path):
    _write_tum(tmp_path, [1.0, 2.0], [1.001, 2.001], comment=False)
    (tmp_path / "groundtruth.txt").write_text(
        "# ground truth\n1.0 1 2 3 0 0 0 1\n2.0 1 2 3 0 0 1 0\n")
    seq = open_tum_rgbd(tmp_path)
    assert seq.groundtruth is not None and seq.groundtruth.poses.shape == (2, 4, 4)
    np.testing.assert_allclose(seq.groundtruth.poses[1, :3, :3], np.diag([-1.0, -1.0, 1.0]),
                               atol=1e-15)
    ts, names = read_tum_list(tmp_path / "rgb.txt")
    np.testing.assert_array_equal(ts, [1.0, 2.0])
    assert names == ["rgb/1.000000.png", "rgb/2.000000.png"]


def test_tum_errors(tmp_path):
    with pytest.raises(FileNotFoundError):
        open_tum_rgbd(tmp_path / "nope")
    with pytest.raises(FileNotFoundError):
        open_tum_rgbd(tmp_path)  # no rgb.txt
    _write_tum(tmp_path, [1.0, 2.0], [1.001, 2.001])
    (tmp_path / "depth" / "2.001000.png").unlink()
    with pytest.raises(FileNotFoundError, match="depth image"):
        open_tum_rgbd(tmp_path)
    bad = tmp_path / "bad.txt"
    bad.write_text("1.0\n")
    with pytest.raises(ValueError, match="bad.txt:1"):
        read_tum_list(bad)
    bad.write_text("# c\nabc rgb/x.png\n")
    with pytest.raises(ValueError, match="bad.txt:2"):
        read_tum_list(bad)
    far = tmp_path / "far"
    _write_tum(far, [1.0], [1.5])
    with pytest.raises(ValueError, match="no colour/depth pair"):
        open_tum_rgbd(far)
    with pytest.raises(ValueError, match="unknown RGB-D folder layout"):
        open_rgbd(tmp_path / "rgb")
    with pytest.raises(ValueError, match="layout"):
        open_rgbd(far, layout="kinect")


# ------------------------------------------------------------------------ association


def _greedy_oracle(a, b, md):
    """Brute force: all pairs, sorted by (|Δ|, i, j), taken while both are unused."""
    cands = sorted((abs(x - y), i, j) for (i, x), (j, y) in
                   itertools.product(enumerate(a), enumerate(b)) if abs(x - y) <= md)
    ua, ub, out = set(), set(), []
    for _, i, j in cands:
        if i not in ua and j not in ub:
            ua.add(i)
            ub.add(j)
            out.append((i, j))
    return sorted(out, key=lambda p: (a[p[0]], p[0]))


def test_associate_edge_cases():
    # two colour stamps compete for one depth stamp: the nearer wins, the other is dropped
    ia, ib = associate([0.0, 0.01], [0.008])
    assert ia.tolist() == [1] and ib.tolist() == [0]
    # boundary: exactly max_difference is accepted (binary-exact values), beyond is not
    ia, ib = associate([0.0, 1.0], [0.0078125, 1.0078126], max_difference=0.0078125)
    assert ia.tolist() == [0] and ib.tolist() == [0]
    # tie: equal distances -> lower index first (a), then lower b
    ia, ib = associate([1.0], [0.5, 1.5], max_difference=0.5)
    assert ia.tolist() == [0] and ib.tolist() == [0]
    # offset shifts b
    ia, ib = associate([10.0, 11.0], [0.0, 1.0], max_difference=0.01, offset=10.0)
    assert ia.tolist() == [0, 1] and ib.tolist() == [0, 1]
    # empty inputs and no candidates
    for a, b in (([], [1.0]), ([1.0], []), ([1.0], [2.0])):
        ia, ib = associate(a, b)
        assert ia.size == ib.size == 0 and ia.dtype == np.int64
    with pytest.raises(ValueError, match="max_difference"):
        associate([1.0], [1.0], max_difference=-1)
    with pytest.raises(ValueError, match="finite"):
        associate([np.nan], [1.0])


def test_associate_matches_brute_force():
    rng = np.random.default_rng(3)
    for trial in range(30):
        a = np.sort(rng.uniform(0, 1, rng.integers(0, 25)))
        b = rng.permutation(np.sort(rng.uniform(0, 1, rng.integers(0, 25))))  # unsorted b
        md = rng.choice([0.005, 0.02, 0.1])
        ia, ib = associate(a, b, md)
        assert list(zip(ia.tolist(), ib.tolist())) == _greedy_oracle(a, b, md), trial


# -------------------------------------------------------------------------- frames


def test_read_frame_errors(tmp_path):
    bgr = np.zeros((H, W, 3), np.uint8)
    cv2.imwrite(str(tmp_path / "c.png"), bgr)
    cv2.imwrite(str(tmp_path / "d.png"), np.ones((H, W), np.uint16))
    cv2.imwrite(str(tmp_path / "d_small.png"), np.ones((H, W - 1), np.uint16))
    cv2.imwrite(str(tmp_path / "d8.png"), np.ones((H, W), np.uint8))
    (tmp_path / "junk.png").write_bytes(b"not an image")
    f = read_frame(tmp_path / "c.png", tmp_path / "d.png", 1000.0, 3.5)
    assert f.depth.shape == (H, W) and f.timestamp == 3.5
    np.testing.assert_array_equal(f.depth, np.full((H, W), 0.001, np.float32))
    with pytest.raises(FileNotFoundError):
        read_frame(tmp_path / "missing.png", tmp_path / "d.png", 1000.0)
    with pytest.raises(ValueError, match="size mismatch"):
        read_frame(tmp_path / "c.png", tmp_path / "d_small.png", 1000.0)
    with pytest.raises(ValueError, match="16-bit"):
        read_frame(tmp_path / "c.png", tmp_path / "d8.png", 1000.0)
    with pytest.raises(ValueError, match="16-bit"):
        read_frame(tmp_path / "c.png", tmp_path / "c.png", 1000.0)  # colour as depth
    with pytest.raises(ValueError, match="unknown format"):
        read_frame(tmp_path / "junk.png", tmp_path / "d.png", 1000.0)
    with pytest.raises(ValueError, match="depth_scale"):
        read_frame(tmp_path / "c.png", tmp_path / "d.png", 0.0)


def test_check_frame():
    rgb = np.zeros((H, W, 3), np.uint8)
    d = np.ones((H, W), np.float32)
    d_nan = d.copy()
    d_nan[0, 0] = np.nan
    assert check_frame(Frame(rgb, d_nan, 0.0)) is not None  # NaN = invalid is allowed
    bad = [
        (Frame(rgb.astype(np.float32), d, 0.0), "uint8"),
        (Frame(rgb, d.astype(np.float64), 0.0), "float32"),
        (Frame(rgb, d[:, :-1], 0.0), "width x height"),
        (Frame(rgb, -d, 0.0), ">= 0"),
        (Frame(rgb, d, float("nan")), "timestamp"),
    ]
    for f, msg in bad:
        with pytest.raises(ValueError, match=msg):
            check_frame(f)
    with pytest.raises(TypeError):
        check_frame((rgb, d, 0.0))


# ------------------------------------------------------------------------- Redwood


def test_redwood_shared_data():
    folder = data_path("rgbd", "open3d_testdata", "RGBD")
    seq = open_rgbd(folder)
    assert seq.layout == "redwood" and len(seq) == 5
    np.testing.assert_allclose(seq.timestamps, np.arange(5) / 30.0)
    f = seq[0]
    raw = cv2.imread(str(folder / "depth" / "00000.png"), cv2.IMREAD_UNCHANGED)
    assert f.rgb.shape == (480, 640, 3) and f.depth.shape == (480, 640)
    np.testing.assert_array_equal(f.depth, raw.astype(np.float32) / np.float32(1000.0))
    assert abs(float(f.depth.max()) - 2.702) < 1e-6
    np.testing.assert_array_equal(
        f.rgb, cv2.imread(str(folder / "color" / "00000.jpg"))[:, :, ::-1])
    gt = seq.groundtruth
    assert gt.poses.shape == (5, 4, 4)
    # numbers of trajectory.log, block 0 row 0 and block 4 row 2
    assert gt.poses[0, 0, 0] == -0.2739592186924325 and gt.poses[0, 0, 3] == -0.31057997014702826
    assert gt.poses[4, 2, 3] == 2.1203973483573484
    meta, P = read_redwood_log(folder / "trajectory.log")
    assert meta.tolist() == [[i, i, i + 1] for i in range(5)]
    np.testing.assert_array_equal(P, gt.poses)
    # the one real TUM frame (depth scale 5000) reads with read_frame
    tum = folder / "other_formats"
    fr = read_frame(tum / "TUM_color.png", tum / "TUM_depth.png", 5000.0)
    raw = cv2.imread(str(tum / "TUM_depth.png"), cv2.IMREAD_UNCHANGED)
    np.testing.assert_allclose(fr.depth, raw / 5000.0, rtol=1e-6)


def _write_redwood(folder, n, stems=None, log=True):
    (folder / "color").mkdir(parents=True)
    (folder / "depth").mkdir()
    stems = stems or [f"{i:05d}" for i in range(n)]
    for s in stems:
        cv2.imwrite(str(folder / "color" / f"{s}.png"), np.zeros((H, W, 3), np.uint8))
        cv2.imwrite(str(folder / "depth" / f"{s}.png"), np.full((H, W), 1500, np.uint16))
    if log:
        write_redwood_log(folder / "trajectory.log", np.tile(np.eye(4), (len(stems), 1, 1)))


def test_redwood_tmp_and_errors(tmp_path):
    a = tmp_path / "a"
    _write_redwood(a, 3)
    seq = open_redwood(a, frame_rate=10.0)
    np.testing.assert_allclose(seq.timestamps, [0.0, 0.1, 0.2])
    assert float(seq[1].depth[0, 0]) == pytest.approx(1.5)
    b = tmp_path / "b"
    _write_redwood(b, 2)
    (b / "depth" / "00001.png").rename(b / "depth" / "00009.png")
    with pytest.raises(ValueError, match="do not pair up"):
        open_redwood(b)
    c = tmp_path / "c"
    _write_redwood(c, 2, log=False)
    write_redwood_log(c / "trajectory.log", np.tile(np.eye(4), (3, 1, 1)))
    with pytest.raises(ValueError, match="3 poses for 2 frames"):
        open_redwood(c)
    d = tmp_path / "d"
    (d / "color").mkdir(parents=True)
    with pytest.raises(FileNotFoundError):
        open_redwood(d)
    with pytest.raises(ValueError, match="frame_rate"):
        open_redwood(a, frame_rate=0)


# --------------------------------------------------------------------- quaternions


def _random_rotations(n, rng):
    R = Rotation.random(n, random_state=rng).as_matrix()
    # add 180° rotations and the identity (branch edges of Shepperd's method)
    extra = [np.eye(3), np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]),
             np.diag([-1.0, -1.0, 1.0]),
             Rotation.from_rotvec(np.pi * np.array([1.0, 1.0, 0.0]) / np.sqrt(2)).as_matrix()]
    return np.concatenate([R, np.stack(extra)])


def test_quaternions_against_scipy():
    rng = np.random.default_rng(11)
    q = rng.normal(size=(50, 4)) * rng.uniform(0.2, 3.0, (50, 1))  # not normalised
    np.testing.assert_allclose(quaternion_to_matrix(q), Rotation.from_quat(q).as_matrix(),
                               atol=1e-14)
    R = _random_rotations(50, rng)
    qq = matrix_to_quaternion(R)
    assert np.all(qq[:, 3] >= 0)
    np.testing.assert_allclose(np.linalg.norm(qq, axis=1), 1.0, atol=1e-15)
    ref = Rotation.from_matrix(R).as_quat()
    ref = np.where(ref[:, 3:] < 0, -ref, ref)
    # 180° rotations: q and -q both have qw = 0; compare the rotation instead
    np.testing.assert_allclose(quaternion_to_matrix(qq), R, atol=1e-14)
    ok = np.abs(ref[:, 3]) > 1e-9
    np.testing.assert_allclose(qq[ok], ref[ok], atol=1e-14)
    T = pose_matrix(np.ones((2, 3)), np.array([[0, 0, 0, 1.0], [0, 0, 0, 2.0]]))
    np.testing.assert_array_equal(T[0], np.array([[1, 0, 0, 1], [0, 1, 0, 1], [0, 0, 1, 1],
                                                  [0, 0, 0, 1.0]]))
    with pytest.raises(ValueError, match="non-zero"):
        quaternion_to_matrix([0.0, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="shape"):
        quaternion_to_matrix([0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="shape"):
        matrix_to_quaternion(np.eye(4))
    with pytest.raises(ValueError, match="t:"):
        pose_matrix(np.ones(2), [0, 0, 0, 1.0])


# -------------------------------------------------------------------- trajectories


def test_tum_trajectory_round_trip(tmp_path):
    rng = np.random.default_rng(5)
    n = 20
    R = Rotation.random(n, random_state=rng).as_matrix()
    P = np.tile(np.eye(4), (n, 1, 1))
    P[:, :3, :3] = R
    P[:, :3, 3] = rng.normal(size=(n, 3))
    traj = Trajectory(1305031102.160407 + np.arange(n) * 0.0333, P)
    path = write_tum_trajectory(tmp_path / "t.txt", traj)
    back = read_tum_trajectory(path)
    np.testing.assert_array_equal(back.timestamps, traj.timestamps)
    np.testing.assert_allclose(back.poses, P, atol=1e-15)
    # comma separated, tabs and comments are read; the quaternion is normalised
    p2 = tmp_path / "t2.txt"
    p2.write_text("# header\n1.5,0.1,0.2,0.3,0,0,0,2\n\n2.5\t0 0 0 0 0 1 1\n")
    t2 = read_tum_trajectory(p2)
    np.testing.assert_array_equal(t2.timestamps, [1.5, 2.5])
    np.testing.assert_allclose(t2.poses[0, :3, 3], [0.1, 0.2, 0.3])
    np.testing.assert_allclose(t2.poses[1, :3, :3],
                               Rotation.from_rotvec([0, 0, np.pi / 2]).as_matrix(), atol=1e-15)


def test_trajectory_file_errors(tmp_path):
    p = tmp_path / "bad.txt"
    with pytest.raises(FileNotFoundError):
        read_tum_trajectory(p)
    for text, msg in (("1 2 3\n", "bad.txt:1: expected 8"),
                      ("# c\n1 0 0 0 0 0 0 x\n", "bad.txt:2"),
                      ("1 0 0 0 0 0 0 0\n", "zero quaternion"),
                      ("1 0 0 nan 0 0 0 1\n", "finite"),
                      ("# only comments\n", "no poses")):
        p.write_text(text)
        with pytest.raises(ValueError, match=msg):
            read_tum_trajectory(p)
    with pytest.raises(TypeError):
        write_tum_trajectory(tmp_path / "x.txt", np.eye(4))
    log = tmp_path / "bad.log"
    for text, msg in (("0 0 1\n1 0 0 0\n", "blocks of 5"),
                      ("0 0\n" + "1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n", "3 integers"),
                      ("0 0 1\n" + "1 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n", "4 numbers"),
                      ("0 0 1\n" + "2 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n", "orthonormal")):
        log.write_text(text)
        with pytest.raises(ValueError, match=msg):
            read_redwood_log(log)
    with pytest.raises(ValueError, match="meta"):
        write_redwood_log(log, np.tile(np.eye(4), (2, 1, 1)), meta=np.zeros((2, 2), int))


def test_redwood_log_round_trip(tmp_path):
    rng = np.random.default_rng(2)
    P = np.tile(np.eye(4), (4, 1, 1))
    P[:, :3, :3] = Rotation.random(4, random_state=rng).as_matrix()
    P[:, :3, 3] = rng.normal(size=(4, 3))
    write_redwood_log(tmp_path / "t.log", P)
    meta, back = read_redwood_log(tmp_path / "t.log")
    assert meta.tolist() == [[0, 0, 1], [1, 1, 2], [2, 2, 3], [3, 3, 4]]
    np.testing.assert_array_equal(back, P)


def test_check_poses():
    P = np.tile(np.eye(4), (2, 1, 1))
    assert check_poses(P).dtype == np.float64
    bad = P.copy()
    bad[1, 3, 0] = 1.0
    with pytest.raises(ValueError, match="last row"):
        check_poses(bad)
    bad = P.copy()
    bad[0, :3, :3] = np.diag([1.0, 1.0, -1.0])
    with pytest.raises(ValueError, match="determinant"):
        check_poses(bad)
    with pytest.raises(ValueError, match=r"\(N, 4, 4\)"):
        check_poses(np.eye(4))
    with pytest.raises(ValueError, match="finite"):
        check_poses(np.full((1, 4, 4), np.nan))


# ---------------------------------------------------------------------- intrinsics


def test_intrinsics_presets():
    fr3 = Intrinsics.preset("tum_fr3")
    assert (fr3.fx, fr3.fy, fr3.cx, fr3.cy) == (535.4, 539.2, 320.1, 247.6)
    rw = Intrinsics.preset("redwood")
    assert rw == Intrinsics.preset("primesense") == Intrinsics(525.0, 525.0, 319.5, 239.5)
    np.testing.assert_array_equal(rw.matrix, [[525, 0, 319.5], [0, 525, 239.5], [0, 0, 1]])
    fr1, fr2 = Intrinsics.preset("TUM-fr1"), Intrinsics.preset("tum_fr2")
    assert round(fr1.fx, 1) == 517.3 and round(fr1.cy, 1) == 255.3
    assert round(fr2.fx, 1) == 520.9 and round(fr2.cx, 1) == 325.1
    for k in INTRINSICS_PRESETS:
        Intrinsics.preset(k).check()
    with pytest.raises(ValueError, match="unknown intrinsics preset"):
        Intrinsics.preset("kinect_v9")
    with pytest.raises(ValueError, match="focal"):
        Intrinsics(-1.0, 525.0, 1.0, 1.0).check()
    with pytest.raises(ValueError, match="width"):
        Intrinsics(525.0, 525.0, 1.0, 1.0, width=640.0).check()
    with pytest.raises(ValueError, match="distortion"):
        Intrinsics(525.0, 525.0, 1.0, 1.0, distortion=(0.0,)).check()


# ------------------------------------------------- questionable rows (issue 18 item 13)


def test_duplicate_tum_timestamps_are_dropped_with_one_warning(tmp_path):
    from ds_jax.spatial._io import DataWarning
    from ds_jax.spatial._trajectory import ate

    lst = tmp_path / "rgb.txt"
    lst.write_text("# timestamp filename\n1.0 rgb/a.png\n2.0 rgb/b.png\n1.0 rgb/a.png\n"
                   "2.0 rgb/c.png\n3.0 rgb/d.png\n")
    with pytest.warns(DataWarning, match=r"rgb\.txt: 2 line\(s\) with an already seen "
                                         r"timestamp dropped \(the first on line 4\)") as rec:
        t, names = read_tum_list(lst)
    assert len(rec) == 1
    assert t.tolist() == [1.0, 2.0, 3.0] and names == ["rgb/a.png", "rgb/b.png", "rgb/d.png"]
    # a trajectory: a pose repeated at t=1 used to be counted twice in the ATE
    gt = tmp_path / "gt.txt"
    est = tmp_path / "est.txt"
    gt.write_text("".join(f"{k}.0 {k}.0 0 0 0 0 0 1\n" for k in range(5)))
    # estimate: exact except t=1 (off by 3 m in z, hand value); that row is repeated
    rows = [f"{k}.0 {k}.0 0 {3.0 if k == 1 else 0.0} 0 0 0 1\n" for k in range(5)]
    est.write_text("".join(rows[:2] + [rows[1]] + rows[2:]))
    with pytest.warns(DataWarning, match=r"est\.txt: 1 pose row\(s\) .* line 3"):
        tr = read_tum_trajectory(est)
    assert tr.timestamps.tolist() == [0.0, 1.0, 2.0, 3.0, 4.0]
    with pytest.warns(DataWarning):
        res = ate(gt, est, align="none")
    assert res.errors.size == 5  # not 6
    assert res.stats.rmse == pytest.approx(np.sqrt(9.0 / 5))
    # a second pose at an already seen time: the first one is kept
    est.write_text("".join(rows[:2] + ["1.0 1.0 0 0 0 0 0 1\n"] + rows[2:]))
    with pytest.warns(DataWarning):
        tr = read_tum_trajectory(est)
    assert tr.poses[1][2, 3] == 3.0


def test_quaternions_of_extreme_magnitude_keep_their_rotation():
    # |q| = 1e200 overflowed to inf in the norm and gave the identity (silently wrong)
    want = Rotation.from_quat([0.0, 0.0, 1.0, 1.0]).as_matrix()
    for scale in (1e200, 1e150, 1e-10, 1.0):
        np.testing.assert_allclose(quaternion_to_matrix([0.0, 0.0, scale, scale]), want,
                                   atol=1e-15)
    with pytest.raises(ValueError, match="non-zero"):
        quaternion_to_matrix([0.0, 0.0, 1e-200, 0.0])  # norm < 1e-12 counts as zero


def test_readers_refuse_out_of_range_numbers_and_bad_paths(tmp_path):
    log = tmp_path / "t.log"
    log.write_text("0 0 99999999999999999999\n1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n")
    with pytest.raises(ValueError, match=r"t\.log:1: metadata integers must fit in int64"):
        read_redwood_log(log)  # was an OverflowError from numpy
    long = tmp_path / ("x" * 4000)
    for reader in (read_tum_list, read_tum_trajectory, read_redwood_log):
        with pytest.raises(FileNotFoundError):  # was OSError: File name too long
            reader(long)
        with pytest.raises(ValueError, match="not a regular file"):
            reader(tmp_path)  # a directory: not "no such file"
    bad = tmp_path / "latin1.txt"
    bad.write_bytes(b"1.0 caf\xe9.png\n")  # not UTF-8: decoded with U+FFFD, not a crash
    assert read_tum_list(bad)[1] == ["caf\ufffd.png"]
