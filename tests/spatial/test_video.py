"""Videos and top views of a run (ds_jax.spatial._video).

Oracles: hand-placed tokens whose pixels in the top view follow from the documented
scale (sensor at the bottom centre, x forward up, y left to the left); OpenCV's own reader
for the written video; 3 tiny frames.
"""

from __future__ import annotations

import numpy as np
import pytest

from ds_jax.spatial import _video


def _record(frame, x=2.0, y=1.0, alert=False):
    return {"frame": frame, "time": 0.1 * frame, "record": alert, "stop": alert,
            "sensor": {"predictions": {"1": [0.2, 0.0, 0.0], "3": [0.6, 0.0, 0.0]}},
            "tokens": [{"class": "person", "id": 3, "box": [10, 8, 30, 40],
                        "position_sensor": [x, y, 0.1], "velocity": [0.0, -0.5, 0.0],
                        "speed": 0.5, "predictions": {"1": [x, y - 0.5, 0.1],
                                                      "3": [x, y - 1.5, 0.1]},
                        "collision": {"0": False, "1": alert}, "alert": alert},
                       {"class": "chair", "id": None, "box": [40, 20, 60, 44],
                        "position_sensor": None}]}


def test_top_view_places_tokens_in_the_sensor_frame():
    size, extent = 200, 6.0
    img = _video.top_view(_record(0, x=3.0, y=1.5), size=size, extent=extent)
    assert img.shape == (size, size, 3) and img.dtype == np.uint8
    scale = (size - 20) / extent
    col, row = round(size / 2 - 1.5 * scale), round(size - 10 - 3.0 * scale)
    assert tuple(img[row, col]) == _video.GREEN  # the token's dot, green: no collision
    red = _video.top_view(_record(0, x=3.0, y=1.5, alert=True), size=size, extent=extent)
    assert tuple(red[row, col]) == _video.RED
    # the collision circle (0.5 m) around the sensor, off the sensor's own dot
    r0, c0 = round(size - 10 - 0.35 * scale), round(size / 2 + 0.2 * scale)
    assert tuple(img[r0, c0]) == (255, 200, 200)
    with pytest.raises(ValueError, match="size"):
        _video.top_view(_record(0), size=10)


def test_video_of_three_tiny_frames(tmp_path):
    cv2 = pytest.importorskip("cv2")
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 256, (48, 64, 3)).astype(np.uint8) for _ in range(3)]
    recs = [_record(i, x=2.0 - 0.3 * i) for i in range(3)]
    vw = _video.write_video(tmp_path / "run.mp4", images, recs, fps=5.0)
    assert vw.n_frames == 3
    if vw.kind == "video":
        cap = cv2.VideoCapture(str(vw.path))
        n, shape = 0, None
        while True:
            ok, f = cap.read()
            if not ok:
                break
            n, shape = n + 1, f.shape
        cap.release()
        assert n == 3 and shape[:2] == (48, 64 + 48)  # image + top view H x H
    else:
        assert len(list(vw.path.glob("frame_*.png"))) == 3
    fr = _video.write_video(tmp_path / "f.mp4", images, recs, force_frames=True)
    files = sorted(fr.path.glob("frame_*.png"))
    assert fr.kind == "frames" and len(files) == 3
    back = cv2.cvtColor(cv2.imread(str(files[0])), cv2.COLOR_BGR2RGB)
    np.testing.assert_array_equal(back, _video.compose(images[0], recs[0]))
    with pytest.raises(ValueError, match="no frames"):
        _video.write_video(tmp_path / "e.mp4", [], [])
    with pytest.raises(ValueError, match="fps"):
        _video.VideoWriter(tmp_path / "x.mp4", fps=0)
    with pytest.raises(ValueError, match="folder"):
        _video.VideoWriter(tmp_path / "missing" / "x.mp4")
