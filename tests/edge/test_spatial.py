"""DeepSpatial on the JAX-free edge runtime (ds_jax.edge._spatial).

Oracles: the JAX path of ds_jax.spatial (lexical_analysis, tracker_step, prediction_core),
itself tested against per-pixel numpy loops and hand-built timelines in tests/spatial; a
subprocess in which ``import jax`` raises, running YOLOv3-tiny + tokens + tracking +
prediction on the real Kinect frame, compared with the JAX path in this process.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from ds_jax.edge import _spatial as es

from ..conftest import REPO, data_path

KIN = (60.0, 62.0, 34.5, 21.5)
KINECT = (525.0, 525.0, 319.5, 239.5)
FIELDS = ("class_id", "prob", "center", "width", "height", "position", "position_sensor",
          "valid3d", "n_valid", "hist_peak", "hist_sum", "mask")


def _frame(seed=0, h=45, w=70):
    rng = np.random.default_rng(seed)
    depth = rng.uniform(0.5, 4.0, (h, w))
    depth[rng.random((h, w)) < 0.2] = 0.0
    depth[rng.random((h, w)) < 0.1] = np.nan
    depth[30:42, 48:66] = 0.0
    grey = rng.integers(0, 256, (h, w)).astype(np.uint8)
    boxes = np.array([[3.2, 4.7, 41.9, 26.1], [-12.0, -5.5, 20.3, 17.2],
                      [50.5, 10.0, 85.0, 60.0], [50.2, 31.4, 63.9, 40.8],
                      [80.0, 5.0, 95.0, 20.0], [10.0, 10.0, 10.0, 30.0],
                      [0.0, 0.0, 70.0, 45.0], [20.0, 20.0, 21.0, 21.0]])
    k = len(boxes)
    mask = np.ones(k, bool)
    mask[7] = False
    return depth, grey, boxes, rng.uniform(0.3, 1.0, k), rng.integers(0, 80, k), mask


def _same_tokens(a, b, atol=1e-5):
    for f in FIELDS:
        np.testing.assert_allclose(np.asarray(getattr(a, f), float),
                                   np.asarray(getattr(b, f), float), rtol=0, atol=atol,
                                   err_msg=f)


@pytest.mark.parametrize("opts", [{}, {"window": 0.6}, {"samples": 4, "hist_samples": 5},
                                  {"samples": 16, "histograms": False}])
def test_tokens_equal_jax_path(opts):
    from ds_jax.spatial import lexical_analysis

    depth, grey, boxes, scores, classes, mask = _frame(1)
    rgb = np.random.default_rng(2).integers(0, 256, grey.shape + (3,)).astype(np.uint8)
    for d, im in ((depth, grey), (depth.astype(np.float32), grey), (depth, rgb)):
        ref = lexical_analysis(d, im, boxes, scores, classes, KIN, box_mask=mask, **opts)
        tok = es.tokens(d, im, boxes, scores, classes, mask, KIN, **opts)
        _same_tokens(tok, ref)
        assert tok.position.dtype == d.dtype


def test_tables_and_defaults_equal_jax_path():
    from ds_jax import spatial

    assert es.DYNAMIC_CLASSES == tuple(spatial.DYNAMIC_CLASSES)
    assert tuple(es.TrackerParams()) == tuple(float(v) if isinstance(v, float) else v
                                              for v in spatial.DEFAULT_TRACKER)
    assert tuple(es.PredictionParams()) == tuple(spatial.DEFAULT_PREDICTION)
    assert es.DEFAULT_HORIZONS == tuple(spatial.DEFAULT_HORIZONS)
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (5, 7, 3)).astype(np.uint8)
    np.testing.assert_array_equal(es.rgb_to_grey(rgb), np.asarray(spatial.rgb_to_grey(rgb)))
    for lin, ang, dt in (([0.2, 0, 0], [0, 0, 0.3], 0.1), ([0, 0, 0], [1e-4, 0, 0], 0.5)):
        np.testing.assert_allclose(es.sensor_motion(lin, ang, dt),
                                   np.asarray(spatial.sensor_motion(np.array(lin),
                                                                    np.array(ang), dt)),
                                   atol=1e-12)


def test_tracker_and_prediction_equal_jax_path():
    import jax.numpy as jnp

    from ds_jax import spatial

    rng = np.random.default_rng(3)
    n, k, cap = 25, 6, 8
    ts = 0.1 * np.arange(n) + 7.0
    p0 = rng.uniform(0.5, 4, (k, 3))
    v = rng.normal(0, 0.6, (k, 3))
    pos = p0[None] + v[None] * (ts - ts[0])[:, None, None] + rng.normal(0, 0.01, (n, k, 3))
    mask = rng.random((n, k)) < 0.85
    cls = np.tile(np.array([0, 0, 1, 16, 0, 2]), (n, 1))
    lin, ang = np.array([0.3, 0.0, 0.0]), np.array([0.0, 0.0, 0.2])
    tr = es.Tracker(cap)
    st = spatial.tracker_init(cap, jnp.float64)
    hz = jnp.asarray(spatial.DEFAULT_HORIZONS)
    for i in range(n):
        m = es.sensor_motion(lin, ang, ts[i] - ts[i - 1] if i else 0.0)
        out = tr.step(pos[i], cls[i], mask[i], ts[i], m)
        st, ref = spatial.tracker_core(spatial.DEFAULT_TRACKER, st, jnp.asarray(pos[i]),
                                       jnp.asarray(cls[i]), jnp.asarray(mask[i]),
                                       jnp.asarray(ts[i]), jnp.asarray(m))
        for f in ref._fields:
            np.testing.assert_allclose(np.asarray(getattr(out, f), float),
                                       np.asarray(getattr(ref, f), float), atol=1e-8,
                                       err_msg=f"frame {i} {f}")
        pe = es.predict(out.position, out.speed, out.acceleration_tangential, out.direction,
                        out.confirmed, lin, ang)
        pj = spatial.prediction_core(spatial.DEFAULT_PREDICTION, ref.position, ref.speed,
                                     ref.acceleration_tangential, ref.direction,
                                     ref.confirmed, jnp.asarray(lin), jnp.asarray(ang), hz)
        for f in pj._fields:
            np.testing.assert_allclose(np.asarray(getattr(pe, f), float),
                                       np.asarray(getattr(pj, f), float), atol=1e-8,
                                       err_msg=f"frame {i} {f}")
    assert np.asarray(ref.confirmed).sum() >= 4


_CHILD = textwrap.dedent("""
    import json, sys
    for name in ("jax", "jaxlib"):
        sys.modules[name] = None        # any import of these raises ImportError
    import cv2
    import numpy as np
    from ds_jax.edge import SpatialPipeline
    rgb_p, dep_p, model = sys.argv[1:4]
    rgb = cv2.cvtColor(cv2.imread(rgb_p), cv2.COLOR_BGR2RGB)
    depth = cv2.imread(dep_p, cv2.IMREAD_UNCHANGED) / 1000.0
    pipe = SpatialPipeline((525.0, 525.0, 319.5, 239.5), model, capacity=8,
                           track_capacity=8)
    out = []
    for i in range(3):
        det, tok, trk, pred = pipe.frame(rgb, depth, 0.1 * i)
        out.append({"tokens": {f: np.asarray(getattr(tok, f)).tolist() for f in tok._fields},
                    "det_id": trk.det_id.tolist(), "confirmed": int(trk.confirmed.sum()),
                    "record": bool(pred.record)})
    heavy = sorted(k for k in sys.modules if k.split(".")[0] in ("jax", "jaxlib")
                   and sys.modules[k] is not None)
    print(json.dumps({"frames": out, "heavy": heavy}))
""")


def test_pipeline_without_jax_gives_jax_tokens():
    import cv2

    from ds_jax.spatial import YoloDetector, lexical_analysis

    rgb_p = data_path("external", "rgbd-people-pcl", "five_people_rgb.png")
    dep_p = data_path("external", "rgbd-people-pcl", "five_people_depth_mm.png")
    model = data_path("models", "yolov3-tiny", "yolov3-tiny.onnx")
    r = subprocess.run([sys.executable, "-c", _CHILD, str(rgb_p), str(dep_p), str(model)],
                       capture_output=True, text=True, cwd=REPO, check=False, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    res = json.loads(r.stdout.strip().splitlines()[-1])
    assert res["heavy"] == []
    rgb = cv2.cvtColor(cv2.imread(str(rgb_p)), cv2.COLOR_BGR2RGB)
    depth = cv2.imread(str(dep_p), cv2.IMREAD_UNCHANGED) / 1000.0
    d = YoloDetector(model).detect(rgb)
    ref = lexical_analysis(depth, rgb, d.boxes, d.scores, d.classes, KINECT, capacity=8)
    for fr in res["frames"]:
        tok = es.Tokens(**{f: np.asarray(v) for f, v in fr["tokens"].items()})
        _same_tokens(tok, ref)
    people = np.asarray(ref.valid3d) & (np.asarray(ref.class_id) == 0)
    assert people.sum() >= 4  # the five people of the PCL frame (tests/spatial checks 3D)
    assert res["frames"][-1]["confirmed"] >= 4  # same ids over 3 frames: confirmed tracks
    assert res["frames"][0]["det_id"] == res["frames"][2]["det_id"]


def test_pipeline_bad_input():
    pipe = es.SpatialPipeline(KINECT)
    rgb = np.zeros((4, 5, 3), np.uint8)
    with pytest.raises(ValueError, match="detections"):
        pipe.frame(rgb, np.zeros((4, 5)), 0.0)
    with pytest.raises(ValueError, match="depth"):
        pipe.frame(rgb, np.zeros((4, 6)), 0.0, detections=None)
    with pytest.raises(TypeError, match="rgb"):
        pipe.frame(rgb[..., 0], np.zeros((4, 5)), 0.0)
    empty = es.Detections(np.zeros((0, 4), np.float32), np.zeros(0, np.float32),
                          np.zeros(0, np.int64), [])
    _, tok, trk, pred = pipe.frame(rgb, np.zeros((4, 5)), 0.0, detections=empty)
    assert not tok.mask.any() and not trk.active.any() and not bool(pred.stop)
    with pytest.raises(ValueError, match="time"):
        pipe.frame(rgb, np.zeros((4, 5)), 0.0, detections=empty)
    with pytest.raises(ValueError, match="intrinsics"):
        es.SpatialPipeline((0.0, 1.0, 2.0, 3.0))
