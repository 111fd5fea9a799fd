"""evo's pose relations and metric/angle RPE deltas, the KITTI and EuRoC readers, --plot.

Oracles:
- evo 1.38.1 (``pip install evo==1.38.1``, NumPy 2.4.6, SciPy 1.17.1): each row of ``EVO``
  is the command run on the TUM trajectories of shared/data/external/trajectories-tum
  (names below), with ``--save_results r.zip``; the number of values is the length of the
  zip's ``error_array.npy`` and the statistics are its ``stats.json`` at full precision.
  The EuRoC and KITTI rows ran on files made from those TUM files by :func:`tum_to_euroc`
  and :func:`kitti_pair` below, the same functions the tests call.
- evo itself where it is installed (not a dependency: it pulls pandas, seaborn, rosbags):
  random trajectories, 80 RPE and 15 ATE settings, error by error (skipped otherwise).
- closed forms: ‖R - I‖_F = 2√2 sin(θ/2), straight paths and constant turns whose pose
  pairs are counted by hand, file rows written out by hand.
"""

from __future__ import annotations

import json
import pathlib
import tracemalloc
from decimal import Decimal

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from ds_jax.spatial import (
    Trajectory,
    ate,
    detect_trajectory_format,
    plot_trajectory_error,
    read_euroc_trajectory,
    read_kitti_trajectory,
    read_trajectory,
    read_tum_trajectory,
    rotation_angle,
    rpe,
    rpe_pairs,
)
from ds_jax.spatial._cli_traj import main
from tests.conftest import data_path

TOL = 1e-9  # absolute, on values of 1e-4 .. 4 (the issue asks 1e-6)

FILES = {"fr1_gt": "freiburg1_xyz-groundtruth.txt", "fr1": "freiburg1_xyz-rgbdslam.txt",
         "fr1_drift": "freiburg1_xyz-rgbdslam_drift.txt", "fr2_gt": "fr2_desk_groundtruth.txt",
         "fr2": "fr2_desk_ORB.txt"}

# (evo command, number of errors, (rmse, mean, median, std, min, max)); see the docstring
EVO = [
    ('evo_ape tum fr1_gt fr1 -a --pose_relation angle_deg', 785,
     (2.057699602015445, 2.024695481920092, 2.0008410866935913, 0.3670638331773981,
      0.7419583981755085, 3.639590831308399)),
    ('evo_ape tum fr1_gt fr1_drift -a --pose_relation rot_part', 785,
     (0.05078653160738899, 0.049972122771197655, 0.0493850415908217, 0.009058627845798105,
      0.01831475251108925, 0.08982089511162938)),
    ('evo_ape tum fr2_gt fr2 -a --pose_relation full', 2174,
     (0.02572639984851285, 0.025112069051245193, 0.024903866557896823, 0.005588527277472614,
      0.006784175958804773, 0.050880164349442)),
    ('evo_ape tum fr2_gt fr2 -as --pose_relation angle_rad', 2174,
     (0.01726192865814985, 0.01674596435994816, 0.016577158843191372, 0.00418889706896709,
      0.002320424264499307, 0.03534066965609874)),
    ('evo_ape tum fr1_gt fr1 --pose_relation angle_deg', 785,
     (0.701693152077527, 0.631027107059953, 0.5857234388452076, 0.30688445680425425,
      0.02744682985980395, 1.818974420310976)),
    ('evo_rpe tum fr1_gt fr1 --pose_relation angle_deg --delta 1 --delta_unit f', 784,
     (0.3536131610447984, 0.30030658114004044, 0.262138999669449, 0.1867035751882508,
      0.016937143523711364, 1.6332960623334383)),
    ('evo_rpe tum fr1_gt fr1_drift --pose_relation rot_part --delta 5 --delta_unit f', 156,
     (0.014512900401828479, 0.012464488913704285, 0.011337109926824915, 0.007433760434230864,
      0.001024604219841737, 0.040114290466796695)),
    ('evo_rpe tum fr2_gt fr2 --pose_relation full --delta 3 --delta_unit f --all_pairs', 2171,
     (0.009644068683409715, 0.00847713051589651, 0.007429623316517707, 0.004598512692901929,
      0.0009267764704469373, 0.03931252774029354)),
    ('evo_rpe tum fr2_gt fr2 --pose_relation angle_rad --delta 2 --delta_unit f', 1086,
     (0.005614125896088181, 0.004581816463790033, 0.0037085782413918767, 0.0032442822733650236,
      0.0002752705001891562, 0.026108969265385897)),
    ('evo_rpe tum fr2_gt fr2 --pose_relation trans_part --delta 1.0 --delta_unit m', 19,
     (0.011671538090785612, 0.010632208676522929, 0.009943713388479766, 0.004814658873017904,
      0.0031070527919776257, 0.02193402236823489)),
    ('evo_rpe tum fr2_gt fr2 --pose_relation trans_part --delta 1.0 --delta_unit m --pairs_from_reference',
     17,
     (0.015808009564688773, 0.014108778854026158, 0.01170575295056064, 0.007129903621050994,
      0.005655268581708497, 0.037425194921939554)),
    ('evo_rpe tum fr2_gt fr2 -a --pose_relation angle_deg --delta 0.5 --delta_unit m', 36,
     (0.5574720721534382, 0.5026241317311696, 0.47896660276557684, 0.24113086370793763,
      0.04227602026568291, 1.2489551762317492)),
    ('evo_rpe tum fr2_gt fr2 -as --pose_relation trans_part --delta 0.5 --delta_unit m', 36,
     (0.009446121683277726, 0.008755349476210946, 0.008116801333984075, 0.0035458525638698423,
      0.0015149732463169085, 0.02100475949758913)),
    ('evo_rpe tum fr2_gt fr2 --pose_relation trans_part --delta 0.5 --delta_unit m --all_pairs',
     1999,
     (0.008989520953905159, 0.008302033623749438, 0.007998807730659705, 0.003447857985885398,
      0.0005867444322175406, 0.02265137274312376)),
    ('evo_rpe tum fr1_gt fr1 --pose_relation trans_part --delta 0.1 --delta_unit m', 80,
     (0.014305008942373859, 0.012548034394815485, 0.01155941612413828, 0.006868778178680948,
      0.001541305581211194, 0.03865418101949766)),
    ('evo_rpe tum fr1_gt fr1_drift --pose_relation angle_deg --delta 0.25 --delta_unit m', 33,
     (0.9778792564601522, 0.8586083367724832, 0.7486500109944977, 0.4680166281659769,
      0.09842925579715377, 1.8695255583011259)),
    ('evo_rpe tum fr1_gt fr1 --pose_relation rot_part --delta 0.1 --delta_unit m --all_pairs', 728,
     (0.016363382104669536, 0.014361594651175612, 0.013117970573051117, 0.007842504254301882,
      0.0009740133294422593, 0.04632282190928078)),
    ('evo_rpe tum fr1_gt fr1 --pose_relation trans_part --delta 5 --delta_unit d', 85,
     (0.014840949419839922, 0.013028229255710353, 0.011871293025706714, 0.007107673469068474,
      0.0018778583239895715, 0.03042883479019257)),
    ('evo_rpe tum fr1_gt fr1 --pose_relation angle_deg --delta 5 --delta_unit d', 85,
     (0.7147370717532195, 0.6168050180085397, 0.5485987623152174, 0.3611103037824483,
      0.07960641186954612, 1.4120870189439425)),
    ('evo_rpe tum fr2_gt fr2 --pose_relation full --delta 10 --delta_unit d', 86,
     (0.014607936460737372, 0.013123306191093078, 0.011709680767348714, 0.006416435323118159,
      0.003795392053203071, 0.0390176875899896)),
    ('evo_rpe tum fr2_gt fr2 --pose_relation rot_part --delta 0.1 --delta_unit r', 146,
     (0.010806012052633129, 0.009568875491224758, 0.008901327383386962, 0.005020609356949671,
      0.0008650531854482807, 0.029103484174180898)),
    ('evo_rpe tum fr1_gt fr1_drift --pose_relation angle_rad --delta 0.05 --delta_unit r --pairs_from_reference',
     139,
     (0.010980682826488867, 0.009708667281855514, 0.00942472633235256, 0.005130026797802893,
      0.0008862505900474887, 0.023428133277899818)),
    ('evo_rpe tum fr1_gt fr1 --pose_relation angle_deg --delta 5 --delta_unit d --all_pairs', 25196,
     (0.8099941263444069, 0.7108814225009799, 0.6368846369017012, 0.3882500326534722,
      0.008939710621325878, 2.6782016784493488)),
    ('evo_rpe tum fr2_gt fr2 --pose_relation trans_part --delta 10 --delta_unit d --all_pairs',
     27790,
     (0.009536092400001491, 0.008594421378843288, 0.00794807020474934, 0.004131946202971142,
      0.00013349956306589998, 0.027559146875504485)),
]


def evo_kwargs(cmd: str) -> tuple[str, str, str, dict]:
    """(metric, gt key, est key, keyword arguments of ds_jax's ate/rpe) of an evo command."""
    w = cmd.split()
    metric, gt, est = w[0][4:], w[2], w[3]
    kw = {"align": "se3" if "-a" in w else "sim3" if "-as" in w else "none"}
    for flag, key in (("--pose_relation", "pose_relation"), ("--delta_unit", "delta_unit"),
                      ("--delta", "delta")):
        if flag in w:
            kw[key] = w[w.index(flag) + 1]
    if "delta" in kw:
        kw["delta"] = int(kw["delta"]) if kw["delta_unit"] == "f" else float(kw["delta"])
    kw["all_pairs"] = "--all_pairs" in w
    kw["pairs_from_reference"] = "--pairs_from_reference" in w
    if metric == "ape":
        kw = {k: kw[k] for k in ("align", "pose_relation")}
    return metric, gt, est, kw


def _check_stats(res, n, want, what):
    got = res.stats
    assert res.errors.size == n, what
    for name, g, w in zip(("rmse", "mean", "median", "std", "min", "max"), got, want):
        assert abs(g - w) <= TOL, (what, name, g, w)


@pytest.fixture(scope="module")
def tum():
    folder = data_path("external", "trajectories-tum")
    return folder, {k: read_tum_trajectory(folder / v) for k, v in FILES.items()}


@pytest.mark.parametrize("case", EVO, ids=[c[0][4:] for c in EVO])
def test_matches_evo(tum, case):
    cmd, n, want = case
    metric, gt, est, kw = evo_kwargs(cmd)
    fn = ate if metric == "ape" else rpe
    _, tr = tum
    _check_stats(fn(tr[gt], tr[est], **kw), n, want, cmd)


def test_pairs_picked_on_estimate(tum):
    """The issue's example: fr2/desk at 1 m, 0.0117 m on the estimate's path (evo), 0.0158 m
    on the ground truth's."""
    _, tr = tum
    a = rpe(tr["fr2_gt"], tr["fr2"], 1.0, delta_unit="m")
    b = rpe(tr["fr2_gt"], tr["fr2"], 1.0, delta_unit="m", pairs_from_reference=True)
    assert round(a.stats.rmse, 4) == 0.0117 and round(b.stats.rmse, 4) == 0.0158
    # consecutive pairs: each starts where the last ended, and walks >= 1 m on the estimate
    p = a.estimate.poses[:, :3, 3]
    assert np.all(a.pairs[1:, 0] == a.pairs[:-1, 1]) and a.pairs[0, 0] == 0
    walked = [np.linalg.norm(np.diff(p[i:j + 1], axis=0), axis=1).sum() for i, j in a.pairs]
    assert min(walked) >= 1.0


# --------------------------------------------------------------- converted file formats

EUROC_HEADER = ("#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m],q_RS_w [],q_RS_x [],"
                "q_RS_y [],q_RS_z [],v_RS_R_x [m s^-1],v_RS_R_y [m s^-1],v_RS_R_z [m s^-1],"
                "b_w_RS_S_x [rad s^-1],b_w_RS_S_y [rad s^-1],b_w_RS_S_z [rad s^-1],"
                "b_a_RS_S_x [m s^-2],b_a_RS_S_y [m s^-2],b_a_RS_S_z [m s^-2]")


def _tum_rows(path):
    return [ln.split() for ln in pathlib.Path(path).read_text().splitlines()
            if ln.strip() and not ln.startswith("#")]


def tum_to_euroc(src, dst):
    """A TUM file as an EuRoC ground truth: stamps in ns, quaternion w first, 9 zero
    velocity/bias columns; the numbers are the TUM file's own digits."""
    lines = [EUROC_HEADER]
    for t, x, y, z, qx, qy, qz, qw in _tum_rows(src):
        lines.append(",".join([str(int(Decimal(t) * 10 ** 9)), x, y, z, qw, qx, qy, qz]
                              + ["0"] * 9))
    pathlib.Path(dst).write_text("\n".join(lines) + "\n")


def kitti_pair(gt_src, est_src, gt_dst, est_dst, max_diff=0.01):
    """Two TUM files as two KITTI files of equal length: each estimate row with the ground
    truth row nearest in time (|dt| <= max_diff; others dropped), matrices by SciPy."""
    g = np.array(_tum_rows(gt_src), dtype=float)
    e = np.array(_tum_rows(est_src), dtype=float)
    k = np.argmin(np.abs(e[:, :1] - g[None, :, 0]), axis=1)
    ok = np.abs(g[k, 0] - e[:, 0]) <= max_diff
    for rows, dst in ((g[k[ok]], gt_dst), (e[ok], est_dst)):
        R = Rotation.from_quat(rows[:, 4:8]).as_matrix()
        M = np.concatenate([R, rows[:, 1:4, None]], axis=2).reshape(len(rows), 12)
        text = "\n".join(" ".join(repr(float(v)) for v in m) for m in M)
        pathlib.Path(dst).write_text(text + "\n")


EVO_FILES = [  # on files converted from the TUM ones by the two functions above
    ('evo_ape euroc fr1_gt.csv fr1 -a --pose_relation trans_part', 785,
     (0.013470088849733684, 0.012024498709110237, 0.011183186775061079, 0.0060708092058905936,
      0.0009550461813175756, 0.03475954589500906)),
    ('evo_rpe euroc fr1_gt.csv fr1 --pose_relation angle_deg --delta 0.1 --delta_unit m', 80,
     (0.6842690463060355, 0.602869145574289, 0.5214110405656511, 0.3236864548403256,
      0.03946140494925163, 1.3817125410783875)),
    ('evo_ape kitti fr1_gt.kitti fr1.kitti -a --pose_relation angle_deg', 785,
     (2.057699602015445, 2.0246954819200926, 2.000841086693596, 0.3670638331773984,
      0.741958398175529, 3.6395908313084044)),
    ('evo_rpe kitti fr1_gt.kitti fr1.kitti --pose_relation trans_part --delta 0.05 --delta_unit m',
     152,
     (0.011485816141237159, 0.0098679917810203, 0.008840488066734433, 0.005877644990982347,
      0.000636556348187639, 0.03249446517301241)),
    ('evo_rpe kitti fr1_gt.kitti fr1.kitti --pose_relation rot_part --delta 2 --delta_unit d --all_pairs',
     4391,
     (0.017202449288288152, 0.014963593201008932, 0.013087922982214608, 0.008486173462217507,
      0.0007460689163341548, 0.04979805853912779)),
    ('evo_rpe kitti fr1_gt.kitti fr1.kitti -as --pose_relation full --delta 10 --delta_unit f', 78,
     (0.02267297421277446, 0.02042833755385178, 0.019883568137546128, 0.009835994328944319,
      0.0028741302495402412, 0.0515090598484927)),
]


@pytest.fixture(scope="module")
def converted(tum, tmp_path_factory):
    folder, _ = tum
    out = tmp_path_factory.mktemp("converted")
    tum_to_euroc(folder / FILES["fr1_gt"], out / "fr1_gt.csv")
    kitti_pair(folder / FILES["fr1_gt"], folder / FILES["fr1"], out / "fr1_gt.kitti",
               out / "fr1.kitti")
    files = {k: folder / v for k, v in FILES.items()}
    files.update({p.name: p for p in out.iterdir()})
    return files


def test_converted_formats_match_evo(converted):
    for cmd, n, want in EVO_FILES:
        metric, gt, est, kw = evo_kwargs(cmd)
        fn = ate if metric == "ape" else rpe
        _check_stats(fn(converted[gt], converted[est], **kw), n, want, cmd)
    # detection, and the same numbers as from the TUM originals
    assert [detect_trajectory_format(converted[k]) for k in ("fr1_gt.csv", "fr1_gt.kitti",
                                                             "fr1")] == ["euroc", "kitti", "tum"]
    a = ate(converted["fr1_gt"], converted["fr1"], pose_relation="angle_deg")
    b = ate(converted["fr1_gt.csv"], converted["fr1"], pose_relation="angle_deg")
    c = ate(converted["fr1_gt.kitti"], converted["fr1.kitti"], pose_relation="angle_deg")
    np.testing.assert_allclose([b.stats.rmse, c.stats.rmse], a.stats.rmse, rtol=1e-12)
    assert c.errors.size == a.errors.size == 785


def test_cli_formats_relations_and_plot(converted, tmp_path, capsys):
    _, n, want = EVO_FILES[1]
    out = tmp_path / "rpe.json"
    png = tmp_path / "plots" / "rpe.png"
    assert main(["rpe", str(converted["fr1_gt.csv"]), str(converted["fr1"]), "--delta", "0.1",
                 "--delta-unit", "m", "--pose-relation", "angle_deg", "--json", str(out),
                 "--plot", str(png)]) == 0
    doc = json.loads(out.read_text())
    assert doc["n"] == n and doc["unit"] == "deg" and doc["delta_unit"] == "m"
    assert all(abs(doc[k] - w) <= TOL for k, w in zip(("rmse", "mean", "median", "std", "min",
                                                       "max"), want))
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    import matplotlib.image

    img = matplotlib.image.imread(png)
    assert img.shape[:2] == (500, 1200)
    rgb = img[..., :3]
    assert np.ptp(rgb, axis=2).max() > 0.5  # coloured (the error colour map), not grey only
    # KITTI through the CLI; frames given as a whole number in float form are accepted
    assert main(["rpe", str(converted["fr1_gt.kitti"]), str(converted["fr1.kitti"]),
                 "--delta", "2.0", "--format", "kitti"]) == 0
    assert "rmse" in capsys.readouterr().out
    for argv, msg in (
            (["rpe", "A", "B", "--delta", "1.5"], "whole number"),
            (["rpe", str(converted["fr1_gt.kitti"]), str(converted["fr1"])], "both be KITTI"),
            (["rpe", str(converted["fr1_gt"]), str(converted["fr1"]), "--delta", "200",
              "--delta-unit", "d"], "at most 180"),
            (["rpe", str(converted["fr1_gt"]), str(converted["fr1"]), "--delta", "50",
              "--delta-unit", "m"], "leaves no pose pair")):
        with pytest.raises(SystemExit) as e:
            main(argv)
        assert e.value.code == 2 and msg in capsys.readouterr().err, argv


# ------------------------------------------------------------------ hand-made closed forms


def _poses(positions, rotvecs):
    P = np.tile(np.eye(4), (len(positions), 1, 1))
    P[:, :3, 3] = positions
    P[:, :3, :3] = Rotation.from_rotvec(rotvecs).as_matrix()
    return P


def test_pairs_by_hand():
    n = 13
    line = _poses(np.outer(np.arange(n) * 0.125, [1.0, 0, 0]), np.zeros((n, 3)))  # exact steps
    thirds = [[0, 3], [3, 6], [6, 9], [9, 12]]
    # 0.125 m steps: two make 0.25 < 0.3, three make 0.375 >= 0.3: every third pose
    np.testing.assert_array_equal(rpe_pairs(line, 0.3, "m"), thirds)
    np.testing.assert_array_equal(rpe_pairs(line, 0.375, "m"), thirds)
    ap = rpe_pairs(line, 0.375, "m", all_pairs=True)
    np.testing.assert_array_equal(ap, np.stack([np.arange(10), np.arange(10) + 3], 1))
    # 0.3125 m lies 0.0625 from the path lengths 0.25 and 0.375: beyond 10 % (0.03125) ...
    assert len(rpe_pairs(line, 0.3125, "m", all_pairs=True)) == 0
    # ... inside 25 %, where the tie goes to the nearer pose (as np.argmin's first index)
    np.testing.assert_array_equal(rpe_pairs(line, 0.3125, "m", all_pairs=True, delta_tol=0.25),
                                  np.stack([np.arange(11), np.arange(11) + 2], 1))
    # a still pose repeats a path length: the first of equal candidates is taken
    stop = _poses(np.array([[0, 0, 0], [0.1, 0, 0], [0.1, 0, 0], [0.2, 0, 0.0]]), np.zeros((4, 3)))
    np.testing.assert_array_equal(rpe_pairs(stop, 0.1, "m", all_pairs=True),
                                  [[0, 1], [1, 3], [2, 3]])
    # a turn of 2 degrees per pose about z: 6 >= 5 degrees after three steps
    turn = _poses(np.zeros((n, 3)), np.outer(np.deg2rad(2.0) * np.arange(n), [0, 0, 1.0]))
    np.testing.assert_array_equal(rpe_pairs(turn, 5.0, "d"), thirds)
    np.testing.assert_array_equal(rpe_pairs(turn, np.deg2rad(5.0), "r"),
                                  rpe_pairs(turn, 5.0, "d"))
    # all pairs: |2 (j - i)| within 6 ± 0.6 degrees: j = i + 3 only
    np.testing.assert_array_equal(rpe_pairs(turn, 6.0, "d", all_pairs=True),
                                  np.stack([np.arange(10), np.arange(10) + 3], 1))
    np.testing.assert_array_equal(rpe_pairs(turn, 2, "f"), [[i, i + 2] for i in range(0, 11, 2)])


def test_relations_closed_form():
    n = 8
    rng = np.random.default_rng(4)
    gt = Trajectory(np.arange(n, dtype=float),
                    _poses(rng.normal(size=(n, 3)), rng.normal(scale=0.5, size=(n, 3))))
    theta = np.deg2rad(7.0)
    est = Trajectory(gt.timestamps, gt.poses.copy())
    # pose 5 turned by theta about its own x axis and moved 2 cm
    est.poses[5] = est.poses[5] @ _poses(np.array([[0.02, 0, 0]]), [[theta, 0, 0]])[0]
    deg = ate(gt, est, align="none", pose_relation="angle_deg")
    rot = ate(gt, est, align="none", pose_relation="rot_part")
    full = ate(gt, est, align="none", pose_relation="full")
    rad = ate(gt, est, align="none", pose_relation="angle_rad")
    assert deg.unit == "deg" and rad.unit == "rad" and rot.unit == full.unit == ""
    want_rot = 2 * np.sqrt(2) * np.sin(theta / 2)
    np.testing.assert_allclose(deg.errors, np.where(np.arange(n) == 5, 7.0, 0.0), atol=1e-12)
    np.testing.assert_allclose(rad.errors[5], theta, rtol=1e-13)
    np.testing.assert_allclose(rot.errors[5], want_rot, rtol=1e-12)
    # E = P⁻¹Q: rotation Rx(-θ), translation -Rx(-θ)(0.02, 0, 0) of length 0.02
    np.testing.assert_allclose(full.errors[5], np.hypot(want_rot, 0.02), rtol=1e-12)
    # RPE over one frame: only the pairs (4, 5) and (5, 6) see it
    r = rpe(gt, est, 1, all_pairs=True, pose_relation="angle_deg")
    np.testing.assert_allclose(r.errors, [0, 0, 0, 0, 7, 7, 0], atol=1e-12)
    np.testing.assert_array_equal(r.pairs[:, 0], np.arange(7))


def test_rotation_angle_accuracy():
    for a in (1e-9, 1e-4, 0.5, np.pi / 2, np.pi - 1e-7, np.pi):
        axis = np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])
        R = Rotation.from_rotvec(a * axis).as_matrix()
        assert rotation_angle(R) == pytest.approx(a, rel=1e-9, abs=1e-15)
    assert rotation_angle(np.eye(3)) == 0.0


def test_all_pairs_angle_memory_bounded():
    """3,000 poses: 4.5 million candidate pairs; the search works in blocks, so its peak
    stays below the 72 MB of a single (N, N) float64 array."""
    n = 3000
    t = np.linspace(0, 20, n)
    P = _poses(np.zeros((n, 3)), np.stack([0.1 * np.sin(t), 0.05 * t, 0.02 * t], 1))
    tracemalloc.start()
    pairs = rpe_pairs(P, 3.0, "d", all_pairs=True)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert len(pairs) > 1000 and peak < 50e6, (len(pairs), peak)


def test_pair_cap_and_chunks(monkeypatch):
    """Many pose pairs: their errors are computed in chunks (same numbers), and an all-pairs
    search past MAX_RPE_PAIRS stops with an error instead of allocating without bound."""
    import ds_jax.spatial._trajectory as tj

    n = 40
    turn = Trajectory(np.arange(n, dtype=float),
                      _poses(np.outer(np.arange(n), [0.1, 0, 0]),
                             np.outer(np.deg2rad(2.0) * np.arange(n), [0, 0, 1.0])))
    bumped = Trajectory(turn.timestamps, turn.poses @ _poses(
        0.01 * np.sin(np.arange(n))[:, None] * np.ones(3), np.zeros((n, 3))))
    whole = rpe(turn, bumped, 20.0, delta_unit="d", all_pairs=True, delta_tol=0.85)
    assert len(whole.pairs) == sum(1 for i in range(n) for j in range(i + 1, n)
                                   if 3 <= 2 * (j - i) <= 37)  # 20 ± 17 degrees
    monkeypatch.setattr(tj, "_CHUNK", 7)
    np.testing.assert_array_equal(rpe(turn, bumped, 20.0, delta_unit="d", all_pairs=True,
                                      delta_tol=0.85).errors, whole.errors)
    monkeypatch.setattr(tj, "MAX_RPE_PAIRS", len(whole.pairs) - 1)
    with pytest.raises(ValueError, match="more than .* pose pairs"):
        rpe(turn, bumped, 20.0, delta_unit="d", all_pairs=True, delta_tol=0.85)


# ---------------------------------------------------------------------------- readers


def test_kitti_reader(tmp_path):
    R = Rotation.from_rotvec([0.1, -0.2, 0.3]).as_matrix()
    rows = [np.concatenate([np.eye(3), [[1.0], [2.0], [3.0]]], 1),
            np.concatenate([R, [[-1.5], [0.0], [2.5e-3]]], 1)]
    text = "# two poses\n" + "\n".join(" ".join(repr(float(v)) for v in m.ravel()) for m in rows)
    f = tmp_path / "poses.txt"
    f.write_text(text + "\n\n")
    tr = read_kitti_trajectory(f)
    np.testing.assert_array_equal(tr.timestamps, [0.0, 1.0])
    np.testing.assert_array_equal(tr.poses[1, :3], rows[1])
    np.testing.assert_array_equal(tr.poses[:, 3], [[0, 0, 0, 1.0]] * 2)
    assert read_trajectory(f)[1] == "kitti"
    bad = {"1 2 3\n": "poses.txt:1: expected 12 values",
           text + "\n" + " ".join(["1"] * 12) + "\n": "poses.txt:4: rotation block",
           text + "\n1 0 0 0 0 1 0 0 0 0 1 nan\n": "poses.txt:4: values must be finite",
           text + "\n1 0 0 0 0 1 0 0 0 0 -1 0\n": "poses.txt:4: rotation block",
           "# nothing\n": "no poses"}
    for content, msg in bad.items():
        f.write_text(content)
        with pytest.raises(ValueError, match=msg):
            read_kitti_trajectory(f)
    f.write_text("1 " * 40000 + "\n")
    with pytest.raises(ValueError, match="poses.txt:1: line longer than"):
        read_kitti_trajectory(f)


def test_euroc_reader(tmp_path):
    f = tmp_path / "data.csv"
    q = Rotation.from_rotvec([0.3, 0.1, -0.2]).as_quat()  # x y z w
    f.write_text(EUROC_HEADER + "\n"
                 "1403636579758555392,1.0,2.0,3.0,"
                 + ",".join(repr(float(v)) for v in q[[3, 0, 1, 2]])
                 + ",0" * 9
                 + "\n1403636579763555584,4.0,5.0,6.0,2.0,0,0,0" + ",0" * 9 + "\n")
    tr = read_euroc_trajectory(f)
    np.testing.assert_array_equal(tr.timestamps, [1403636579758555392 / 1e9,
                                                  1403636579763555584 / 1e9])
    np.testing.assert_allclose(tr.poses[0, :3, :3], Rotation.from_quat(q).as_matrix(),
                               atol=1e-15)
    want = np.eye(4)
    want[:3, 3] = [4.0, 5.0, 6.0]  # w = 2, x = y = z = 0: the identity once normalised
    np.testing.assert_array_equal(tr.poses[1], want)
    assert detect_trajectory_format(f) == "euroc"
    # an estimate in the first 8 columns, stamps in ns, read alike; a trailing comma is fine
    f.write_text("1403636579758555392,1,2,3,1,0,0,0,\n")
    assert read_euroc_trajectory(f).poses[0, :3, 3].tolist() == [1.0, 2.0, 3.0]
    assert detect_trajectory_format(f) == "euroc"
    bad = {"1,2,3\n": "data.csv:1: expected at least 8",
           "1,0,0,0,1,0,0,0\n2,0,0,0,1,0,0,0,5\n": "data.csv:2: 9 columns, but the first row",
           "1,0,0,0,0,0,0,0\n": "data.csv:1: zero quaternion",
           "1,0,0,inf,1,0,0,0\n": "data.csv:1: values must be finite",
           "1,0,0,x,1,0,0,0\n": "data.csv:1: not a row of numbers"}
    for content, msg in bad.items():
        f.write_text(content)
        with pytest.raises(ValueError, match=msg):
            read_euroc_trajectory(f)
    # a repeated stamp: the row is dropped with one warning, as in the TUM reader
    f.write_text("1,0,0,0,1,0,0,0\n1,5,0,0,1,0,0,0\n2,0,0,0,1,0,0,0\n")
    with pytest.warns(UserWarning, match="1 pose row"):
        assert len(read_euroc_trajectory(f).timestamps) == 2


def test_detection_and_pairing_errors(tmp_path):
    f = tmp_path / "x.txt"
    for content, fmt in (("1 0 0 0 0 0 0 1\n", "tum"), ("1,0,0,0,0,0,0,1\n", "tum"),
                         ("1e18,0,0,0,1,0,0,0\n", "euroc"), (" ".join(["0"] * 12), "kitti")):
        f.write_text("# header\n" + content)
        assert detect_trajectory_format(f) == fmt, content
    for content in ("1 2 3\n", "a b c d e f g h i\n", "# only a comment\n", ""):
        f.write_text(content)
        with pytest.raises(ValueError, match="x.txt"):
            detect_trajectory_format(f)
    with pytest.raises(ValueError, match="file_format"):
        read_trajectory(f, "csv")
    # a byte-order mark (spreadsheet exports) is not part of the first number
    f.write_bytes(b"\xef\xbb\xbf1e18,0,0,0,1,0,0,0\r\n2e18,1,0,0,1,0,0,0\r\n")
    tr, fmt = read_trajectory(f)
    assert fmt == "euroc" and tr.timestamps.tolist() == [1e9, 2e9]
    # stamps that never meet: the error names both files
    g = tmp_path / "g.txt"
    g.write_text("5 0 0 0 0 0 0 1\n6 0 0 0 0 0 0 1\n7 0 0 0 0 0 0 1\n")
    with pytest.raises(ValueError, match=r"no matching timestamps between .*g.txt and .*x.txt"):
        ate(g, f)
    # a TUM-layout file stamped in nanoseconds (as some SLAM systems write for EuRoC)
    ns = tmp_path / "ns.txt"
    ns.write_text("5000000000 0 0 0 0 0 0 1\n6000000000 0 0 0 0 0 0 1\n7e9 0 0 0 0 0 0 1\n")
    with pytest.raises(ValueError, match=r"stamps of .*ns.txt look like nanoseconds"):
        ate(g, ns)
    k1, k2 = tmp_path / "a.kitti", tmp_path / "b.kitti"
    one = "1 0 0 0 0 1 0 0 0 0 1 0\n"
    k1.write_text(one * 3)
    k2.write_text(one * 4)
    with pytest.raises(ValueError, match=r"a.kitti has 3 poses and .*b.kitti has 4"):
        ate(k1, k2)
    with pytest.raises(ValueError, match="pose_relation"):
        ate(k1, k1, pose_relation="angle")
    with pytest.raises(ValueError, match="delta_unit"):
        rpe(k1, k1, delta_unit="s")
    for d, unit in ((0.0, "m"), (-1.0, "d"), (float("nan"), "m"), (4.0, "r"), (True, "m")):
        with pytest.raises(ValueError, match="delta"):
            rpe(k1, k1, d, delta_unit=unit)
    with pytest.raises(ValueError, match="delta_tol"):
        rpe_pairs(np.tile(np.eye(4), (3, 1, 1)), 1.0, "m", delta_tol=-1)
    with pytest.raises(TypeError, match="result"):
        plot_trajectory_error("not a result", tmp_path / "x.png")


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.sampled_from(["1 0 0 0 0 1 0 0 0 0 1 0", "1,0,0,0,1,0,0,0",
                                 "1403636579758555392,0,0,0,1,0,0,0,0", "1 0 0 0 0 0 0 1",
                                 "# c", "", "1 0", "nan", "\x00\xff", ",,,,,,,,", "0 " * 12]),
                max_size=6),
       st.binary(max_size=40))
def test_readers_fuzzed(tmp_path, lines, junk):
    """Any mix of rows parses or raises ValueError naming the file (never another error)."""
    f = tmp_path / "fuzz.txt"
    f.write_bytes("\n".join(lines).encode() + junk)
    for reader in (read_kitti_trajectory, read_euroc_trajectory, read_trajectory):
        try:
            tr = reader(f)
        except ValueError as e:
            assert "fuzz.txt" in str(e)
        else:
            tr = tr if isinstance(tr, Trajectory) else tr[0]
            assert np.all(np.isfinite(tr.poses)) and len(tr.timestamps) == len(tr.poses)


def test_random_trajectories_against_installed_evo():
    """Where evo is installed (``pip install evo``; not a dependency), compare with it live on
    random trajectories, every relation and delta unit, consecutive and all pairs."""
    pytest.importorskip("evo")
    from evo.core import metrics, trajectory

    rel = {"trans_part": "translation_part", "rot_part": "rotation_part",
           "full": "full_transformation", "angle_deg": "rotation_angle_deg",
           "angle_rad": "rotation_angle_rad"}
    units = {"f": "frames", "m": "meters", "d": "degrees", "r": "radians"}
    rng = np.random.default_rng(23)
    n = 240
    t = np.cumsum(rng.uniform(0.01, 0.05, n))
    gt = _poses(np.stack([np.cos(t), np.sin(2 * t), 0.3 * t], 1) + 0.01 * rng.normal(size=(n, 3)),
                np.stack([0.2 * np.sin(3 * t), 0.8 * t, 0.1 * np.cos(t)], 1))
    noise = _poses(0.02 * rng.normal(size=(n, 3)), 0.03 * rng.normal(size=(n, 3)))
    est = gt @ noise
    G, E = Trajectory(np.arange(n, dtype=float), gt), Trajectory(np.arange(n, dtype=float), est)
    cases = [(r, u, d, ap, pf) for r in rel for u, d in (("f", 3), ("m", 0.2), ("d", 15.0),
                                                         ("r", 0.4))
             for ap in (False, True) for pf in (False, True)]
    for r, u, d, ap, pf in cases:
        m = metrics.RPE(getattr(metrics.PoseRelation, rel[r]), d, getattr(metrics.Unit, units[u]),
                        0.1, ap, pf)
        m.process_data((trajectory.PosePath3D(poses_se3=list(gt)),
                        trajectory.PosePath3D(poses_se3=list(est))))
        ours = rpe(G, E, d, delta_unit=u, pose_relation=r, all_pairs=ap, pairs_from_reference=pf)
        assert ours.errors.size == m.error.size, (r, u, d, ap, pf)
        np.testing.assert_allclose(ours.errors, m.error, rtol=1e-9, atol=1e-12)
    for r, evo_name in rel.items():
        for align, scale in (("se3", False), ("sim3", True), ("none", None)):
            e_path = trajectory.PosePath3D(poses_se3=list(est))
            if scale is not None:
                e_path.align(trajectory.PosePath3D(poses_se3=list(gt)), correct_scale=scale)
            m = metrics.APE(getattr(metrics.PoseRelation, evo_name))
            m.process_data((trajectory.PosePath3D(poses_se3=list(gt)), e_path))
            ours = ate(G, E, align=align, pose_relation=r)
            np.testing.assert_allclose(ours.errors, m.error, rtol=1e-9, atol=1e-12)
