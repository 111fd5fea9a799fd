"""Throughput benchmark of the ds_jax fuzzy-inference engine against Python peers.

Measured (all in one run, on the same inputs):

* ds_jax (``ds_jax.fuzzy``): ``jax.jit(jax.vmap(make_inference(eng)))`` in float32 and float64
  at several batch sizes, the resolution-free ``ExactCentroid`` defuzzifier, single-sample
  calls of ``jax.jit(f)``, ``fuzzy.evaluate`` (numpy in/out), a parameter sweep (vmap over
  parameter sets x inputs) and every controller in ``ds_jax/fuzzy/thesis/*.fll``;
* pyfuzzylite (vectorised ``engine.process()`` over N samples, and a one-sample Python loop);
* scikit-fuzzy ``control`` (array inputs, and a one-sample loop);
* simpful (one-sample loop), when installed;
* a plain numpy implementation of the benchmark FIS written in this script (sanity reference).

float32 and float64 JAX measurements run in separate worker subprocesses of this script so that
``jax_enable_x64`` cannot leak between them; the peers run in the parent process, which never
imports JAX.

Usage::

    python benchmarks/fuzzy_bench.py                 # full CPU benchmark (~10 min on 2 cores)
    python benchmarks/fuzzy_bench.py --quick         # smoke run (< 2 min)
    python benchmarks/fuzzy_bench.py --gpu           # ds_jax rows only, large batches (H100)
    python benchmarks/fuzzy_bench.py --peers-only    # peers only (no ds_jax), nothing written
    python benchmarks/fuzzy_bench.py --compile       # compile time against rules and terms
    python benchmarks/fuzzy_bench.py --sweep-only    # parameter sweeps vs the batch path
    python benchmarks/fuzzy_bench.py --sweep-only --gpu --sweep-size 1000x10000 --device-tag H100

Results are printed as plain-text tables and written to a section of ``docs/benchmarks.md``
delimited by ``<!-- fuzzy_bench:{cpu|gpu} start/end -->`` (other sections are kept).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import shlex
import subprocess
import sys
import tempfile
import time
import traceback
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Self

import numpy as np
from _common import (
    fmt_count,
    fmt_num,
    fmt_rate,
    fmt_seconds,
    machine_summary,
    markdown_table,
    package_version,
    plain_table,
    time_repeated,
    usable_cpus,
    utc_now,
    write_markdown_section,
)

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
DEFAULT_FIS = HERE / "fis" / "bench80.fll"
DEFAULT_THESIS_DIR = REPO / "ds_jax" / "fuzzy" / "thesis"
DEFAULT_OUT = REPO / "docs" / "benchmarks.md"

CPU_TARGET_RATIO = 100.0  # ds_jax float32 / pyfuzzylite batched on the 2-core CPU
GPU_TARGET_RATE = 3e8  # inferences/s, float32, H100
AGREE_TOL_F64 = 1e-9  # ds_jax float64 vs pyfuzzylite at equal resolution
SWEEP_EPS = 1e-3  # relative perturbation of the floating parameters in the sweep

BENCH_ID = "bench80"


# ============================================================================================
# A minimal FLL reader (only what the script needs: names, ranges, terms, rules, operators)
# ============================================================================================


@dataclass
class FllTerm:
    name: str
    kind: str
    args: list[str]

    def numbers(self) -> list[float]:
        return [float(a) for a in self.args]


@dataclass
class FllVariable:
    name: str
    lo: float = float("nan")
    hi: float = float("nan")
    terms: list[FllTerm] = field(default_factory=list)
    props: dict[str, str] = field(default_factory=dict)


@dataclass
class FllEngine:
    name: str
    inputs: list[FllVariable] = field(default_factory=list)
    outputs: list[FllVariable] = field(default_factory=list)
    rules: list[str] = field(default_factory=list)
    block: dict[str, str] = field(default_factory=dict)

    @property
    def input_names(self) -> list[str]:
        return [v.name for v in self.inputs]

    @property
    def output_names(self) -> list[str]:
        return [v.name for v in self.outputs]

    def ranges(self) -> np.ndarray:
        return np.array([[v.lo, v.hi] for v in self.inputs], dtype=np.float64)

    def describe(self) -> str:
        ins = ", ".join(f"{v.name} {len(v.terms)} terms" for v in self.inputs)
        outs = []
        for v in self.outputs:
            kinds = sorted({t.kind for t in v.terms})
            outs.append(f"{v.name} {len(v.terms)} {'/'.join(kinds)} terms, "
                        f"{v.props.get('defuzzifier', '?')}")
        return f"{len(self.inputs)} inputs ({ins}); {'; '.join(outs)}; {len(self.rules)} rules"


def parse_fll(text: str) -> FllEngine:
    eng = FllEngine(name="")
    current: FllVariable | None = None
    section = ""
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line or ":" not in line:
            continue
        key, value = (s.strip() for s in line.split(":", 1))
        if key == "Engine":
            eng.name, section, current = value, "engine", None
        elif key in ("InputVariable", "OutputVariable"):
            current = FllVariable(name=value)
            (eng.inputs if key == "InputVariable" else eng.outputs).append(current)
            section = key
        elif key == "RuleBlock":
            section, current = "rules", None
        elif key == "term" and current is not None:
            parts = value.split()
            current.terms.append(FllTerm(parts[0], parts[1], parts[2:]))
        elif key == "range" and current is not None:
            lo, hi = value.split()[:2]
            current.lo, current.hi = float(lo), float(hi)
        elif key == "rule" and section == "rules":
            eng.rules.append(value)
        elif section == "rules":
            eng.block[key] = value
        elif current is not None:
            current.props[key] = value
    return eng


def load_fll_model(path: Path) -> FllEngine:
    return parse_fll(Path(path).read_text())


_RULE_RE = re.compile(r"^if\s+(?P<ante>.+?)\s+then\s+(?P<cons>.+?)(?:\s+with\s+[\d.eE+-]+)?$")


def simple_rule(rule: str) -> tuple[list[tuple[str, str]], list[tuple[str, str]]]:
    """Split ``if v is T and ... then o is T [and ...]`` into (antecedents, consequents).

    Only conjunctions of plain ``is`` propositions are supported (enough for bench80); anything
    else raises NotImplementedError.
    """
    m = _RULE_RE.match(rule.strip())
    if not m:
        raise NotImplementedError(f"unsupported rule: {rule!r}")

    def props(s: str) -> list[tuple[str, str]]:
        out = []
        for p in re.split(r"\s+and\s+", s.strip()):
            toks = p.split()
            if len(toks) != 3 or toks[1] != "is" or " or " in f" {s} ":
                raise NotImplementedError(f"unsupported proposition {p!r} in {rule!r}")
            out.append((toks[0], toks[2]))
        return out

    return props(m.group("ante")), props(m.group("cons"))


def midpoints(lo: float, hi: float, resolution: int) -> np.ndarray:
    """fuzzylite's Centroid sample points: lo + (i + 1/2) (hi - lo) / resolution."""
    return lo + (np.arange(resolution) + 0.5) * ((hi - lo) / resolution)


def centroid_resolution(var: FllVariable) -> int:
    parts = var.props.get("defuzzifier", "Centroid 1000").split()
    if parts[0] != "Centroid":
        raise NotImplementedError(f"defuzzifier {parts[0]}")
    return int(parts[1]) if len(parts) > 1 else 1000


def make_inputs(model: FllEngine, n: int, seed: int) -> np.ndarray:
    """Uniform samples in each input's range; prefixes of larger draws are identical."""
    rng = np.random.default_rng(seed)
    u = rng.random((n, len(model.inputs)))
    r = model.ranges()
    return r[:, 0] + u * (r[:, 1] - r[:, 0])


def source_digest(folder: Path) -> str:
    """Short sha1 of the package's *.py files (identifies an uncommitted engine version)."""
    h = hashlib.sha1()
    for f in sorted(Path(folder).glob("*.py")):
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:10]


def fis_seed(fis_id: str, base: int) -> int:
    return base + zlib.crc32(fis_id.encode())


# ============================================================================================
# numpy reference of a plain Mamdani FIS (Trapezoid/Triangle, min/max/centroid)
# ============================================================================================


def _mf(term: FllTerm, x: np.ndarray) -> np.ndarray:
    p = term.numbers()
    if term.kind == "Trapezoid":
        a, b, c, d = p[:4]
        h = p[4] if len(p) > 4 else 1.0
    elif term.kind == "Triangle":
        a, b, d = p[:3]
        c = b
        h = p[3] if len(p) > 3 else 1.0
    else:
        raise NotImplementedError(f"term kind {term.kind}")
    with np.errstate(divide="ignore", invalid="ignore"):
        up = np.where(b > a, (x - a) / (b - a), 1.0)
        down = np.where(d > c, (d - x) / (d - c), 1.0)
    y = np.where(x < a, 0.0, np.where(x < b, up, np.where(x <= c, 1.0, np.where(x <= d, down,
                                                                                 0.0))))
    return h * y


def numpy_reference(model: FllEngine, X: np.ndarray, chunk: int = 2000) -> np.ndarray:
    """Direct numpy evaluation (float64) of a Mamdani FIS: conjunction/implication Minimum,
    aggregation Maximum, Centroid with fuzzylite's midpoint sampling, default nan."""
    for key, want in (("conjunction", "Minimum"), ("implication", "Minimum")):
        if model.block.get(key, want) != want:
            raise NotImplementedError(f"{key} {model.block.get(key)}")
    for v in model.outputs:
        if v.props.get("aggregation", "Maximum") != "Maximum":
            raise NotImplementedError("aggregation")
    rules = [simple_rule(r) for r in model.rules]
    col = {v.name: j for j, v in enumerate(model.inputs)}
    in_terms = {(v.name, t.name): t for v in model.inputs for t in v.terms}
    out = np.empty((len(X), len(model.outputs)))
    for k, ov in enumerate(model.outputs):
        xs = midpoints(ov.lo, ov.hi, centroid_resolution(ov))
        out_mf = {t.name: _mf(t, xs) for t in ov.terms}
        default = float(ov.props.get("default", "nan"))
        for s in range(0, len(X), chunk):
            xb = X[s:s + chunk]
            mu = {key: _mf(t, xb[:, col[key[0]]]) for key, t in in_terms.items()}
            agg = np.zeros((len(xb), len(xs)))
            for ante, cons in rules:
                act = np.minimum.reduce([mu[a] for a in ante]) if len(ante) > 1 else mu[ante[0]]
                for o, t in cons:
                    if o == ov.name:
                        np.maximum(agg, np.minimum(act[:, None], out_mf[t][None, :]), out=agg)
            den = agg.sum(axis=1)
            with np.errstate(divide="ignore", invalid="ignore"):
                y = (agg * xs).sum(axis=1) / den
            out[s:s + chunk, k] = np.where(den > 0, y, default)
    return out


# ============================================================================================
# peers
# ============================================================================================


def fl_engine(path: Path):
    import fuzzylite as fl

    return fl.FllImporter().from_file(str(path))


def fl_batched(eng, X: np.ndarray, in_names: list[str], out_names: list[str]) -> np.ndarray:
    for j, name in enumerate(in_names):
        eng.input_variable(name).value = np.ascontiguousarray(X[:, j])
    eng.process()
    cols = [np.broadcast_to(np.asarray(eng.output_variable(o).value, dtype=np.float64),
                            (len(X),)) for o in out_names]
    return np.stack(cols, axis=1)


def fl_single(eng, X: np.ndarray, in_names: list[str], out_names: list[str]) -> np.ndarray:
    ins = [eng.input_variable(n) for n in in_names]
    outs = [eng.output_variable(o) for o in out_names]
    res = np.empty((len(X), len(outs)))
    for i, x in enumerate(X):
        for v, xv in zip(ins, x):
            v.value = float(xv)
        eng.process()
        res[i] = [float(np.asarray(o.value).reshape(-1)[0]) for o in outs]
    return res


def _skfuzzy_mf(term: FllTerm, u: np.ndarray) -> np.ndarray:
    import skfuzzy as fuzz

    p = term.numbers()
    if term.kind == "Trapezoid" and len(p) == 4:
        return fuzz.trapmf(u, p)
    if term.kind == "Triangle" and len(p) == 3:
        return fuzz.trimf(u, p)
    raise NotImplementedError(f"skfuzzy term {term.kind}")


def skfuzzy_system(model: FllEngine):
    """scikit-fuzzy ControlSystem with the same terms and rules; every universe holds the
    fuzzylite Centroid sample points (midpoints, `resolution` of them)."""
    from skfuzzy import control as ctrl

    res = centroid_resolution(model.outputs[0])
    vs: dict[str, object] = {}
    for v in model.inputs:
        u = midpoints(v.lo, v.hi, res)
        a = ctrl.Antecedent(u, v.name)
        for t in v.terms:
            a[t.name] = _skfuzzy_mf(t, u)
        vs[v.name] = a
    for v in model.outputs:
        u = midpoints(v.lo, v.hi, centroid_resolution(v))
        c = ctrl.Consequent(u, v.name, defuzzify_method="centroid")
        for t in v.terms:
            c[t.name] = _skfuzzy_mf(t, u)
        vs[v.name] = c
    rules = []
    for r in model.rules:
        ante, cons = simple_rule(r)
        expr = vs[ante[0][0]][ante[0][1]]
        for n, t in ante[1:]:
            expr = expr & vs[n][t]
        rules.append(ctrl.Rule(expr, [vs[o][t] for o, t in cons]))
    return ctrl.ControlSystem(rules)


def skfuzzy_batched(sim, X, in_names, out_names) -> np.ndarray:
    for j, n in enumerate(in_names):
        sim.input[n] = np.ascontiguousarray(X[:, j])
    sim.compute()
    return np.stack([np.asarray(sim.output[o], dtype=np.float64).reshape(-1)
                     for o in out_names], axis=1)


def skfuzzy_single(sim, X, in_names, out_names) -> np.ndarray:
    res = np.empty((len(X), len(out_names)))
    for i, x in enumerate(X):
        for n, xv in zip(in_names, x):
            sim.input[n] = float(xv)
        sim.compute()
        res[i] = [float(sim.output[o]) for o in out_names]
    return res


def simpful_system(model: FllEngine):
    import simpful as sf

    fs = sf.FuzzySystem(show_banner=False, verbose=False)
    for v in model.inputs + model.outputs:
        sets = []
        for t in v.terms:
            p = t.numbers()
            if t.kind == "Trapezoid" and len(p) == 4:
                sets.append(sf.TrapezoidFuzzySet(*p, term=t.name))
            elif t.kind == "Triangle" and len(p) == 3:
                sets.append(sf.TriangleFuzzySet(*p, term=t.name))
            else:
                raise NotImplementedError(f"simpful term {t.kind}")
        fs.add_linguistic_variable(v.name, sf.LinguisticVariable(
            sets, universe_of_discourse=[v.lo, v.hi]))
    rules = []
    for r in model.rules:
        ante, cons = simple_rule(r)
        if len(cons) != 1:
            raise NotImplementedError("simpful: one consequent per rule")
        rules.append("IF " + " AND ".join(f"({n} IS {t})" for n, t in ante)
                     + f" THEN ({cons[0][0]} IS {cons[0][1]})")
    fs.add_rules(rules)
    return fs


def simpful_single(fs, X, in_names, out_names, subdivisions: int) -> np.ndarray:
    res = np.empty((len(X), len(out_names)))
    for i, x in enumerate(X):
        for n, xv in zip(in_names, x):
            fs.set_variable(n, float(xv))
        y = fs.Mamdani_inference(out_names, subdivisions=subdivisions)
        res[i] = [float(y[o]) for o in out_names]
    return res


# ============================================================================================
# result containers
# ============================================================================================


def make_row(fis, engine, mode, dtype, n, timing=None, note="", per_call=None) -> dict:
    row = {"fis": fis, "engine": engine, "mode": mode, "dtype": dtype, "n": int(n),
           "per_call": int(per_call if per_call is not None else n), "note": note,
           "first_s": None, "median_s": None, "min_s": None, "spread": None, "repeats": 0,
           "throughput": None}
    if timing is not None:
        row.update(first_s=timing.first_s, median_s=timing.median_s, min_s=timing.min_s,
                   spread=timing.spread, repeats=len(timing.times_s),
                   throughput=row["per_call"] / timing.median_s)
    return row


def compare(a: np.ndarray, b: np.ndarray) -> dict:
    """max/mean |a - b| over entries finite in both; count of entries where only one is nan."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    n = min(len(a), len(b))
    a, b = a[:n], b[:n]
    fa, fb = np.isfinite(a), np.isfinite(b)
    both = fa & fb
    d = np.abs(a[both] - b[both])
    return {"n": int(n), "max_abs": float(d.max()) if d.size else float("nan"),
            "mean_abs": float(d.mean()) if d.size else float("nan"),
            "nan_mismatch": int((fa != fb).sum())}


# ============================================================================================
# ds_jax worker (runs in a subprocess; prints nothing on stdout, writes JSON to --result)
# ============================================================================================


class Guard:
    """Context manager that records an exception of one configuration and lets the run go on.

    ``with Guard(errors, "what") as g: ...``; afterwards ``g.failed`` tells whether it failed.
    """

    def __init__(self, sink: list, where: str, on_error=None):
        self.sink, self.where, self.on_error, self.failed = sink, where, on_error, False

    def __enter__(self) -> Self:
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc is None or not isinstance(exc, Exception):
            return False
        self.failed = True
        self.sink.append(f"{self.where}: {type(exc).__name__}: {exc}")
        print(f"[fuzzy_bench] {self.where} failed:", file=sys.stderr)
        traceback.print_exception(exc, file=sys.stderr)
        if self.on_error is not None:
            self.on_error()
        return True


def _jax_worker(spec: dict, result_path: Path) -> int:
    from tqdm import tqdm

    result: dict = {"rows": [], "outputs": {}, "errors": [], "checks": {}, "meta": {}}

    def save():
        tmp = result_path.with_suffix(".tmp")
        tmp.write_text(json.dumps(result))
        tmp.replace(result_path)

    def guard(where: str) -> Guard:
        return Guard(result["errors"], where, save)

    dtype_name = spec["dtype"]
    import jax

    jax.config.update("jax_enable_x64", dtype_name == "float64")
    import jax.numpy as jnp

    if str(REPO) not in sys.path:
        sys.path.insert(0, str(REPO))
    meta = result["meta"]
    meta.update(jax=jax.__version__, jaxlib=package_version("jaxlib"),
                backend=jax.default_backend(), devices=[str(d) for d in jax.devices()],
                device_kind=jax.devices()[0].device_kind, x64=bool(jax.config.jax_enable_x64))
    with guard("import ds_jax.fuzzy") as g:  # the engine may not exist yet
        import ds_jax
        from ds_jax import fuzzy

        missing = [n for n in ("load_fll", "make_inference") if not hasattr(fuzzy, n)]
        if missing:
            raise ImportError(f"ds_jax.fuzzy lacks {', '.join(missing)}")
        meta["ds_jax"] = getattr(ds_jax, "__version__", "?")
        meta["ds_jax_src"] = source_digest(Path(fuzzy.__file__).parent)
    if g.failed:
        return 2
    save()
    dtype = jnp.float32 if dtype_name == "float32" else jnp.float64
    repeats = int(spec["repeats"])
    chunk = int(spec["chunk"])

    def cast(params):
        def one(a):
            arr = jnp.asarray(a)
            return arr.astype(dtype) if jnp.issubdtype(arr.dtype, jnp.floating) else arr

        return jax.tree.map(one, params)

    def columns(eng, model: FllEngine) -> list[int]:
        names = list(getattr(eng, "input_names", model.input_names))
        return [model.input_names.index(n) for n in names]

    def out_order(eng, model: FllEngine) -> list[int]:
        names = list(getattr(eng, "output_names", model.output_names))
        return [names.index(n) for n in model.output_names]

    def batched_fn(f, n: int, n_in: int, chunked: bool):
        vf = jax.vmap(f, in_axes=(None, 0))
        if not chunked or n <= chunk or n % chunk:
            return jax.jit(vf), 0
        steps = n // chunk

        def run(p, x):
            y = jax.lax.map(lambda xb: vf(p, xb), x.reshape(steps, chunk, n_in))
            return y.reshape((n,) + y.shape[2:])

        return jax.jit(run), chunk

    def as2d(y) -> np.ndarray:
        y = np.asarray(y, dtype=np.float64)
        return y.reshape(len(y), -1)

    def time_batched(fis_id, label, eng, model, sizes, X, agree_n, keep_key, chunked=(),
                     centroid="grid", minor=()):
        """Time jit(vmap(f)) at ``sizes`` and jit(lax.map(vmap(f))) over chunks at
        ``chunked``; keep the first agree_n outputs of the first run that has them.
        ``centroid`` is make_inference's centroid method ("grid" or "levels")."""
        try:
            f = fuzzy.make_inference(eng, centroid=centroid)
        except TypeError:  # older engine without the option
            f = fuzzy.make_inference(eng)
        params = cast(eng.params)
        cols, order = columns(eng, model), out_order(eng, model)
        kept = False
        configs = [(int(n), False) for n in sizes] + [(int(n), True) for n in chunked]
        if hasattr(fuzzy, "make_batched_inference"):
            configs += [(int(n), "minor") for n in minor]
        for n, want_chunks in tqdm(configs, desc=f"ds_jax {dtype_name} {fis_id} {label}",
                                   file=sys.stderr, leave=False):
            with guard(f"{fis_id} {label} batched N={n}"):
                if want_chunks == "minor":  # batch as the minor axis (make_batched_inference)
                    fn = fuzzy.make_batched_inference(eng, centroid=centroid)
                    how = "make_batched_inference (batch-minor)"
                else:
                    fn, used_chunk = batched_fn(f, n, len(cols), want_chunks)
                    how = f"jit(lax.map(vmap), chunk {fmt_count(used_chunk)})" if used_chunk \
                        else "jit(vmap)"
                mode = f"batched {label}{': ' if label else ''}{how}"
                xj = jax.device_put(jnp.asarray(X[:n][:, cols], dtype=dtype))
                holder = {}

                def call(_i, fn=fn, xj=xj, holder=holder):
                    holder["y"] = fn(params, xj).block_until_ready()

                timing = time_repeated(call, repeats)
                result["rows"].append(make_row(fis_id, "ds_jax", mode, dtype_name, n, timing))
                if not kept and n >= agree_n:
                    result["outputs"][keep_key] = as2d(holder["y"][:agree_n])[:, order].tolist()
                    kept = True
                del holder, xj
                save()
        return f, params

    bench = spec["bench"]
    model = load_fll_model(Path(bench["path"]))
    X = make_inputs(model, bench["n_max"], bench["seed"])

    # ---- bench80, Centroid ----------------------------------------------------------------
    with guard(f"{BENCH_ID} load/inference") as g:
        eng = fuzzy.load_fll(bench["path"])
        meta["engine_type"] = type(eng).__name__
        meta["params_leaves"] = [f"{tuple(np.shape(a))}:{np.asarray(a).dtype}"
                                 for a in jax.tree.leaves(eng.params)]
        time_batched(BENCH_ID, "Centroid levels", eng, model, bench["sizes"], X,
                     bench["agree_n"], f"{BENCH_ID}/Centroid", bench["chunked"],
                     centroid="levels", minor=bench.get("minor", ()))
        f, params = time_batched(BENCH_ID, "Centroid grid", eng, model, bench["sizes"][-2:],
                                 X, bench["agree_n"], f"{BENCH_ID}/Centroid-grid",
                                 minor=bench.get("minor", ()))
    if g.failed:
        return 3

    # ---- ExactCentroid --------------------------------------------------------------------
    if bench.get("exact_sizes"):
        why: list = []
        with Guard(why, "with_defuzzifier('ExactCentroid')") as g:
            eng_x = fuzzy.load_fll(bench["path"]).with_defuzzifier("ExactCentroid")
        if g.failed:
            result["checks"]["exact"] = f"n/a ({why[0]})"
            save()
        else:
            time_batched(BENCH_ID, "ExactCentroid", eng_x, model, bench["exact_sizes"], X,
                         min(bench["agree_n"], max(bench["exact_sizes"])),
                         f"{BENCH_ID}/ExactCentroid", bench.get("exact_chunked", ()))

    # ---- single-sample calls of jit(f) ----------------------------------------------------
    ns = int(bench.get("single_n") or 0)
    if ns:
        with guard(f"{BENCH_ID} single"):
            fj = jax.jit(f)
            cols, order = columns(eng, model), out_order(eng, model)
            np_dtype = np.float32 if dtype_name == "float32" else np.float64
            rows_x = X[:(repeats + 1) * ns][:, cols].astype(np_dtype)
            fj(params, rows_x[0]).block_until_ready()  # compile outside the timed loop
            got = np.empty((len(rows_x), len(order)))

            def call_single(i):
                for r in range(i * ns, (i + 1) * ns):
                    got[r] = np.asarray(fj(params, rows_x[r])).reshape(-1)[order]

            timing = time_repeated(call_single, repeats)
            result["rows"].append(make_row(BENCH_ID, "ds_jax", "single jit(f), Python loop",
                                           dtype_name, ns, timing,
                                           "numpy row in, numpy out, per call"))
            result["outputs"][f"{BENCH_ID}/single"] = got.tolist()
            save()

    # ---- fuzzy.evaluate (numpy in/out convenience) -----------------------------------------
    ne = int(bench.get("evaluate_n") or 0)
    if ne and hasattr(fuzzy, "evaluate"):
        with guard(f"{BENCH_ID} evaluate"):
            cols = columns(eng, model)
            xe = np.ascontiguousarray(X[:ne][:, cols])

            def call_eval(_i):
                np.asarray(fuzzy.evaluate(eng, xe))

            timing = time_repeated(call_eval, repeats)
            result["rows"].append(make_row(BENCH_ID, "ds_jax", "fuzzy.evaluate numpy->numpy",
                                           "engine default", ne, timing,
                                           "float64 numpy input; includes conversions"))
            save()

    # ---- parameter sweep ------------------------------------------------------------------
    sweep = spec.get("sweep")
    if sweep:
        with guard(f"{BENCH_ID} sweep"):
            _sweep(jax, jnp, np, f, params, eng, model, X, sweep, dtype, dtype_name, chunk,
                   repeats, result, columns, out_order)
            save()

    # ---- thesis controllers -----------------------------------------------------------------
    for item in tqdm(spec.get("thesis", []), desc=f"ds_jax {dtype_name} thesis", file=sys.stderr,
                     leave=False):
        with guard(f"thesis {item['id']}"):
            tmodel = load_fll_model(Path(item["path"]))
            tx = make_inputs(tmodel, item["n"], item["seed"])
            teng = fuzzy.load_fll(item["path"])
            big = item["n"] > chunk
            time_batched(item["id"], "", teng, tmodel, [] if big else [item["n"]], tx,
                         item["agree_n"], f"{item['id']}/Centroid", [item["n"]] if big else [],
                         centroid="levels")
    save()
    return 0


def _sweep(jax, jnp, np_, f, params, eng, model, X, sweep, dtype, dtype_name, chunk, repeats,
           result, columns, out_order):
    """vmap over P perturbed parameter sets x M inputs; set 0 is unperturbed."""
    n_sets, n_in = int(sweep["sets"]), int(sweep["inputs"])
    rng = np_.random.default_rng(sweep["seed"])

    def stack(a):
        arr = jnp.asarray(a)
        if not jnp.issubdtype(arr.dtype, jnp.floating):
            return jnp.broadcast_to(arr, (n_sets,) + arr.shape)
        base = np_.asarray(arr, dtype=np_.float64)
        noise = rng.uniform(-1.0, 1.0, (n_sets,) + base.shape)
        noise[0] = 0.0
        return jnp.asarray(base[None] * (1.0 + SWEEP_EPS * noise), dtype=dtype)

    stacked = jax.tree.map(stack, params)
    cols, order = columns(eng, model), out_order(eng, model)
    xj = jnp.asarray(X[:n_in][:, cols], dtype=dtype)
    inner = jax.vmap(jax.vmap(f, (None, 0)), (0, None))
    per_step = max(1, chunk // n_in)
    if n_sets > per_step and n_sets % per_step == 0:
        steps = n_sets // per_step

        def run(ps, x):
            psc = jax.tree.map(lambda a: a.reshape((steps, per_step) + a.shape[1:]), ps)
            y = jax.lax.map(lambda pc: inner(pc, x), psc)
            return y.reshape((n_sets,) + y.shape[2:])

        fn = jax.jit(run)
        note = f"lax.map over {steps} chunks of {per_step} sets"
    else:
        fn = jax.jit(inner)
        note = ""
    holder = {}

    def call(_i):
        holder["y"] = fn(stacked, xj).block_until_ready()

    timing = time_repeated(call, repeats)
    y = np_.asarray(holder["y"], dtype=np_.float64).reshape(n_sets, n_in, -1)[:, :, order]
    base = np_.asarray(jax.jit(jax.vmap(f, (None, 0)))(params, xj), dtype=np_.float64)
    base = base.reshape(n_in, -1)[:, order]
    finite = np_.isfinite(y)
    d0 = np_.abs(y[0] - base)
    result["checks"]["sweep"] = {
        "sets": n_sets, "inputs": n_in, "eps": SWEEP_EPS,
        "finite_fraction": float(finite.mean()),
        "set0_vs_unswept_max_abs": float(np_.nanmax(d0)) if np_.isfinite(d0).any() else None,
        "mean_std_over_sets": float(np_.nanmean(np_.nanstd(y, axis=0))),
    }
    result["rows"].append(make_row(BENCH_ID, "ds_jax", f"param sweep {n_sets} sets x {n_in} in",
                                   dtype_name, n_sets * n_in, timing,
                                   (note + "; " if note else "") + f"params x(1+{SWEEP_EPS}U)"))
    _sweep_batched(jax, jnp, np_, eng, stacked, xj, n_sets, n_in, dtype_name, repeats, result,
                   holder["y"])


SWEEP_GPU_CHUNKS = (250_000, 2_500_000, 0)  # columns per make_sweep step, extra GPU rows
# (the plain make_sweep row is its GPU default, 1e6 columns; 0: every column at once)


def _sweep_batched(jax, jnp, np_, eng, stacked, xj, n_sets, n_in, dtype_name, repeats, result,
                   y_ref):
    """The same sweep as ``jax.vmap(make_batched_inference(eng), (0, None))`` (the batch
    stays the minor axis), beside the batch path on the same number of rows (one
    parameter set, the inputs tiled): the issue-22 target is >= 50 % of its rate."""
    from ds_jax import fuzzy

    if not hasattr(fuzzy, "make_batched_inference"):
        return
    g = fuzzy.make_batched_inference(eng)
    fns = {"vmap(make_batched_inference)": jax.jit(jax.vmap(g, in_axes=(0, None)))}
    if hasattr(fuzzy, "make_sweep"):
        fns["make_sweep"] = fuzzy.make_sweep(eng)
        for c in SWEEP_GPU_CHUNKS if jax.default_backend() != "cpu" else ():
            # the default's neighbours: smaller and larger steps, and every column at once
            if n_sets * n_in > c:
                fns[f"make_sweep, chunk {c:.2g}" if c else "make_sweep, unchunked"] = \
                    fuzzy.make_sweep(eng, chunk=c)
    params0 = jax.tree.map(lambda a: a[0], stacked)
    x_all = jnp.tile(xj, (n_sets, 1))
    n = n_sets * n_in
    ref = np_.asarray(y_ref, dtype=np_.float64)
    check = result["checks"].setdefault("sweep_batched", {})

    def call_batch(_i):
        g(params0, x_all).block_until_ready()

    t_batch = time_repeated(call_batch, repeats)
    row_b = make_row(BENCH_ID, "ds_jax", f"batch path, {n} rows (sweep's peer)", dtype_name, n,
                     t_batch, "make_batched_inference, one parameter set")
    rows = []
    for label, fn in fns.items():
        holder = {}

        def call_sweep(_i, fn=fn, holder=holder):
            holder["y"] = fn(stacked, xj).block_until_ready()

        row = make_row(BENCH_ID, "ds_jax", f"param sweep {n_sets} sets x {n_in} in, {label}",
                       dtype_name, n, time_repeated(call_sweep, repeats),
                       "batch-minor inside" + (", sets vmapped" if "vmap" in label else
                                               ", groups of sets vmapped, lax.map over groups"))
        y = np_.asarray(holder["y"], dtype=np_.float64)
        check[label] = {"max_abs_vs_vmap_vmap": float(np_.nanmax(np_.abs(
            y - ref.reshape(y.shape))))}
        try:
            ratio = row["throughput"] / row_b["throughput"]
            check[label]["rate_ratio_vs_batch"] = ratio
            row["note"] += f"; {100 * ratio:.0f} % of the batch path's rate (target >= 50 %)"
        except (KeyError, TypeError, ZeroDivisionError):
            pass
        rows.append(row)
    result["rows"] += rows + [row_b]


# ============================================================================================
# parent: plan, peers, workers, report
# ============================================================================================


@dataclass
class Plan:
    """What one run measures. ``*_plain``: jit(vmap) over the whole batch; ``*_chunked``:
    jit(lax.map(vmap)) over chunks of ``chunk`` samples (bounded memory)."""

    tag: str
    ds32_plain: list[int]
    ds32_chunked: list[int]
    ds64_plain: list[int]
    ds64_chunked: list[int]
    exact32: list[int]
    exact64: list[int]
    chunk: int
    single_n: int = 200
    evaluate_n: int = 0
    sweep: tuple[int, int] | None = (1000, 1000)
    thesis_ds_n: int = 0
    thesis_fl_n: int = 0
    thesis_f64: bool = True
    fl_batched_n: int = 0
    fl_single_n: int = 0
    sk_batched_n: int = 0
    sk_single_n: int = 0
    simpful_n: int = 0
    numpy_ref_n: int = 0
    agree_n: int = 10**4
    peers: bool = True


def make_plan(args) -> Plan:
    if args.gpu:
        p = Plan("gpu", [10**4, 10**5, 10**6], [10**7], [10**6], [], [10**6], [10**6],
                 chunk=10**6, evaluate_n=10**6, thesis_ds_n=10**6, numpy_ref_n=10**4,
                 peers=False)
    elif args.quick:
        p = Plan("cpu", [10**3], [10**4], [10**3], [], [], [10**3], chunk=10**3, single_n=20,
                 evaluate_n=10**3, sweep=(100, 100), thesis_ds_n=10**3, thesis_fl_n=100,
                 thesis_f64=False, fl_batched_n=200, fl_single_n=5, sk_batched_n=20,
                 sk_single_n=2, simpful_n=2, numpy_ref_n=200, agree_n=200)
    else:
        p = Plan("cpu", [10**3, 10**4, 10**5], [10**5, 10**6], [10**3, 10**4, 10**5], [10**6],
                 [10**4], [10**4], chunk=10**3, single_n=200, evaluate_n=10**5,
                 thesis_ds_n=10**5, thesis_fl_n=2000, fl_batched_n=10**3, fl_single_n=100,
                 sk_batched_n=500, sk_single_n=10, simpful_n=10, numpy_ref_n=2000,
                 agree_n=10**3)
    if args.chunk:
        p.chunk = args.chunk
    return p


def run_worker(dtype: str, spec: dict, timeout: float, tmpdir: Path) -> dict:
    spec = dict(spec, dtype=dtype)
    spec_path = tmpdir / f"spec_{dtype}.json"
    res_path = tmpdir / f"result_{dtype}.json"
    spec_path.write_text(json.dumps(spec))
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", "ds_jax", "--dtype", dtype,
           "--spec", str(spec_path), "--result", str(res_path)]
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO)] + [p for p in [env.get("PYTHONPATH")] if p])
    env.pop("JAX_ENABLE_X64", None)
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(cmd, check=False, env=env, timeout=timeout, stdout=subprocess.DEVNULL)
        rc = proc.returncode
    except subprocess.TimeoutExpired:
        rc = "timeout"
    res = json.loads(res_path.read_text()) if res_path.exists() else {
        "rows": [], "outputs": {}, "errors": [], "checks": {}, "meta": {}}
    if rc != 0:
        res["errors"].append(f"worker {dtype} exited with {rc} after "
                             f"{time.perf_counter() - t0:.0f} s")
    res["wall_s"] = time.perf_counter() - t0
    return res


def run_peers(plan: Plan, model: FllEngine, X: np.ndarray, repeats: int, thesis: list[dict],
              rows: list, outputs: dict, notes: list, errors: list) -> None:
    from tqdm import tqdm

    ins, outs = model.input_names, model.output_names
    res = centroid_resolution(model.outputs[0])
    have_simpful = package_version("simpful") is not None

    def single_runner(fn, n):
        got = np.full((n * (repeats + 1), len(outs)), np.nan)

        def call(i):  # fresh samples for every call (skfuzzy caches repeated inputs)
            got[i * n:(i + 1) * n] = fn(X[i * n:(i + 1) * n])

        return call, got

    eng_b = fl_engine(BENCH_PATH)
    eng_s = fl_engine(BENCH_PATH)

    def c_fl_batched():
        n = plan.fl_batched_n
        holder = {}

        def call(_i):
            holder["y"] = fl_batched(eng_b, X[:n], ins, outs)

        t = time_repeated(call, repeats)
        rows.append(make_row(BENCH_ID, "pyfuzzylite", "batched process()", "float64", n, t))
        outputs["pyfuzzylite/batched"] = holder["y"]

    def c_fl_single():
        call, got = single_runner(lambda xb: fl_single(eng_s, xb, ins, outs), plan.fl_single_n)
        t = time_repeated(call, repeats)
        rows.append(make_row(BENCH_ID, "pyfuzzylite", "single, Python loop", "float64",
                             plan.fl_single_n, t))
        outputs["pyfuzzylite/single"] = got

    def c_numpy_ref():
        n = plan.numpy_ref_n
        holder = {}

        def call(_i):
            holder["y"] = numpy_reference(model, X[:n])

        t = time_repeated(call, repeats)
        rows.append(make_row(BENCH_ID, "numpy reference", "batched (this script)", "float64", n,
                             t, "hand-written numpy, chunks of 2000"))
        outputs["numpy/reference"] = holder["y"]

    sk_cache: dict = {}

    def sk_system():  # building the 80-rule ControlSystem takes ~10 s: do it once
        if "cs" not in sk_cache:
            sk_cache["cs"] = skfuzzy_system(model)
        return sk_cache["cs"]

    def c_sk_batched():
        from skfuzzy import control as ctrl

        sim = ctrl.ControlSystemSimulation(sk_system())
        n = plan.sk_batched_n
        holder = {}

        def call(_i):
            holder["y"] = skfuzzy_batched(sim, X[:n], ins, outs)

        t = time_repeated(call, repeats)
        rows.append(make_row(BENCH_ID, "scikit-fuzzy", "batched array inputs", "float64", n, t,
                             f"universe: {res} midpoints"))
        outputs["skfuzzy/batched"] = holder["y"]

    def c_sk_single():
        from skfuzzy import control as ctrl

        sim = ctrl.ControlSystemSimulation(sk_system())
        call, got = single_runner(lambda xb: skfuzzy_single(sim, xb, ins, outs),
                                  plan.sk_single_n)
        t = time_repeated(call, repeats)
        rows.append(make_row(BENCH_ID, "scikit-fuzzy", "single, Python loop", "float64",
                             plan.sk_single_n, t, "default cache=True, fresh inputs per call"))
        outputs["skfuzzy/single"] = got

    def c_simpful():
        fs = simpful_system(model)
        call, got = single_runner(lambda xb: simpful_single(fs, xb, ins, outs, res),
                                  plan.simpful_n)
        t = time_repeated(call, repeats)
        rows.append(make_row(BENCH_ID, "simpful", "single, Python loop", "float64",
                             plan.simpful_n, t, f"Mamdani_inference(subdivisions={res})"))
        outputs["simpful/single"] = got

    configs = [(n, fn) for n, fn, size in (
        ("pyfuzzylite batched", c_fl_batched, plan.fl_batched_n),
        ("pyfuzzylite single", c_fl_single, plan.fl_single_n),
        ("numpy reference", c_numpy_ref, plan.numpy_ref_n),
        ("scikit-fuzzy batched", c_sk_batched, plan.sk_batched_n),
        ("scikit-fuzzy single", c_sk_single, plan.sk_single_n)) if size]
    if have_simpful and plan.simpful_n:
        configs.append(("simpful single", c_simpful))
    elif not have_simpful:
        notes.append("simpful not installed: skipped (`pip install simpful` to include it).")
    for item in thesis if plan.thesis_fl_n else []:
        def c_thesis(item=item):
            tmodel = load_fll_model(Path(item["path"]))
            tx = make_inputs(tmodel, item["fl_n"], item["seed"])
            teng = fl_engine(Path(item["path"]))
            holder = {}

            def call(_i):
                holder["y"] = fl_batched(teng, tx, tmodel.input_names, tmodel.output_names)

            t = time_repeated(call, repeats)
            rows.append(make_row(item["id"], "pyfuzzylite", "batched process()", "float64",
                                 item["fl_n"], t))
            outputs[f"{item['id']}/pyfuzzylite"] = holder["y"]

        configs.append((f"pyfuzzylite {item['id']}", c_thesis))

    for name, fn in tqdm(configs, desc="peers", file=sys.stderr):
        with Guard(errors, name):
            fn()


BENCH_PATH = DEFAULT_FIS


def _dtype_rank(r):
    return {"float32": 0, "float64": 1}.get(r["dtype"], 2)


def build_report(args, plan: Plan, model: FllEngine, rows: list, outputs: dict, workers: dict,
                 notes: list, errors: list, thesis: list, elapsed: float) -> tuple[str, str]:
    """Return (plain-text report, markdown section body)."""
    # ---- ratio vs pyfuzzylite batched (same FIS) ----------------------------------------------
    fl_rate = {r["fis"]: r["throughput"] for r in rows
               if r["engine"] == "pyfuzzylite" and r["mode"].startswith("batched")
               and r["throughput"]}
    order = {"ds_jax": 0, "numpy reference": 1, "pyfuzzylite": 2, "scikit-fuzzy": 3,
             "simpful": 4}
    fis_order = {BENCH_ID: 0} | {t["id"]: i + 1 for i, t in enumerate(thesis)}
    rows = sorted(rows, key=lambda r: (fis_order.get(r["fis"], 99), order.get(r["engine"], 9),
                                       "sweep" in r["mode"], "single" in r["mode"],
                                       "evaluate" in r["mode"], "Exact" in r["mode"],
                                       _dtype_rank(r), r["n"]))
    headers = ["FIS", "engine", "mode", "dtype", "N", "first call", "median", "inferences/s",
               "x pyfuzzylite batched", "note"]
    table = []
    for r in rows:
        ratio = (r["throughput"] / fl_rate[r["fis"]]) if r["throughput"] and r["fis"] in fl_rate \
            else None
        table.append([r["fis"], r["engine"], r["mode"], r["dtype"], fmt_count(r["per_call"]),
                      fmt_seconds(r["first_s"]),
                      fmt_seconds(r["median_s"]), fmt_rate(r["throughput"]),
                      fmt_num(ratio) if ratio else "-", r["note"]])

    # ---- agreement -------------------------------------------------------------------------
    ref_key = "pyfuzzylite/batched" if "pyfuzzylite/batched" in outputs else "numpy/reference"
    ref_name = "pyfuzzylite batched" if ref_key == "pyfuzzylite/batched" else "numpy reference"
    agree = []

    def add(label, key, target=None, ref=ref_key, rname=ref_name, planned=True):
        if key not in outputs or ref not in outputs:
            if target is not None and planned:
                agree.append([label, rname, "-", "-", "-", "-", f"<= {target:g}",
                              "n/a (not measured)"])
            return
        c = compare(outputs[key], outputs[ref])
        verdict = ""
        if target is not None:
            ok = c["max_abs"] <= target and c["nan_mismatch"] == 0
            verdict = "PASS" if ok else "FAIL"
        agree.append([label, rname, c["n"], fmt_num(c["max_abs"]), fmt_num(c["mean_abs"]),
                      c["nan_mismatch"], f"<= {target:g}" if target is not None else "report",
                      verdict or "-"])

    add("ds_jax float64 Centroid 1000 (levels)", "ds64/Centroid", AGREE_TOL_F64)
    add("ds_jax float32 Centroid 1000 (levels)", "ds32/Centroid")
    add("ds_jax float64 Centroid 1000 (grid)", "ds64/Centroid-grid", AGREE_TOL_F64)
    add("ds_jax float32 Centroid 1000 (grid)", "ds32/Centroid-grid")
    add("ds_jax float64 single jit(f)", "ds64/single")
    add("ds_jax float32 single jit(f)", "ds32/single")
    add("ds_jax float64 ExactCentroid (resolution error)", "ds64/ExactCentroid")
    add("ds_jax float32 ExactCentroid", "ds32/ExactCentroid")
    if ref_key != "numpy/reference":
        add("pyfuzzylite batched (numpy 2 sanity)", "pyfuzzylite/batched", AGREE_TOL_F64,
            ref="numpy/reference", rname="numpy reference")
        add("ds_jax float64 Centroid 1000", "ds64/Centroid", ref="numpy/reference",
            rname="numpy reference")
        add("pyfuzzylite single", "pyfuzzylite/single")
    add("scikit-fuzzy batched", "skfuzzy/batched")
    add("scikit-fuzzy single", "skfuzzy/single")
    add("simpful single", "simpful/single")
    for key in ("skfuzzy/batched", "simpful/single", "pyfuzzylite/batched"):
        if "ds64/ExactCentroid" in outputs:
            add(key.replace("/", " ").replace("skfuzzy", "scikit-fuzzy"), key,
                ref="ds64/ExactCentroid", rname="ds_jax float64 ExactCentroid")
    for t in thesis:
        tref = f"{t['id']}/pyfuzzylite"
        add(f"{t['id']}: ds_jax float64", f"{t['id']}/ds64", AGREE_TOL_F64, ref=tref,
            rname="pyfuzzylite batched", planned=plan.thesis_f64 and plan.peers)
        add(f"{t['id']}: ds_jax float32", f"{t['id']}/ds32", ref=tref,
            rname="pyfuzzylite batched")
    agree_headers = ["compared", "against", "N", "max |d|", "mean |d|", "nan mismatch",
                     "target", "verdict"]

    # ---- targets ---------------------------------------------------------------------------
    meta32 = workers.get("float32", {}).get("meta", {})
    backend = meta32.get("backend", "?")
    best32 = [r for r in rows if r["engine"] == "ds_jax" and r["fis"] == BENCH_ID
              and r["dtype"] == "float32" and r["mode"].startswith("batched Centroid")
              and r["throughput"]]
    best = max(best32, key=lambda r: r["throughput"]) if best32 else None
    targets = []
    if best and BENCH_ID in fl_rate and not args.gpu:
        ratio = best["throughput"] / fl_rate[BENCH_ID]
        eq = [r for r in best32 if r["n"] == plan.fl_batched_n]
        eq_txt = (f"; at equal N={fmt_count(plan.fl_batched_n)}: "
                  f"{eq[0]['throughput'] / fl_rate[BENCH_ID]:.0f}x") if eq else ""
        targets.append(["≥ 100× pyfuzzylite batched on the 2-core CPU (bench80, float32)",
                        (f"{ratio:.0f}x (ds_jax {fmt_rate(best['throughput'])}/s at "
                         f"N={fmt_count(best['n'])} vs pyfuzzylite "
                         f"{fmt_rate(fl_rate[BENCH_ID])}/s at N={fmt_count(plan.fl_batched_n)}"
                         f"{eq_txt}; {usable_cpus()} cores)"),
                        "PASS" if ratio >= CPU_TARGET_RATIO else "FAIL"])
    else:
        targets.append(["≥ 100× pyfuzzylite batched on the 2-core CPU (bench80, float32)",
                        "not measured in this run", "n/a"])
    if args.gpu and best and backend == "gpu":
        kind = meta32.get("device_kind", "?")
        verdict = "PASS" if best["throughput"] >= GPU_TARGET_RATE else "FAIL"
        if "H100" not in kind:
            verdict += f" (measured on {kind}, not an H100)"
        targets.append(["≥ 3e8 inferences/s float32 on an H100 (bench80)",
                        f"{fmt_rate(best['throughput'])}/s at N={fmt_count(best['n'])} on {kind}",
                        verdict])
    else:
        why = "no GPU in this run" if not args.gpu else f"JAX backend is {backend}, not gpu"
        targets.append(["≥ 3e8 inferences/s float32 on an H100 (bench80)",
                        f"not measured ({why})", "n/a"])

    # ---- checks / notes --------------------------------------------------------------------
    for dt in ("float32", "float64"):
        w = workers.get(dt)
        if not w:
            continue
        for e in w.get("errors", []):
            errors.append(f"ds_jax {dt}: {e}")
        chk = w.get("checks", {})
        if "exact" in chk:
            notes.append(f"ExactCentroid ({dt}): {chk['exact']}")
        if "sweep" in chk:
            s = chk["sweep"]
            notes.append(
                f"Parameter sweep ({dt}): {s['sets']} parameter sets (floating leaves x (1 + "
                f"{s['eps']:g} U[-1,1]), set 0 unperturbed) x {s['inputs']} inputs; finite "
                f"fraction {s['finite_fraction']:.4f}; set 0 vs unswept "
                f"max |d| = {fmt_num(s['set0_vs_unswept_max_abs'])}; mean std over sets "
                f"{fmt_num(s['mean_std_over_sets'])}.")
    if not thesis:
        notes.append(f"Thesis controllers: no *.fll in {_rel(args.thesis_dir)}; skipped.")
    srcs = {w.get("meta", {}).get("ds_jax_src") for w in workers.values()} - {None}
    if len(srcs) > 1:
        notes.append(f"ds_jax sources changed between the workers (sha1 {sorted(srcs)}): the "
                     f"float32 and float64 rows measure different engine versions.")

    versions = {
        "python": sys.version.split()[0], "numpy": np.__version__,
        "jax": meta32.get("jax") or package_version("jax"),
        "jaxlib": meta32.get("jaxlib") or package_version("jaxlib"),
        "ds_jax": (f"{meta32['ds_jax']} (sources sha1 {meta32.get('ds_jax_src')})"
                   if meta32.get("ds_jax") else "n/a"),
        "pyfuzzylite": package_version("pyfuzzylite"),
        "scikit-fuzzy": package_version("scikit-fuzzy"), "simpful": package_version("simpful"),
    }
    if args.gpu:
        for k in ("pyfuzzylite", "scikit-fuzzy", "simpful"):
            versions.pop(k)
    vtxt = ", ".join(f"{k} {v}" for k, v in versions.items() if v)
    devices = meta32.get("devices") or workers.get("float64", {}).get("meta", {}).get("devices")
    tag = args.device_tag or f"{machine_summary()}; JAX devices: {devices or 'n/a'}"
    cmd = "python benchmarks/fuzzy_bench.py " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    mode = " (--quick smoke run: reduced sizes)" if args.quick else ""
    fis_txt = (f"`{_rel(BENCH_PATH)}`: {model.describe()}; min/max/centroid; "
               f"inputs uniform in each range (seed {args.seed}).")
    peer_sizes = "" if args.gpu else (
        f" Peer sizes: pyfuzzylite batched N={plan.fl_batched_n}, single N={plan.fl_single_n};"
        f" scikit-fuzzy batched N={plan.sk_batched_n}, single N={plan.sk_single_n}; simpful "
        f"single N={plan.simpful_n} (the slow single-sample peers use fewer samples than "
        f"pyfuzzylite to keep the run short).")
    timing_txt = (f"Times are wall clock; 'first call' is the first call (for ds_jax: trace + "
                  f"compile + one run), 'median' the median of {args.repeats} further calls "
                  f"(`.block_until_ready()` for JAX); inferences/s = N / median. "
                  f"Single-sample rows: N samples per timed call, fresh samples per call."
                  + peer_sizes)

    md = [f"## Fuzzy inference benchmark ({plan.tag}){mode}", "",
          f"- Machine: {tag}", f"- Date: {utc_now()} (run took {elapsed / 60:.1f} min)",
          f"- Software: {vtxt}", f"- Rerun: `{cmd}`", f"- FIS: {fis_txt}",
          f"- {timing_txt}", "", "### Throughput", "", markdown_table(headers, table), "",
          ("### Agreement (outputs on the same inputs; finite entries; nan mismatch = entries "
           "nan in one only)"), "", markdown_table(agree_headers, agree) if agree else
          "(nothing to compare)", "", "### Targets (from the issue)", "",
          markdown_table(["target", "measured", "verdict"], targets), ""]
    if notes or errors:
        md += ["### Notes", ""] + [f"- {n}" for n in notes] + [f"- FAILED: {e}" for e in errors]
    plain = ["", f"Fuzzy inference benchmark ({plan.tag}){mode}", f"Machine: {tag}",
             f"Software: {vtxt}", f"FIS: {fis_txt}", "", plain_table(headers, table), "",
             "Agreement:", plain_table(agree_headers, agree) if agree else "(none)", "",
             "Targets:", plain_table(["target", "measured", "verdict"], targets), ""]
    plain += [f"note: {n}" for n in notes] + [f"FAILED: {e}" for e in errors]
    return "\n".join(plain), "\n".join(md)


def _rel(p) -> str:
    p = Path(p).resolve()
    try:
        return str(p.relative_to(REPO))
    except ValueError:
        return str(p)


# ---- compile time against the rule base's size (issue 18 item 3) --------------------------
COMPILE_SIZES = [(100, 10), (1_000, 10), (10_000, 10), (100_000, 10), (100, 1_000),
                 (100, 10_000)]


def synthetic_fll(n_rules: int, n_terms: int, kind: str = "mamdani", seed: int = 0) -> str:
    """A generated engine: 2 inputs of ``n_terms`` triangles, ``n_rules`` random 2-input
    and-rules, one output (Mamdani: ``n_terms`` triangles, Centroid 100; TS: constants)."""
    rng = np.random.default_rng(seed)
    c = np.linspace(0.0, 1.0, n_terms)
    w = 1.5 / max(n_terms - 1, 1)
    tri = [f"Triangle {a - w:.9f} {a:.9f} {a + w:.9f}" for a in c]
    out = ["Engine: synthetic"]
    for i in range(2):
        out += [f"InputVariable: x{i}", "  range: 0 1"]
        out += [f"  term: t{t} {tri[t]}" for t in range(n_terms)]
    out += ["OutputVariable: y", "  range: 0 1", "  default: nan"]
    if kind == "mamdani":
        out += ["  aggregation: Maximum", "  defuzzifier: Centroid 100"]
        out += [f"  term: o{t} {tri[t]}" for t in range(n_terms)]
    else:
        out += ["  aggregation: none", "  defuzzifier: WeightedAverage TakagiSugeno"]
        out += [f"  term: o{t} Constant {a:.9f}" for t, a in enumerate(c)]
    out += ["RuleBlock: rules", "  conjunction: Minimum",
            f"  implication: {'Minimum' if kind == 'mamdani' else 'none'}",
            "  activation: General"]
    a, b, o = rng.integers(n_terms, size=(3, n_rules))
    out += [f"  rule: if x0 is t{i} and x1 is t{j} then y is o{k}" for i, j, k in zip(a, b, o)]
    return "\n".join(out) + "\n"


def _compile_worker(n_rules: int, n_terms: int, kind: str) -> int:
    """One size in a fresh process: load, first call (trace + compile + run), next call."""
    text = synthetic_fll(n_rules, n_terms, kind)
    import jax.numpy as jnp

    from ds_jax import fuzzy

    t0 = time.perf_counter()
    eng = fuzzy.load_fll(text)
    t1 = time.perf_counter()
    xs = jnp.asarray(np.random.default_rng(1).random((1024, 2)), jnp.float32)
    g = fuzzy.make_batched_inference(eng)
    p = fuzzy.cast_params(eng.params, jnp.float32)
    t2 = time.perf_counter()
    g(p, xs).block_until_ready()
    t3 = time.perf_counter()
    g(p, xs).block_until_ready()
    t4 = time.perf_counter()
    print(json.dumps({"rules": n_rules, "terms": n_terms, "kind": kind, "load_s": t1 - t0,
                      "first_s": t3 - t2, "next_s": t4 - t3}))
    return 0


def compile_report(timeout: float) -> tuple[str, str]:
    """The compile-time table: each size in its own process (a cold compile)."""
    rows = []
    cases = [(r, t, "mamdani") for r, t in COMPILE_SIZES] + [(100_000, 10, "ts")]
    for r, t, kind in cases:
        cmd = [sys.executable, str(Path(__file__).resolve()), "--compile-worker",
               "--rules", str(r), "--terms", str(t), "--kind", kind]
        print(f"[fuzzy_bench] compile {kind} rules={r} terms={t} ...", file=sys.stderr)
        try:
            res = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
            d = json.loads(res.stdout.strip().splitlines()[-1])
            rows.append([kind, fmt_count(r), fmt_count(t), f"{d['load_s']:.2f}",
                         f"{d['first_s']:.2f}", f"{d['next_s'] * 1e3:.1f}",
                         f"{d['first_s'] - d['next_s']:.2f}"])
        except (subprocess.TimeoutExpired, IndexError, json.JSONDecodeError) as e:
            rows.append([kind, fmt_count(r), fmt_count(t), "-", f"failed: {type(e).__name__}",
                         "-", "-"])
    head = ["engine", "rules", "terms per variable", "load s", "first call s", "next call ms",
            "compile s (first - next)"]
    note = (f"Machine: {machine_summary()}. `make_batched_inference` on 1,024 float32 rows of "
            "a generated engine (2 inputs, random 2-input and-rules, one output; "
            "`synthetic_fll`), each size in a fresh process. The first call traces, compiles "
            "and runs; compile ≈ first − next. Target: ≤ 5 s compile for 100,000 rules. Before "
            "issue 18 (b72483d, same machine): 2,000 rules 0.99 s trace + 3.97 s compile, "
            "100 rules × 300 terms 0.59 + 3.02 s, 5,000 rules 18 s, 20,000 rules or 10,000 terms "
            "minutes (\"very slow compile\"). Rerun: `python benchmarks/fuzzy_bench.py "
            "--compile`.")
    plain = plain_table(head, rows)
    md = "## Fuzzy engine compile time against the rule base\n\n" + markdown_table(head, rows) \
        + "\n\n" + note + "\n"
    return plain, md


def sweep_report(args) -> int:
    """``--sweep-only``: the float32 worker runs the sweep rows alone; section
    ``fuzzy_bench:sweep`` (``fuzzy_bench:sweep-gpu`` with --gpu)."""
    try:
        n_sets, n_in = (int(v) for v in args.sweep_size.lower().split("x"))
    except ValueError:
        raise SystemExit(f"--sweep-size: expected SETSxINPUTS, got {args.sweep_size!r}") from None
    path = Path(args.fis).resolve()
    seed = fis_seed(BENCH_ID, args.seed)
    spec = {"repeats": args.repeats, "chunk": args.chunk or (10**7 if args.gpu else 10**3),
            "bench": {"path": str(path), "seed": seed, "n_max": n_in, "agree_n": 0,
                      "single_n": 0, "evaluate_n": 0, "sizes": [], "chunked": [],
                      "minor": [], "exact_sizes": []},
            "sweep": {"sets": n_sets, "inputs": n_in, "seed": args.seed + 1}, "thesis": []}
    load_start = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="fuzzy_bench_") as tmp:
        w = run_worker("float32", spec, args.worker_timeout, Path(tmp))
    for e in w.get("errors", []):
        print(f"FAILED {e}", file=sys.stderr)
    headers = ["mode", "dtype", "N", "median", "inferences/s", "note"]
    table = [[r["mode"], r["dtype"], fmt_count(r["n"]), fmt_seconds(r["median_s"]),
              fmt_rate(r["throughput"]), r["note"]] for r in w["rows"]]
    print(plain_table(headers, table))
    checks = w.get("checks", {}).get("sweep_batched", {})
    check = checks.get("make_sweep") or checks.get("vmap(make_batched_inference)") or {}
    print(f"checks: {json.dumps(w.get('checks', {}))}")
    if not args.no_write:
        meta = w.get("meta", {})
        cmd = ("python benchmarks/fuzzy_bench.py --sweep-only" + (" --gpu" if args.gpu else "")
               + (f" --sweep-size {args.sweep_size}" if args.sweep_size != "1000x1000" else ""))
        ratio = check.get("rate_ratio_vs_batch")
        body = (f"## Parameter sweeps at batch speed (issue 22)\n\n{utc_now()}, "
                f"{args.device_tag or machine_summary()}; devices {meta.get('devices')}; "
                f"load average at the start {load_start[0]:.2f}. Command: `{cmd}`. "
                f"FIS {_rel(path)}, {n_sets} parameter sets (x(1+{SWEEP_EPS}U)) x {n_in} "
                "inputs. Target: a sweep at >= 50 % of the batch path's rate on the same "
                "number of rows (CPU), >= 3e8/s (H100)."
                + (f" Measured (fuzzy.make_sweep): {100 * ratio:.0f} %." if ratio else "")
                + f" Max |difference| to vmap(vmap(f)): "
                  f"{check.get('max_abs_vs_vmap_vmap')}.\n\n"
                + markdown_table(headers, table) + "\n")
        out = Path(args.out) if args.out else DEFAULT_OUT
        key = "fuzzy_bench:sweep-gpu" if args.gpu else "fuzzy_bench:sweep"
        write_markdown_section(out, key, body)
        print(f"[fuzzy_bench] wrote section {key} to {_rel(out)}", file=sys.stderr)
    return 0 if not w.get("errors") else 1


def main(argv: list[str] | None = None) -> int:
    global BENCH_PATH
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="small sizes (smoke run, < 2 min)")
    ap.add_argument("--gpu", action="store_true",
                    help="ds_jax rows only, large float32 batches (1e6, 1e7); peers skipped")
    ap.add_argument("--peers-only", action="store_true",
                    help="measure the peers only (no ds_jax workers); writes nothing unless "
                         "--out is given")
    ap.add_argument("--device-tag", default=None, help="text naming the machine")
    ap.add_argument("--out", default=None,
                    help=f"markdown file to update (default {_rel(DEFAULT_OUT)})")
    ap.add_argument("--no-write", action="store_true", help="print only, write no markdown")
    ap.add_argument("--fis", default=str(DEFAULT_FIS), help="benchmark FIS (FLL)")
    ap.add_argument("--thesis-dir", default=str(DEFAULT_THESIS_DIR))
    ap.add_argument("--repeats", type=int, default=5, help="timed calls after the first (>= 5)")
    ap.add_argument("--chunk", type=int, default=0,
                    help="ds_jax batch chunk for lax.map (default 1e5 CPU, 1e6 GPU)")
    ap.add_argument("--seed", type=int, default=20210)
    ap.add_argument("--worker-timeout", type=float, default=1500.0)
    ap.add_argument("--wait-quiet", type=float, default=0.0, metavar="SECONDS",
                    help="before measuring, wait up to SECONDS for the 1-minute load average "
                         "to drop below 0.5 x usable cores (shared machines)")
    ap.add_argument("--json", default=None, help="also dump raw rows/checks to this JSON file")
    ap.add_argument("--compile", action="store_true",
                    help="only the compile-time table (rules 100 .. 100,000, terms 10 .. "
                         "10,000), written to its own section")
    ap.add_argument("--sweep-only", action="store_true",
                    help="only the parameter-sweep rows (vmap(vmap(f)), vmap of "
                         "make_batched_inference and the batch path on the same rows), "
                         "float32, written to their own section")
    ap.add_argument("--sweep-size", default="1000x1000", metavar="SETSxINPUTS",
                    help="sets x inputs of --sweep-only (default: %(default)s)")
    # internal
    ap.add_argument("--compile-worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--rules", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--terms", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--kind", default="mamdani", help=argparse.SUPPRESS)
    ap.add_argument("--worker", choices=["ds_jax"], help=argparse.SUPPRESS)
    ap.add_argument("--dtype", choices=["float32", "float64"], help=argparse.SUPPRESS)
    ap.add_argument("--spec", help=argparse.SUPPRESS)
    ap.add_argument("--result", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)

    if args.compile_worker:
        return _compile_worker(args.rules, args.terms, args.kind)
    if args.compile:
        plain, md = compile_report(args.worker_timeout)
        print(plain)
        if not args.no_write:
            out = Path(args.out) if args.out else DEFAULT_OUT
            write_markdown_section(out, "fuzzy_bench:compile", md)
            print(f"[fuzzy_bench] wrote section fuzzy_bench:compile to {_rel(out)}",
                  file=sys.stderr)
        return 0
    if args.sweep_only and not args.worker:
        return sweep_report(args)
    if args.worker:
        spec = json.loads(Path(args.spec).read_text())
        spec["dtype"] = args.dtype
        return _jax_worker(spec, Path(args.result))

    if args.wait_quiet > 0:
        limit = 0.5 * usable_cpus()
        deadline = time.monotonic() + args.wait_quiet
        while os.getloadavg()[0] > limit and time.monotonic() < deadline:
            print(f"[fuzzy_bench] load {os.getloadavg()[0]:.2f} > {limit:.2f}: waiting",
                  file=sys.stderr)
            time.sleep(15)
    t_start = time.perf_counter()
    load_start = os.getloadavg()
    BENCH_PATH = Path(args.fis).resolve()
    plan = make_plan(args)
    model = load_fll_model(BENCH_PATH)
    seed = fis_seed(BENCH_ID, args.seed)
    thesis_dir = Path(args.thesis_dir)
    thesis_files = sorted(thesis_dir.glob("*.fll")) if thesis_dir.is_dir() else []
    thesis = [{"id": p.stem, "path": str(p.resolve()), "seed": fis_seed(p.stem, args.seed),
               "n": plan.thesis_ds_n, "fl_n": plan.thesis_fl_n,
               "agree_n": min(plan.thesis_ds_n, plan.thesis_fl_n or plan.agree_n)}
              for p in thesis_files]
    n_max = max(plan.ds32_plain + plan.ds32_chunked + plan.ds64_plain + plan.ds64_chunked
                + plan.exact32 + plan.exact64 + [plan.fl_batched_n, plan.numpy_ref_n,
                                                       plan.sk_batched_n, plan.evaluate_n,
                                                       (args.repeats + 1) * plan.single_n,
                                                       (plan.sweep or (0, 0))[1]])
    rows: list = []
    outputs: dict = {}
    notes: list = []
    errors: list = []
    workers: dict = {}

    if not args.peers_only:
        base = {"repeats": args.repeats, "chunk": plan.chunk,
                "bench": {"path": str(BENCH_PATH), "seed": seed, "n_max": n_max,
                          "agree_n": plan.agree_n, "single_n": plan.single_n,
                          "evaluate_n": plan.evaluate_n}}
        specs = {
            "float32": dict(base, bench=dict(base["bench"], sizes=plan.ds32_plain,
                                             chunked=plan.ds32_chunked,
                                             minor=plan.ds32_plain,
                                             exact_sizes=plan.exact32),
                            sweep={"sets": plan.sweep[0], "inputs": plan.sweep[1],
                                   "seed": args.seed + 1} if plan.sweep else None,
                            thesis=thesis),
            "float64": dict(base, bench=dict(base["bench"], sizes=plan.ds64_plain,
                                             chunked=plan.ds64_chunked,
                                             minor=plan.ds64_plain[-1:],
                                             exact_sizes=plan.exact64, evaluate_n=0),
                            sweep=None,
                            thesis=[dict(t, n=t["agree_n"]) for t in thesis]
                            if plan.thesis_f64 else []),
        }
        with tempfile.TemporaryDirectory(prefix="fuzzy_bench_") as tmp:
            for dt in ("float32", "float64"):
                print(f"[fuzzy_bench] ds_jax worker {dt} ...", file=sys.stderr)
                workers[dt] = run_worker(dt, specs[dt], args.worker_timeout, Path(tmp))
                print(f"[fuzzy_bench] ds_jax worker {dt} done in {workers[dt]['wall_s']:.0f} s",
                      file=sys.stderr)
        short = {"float32": "ds32", "float64": "ds64"}
        for dt, w in workers.items():
            rows += w["rows"]
            for key, val in w["outputs"].items():
                fis_id, what = key.split("/", 1)
                arr = np.asarray(val, dtype=np.float64)
                if fis_id == BENCH_ID:
                    outputs[f"{short[dt]}/{what}"] = arr
                else:
                    outputs[f"{fis_id}/{short[dt]}"] = arr
        if workers["float32"].get("meta", {}).get("ds_jax") is None:
            notes.append("ds_jax engine unavailable (see FAILED lines); only peers measured.")
    else:
        notes.append("--peers-only: ds_jax not measured.")

    if plan.peers:
        X = make_inputs(model, n_max, seed)
        run_peers(plan, model, X, args.repeats, thesis, rows, outputs, notes, errors)
    else:
        with Guard(errors, "numpy reference"):  # agreement reference when no peers run (--gpu)
            X = make_inputs(model, plan.numpy_ref_n, seed)
            outputs["numpy/reference"] = numpy_reference(model, X)
        notes.append("--gpu: peers skipped; agreement is against this script's numpy reference.")

    if thesis:
        notes.append(
            f"Thesis controllers ({len(thesis)} in {_rel(thesis_dir)}): ds_jax float32 "
            f"N={fmt_count(plan.thesis_ds_n)}"
            + (f", pyfuzzylite batched N={plan.thesis_fl_n}" if plan.peers else "")
            + (f"; the float64 worker evaluates N={thesis[0]['agree_n']} for the agreement table."
               if plan.thesis_f64 and not args.peers_only else "."))
    load_end = os.getloadavg()
    busy = load_start[0] > 0.5 * usable_cpus()  # at the end the load includes this run
    notes.append(f"Load average (1/5/15 min) at start {load_start[0]:.2f}/{load_start[1]:.2f}/"
                 f"{load_start[2]:.2f}, at end {load_end[0]:.2f}/{load_end[1]:.2f}/"
                 f"{load_end[2]:.2f} on {usable_cpus()} usable cores"
                 + ("; other processes shared the CPU, so absolute timings are pessimistic "
                    "and noisy (ratios within the run are less affected)." if busy else "."))

    elapsed = time.perf_counter() - t_start
    plain, md = build_report(args, plan, model, rows, outputs, workers, notes, errors, thesis,
                             elapsed)
    print(plain)
    write = not args.no_write and (args.out is not None or not args.peers_only)
    if write:
        out = Path(args.out) if args.out else DEFAULT_OUT
        write_markdown_section(out, f"fuzzy_bench:{plan.tag}", md)
        print(f"[fuzzy_bench] wrote section fuzzy_bench:{plan.tag} to {_rel(out)}",
              file=sys.stderr)
    if args.json:
        Path(args.json).write_text(json.dumps(
            {"rows": rows, "workers": {k: {kk: vv for kk, vv in v.items() if kk != "outputs"}
                                       for k, v in workers.items()},
             "notes": notes, "errors": errors}, indent=1, default=str))
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
