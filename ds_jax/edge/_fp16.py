"""Float16 copies of exported models (the TensorRT provider's speed on a Jetson is FP16).

:func:`to_fp16` runs onnxconverter-common's float16 converter
(``onnxconverter_common.float16.convert_float_to_float16``, ``keep_io_types=True``: the
model still takes and returns float32 ``x``/``y``, so :class:`~ds_jax.edge.EdgeModel` and
the manifest contract are unchanged) with three repairs the ds_jax graphs need:

* unnamed nodes get names first (the converter names its casts after the node and
  otherwise makes duplicates, which onnxruntime refuses);
* ``Min``/``Max`` are converted too (the converter's default block list keeps them in
  float32 and then feeds them constants it already turned into float16);
* ``Cast`` nodes of the graph that cast *to* float32 now cast to float16 (the converter
  retypes their outputs but not their ``to`` attribute).

The manifest of the copy records ``precision: "float16"`` and keeps the float32 export's
probe (the values JAX computed), with tolerances widened to the stated bound
:data:`FP16_BOUND` times each output's range (its universe; for an unbounded output
``max(1, |y|)`` of the probe). The copy is checked at export on the probe (against JAX)
and on 20,000 seeded uniform rows over the input ranges (against the float32 model); one
output beyond the bound, or NaN (no rule fired) on one side only, and it is refused
(ValueError): the fuzzy engines whose FP16 error stays within the bound are exported, the
others stay float32. Measured errors against float32: docs/edge.md.

Needs ``onnx`` and ``onnxconverter-common`` (export side; the runtime needs neither).
"""

from __future__ import annotations

import math
import pathlib
import warnings

import numpy as np

from ._runtime import Manifest, manifest_path, read_manifest

N_DENSE = 20000  # rows of the export-time check
FP16_BOUND = 4e-3
"""The stated FP16 error bound: |y16 - y32| <= FP16_BOUND x (the output's range width)."""


def _converter():
    try:
        import onnx
        from onnxconverter_common import float16
    except ImportError as e:
        raise ImportError(f"to_fp16 needs {e.name!r}: pip install 'ds_jax[export]' (onnx, "
                          "onnxconverter-common)") from None
    return onnx, float16


def fp16_tolerance(manifest: Manifest, bound: float = FP16_BOUND) -> np.ndarray:
    """Per-output absolute FP16 tolerance: ``bound`` x the output's range width (or x
    ``max(1, |probe y|)`` for an unbounded output), never below the float32 probe's."""
    out = []
    y = (np.asarray(manifest.probe_y, float) if manifest.probe_y is not None
         else np.zeros((1, len(manifest.outputs))))
    for j, v in enumerate(manifest.outputs):
        if v.min is not None and v.max is not None and math.isfinite(v.max - v.min) \
                and v.max > v.min:
            width = v.max - v.min
        else:
            col = y[:, j][np.isfinite(y[:, j])]
            width = max(1.0, float(np.abs(col).max(initial=0.0)))
        base = 0.0 if manifest.probe_atol is None else manifest.probe_atol[j]
        out.append(max(base, bound * width))
    return np.asarray(out)


def convert_model(model):
    """The float16 ModelProto of a float32 ``model`` (float32 inputs and outputs kept)."""
    onnx, float16 = _converter()
    model = onnx.ModelProto.FromString(model.SerializeToString())  # a copy
    for i, n in enumerate(model.graph.node):
        if not n.name:
            n.name = f"{n.op_type}_{i}"
    ours = {n.name for n in model.graph.node}
    keep32 = [op for op in float16.DEFAULT_OP_BLOCK_LIST if op not in ("Min", "Max")]
    with warnings.catch_warnings():  # constants below 1e-7 become 1e-7: expected, per value
        warnings.simplefilter("ignore", UserWarning)
        m16 = float16.convert_float_to_float16(model, keep_io_types=True,
                                               op_block_list=keep32)
    for n in m16.graph.node:
        if n.op_type == "Cast" and n.name in ours:
            for a in n.attribute:
                if a.name == "to" and a.i == onnx.TensorProto.FLOAT:
                    a.i = onnx.TensorProto.FLOAT16
    onnx.checker.check_model(m16)
    return m16


def to_fp16(src, dst, *, bound: float = FP16_BOUND):
    """Writes a float16 copy of the ONNX model ``src`` to ``dst``.

    Args:
        src: a float32 ``.onnx`` file: a ds_jax edge model (its manifest beside it) or any
            model (e.g. the YOLO detector), which is converted without a manifest.
        dst: the float16 ``.onnx`` file (its manifest beside it for an edge model).
        bound: the FP16 error bound, a fraction of each output's range
            (:data:`FP16_BOUND`).

    Returns:
        ``(model_path, manifest_path)``; ``manifest_path`` is None without a manifest.

    Raises:
        FileNotFoundError: no ``src``. ValueError: ``src`` is float16 already, or the copy
        misses the bound on the manifest's probe (output, row and error named).

    Example:
        >>> to_fp16("confidence_mlp.onnx", "confidence_mlp_fp16.onnx")   # doctest: +SKIP
    """
    onnx, _ = _converter()
    src, dst = pathlib.Path(src), pathlib.Path(dst)
    if not src.is_file():
        raise FileNotFoundError(2, "no such ONNX model", str(src))
    if not (isinstance(bound, (int, float)) and 0 < bound < 1):
        raise ValueError(f"bound: expected a fraction of the output range in (0, 1), got "
                         f"{bound!r}")
    if src.resolve() == dst.resolve():
        raise ValueError("dst: must differ from src (the float32 model is the reference)")
    side = manifest_path(src)
    man = read_manifest(side) if side.exists() else None
    if man is not None and man.precision != "float32":
        raise ValueError(f"{src}: its manifest says precision {man.precision!r}; convert "
                         "the float32 model")
    try:
        model = onnx.load(str(src))
    except Exception as e:  # noqa: BLE001 - protobuf raises its own types
        raise ValueError(f"{src}: not a loadable ONNX model ({type(e).__name__}: {e})") \
            from None
    m16 = convert_model(model)
    if man is None:
        data = m16.SerializeToString()
        from ._runtime import _atomic_write_bytes

        _atomic_write_bytes(dst, data)
        return dst, None
    from ._export import save_model

    atol = fp16_tolerance(man, bound)
    _check(m16, model, man, atol, src)
    keep = [p for p in m16.metadata_props if p.key != "ds_jax_manifest"]
    del m16.metadata_props[:]
    m16.metadata_props.extend(keep)
    man16 = man.replace(precision="float16", name=man.name and f"{man.name}_fp16",
                        probe_atol=tuple(float(a) for a in atol),
                        extra={**dict(man.extra), "fp16_bound": float(bound),
                               "float32_model": src.name})
    return save_model(m16, dst, man16)


def _errors(y, want):
    """|y - want| with matching NaNs 0 and a NaN on one side only inf (a fired/not fired
    disagreement is never within a bound)."""
    err = np.where(np.isnan(want) & np.isnan(y), 0.0, np.abs(y - want))
    return np.where(np.isnan(err), np.inf, err)


def _check(m16, m32, man: Manifest, atol, src, n_dense: int = N_DENSE) -> None:
    """Refuses the copy unless it is within ``atol`` of the JAX values at the probe and of
    the float32 model on ``n_dense`` seeded uniform rows over the input ranges."""
    import onnxruntime as ort

    def run(model, x):
        sess = ort.InferenceSession(model.SerializeToString(),
                                    providers=["CPUExecutionProvider"])
        return sess.run([man.output_name], {man.input_name: x})[0].astype(float)

    checks = []
    if man.probe_x is not None:
        x = np.asarray(man.probe_x, np.float32)
        checks.append(("probe row", x, np.asarray(man.probe_y, float)))
    lo = np.array([np.nan if v.min is None else v.min for v in man.inputs], float)
    hi = np.array([np.nan if v.max is None else v.max for v in man.inputs], float)
    if np.all(np.isfinite(lo) & np.isfinite(hi)):
        x = np.random.default_rng(0).uniform(lo, hi, (n_dense, lo.size)).astype(np.float32)
        checks.append(("uniform row", x, run(m32, x)))
    for what, x, want in checks:
        err = _errors(run(m16, x), want)
        bad = err > atol[None, :]
        if bad.any():
            r, c = np.argwhere(bad)[0]
            raise ValueError(f"{src}: in float16 output {man.outputs[c].name!r} misses the "
                             f"bound {atol[c]:.3g} at {what} {r} (x = {x[r].tolist()}): "
                             f"error {err[r, c]:.3g} against float32; keep this model in "
                             "float32")


def export_fp16(out_dir, *, yolo=None, bound: float = FP16_BOUND, log=None) -> dict:
    """Adds float16 copies to an export folder (``ds-jax export --fp16``).

    For every model of ``out_dir/index.json`` (written by ``ds_jax.distil.export_models``)
    writes ``<name>_fp16.onnx`` and its manifest with :func:`to_fp16`, or records why the
    copy was refused (it missed ``bound``); with ``yolo`` (a detector ``.onnx``) also
    ``<stem>_fp16.onnx`` of it. Each index entry gains ``"precision": "float32"`` and
    ``"fp16"``: ``{"model_file", "manifest_file", "model_sha256"}`` or ``{"refused":
    reason}``; the detector is listed under ``"detectors"``. index.json is rewritten
    atomically.

    Returns:
        The updated index dict.
    """
    import json

    from .._util import atomic_text, output_lock

    out = pathlib.Path(out_dir)
    index_path = out / "index.json"
    if not index_path.is_file():
        raise FileNotFoundError(2, "no index.json (run the float32 export first)",
                                str(index_path))
    index = json.loads(index_path.read_text(encoding="utf-8"))
    with output_lock(out):
        for entry in index.get("models", []):
            src = out / entry["model_file"]
            dst = src.with_name(f"{src.stem}_fp16.onnx")
            entry["precision"] = "float32"
            try:
                p, m = to_fp16(src, dst, bound=bound)
            except ValueError as e:
                entry["fp16"] = {"refused": " ".join(str(e).split())}
                if log is not None:
                    log(f"  {dst.name}: refused (FP16 error beyond {bound:g} of the range)")
                continue
            entry["fp16"] = {"model_file": p.name, "manifest_file": m.name,
                             "model_sha256": read_manifest(m).model_sha256}
            if log is not None:
                log(f"  {p}")
        if yolo is not None:
            src = pathlib.Path(yolo)
            p, _ = to_fp16(src, out / f"{src.stem}_fp16.onnx", bound=bound)
            index["detectors"] = [{"name": src.stem, "source": str(src), "precision":
                                   "float16", "model_file": p.name}]
            if log is not None:
                log(f"  {p}")
        atomic_text(index_path, json.dumps(index, indent=2) + "\n")
    return index
