"""Videos of a DeepSpatial run: the camera image with the tokens beside a top view (Figs. 4-5).

numpy + OpenCV only (no JAX, no matplotlib), so it runs on the edge too.

:func:`top_view` draws one frame record (the JSON line of :func:`~._stream.run_sequence`)
from above, in the sensor frame (x forward = up in the picture, y left = left; metres):
the sensor at the bottom centre with its predicted positions, the collision circle of
``collision_distance`` (default 0.5 m, ch.6 Table II) around it, every token with a 3D
position as a dot (red when it alerts, orange when a collision is predicted but exempt by
the §IV rule 2, else green; grey when untracked), its velocity as an arrow (the distance
covered in 1 s) and its predicted positions at the horizons (1, 3, 5 s; ch.6 Fig. 4) joined
by a line; a 1 m grid. :func:`annotate` draws the boxes, class, id and speed on the RGB
image. :class:`VideoWriter` writes side-by-side frames to an ``.mp4`` with OpenCV's
``mp4v`` codec, or, when that codec cannot be opened, PNG frames into ``OUT_frames/``.
"""

from __future__ import annotations

import math
import os
import pathlib

import numpy as np

GREEN, ORANGE, RED, GREY = (60, 180, 60), (255, 150, 0), (230, 40, 40), (150, 150, 150)
BLUE, BLACK, WHITE = (40, 90, 230), (0, 0, 0), (255, 255, 255)


def _cv2():
    try:
        import cv2
    except ImportError as e:  # pragma: no cover - opencv-python-headless is a dependency
        raise ImportError("videos need OpenCV: pip install opencv-python-headless") from e
    return cv2


def _colour(tok):
    if tok.get("id") is None:
        return GREY
    col = tok.get("collision") or {}
    if tok.get("alert"):
        return RED
    if any(bool(v) for v in col.values()):
        return ORANGE
    return GREEN


def top_view(record: dict, size: int = 480, extent: float = 6.0,
             collision_distance: float = 0.5) -> np.ndarray:
    """RGB uint8 ``(size, size, 3)`` top view of one frame record (module docstring).

    ``extent``: metres shown ahead of the sensor (and ``extent / 2`` to each side).
    """
    cv2 = _cv2()
    if not (isinstance(size, (int, np.integer)) and size >= 64):
        raise ValueError(f"size: expected an integer >= 64 pixels, got {size!r}")
    if not (math.isfinite(extent) and extent > 0):
        raise ValueError(f"extent: expected metres > 0, got {extent!r}")
    img = np.full((size, size, 3), 255, np.uint8)
    scale = (size - 20) / extent  # px per metre
    ox, oy = size / 2, size - 10.0  # sensor position in the picture

    def px(x, y):  # sensor frame (x fwd, y left) -> picture (col, row)
        return round(ox - y * scale), round(oy - x * scale)

    for m in range(int(extent) + 1):  # 1 m grid
        cv2.line(img, px(m, -extent), px(m, extent), (230, 230, 230), 1)
    for m in range(-int(extent), int(extent) + 1):
        cv2.line(img, px(0, m), px(extent, m), (230, 230, 230), 1)
    cv2.circle(img, px(0, 0), max(1, round(collision_distance * scale)), (255, 200, 200),
               -1)
    cv2.circle(img, px(0, 0), 4, BLACK, -1)
    sensor = record.get("sensor") or {}
    prev = px(0, 0)
    for key in sorted((sensor.get("predictions") or {}), key=float):
        p = sensor["predictions"][key]
        if p is not None:
            q = px(p[0], p[1])
            cv2.line(img, prev, q, BLACK, 1)
            cv2.circle(img, q, 3, BLACK, 1)
            prev = q
    for tok in record.get("tokens", []):
        p = tok.get("position_sensor")
        if p is None:
            continue
        c = _colour(tok)
        q = px(p[0], p[1])
        v = tok.get("velocity")
        if v is not None:
            cv2.arrowedLine(img, q, px(p[0] + v[0], p[1] + v[1]), BLUE, 2, tipLength=0.25)
        prev = q
        for key in sorted((tok.get("predictions") or {}), key=float):
            f = tok["predictions"][key]
            if f is None:
                continue
            r = px(f[0], f[1])
            cv2.line(img, prev, r, c, 1)
            cv2.circle(img, r, 3, c, 1)
            prev = r
        cv2.circle(img, q, 5, c, -1)
        label = tok.get("class", "?") + ("" if tok.get("id") is None else f" {tok['id']}")
        cv2.putText(img, label, (q[0] + 6, q[1] - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.4, c, 1,
                    cv2.LINE_AA)
    t = record.get("time")
    head = f"frame {record.get('frame', '?')}" + ("" if t is None else f"  t = {t:.2f} s")
    if record.get("stop"):
        head += "  STOP"
    elif record.get("record"):
        head += "  RECORD"
    cv2.putText(img, head, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, BLACK, 1, cv2.LINE_AA)
    return img


def annotate(rgb, record: dict) -> np.ndarray:
    """A copy of the RGB uint8 image with the record's boxes, class, id and speed."""
    cv2 = _cv2()
    img = np.ascontiguousarray(np.asarray(rgb, np.uint8)).copy()
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"rgb: expected (H, W, 3) uint8, got shape {img.shape}")
    for tok in record.get("tokens", []):
        x0, y0, x1, y1 = (round(float(v)) for v in tok["box"])
        c = _colour(tok)
        cv2.rectangle(img, (x0, y0), (x1, y1), c, 2)
        label = tok.get("class", "?")
        if tok.get("id") is not None:
            label += f" {tok['id']}"
        if tok.get("speed") is not None:
            label += f" {tok['speed']:.2f} m/s"
        cv2.putText(img, label, (x0 + 2, max(12, y0 - 4)), cv2.FONT_HERSHEY_SIMPLEX, 0.45, c,
                    1, cv2.LINE_AA)
    return img


def compose(rgb, record: dict, top_size: int | None = None) -> np.ndarray:
    """The annotated image and its top view side by side, RGB uint8 ``(H, W + H, 3)`` (the
    top view drawn at ``max(64, H)`` px, then scaled to ``H x H``)."""
    left = annotate(rgb, record)
    h = left.shape[0]
    right = top_view(record, size=top_size or max(64, h))
    if right.shape[0] != h:
        cv2 = _cv2()
        right = cv2.resize(right, (h, h), interpolation=cv2.INTER_AREA)
    return np.concatenate([left, right], axis=1)


class VideoWriter:
    """Frames (RGB uint8, all the same size) -> ``path`` (``.mp4``, codec ``mp4v``).

    If OpenCV cannot open the codec, frames go to ``<path without suffix>_frames/`` as
    ``frame_000000.png``...; :attr:`kind` says which (``"video"`` or ``"frames"``) and
    :attr:`path` where. Use as a context manager or call :meth:`close`.
    """

    def __init__(self, path, fps: float = 10.0, *, codec: str = "mp4v",
                 force_frames: bool = False):
        if not (math.isfinite(fps) and fps > 0):
            raise ValueError(f"fps: expected frames per second > 0, got {fps!r}")
        if not (isinstance(codec, str) and len(codec) == 4):
            raise ValueError(f"codec: expected a FourCC of 4 characters, got {codec!r}")
        self.target = pathlib.Path(path)
        if not self.target.parent.is_dir():
            raise ValueError(f"path: folder {self.target.parent} does not exist")
        self.fps, self.codec, self.force_frames = float(fps), codec, bool(force_frames)
        self._writer = None
        self._size = None
        self.kind = None
        self.path = None
        self.n_frames = 0

    def _open(self, w, h):
        cv2 = _cv2()
        if not self.force_frames:
            wr = cv2.VideoWriter(str(self.target), cv2.VideoWriter_fourcc(*self.codec),
                                 self.fps, (w, h))
            if wr.isOpened():
                self._writer, self.kind, self.path = wr, "video", self.target
                return
            wr.release()
        folder = self.target.with_name(self.target.stem + "_frames")
        os.makedirs(folder, exist_ok=True)
        self.kind, self.path = "frames", folder

    def write(self, frame_rgb) -> None:
        cv2 = _cv2()
        f = np.asarray(frame_rgb)
        if f.dtype != np.uint8 or f.ndim != 3 or f.shape[2] != 3:
            raise ValueError(f"frame_rgb: expected (H, W, 3) uint8, got {f.dtype} {f.shape}")
        h, w = f.shape[:2]
        if self._size is None:
            self._size = (w, h)
            self._open(w, h)
        elif (w, h) != self._size:
            raise ValueError(f"frame_rgb: size {w}x{h} differs from the first frame's "
                             f"{self._size[0]}x{self._size[1]}")
        bgr = cv2.cvtColor(np.ascontiguousarray(f), cv2.COLOR_RGB2BGR)
        if self.kind == "video":
            self._writer.write(bgr)
        else:
            cv2.imwrite(str(self.path / f"frame_{self.n_frames:06d}.png"), bgr)
        self.n_frames += 1

    def close(self) -> None:
        if self._writer is not None:
            self._writer.release()
            self._writer = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def write_video(path, images, records, fps: float = 10.0, **kw) -> VideoWriter:
    """Side-by-side video (:func:`compose`) of ``images`` (RGB uint8) and their frame
    ``records``; returns the closed :class:`VideoWriter` (``kind``, ``path``, ``n_frames``).
    """
    with VideoWriter(path, fps, **kw) as vw:
        n = 0
        for img, rec in zip(images, records):
            vw.write(compose(img, rec))
            n += 1
    if n == 0:
        raise ValueError("images/records: no frames to write")
    return vw
