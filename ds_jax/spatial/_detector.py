"""YOLO object detector on onnxruntime (thesis ch.5 §3.1, ch.6 §II-B.2: "class and probability").

numpy + onnxruntime only — no JAX — so the JAX-free edge runtime (Jetson) reuses this module.

Pre-processing: RGB ``uint8 (H, W, 3)`` -> float32 ``[1, 3, h, w]`` in 0..1 by a plain
bilinear resize to the network size (no letterbox), sampled the way darknet's
``resize_image`` samples (corner-aligned: output pixel ``c`` reads input ``c·(W-1)/(w-1)``).
:meth:`YoloDetector.preprocess` does it in one pass per channel with ``cv2.remap`` on
cached sample maps, written straight into the planar input tensor (``resize="cv2"``,
default; within 1e-5 of the numpy reference :func:`resize_bilinear`, ``resize="numpy"``,
which it falls back to when OpenCV is missing).

Session options (:class:`YoloDetector`): intra-op threads (default: the usable cores),
inter-op threads 1, sequential execution, graph optimisation ``ORT_ENABLE_ALL`` and
``session.intra_op.allow_spinning`` (default off: spinning worker threads would compete
with the rest of the per-frame pipeline for the cores after each run).

Output layouts (``layout=``):

``"darknet"``  raw YOLOv2/v3/v4 heads, one output per ``[yolo]`` layer, each
               ``[1, A·(5+C), h, w]`` with channel ``a·(5+C) + k`` holding, for anchor ``a``,
               ``k = 0..3`` (tx, ty, tw, th), ``k = 4`` objectness logit and ``k = 5..``
               the C class logits. Decoded as darknet does (``forward_yolo_layer`` /
               ``get_yolo_box``)::

                   bx = (σ(tx)·s - (s-1)/2 + cx) / w      by = (σ(ty)·s - (s-1)/2 + cy) / h
                   bw = anchor_w · exp(tw) / net_w        bh = anchor_h · exp(th) / net_h
                   score_c = σ(obj) · σ(class_c)

               (``s`` = ``scale_x_y``, 1 for YOLOv3). Anchors/masks come from the cfg's
               ``[yolo]`` sections (matched to outputs in order) or default to yolov3-tiny's
               ``10,14 23,27 37,58 81,82 135,169 344,319`` with the finer grid taking the
               smaller anchors (masks 0,1,2 for 26×26, 3,4,5 for 13×13).
``"yolov5"``   one output ``[1, N, 5+C]``: ``cx, cy, w, h`` already decoded in pixels of the
               network input, objectness and class *probabilities* (sigmoid applied, as
               YOLOv5/v7 exports write them); ``score_c = obj · cls_c``.
``"yolov8"``   one output ``[1, 4+C, N]`` (YOLOv8/v11 exports): ``cx, cy, w, h`` in network
               pixels and C class probabilities, no objectness; ``score_c = cls_c``.

Selection: a candidate keeps its best class (one label per box), is kept when
``score > conf_threshold`` (darknet also drops ``obj <= conf_threshold`` first, and so do we
for the layouts with objectness), then class-wise greedy NMS suppresses a box whose IoU with a
higher-scoring box of the same class exceeds ``nms_threshold`` (darknet ``do_nms_sort``).
Boxes are scaled back to the original image (NMS on the unclipped boxes, as darknet) and then
clipped to ``[0, W] × [0, H]``.
"""

from __future__ import annotations

import os
import pathlib
from typing import NamedTuple

import numpy as np

from .._util import usable_cpus
from ._darknet import net_size, parse_cfg, yolo_heads

LAYOUTS = ("darknet", "yolov5", "yolov8")
DEFAULT_ANCHORS = np.array([[10, 14], [23, 27], [37, 58], [81, 82], [135, 169], [344, 319]],
                           float)  # yolov3-tiny.cfg, pixels of the 416×416 input
DEFAULT_MASKS = ((0, 1, 2), (3, 4, 5))  # finest grid first
PROVIDER_PREFERENCE = ("TensorrtExecutionProvider", "CUDAExecutionProvider",
                       "CPUExecutionProvider")
COCO_NAMES_FILE = pathlib.Path(__file__).with_name("coco.names")


class Detections(NamedTuple):
    """Detections of one image, sorted by decreasing score."""

    boxes: np.ndarray  # (K, 4) float32 x0, y0, x1, y1 [pixels of the original image]
    scores: np.ndarray  # (K,) float32 in (conf_threshold, 1]
    classes: np.ndarray  # (K,) int64 class index
    names: list  # (K,) str class name of each detection


def empty_detections() -> Detections:
    return Detections(np.zeros((0, 4), np.float32), np.zeros(0, np.float32),
                      np.zeros(0, np.int64), [])


def load_names(names=None, n_classes: int | None = None) -> list[str]:
    """Class names from a list, a ``.names`` file (one per line) or, for ``None``, the COCO-80
    list shipped with ds_jax (``n_classes`` must then be 80 or ``None``)."""
    if names is None:
        if n_classes not in (None, 80):
            return [f"class_{i}" for i in range(n_classes)]
        names = COCO_NAMES_FILE
    if isinstance(names, (str, os.PathLike)):
        p = pathlib.Path(names)
        if not p.is_file():
            raise ValueError(f"names: file not found: {p}")
        out = [ln.strip() for ln in p.read_text().splitlines() if ln.strip()]
    else:
        out = [str(n) for n in names]
    if n_classes is not None and len(out) != n_classes:
        raise ValueError(f"names: expected {n_classes} class names, got {len(out)}")
    return out


# ------------------------------------------------------------------------------ numerics


def sigmoid(x):
    """Logistic function, overflow-free for large |x| (float32 in, float32 out)."""
    x = np.asarray(x)
    e = np.exp(-np.abs(x))
    return np.where(x >= 0, 1.0 / (1.0 + e), e / (1.0 + e)).astype(x.dtype, copy=False)


def resize_bilinear(image: np.ndarray, out_h: int, out_w: int) -> np.ndarray:
    """Darknet-style (corner-aligned) bilinear resize of ``(H, W, C)`` -> float32 ``(h, w, C)``.

    Output pixel ``(r, c)`` samples the input at ``(r·(H-1)/(h-1), c·(W-1)/(w-1))``.
    """
    img = np.asarray(image, np.float32)
    h_in, w_in = img.shape[:2]

    def axis(n_in, n_out):
        if n_in == 1 or n_out == 1:
            return np.zeros(n_out, np.int64), np.zeros(n_out, np.float32)
        s = np.arange(n_out, dtype=np.float64) * ((n_in - 1) / (n_out - 1))
        i0 = np.minimum(np.floor(s).astype(np.int64), n_in - 2)
        return i0, (s - i0).astype(np.float32)

    iy, dy = axis(h_in, out_h)
    ix, dx = axis(w_in, out_w)
    iy1 = np.minimum(iy + 1, h_in - 1)
    ix1 = np.minimum(ix + 1, w_in - 1)
    rows = img[iy] * (1 - dy)[:, None, None] + img[iy1] * dy[:, None, None]  # (h, W, C)
    return rows[:, ix] * (1 - dx)[None, :, None] + rows[:, ix1] * dx[None, :, None]


def decode_darknet(head, anchors, net_hw, scale_x_y: float = 1.0):
    """Decode one raw darknet YOLO head (see the module docstring).

    Args:
      head: ``(A·(5+C), h, w)`` or ``(1, A·(5+C), h, w)`` raw output.
      anchors: ``(A, 2)`` anchor (w, h) of this head in pixels of the network input.
      net_hw: ``(net_h, net_w)`` network input size in pixels.
      scale_x_y: darknet ``scale_x_y`` (1.0 for YOLOv3).

    Returns:
      ``boxes (N, 4)`` cx, cy, w, h normalised to 0..1 of the network input,
      ``obj (N,)`` objectness probability, ``cls (N, C)`` class probabilities, with
      ``N = A·h·w`` ordered anchor-major, then row, then column.
    """
    head = np.asarray(head, np.float32)
    if head.ndim == 4:
        if head.shape[0] != 1:
            raise ValueError(f"head: expected batch 1, got shape {head.shape}")
        head = head[0]
    anchors = np.asarray(anchors, np.float32).reshape(-1, 2)
    n_a = anchors.shape[0]
    ch, gh, gw = head.shape
    if ch % n_a or ch // n_a < 6:
        raise ValueError(f"head: {ch} channels is not {n_a} anchors × (5 + classes)")
    t = head.reshape(n_a, ch // n_a, gh, gw)
    gy, gx = np.meshgrid(np.arange(gh, dtype=np.float32), np.arange(gw, dtype=np.float32),
                         indexing="ij")
    s = np.float32(scale_x_y)
    bx = (sigmoid(t[:, 0]) * s - (s - 1) / 2 + gx[None]) / gw
    by = (sigmoid(t[:, 1]) * s - (s - 1) / 2 + gy[None]) / gh
    bw = anchors[:, 0, None, None] * np.exp(t[:, 2]) / np.float32(net_hw[1])
    bh = anchors[:, 1, None, None] * np.exp(t[:, 3]) / np.float32(net_hw[0])
    boxes = np.stack([bx, by, bw, bh], axis=-1).reshape(-1, 4)
    obj = sigmoid(t[:, 4]).reshape(-1)
    cls = sigmoid(t[:, 5:]).transpose(0, 2, 3, 1).reshape(-1, ch // n_a - 5)
    return boxes, obj, cls


def iou_one_to_many(box, boxes):
    """IoU of ``box (4,)`` with ``boxes (N, 4)`` (x0, y0, x1, y1; 0 where the union is 0)."""
    ix0 = np.maximum(box[0], boxes[:, 0])
    iy0 = np.maximum(box[1], boxes[:, 1])
    ix1 = np.minimum(box[2], boxes[:, 2])
    iy1 = np.minimum(box[3], boxes[:, 3])
    inter = np.clip(ix1 - ix0, 0, None) * np.clip(iy1 - iy0, 0, None)
    area = lambda b: np.clip(b[..., 2] - b[..., 0], 0, None) * np.clip(b[..., 3] - b[..., 1],
                                                                         0, None)
    union = area(box) + area(boxes) - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1), 0.0)


def nms(boxes, scores, iou_threshold: float, classes=None) -> np.ndarray:
    """Greedy (class-wise when ``classes`` is given) non-maximum suppression.

    Boxes are visited by decreasing score (ties: lower index first); a box is dropped when
    its IoU with an already kept box of the same class is ``> iou_threshold``.

    Args:
      boxes: ``(N, 4)`` x0, y0, x1, y1.  scores: ``(N,)``.  classes: ``(N,)`` ints or None.

    Returns:
      int64 indices of the kept boxes, by decreasing score.
    """
    boxes = np.asarray(boxes, np.float64).reshape(-1, 4)
    scores = np.asarray(scores, np.float64).reshape(-1)
    if scores.shape[0] != boxes.shape[0]:
        raise ValueError(f"scores: expected shape ({boxes.shape[0]},), got {scores.shape}")
    cls = (np.zeros(len(scores), np.int64) if classes is None
           else np.asarray(classes).reshape(-1))
    if cls.shape[0] != boxes.shape[0]:
        raise ValueError(f"classes: expected shape ({boxes.shape[0]},), got {cls.shape}")
    order = np.argsort(-scores, kind="stable")
    alive = np.ones(len(order), bool)
    keep = []
    for pos, i in enumerate(order):  # greedy NMS is sequential; vectorised per kept box
        if not alive[pos]:
            continue
        keep.append(i)
        rest = order[pos + 1:]
        sup = (iou_one_to_many(boxes[i], boxes[rest]) > iou_threshold) & (cls[rest] == cls[i])
        alive[pos + 1:] &= ~sup
    return np.asarray(keep, np.int64)


# ------------------------------------------------------------------------------ detector


class YoloDetector:
    """A YOLO-family ONNX model run by onnxruntime; ``detect(image)`` -> :class:`Detections`.

    Args:
      model_path: ``.onnx`` file (e.g. ``yolov3-tiny.onnx`` or the output of
        :func:`ds_jax.spatial.darknet_to_onnx`).
      cfg: darknet cfg (path or text) giving anchors, masks, classes and, if the model's
        input size is dynamic, the network size (``[net] width/height``). Darknet layout only.
      names: class names (list or ``.names`` path); default the shipped COCO-80 names.
      conf_threshold: keep boxes whose score (and objectness) is ``> conf_threshold``.
      nms_threshold: IoU above which a lower-scoring box of the same class is suppressed.
      providers: onnxruntime execution providers; default: the available ones among
        TensorRT -> CUDA -> CPU, in that order.
      layout: ``"darknet"`` | ``"yolov5"`` | ``"yolov8"`` (module docstring).
      input_size: ``(h, w)`` network input when the model's is dynamic and no cfg says it.
      threads: onnxruntime intra-op threads (default: the usable cores,
        ``len(os.sched_getaffinity(0))``).
      inter_op_threads: onnxruntime inter-op threads (default 1; sequential execution).
      spinning: ``session.intra_op.allow_spinning`` (default False: worker threads sleep
        between runs instead of spinning; True is onnxruntime's own default).
      optimization: graph optimisation level ``"all"`` (default, ``ORT_ENABLE_ALL``),
        ``"extended"``, ``"basic"`` or ``"none"``.
      resize: ``"cv2"`` (default; one ``cv2.remap`` pass per channel) or ``"numpy"``.

    Raises ``ValueError`` naming the file when the model is missing or onnxruntime cannot
    load it, and for inconsistent options.

    Example::

        det = YoloDetector("yolov3-tiny.onnx")
        d = det.detect(rgb)            # rgb: uint8 (480, 640, 3)
        d.boxes, d.scores, d.names
    """

    def __init__(self, model_path, *, cfg=None, names=None, conf_threshold: float = 0.25,
                 nms_threshold: float = 0.45, providers=None, layout: str = "darknet",
                 input_size=None, threads: int | None = None, inter_op_threads: int = 1,
                 spinning: bool = False, optimization: str = "all", resize: str = "cv2"):
        import onnxruntime as ort

        if layout not in LAYOUTS:
            raise ValueError(f"layout: expected one of {LAYOUTS}, got {layout!r}")
        _check_fraction("conf_threshold", conf_threshold, upper_ok=False)
        _check_fraction("nms_threshold", nms_threshold, upper_ok=True)
        if cfg is not None and layout != "darknet":
            raise ValueError("cfg: only used by layout='darknet'")
        self.model_path = pathlib.Path(model_path)
        self.layout = layout
        self.conf_threshold = float(conf_threshold)
        self.nms_threshold = float(nms_threshold)
        if not self.model_path.is_file():
            raise ValueError(f"model_path: ONNX model file not found: {self.model_path}")
        if providers is None:
            avail = ort.get_available_providers()
            providers = [p for p in PROVIDER_PREFERENCE if p in avail] or avail
        levels = {"all": ort.GraphOptimizationLevel.ORT_ENABLE_ALL,
                  "extended": ort.GraphOptimizationLevel.ORT_ENABLE_EXTENDED,
                  "basic": ort.GraphOptimizationLevel.ORT_ENABLE_BASIC,
                  "none": ort.GraphOptimizationLevel.ORT_DISABLE_ALL}
        if optimization not in levels:
            raise ValueError(f"optimization: expected one of {tuple(levels)}, got "
                             f"{optimization!r}")
        if resize not in ("cv2", "numpy"):
            raise ValueError(f"resize: expected 'cv2' or 'numpy', got {resize!r}")
        if threads is None:
            threads = usable_cpus()
        for name, v in (("threads", threads), ("inter_op_threads", inter_op_threads)):
            if not (isinstance(v, (int, np.integer)) and not isinstance(v, bool) and v >= 1):
                raise ValueError(f"{name}: expected an integer >= 1, got {v!r}")
        if not isinstance(spinning, (bool, np.bool_)):
            raise TypeError(f"spinning: expected a bool, got {type(spinning).__name__}")
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = int(threads)
        opts.inter_op_num_threads = int(inter_op_threads)
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        opts.graph_optimization_level = levels[optimization]
        opts.add_session_config_entry("session.intra_op.allow_spinning",
                                      "1" if spinning else "0")
        self.session_options = {"threads": int(threads),
                                "inter_op_threads": int(inter_op_threads),
                                "spinning": bool(spinning), "optimization": optimization}
        if resize == "cv2":
            try:
                import cv2  # noqa: F401
            except ImportError:
                resize = "numpy"
        self.resize = resize
        self._maps = {}
        try:
            self.session = ort.InferenceSession(str(self.model_path), sess_options=opts,
                                                providers=list(providers))
        except Exception as e:  # onnxruntime raises its own (InvalidProtobuf, Fail, ...)
            raise ValueError(f"model_path: onnxruntime could not load {self.model_path}: "
                             f"{type(e).__name__}: {e}") from e
        inputs = self.session.get_inputs()
        if len(inputs) != 1:
            raise ValueError(f"model_path: {self.model_path} has {len(inputs)} inputs, "
                             "expected 1 image input")
        self.input_name = inputs[0].name
        self.output_names = [o.name for o in self.session.get_outputs()]

        sections = parse_cfg(cfg) if cfg is not None else None
        shp = inputs[0].shape
        if len(shp) != 4 or (isinstance(shp[1], int) and shp[1] != 3):
            raise ValueError(f"model_path: input {self.input_name} has shape {shp}, expected "
                             "[1, 3, h, w]")
        if input_size is not None:
            net_hw = tuple(int(v) for v in input_size)
            if len(net_hw) != 2 or min(net_hw) < 1:
                raise ValueError(f"input_size: expected (h, w) positive, got {input_size!r}")
        elif isinstance(shp[2], int) and isinstance(shp[3], int):
            net_hw = (shp[2], shp[3])
        elif sections is not None:
            net_hw = net_size(sections)[1:]
        else:
            raise ValueError(f"input_size: model {self.model_path} has a dynamic input size "
                             f"{shp}; pass input_size=(h, w) or a cfg")
        self.net_hw = net_hw

        if layout == "darknet":
            if sections is not None:
                heads = yolo_heads(sections)
                if len(heads) != len(self.output_names):
                    raise ValueError(f"cfg: {len(heads)} [yolo] sections but the model has "
                                     f"{len(self.output_names)} outputs")
                for k, (head, out) in enumerate(zip(heads, self.session.get_outputs())):
                    ch = out.shape[1] if len(out.shape) == 4 else None
                    if isinstance(ch, int):  # dynamic: checked on the first output
                        _check_head_channels(k, head, out.name, ch)
                self._heads = heads  # matched to outputs in order
            elif len(self.output_names) != len(DEFAULT_MASKS):
                raise ValueError(f"cfg: model has {len(self.output_names)} outputs; the "
                                 "default anchors are yolov3-tiny's (2 heads) — pass the cfg")
            else:
                self._heads = None  # default masks assigned by grid size at run time
        elif len(self.output_names) != 1:
            raise ValueError(f"layout: {layout!r} expects one output, the model has "
                             f"{len(self.output_names)}")
        else:
            self._heads = None
        n_classes = self._static_class_count()
        self._names_arg = names
        self.names = load_names(names, n_classes)

    def _static_class_count(self):
        """Class count from the cfg or the model's static output shapes (None if dynamic)."""
        if self._heads is not None:
            return self._heads[0]["classes"]
        shp = self.session.get_outputs()[0].shape
        if self.layout == "darknet":
            ch = shp[1] if len(shp) == 4 else None
            return ch // len(DEFAULT_MASKS[0]) - 5 if isinstance(ch, int) else None
        if len(shp) == 3:
            dim, extra = (shp[2], 5) if self.layout == "yolov5" else (shp[1], 4)
            return dim - extra if isinstance(dim, int) else None
        return None

    # ------------------------------------------------------------------ pipeline stages

    def preprocess(self, image_rgb) -> np.ndarray:
        """``uint8 (H, W, 3)`` RGB -> float32 ``[1, 3, net_h, net_w]`` in 0..1."""
        img = _check_image(image_rgb)
        if self.resize == "numpy":
            x = resize_bilinear(img, *self.net_hw) * np.float32(1.0 / 255.0)
            return np.ascontiguousarray(x.transpose(2, 0, 1)[None])
        import cv2

        h_in, w_in = img.shape[:2]
        h, w = self.net_hw
        maps = self._maps.get((h_in, w_in))
        if maps is None:  # corner-aligned sample coordinates, as resize_bilinear
            sx = np.arange(w) * ((w_in - 1) / (w - 1)) if w > 1 else np.zeros(w)
            sy = np.arange(h) * ((h_in - 1) / (h - 1)) if h > 1 else np.zeros(h)
            mx = np.ascontiguousarray(np.broadcast_to(sx.astype(np.float32)[None], (h, w)))
            my = np.ascontiguousarray(np.broadcast_to(sy.astype(np.float32)[:, None], (h, w)))
            maps = self._maps[(h_in, w_in)] = (mx, my)
        f = img.transpose(2, 0, 1).astype(np.float32)  # planar (3, H, W), one copy
        out = np.empty((1, 3, h, w), np.float32)
        for c in range(3):
            cv2.remap(f[c], maps[0], maps[1], cv2.INTER_LINEAR, dst=out[0, c],
                      borderMode=cv2.BORDER_REPLICATE)
        out *= np.float32(1.0 / 255.0)
        return out

    def raw(self, image_rgb) -> list[np.ndarray]:
        """The model's raw outputs for one image (list in output order)."""
        return self.session.run(self.output_names, {self.input_name: self.preprocess(image_rgb)})

    def candidates(self, outputs):
        """Decode raw outputs to ``boxes (N, 4)`` cx, cy, w, h normalised, ``obj (N,)`` (or
        None) and ``cls (N, C)`` probabilities."""
        if self.layout == "darknet":
            return self._decode_heads(outputs)
        out = np.asarray(outputs[0], np.float32)
        if out.ndim != 3 or out.shape[0] != 1:
            raise ValueError(f"model output: expected [1, ...] 3-D for layout "
                             f"{self.layout!r}, got {out.shape}")
        if self.layout == "yolov5":
            p = out[0]  # (N, 5 + C)
            if p.shape[1] < 6:
                raise ValueError(f"model output: yolov5 layout needs [1, N, 5+C], got {out.shape}")
            obj, cls = p[:, 4], p[:, 5:]
        else:
            p = out[0].T  # (N, 4 + C)
            if p.shape[1] < 5:
                raise ValueError(f"model output: yolov8 layout needs [1, 4+C, N], got {out.shape}")
            obj, cls = None, p[:, 4:]
        nh, nw = self.net_hw
        boxes = p[:, :4] / np.array([nw, nh, nw, nh], np.float32)
        return boxes, obj, cls

    def _decode_heads(self, outputs):
        if self._heads is None:  # defaults: finer grid -> smaller anchors
            order = np.argsort([-np.asarray(o).shape[-1] for o in outputs], kind="stable")
            specs = [None] * len(outputs)
            for rank, k in enumerate(order):
                specs[k] = (DEFAULT_ANCHORS[list(DEFAULT_MASKS[rank])], 1.0)
        else:
            for k, (head, o) in enumerate(zip(self._heads, outputs)):
                shp = np.shape(o)
                _check_head_channels(k, head, self.output_names[k],
                                     shp[-3] if len(shp) >= 3 else -1)
            specs = [(h["anchors"][h["mask"]], h["scale_x_y"]) for h in self._heads]
        parts = [decode_darknet(o, a, self.net_hw, s) for o, (a, s) in zip(outputs, specs)]
        n_cls = {p[2].shape[1] for p in parts}
        if len(n_cls) != 1:
            raise ValueError(f"model output: heads disagree on the class count {n_cls}")
        return (np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]),
                np.concatenate([p[2] for p in parts]))

    def select(self, boxes, obj, cls, image_hw) -> Detections:
        """Threshold, class-wise NMS and scaling of decoded candidates to the image."""
        names = self._names_for(cls.shape[1])
        thr = self.conf_threshold
        keep = np.ones(len(boxes), bool) if obj is None else obj > thr
        boxes, cls = boxes[keep], cls[keep]
        score_c = cls if obj is None else obj[keep][:, None] * cls
        best = np.argmax(score_c, axis=1)
        score = score_c[np.arange(len(best)), best]
        keep = score > thr
        boxes, best, score = boxes[keep], best[keep], score[keep]
        if len(score) == 0:
            return empty_detections()
        h, w = image_hw
        xyxy = np.stack([(boxes[:, 0] - boxes[:, 2] / 2) * w, (boxes[:, 1] - boxes[:, 3] / 2) * h,
                         (boxes[:, 0] + boxes[:, 2] / 2) * w, (boxes[:, 1] + boxes[:, 3] / 2) * h],
                        axis=1)
        k = nms(xyxy, score, self.nms_threshold, best)  # on unclipped boxes, as darknet
        xyxy = np.clip(xyxy[k], 0, np.array([w, h, w, h], np.float32))
        return Detections(xyxy.astype(np.float32), score[k].astype(np.float32),
                          best[k].astype(np.int64), [names[c] for c in best[k]])

    def _names_for(self, n_classes):
        if len(self.names) == n_classes:
            return self.names
        if self._names_arg is None:
            return load_names(None, n_classes)
        raise ValueError(f"names: {len(self.names)} names given but the model outputs "
                         f"{n_classes} classes")

    def detect(self, image_rgb) -> Detections:
        """Detect objects in one RGB ``uint8 (H, W, 3)`` image (see :class:`Detections`)."""
        img = _check_image(image_rgb)
        outs = self.raw(img)
        return self.select(*self.candidates(outs), img.shape[:2])

    __call__ = detect


def _check_head_channels(k: int, head: dict, name: str, channels: int) -> None:
    """Raises ValueError unless a model output has the channels its cfg ``[yolo]`` head
    implies: ``len(mask) * (5 + classes)``, naming both numbers."""
    a, c = len(head["mask"]), head["classes"]
    want = a * (5 + c)
    if channels == want:
        return
    implied = (f" ({channels // a - 5} classes with {a} anchors)"
               if channels > 0 and channels % a == 0 and channels // a > 5 else "")
    raise ValueError(f"cfg: [yolo] head {k} has classes={c} and {a} anchors, i.e. "
                     f"{a}*(5+{c}) = {want} channels, but the model's output {name!r} has "
                     f"{channels} channels{implied}: the cfg does not belong to this model")


def _check_fraction(name, v, upper_ok):
    ok = isinstance(v, (int, float, np.floating)) and not isinstance(v, bool)
    ok = ok and 0.0 <= float(v) <= 1.0 and (upper_ok or float(v) < 1.0)
    if not ok:
        raise ValueError(f"{name}: expected a number in [0, 1{']' if upper_ok else ')'}, got "
                         f"{v!r}")


def _check_image(image):
    if not isinstance(image, np.ndarray):
        raise TypeError(f"image_rgb: expected a numpy uint8 array (H, W, 3), got "
                        f"{type(image).__name__}")
    if image.dtype != np.uint8:
        raise TypeError(f"image_rgb: expected dtype uint8 (RGB 0..255), got {image.dtype}")
    if image.ndim != 3 or image.shape[2] != 3 or image.shape[0] < 1 or image.shape[1] < 1:
        raise ValueError(f"image_rgb: expected shape (H, W, 3) RGB, got {image.shape}")
    return image
