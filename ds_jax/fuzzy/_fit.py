"""Learning a fuzzy system from data: ``fit`` (ANFIS-class hybrid learning), ``genfis``
and the Mackey-Glass series of Jang (1993).

**The parameter space** (:func:`param_space`). A flat real vector ``θ (D,)`` maps to an
``EngineParams`` such that *any* real vector gives a valid engine and ``θ = 0`` gives the
engine's own parameters:

- locations (vertices, centres, means, inflections, starts/ends, Discrete x's):
  ``v = v₀ + s·θ`` with ``s`` the width of the variable's range (1 where it is not finite);
  the vertices of a term that are ordered in the engine (Triangle, Trapezoid, Rectangle,
  PiShape, SShape/ZShape, Discrete x's) are sorted after the shift, so they stay ordered;
- scales (widths, standard deviations, Bell and Sigmoid slopes): ``v = v₀·exp(θ)``, so
  they keep their sign and never reach 0 (θ is clipped to ±30);
- Discrete membership values and rule weights: ``v = clip(v₀ + θ, 0, max(1, v₀))``;
- Linear / Constant consequents (Takagi-Sugeno): ``v = v₀ + s·θ`` with
  ``s = output width / input width`` for a coefficient and the output width for a constant.

Heights, ranges, defaults, infinite shoulders and zero scales never move.

**The loss** (:func:`make_loss`) is the mean over outputs of the squared error divided by
the target's variance on the training rows (so ``sqrt(loss)`` is the non-dimensional error
index NDEI of a single output); an output that is NaN (no rule fired) or infinite counts
as an error of the output's range width (its target standard deviation where the range
is infinite).

**Hybrid learning** (Jang 1993, §IV): for Takagi-Sugeno outputs (Linear / Constant terms,
WeightedAverage / WeightedSum) the outputs are affine in the consequent parameters for
fixed premises, so every step solves the consequents by least squares on the step's rows
(the design matrix is the Jacobian, exact for every engine semantics) and moves the
premises (and whatever else is trainable) by the optimiser's gradient step.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ._api import Engine, _check_engine, _float_dtype, _real, load_fll, make_batched_inference
from ._structure import EngineParams

# roles of one parameter (docstring): additive, multiplicative, clipped
_ADD, _MUL, _CLIP = 0, 1, 2
_EXP_MAX = 30.0

# per kind: the role of each shape parameter (height excluded) and the indices that form
# one ordered group when they are ordered in the engine
_LOC, _SCALE = "loc", "scale"
_ROLES = {
    "Triangle": ((_LOC,) * 3, (0, 1, 2)),
    "Trapezoid": ((_LOC,) * 4, (0, 1, 2, 3)),
    "Rectangle": ((_LOC,) * 2, (0, 1)),
    "Ramp": ((_LOC,) * 2, ()),
    "Gaussian": ((_LOC, _SCALE), ()),
    "GaussianProduct": ((_LOC, _SCALE, _LOC, _SCALE), ()),
    "Bell": ((_LOC, _SCALE, _SCALE), ()),
    "Sigmoid": ((_LOC, _SCALE), ()),
    "SigmoidDifference": ((_LOC, _SCALE, _SCALE, _LOC), ()),
    "SigmoidProduct": ((_LOC, _SCALE, _SCALE, _LOC), ()),
    "SShape": ((_LOC,) * 2, (0, 1)),
    "ZShape": ((_LOC,) * 2, (0, 1)),
    "PiShape": ((_LOC,) * 4, (0, 1, 2, 3)),
    "Spike": ((_LOC, _SCALE), ()),
    "Cosine": ((_LOC, _SCALE), ()),
    "Concave": ((_LOC,) * 2, ()),
}
TRAINABLE = ("terms", "consequents", "weights")
"""What ``fit(trainable=...)`` may move: premise/output term parameters, Takagi-Sugeno
consequents (Linear/Constant output terms), rule weights."""
CONSEQUENT_KINDS = ("Linear", "Constant")


def _width(rng) -> float:
    lo, hi = (float(v) for v in np.asarray(rng, np.float64))
    w = hi - lo
    return w if math.isfinite(w) and w > 0 else 1.0


@dataclasses.dataclass(frozen=True, eq=False)
class ParamSpace:
    """Static description of the θ ↔ EngineParams map (module docstring); host arrays.

    Attributes:
        base: (L,) float64, every leaf of the engine's params flattened.
        pos: (D,) int, the entry of ``base`` that θ[j] moves.
        role: (D,) int, 0 additive, 1 multiplicative, 2 clipped.
        scale: (D,) additive units; ``hi`` (D,) the upper bound of clipped entries.
        groups: ((G, m) int arrays) entries of ``base`` sorted together after the map.
        consequent: (D,) bool, θ entries that are Takagi-Sugeno consequents.
        labels: (D,) names such as ``inputs.x.low[1]``, ``weights[0][3]``.
    """

    treedef: object
    shapes: tuple
    base: np.ndarray
    pos: np.ndarray
    role: np.ndarray
    scale: np.ndarray
    hi: np.ndarray
    groups: tuple
    consequent: np.ndarray
    labels: tuple

    @property
    def size(self) -> int:
        """D, the length of θ."""
        return int(self.pos.size)

    def to_params(self, theta) -> EngineParams:
        """``θ (D,) -> EngineParams`` of θ's dtype; jit-, vmap- and grad-able."""
        theta = jnp.asarray(theta)
        if theta.shape != (self.size,):
            raise ValueError(f"theta: expected shape ({self.size},), got {theta.shape}")
        dt = theta.dtype if jnp.issubdtype(theta.dtype, jnp.floating) else jnp.float32
        theta = theta.astype(dt)
        flat = jnp.asarray(self.base, dt)
        for r in (_ADD, _MUL, _CLIP):
            sel = np.nonzero(self.role == r)[0]
            if not sel.size:
                continue
            b, t = flat[self.pos[sel]], theta[sel]
            if r == _ADD:
                v = b + jnp.asarray(self.scale[sel], dt) * t
            elif r == _MUL:
                v = b * jnp.exp(jnp.clip(t, -_EXP_MAX, _EXP_MAX))
            else:
                v = jnp.clip(b + t, 0.0, jnp.asarray(self.hi[sel], dt))
            flat = flat.at[self.pos[sel]].set(v)
        for idx in self.groups:
            flat = flat.at[idx].set(jnp.sort(flat[idx], axis=1))
        leaves, start = [], 0
        for shape in self.shapes:
            n = int(np.prod(shape, dtype=int))
            leaves.append(flat[start:start + n].reshape(shape))
            start += n
        return jax.tree_util.tree_unflatten(self.treedef, leaves)


def _trainable_set(trainable) -> frozenset:
    if trainable is None:
        return frozenset(("terms", "consequents"))
    if isinstance(trainable, str):
        trainable = (trainable,)
    try:
        got = frozenset(trainable)
    except TypeError:
        raise TypeError(f"trainable must be a sequence of {list(TRAINABLE)}, got "
                        f"{type(trainable).__name__}") from None
    bad = sorted(str(t) for t in got - set(TRAINABLE))
    if bad or not got:
        raise ValueError(f"trainable must name some of {list(TRAINABLE)}, got "
                         f"{sorted(map(str, got))}")
    return got


def param_space(engine: Engine, trainable=None) -> ParamSpace:
    """The parameter space of ``engine`` (module docstring): θ = 0 gives ``engine.params``.

    Args:
        engine: from :func:`load_fll` or :func:`genfis`.
        trainable: some of ``TRAINABLE`` (default ``("terms", "consequents")``).

    Example:
        >>> space = param_space(eng)                                   # doctest: +SKIP
        >>> p = space.to_params(np.zeros(space.size))  # == eng.params  # doctest: +SKIP
    """
    _check_engine(engine)
    what = _trainable_set(trainable)
    S, P = engine.structure, engine.params
    leaves, treedef = jax.tree_util.tree_flatten(P)
    base_leaves = [np.asarray(leaf, np.float64).ravel() for leaf in leaves]
    offsets = np.cumsum([0] + [b.size for b in base_leaves])
    base = np.concatenate(base_leaves) if base_leaves else np.zeros(0)
    # leaf order of EngineParams: inputs (range, terms...), outputs (range, default,
    # terms...), weights per block
    entries: list[tuple] = []  # (pos, role, scale, hi, consequent, label)
    groups: dict[int, list] = {}
    leaf = 0

    def term_entries(var, vp, start_leaf, in_widths, is_output):
        width = _width(vp.range)
        for t, term in enumerate(var.terms):
            vals = base_leaves[start_leaf + t]
            at = offsets[start_leaf + t]
            label = f"{'outputs' if is_output else 'inputs'}.{var.name}.{term.name}"
            if term.kind in CONSEQUENT_KINDS:
                if "consequents" not in what:
                    continue
                for k, v in enumerate(vals):
                    if not math.isfinite(v):
                        continue
                    s = width / in_widths[k] if (term.kind == "Linear"
                                                 and k < len(in_widths)) else width
                    entries.append((at + k, _ADD, s, 0.0, True, f"{label}[{k}]"))
                continue
            if "terms" not in what:
                continue
            if term.kind == "Discrete":
                n = (len(vals) - 1) // 2
                for k in range(n):
                    entries.append((at + 2 * k, _ADD, width, 0.0, False, f"{label}.x[{k}]"))
                    entries.append((at + 2 * k + 1, _CLIP, 1.0, 1.0, False,
                                    f"{label}.y[{k}]"))
                xs = vals[0:2 * n:2]
                if n > 1 and np.all(np.diff(xs) >= 0):
                    groups.setdefault(n, []).append(at + 2 * np.arange(n))
                continue
            if term.kind not in _ROLES:  # Function: no parameters
                continue
            roles, order = _ROLES[term.kind]
            for k, r in enumerate(roles):
                v = vals[k]
                if not math.isfinite(v) or (r == _SCALE and v == 0.0):
                    continue  # infinite shoulders and zero scales stay
                if r == _LOC:
                    entries.append((at + k, _ADD, width, 0.0, False, f"{label}[{k}]"))
                else:
                    entries.append((at + k, _MUL, 1.0, 0.0, False, f"{label}[{k}]"))
            if order and np.all(np.diff(vals[list(order)]) >= 0):
                groups.setdefault(len(order), []).append(at + np.asarray(order))

    in_widths = [_width(vp.range) for vp in P.inputs]
    for var, vp in zip(S.inputs, P.inputs):
        term_entries(var, vp, leaf + 1, in_widths, False)
        leaf += 1 + len(vp.terms)
    for var, vp in zip(S.outputs, P.outputs):
        term_entries(var, vp, leaf + 2, in_widths, True)
        leaf += 2 + len(vp.terms)
    for b, w in enumerate(P.weights):
        if "weights" in what:
            for r, v in enumerate(base_leaves[leaf]):
                entries.append((offsets[leaf] + r, _CLIP, 1.0, max(1.0, float(v)), False,
                                f"weights[{b}][{r}]"))
        leaf += 1
    cols = list(zip(*entries)) if entries else [[] for _ in range(6)]
    return ParamSpace(
        treedef=treedef, shapes=tuple(tuple(np.shape(leaf)) for leaf in leaves), base=base,
        pos=np.asarray(cols[0], np.int64), role=np.asarray(cols[1], np.int64),
        scale=np.asarray(cols[2], np.float64), hi=np.asarray(cols[3], np.float64),
        groups=tuple(np.asarray(g, np.int64) for g in groups.values()),
        consequent=np.asarray(cols[4], bool), labels=tuple(cols[5]))


# ------------------------------------------------------------------------------ loss
def _targets(engine: Engine, X, y, what: str = "X") -> tuple[np.ndarray, np.ndarray]:
    from ._api import _as_matrix

    Xa = _as_matrix(engine, X)
    ya = _real(y, f"targets y{'' if what == 'X' else ' of ' + what}")
    n_out = len(engine.output_names)
    if ya.ndim == 1 and n_out == 1:
        ya = ya[:, None]
    if ya.ndim != 2 or ya.shape[1] != n_out:
        raise ValueError(f"y must have shape (N, {n_out}) for outputs "
                         f"{list(engine.output_names)} (or (N,) for one output), got {ya.shape}")
    if ya.shape[0] != Xa.shape[0]:
        raise ValueError(f"{what} has {Xa.shape[0]} rows but y has {ya.shape[0]}")
    if not (np.isfinite(Xa).all() and np.isfinite(ya).all()):
        raise ValueError(f"{what} and y must be finite (no NaN or inf)")
    return Xa, ya


def _penalty(engine: Engine, ya: np.ndarray) -> np.ndarray:
    """(n_out,) the error counted for a NaN output: its range width, else the target std."""
    out = []
    for o, vp in enumerate(engine.params.outputs):
        lo, hi = (float(v) for v in np.asarray(vp.range, np.float64))
        w = hi - lo
        out.append(w if math.isfinite(w) and w > 0 else max(float(np.std(ya[:, o])), 1.0))
    return np.asarray(out)


def _loss_fn(g, space: ParamSpace, scale2, penalty):
    """``loss(θ, X, Y, m) -> scalar``: the normalised MSE (module docstring) over the rows
    with ``m`` > 0 (m: (N,) row weights, 0 for padding)."""

    def residual(theta, X, Y):
        # Rows with a NaN or infinite output (no rule fired; 0/0 in a defuzzifier) have NaN
        # gradients inside the engine even where their cotangent is 0, so they are
        # found first and evaluated at a row that is defined instead; their residual
        # is the constant penalty (and the constant error of their other outputs).
        p = space.to_params(theta)
        y0 = jax.lax.stop_gradient(g(p, X))
        nan0 = ~jnp.isfinite(y0)  # NaN (no rule fired) or an infinite Tsukamoto inverse
        bad = nan0.any(axis=1)
        ok_row = jnp.argmax(~bad)
        yhat = g(p, jnp.where(bad[:, None], X[ok_row], X))
        const = jnp.where(nan0, penalty, jnp.where(nan0, 0.0, y0) - Y)
        nan1 = ~jnp.isfinite(yhat)
        live = jnp.where(nan1, penalty, jnp.where(nan1, 0.0, yhat) - Y)
        return jnp.where(bad[:, None], const, live)

    def per_row(theta, X, Y):
        r = residual(theta, X, Y)
        return jnp.mean(r * r / scale2, axis=1)

    def loss(theta, X, Y, m):
        return _mean(per_row(theta, X, Y), m)

    loss.per_row = per_row
    return loss


def _mean(per, m):
    return jnp.sum(m * per) / jnp.maximum(jnp.sum(m), 1.0)


def make_loss(engine: Engine, X, y, trainable=None, *, dtype=None):
    """The loss :func:`fit` minimises, as ``(loss(θ) -> scalar, space)``.

    ``loss`` is pure and differentiable (``jax.grad(loss)``) over the rows ``X`` (N,
    n_inputs), ``y`` (N, n_outputs) or (N,); ``space`` is :func:`param_space`'s, and
    ``loss(zeros(space.size))`` is the error of the engine as it is. ``sqrt(loss)`` is the
    NDEI of a single output (module docstring).
    """
    _check_engine(engine)
    dt = _float_dtype(dtype)
    Xa, ya = _targets(engine, X, y)
    space = param_space(engine, trainable)
    g = make_batched_inference(engine)
    scale2 = jnp.asarray(_scale2(ya), dt)[None]  # (1, n_out)
    base = _loss_fn(g, space, scale2, jnp.asarray(_penalty(engine, ya), dt)[None])
    Xj, yj, m = jnp.asarray(Xa, dt), jnp.asarray(ya, dt), jnp.ones(len(Xa), dt)
    return (lambda theta: base(jnp.asarray(theta, dt), Xj, yj, m)), space


def _scale2(ya: np.ndarray) -> np.ndarray:
    v = np.var(ya, axis=0)
    return np.where(v > 0, v, 1.0)


# ------------------------------------------------------------------------------ fit
def _hybrid_outputs(engine: Engine) -> list[int]:
    """Outputs whose value is affine in their consequents (TS, weighted defuzzifier)."""
    S = engine.structure
    out = []
    for o, v in enumerate(S.outputs):
        if (v.defuzzifier in ("WeightedAverage", "WeightedSum") and v.terms
                and all(t.kind in CONSEQUENT_KINDS for t in v.terms)):
            out.append(o)
    return out


def _solve_consequents(g, space: ParamSpace, theta, X, Y, m, scale2, cons, ridge):
    """θ with its consequent entries ``cons`` replaced by the least-squares solution on
    rows ``m`` > 0 (the outputs are affine in them: y = A θ_c + b)."""
    def f(tc):
        return g(space.to_params(theta.at[cons].set(tc)), X)  # (N, n_out)

    tc0 = theta[cons]
    y0, jvp = jax.linearize(f, tc0)
    A = jax.vmap(jvp, out_axes=-1)(jnp.eye(cons.size, dtype=theta.dtype))  # (N, n_out, C)
    b = y0 - jnp.einsum("noc,c->no", A, tc0)
    ok = jnp.isfinite(y0) & jnp.isfinite(A).all(-1) & (m[:, None] > 0)
    w = jnp.where(ok, 1.0, 0.0) / jnp.sqrt(scale2)  # (N, n_out), normalised like the loss
    Aw = jnp.where(ok[..., None], A, 0.0) * w[..., None]
    rhs = jnp.where(ok, Y - b, 0.0) * w
    Aw, rhs = Aw.reshape(-1, cons.size), rhs.reshape(-1)
    # ridge-regularised normal equations by an SVD-free Cholesky solve (ridge relative to
    # the diagonal's mean keeps it scale-free)
    G = Aw.T @ Aw
    lam = ridge * (jnp.trace(G) / cons.size + 1e-30)
    tc = jnp.linalg.solve(G + lam * jnp.eye(cons.size, dtype=G.dtype), Aw.T @ rhs)
    tc = jnp.where(jnp.isfinite(tc), tc, tc0)
    return theta.at[cons].set(jax.lax.stop_gradient(tc))


@dataclasses.dataclass(frozen=True, eq=False)
class FitResult:
    """What :func:`fit` returns.

    Attributes:
        engine: the input engine with the best parameters (``.to_fll()`` writes it).
        params: its ``EngineParams`` (float64 numpy leaves).
        theta: (D,) float64, the best θ of ``space``.
        space: the :class:`ParamSpace` used.
        history: {"train": (n_seeds, steps), "validation": (n_seeds, steps)} losses per
            step of θ before the step's update (normalised MSE, module docstring; train on
            the step's rows, a minibatch with ``batch_size``; validation NaN without a split).
        best_seed: the seed whose best θ this is (0: started from the engine itself).
        best_step: the step after which it was found (0: before the first step).
        steps: steps run (fewer than asked when every seed stopped early).
        seconds: wall time of the training loop, compile included.
    """

    engine: Engine
    params: EngineParams
    theta: np.ndarray
    space: ParamSpace
    history: dict
    best_seed: int
    best_step: int
    steps: int
    seconds: float

    @property
    def loss(self) -> float:
        """The best loss (validation where there is a split, else train)."""
        h = self.history["validation" if np.isfinite(self.history["validation"]).any()
                         else "train"]
        return float(np.nanmin(h[self.best_seed])) if h.size else float("nan")


def _split(Xa, ya, validation, seed, engine):
    if isinstance(validation, tuple):
        if len(validation) != 2:
            raise ValueError("validation must be a fraction in [0, 1) or a tuple (X_val, y_val)")
        Xv, yv = _targets(engine, validation[0], validation[1], "validation X")
        return Xa, ya, Xv, yv
    if isinstance(validation, bool) or not isinstance(validation, int | float) or not (
            0.0 <= float(validation) < 1.0):
        raise ValueError(f"validation must be a fraction in [0, 1) or a tuple (X_val, y_val), "
                         f"got {validation!r}")
    n_val = round(float(validation) * len(Xa))
    if n_val == 0:
        return Xa, ya, None, None
    if len(Xa) - n_val < 1:
        raise ValueError(f"validation={validation} leaves no training rows of {len(Xa)}")
    perm = np.random.default_rng(seed).permutation(len(Xa))
    v, t = perm[:n_val], perm[n_val:]
    return Xa[t], ya[t], Xa[v], ya[v]


def _positive_int(value, name: str, allow_none: bool = False):
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ValueError(f"{name} must be a positive int{' or None' if allow_none else ''}, "
                         f"got {value!r}")
    return int(value)


def fit(engine: Engine, X, y, *, params: EngineParams | None = None, trainable=None,
        steps: int = 500, optimizer=None,
        learning_rate: float = 0.01, batch_size: int | None = None, validation=0.15,
        patience: int | None = 100, hybrid: bool | None = None, seeds: int = 1,
        init_scale: float = 0.05, seed: int = 0, ridge: float = 1e-9, dtype=None,
        segment: int = 50) -> FitResult:
    """Fits the parameters of ``engine`` to data (Mamdani, Takagi-Sugeno, Tsukamoto).

    Minimises the normalised MSE of :func:`make_loss` over θ of :func:`param_space` (any θ
    is a valid engine) with an optax optimiser, in one jitted program vmapped over
    ``seeds`` starting points (seed 0 is the engine itself, the others θ ~ N(0,
    init_scale²)), keeping the best θ by validation loss (train loss without a split).

    Args:
        engine: the initial engine (:func:`load_fll`, :func:`genfis`), any semantics.
        X: (N, n_inputs) or a mapping name -> (N,); y: (N, n_outputs) or (N,).
        params: the starting parameters instead of ``engine.params`` (same pytree).
        trainable: some of ``TRAINABLE``; default terms and consequents.
        steps: optimiser steps at most.
        optimizer: an ``optax.GradientTransformation``; default ``optax.adam(learning_rate)``.
        batch_size: rows per step (drawn without replacement); None: all training rows.
        validation: fraction of the rows held out (random, ``seed``), 0 for none, or
            ``(X_val, y_val)``.
        patience: stop once no seed improved its validation loss for this many steps
            (checked every ``segment`` steps); None: run every step.
        hybrid: ANFIS hybrid learning (consequents by least squares every step, the rest
            by gradient); None: on when trainable has "consequents" and an output is
            Takagi-Sugeno with a weighted defuzzifier (otherwise ValueError when True).
        seeds: starting points trained together (vmapped).
        ridge: relative ridge of the least-squares solve.
        dtype: float32 or float64 (default: float64 under jax_enable_x64).
        segment: steps per jitted call (between early-stopping checks).

    Returns:
        A :class:`FitResult`.

    Example:
        >>> eng = genfis(X, y, n_terms=2)                               # doctest: +SKIP
        >>> res = fit(eng, X, y, steps=300)                             # doctest: +SKIP
        >>> res.engine.to_fll()                                         # doctest: +SKIP
    """
    import optax

    from ._api import _check_params, _spec

    _check_engine(engine)
    if params is not None:
        _check_params(_spec(engine.params), params, engine.name)
        engine = engine.replace(params=jax.tree.map(lambda a: np.asarray(a, np.float64),
                                                    params))
    dt = _float_dtype(dtype)
    steps = _positive_int(steps, "steps")
    seeds = _positive_int(seeds, "seeds")
    segment = _positive_int(segment, "segment")
    patience = _positive_int(patience, "patience", allow_none=True)
    batch_size = _positive_int(batch_size, "batch_size", allow_none=True)
    for name, v in (("learning_rate", learning_rate), ("init_scale", init_scale),
                    ("ridge", ridge)):
        if isinstance(v, bool) or not isinstance(v, int | float) or not (
                math.isfinite(v) and v >= 0):
            raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
    Xa, ya = _targets(engine, X, y)
    if len(Xa) == 0:
        raise ValueError("X has no rows")
    Xt, yt, Xv, yv = _split(Xa, ya, validation, seed, engine)
    if batch_size is not None and batch_size > len(Xt):
        raise ValueError(f"batch_size={batch_size} exceeds the {len(Xt)} training rows")
    space = param_space(engine, trainable)
    if space.size == 0:
        raise ValueError("nothing to fit: the trainable parameters of this engine are empty")
    cons = np.nonzero(space.consequent)[0]
    can_hybrid = bool(_hybrid_outputs(engine)) and cons.size > 0
    if hybrid and not can_hybrid:
        raise ValueError("hybrid=True needs a Takagi-Sugeno output (Linear/Constant terms, "
                         "WeightedAverage/WeightedSum) and 'consequents' in trainable")
    hybrid = can_hybrid if hybrid is None else bool(hybrid)
    opt = optimizer if optimizer is not None else optax.adam(learning_rate)
    if not hasattr(opt, "init") or not hasattr(opt, "update"):
        raise TypeError(f"optimizer must be an optax.GradientTransformation, got "
                        f"{type(opt).__name__}")

    g = make_batched_inference(engine)
    scale2 = jnp.asarray(_scale2(yt), dt)[None]  # (1, n_out)
    loss = _loss_fn(g, space, scale2, jnp.asarray(_penalty(engine, yt), dt)[None])
    # one evaluation per step over [the step's training rows; the validation rows], so
    # the program holds one shape of the engine (compile time) and both losses come from
    # the same forward pass
    has_val = Xv is not None
    Xv_, yv_ = (Xv, yv) if has_val else (Xt[:0], yt[:0])
    Xt_j, yt_j = jnp.asarray(Xt, dt), jnp.asarray(yt, dt)
    Xv_j, yv_j = jnp.asarray(Xv_, dt), jnp.asarray(yv_, dt)
    n_t, n_b, n_v = len(Xt), batch_size or len(Xt), len(Xv_)
    m_train = jnp.asarray(np.r_[np.ones(n_b), np.zeros(n_v)], dt)
    m_val = jnp.asarray(np.r_[np.zeros(n_b), np.ones(n_v)], dt)
    cons_j = jnp.asarray(cons)
    free = jnp.asarray(~space.consequent if hybrid else np.ones(space.size, bool))
    seg = min(segment, steps)

    def losses(theta, X, Y):
        per = loss.per_row(theta, X, Y)
        return _mean(per, m_train), _mean(per, m_val)

    def one_step(carry, key):
        theta, ost, best, best_theta, best_at, i = carry
        if batch_size is None:
            Xb, yb = Xt_j, yt_j
        else:
            idx = jax.random.choice(key, n_t, (batch_size,), replace=False)
            Xb, yb = Xt_j[idx], yt_j[idx]
        X, Y = jnp.concatenate([Xb, Xv_j]), jnp.concatenate([yb, yv_j])
        if hybrid:
            theta = _solve_consequents(g, space, theta, X, Y, m_train, scale2, cons_j, ridge)
        (lt, lv), grad = jax.value_and_grad(losses, has_aux=True)(theta, X, Y)
        grad = jnp.where(free & jnp.isfinite(grad), grad, 0.0)
        upd, ost_new = opt.update(grad, ost, theta)
        new = theta + jnp.where(free, upd, 0.0).astype(theta.dtype)
        active = i < steps  # the last segment may run past ``steps``: frozen there
        new = jnp.where(active, new, theta)
        ost = jax.tree.map(lambda a, b: jnp.where(active, a, b), ost_new, ost)
        # the losses are those of θ before the update: score that θ
        score = lv if has_val else lt
        score = jnp.where(jnp.isfinite(score), score, jnp.inf)
        better = (score < best) & active
        best = jnp.where(better, score, best)
        best_theta = jnp.where(better, theta, best_theta)
        best_at = jnp.where(better, i, best_at)
        return (new, ost, best, best_theta, best_at, i + 1), (lt, lv if has_val else jnp.nan)

    def run_segment(carry, keys):
        return jax.lax.scan(one_step, carry, keys)

    run = jax.jit(jax.vmap(run_segment))

    key = jax.random.key(seed)
    k_init, k_steps = jax.random.split(key)
    theta0 = init_scale * jax.random.normal(k_init, (seeds, space.size), dt)
    theta0 = theta0.at[0].set(0.0)
    ost0 = jax.vmap(opt.init)(theta0)
    carry = (theta0, ost0, jnp.full((seeds,), jnp.inf, dt), theta0,
             jnp.zeros((seeds,), jnp.int32), jnp.zeros((seeds,), jnp.int32))
    train_h, val_h = [], []
    t0 = time.perf_counter()
    done = 0
    while done < steps:
        keys = jax.random.split(jax.random.fold_in(k_steps, done), (seeds, seg))
        carry, (lt, lv) = run(carry, keys)
        train_h.append(np.asarray(lt, np.float64))
        val_h.append(np.asarray(lv, np.float64))
        done = min(done + seg, steps)
        if patience is not None and has_val and np.all(done - np.asarray(carry[4]) > patience):
            break
    _, _, best, best_theta, best_at, _ = carry
    jax.block_until_ready(best_theta)
    seconds = time.perf_counter() - t0
    s = int(np.argmin(np.asarray(best)))
    theta_best = np.asarray(best_theta[s], np.float64)
    params = jax.tree.map(lambda a: np.asarray(a, np.float64),
                          space.to_params(jnp.asarray(theta_best, jnp.float64)
                                          if jax.config.jax_enable_x64 else theta_best))
    history = {"train": np.concatenate(train_h, axis=1)[:, :done],
               "validation": np.concatenate(val_h, axis=1)[:, :done]}
    return FitResult(engine=engine.replace(params=params), params=params, theta=theta_best,
                     space=space, history=history, best_seed=s,
                     best_step=int(np.asarray(best_at)[s]), steps=done, seconds=seconds)


# ------------------------------------------------------------------------------ genfis
GENFIS_KINDS = ("Bell", "Gaussian", "Triangle")


def _num(v: float) -> str:
    return repr(float(v))


def genfis(X, y, n_terms=2, kind: str = "Bell", *, output: str = "Linear",
           input_names: Sequence[str] | None = None,
           output_names: Sequence[str] | None = None, name: str = "genfis") -> Engine:
    """A grid-partition Takagi-Sugeno engine for data (the idea of MATLAB's genfis1).

    Every input gets ``n_terms`` terms of ``kind`` spread evenly over the data's range
    (neighbours cross at 0.5); one rule per combination of terms (``prod(n_terms)``
    rules, AlgebraicProduct conjunction), each concluding its own ``output`` term
    (``Linear`` coefficients 0 or ``Constant`` at the target mean) of every output,
    WeightedAverage. Start :func:`fit` from it.

    Args:
        X: (N, n_inputs) data; y: (N,) or (N, n_outputs) targets.
        n_terms: an int >= 2, or one per input.
        kind: one of ``GENFIS_KINDS``.
        output: ``"Linear"`` or ``"Constant"``.

    Example:
        >>> eng = genfis(np.random.rand(50, 2), np.random.rand(50), n_terms=3)
        >>> eng.n_rules
        9
    """
    Xa = _real(X, "X")
    ya = _real(y, "y")
    if Xa.ndim != 2 or Xa.shape[0] < 2 or Xa.shape[1] < 1:
        raise ValueError(f"X must have shape (N, n_inputs) with N >= 2, got {Xa.shape}")
    if ya.ndim == 1:
        ya = ya[:, None]
    if ya.ndim != 2 or ya.shape[0] != Xa.shape[0]:
        raise ValueError(f"y must have shape ({Xa.shape[0]},) or ({Xa.shape[0]}, n_outputs), "
                         f"got {np.shape(y)}")
    if not (np.isfinite(Xa).all() and np.isfinite(ya).all()):
        raise ValueError("X and y must be finite (no NaN or inf)")
    n_in, n_out = Xa.shape[1], ya.shape[1]
    counts = [n_terms] * n_in if isinstance(n_terms, int | np.integer) else list(n_terms)
    if len(counts) != n_in or any(isinstance(c, bool) or not isinstance(c, int | np.integer)
                                  or c < 2 for c in counts):
        raise ValueError(f"n_terms must be an int >= 2 or {n_in} such ints, got {n_terms!r}")
    if int(np.prod(counts)) > 100_000:
        raise ValueError(f"n_terms {counts} gives {int(np.prod(counts))} rules (> 100,000)")
    if kind not in GENFIS_KINDS:
        raise ValueError(f"kind must be one of {GENFIS_KINDS}, got {kind!r}")
    if output not in CONSEQUENT_KINDS:
        raise ValueError(f"output must be one of {CONSEQUENT_KINDS}, got {output!r}")
    ins = list(input_names) if input_names is not None else [f"in{i + 1}" for i in range(n_in)]
    outs = (list(output_names) if output_names is not None
            else [f"out{j + 1}" for j in range(n_out)])
    if len(ins) != n_in or len(outs) != n_out or len(set(ins + outs)) != n_in + n_out:
        raise ValueError(f"input_names/output_names must be {n_in}/{n_out} distinct names")
    lines = [f"Engine: {name}"]
    for i, nm in enumerate(ins):
        lo, hi = float(Xa[:, i].min()), float(Xa[:, i].max())
        if hi <= lo:
            raise ValueError(f"input {nm!r} (column {i} of X) is constant; genfis needs a "
                             "range")
        n = counts[i]
        d = (hi - lo) / (n - 1)
        lines += [f"InputVariable: {nm}", "  enabled: true", f"  range: {_num(lo)} {_num(hi)}",
                  "  lock-range: false"]
        for k, c in enumerate(np.linspace(lo, hi, n)):
            if kind == "Bell":  # |x - c| = d/2 gives 0.5
                ps = (c, d / 2, 2.0)
            elif kind == "Gaussian":
                ps = (c, d / 2 / math.sqrt(2 * math.log(2)))
            else:
                ps = (c - d, c, c + d)
            lines.append(f"  term: mf{k + 1} {kind} " + " ".join(_num(p) for p in ps))
    grid = np.stack(np.meshgrid(*[np.arange(n) for n in counts], indexing="ij"),
                    -1).reshape(-1, n_in)
    for j, nm in enumerate(outs):
        lo, hi = float(ya[:, j].min()), float(ya[:, j].max())
        if hi <= lo:
            hi = lo + 1.0
        lines += [f"OutputVariable: {nm}", "  enabled: true",
                  f"  range: {_num(lo)} {_num(hi)}", "  lock-range: false",
                  "  aggregation: none", "  defuzzifier: WeightedAverage TakagiSugeno",
                  "  default: nan", "  lock-previous: false"]
        coef = ("0.0 " * (n_in + 1)).strip() if output == "Linear" else _num(ya[:, j].mean())
        for r in range(len(grid)):
            lines.append(f"  term: r{r + 1} {output} {coef}")
    lines += ["RuleBlock: rules", "  enabled: true", "  conjunction: AlgebraicProduct",
              "  disjunction: none", "  implication: none", "  activation: General"]
    for r, combo in enumerate(grid):
        ante = " and ".join(f"{ins[i]} is mf{k + 1}" for i, k in enumerate(combo))
        cons = " and ".join(f"{o} is r{r + 1}" for o in outs)
        lines.append(f"  rule: if {ante} then {cons}")
    return load_fll("\n".join(lines) + "\n")


# ------------------------------------------------------------------------------ Mackey-Glass
def mackey_glass(t_max: int = 1200, *, tau: float = 17.0, x0: float = 1.2, dt: float = 0.1,
                 a: float = 0.2, b: float = 0.1, power: float = 10.0) -> np.ndarray:
    """The Mackey-Glass series of Jang (1993) at integer times ``t = 0..t_max``.

    dx/dt = a·x(t−τ)/(1 + x(t−τ)^power) − b·x(t), x(0) = x0, x(t < 0) = 0, integrated by
    fourth-order Runge-Kutta with step ``dt``; the delayed values of the stages are the
    series at the step's ends and their mean at its middle (0 while t − τ < 0; ``τ/dt``
    must be an integer).
    float64 numpy.

    Returns:
        (t_max + 1,) x(0), x(1), ..., x(t_max).
    """
    lag = tau / dt
    per = 1.0 / dt
    if not (abs(lag - round(lag)) < 1e-9 and abs(per - round(per)) < 1e-9 and lag >= 1):
        raise ValueError(f"tau/dt ({lag}) and 1/dt ({per}) must be integers, tau >= dt")
    t_max = _positive_int(t_max, "t_max")
    lag, per = round(lag), round(per)
    n = t_max * per
    x = np.zeros(n + 1 + lag)  # x[lag + i] = x(i dt); x(t < 0) = 0
    x[lag] = x0

    def f(xt, xd):
        return a * xd / (1.0 + xd ** power) - b * xt

    for i in range(n):
        xt, xd, xe = x[lag + i], x[i], x[i + 1]
        # the delayed value at the half step: linear interpolation, 0 before t = 0
        xm = 0.5 * (xd + xe) if i >= lag else 0.0
        k1 = f(xt, xd)
        k2 = f(xt + 0.5 * dt * k1, xm)
        k3 = f(xt + 0.5 * dt * k2, xm)
        k4 = f(xt + dt * k3, xe)
        x[lag + i + 1] = xt + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x[lag::per].copy()


def mackey_glass_pairs(series=None, t=range(118, 1118), lags=(18, 12, 6, 0),
                       horizon: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """Jang's (1993) data set: inputs x(t−18), x(t−12), x(t−6), x(t) and target x(t+6) for
    t = 118..1117 (1,000 pairs; the first 500 train, the last 500 test).

    Returns:
        ``(X (len(t), len(lags)), y (len(t),))`` float64.
    """
    t = np.asarray(list(t), np.int64)
    need = int(t.max()) + horizon
    x = mackey_glass(need) if series is None else np.asarray(series, np.float64)
    if x.ndim != 1 or x.size <= need or t.min() - max(lags) < 0:
        raise ValueError(f"series must be 1-D with more than {need} values and t >= max(lags)")
    X = np.stack([x[t - lag] for lag in lags], axis=1)
    return X, x[t + horizon]
