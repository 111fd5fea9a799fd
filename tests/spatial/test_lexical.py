"""Lexical analysis (ds_jax.spatial._lexical): tokens from boxes + an RGB-D frame.

Oracles: a numpy per-box, per-pixel loop of the documented definition (clipped box, central
window with ``math.floor``/``math.ceil`` pixel spans, back-projection of every valid pixel,
``np.bincount`` histogram); OpenCV ``cvtColor`` for the grey conversion; and, on the real
Kinect frame of five people (PCL test data, 1.8-2.7 m from the camera), YOLOv3-tiny +
lexical analysis end to end.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ds_jax.spatial._lexical import (
    ALG1_WINDOW,
    Tokens,
    lexical_analysis,
    lexical_core,
    lexical_from_detections,
    lexical_tokens,
    rgb_to_grey,
)

from ..conftest import data_path

H, W, CAP = 45, 70, 8  # not multiples of the tile size: partial tiles at the edges
KIN = (60.0, 62.0, 34.5, 21.5)
KINECT = (525.0, 525.0, 319.5, 239.5)  # checked: the PCD's points fit these to 1e-8 px


def _frame(seed=0):
    rng = np.random.default_rng(seed)
    depth = rng.uniform(0.5, 4.0, (H, W))
    depth[rng.random((H, W)) < 0.2] = 0.0
    depth[rng.random((H, W)) < 0.1] = np.nan
    depth[rng.random((H, W)) < 0.02] = np.inf
    depth[rng.random((H, W)) < 0.02] = -1.0
    depth[30:42, 48:66] = 0.0  # a hole: the box below sees no valid depth
    grey = rng.integers(0, 256, (H, W)).astype(np.uint8)
    grey[5:25, 5:40] = rng.integers(100, 104, (20, 35))  # a clear peak for some boxes
    boxes = np.array([
        [3.2, 4.7, 41.9, 26.1],  # interior
        [-12.0, -5.5, 20.3, 17.2],  # past the top-left corner
        [50.5, 10.0, 85.0, 60.0],  # past the bottom-right corner
        [50.2, 31.4, 63.9, 40.8],  # inside the depth hole -> valid3d False
        [80.0, 5.0, 95.0, 20.0],  # entirely outside the image
        [10.0, 10.0, 10.0, 30.0],  # zero width
        [0.0, 0.0, 70.0, 45.0],  # the whole image
        [20.0, 20.0, 21.0, 21.0],  # masked out below
    ])
    scores = rng.uniform(0.3, 1.0, CAP)
    classes = rng.integers(0, 80, CAP)
    mask = np.ones(CAP, bool)
    mask[7] = False
    return depth, grey, boxes, scores, classes, mask


def _span(lo, hi, n):
    a = math.floor(lo)
    b = max(math.ceil(hi) - 1, a)
    return max(a, 0), min(b, n - 1)


def _oracle(depth, grey, boxes, mask, kin, window):
    """Per-box, per-pixel loops of the module's documented definition."""
    fx, fy, cx, cy = kin
    h, w = depth.shape
    rows = []
    for b, m in zip(np.asarray(boxes, float), mask):
        r = {"pos": np.zeros(3), "n": 0, "peak": 0, "total": 0, "valid": False,
             "c": np.zeros(2), "wh": (0, 0)}
        if m:
            x0, x1 = min(max(b[0], 0), w), min(max(b[2], 0), w)
            y0, y1 = min(max(b[1], 0), h), min(max(b[3], 0), h)
            bw, bh = x1 - x0, y1 - y0
            r["c"], r["wh"] = np.array([x0 + bw / 2, y0 + bh / 2]), (bw, bh)
            if bw > 0 and bh > 0:
                u, v = x0 + bw / 2, y0 + bh / 2
                i0, i1 = _span(v - window / 2 * bh, v + window / 2 * bh, h)
                j0, j1 = _span(u - window / 2 * bw, u + window / 2 * bw, w)
                acc, n = np.zeros(3), 0
                for i in range(i0, i1 + 1):
                    for j in range(j0, j1 + 1):
                        z = depth[i, j]
                        if np.isfinite(z) and z > 0:
                            acc += [(j - cx) * z / fx, (i - cy) * z / fy, z]
                            n += 1
                if n:
                    r["pos"], r["n"], r["valid"] = acc / n, n, True
                bi0, bi1 = _span(y0, y1, h)
                bj0, bj1 = _span(x0, x1, w)
                if bi0 <= bi1 and bj0 <= bj1:
                    hist = np.bincount(grey[bi0:bi1 + 1, bj0:bj1 + 1].ravel(), minlength=256)
                    r["peak"], r["total"] = int(np.argmax(hist)), int(hist.sum())
        rows.append(r)
    return rows


def _check(tok, ref, mask, rtol=1e-10, atol=1e-10):
    for k, r in enumerate(ref):
        assert bool(tok.mask[k]) == bool(mask[k])
        assert bool(tok.valid3d[k]) == r["valid"], k
        assert int(tok.n_valid[k]) == r["n"], k
        np.testing.assert_allclose(np.asarray(tok.position[k]), r["pos"], rtol=rtol, atol=atol)
        assert int(tok.hist_peak[k]) == r["peak"], k
        assert int(tok.hist_sum[k]) == r["total"], k
        np.testing.assert_allclose(np.asarray(tok.center[k]), r["c"], rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose([float(tok.width[k]), float(tok.height[k])], r["wh"],
                                   rtol=1e-6, atol=1e-9)
    assert np.all(np.isfinite(np.asarray(tok.position)))


# ------------------------------------------------------------------------ oracle parity


@pytest.mark.parametrize("window, tile", [(0.2, 16), (ALG1_WINDOW, 4), (1.0, 16)])
def test_tokens_match_per_box_loop(window, tile):
    depth, grey, boxes, scores, classes, mask = _frame(0)
    tok = lexical_analysis(depth, grey, boxes, scores, classes, KIN, box_mask=mask,
                           window=window, tile=tile)
    ref = _oracle(depth, grey, boxes, mask, KIN, window)
    _check(tok, ref, mask)
    assert not bool(tok.valid3d[3]) and np.all(np.asarray(tok.position[3]) == 0)
    assert int(tok.hist_sum[4]) == 0 and not bool(tok.valid3d[4])  # outside the image
    assert int(tok.hist_sum[6]) == H * W
    assert int(tok.hist_peak[0]) in (100, 101, 102, 103)
    np.testing.assert_array_equal(np.asarray(tok.class_id)[mask], classes[mask])
    np.testing.assert_allclose(np.asarray(tok.prob)[mask], scores[mask])
    assert np.all(np.asarray(tok.life_time) == 0)


def test_sensor_frame_is_z_up():
    from ds_jax.spatial import Intrinsics

    depth, grey, boxes, scores, classes, mask = _frame(1)
    tok = lexical_analysis(depth, grey, boxes, scores, classes, KIN, box_mask=mask)
    tok2 = lexical_analysis(depth, grey, boxes, scores, classes,
                            Intrinsics(*KIN, width=W, height=H), box_mask=mask)
    np.testing.assert_array_equal(np.asarray(tok.position), np.asarray(tok2.position))
    p, s = np.asarray(tok.position), np.asarray(tok.position_sensor)
    np.testing.assert_array_equal(s, np.stack([p[:, 2], -p[:, 0], -p[:, 1]], axis=1))


def test_rgb_input_uses_opencv_grey():
    import cv2

    rng = np.random.default_rng(5)
    rgb = rng.integers(0, 256, (H, W, 3)).astype(np.uint8)
    np.testing.assert_array_equal(np.asarray(rgb_to_grey(rgb)),
                                  cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY))
    depth, _, boxes, scores, classes, mask = _frame(2)
    a = lexical_analysis(depth, rgb, boxes, scores, classes, KIN, box_mask=mask)
    b = lexical_analysis(depth, cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), boxes, scores,
                         classes, KIN, box_mask=mask)
    np.testing.assert_array_equal(np.asarray(a.hist_peak), np.asarray(b.hist_peak))
    np.testing.assert_array_equal(np.asarray(a.hist_sum), np.asarray(b.hist_sum))


def test_float32_depth():
    depth, grey, boxes, scores, classes, mask = _frame(3)
    tok = lexical_analysis(depth.astype(np.float32), grey, boxes, scores, classes, KIN,
                           box_mask=mask)
    assert tok.position.dtype == jnp.float32
    ref = _oracle(depth.astype(np.float32).astype(float), grey, boxes, mask, KIN, 0.2)
    _check(tok, ref, mask, rtol=2e-5, atol=1e-5)


# ------------------------------------------------------------------- fast (sampled) modes


def _grid_oracle(a, b, s):
    """Sample pixels of the inclusive range a..b: the pixel holding the centre of each of
    m = min(n, s) equal parts (module docstring), with exact rational arithmetic."""
    from fractions import Fraction

    n = b - a + 1
    m = min(n, s)
    return [a + math.floor(Fraction(2 * t + 1, 2 * m) * n) for t in range(m)]


def _sampled_oracle(depth, grey, boxes, mask, kin, window, s, sh):
    fx, fy, cx, cy = kin
    h, w = depth.shape
    out = []
    for b, m in zip(np.asarray(boxes, float), mask):
        r = {"pos": np.zeros(3), "n": 0, "peak": 0, "total": 0, "valid": False}
        x0, x1 = min(max(b[0], 0), w), min(max(b[2], 0), w)
        y0, y1 = min(max(b[1], 0), h), min(max(b[3], 0), h)
        bw, bh = x1 - x0, y1 - y0
        if m and bw > 0 and bh > 0:
            u, v = x0 + bw / 2, y0 + bh / 2
            i0, i1 = _span(v - window / 2 * bh, v + window / 2 * bh, h)
            j0, j1 = _span(u - window / 2 * bw, u + window / 2 * bw, w)
            acc, n = np.zeros(3), 0
            for i in _grid_oracle(i0, i1, s):
                for j in _grid_oracle(j0, j1, s):
                    z = depth[i, j]
                    if np.isfinite(z) and z > 0:
                        acc += [(j - cx) * z / fx, (i - cy) * z / fy, z]
                        n += 1
            if n:
                r["pos"], r["n"], r["valid"] = acc / n, n, True
            bi0, bi1 = _span(y0, y1, h)
            bj0, bj1 = _span(x0, x1, w)
            if bi0 <= bi1 and bj0 <= bj1:
                vals = [grey[i, j] for i in _grid_oracle(bi0, bi1, sh)
                        for j in _grid_oracle(bj0, bj1, sh)]
                r["peak"] = int(np.argmax(np.bincount(vals, minlength=256)))
                r["total"] = (bi1 - bi0 + 1) * (bj1 - bj0 + 1)
        out.append(r)
    for r, base in zip(out, _oracle(depth, grey, boxes, mask, kin, window)):
        r["c"], r["wh"] = base["c"], base["wh"]  # box geometry: the same in every mode
    return out


def test_grid_oracle_covers_small_ranges_and_spreads_large_ones():
    assert _grid_oracle(5, 9, 8) == [5, 6, 7, 8, 9]  # n <= S: every pixel
    assert _grid_oracle(0, 9, 2) == [2, 7]  # centres of [0, 5) and [5, 10)
    assert _grid_oracle(3, 3, 4) == [3]


@pytest.mark.parametrize("s, sh", [(4, 5), (3, 16)])
def test_sampled_modes_match_oracle(s, sh):
    depth, grey, boxes, scores, classes, mask = _frame(10)
    for window in (0.2, 1.0):
        tok = lexical_analysis(depth, grey, boxes, scores, classes, KIN, box_mask=mask,
                               window=window, samples=s, hist_samples=sh)
        _check(tok, _sampled_oracle(depth, grey, boxes, mask, KIN, window, s, sh), mask)


def test_sampled_modes_with_large_grid_are_exact():
    depth, grey, boxes, scores, classes, mask = _frame(11)
    for window in (0.2, 1.0):
        tok = lexical_analysis(depth, grey, boxes, scores, classes, KIN, box_mask=mask,
                               window=window, samples=max(H, W), hist_samples=max(H, W))
        _check(tok, _oracle(depth, grey, boxes, mask, KIN, window), mask)


def test_sampled_histogram_of_rgb_equals_of_grey():
    import cv2

    rng = np.random.default_rng(13)
    rgb = rng.integers(0, 256, (H, W, 3)).astype(np.uint8)
    depth, _, boxes, scores, classes, mask = _frame(13)
    a = lexical_analysis(depth, rgb, boxes, scores, classes, KIN, box_mask=mask,
                         hist_samples=6)
    b = lexical_analysis(depth, cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), boxes, scores,
                         classes, KIN, box_mask=mask, hist_samples=6)
    np.testing.assert_array_equal(np.asarray(a.hist_peak), np.asarray(b.hist_peak))


def test_no_histograms():
    depth, grey, boxes, scores, classes, mask = _frame(12)
    tok = lexical_analysis(depth, grey, boxes, scores, classes, KIN, box_mask=mask,
                           histograms=False)
    ref = _oracle(depth, grey, boxes, mask, KIN, 0.2)
    for k, r in enumerate(ref):
        r["peak"] = -1
    _check(tok, ref, mask)
    with pytest.raises(ValueError, match="samples"):
        lexical_analysis(depth, grey, boxes, scores, classes, KIN, samples=0)
    with pytest.raises(ValueError, match="hist_samples"):
        lexical_analysis(depth, grey, boxes, scores, classes, KIN, hist_samples=2.5)


# ---------------------------------------------------------------- jit / vmap / retrace


def _args(seed):
    depth, grey, boxes, scores, classes, mask = _frame(seed)
    return (jnp.asarray(depth), jnp.asarray(grey), jnp.asarray(boxes), jnp.asarray(scores),
            jnp.asarray(classes, jnp.int32), jnp.asarray(mask))


def test_jit_equals_eager():
    a = _args(4)
    k = jnp.asarray(KIN)
    jit = lexical_core(*a, k, 0.2)
    eager = lexical_tokens(*a, k, 0.2)
    for f in Tokens._fields:
        np.testing.assert_allclose(np.asarray(getattr(jit, f)), np.asarray(getattr(eager, f)),
                                   rtol=1e-12, atol=1e-12, err_msg=f)


def test_vmap_equals_loop():
    frames = [_args(s) for s in (5, 6, 7)]
    stacked = [jnp.stack(x) for x in zip(*frames)]
    k = jnp.asarray(KIN)
    batched = jax.jit(jax.vmap(lexical_tokens, in_axes=(0, 0, 0, 0, 0, 0, None, None)))(
        *stacked, k, 0.2)
    for b, fr in enumerate(frames):
        one = lexical_core(*fr, k, 0.2)
        for f in Tokens._fields:
            np.testing.assert_allclose(np.asarray(getattr(batched, f))[b],
                                       np.asarray(getattr(one, f)), rtol=1e-12, atol=1e-12,
                                       err_msg=f)


def test_no_retrace_for_same_capacity():
    depth, grey, boxes, scores, classes, _ = _frame(8)
    lexical_analysis(depth, grey, boxes[:3], scores[:3], classes[:3], KIN, capacity=CAP)
    n = lexical_core._cache_size()
    for k, win, kin in [(5, 0.2, KIN), (1, 0.6, KIN), (8, 0.35, (70.0, 70.0, 30.0, 20.0))]:
        lexical_analysis(depth, grey, boxes[:k], scores[:k], classes[:k], kin,
                         capacity=CAP, window=win)
    assert lexical_core._cache_size() == n


def test_empty_boxes():
    depth, grey, *_ = _frame(9)
    tok = lexical_analysis(depth, grey, np.zeros((0, 4)), [], np.zeros(0, int), KIN)
    assert tok.position.shape == (0, 3) and tok.mask.shape == (0,)
    tok = lexical_analysis(depth, grey, np.zeros((0, 4)), [], np.zeros(0, int), KIN,
                           capacity=4)
    assert tok.position.shape == (4, 3)
    assert not np.any(np.asarray(tok.mask)) and not np.any(np.asarray(tok.valid3d))
    assert np.all(np.asarray(tok.hist_sum) == 0) and np.all(np.asarray(tok.position) == 0)


# ----------------------------------------------------------------------------- bad input


def test_bad_input():
    depth, grey, boxes, scores, classes, _ = _frame(10)
    ok = {"depth": depth, "image": grey, "boxes": boxes, "scores": scores, "classes": classes,
          "intrinsics": KIN}

    def call(**kw):
        a = {**ok, **kw}
        return lexical_analysis(a["depth"], a["image"], a["boxes"], a["scores"],
                                a["classes"], a["intrinsics"],
                                **{k: v for k, v in kw.items() if k not in ok})

    with pytest.raises(ValueError, match="image"):
        call(image=grey[:-1])
    with pytest.raises(TypeError, match="depth"):
        call(depth=np.zeros((H, W), np.uint16))
    with pytest.raises(ValueError, match="depth"):
        call(depth=depth[None])
    with pytest.raises(TypeError, match="image"):
        call(image=grey.astype(np.float32))
    with pytest.raises(ValueError, match="image"):
        call(image=np.zeros((H, W, 4), np.uint8))
    with pytest.raises(TypeError, match="classes"):
        call(classes=classes.astype(float))
    with pytest.raises(ValueError, match="classes"):
        call(classes=classes[:-1])
    with pytest.raises(ValueError, match="scores"):
        call(scores=scores[:-1])
    with pytest.raises(ValueError, match="boxes"):
        call(boxes=boxes[:, :3])
    with pytest.raises(ValueError, match="boxes"):
        call(boxes=boxes[:, [2, 1, 0, 3]])
    bad = boxes.copy()
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match="boxes"):
        call(boxes=bad)
    with pytest.raises(ValueError, match="intrinsics"):
        call(intrinsics=(0.0, 60.0, 30.0, 20.0))
    with pytest.raises(ValueError, match="intrinsics"):
        call(intrinsics=(60.0, 60.0, 30.0))
    with pytest.raises(ValueError, match="intrinsics"):
        call(intrinsics="fx")
    from ds_jax.spatial import Intrinsics

    with pytest.raises(ValueError, match="intrinsics"):
        call(intrinsics=Intrinsics(60.0, 62.0, 34.5, 21.5))  # 640x480, frame is 70x45
    for win in (0.0, 1.5, float("nan")):
        with pytest.raises(ValueError, match="window"):
            call(window=win)
    with pytest.raises(ValueError, match="capacity"):
        call(capacity=3)
    with pytest.raises(ValueError, match="box_mask"):
        call(box_mask=np.ones(CAP, int))
    with pytest.raises(ValueError, match="tile"):
        call(tile=1)


# ------------------------------------------------------- done-when: the real Kinect frame


def test_five_people_real_frame():
    """YOLOv3-tiny + lexical analysis find >= 4 of the 5 people at 1.8-2.7 m."""
    import cv2

    from ds_jax.spatial._detector import YoloDetector

    d = data_path("external", "rgbd-people-pcl")
    rgb = cv2.cvtColor(cv2.imread(str(d / "five_people_rgb.png")), cv2.COLOR_BGR2RGB)
    depth_mm = cv2.imread(str(d / "five_people_depth_mm.png"), cv2.IMREAD_UNCHANGED)
    assert depth_mm.dtype == np.uint16
    depth = depth_mm / 1000.0
    det = YoloDetector(data_path("models", "yolov3-tiny", "yolov3-tiny.onnx")).detect(rgb)
    tok = lexical_from_detections(det, depth, rgb, KINECT, capacity=32)
    n = len(det.scores)
    people = [k for k in range(n) if det.names[k] == "person"]
    pos = np.asarray(tok.position)[people]
    dist = np.linalg.norm(pos, axis=1)
    assert np.all(np.asarray(tok.valid3d)[people])
    assert np.sum((dist >= 1.8) & (dist <= 2.7)) >= 4, dist
    assert np.sum((pos[:, 2] >= 1.8) & (pos[:, 2] <= 2.7)) >= 4, pos[:, 2]
    # lateral sign follows the box centre (x right of the principal point is positive)
    u = np.asarray(tok.center)[people, 0]
    assert np.all(np.sign(pos[:, 0]) == np.sign(u - KINECT[2]))
    # oracle: numpy mean of the back-projected valid pixels in each window
    ref = _oracle(depth, cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), det.boxes,
                  np.ones(n, bool), KINECT, 0.2) if n <= 8 else None
    if ref is not None:
        _check(Tokens(*(np.asarray(f)[:n] for f in tok)), ref, np.ones(n, bool),
               rtol=1e-9, atol=1e-9)
