"""The JAX-free runtime of the edge path: numpy + onnxruntime + the standard library.

This module must import nothing else (no jax, no onnx, no other ds_jax subpackage), so a
Jetson with only ``numpy`` and ``onnxruntime`` (or ``onnxruntime-gpu``) runs the
exported confidence net and fuzzy controllers.

A model is an ONNX file with one float32 input ``x`` (N, n_in) and one float32 output
``y`` (N, n_out), plus a JSON manifest beside it (``conf.onnx`` -> ``conf.manifest.json``)
that names the columns, gives their ranges and units, the ds_jax version that wrote it,
the model's SHA-256 and a probe (inputs and the outputs the exporter computed for them).

:class:`EdgeModel` picks the execution provider: TensorRT, then CUDA, then CPU among
those this onnxruntime build offers. Each candidate is created on its own, checked to
be the provider actually running (onnxruntime silently falls back to CPU when a GPU
provider cannot start), and verified with a real inference on the probe (or a zero
input); the first candidate that passes is used and every attempt is recorded.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import math
import pathlib
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .._util import atomic_write

try:
    import onnxruntime as ort
except ImportError:  # the exporter works without it; EdgeModel says what to install
    ort = None

log = logging.getLogger("ds_jax.edge")

MANIFEST_FORMAT = "ds_jax.edge.manifest"
MANIFEST_VERSION = 1
MANIFEST_SUFFIX = ".manifest.json"
KINDS = ("mlp", "fuzzy", "model")
PREFERRED_PROVIDERS = ("TensorrtExecutionProvider", "CUDAExecutionProvider",
                       "CPUExecutionProvider")
"""Default provider order: TensorRT, CUDA, CPU (those present in the onnxruntime build)."""
NAN_POLICIES = ("raise", "propagate")
PRECISIONS = ("float32", "float16")
RANGE_POLICIES = ("ignore", "clip", "raise")


def _version() -> str:
    try:
        from .. import __version__  # ds_jax/__init__.py imports nothing heavy

        return __version__
    except Exception:  # noqa: BLE001 - a vendored copy of this file has no package
        return "unknown"


# ---------------------------------------------------------------------------- manifest


@dataclasses.dataclass(frozen=True)
class IOVariable:
    """One column of a model's input or output.

    Attributes:
        name: column name (e.g. the fuzzy variable's name).
        min, max: the range (the fuzzy variable's universe); None when unbounded.
        unit: physical unit, free text ("m", "deg", "m/s"); "" when unknown.
        description: free text.
    """

    name: str
    min: float | None = None
    max: float | None = None
    unit: str = ""
    description: str = ""

    def to_dict(self) -> dict:
        return {"name": self.name, "min": _num_out(self.min), "max": _num_out(self.max),
                "unit": self.unit, "description": self.description}


def _num_out(v):
    if v is None:
        return None
    v = float(v)
    if math.isnan(v):
        raise ValueError("a range bound cannot be NaN")
    return v if math.isfinite(v) else ("inf" if v > 0 else "-inf")


def _num_in(v, what):
    if v is None:
        return None
    if v in ("inf", "-inf"):
        return float(v)
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ValueError(  # noqa: TRY004 - malformed file content, not a caller's type
            f"{what} must be a number, 'inf', '-inf' or null, got {v!r}")
    v = float(v)
    if math.isnan(v):
        raise ValueError(f"{what} must not be NaN")
    return v


def _variable(item, what, ranges, units) -> IOVariable:
    if isinstance(item, IOVariable):
        var = item
    elif isinstance(item, str):
        var = IOVariable(item)
    elif isinstance(item, Mapping):
        unknown = set(item) - {"name", "min", "max", "unit", "description"}
        if unknown or "name" not in item:
            raise ValueError(f"{what}: a variable needs 'name' and may have min, max, unit, "
                             f"description; got keys {sorted(item)}")
        var = IOVariable(str(item["name"]), _num_in(item.get("min"), f"{what}.min"),
                         _num_in(item.get("max"), f"{what}.max"), str(item.get("unit") or ""),
                         str(item.get("description") or ""))
    else:
        raise TypeError(f"{what} entries must be names, dicts or IOVariable, got "
                        f"{type(item).__name__}")
    if not var.name:
        raise ValueError(f"{what}: variable names must be non-empty")
    if ranges and var.name in ranges:
        lo, hi = ranges[var.name]
        var = dataclasses.replace(var, min=_num_in(lo, f"range of {var.name}"),
                                  max=_num_in(hi, f"range of {var.name}"))
    if units and var.name in units:
        var = dataclasses.replace(var, unit=str(units[var.name]))
    if var.min is not None and var.max is not None and var.min > var.max:
        raise ValueError(f"{what} {var.name!r}: min {var.min} > max {var.max}")
    return var


@dataclasses.dataclass(frozen=True)
class Manifest:
    """What a runtime needs to know about an exported model (JSON beside the model).

    Attributes:
        inputs, outputs: the columns of ``x`` and ``y``.
        kind: ``"mlp"``, ``"fuzzy"`` or ``"model"``.
        name, description: free text.
        input_name, output_name: the ONNX graph's tensor names.
        dtype: ``"float32"``, the type of ``x`` and ``y``.
        precision: ``"float32"`` or ``"float16"``: the arithmetic inside the model
            (an FP16 model keeps float32 ``x``/``y``; see :func:`ds_jax.edge.to_fp16`).
        opset: the ONNX opset of the model.
        model_file: the model's file name (relative to the manifest).
        model_sha256: hex digest of the model file ("" = not checked).
        probe_x, probe_y: inputs (k, n_in) and the exporter's outputs (k, n_out) for them
            (None = no probe; NaN outputs are encoded as null).
        probe_atol: per-output absolute tolerance of the probe check.
        ds_jax_version: the version that wrote the model.
        extra: any JSON-serialisable mapping.
    """

    inputs: tuple[IOVariable, ...]
    outputs: tuple[IOVariable, ...]
    kind: str = "model"
    name: str = ""
    description: str = ""
    input_name: str = "x"
    output_name: str = "y"
    dtype: str = "float32"
    precision: str = "float32"
    opset: int = 17
    model_file: str = ""
    model_sha256: str = ""
    probe_x: tuple | None = None
    probe_y: tuple | None = None
    probe_atol: tuple | None = None
    ds_jax_version: str = dataclasses.field(default_factory=_version)
    extra: Mapping[str, Any] = dataclasses.field(default_factory=dict)

    @property
    def input_names(self) -> tuple[str, ...]:
        return tuple(v.name for v in self.inputs)

    @property
    def output_names(self) -> tuple[str, ...]:
        return tuple(v.name for v in self.outputs)

    def replace(self, **changes) -> Manifest:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        probe = None
        if self.probe_x is not None:
            probe = {"x": [[_num_out(v) for v in row] for row in self.probe_x],
                     "y": [[None if v is None or math.isnan(v) else _num_out(v) for v in row]
                           for row in self.probe_y],
                     "atol": [float(a) for a in self.probe_atol]}
        return {"format": MANIFEST_FORMAT, "version": MANIFEST_VERSION, "kind": self.kind,
                "name": self.name, "description": self.description,
                "input_name": self.input_name, "output_name": self.output_name,
                "dtype": self.dtype, "precision": self.precision, "opset": int(self.opset), "model_file": self.model_file,
                "model_sha256": self.model_sha256,
                "inputs": [v.to_dict() for v in self.inputs],
                "outputs": [v.to_dict() for v in self.outputs], "probe": probe,
                "ds_jax_version": self.ds_jax_version, "extra": dict(self.extra)}

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, allow_nan=False)

    @classmethod
    def from_dict(cls, d, where: str = "manifest") -> Manifest:
        """Validates and builds a manifest from its JSON dict (ValueError naming the field)."""
        if not isinstance(d, Mapping):
            raise ValueError(  # noqa: TRY004 - malformed file content
                f"{where}: expected a JSON object, got {type(d).__name__}")
        if d.get("format") != MANIFEST_FORMAT:
            raise ValueError(f"{where}: not a ds_jax edge manifest (format "
                             f"{d.get('format')!r}, expected {MANIFEST_FORMAT!r})")
        ver = d.get("version")
        if not isinstance(ver, int) or isinstance(ver, bool) or ver < 1:
            raise ValueError(f"{where}: invalid manifest version {ver!r}")
        if ver > MANIFEST_VERSION:
            raise ValueError(f"{where}: manifest version {ver} is newer than this runtime "
                             f"reads (<= {MANIFEST_VERSION}); update ds_jax")
        try:
            inputs = tuple(_variable(v, f"{where}: inputs", None, None) for v in d["inputs"])
            outputs = tuple(_variable(v, f"{where}: outputs", None, None)
                            for v in d["outputs"])
        except (KeyError, TypeError) as e:
            raise ValueError(f"{where}: bad or missing inputs/outputs ({e})") from None
        kind = d.get("kind", "model")
        if kind not in KINDS:
            raise ValueError(f"{where}: kind must be one of {KINDS}, got {kind!r}")
        probe = d.get("probe")
        px = py = pa = None
        if probe is not None:
            try:
                px = tuple(tuple(_num_in(v, "probe.x") for v in row) for row in probe["x"])
                py = tuple(tuple(math.nan if v is None else _num_in(v, "probe.y") for v in row)
                           for row in probe["y"])
                pa = tuple(float(a) for a in probe["atol"])
            except (KeyError, TypeError, ValueError) as e:
                raise ValueError(f"{where}: malformed probe ({e})") from None
            if (any(len(r) != len(inputs) for r in px) or len(py) != len(px)
                    or any(len(r) != len(outputs) for r in py) or len(pa) != len(outputs)):
                raise ValueError(f"{where}: probe shapes disagree with the inputs/outputs")
        precision = d.get("precision", "float32")
        if precision not in PRECISIONS:
            raise ValueError(f"{where}: precision must be one of {PRECISIONS}, got "
                             f"{precision!r}")
        extra = d.get("extra") or {}
        if not isinstance(extra, Mapping):
            raise ValueError(f"{where}: extra must be an object")  # noqa: TRY004
        return cls(inputs=inputs, outputs=outputs, kind=kind, name=str(d.get("name", "")),
                   description=str(d.get("description", "")),
                   input_name=str(d.get("input_name", "x")),
                   output_name=str(d.get("output_name", "y")),
                   dtype=str(d.get("dtype", "float32")), precision=precision, opset=int(d.get("opset", 17)),
                   model_file=str(d.get("model_file", "")),
                   model_sha256=str(d.get("model_sha256", "")), probe_x=px, probe_y=py,
                   probe_atol=pa, ds_jax_version=str(d.get("ds_jax_version", "unknown")),
                   extra=dict(extra))


def make_manifest(inputs: Sequence, outputs: Sequence, *, ranges: Mapping | None = None,
                  units: Mapping | None = None, kind: str = "model", name: str = "",
                  description: str = "", extra: Mapping | None = None) -> Manifest:
    """Builds a :class:`Manifest`.

    Args:
        inputs, outputs: column names, ``{"name", "min", "max", "unit", "description"}``
            dicts or :class:`IOVariable` s, in column order.
        ranges: optional ``name -> (min, max)`` overriding the entries' ranges.
        units: optional ``name -> unit``.
        kind: ``"mlp"``, ``"fuzzy"`` or ``"model"``.
        name, description: free text.
        extra: JSON-serialisable mapping stored as is.

    Example:
        >>> m = make_manifest(["p", "n", "d", "r"], ["confidence"], units={"d": "m"})
        >>> m.input_names
        ('p', 'n', 'd', 'r')
    """
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    for what, seq in (("inputs", inputs), ("outputs", outputs)):
        if isinstance(seq, (str, bytes)) or not isinstance(seq, Sequence) or not seq:
            raise ValueError(f"{what} must be a non-empty sequence of names or variables, "
                             f"got {seq!r}")
    ins = tuple(_variable(v, "inputs", ranges, units) for v in inputs)
    outs = tuple(_variable(v, "outputs", ranges, units) for v in outputs)
    for what, vs in (("inputs", ins), ("outputs", outs)):
        names = [v.name for v in vs]
        if len(set(names)) != len(names):
            raise ValueError(f"{what} names must be unique, got {names}")
    known = {v.name for v in ins + outs}
    for what, m in (("ranges", ranges), ("units", units)):
        bad = sorted(set(m or {}) - known)
        if bad:
            raise ValueError(f"{what} name unknown variables {bad}; variables are "
                             f"{sorted(known)}")
    extra = dict(extra or {})
    try:
        json.dumps(extra, allow_nan=False)
    except (TypeError, ValueError) as e:
        raise TypeError(f"extra must be JSON-serialisable: {e}") from None
    return Manifest(ins, outs, kind=kind, name=str(name), description=str(description),
                    extra=extra)


def manifest_path(model_path) -> pathlib.Path:
    """Where the manifest of ``model_path`` lives: ``conf.onnx`` -> ``conf.manifest.json``."""
    p = pathlib.Path(model_path)
    return p.with_name(p.stem + MANIFEST_SUFFIX)


def _atomic_write_bytes(path, data: bytes) -> None:
    atomic_write(path, lambda fh: fh.write(data))


def write_manifest(path, manifest: Manifest | Mapping) -> pathlib.Path:
    """Writes ``manifest`` (a :class:`Manifest` or its dict) as JSON to ``path`` atomically."""
    if isinstance(manifest, Mapping):
        manifest = Manifest.from_dict(manifest)
    if not isinstance(manifest, Manifest):
        raise TypeError(f"manifest must be a Manifest or a dict, got {type(manifest).__name__}")
    _atomic_write_bytes(path, (manifest.to_json() + "\n").encode("utf-8"))
    return pathlib.Path(path)


def read_manifest(path) -> Manifest:
    """Reads and validates a manifest JSON file (ValueError naming the problem)."""
    path = pathlib.Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise FileNotFoundError(f"no manifest at {str(path)!r}") from None
    except UnicodeDecodeError as e:
        raise ValueError(f"{str(path)!r} is not a ds_jax edge manifest (not UTF-8 text: "
                         f"{e})") from None
    try:
        d = json.loads(text)
    except json.JSONDecodeError as e:
        raise ValueError(f"{str(path)!r} is not a ds_jax edge manifest (invalid JSON: "
                         f"{e})") from None
    return Manifest.from_dict(d, where=repr(str(path)))


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


# ----------------------------------------------------------------------------- runtime


def _normalise_providers(providers) -> list[tuple[str, dict]]:
    if providers is None:
        return [(p, {}) for p in PREFERRED_PROVIDERS]
    if isinstance(providers, str):
        providers = [providers]
    out = []
    for p in providers:
        if isinstance(p, str):
            out.append((p, {}))
        elif (isinstance(p, (tuple, list)) and len(p) == 2 and isinstance(p[0], str)
              and isinstance(p[1], Mapping)):
            out.append((p[0], dict(p[1])))
        else:
            raise TypeError("providers must be names or (name, options) pairs, got "
                            f"{p!r}")
    if not out:
        raise ValueError("providers must not be empty (None = TensorRT, CUDA, CPU)")
    return out


def _require_ort():
    if ort is None:
        raise ImportError("ds_jax.edge.EdgeModel needs onnxruntime: pip install onnxruntime "
                          "(onnxruntime-gpu, or NVIDIA's Jetson wheel, for CUDA/TensorRT)")
    return ort


@dataclasses.dataclass(frozen=True)
class Attempt:
    """One provider tried by :class:`EdgeModel`: ``ok`` and why not."""

    provider: str
    ok: bool
    reason: str = ""


class EdgeModel:
    """An exported ds_jax model on onnxruntime, with verified provider selection.

    Args:
        path: the ``.onnx`` file.
        providers: None for TensorRT -> CUDA -> CPU (those available); else names or
            ``(name, options)`` pairs in the order to try, e.g.
            ``[("TensorrtExecutionProvider", {"trt_engine_cache_enable": True,
            "trt_engine_cache_path": "/data/trt"}), "CPUExecutionProvider"]``.
        manifest: ``"auto"`` reads ``manifest_path(path)`` when it exists, else the copy
            embedded in the model; a path reads that file; a :class:`Manifest` is used
            as is; None uses none (generic column names, no range checks).
        session_options: an ``onnxruntime.SessionOptions`` (default: onnxruntime's).

    Attributes:
        provider: the execution provider that runs the model.
        attempts: tuple of :class:`Attempt`, in the order tried.
        manifest: the :class:`Manifest` or None.
        n_inputs, n_outputs: column counts.

    Raises:
        FileNotFoundError: no model file.
        ValueError: the file is not a loadable ONNX model of the ds_jax contract, or does
            not match its manifest.
        RuntimeError: every provider failed the verification (the attempts are listed).

    Example:
        >>> m = EdgeModel("confidence.onnx")                       # doctest: +SKIP
        >>> m.provider, m.run([[0.2, 1.5, 0.3, 5.0]])              # doctest: +SKIP
    """

    def __init__(self, path, providers=None, *, manifest="auto", session_options=None):
        rt = _require_ort()
        self.path = pathlib.Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"no model file at {str(self.path)!r}")
        data = self.path.read_bytes()
        if not data:
            raise ValueError(f"{str(self.path)!r} is empty (truncated copy?)")
        self._embedded_ok = isinstance(manifest, str) and manifest == "auto"
        self.manifest = self._manifest(manifest, data)
        if self.manifest is not None and self.manifest.model_sha256:
            got = sha256_bytes(data)
            if got != self.manifest.model_sha256:
                raise ValueError(
                    f"{str(self.path)!r} does not match its manifest: sha256 {got[:16]}... "
                    f"!= {self.manifest.model_sha256[:16]}... (truncated or modified model, "
                    "or the manifest of another model)")
        available = list(rt.get_available_providers())
        candidates = _normalise_providers(providers)
        attempts: list[Attempt] = []
        session = None
        load_errors = 0
        for name, opts in candidates:
            if name not in available:
                attempts.append(Attempt(name, False, "not available in this onnxruntime "
                                        f"build (available: {available})"))
                continue
            try:
                sess = rt.InferenceSession(data, sess_options=session_options,
                                           providers=[(name, opts)])
            except Exception as e:  # noqa: BLE001 - onnxruntime raises its own types
                load_errors += 1
                attempts.append(Attempt(name, False, f"session creation failed: "
                                        f"{type(e).__name__}: {e}"))
                log.warning("ds_jax.edge: %s failed to create a session (%s); trying the "
                            "next provider", name, e)
                continue
            active = list(sess.get_providers())
            if not active or active[0] != name:
                attempts.append(Attempt(name, False, f"not active after session creation "
                                        f"(the session runs {active})"))
                log.warning("ds_jax.edge: %s is not active (session runs %s)", name, active)
                continue
            self._check_contract(sess)
            reason = self._verify(sess)
            if reason:
                attempts.append(Attempt(name, False, f"verification failed: {reason}"))
                log.warning("ds_jax.edge: %s failed verification (%s)", name, reason)
                continue
            attempts.append(Attempt(name, True, "verified"))
            session = sess
            break
        self.attempts = tuple(attempts)
        if session is None:
            lines = "; ".join(f"{a.provider}: {a.reason}" for a in attempts)
            tried = [a for a in attempts if not a.reason.startswith("not available")]
            if tried and load_errors == len(tried):
                raise ValueError(f"cannot load {str(self.path)!r} as an ONNX model "
                                 f"(truncated, corrupt or not ONNX?): {lines}")
            raise RuntimeError(f"no execution provider could run {str(self.path)!r}: {lines}")
        self._session = session
        self.provider = self.attempts[-1].provider
        self.active_providers = tuple(session.get_providers())

    # -------------------------------------------------------------------- internals

    def _manifest(self, manifest, data):
        if manifest is None:
            return None
        if isinstance(manifest, Manifest):
            return manifest
        if isinstance(manifest, Mapping):
            return Manifest.from_dict(manifest)
        if isinstance(manifest, str) and manifest == "auto":
            side = manifest_path(self.path)
            if side.exists():
                return read_manifest(side)
            return None  # the embedded copy is read once a session exists
        return read_manifest(manifest)

    def _check_contract(self, sess) -> None:
        ins, outs = sess.get_inputs(), sess.get_outputs()
        where = f"{str(self.path)!r}"
        if len(ins) != 1 or len(outs) != 1:
            raise ValueError(f"{where} is not a ds_jax edge model: it has {len(ins)} inputs "
                             f"and {len(outs)} outputs (expected one float32 'x' (N, n_in) "
                             "and one 'y' (N, n_out))")
        i, o = ins[0], outs[0]
        for what, t in (("input", i), ("output", o)):
            if t.type != "tensor(float)" or len(t.shape) != 2 or not isinstance(t.shape[1], int):
                raise ValueError(f"{where} is not a ds_jax edge model: its {what} {t.name!r} "
                                 f"is {t.type}{t.shape}, expected tensor(float)[N, n]")
        if self.manifest is None and self._embedded_ok:
            meta = sess.get_modelmeta().custom_metadata_map
            if "ds_jax_manifest" in meta:
                try:
                    self.manifest = Manifest.from_dict(json.loads(meta["ds_jax_manifest"]),
                                                       where=f"{where} (embedded manifest)")
                except json.JSONDecodeError as e:
                    raise ValueError(f"{where}: embedded manifest is not JSON ({e})") from None
        self.input_name, self.output_name = i.name, o.name
        self.n_inputs, self.n_outputs = int(i.shape[1]), int(o.shape[1])
        m = self.manifest
        if m is not None:
            if (m.input_name, m.output_name) != (i.name, o.name):
                raise ValueError(f"{where}: manifest names tensors {m.input_name!r} -> "
                                 f"{m.output_name!r}, the model has {i.name!r} -> {o.name!r}")
            if (len(m.inputs), len(m.outputs)) != (self.n_inputs, self.n_outputs):
                raise ValueError(f"{where}: manifest has {len(m.inputs)} inputs and "
                                 f"{len(m.outputs)} outputs, the model "
                                 f"{self.n_inputs} and {self.n_outputs}")

    def _verify(self, sess) -> str:
        """'' when ``sess`` computes the probe (or a zero input) correctly, else why not."""
        m = self.manifest
        if m is not None and m.probe_x is not None:
            x = np.asarray(m.probe_x, np.float32)
            want = np.asarray(m.probe_y, np.float64)
            atol = np.asarray(m.probe_atol, np.float64)
        else:
            x, want, atol = np.zeros((1, self.n_inputs), np.float32), None, None
        try:
            (y,) = sess.run([self.output_name], {self.input_name: x})
        except Exception as e:  # noqa: BLE001
            return f"test inference raised {type(e).__name__}: {e}"
        y = np.asarray(y)
        if y.shape != (x.shape[0], self.n_outputs) or y.dtype != np.float32:
            return f"test inference gave {y.dtype}{list(y.shape)}, expected float32" \
                   f"{[x.shape[0], self.n_outputs]}"
        if want is not None:
            both_nan = np.isnan(want) & np.isnan(y)
            err = np.where(both_nan, 0.0, np.abs(y.astype(np.float64) - want))
            err = np.where(np.isnan(err), np.inf, err)
            bad = err > atol[None, :]
            if bad.any():
                r, c = np.argwhere(bad)[0]
                return (f"probe output {c} of row {r} is {y[r, c]!r}, the exporter computed "
                        f"{want[r, c]!r} (tolerance {atol[c]:.3g})")
        return ""

    # ----------------------------------------------------------------------- public

    @property
    def input_names(self) -> tuple[str, ...]:
        if self.manifest is not None:
            return self.manifest.input_names
        return tuple(f"x{i}" for i in range(self.n_inputs))

    @property
    def output_names(self) -> tuple[str, ...]:
        if self.manifest is not None:
            return self.manifest.output_names
        return tuple(f"y{i}" for i in range(self.n_outputs))

    def run(self, x, *, nan_policy: str = "raise", range_policy: str = "ignore") -> np.ndarray:
        """Runs the model.

        Args:
            x: (N, n_inputs) or (n_inputs,) numbers in the manifest's column order and
                units, or a mapping name -> (N,) values.
            nan_policy: ``"raise"`` refuses NaN/inf inputs; ``"propagate"`` passes them
                (fuzzy models then follow fuzzylite: NaN terms fire no rule).
            range_policy: ``"ignore"``; ``"clip"`` clips to the manifest ranges;
                ``"raise"`` refuses values outside them.

        Returns:
            float32 (N, n_outputs), or (n_outputs,) for a 1-D ``x``.
        """
        if nan_policy not in NAN_POLICIES:
            raise ValueError(f"nan_policy must be one of {NAN_POLICIES}, got {nan_policy!r}")
        if range_policy not in RANGE_POLICIES:
            raise ValueError(f"range_policy must be one of {RANGE_POLICIES}, got "
                             f"{range_policy!r}")
        arr = self._as_matrix(x)
        single = arr.ndim == 1
        if single:
            arr = arr[None, :]
        if nan_policy == "raise" and not np.isfinite(arr).all():
            r, c = np.argwhere(~np.isfinite(arr))[0]
            raise ValueError(f"x contains a non-finite value {arr[r, c]!r} (row {r}, input "
                             f"{self.input_names[c]!r}); pass nan_policy='propagate' to "
                             "run it anyway")
        if range_policy != "ignore" and self.manifest is not None:
            lo = np.array([-np.inf if v.min is None else v.min for v in self.manifest.inputs])
            hi = np.array([np.inf if v.max is None else v.max for v in self.manifest.inputs])
            if range_policy == "raise":
                out = (arr < lo[None, :]) | (arr > hi[None, :])
                if out.any():
                    r, c = np.argwhere(out)[0]
                    raise ValueError(f"x[{r}, {c}] = {arr[r, c]!r} is outside the range "
                                     f"[{lo[c]}, {hi[c]}] of input {self.input_names[c]!r}")
            else:
                arr = np.where(np.isnan(arr), arr, np.clip(arr, lo[None, :], hi[None, :]))
        xs = np.ascontiguousarray(arr, dtype=np.float32)
        if xs.shape[0] == 0:
            y = np.zeros((0, self.n_outputs), np.float32)
        else:
            (y,) = self._session.run([self.output_name], {self.input_name: xs})
        return y[0] if single else y

    __call__ = run

    def _as_matrix(self, x) -> np.ndarray:
        n = self.n_inputs
        if isinstance(x, Mapping):
            names = self.input_names
            unknown = [k for k in x if k not in names]
            missing = [k for k in names if k not in x]
            if unknown or missing:
                raise ValueError(f"x: unknown inputs {unknown}, missing {missing}; inputs "
                                 f"are {list(names)}")
            cols = [np.asarray(x[k], np.float64).reshape(-1) for k in names]
            if len({c.shape[0] for c in cols}) > 1:
                raise ValueError("x: all input columns must have the same length")
            return np.stack(cols, axis=1)
        try:
            arr = np.asarray(x)
        except (TypeError, ValueError) as e:
            raise TypeError(f"x must be a numeric array (N, {n}), got "
                            f"{type(x).__name__}: {e}") from None
        if arr.dtype.kind not in "biuf":
            raise TypeError(f"x must be numeric, got dtype {arr.dtype}")
        arr = arr.astype(np.float64)
        if arr.ndim not in (1, 2) or arr.shape[-1] != n:
            raise ValueError(f"x must have shape (N, {n}) or ({n},) for inputs "
                             f"{list(self.input_names)}, got {arr.shape}")
        return arr

    def __repr__(self) -> str:
        return (f"EdgeModel({str(self.path)!r}, provider={self.provider!r}, "
                f"inputs={list(self.input_names)}, outputs={list(self.output_names)})")
