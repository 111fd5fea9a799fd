"""The edge path ("on-device path for the Jetson"): ONNX export and a JAX-free runtime.

Importing this package loads only the runtime (numpy + onnxruntime + the standard
library), so on the robot::

    from ds_jax.edge import EdgeModel
    m = EdgeModel("leader_position.onnx")      # TensorRT -> CUDA -> CPU, verified
    y = m.run(x)                               # x (N, n_inputs) -> y (N, n_outputs)
    m.provider, m.attempts                     # what runs, and what was tried

On the workstation (needs jax and the ``onnx`` package; imported on first use)::

    from ds_jax import edge
    from ds_jax.fuzzy import thesis
    edge.export_engine(thesis.load("leader_position"), "leader_position.onnx")
    edge.export_mlp(params, "confidence.onnx", manifest={"inputs": ["p", "n", "d", "r"],
                                                         "outputs": ["confidence"]})

DeepSpatial's per-frame pipeline (YOLO detector, tokens, tracking, prediction) in numpy +
onnxruntime: ``edge.SpatialPipeline(intrinsics, "yolov3-tiny.onnx").frame(rgb, depth, t)``
(``ds_jax.edge._spatial``; no jax).

Each model ``name.onnx`` gets a manifest ``name.manifest.json`` beside it (see
:class:`Manifest`). ``edge.to_fp16(src, dst)`` writes a float16 copy of a model (float32
``x``/``y`` kept; needs ``onnxconverter-common``), its manifest recording the precision.

The robot's command line is ``python -m ds_jax.edge`` (``ds_jax/edge/__main__.py``); the
edge-only distribution ``ds_jax_edge`` (``packaging/ds_jax_edge``) ships this runtime for
Python >= 3.8 with numpy and onnxruntime as its only dependencies (docs/edge.md).
"""

from ._runtime import (
    MANIFEST_FORMAT,
    MANIFEST_VERSION,
    PREFERRED_PROVIDERS,
    Attempt,
    EdgeModel,
    IOVariable,
    Manifest,
    make_manifest,
    manifest_path,
    read_manifest,
    write_manifest,
)

_LAZY = {
    "export_mlp": ("._export", "export_mlp"),
    "onnx_summary": ("._export", "onnx_summary"),
    "OPSET": ("._export", "OPSET"),
    "export_engine": ("._fuzzy_onnx", "export_engine"),
    "engine_manifest": ("._fuzzy_onnx", "engine_manifest"),
    "exportable": ("._fuzzy_onnx", "exportable"),
    "SUPPORTED_TERMS": ("._fuzzy_onnx", "SUPPORTED_TERMS"),
    "SUPPORTED_DEFUZZIFIERS": ("._fuzzy_onnx", "SUPPORTED_DEFUZZIFIERS"),
    # DeepSpatial per-frame pipeline, numpy + onnxruntime (no jax; loaded on first use)
    "SpatialPipeline": ("._spatial", "SpatialPipeline"),
    "run_folder": ("._replay", "run_folder"),
    "ReplaySummary": ("._replay", "ReplaySummary"),
    "tum_frames": ("._files", "tum_frames"),
    "read_png": ("._png", "read_png"),
    "to_fp16": ("._fp16", "to_fp16"),
    "export_fp16": ("._fp16", "export_fp16"),
    "FP16_BOUND": ("._fp16", "FP16_BOUND"),
    "spatial_tokens": ("._spatial", "tokens"),
    "SpatialTracker": ("._spatial", "Tracker"),
    "spatial_predict": ("._spatial", "predict"),
}


def __getattr__(name):
    # exporters need jax and onnx: import them only when asked for
    if name in _LAZY:
        import importlib

        mod, attr = _LAZY[name]
        try:
            value = getattr(importlib.import_module(mod, __name__), attr)
        except ModuleNotFoundError as e:  # the edge-only install has no exporters
            raise ImportError(f"ds_jax.edge.{name} needs {e.name!r}, which this install "
                              "lacks: the exporters need the full ds_jax (pip install "
                              "ds_jax, with jax and onnx); the edge-only ds_jax_edge has "
                              "the runtime") from e
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + list(_LAZY))


__all__ = [
    "FP16_BOUND",
    "MANIFEST_FORMAT",
    "MANIFEST_VERSION",
    "OPSET",
    "PREFERRED_PROVIDERS",
    "SUPPORTED_DEFUZZIFIERS",
    "SUPPORTED_TERMS",
    "Attempt",
    "EdgeModel",
    "IOVariable",
    "Manifest",
    "ReplaySummary",
    "SpatialPipeline",
    "SpatialTracker",
    "engine_manifest",
    "export_engine",
    "export_fp16",
    "export_mlp",
    "exportable",
    "make_manifest",
    "manifest_path",
    "onnx_summary",
    "read_manifest",
    "read_png",
    "run_folder",
    "spatial_predict",
    "spatial_tokens",
    "to_fp16",
    "tum_frames",
    "write_manifest",
]
