"""Public entry points: ``Engine``, ``load_fll``, ``evaluate``, ``make_inference``,
``make_batched_inference``."""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping

import jax
import jax.numpy as jnp
import numpy as np

from . import _engine, _fll, _packed
from ._structure import EngineParams, Structure, cast_params


def _default_dtype():
    return jnp.float64 if jax.config.jax_enable_x64 else jnp.float32


@dataclasses.dataclass(frozen=True, eq=False)
class Engine:
    """A fuzzy inference system: static ``structure`` plus default numeric ``params``.

    ``params`` is a pytree (``EngineParams``) of term parameter vectors, variable ranges,
    output defaults and rule weights; pass a modified or batched copy to
    :func:`evaluate` / the function of :func:`make_inference` to sweep or differentiate.
    """

    structure: Structure
    params: EngineParams

    @property
    def name(self) -> str:
        return self.structure.name

    @property
    def input_names(self) -> tuple[str, ...]:
        return tuple(v.name for v in self.structure.inputs)

    @property
    def output_names(self) -> tuple[str, ...]:
        return tuple(v.name for v in self.structure.outputs)

    @property
    def n_rules(self) -> int:
        return sum(len(b.rules) for b in self.structure.blocks)

    def input_index(self, name: str) -> int:
        """Index of input ``name``; ValueError listing the inputs otherwise."""
        if name not in self.input_names:
            raise ValueError(f"unknown input {name!r}; inputs are {list(self.input_names)}")
        return self.input_names.index(name)

    def output_index(self, name: str) -> int:
        """Index of output ``name``; ValueError listing the outputs otherwise."""
        if name not in self.output_names:
            raise ValueError(f"unknown output {name!r}; outputs are {list(self.output_names)}")
        return self.output_names.index(name)

    def replace(self, **changes) -> Engine:
        """A copy with ``structure`` and/or ``params`` replaced."""
        return dataclasses.replace(self, **changes)

    def with_defuzzifier(self, name: str, resolution: int | None = None,
                         outputs=None) -> Engine:
        """A copy whose outputs (all, or those named) use defuzzifier ``name``.

        ``ExactCentroid`` (resolution-free, piecewise-linear terms, Minimum or
        AlgebraicProduct implication, Maximum aggregation) and ``CenterAverage`` (Wang's
        centre average of the implied sets' heights) are ds_jax extensions.
        """
        if name not in _engine.DEFUZZIFIERS:
            raise ValueError(f"unknown defuzzifier {name!r}; expected one of "
                             f"{list(_engine.DEFUZZIFIERS)}")
        if resolution is not None and (not isinstance(resolution, int) or not
                                       1 <= resolution <= _fll.MAX_RESOLUTION):
            raise ValueError(f"resolution must be an int in [1, {_fll.MAX_RESOLUTION}], "
                             f"got {resolution!r}")
        names = self.output_names if outputs is None else tuple(outputs)
        for n in names:
            self.output_index(n)
        new = []
        for v, vp in zip(self.structure.outputs, self.params.outputs):
            if v.name in names:
                lo_hi = np.asarray(vp.range, np.float64)
                if name in _fll.INTEGRAL_DEFUZZIFIERS and not np.isfinite(lo_hi).all():
                    raise ValueError(f"{name} integrates over the range of output {v.name!r}, "
                                     f"which is {lo_hi.tolist()}: set a finite range first")
                if name == "ExactCentroid":
                    imps = [b.implication or "Minimum" for b in self.structure.blocks
                            if any(c.var == self.output_index(v.name) for r in b.rules
                                   for c in r.consequents)]
                    why = _engine.exact_centroid_supported(v, imps)
                    if why:
                        raise ValueError(f"ExactCentroid cannot defuzzify output {v.name!r}: "
                                         f"{why}")
                v = dataclasses.replace(v, defuzzifier=name,
                                        resolution=resolution or v.resolution)
            new.append(v)
        return self.replace(structure=dataclasses.replace(self.structure, outputs=tuple(new)))

    def with_operators(self, *, conjunction=None, disjunction=None, implication=None,
                       aggregation=None) -> Engine:
        """A copy with the named operators replaced in every rule block / output."""
        from ._norms import snorm, tnorm

        for n in (conjunction, implication):
            if n is not None:
                tnorm(n)
        for n in (disjunction, aggregation):
            if n is not None:
                snorm(n)
        S = self.structure
        blocks = tuple(dataclasses.replace(
            b, conjunction=conjunction or b.conjunction, disjunction=disjunction or
            b.disjunction, implication=implication or b.implication) for b in S.blocks)
        outs = tuple(dataclasses.replace(v, aggregation=aggregation or v.aggregation)
                     for v in S.outputs)
        return self.replace(structure=dataclasses.replace(S, blocks=blocks, outputs=outs))

    def with_semantics(self, semantics: str) -> Engine:
        """A copy computing under ``semantics`` (``"fuzzylite6"`` or ``"fuzzylite8"``);
        ValueError for another value, or for what pyfuzzylite 8 refuses (an integral
        defuzzifier without aggregation)."""
        from ._structure import check_semantics

        check_semantics(semantics)
        S = self.structure
        why = _fll.fl8_refusal(S.outputs, S.blocks) if semantics == "fuzzylite8" else None
        if why:
            raise ValueError(why[1])
        ins = tuple(dataclasses.replace(v, semantics=semantics) for v in S.inputs)
        outs = tuple(dataclasses.replace(v, semantics=semantics) for v in S.outputs)
        return self.replace(structure=dataclasses.replace(S, inputs=ins, outputs=outs,
                                                          semantics=semantics))

    def to_fll(self, params: EngineParams | None = None) -> str:
        """FLL text (fuzzylite 6 dialect); see :func:`write_fll`."""
        return write_fll(self, params)

    @property
    def sequential(self) -> bool:
        """True when an output locks its previous value, so rows form a sequence."""
        return any(v.lock_previous for v in self.structure.outputs)


def load_fll(path_or_text, default_resolution: int = 100, *,
             duplicate_terms: str = "error", semantics: str = "fuzzylite6") -> Engine:
    """Loads a fuzzylite engine from an ``.fll`` path or FLL text.

    Both dialects are read: fuzzylite 5.x (``activation:`` T-norm, ``accumulation:``) and
    6.x+ (``implication:``, ``aggregation:``, ``activation: General``), detected from the
    text. Function formulas are parsed by ds_jax's own expression parser (never eval).

    Args:
        path_or_text: an ``os.PathLike`` (always a path); a ``str`` without a line break
            that names an existing file or ends in ``.fll`` (a path); any other ``str``
            is FLL text.
        default_resolution: resolution of integral defuzzifiers whose line gives none
            (fuzzylite 5: 200, 6: 100, 7 and pyfuzzylite 8: 1000).
        duplicate_terms: what a variable with two terms of one name means. ``"error"``
            (default) refuses it: fuzzylite 5-7 (C++) binds rules to the first such term,
            pyfuzzylite 8 to the last. ``"first"`` reproduces fuzzylite C++ (its example
            ``juggler.fll`` and its ``.fld`` depend on it), ``"last"`` pyfuzzylite 8.
        semantics: ``"fuzzylite6"`` (default: fuzzylite 6.0, the thesis's era) or
            ``"fuzzylite8"`` (pyfuzzylite 8.0.6 / fuzzylite C++ main), kept in
            ``engine.structure.semantics``; docs/fuzzy.md lists what differs.

    Returns:
        An :class:`Engine`.

    Raises:
        FllError: syntax or semantic error, naming the line and token; a file that is not
            FLL (its content is not quoted), larger than ``MAX_TEXT`` bytes or binary.
        FileNotFoundError: the path does not exist.
        IsADirectoryError: the path is a directory.
        TypeError: ``path_or_text`` is neither a str nor an os.PathLike.
        ValueError: ``semantics`` is not one of ``"fuzzylite6"``, ``"fuzzylite8"``.

    Example:
        >>> eng = load_fll('''Engine: e
        ... InputVariable: x
        ...   range: 0 1
        ...   term: low Triangle 0 0 1
        ...   term: high Triangle 0 1 1
        ... OutputVariable: y
        ...   range: 0 1
        ...   aggregation: Maximum
        ...   defuzzifier: Centroid 100
        ...   term: low Triangle 0 0 1
        ...   term: high Triangle 0 1 1
        ... RuleBlock:
        ...   implication: Minimum
        ...   rule: if x is low then y is low
        ...   rule: if x is high then y is high''')
        >>> eng.input_names, eng.output_names
        (('x',), ('y',))
    """
    structure, params = _fll.parse_fll(path_or_text, default_resolution, duplicate_terms,
                                       semantics)
    return Engine(structure, params)


def write_fll(engine: Engine, params: EngineParams | None = None, dialect: int | None = None,
              path=None) -> str:
    """FLL text of ``engine`` (with ``params`` if given) at full precision; also written
    to ``path`` if given. ``load_fll(write_fll(e))`` reproduces ``e``."""
    _check_engine(engine)
    text = _fll.format_fll(engine.structure, params if params is not None else engine.params,
                           dialect)
    if path is not None:
        from .._util import atomic_text

        atomic_text(path, text)
    return text


read_fld = _fll.read_fld


def _check_engine(engine):
    if not isinstance(engine, Engine):
        raise TypeError(f"engine must be a ds_jax.fuzzy.Engine (from load_fll), got "
                        f"{type(engine).__name__}")


def _spec(params):
    """Hashable ``(treedef, leaf shapes)`` of a params pytree."""
    leaves, treedef = jax.tree_util.tree_flatten(params)
    return treedef, tuple(tuple(np.shape(leaf)) for leaf in leaves)


def _paths(treedef) -> list[str]:
    """``keystr`` of every leaf of ``treedef`` (``.inputs[0].range``, ...)."""
    skeleton = jax.tree_util.tree_unflatten(treedef, list(range(treedef.num_leaves)))
    return [jax.tree_util.keystr(p) for p, _ in
            jax.tree_util.tree_flatten_with_path(skeleton)[0]]


def _check_params(spec, params, name: str):
    """Raises ValueError/TypeError naming the first leaf of ``params`` whose path or shape
    differs from ``spec`` (the engine's own params): params of another engine, or a
    batched pytree passed where one parameter set is expected. Runs at trace time.
    ``spec`` None: no check (internal callers)."""
    if spec is None:
        return
    want_def, want_shapes = spec
    leaves, treedef = jax.tree_util.tree_flatten(params)
    for i, leaf in enumerate(leaves):
        dt = np.dtype(getattr(leaf, "dtype", None) or np.asarray(leaf).dtype)
        if dt.kind not in "biuf":
            raise TypeError(f"params{_paths(treedef)[i]} of engine {name!r} has dtype {dt}; "
                            "parameters must be real numbers")
    shapes = tuple(tuple(np.shape(leaf)) for leaf in leaves)
    if treedef == want_def and shapes == want_shapes:
        return
    # the slow path, for the message: the first leaf whose path or shape differs
    want = list(zip(_paths(want_def), want_shapes))
    got = list(zip(_paths(treedef), shapes))
    for (wp, ws), (gp, gs) in zip(want, got):
        if wp != gp:
            raise ValueError(f"params do not fit engine {name!r}: expected leaf params{wp} "
                             f"(shape {ws}), found params{gp}; pass the params of this "
                             "engine (engine.params, or a copy with the same structure)")
        if gs != ws:
            raise ValueError(f"params{gp} of engine {name!r} has shape {gs}, expected {ws} "
                             "(one parameter set; vmap the function to sweep a batch)")
    if len(got) != len(want):
        wp = want[len(got)][0] if len(got) < len(want) else got[len(want)][0]
        what = "lacks" if len(got) < len(want) else "has an extra"
        raise ValueError(f"params do not fit engine {name!r}: it {what} leaf params{wp} "
                         f"({len(got)} leaves, the engine has {len(want)})")
    raise TypeError(f"params of engine {name!r} must be an EngineParams like "
                    f"engine.params, got {type(params).__name__}")


def make_step(engine: Engine):
    """The jitted stateful step ``step(params, state, x) -> (state, y)`` for one sample.

    ``state`` starts as :func:`init_state`; it carries the previous outputs used by
    ``lock-previous``. ``x`` is (n_inputs,), ``y`` (n_outputs,).
    """
    _check_engine(engine)
    return _stepper(engine.structure, _spec(engine.params))


def _packing(structure: Structure, spec, jitted):
    """``jitted`` itself, or for a large engine (``_engine.large``) a function that checks
    the params against ``spec`` and packs them (``_packed.pack_params``) before calling
    ``jitted``, which was built without a check: the compiled program then takes one array
    per group of terms instead of one per term (compile time independent of the terms)."""
    if not _engine.large(structure):
        return jitted

    @functools.wraps(jitted)
    def packed(params, *args):
        if not _packed.is_packed(params):
            _check_params(spec, params, structure.name)
        return jitted(_packed.pack_params(structure, params), *args)

    return packed


def _inner_spec(structure: Structure, spec):
    """The spec checked inside the jitted function: none where :func:`_packing` checks."""
    return None if _engine.large(structure) else spec


@functools.lru_cache(maxsize=256)
def _stepper(structure: Structure, spec):
    inner = _inner_spec(structure, spec)

    def step(params, state, x):
        _check_params(inner, params, structure.name)
        return _engine.step(structure, params, state, x)

    return _packing(structure, spec, jax.jit(step))


def init_state(engine: Engine, dtype=None):
    """State of a freshly loaded engine (all previous outputs NaN)."""
    _check_engine(engine)
    return _engine.init_state(engine.structure, dtype or _default_dtype())


@functools.lru_cache(maxsize=256)
def _single(structure: Structure, spec=None):
    inner = _inner_spec(structure, spec)

    def f(params, x):
        _check_params(inner, params, structure.name)
        x = jnp.asarray(x)
        state = _engine.init_state(structure, x.dtype)
        return _engine.step(structure, params, state, x)[1]

    return _packing(structure, spec, jax.jit(f))


CENTROID_METHODS = ("grid", "levels")
LEVELS_MIN_BATCH = 2048
BATCH_CHUNK = 2048  # rows per batch-minor chunk on CPU (make_batched_inference, evaluate)


def _with_method(engine: Engine, centroid: str) -> Structure:
    if centroid not in CENTROID_METHODS:
        raise ValueError(f"centroid must be one of {CENTROID_METHODS}, got {centroid!r}")
    return dataclasses.replace(engine.structure, centroid_method=centroid)


def make_inference(engine: Engine, centroid: str = "grid"):
    """The jitted single-sample function ``f(params, x) -> y`` of a fresh engine.

    ``x``: (n_inputs,) in the order of ``engine.input_names``; ``y``: (n_outputs,).
    Pure and stateless (``lock-previous`` has no previous value), so it composes with
    ``jax.vmap`` (batches, parameter sweeps) and ``jax.grad``.

    ``centroid="levels"`` computes Mamdani centroids (Minimum implication, Maximum
    aggregation) from level-set tables built once per parameter set: several times
    faster for large batches that share one parameter set, slower for single calls and
    per-sample parameter sweeps (docs/fuzzy.md). Results are the same grid sum.

    Example:
        >>> import jax
        >>> f = make_inference(eng)                                    # doctest: +SKIP
        >>> batched = jax.jit(jax.vmap(f, in_axes=(None, 0)))          # doctest: +SKIP
    """
    _check_engine(engine)
    return _single(_with_method(engine, centroid), _spec(engine.params))


def _rows(structure: Structure, chunk: int, spec=None):
    """Unjitted ``g(params, xs (N, n_inputs)) -> (N, n_outputs)``, rows independent,
    batch-minor over chunks of ``chunk`` rows (0: one chunk)."""
    n_in, n_out = len(structure.inputs), len(structure.outputs)

    def check(xs):
        if xs.ndim != 2 or xs.shape[1] != n_in:
            raise ValueError(f"xs must have shape (N, {n_in}) (one row per sample, inputs "
                             f"{[v.name for v in structure.inputs]}), got {xs.shape}")

    spec = _inner_spec(structure, spec)
    if not _engine.batch_minor_supported(structure):
        one = _single(structure, spec)

        def vmapped(params, xs):
            xs = jnp.asarray(xs)
            check(xs)
            return jax.vmap(one, in_axes=(None, 0))(params, xs)

        return vmapped

    def block(params, xm):  # x (n_inputs, c), memberships -> (n_outputs, c)
        x, mus = xm
        state = _engine.init_state(structure, x.dtype)
        return _engine.step(structure, params, state, x, memberships=mus or None)[1]

    def g(params, xs):
        # batch-minor: every intermediate is (..., c) with the batch as the minor axis,
        # over chunks of c rows small enough for the caches. The input memberships are
        # computed for the whole batch first: the loop over chunks makes XLA keep them
        # in memory instead of recomputing them in every rule that reads them.
        _check_params(spec, params, structure.name)
        xs = jnp.asarray(xs)
        check(xs)
        n = xs.shape[0]
        if n == 0:
            return jnp.zeros((0, n_out), xs.dtype)
        c = min(n, chunk) if chunk else n
        if n > 1 and c == n:
            c = -(-n // 2)  # two chunks at least: XLA inlines a one-trip loop
        nc = -(-n // c)
        if nc * c > n:  # pad with copies of the last row; their outputs are dropped
            xs = jnp.concatenate([xs, jnp.broadcast_to(xs[-1:], (nc * c - n, n_in))])
        xc = xs.reshape(nc, c, n_in).transpose(0, 2, 1)  # (nc, n_inputs, c)
        if _engine.large(structure):
            mus = {}  # (nc, n_terms, c) memberships could outgrow memory: per chunk
        else:
            mus = _engine.input_memberships(structure, params, xc.transpose(1, 0, 2))
            mus = {i: m.transpose(1, 0, 2) for i, m in mus.items()}  # (nc, n_terms, c)
        ys = jax.lax.map(functools.partial(block, params), (xc, mus))  # (nc, n_out, c)
        return ys.transpose(0, 2, 1).reshape(nc * c, n_out)[:n]

    return g


@functools.lru_cache(maxsize=256)
def _batch_fn(structure: Structure, chunk: int, spec=None):
    return _packing(structure, spec, jax.jit(_rows(structure, chunk, spec)))


def _default_chunk() -> int:
    # CPU: chunks that keep a chunk's (n_rules, chunk) intermediates in cache; other
    # backends take the whole batch at once
    return BATCH_CHUNK if jax.default_backend() == "cpu" else 0


def make_batched_inference(engine: Engine, centroid: str = "grid", chunk: int | None = None):
    """The jitted batch function ``g(params, xs) -> ys`` of a fresh engine.

    ``xs``: (N, n_inputs) in the order of ``engine.input_names``; ``ys``: (N, n_outputs),
    the values of ``jax.vmap(make_inference(engine, centroid), in_axes=(None, 0))``
    (rows are independent; ``lock-previous`` has no previous value) up to rounding in the
    order of the grid sum, computed with the batch as the minor axis of every
    intermediate, which XLA's CPU backend vectorises far better than vmap's
    (N, small) arrays: several times faster on CPU. Engines with an output defuzzified
    by ``ExactCentroid``, ``Bisector`` or a maximum (their per-sample sorts and loops over
    the grid gain nothing) are vmapped. ``params`` is one parameter set (vmap ``g`` over a batched
    params pytree to sweep, or use :func:`make_sweep`, which keeps the batch path's step
    size). Pure, jittable and differentiable like ``make_inference``.

    Args:
        engine: from :func:`load_fll`.
        centroid: ``"grid"`` or ``"levels"``, as in :func:`make_inference`.
        chunk: rows per batch-minor block (a ``lax.map`` over blocks, at least two);
            None: 2048 on CPU, the whole batch on other backends (where the speed-up is
            not measured); 0: the whole batch.

    Example:
        >>> g = make_batched_inference(eng, centroid="levels")          # doctest: +SKIP
        >>> ys = g(eng.params, xs)                   # xs (N, n_inputs)  # doctest: +SKIP
    """
    _check_engine(engine)
    if chunk is None:
        chunk = _default_chunk()
    if isinstance(chunk, bool) or not isinstance(chunk, int | np.integer) or chunk < 0:
        raise ValueError(f"chunk must be a non-negative int (0: no chunking) or None, "
                         f"got {chunk!r}")
    return _batch_fn(_with_method(engine, centroid), int(chunk), _spec(engine.params))


def _sweep_rows(structure: Structure, chunk: int, spec=None):
    """Unjitted ``s(stacked, xs (N, n_inputs)) -> (n_sets, N, n_outputs)``: groups of
    ``k = chunk // N`` parameter sets (at least 1) vmapped over the batch-minor function,
    a ``lax.map`` over the groups, so each step holds (k, ..., N) intermediates, about
    ``chunk`` columns as the batch path's chunks do."""
    inner = _rows(structure, chunk, spec)

    def s(stacked, xs):
        leaves = jax.tree_util.tree_leaves(stacked)
        if not leaves or any(jnp.ndim(a) == 0 for a in leaves):
            raise ValueError("stacked params must have a leading axis of parameter sets on "
                             "every leaf (e.g. jax.vmap(space.to_params)(thetas))")
        sizes = {int(jnp.shape(a)[0]) for a in leaves}
        if len(sizes) != 1:
            raise ValueError(f"every leaf of the stacked params needs the same number of "
                             f"parameter sets (leading axis), got sizes {sorted(sizes)}")
        (n_sets,) = sizes
        xs = jnp.asarray(xs)
        n = max(int(xs.shape[0]) if xs.ndim else 1, 1)
        k = max(1, min(n_sets, chunk // n)) if chunk else n_sets
        groups = -(-n_sets // k)
        pad = groups * k - n_sets

        def regroup(a):
            a = jnp.asarray(a)
            if pad:  # copies of the last set; their outputs are dropped
                a = jnp.concatenate([a, jnp.broadcast_to(a[-1:], (pad,) + a.shape[1:])])
            return a.reshape((groups, k) + a.shape[1:])

        grouped = jax.tree.map(regroup, stacked)

        def one(pg):
            return jax.vmap(inner, in_axes=(0, None))(pg, xs)

        if groups == 1:
            ys = one(jax.tree.map(lambda a: a[0], grouped))[None]
        else:
            ys = jax.lax.map(one, grouped)
        return ys.reshape((groups * k,) + ys.shape[2:])[:n_sets]

    return s


@functools.lru_cache(maxsize=256)
def _sweep_fn(structure: Structure, chunk: int, spec=None):
    if _engine.large(structure):  # params are packed per set: vmap the packing function
        return jax.jit(jax.vmap(_batch_fn(structure, chunk, spec), in_axes=(0, None)))
    return jax.jit(_sweep_rows(structure, chunk, spec))


SWEEP_CHUNK = 32768  # columns (sets x inputs) per step of make_sweep on CPU
SWEEP_CHUNK_GPU = 10**6  # the same elsewhere (H100: 3.3e8/s at 1e6, 2.3e8/s all at once)


def make_sweep(engine: Engine, centroid: str = "grid", chunk: int | None = None):
    """The jitted parameter sweep ``s(stacked_params, xs) -> ys`` of a fresh engine.

    ``stacked_params``: the engine's params pytree with a leading axis of ``n_sets``
    parameter sets on every leaf (``jax.vmap(fuzzy.param_space(eng).to_params)(thetas)``,
    or ``jax.tree.map`` of a stack); ``xs``: (N, n_inputs); ``ys``: (n_sets, N, n_outputs),
    the values of ``jax.vmap(make_batched_inference(engine), in_axes=(0, None))``. On CPU
    the sets are taken in groups of ``chunk // N`` (a ``lax.map`` over groups, each
    vmapped), so every step's intermediates are about ``chunk`` columns wide with the
    inputs as the minor axis, as in the batch path, instead of (n_sets, ..., N) at once.
    Pure, jittable and differentiable.

    Args:
        engine: from :func:`load_fll`.
        centroid: ``"grid"`` or ``"levels"``, as in :func:`make_inference`.
        chunk: columns per step; None: ``SWEEP_CHUNK`` on CPU (bench80, 1,000 sets x 1,000
            inputs: 95 % of the batch path's rate, docs/benchmarks.md ``fuzzy_bench:sweep``),
            ``SWEEP_CHUNK_GPU`` elsewhere (``fuzzy_bench:sweep-gpu``).

    Example:
        >>> s = make_sweep(eng)                                         # doctest: +SKIP
        >>> ys = s(stacked, xs)            # (n_sets, N, n_outputs)      # doctest: +SKIP
    """
    _check_engine(engine)
    if chunk is None:
        chunk = SWEEP_CHUNK if jax.default_backend() == "cpu" else SWEEP_CHUNK_GPU
    if isinstance(chunk, bool) or not isinstance(chunk, int | np.integer) or chunk < 0:
        raise ValueError(f"chunk must be a non-negative int (0: no chunking) or None, "
                         f"got {chunk!r}")
    return _sweep_fn(_with_method(engine, centroid), int(chunk), _spec(engine.params))


@functools.lru_cache(maxsize=256)
def _batched(structure: Structure, sequential: bool, spec=None):
    if sequential:
        inner = _inner_spec(structure, spec)

        def run(params, xs):
            _check_params(inner, params, structure.name)
            state = _engine.init_state(structure, xs.dtype)
            _, ys = jax.lax.scan(functools.partial(_engine.step, structure, params), state, xs)
            return ys

        return _packing(structure, spec, jax.jit(run))
    if jax.default_backend() == "cpu":
        return _batch_fn(structure, BATCH_CHUNK, spec)
    # the batch-minor form is measured on CPU only; elsewhere evaluate keeps vmap
    one = _single(structure, _inner_spec(structure, spec))
    return _packing(structure, spec,
                    jax.jit(lambda params, xs: jax.vmap(one, in_axes=(None, 0))(params, xs)))


def _real(values, what: str) -> np.ndarray:
    """``values`` as a float64 array; TypeError for complex, text or other non-numbers
    (numpy would drop an imaginary part with a warning, or parse numeric strings)."""
    try:
        arr = np.asarray(values)
    except (TypeError, ValueError):  # ragged nested lists
        arr = None
    if arr is not None and arr.dtype.kind == "O":
        try:  # None would become NaN
            arr = None if any(v is None for v in arr.flat) else arr.astype(np.float64)
        except (TypeError, ValueError):
            arr = None
    if arr is not None and arr.dtype.kind == "c":
        raise TypeError(f"{what} are complex ({arr.dtype}); fuzzy inputs are real numbers "
                        "(pass np.real(...) if the real part is meant)")
    if arr is None or arr.dtype.kind not in "biuf":
        raise TypeError(f"{what} must be real numbers, got "
                        f"{type(values).__name__}" + ("" if arr is None else
                                                      f" of dtype {arr.dtype}"))
    return arr.astype(np.float64, copy=False)


def _as_matrix(engine: Engine, inputs) -> np.ndarray:
    names = engine.input_names
    if isinstance(inputs, Mapping):
        unknown = [k for k in inputs if k not in names]
        if unknown:
            raise ValueError(f"unknown input name(s) {unknown}; inputs are {list(names)}")
        missing = [n for n in names if n not in inputs]
        if missing:
            raise ValueError(f"missing input(s) {missing}; inputs are {list(names)}")
        cols = {n: _real(inputs[n], f"values of input {n!r}") for n in names}
        shapes = {n: c.shape for n, c in cols.items()}
        if any(len(sh) > 1 for sh in shapes.values()) or len(set(shapes.values())) > 1:
            raise ValueError("all input columns must have the same length, one shape (N,) "
                             f"(or all scalars), got shapes {shapes}")
        if not names:
            return np.zeros((0, 0))
        return np.stack([np.atleast_1d(cols[n]) for n in names], axis=1)
    arr = _real(inputs, f"inputs (a numeric array of shape (N, {len(names)}) or a mapping "
                        "name -> values)")
    if arr.ndim == 1 and len(names) == 1:
        arr = arr[:, None]
    if arr.ndim != 2 or arr.shape[1] != len(names):
        raise ValueError(f"inputs must have shape (N, {len(names)}) for inputs {list(names)}, "
                         f"got shape {arr.shape}")
    return arr


def _float_dtype(dtype):
    """The computation dtype: a floating dtype (TypeError otherwise, e.g. int, which
    would truncate every output); None: float64 under jax_enable_x64, else float32."""
    if dtype is None:
        return _default_dtype()
    try:
        dt = jnp.dtype(dtype)
    except TypeError:
        raise TypeError(f"dtype must be a floating dtype (jnp.float32, jnp.float64), got "
                        f"{dtype!r}") from None
    if not jnp.issubdtype(dt, jnp.floating):
        raise TypeError(f"dtype must be a floating dtype (jnp.float32, jnp.float64), got "
                        f"{dt}: outputs of the engine are real numbers")
    return dt


def evaluate(engine: Engine, inputs, params: EngineParams | None = None, *,
             nan_policy: str = "raise", dtype=None) -> np.ndarray:
    """Evaluates an engine on a batch of inputs.

    Rows are independent and evaluated in one vectorised call (on CPU the batch-minor
    form of :func:`make_batched_inference`; level-set centroids from LEVELS_MIN_BATCH
    rows on),
    unless an output locks its previous value: then rows form a sequence (the ``.fld``
    convention) and are evaluated in order with ``lax.scan``.

    Args:
        engine: from :func:`load_fll`.
        inputs: (N, n_inputs) array in the order of ``engine.input_names``, or a mapping
            name -> (N,) values.
        params: parameters to use instead of ``engine.params``: the same pytree
            structure and leaf shapes (ValueError naming the first leaf that differs).
        nan_policy: ``"raise"`` (default) refuses NaN inputs; ``"propagate"`` follows
            fuzzylite, whose terms give NaN for NaN, so no rule fires and the output is
            its default (or previous value under lock-previous).
        dtype: computation and output dtype, a floating dtype (TypeError otherwise);
            default float64 when ``jax_enable_x64`` is on, else float32.

    Returns:
        (N, n_outputs) numpy array of ``dtype``.

    Raises:
        TypeError: complex, text or other non-real inputs or params; a dtype that is not
            floating.
        ValueError: wrong input shape or names, columns of a mapping with different
            shapes, NaN inputs under ``nan_policy="raise"``, params of another engine.
    """
    _check_engine(engine)
    if nan_policy not in ("raise", "propagate"):
        raise ValueError(f"nan_policy must be 'raise' or 'propagate', got {nan_policy!r}")
    xs = _as_matrix(engine, inputs)
    if nan_policy == "raise" and np.isnan(xs).any():
        rows, cols = np.nonzero(np.isnan(xs))
        raise ValueError(f"inputs contain NaN (first at row {rows[0]}, input "
                         f"{engine.input_names[cols[0]]!r}); fuzzylite would return NaN/"
                         "defaults there: pass nan_policy='propagate' to get that")
    dtype = _float_dtype(dtype)
    spec = _spec(engine.params)
    if params is not None:
        _check_params(spec, params, engine.name)
    p = params if params is not None else engine.params
    if _engine.large(engine.structure):  # pack on the host first: one cast per group
        p = _packed.pack_params(engine.structure, p)
    p = cast_params(p, dtype)
    method = "levels" if xs.shape[0] >= LEVELS_MIN_BATCH else "grid"
    fn = _batched(_with_method(engine, method), engine.sequential, spec)
    if xs.shape[0] == 0:
        return np.zeros((0, len(engine.output_names)), np.dtype(dtype))
    return np.asarray(fn(p, jnp.asarray(xs, dtype)))
