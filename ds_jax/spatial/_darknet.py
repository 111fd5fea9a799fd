"""Darknet ``.cfg`` + ``.weights`` -> ONNX (opset 13), for the thesis's detector (ch.5-6 YOLO).

The thesis ran YOLOv3-tiny / YOLOv2 / YOLOv3 under darknet on a Jetson Nano (ch.6 §III-B).
OpenCV 5 dropped its darknet importer, so this module rebuilds the network as an ONNX graph
that :class:`ds_jax.spatial.YoloDetector` (onnxruntime) runs.

Supported layers (everything in ``yolov3-tiny.cfg``, plus ``shortcut`` for ``yolov3.cfg``):

``[convolutional]``  ``filters, size, stride, pad`` (``pad=1`` -> padding ``size // 2``) or
                     ``padding``, ``groups``, ``batch_normalize``, ``activation`` in
                     ``leaky`` (slope 0.1), ``linear``, ``relu``, ``logistic``. Batch norm is
                     folded into the convolution exactly as darknet evaluates it at test
                     time: ``y = γ (x - μ) / (√σ² + 1e-6) + β`` (darknet adds ``.000001f`` to
                     the standard deviation, not to the variance).
``[maxpool]``        ``size, stride, padding`` (default ``size - 1``). Darknet pads
                     ``padding // 2`` before and the rest after, so the ``size=2 stride=1``
                     pool of yolov3-tiny pads one row/column at the bottom/right and keeps
                     13×13; padded cells never win the max (ONNX MaxPool ignores pads).
``[route]``          ``layers`` (negative = relative): one layer -> Identity, several ->
                     Concat on channels.
``[upsample]``       ``stride``: nearest neighbour, ``out[i] = in[i // stride]`` (Resize,
                     asymmetric coordinates, floor).
``[shortcut]``       ``from`` with linear activation: Add.
``[yolo]``           emits the previous layer's raw output as a graph output named
                     ``l<index of the yolo layer>`` (no decoding; decode with
                     :func:`ds_jax.spatial._detector.decode_darknet`).

Weights file: header ``major, minor, revision`` (int32) then ``seen`` (int64 when
``major*10 + minor >= 2`` and both < 1000, else int32), then float32 parameters layer by
layer. Per convolution with batch norm: biases (β), scales (γ), rolling mean, rolling
variance, then the kernel ``(filters, channels/groups, size, size)``; without batch norm:
biases, then the kernel. The file must hold exactly the floats the cfg needs.

This module imports ``onnx`` only inside :func:`darknet_to_onnx`, so :func:`parse_cfg` (also
used by the detector on the edge runtime) needs only numpy.
"""

from __future__ import annotations

import os
import pathlib

import numpy as np

BN_EPS = 1e-6  # darknet: (x - mean) / (sqrt(var) + .000001f)
LEAKY_SLOPE = 0.1  # darknet leaky activation
OPSET = 13
MAX_PARAMS = 500_000_000  # parameters of one network (YOLOv3: 62 million); more: ValueError
MAX_SIDE = 1 << 16  # pixels of any layer's height or width
_ACTIVATIONS = ("leaky", "linear", "relu", "logistic")


# ----------------------------------------------------------------------------- cfg parsing


def parse_cfg(cfg) -> list[tuple[str, dict[str, str]]]:
    """Parse a darknet cfg (a path or the text itself) into ``[(section, {key: value})]``.

    Comments start with ``#`` or ``;``; values stay strings (``"10,14,  23,27"``). The first
    section is normally ``net``. Raises ``ValueError`` for a missing file, a key outside any
    section, or a line that is neither ``[section]`` nor ``key=value``.
    """
    text = _read_text(cfg, "cfg")
    sections: list[tuple[str, dict[str, str]]] = []
    for lineno, raw in enumerate(text.splitlines(), 1):
        line = raw.split("#", 1)[0].split(";", 1)[0].strip()
        if not line:
            continue
        if line.startswith("["):
            if not line.endswith("]"):
                raise ValueError(f"cfg: line {lineno}: expected '[section]', got {raw!r}")
            sections.append((line[1:-1].strip().lower(), {}))
            continue
        if "=" not in line:
            raise ValueError(f"cfg: line {lineno}: expected 'key=value', got {raw!r}")
        if not sections:
            raise ValueError(f"cfg: line {lineno}: key before the first [section]: {raw!r}")
        key, value = line.split("=", 1)
        sections[-1][1][key.strip()] = value.strip()
    if not sections:
        raise ValueError("cfg: no [section] found")
    return sections


def _is_file(p: pathlib.Path) -> bool:
    try:
        return p.is_file()
    except (OSError, ValueError):  # a name too long for the OS, or with a NUL
        return False


def _read_text(cfg, name):
    if isinstance(cfg, os.PathLike) or (isinstance(cfg, str) and "\n" not in cfg
                                        and "[" not in cfg):
        p = pathlib.Path(cfg)
        if not _is_file(p):
            raise ValueError(f"{name}: file not found: {str(p)[:200]}")
        try:  # undecodable bytes become U+FFFD and then fail the syntax, not the decoder
            return p.read_bytes().decode("utf-8", errors="replace")
        except OSError as e:
            raise ValueError(f"{name}: {p} cannot be read ({e.strerror or e})") from None
    if isinstance(cfg, str):
        return cfg
    raise TypeError(f"{name}: expected a path or the cfg text, got {type(cfg).__name__}")


def _ints(s: str, what: str = "value") -> list[int]:
    try:
        return [int(v) for v in s.replace(" ", "").split(",") if v != ""]
    except ValueError:
        raise ValueError(f"cfg: {what}={s[:80]!r} is not a comma-separated list of "
                         "integers") from None


def _floats(s: str, what: str = "value") -> list[float]:
    try:
        out = [float(v) for v in s.replace(" ", "").split(",") if v != ""]
    except ValueError:
        out = None
    if out is None or not all(np.isfinite(out)):
        raise ValueError(f"cfg: {what}={s[:80]!r} is not a comma-separated list of finite "
                         "numbers")
    return out


def _opt_int(opts: dict, key: str, default: int, section: str, lo: int | None = None) -> int:
    """``int(opts[key])`` (or ``default``), a ValueError naming the section and key."""
    v = opts.get(key)
    if v is None:
        return default
    try:
        out = int(v)
    except ValueError:
        raise ValueError(f"cfg: [{section}] {key}={v[:80]!r} is not an integer") from None
    if lo is not None and out < lo:
        raise ValueError(f"cfg: [{section}] {key}={out}: expected an integer >= {lo}")
    return out


def _opt_float(opts: dict, key: str, default: float, section: str) -> float:
    v = opts.get(key)
    if v is None:
        return default
    try:
        out = float(v)
    except ValueError:
        out = float("nan")
    if not np.isfinite(out):
        raise ValueError(f"cfg: [{section}] {key}={v[:80]!r} is not a finite number")
    return out


def yolo_heads(sections) -> list[dict]:
    """The ``[yolo]`` sections in cfg order as ``{"mask", "anchors", "classes", "scale_x_y"}``.

    ``anchors`` is ``(num, 2)`` pixels of the network input (w, h); ``mask`` indexes it.
    """
    heads = []
    for name, opts in sections:
        if name != "yolo":
            continue
        a = _floats(opts.get("anchors", ""), "[yolo] anchors")
        if len(a) % 2 or any(v <= 0 for v in a):
            raise ValueError(f"cfg: [yolo] anchors: expected pairs of positive widths and "
                             f"heights, got {len(a)} numbers ({opts.get('anchors', '')[:80]!r})")
        anchors = np.asarray(a, float).reshape(-1, 2)
        mask = (_ints(opts["mask"], "[yolo] mask") if "mask" in opts
                else list(range(len(anchors))))
        if not mask or max(mask) >= len(anchors) or min(mask) < 0:
            raise ValueError(f"cfg: [yolo] mask {mask[:20]} does not index the "
                             f"{len(anchors)} anchors")
        heads.append({"mask": mask, "anchors": anchors,
                      "classes": _opt_int(opts, "classes", 20, "yolo", lo=1),
                      "scale_x_y": _opt_float(opts, "scale_x_y", 1.0, "yolo")})
    return heads


def net_size(sections) -> tuple[int, int, int]:
    """``(channels, height, width)`` of the network input from the ``[net]`` section."""
    if not sections or sections[0][0] not in ("net", "network"):
        raise ValueError(f"cfg: expected a [net] first section, got [{sections[0][0]}]")
    net, sec = sections[0][1], sections[0][0]
    return (_opt_int(net, "channels", 3, sec, lo=1), _opt_int(net, "height", 416, sec, lo=1),
            _opt_int(net, "width", 416, sec, lo=1))


# ---------------------------------------------------------------- the YOLOv3 architectures

YOLOV3_ANCHORS = "10,13, 16,30, 33,23, 30,61, 62,45, 59,119, 116,90, 156,198, 373,326"
TINY_ANCHORS = "10,14, 23,27, 37,58, 81,82, 135,169, 344,319"


def yolov3_cfg(tiny: bool = False, classes: int = 80, size: int = 416) -> str:
    """Darknet cfg text (inference sections only) of YOLOv3 or YOLOv3-tiny.

    From the published architectures (Redmon & Farhadi 2018, "YOLOv3: An Incremental
    Improvement", Table 1 and §2.3): YOLOv3 is Darknet-53 (a 3×3 stem, then five stride-2
    stages with 1, 2, 8, 8, 4 residual pairs 1×1 → 3×3) and three detection heads at
    strides 32, 16, 8 joined by 2× upsampling and concatenation with layers 61 and 36:
    107 layers, ``[yolo]`` at 82, 94, 106. YOLOv3-tiny is seven 3×3 convolutions with
    max-pooling and two heads (strides 32 and 16). Anchors are darknet's COCO anchors.
    With :func:`darknet_to_onnx` (``random_seed``) it gives networks of the exact cost of
    the thesis's detectors (ch.6 §III-B) when their weights are not at hand.
    """
    if not isinstance(classes, (int, np.integer)) or classes < 1:
        raise ValueError(f"classes: expected an int >= 1, got {classes!r}")
    if not isinstance(size, (int, np.integer)) or size < 32 or size % 32:
        raise ValueError(f"size: expected a multiple of 32 (>= 32), got {size!r}")
    out = [f"[net]\nwidth={size}\nheight={size}\nchannels=3\n"]

    def conv(filters, k, stride=1, linear=False):
        bn = "" if linear else "batch_normalize=1\n"
        act = "linear" if linear else "leaky"
        out.append(f"[convolutional]\n{bn}filters={filters}\nsize={k}\nstride={stride}\n"
                   f"pad=1\nactivation={act}\n")

    def yolo(mask, anchors, num):
        out.append(f"[yolo]\nmask={mask}\nanchors={anchors}\nclasses={classes}\n"
                   f"num={num}\n")

    det = 3 * (5 + classes)
    if tiny:
        for i, f in enumerate((16, 32, 64, 128, 256, 512)):
            conv(f, 3)
            out.append(f"[maxpool]\nsize=2\nstride={1 if i == 5 else 2}\n")
        conv(1024, 3)
        conv(256, 1)
        conv(512, 3)
        conv(det, 1, linear=True)
        yolo("3,4,5", TINY_ANCHORS, 6)
        out.append("[route]\nlayers=-4\n")
        conv(128, 1)
        out.append("[upsample]\nstride=2\n")
        out.append("[route]\nlayers=-1,8\n")
        conv(256, 3)
        conv(det, 1, linear=True)
        yolo("0,1,2", TINY_ANCHORS, 6)
        return "\n".join(out)
    conv(32, 3)
    for f, n in ((64, 1), (128, 2), (256, 8), (512, 8), (1024, 4)):
        conv(f, 3, 2)
        for _ in range(n):
            conv(f // 2, 1)
            conv(f, 3)
            out.append("[shortcut]\nfrom=-3\nactivation=linear\n")
    for f, mask, skip in ((512, "6,7,8", 61), (256, "3,4,5", 36), (128, "0,1,2", None)):
        for _ in range(3):
            conv(f, 1)
            conv(2 * f, 3)
        conv(det, 1, linear=True)
        yolo(mask, YOLOV3_ANCHORS, 9)
        if skip is not None:
            out.append("[route]\nlayers=-4\n")
            conv(f // 2, 1)
            out.append("[upsample]\nstride=2\n")
            out.append(f"[route]\nlayers=-1,{skip}\n")
    return "\n".join(out)


# ------------------------------------------------------------------------- weights reading


def read_weights(weights_path) -> tuple[tuple[int, int, int, int], np.ndarray]:
    """``((major, minor, revision, seen), params float32 (P,))`` of a darknet weights file.

    Raises:
        ValueError: no such file, a file shorter than the header, a size that is not a
        whole number of float32, or NaN / inf parameters (the index of the first named).
    """
    p = pathlib.Path(weights_path)
    if not _is_file(p):
        raise ValueError(f"weights_path: file not found: {str(p)[:200]}")
    try:
        raw = p.read_bytes()
    except OSError as e:
        raise ValueError(f"weights_path: {p} cannot be read ({e.strerror or e})") from None
    if len(raw) < 16:
        raise ValueError(f"weights_path: {p} is too short for a darknet header "
                         f"({len(raw)} bytes)")
    major, minor, revision = (int(v) for v in np.frombuffer(raw, "<i4", 3))
    if (major * 10 + minor) >= 2 and major < 1000 and minor < 1000:
        seen, off = int(np.frombuffer(raw, "<i8", 1, 12)[0]), 20
    else:
        seen, off = int(np.frombuffer(raw, "<i4", 1, 12)[0]), 16
    if (len(raw) - off) % 4:
        raise ValueError(f"weights_path: {p}: {len(raw) - off} parameter bytes is not a "
                         "whole number of float32")
    params = np.frombuffer(raw, "<f4", offset=off)
    bad = np.flatnonzero(~np.isfinite(params))
    if bad.size:
        raise ValueError(f"weights_path: {p}: {bad.size} parameter(s) are NaN or inf (the "
                         f"first is float {int(bad[0])} after the header)")
    return (major, minor, revision, seen), params


# ---------------------------------------------------------------------------- graph build


class _Reader:
    def __init__(self, params, path):
        self.params, self.pos, self.path = params, 0, path

    def take(self, n, role="", fan_in=1):
        del role, fan_in
        if self.pos + n > self.params.size:
            raise ValueError(f"weights_path: {self.path} ends after {self.params.size} floats;"
                             f" the cfg needs more (at least {self.pos + n})")
        out = self.params[self.pos:self.pos + n]
        self.pos += n
        return out


class _RandomReader:
    """Stands in for a weights file: He-normal kernels, zero biases and means, unit scales
    and variances (activations stay O(1) through deep nets; for timing only)."""

    def __init__(self, seed):
        self.rng = np.random.default_rng(seed)

    def take(self, n, role="", fan_in=1):
        if role == "kernel":
            return (self.rng.standard_normal(n) * np.sqrt(2.0 / fan_in)).astype(np.float32)
        return np.full(n, 1.0 if role in ("gamma", "var") else 0.0, np.float32)


def darknet_to_onnx(cfg_path, weights_path, out_path=None, *, input_name="images",
                    dynamic_batch=False, random_seed=None):
    """Build an ONNX model (opset 13) from a darknet cfg and weights; optionally save it.

    Args:
      cfg_path: darknet ``.cfg`` path (or its text).
      weights_path: darknet ``.weights`` path.
      out_path: where to write the ``.onnx`` (``None``: only return the model).
      input_name: graph input name; input ``float32 [1, C, H, W]``, RGB in 0..1.
      dynamic_batch: make the batch dimension symbolic (``"batch"``) instead of 1.
      random_seed: with ``weights_path=None``, random parameters from this seed instead
        of a weights file (He-normal kernels, identity batch norm): a network of the cfg's
        exact architecture and cost, for timing (e.g. YOLOv3, whose weights are not
        shipped anywhere this package can reach). Its detections mean nothing.

    Returns:
      the ``onnx.ModelProto`` (checked with ``onnx.checker.check_model(full_check=True)``);
      one output ``l<i>`` ``[1, num_mask*(5+classes), h, w]`` per ``[yolo]`` layer ``i``.

    Raises ``ValueError`` for missing files, unsupported layers or options, options that are
    not integers in range (a layer's output must keep 1..``MAX_SIDE`` pixels a side), more
    than ``MAX_PARAMS`` parameters, or a weights file whose size does not match the cfg.

    Example::

        model = darknet_to_onnx("yolov3-tiny.cfg", "yolov3-tiny.weights", "tiny.onnx")
    """
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    sections = parse_cfg(cfg_path)
    c_in, h_in, w_in = net_size(sections)
    if max(h_in, w_in) > MAX_SIDE:
        raise ValueError(f"cfg: [net] {w_in}x{h_in}: expected at most {MAX_SIDE} pixels a side")
    if weights_path is None:
        if random_seed is None:
            raise ValueError("weights_path: expected a darknet .weights path (or None with "
                             "random_seed for random parameters)")
        rd = _RandomReader(random_seed)
    else:
        if random_seed is not None:
            raise ValueError("random_seed: only with weights_path=None")
        rd = _Reader(read_weights(weights_path)[1], weights_path)

    nodes, inits, outputs = [], [], []
    names: list[str] = []  # output tensor of each layer
    shapes: list[tuple[int, int, int]] = []  # (C, H, W) of each layer
    cur, shape = input_name, (c_in, h_in, w_in)
    n_params = 0

    def layer_ref(i, k):
        j = k if k >= 0 else i + k
        if not 0 <= j < i:
            raise ValueError(f"cfg: layer {i} refers to layer {k} -> {j}, out of range")
        return j

    for i, (kind, o) in enumerate(sections[1:]):
        name = f"l{i}"
        where = f"layer {i} {kind}"
        if kind in ("convolutional", "conv"):
            n = _opt_int(o, "filters", 1, where, lo=1)
            size = _opt_int(o, "size", 1, where, lo=1)
            stride = _opt_int(o, "stride", 1, where, lo=1)
            groups = _opt_int(o, "groups", 1, where, lo=1)
            pad = (_opt_int(o, "padding", 0, where, lo=0) if "padding" in o
                   else (size // 2 if _opt_int(o, "pad", 0, where) else 0))
            bn = _opt_int(o, "batch_normalize", 0, where)
            act = o.get("activation", "logistic")
            if act not in _ACTIVATIONS:
                raise ValueError(f"cfg: layer {i} [convolutional]: activation {act!r} not "
                                 f"supported (expected one of {_ACTIVATIONS})")
            c = shape[0]
            if c % groups or n % groups:
                raise ValueError(f"cfg: layer {i}: groups={groups} does not divide "
                                 f"channels {c} / filters {n}")
            n_params += n * (4 if bn else 1) + n * (c // groups) * size * size
            if n_params > MAX_PARAMS:
                raise ValueError(f"cfg: layer {i}: the network needs more than {MAX_PARAMS} "
                                 "parameters (MAX_PARAMS); filters or size too large?")
            bias = rd.take(n, "bias").astype(np.float64)
            if bn:
                gamma = rd.take(n, "gamma").astype(np.float64)
                mean = rd.take(n, "mean").astype(np.float64)
                var = rd.take(n, "var").astype(np.float64)
            kern = rd.take(n * (c // groups) * size * size, "kernel",
                           (c // groups) * size * size).astype(np.float64)
            kern = kern.reshape(n, c // groups, size, size)
            if bn:  # fold: γ (conv - μ) / (√σ² + eps) + β
                s = gamma / (np.sqrt(var) + BN_EPS)
                kern = kern * s[:, None, None, None]
                bias = bias - mean * s
            wname, bname = f"{name}_W", f"{name}_B"
            inits += [numpy_helper.from_array(kern.astype(np.float32), wname),
                      numpy_helper.from_array(bias.astype(np.float32), bname)]
            conv_out = f"{name}_conv" if act != "linear" else name
            nodes.append(helper.make_node(
                "Conv", [cur, wname, bname], [conv_out], name=f"{name}_Conv",
                kernel_shape=[size, size], strides=[stride, stride], pads=[pad] * 4,
                group=groups))
            if act == "leaky":
                nodes.append(helper.make_node("LeakyRelu", [conv_out], [name],
                                              name=f"{name}_Leaky", alpha=LEAKY_SLOPE))
            elif act == "relu":
                nodes.append(helper.make_node("Relu", [conv_out], [name], name=f"{name}_Relu"))
            elif act == "logistic":
                nodes.append(helper.make_node("Sigmoid", [conv_out], [name],
                                              name=f"{name}_Sigmoid"))
            oh = (shape[1] + 2 * pad - size) // stride + 1
            ow = (shape[2] + 2 * pad - size) // stride + 1
            shape = (n, oh, ow)
        elif kind in ("maxpool", "max"):
            size = _opt_int(o, "size", 1, where, lo=1)
            stride = _opt_int(o, "stride", 1, where, lo=1)
            padding = _opt_int(o, "padding", size - 1, where, lo=0)
            before, after = padding // 2, padding - padding // 2
            nodes.append(helper.make_node(
                "MaxPool", [cur], [name], name=f"{name}_MaxPool", kernel_shape=[size, size],
                strides=[stride, stride], pads=[before, before, after, after]))
            oh = (shape[1] + padding - size) // stride + 1
            ow = (shape[2] + padding - size) // stride + 1
            shape = (shape[0], oh, ow)
        elif kind == "route":
            if _opt_int(o, "groups", 1, where) != 1:
                raise ValueError(f"cfg: layer {i} [route]: groups is not supported")
            if "layers" not in o:
                raise ValueError(f"cfg: layer {i} [route]: no layers=")
            refs = [layer_ref(i, k) for k in _ints(o["layers"], f"layer {i} [route] layers")]
            if not refs:
                raise ValueError(f"cfg: layer {i} [route]: layers= names no layer")
            hw = {shapes[j][1:] for j in refs}
            if len(hw) != 1:
                raise ValueError(f"cfg: layer {i} [route]: inputs have different sizes {hw}")
            if len(refs) == 1:
                nodes.append(helper.make_node("Identity", [names[refs[0]]], [name],
                                              name=f"{name}_Route"))
            else:
                nodes.append(helper.make_node("Concat", [names[j] for j in refs], [name],
                                              name=f"{name}_Route", axis=1))
            shape = (sum(shapes[j][0] for j in refs),) + shapes[refs[0]][1:]
        elif kind == "upsample":
            s = _opt_int(o, "stride", 2, where, lo=1)
            sname = f"{name}_scales"
            inits.append(numpy_helper.from_array(np.array([1, 1, s, s], np.float32), sname))
            nodes.append(helper.make_node(
                "Resize", [cur, "", sname], [name], name=f"{name}_Upsample", mode="nearest",
                coordinate_transformation_mode="asymmetric", nearest_mode="floor"))
            shape = (shape[0], shape[1] * s, shape[2] * s)
        elif kind == "shortcut":
            if o.get("activation", "linear") != "linear":
                raise ValueError(f"cfg: layer {i} [shortcut]: only linear activation")
            if "from" not in o:
                raise ValueError(f"cfg: layer {i} [shortcut]: no from=")
            j = layer_ref(i, _opt_int(o, "from", 0, where))
            if shapes[j] != shape:
                raise ValueError(f"cfg: layer {i} [shortcut]: shapes {shapes[j]} != {shape}")
            nodes.append(helper.make_node("Add", [cur, names[j]], [name], name=f"{name}_Add"))
        elif kind == "yolo":
            heads = yolo_heads([(kind, o)])[0]
            want = len(heads["mask"]) * (5 + heads["classes"])
            if shape[0] != want:
                raise ValueError(f"cfg: layer {i} [yolo]: input has {shape[0]} channels, "
                                 f"expected {len(heads['mask'])}*(5+{heads['classes']})={want}")
            nodes.append(helper.make_node("Identity", [cur], [name], name=f"{name}_Yolo"))
            outputs.append(helper.make_tensor_value_info(name, TensorProto.FLOAT,
                                                         [1 if not dynamic_batch else "batch",
                                                          *shape]))
        else:
            raise ValueError(f"cfg: layer {i} [{kind}] is not supported (supported: "
                             "convolutional, maxpool, route, upsample, shortcut, yolo)")
        if not all(1 <= v <= MAX_SIDE for v in shape[1:]):
            raise ValueError(f"cfg: layer {i} [{kind}]: output size {shape[1]}x{shape[2]} "
                             f"(expected 1..{MAX_SIDE} pixels a side)")
        names.append(name)
        shapes.append(shape)
        cur = name

    if isinstance(rd, _Reader) and rd.pos != rd.params.size:
        raise ValueError(f"weights_path: {weights_path} holds {rd.params.size} floats but the "
                         f"cfg uses {rd.pos}; wrong cfg for these weights?")
    if not outputs:
        raise ValueError("cfg: no [yolo] layer, nothing to output")

    batch = "batch" if dynamic_batch else 1
    graph = helper.make_graph(
        nodes, "darknet", [helper.make_tensor_value_info(input_name, TensorProto.FLOAT,
                                                         [batch, c_in, h_in, w_in])],
        outputs, initializer=inits)
    model = helper.make_model(graph, producer_name="ds_jax.darknet",
                              opset_imports=[helper.make_opsetid("", OPSET)])
    model.ir_version = 8
    onnx.checker.check_model(model, full_check=True)
    if out_path is not None:
        onnx.save(model, str(out_path))
    return model
