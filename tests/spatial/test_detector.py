"""YOLO detector on onnxruntime and the darknet importer (ds_jax.spatial._detector/_darknet).

Oracles: brute-force pure-Python greedy NMS; a per-cell scalar loop of the darknet decode
formulas; scipy.ndimage.map_coordinates for the corner-aligned bilinear resize; tiny ONNX
models with known constant outputs for the three layouts; a numpy forward pass of a small
random darknet network (convolution by explicit patches, darknet BN, darknet max-pool
indexing); and, on real data, the provided yolov3-tiny.onnx conversion.
"""

from __future__ import annotations

import math
import pathlib

import numpy as np
import pytest

from ds_jax.spatial._darknet import darknet_to_onnx, parse_cfg, read_weights
from ds_jax.spatial._detector import (
    Detections,
    YoloDetector,
    decode_darknet,
    load_names,
    nms,
    resize_bilinear,
    sigmoid,
)

from ..conftest import data_path

onnx = pytest.importorskip("onnx")
ort = pytest.importorskip("onnxruntime")
from onnx import TensorProto, helper, numpy_helper


def _model_dir():
    return data_path("models", "yolov3-tiny")


def _people_rgb():
    import cv2

    p = data_path("external", "rgbd-people-pcl", "five_people_rgb.png")
    return cv2.cvtColor(cv2.imread(str(p), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


@pytest.fixture(scope="module")
def tiny():
    return YoloDetector(_model_dir() / "yolov3-tiny.onnx")


# -------------------------------------------------------------------------------- NMS


def _iou_py(a, b):
    iw = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    ih = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = iw * ih
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def _nms_brute(boxes, scores, thr, classes):
    order = sorted(range(len(scores)), key=lambda i: (-scores[i], i))
    kept = []
    for i in order:
        if all(not (classes[i] == classes[k] and _iou_py(boxes[i], boxes[k]) > thr)
               for k in kept):
            kept.append(i)
    return kept


@pytest.mark.parametrize("seed", range(6))
def test_nms_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    n = 60
    xy = rng.uniform(0, 100, (n, 2))
    wh = rng.uniform(5, 40, (n, 2))
    boxes = np.concatenate([xy, xy + wh], axis=1)
    scores = rng.uniform(0, 1, n)
    scores[:5] = scores[5:10]  # ties are broken by index
    classes = rng.integers(0, 3, n)
    for thr in (0.3, 0.45, 0.7):
        ref = _nms_brute(boxes.tolist(), scores.tolist(), thr, classes.tolist())
        assert nms(boxes, scores, thr, classes).tolist() == ref
    # class-agnostic when classes is None
    ref = _nms_brute(boxes.tolist(), scores.tolist(), 0.45, [0] * n)
    assert nms(boxes, scores, 0.45).tolist() == ref


def test_nms_edge_cases():
    assert nms(np.zeros((0, 4)), np.zeros(0), 0.5).tolist() == []
    same = np.array([[0, 0, 10, 10]] * 3, float)
    assert nms(same, np.array([0.5, 0.9, 0.7]), 0.5).tolist() == [1]
    assert nms(same, np.array([0.5, 0.9, 0.7]), 0.5, np.array([0, 1, 0])).tolist() == [1, 2]
    with pytest.raises(ValueError, match="scores"):
        nms(same, np.ones(2), 0.5)


# ----------------------------------------------------------------------------- decoding


def _decode_loop(head, anchors, net_hw, s):
    n_a = len(anchors)
    ch, gh, gw = head.shape
    na = ch // n_a
    sig = lambda v: 1.0 / (1.0 + math.exp(-float(v)))
    boxes, obj, cls = [], [], []
    for a in range(n_a):
        for i in range(gh):
            for j in range(gw):
                t = head[a * na:(a + 1) * na, i, j]
                boxes.append([(sig(t[0]) * s - (s - 1) / 2 + j) / gw,
                              (sig(t[1]) * s - (s - 1) / 2 + i) / gh,
                              anchors[a][0] * math.exp(float(t[2])) / net_hw[1],
                              anchors[a][1] * math.exp(float(t[3])) / net_hw[0]])
                obj.append(sig(t[4]))
                cls.append([sig(v) for v in t[5:]])
    return np.array(boxes), np.array(obj), np.array(cls)


@pytest.mark.parametrize("scale_x_y", [1.0, 1.05])
def test_decode_matches_per_cell_loop(scale_x_y):
    rng = np.random.default_rng(1)
    anchors = [[10, 14], [23, 27], [37, 58]]
    head = rng.normal(0, 2, (3 * (5 + 4), 3, 5)).astype(np.float32)
    b, o, c = decode_darknet(head[None], anchors, (96, 160), scale_x_y)
    rb, ro, rc = _decode_loop(head, anchors, (96, 160), scale_x_y)
    np.testing.assert_allclose(b, rb, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(o, ro, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(c, rc, rtol=1e-5, atol=1e-7)


def test_sigmoid_no_overflow():
    x = np.array([-1000, -20, 0, 20, 1000], np.float32)
    with np.errstate(over="raise"):
        y = sigmoid(x)
    from scipy.special import expit

    np.testing.assert_allclose(y, expit(x.astype(np.float64)), atol=1e-7)


def test_resize_matches_map_coordinates():
    from scipy.ndimage import map_coordinates

    rng = np.random.default_rng(2)
    img = rng.integers(0, 256, (13, 21, 3)).astype(np.uint8)
    out = resize_bilinear(img, 8, 30)
    rr = np.arange(8) * (12 / 7)
    cc = np.arange(30) * (20 / 29)
    gr, gc = np.meshgrid(rr, cc, indexing="ij")
    for ch in range(3):
        ref = map_coordinates(img[..., ch].astype(float), [gr, gc], order=1, mode="nearest")
        np.testing.assert_allclose(out[..., ch], ref, atol=1e-3)


# ------------------------------------------------------- layouts on constant ONNX models


def _const_model(path, outputs, net_hw=(32, 32)):
    """ONNX model: images [1,3,h,w] -> constant outputs (+ 0·sum(images) to use the input)."""
    nodes, inits, outs = [], [], []
    nodes.append(helper.make_node("ReduceSum", ["images"], ["s"], keepdims=0))
    inits.append(numpy_helper.from_array(np.zeros((), np.float32), "zero"))
    nodes.append(helper.make_node("Mul", ["s", "zero"], ["z"]))
    for name, arr in outputs.items():
        inits.append(numpy_helper.from_array(arr.astype(np.float32), f"{name}_c"))
        nodes.append(helper.make_node("Add", [f"{name}_c", "z"], [name]))
        outs.append(helper.make_tensor_value_info(name, TensorProto.FLOAT, list(arr.shape)))
    g = helper.make_graph(nodes, "const", [helper.make_tensor_value_info(
        "images", TensorProto.FLOAT, [1, 3, *net_hw])], outs, initializer=inits)
    m = helper.make_model(g, opset_imports=[helper.make_opsetid("", 13)])
    m.ir_version = 8
    onnx.save(m, str(path))
    return path


def test_yolov5_layout(tmp_path):
    # net 32×32, image 64 wide × 48 high: x scales by 2, y by 1.5
    rows = np.array([
        # cx, cy, w, h, obj, c0, c1
        [16, 16, 8, 8, 0.9, 0.1, 0.8],  # class 1, score 0.72
        [17, 16, 8, 8, 0.9, 0.1, 0.7],  # overlaps the first, same class -> suppressed
        [16, 16, 8, 8, 0.9, 0.6, 0.1],  # same box, class 0 -> kept (class-wise NMS)
        [4, 4, 4, 4, 0.2, 0.1, 0.99],  # objectness 0.2 <= 0.25 -> dropped
    ])
    p = _const_model(tmp_path / "v5.onnx", {"out": rows[None]})
    det = YoloDetector(p, layout="yolov5", names=["a", "b"])
    d = det.detect(np.zeros((48, 64, 3), np.uint8))
    assert d.names == ["b", "a"] and d.classes.tolist() == [1, 0]
    np.testing.assert_allclose(d.scores, [0.72, 0.54], rtol=1e-6)
    np.testing.assert_allclose(d.boxes[0], [24, 18, 40, 30], rtol=1e-6)


def test_yolov8_layout(tmp_path):
    cols = np.array([
        [16, 16, 8, 8, 0.1, 0.8],
        [30, 2, 8, 8, 0.9, 0.1],  # extends past the right/top edge -> clipped
        [8, 8, 4, 4, 0.2, 0.1],  # below threshold
    ]).T  # (4 + C, N)
    p = _const_model(tmp_path / "v8.onnx", {"out": cols[None]})
    d = YoloDetector(p, layout="yolov8").detect(np.zeros((32, 32, 3), np.uint8))
    assert d.classes.tolist() == [0, 1] and d.names == ["class_0", "class_1"]
    np.testing.assert_allclose(d.scores, [0.9, 0.8], rtol=1e-6)
    np.testing.assert_allclose(d.boxes, [[26, 0, 32, 6], [12, 12, 20, 20]], rtol=1e-6)


def test_darknet_layout_decodes_one_cell(tmp_path):
    # two heads (4×4 and 8×8 on a 64×64 net), C = 2; one confident cell on the fine head
    c = 2
    coarse = np.full((1, 3 * (5 + c), 4, 4), -10.0)
    fine = np.full((1, 3 * (5 + c), 8, 8), -10.0)
    a, i, j = 1, 5, 2  # anchor 1 of the fine head = default anchor 1 (23, 27)
    t = [0.3, -0.4, 0.2, -0.1, 3.0, -2.0, 2.5]
    fine[0, a * (5 + c):(a + 1) * (5 + c), i, j] = t
    p = _const_model(tmp_path / "dk.onnx", {"coarse": coarse, "fine": fine}, net_hw=(64, 64))
    d = YoloDetector(p, names=["u", "v"]).detect(np.zeros((128, 256, 3), np.uint8))
    sig = lambda v: 1 / (1 + math.exp(-v))
    bx, by = (sig(t[0]) + j) / 8, (sig(t[1]) + i) / 8
    bw, bh = 23 * math.exp(t[2]) / 64, 27 * math.exp(t[3]) / 64
    ref = [(bx - bw / 2) * 256, (by - bh / 2) * 128, (bx + bw / 2) * 256, (by + bh / 2) * 128]
    assert d.names == ["v"]
    np.testing.assert_allclose(d.boxes[0], ref, rtol=1e-5)
    np.testing.assert_allclose(d.scores[0], sig(3.0) * sig(2.5), rtol=1e-6)


# ------------------------------------------------------------------ real detector (COCO)


def test_real_frame_detects_the_five_people(tiny):
    d = tiny.detect(_people_rgb())
    assert isinstance(d, Detections)
    people = [k for k, n in enumerate(d.names) if n == "person"]
    assert len(people) >= 4
    assert np.all(d.scores[people] > 0.5)
    assert np.all(d.boxes[:, 2] > d.boxes[:, 0]) and np.all(d.boxes[:, 2] <= 640)
    # five distinct people across the corridor: box centres spread over the image width
    cx = np.sort((d.boxes[people, 0] + d.boxes[people, 2]) / 2)
    assert np.all(np.diff(cx) > 40)


def test_cfg_gives_same_detections_as_defaults(tiny):
    m = _model_dir()
    det = YoloDetector(m / "yolov3-tiny.onnx", cfg=m / "yolov3-tiny.cfg",
                       names=m / "coco.names")
    img = _people_rgb()
    a, b = tiny.detect(img), det.detect(img)
    np.testing.assert_array_equal(a.boxes, b.boxes)
    assert a.names == b.names


def test_packaged_names_are_coco():
    names = load_names()
    assert len(names) == 80 and names[0] == "person" and names[-1] == "toothbrush"
    ref = data_path("models", "yolov3-tiny", "coco.names").read_text().split("\n")
    assert names == [n for n in ref if n]


# --------------------------------------------------------------------- darknet importer


def test_darknet_import_parity(tmp_path):
    m = _model_dir()
    out = tmp_path / "tiny.onnx"
    model = darknet_to_onnx(m / "yolov3-tiny.cfg", m / "yolov3-tiny.weights", out)
    onnx.checker.check_model(str(out), full_check=True)
    assert [o.name for o in model.graph.output] == ["l16", "l23"]
    (major, minor, _, _), params = read_weights(m / "yolov3-tiny.weights")
    assert (major, minor) == (0, 2) and params.size == 8858734
    x = YoloDetector(m / "yolov3-tiny.onnx").preprocess(_people_rgb())
    ref = ort.InferenceSession(str(m / "yolov3-tiny.onnx"),
                               providers=["CPUExecutionProvider"]).run(None, {"images": x})
    got = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"]).run(
        None, {"images": x})
    for g, r in zip(got, ref):
        assert g.shape == r.shape
        assert np.max(np.abs(g - r)) <= 1e-4 * np.max(np.abs(r))
        np.testing.assert_allclose(g, r, rtol=1e-4, atol=1e-4 * np.max(np.abs(r)))


_SMALL_CFG = """[net]
width=12
height=12
channels=3

[convolutional]
batch_normalize=1
filters=4
size=3
stride=1
pad=1
activation=leaky

[maxpool]
size=2
stride=2

[convolutional]
batch_normalize=1
filters=6
size=3
stride=1
pad=1
activation=leaky

[maxpool]
size=2
stride=1

[convolutional]
size=1
stride=1
pad=1
filters=14
activation=linear

[yolo]
mask = 1
anchors = 10,14, 23,27
classes=9
num=2

[route]
layers = -4

[convolutional]
batch_normalize=1
filters=3
size=1
stride=1
pad=1
activation=leaky

[upsample]
stride=2

[route]
layers = -1, 0

[convolutional]
size=3
stride=2
pad=1
filters=14
activation=linear

[yolo]
mask = 0
anchors = 10,14, 23,27
classes=9
num=2
"""


def _np_conv(x, w, b, stride, pad):
    _, h, wd = x.shape
    n, _, k, _ = w.shape
    xp = np.pad(x, ((0, 0), (pad, pad), (pad, pad)))
    oh, ow = (h + 2 * pad - k) // stride + 1, (wd + 2 * pad - k) // stride + 1
    out = np.empty((n, oh, ow))
    for i in range(oh):
        for j in range(ow):
            patch = xp[:, i * stride:i * stride + k, j * stride:j * stride + k]
            out[:, i, j] = np.tensordot(w, patch, axes=([1, 2, 3], [0, 1, 2])) + b
    return out


def _np_maxpool(x, size, stride, padding):
    # darknet forward_maxpool_layer: offset -padding/2, out-of-image cells skipped
    c, h, w = x.shape
    oh, ow = (h + padding - size) // stride + 1, (w + padding - size) // stride + 1
    off = -(padding // 2)
    out = np.full((c, oh, ow), -np.inf)
    for i in range(oh):
        for j in range(ow):
            for n in range(size):
                for m in range(size):
                    r, q = off + i * stride + n, off + j * stride + m
                    if 0 <= r < h and 0 <= q < w:
                        out[:, i, j] = np.maximum(out[:, i, j], x[:, r, q])
    return out


def _write_small_weights(path, rng, minor=2):
    """Random darknet weights for _SMALL_CFG; returns the per-layer parameters."""
    convs = [(3, 4, 3, True), (4, 6, 3, True), (6, 14, 1, False), (6, 3, 1, True),
             (7, 14, 3, False)]  # (in, out, size, bn)
    chunks, layers = [], []
    for cin, cout, k, bn in convs:
        p = {"b": rng.normal(0, 0.5, cout)}
        chunks.append(p["b"])
        if bn:
            p["g"] = rng.uniform(0.5, 1.5, cout)
            p["m"] = rng.normal(0, 0.3, cout)
            p["v"] = rng.uniform(0.2, 2.0, cout)
            chunks += [p["g"], p["m"], p["v"]]
        p["w"] = rng.normal(0, 0.5, (cout, cin, k, k))
        chunks.append(p["w"].ravel())
        layers.append(p)
    flat = np.concatenate(chunks).astype("<f4")
    head = np.array([0, minor, 0], "<i4").tobytes()
    head += np.array([1234], "<i8" if minor >= 2 else "<i4").tobytes()
    path.write_bytes(head + flat.tobytes())
    return [{k: v.astype(np.float32).astype(np.float64) for k, v in p.items()}
            for p in layers]


def _np_small_forward(x, L):
    def conv(x, p, stride, pad, act):
        y = _np_conv(x, p["w"], 0.0 if "g" in p else p["b"], stride, pad)
        if "g" in p:  # darknet normalize_cpu + scale + bias
            y = (y - p["m"][:, None, None]) / (np.sqrt(p["v"]) + 1e-6)[:, None, None]
            y = y * p["g"][:, None, None] + p["b"][:, None, None]
        return np.where(y > 0, y, 0.1 * y) if act == "leaky" else y

    l0 = conv(x, L[0], 1, 1, "leaky")
    l1 = _np_maxpool(l0, 2, 2, 1)
    l2 = conv(l1, L[1], 1, 1, "leaky")
    l3 = _np_maxpool(l2, 2, 1, 1)
    l4 = conv(l3, L[2], 1, 0, "linear")
    l7 = conv(l2, L[3], 1, 0, "leaky")  # route -4 from layer 6 -> layer 2
    l8 = l7.repeat(2, axis=1).repeat(2, axis=2)
    l9 = np.concatenate([l8, l0], axis=0)
    l10 = conv(l9, L[4], 2, 1, "linear")
    return l4, l10


@pytest.mark.parametrize("minor", [1, 2])
def test_darknet_import_matches_numpy_forward(tmp_path, minor):
    rng = np.random.default_rng(3)
    cfg = tmp_path / "small.cfg"
    cfg.write_text(_SMALL_CFG)
    wpath = tmp_path / "small.weights"
    layers = _write_small_weights(wpath, rng, minor)
    (_, mi, _, seen), _ = read_weights(wpath)
    assert (mi, seen) == (minor, 1234)
    model = darknet_to_onnx(cfg, wpath, tmp_path / "small.onnx")
    assert [o.name for o in model.graph.output] == ["l5", "l11"]
    x = rng.uniform(0, 1, (1, 3, 12, 12)).astype(np.float32)
    sess = ort.InferenceSession(str(tmp_path / "small.onnx"), providers=["CPUExecutionProvider"])
    got = sess.run(None, {"images": x})
    ref = _np_small_forward(x[0].astype(np.float64), layers)
    for g, r in zip(got, ref):
        assert g.shape[1:] == r.shape
        np.testing.assert_allclose(g[0], r, rtol=1e-4, atol=1e-4)
    # a symbolic batch runs two images at once
    darknet_to_onnx(cfg, wpath, tmp_path / "dyn.onnx", dynamic_batch=True)
    x2 = np.concatenate([x, x[:, :, ::-1]])
    dyn = ort.InferenceSession(str(tmp_path / "dyn.onnx"), providers=["CPUExecutionProvider"])
    both = dyn.run(None, {"images": x2})
    np.testing.assert_allclose(both[0][:1], got[0], rtol=1e-5, atol=1e-5)
    assert both[1].shape[0] == 2
    # the detector decodes it with the cfg's anchors / masks
    d = YoloDetector(tmp_path / "small.onnx", cfg=cfg, conf_threshold=0.0)
    assert len(d.names) == 9 and d.names[0] == "class_0"
    assert len(d.detect(np.zeros((12, 12, 3), np.uint8)).scores) >= 1


def test_darknet_import_errors(tmp_path):
    rng = np.random.default_rng(4)
    cfg = tmp_path / "small.cfg"
    cfg.write_text(_SMALL_CFG)
    wpath = tmp_path / "w.weights"
    _write_small_weights(wpath, rng)
    raw = wpath.read_bytes()
    (tmp_path / "short.weights").write_bytes(raw[:-40])
    with pytest.raises(ValueError, match="weights_path"):
        darknet_to_onnx(cfg, tmp_path / "short.weights")
    (tmp_path / "long.weights").write_bytes(raw + b"\0" * 8)
    with pytest.raises(ValueError, match="weights_path"):
        darknet_to_onnx(cfg, tmp_path / "long.weights")
    with pytest.raises(ValueError, match="weights_path"):
        darknet_to_onnx(cfg, tmp_path / "missing.weights")
    with pytest.raises(ValueError, match="cfg"):
        darknet_to_onnx(tmp_path / "missing.cfg", wpath)
    bad = tmp_path / "bad.cfg"
    bad.write_text(_SMALL_CFG.replace("[upsample]", "[reorg]"))
    with pytest.raises(ValueError, match="reorg"):
        darknet_to_onnx(bad, wpath)
    bad.write_text(_SMALL_CFG.replace("activation=leaky", "activation=mish", 1))
    with pytest.raises(ValueError, match="activation"):
        darknet_to_onnx(bad, wpath)
    with pytest.raises(ValueError, match="cfg"):
        parse_cfg("width=3\n[net]\n")


# --------------------------------------------------------------------------- bad input


def test_model_file_errors(tmp_path):
    with pytest.raises(ValueError, match="missing.onnx"):
        YoloDetector(tmp_path / "missing.onnx")
    corrupt = tmp_path / "corrupt.onnx"
    corrupt.write_bytes(b"\x08\x07not an onnx model" * 10)
    with pytest.raises(ValueError, match="corrupt.onnx"):
        YoloDetector(corrupt)


def test_detector_option_errors(tmp_path):
    p = _const_model(tmp_path / "v5.onnx", {"out": np.zeros((1, 3, 7))})
    with pytest.raises(ValueError, match="layout"):
        YoloDetector(p, layout="yolox")
    with pytest.raises(ValueError, match="conf_threshold"):
        YoloDetector(p, layout="yolov5", conf_threshold=1.5)
    with pytest.raises(ValueError, match="nms_threshold"):
        YoloDetector(p, layout="yolov5", nms_threshold=-0.1)
    with pytest.raises(ValueError, match="cfg"):
        YoloDetector(p, layout="yolov5", cfg="[net]\n")
    with pytest.raises(ValueError, match="cfg"):  # 1 output, darknet defaults need 2
        YoloDetector(p)
    with pytest.raises(ValueError, match="names"):
        YoloDetector(p, layout="yolov5", names=["only-one"])


def test_image_errors(tiny):
    img = _people_rgb()
    with pytest.raises(TypeError, match="uint8"):
        tiny.detect(img.astype(np.float32))
    with pytest.raises(ValueError, match="H, W, 3"):
        tiny.detect(img[..., 0])
    with pytest.raises(ValueError, match="H, W, 3"):
        tiny.detect(np.zeros((4, 4, 4), np.uint8))
    with pytest.raises(TypeError, match="numpy"):
        tiny.detect(img.tolist())


def test_detector_module_has_no_jax():
    src = pathlib.Path(__import__("ds_jax.spatial._detector", fromlist=["x"]).__file__)
    text = src.read_text() + (src.parent / "_darknet.py").read_text()
    assert "import jax" not in text and "from jax" not in text


def test_fast_preprocess_matches_numpy_resize(tiny):
    m = _model_dir()
    ref = YoloDetector(m / "yolov3-tiny.onnx", resize="numpy")
    img = _people_rgb()
    a, b = tiny.preprocess(img), ref.preprocess(img)
    assert a.shape == b.shape == (1, 3, 416, 416) and a.dtype == np.float32
    assert a.flags["C_CONTIGUOUS"]
    np.testing.assert_allclose(a, b, atol=1e-5)
    # a small odd-sized image too (maps cached per input size)
    rng = np.random.default_rng(3)
    small = rng.integers(0, 256, (13, 21, 3)).astype(np.uint8)
    np.testing.assert_allclose(tiny.preprocess(small), ref.preprocess(small), atol=1e-5)


def test_session_options(tmp_path):
    p = _const_model(tmp_path / "v5.onnx", {"out": np.zeros((1, 3, 7))})
    det = YoloDetector(p, layout="yolov5", threads=1, spinning=True, optimization="basic")
    assert det.session_options == {"threads": 1, "inter_op_threads": 1, "spinning": True,
                                   "optimization": "basic"}
    assert YoloDetector(p, layout="yolov5").session_options["spinning"] is False
    with pytest.raises(ValueError, match="threads"):
        YoloDetector(p, layout="yolov5", threads=0)
    with pytest.raises(ValueError, match="optimization"):
        YoloDetector(p, layout="yolov5", optimization="max")
    with pytest.raises(ValueError, match="resize"):
        YoloDetector(p, layout="yolov5", resize="pil")
    with pytest.raises(TypeError, match="spinning"):
        YoloDetector(p, layout="yolov5", spinning="0")


# ------------------------------------------------------- published architectures, random


def _darknet_floats(model, sections):
    """Floats a darknet weights file holds for ``sections``: the ONNX initializers (BN
    folded: kernel + bias) plus 3 per filter of each batch-normalised convolution."""
    init = sum(int(np.prod(t.dims)) for t in model.graph.initializer
               if not t.name.endswith("_scales"))
    bn = sum(int(o["filters"]) for k, o in sections[1:]
             if k == "convolutional" and o.get("batch_normalize") == "1")
    return init + 3 * bn


def test_yolov3_architecture_matches_published_numbers():
    # YOLOv3-416 (darknet): 107 layers, [yolo] at 82, 94, 106 on 13, 26, 52 grids;
    # yolov3.weights is 248,007,048 bytes = 20-byte header + 62,001,757 float32
    from ds_jax.spatial._darknet import yolov3_cfg

    sections = parse_cfg(yolov3_cfg())
    assert len(sections) - 1 == 107
    assert [i for i, (k, _) in enumerate(sections[1:]) if k == "yolo"] == [82, 94, 106]
    model = darknet_to_onnx(yolov3_cfg(), None, random_seed=0)
    assert [o.name for o in model.graph.output] == ["l82", "l94", "l106"]
    grids = [[d.dim_value for d in o.type.tensor_type.shape.dim] for o in model.graph.output]
    assert grids == [[1, 255, 13, 13], [1, 255, 26, 26], [1, 255, 52, 52]]
    assert _darknet_floats(model, sections) == 62_001_757


def test_yolov3_tiny_cfg_and_random_weights(tmp_path):
    from ds_jax.spatial._darknet import yolov3_cfg

    text = yolov3_cfg(tiny=True)
    sections = parse_cfg(text)
    model = darknet_to_onnx(text, None, tmp_path / "tiny.onnx", random_seed=1)
    assert _darknet_floats(model, sections) == 8_858_734  # yolov3-tiny.weights' floats
    sess = ort.InferenceSession(str(tmp_path / "tiny.onnx"), providers=["CPUExecutionProvider"])
    x = np.random.default_rng(0).uniform(0, 1, (1, 3, 416, 416)).astype(np.float32)
    outs = sess.run(None, {"images": x})
    assert [o.shape for o in outs] == [(1, 255, 13, 13), (1, 255, 26, 26)]
    assert all(np.all(np.isfinite(o)) for o in outs)
    # the same seed gives the same network; the detector runs it with the cfg's heads
    again = darknet_to_onnx(text, None, random_seed=1)
    assert [t.raw_data for t in again.graph.initializer] == \
        [t.raw_data for t in model.graph.initializer]
    det = YoloDetector(tmp_path / "tiny.onnx", cfg=text)
    assert len(det.names) == 80
    keys = ("filters", "size", "stride", "pad", "activation", "batch_normalize", "layers",
            "mask", "classes", "num", "from")
    shipped = data_path("models", "yolov3-tiny", "yolov3-tiny.cfg")
    if not shipped.is_file():
        pytest.skip(f"shipped cfg not found ({shipped}); the generated cfg was checked "
                    "against the published float count only")

    def norm(secs):
        return [(k, {q: o[q].replace(" ", "") for q in keys if q in o}) for k, o in secs[1:]]
    assert norm(sections) == norm(parse_cfg(shipped))


def test_yolov3_cfg_and_random_seed_errors():
    from ds_jax.spatial._darknet import yolov3_cfg

    with pytest.raises(ValueError, match="size"):
        yolov3_cfg(size=400)
    with pytest.raises(ValueError, match="classes"):
        yolov3_cfg(classes=0)
    with pytest.raises(ValueError, match="weights_path"):
        darknet_to_onnx(yolov3_cfg(tiny=True), None)
    with pytest.raises(ValueError, match="random_seed"):
        darknet_to_onnx(yolov3_cfg(tiny=True), "x.weights", random_seed=0)


# ---------------------------------------------- a cfg that disagrees (issue 18 item 15)


def _transpose_model(path):
    """An ONNX model ``[1, 3, h, w] -> [1, h, 3, w]`` (Transpose): its output's channel
    count is the input height, unknown until it runs."""
    x = helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, "h", "w"])
    y = helper.make_tensor_value_info("l0", TensorProto.FLOAT, [1, "h", 3, "w"])
    g = helper.make_graph([helper.make_node("Transpose", ["images"], ["l0"],
                                            perm=[0, 2, 1, 3])], "t", [x], [y])
    m = helper.make_model(g, opset_imports=[helper.make_opsetid("", 13)])
    m.ir_version = 8
    onnx.save(m, str(path))


def test_cfg_whose_classes_disagree_with_the_model_is_refused(tmp_path, capsys):
    import cv2

    from ds_jax.spatial import _cli_frame

    m = _model_dir()
    c3 = tmp_path / "c3.cfg"
    c3.write_text((m / "yolov3-tiny.cfg").read_text().replace("classes=80", "classes=3"))
    # 3 anchors per head: the cfg implies 3*(5+3) = 24 channels, the model has 3*(5+80) = 255
    with pytest.raises(ValueError, match=r"classes=3 and 3 anchors, i\.e\. 3\*\(5\+3\) = 24 "
                                         r"channels, but the model's output 'l16' has 255 "
                                         r"channels \(80 classes with 3 anchors\)"):
        YoloDetector(m / "yolov3-tiny.onnx", cfg=c3)
    # the same cfg against the 80-class darknet weights (refused by the importer too)
    with pytest.raises(ValueError, match=r"255 channels, expected 3\*\(5\+3\)=24"):
        darknet_to_onnx(c3, m / "yolov3-tiny.weights")
    # the CLI: exit status 2 and one line naming both numbers
    rgb, dep = tmp_path / "rgb.png", tmp_path / "d.png"
    cv2.imwrite(str(rgb), np.zeros((24, 32, 3), np.uint8))
    cv2.imwrite(str(dep), np.full((24, 32), 1000, np.uint16))
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:
        _cli_frame.main(["frame", "--rgb", str(rgb), "--depth", str(dep), "--depth-scale",
                         "1000", "--intrinsics", "30", "30", "15.5", "11.5", "--model",
                         str(m / "yolov3-tiny.onnx"), "--cfg", str(c3), "--json",
                         str(tmp_path / "o.json")])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "classes=3" in err[0] and "255 channels" in err[0]
    assert not (tmp_path / "o.json").exists()


def test_cfg_checked_against_dynamic_output_channels_at_run_time(tmp_path):
    # the output has net-height channels: with the cfg's height 14 that is 1 anchor x
    # (5 + 9 classes); a cfg saying classes=3 (1*(5+3) = 8) can only be told at run time
    _transpose_model(tmp_path / "t.onnx")
    cfg = "[net]\nwidth=12\nheight=14\nchannels=3\n[yolo]\nmask=0\nanchors=10,14\n"
    img = np.zeros((12, 12, 3), np.uint8)
    ok = YoloDetector(tmp_path / "t.onnx", cfg=cfg + "classes=9\n", conf_threshold=0.0)
    assert ok.session.get_outputs()[0].shape[1] == "h"  # nothing to check before a run
    assert len(ok.detect(img).scores) >= 1
    bad = YoloDetector(tmp_path / "t.onnx", cfg=cfg + "classes=3\n", conf_threshold=0.0)
    with pytest.raises(ValueError, match=r"classes=3 and 1 anchors, i\.e\. 1\*\(5\+3\) = 8 "
                                         r"channels, but the model's output 'l0' has 14 "
                                         r"channels \(9 classes"):
        bad.detect(img)
