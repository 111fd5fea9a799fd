"""Distilling a teacher (e.g. a fuzzy model) into an MLP with optax: one jitted scan.

The thesis replaces its per-voxel fuzzy confidence model by a 4-6-1 tansig/purelin net
trained on the teacher's outputs (ch.3 §4.6, Fig.14, eq.12-13; MATLAB's toolbox, 70/15/15
split, MSE 8.21e-4 / 8.21e-4 / 8.16e-4 on train / validation / test). This module is the
generic part: fit an :class:`~ds_jax.nets.MLPParams` to rows ``(x, y)``; the confidence
data set itself lives in :mod:`ds_jax.distil` (it needs ``ds_jax.tank``, and ``nets``
depends on nothing of ours).

Training (all of it inside ``jax.jit``):

* inputs and targets normalised with statistics of the TRAIN rows only
  (:func:`~ds_jax.nets.fit_normaliser`, frozen during training through
  ``optax.multi_transform`` with :func:`~ds_jax.nets.param_labels`);
* Adam with a cosine learning-rate decay over the planned steps, minibatches of a
  fresh permutation every epoch (key ``fold_in(key, epoch)``: the PRNG state is the
  seed's key plus the epoch counter, so a resumed run draws the same batches);
* one ``lax.scan`` over the epochs of a chunk (the batches are an inner ``lax.scan``),
  ``jax.vmap`` over seeds: ``S`` networks train in the same program;
* early stopping on the validation MSE: the best parameters are kept, and a seed whose
  validation MSE has not improved for ``patience`` epochs stops (its state is frozen by
  ``lax.cond``; the host loop ends when every seed has stopped);
* between chunks of ``checkpoint_every`` epochs the whole state (parameters, optax state,
  best parameters, counters, keys, loss history) goes to an atomic checkpoint
  (:func:`~ds_jax.nets.save_checkpoint`); ``resume=True`` continues from it and ends
  with bit-identical parameters (same program, same chunk boundaries, same keys).

Everything runs under ``jax.enable_x64(True)`` with explicit dtypes (``config.dtype``,
float32 by default), so a run gives the same bits whether or not the caller enabled x64.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import pathlib
import time
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import _checkpoint
from ._checkpoint import load_checkpoint, save_checkpoint
from ._mlp import ACTIVATIONS, MLPParams, fit_normaliser, init_mlp, mlp_core, param_labels

DISTIL_FORMAT = "ds_jax.nets.distil"
DISTIL_VERSION = 1
SPLIT_FRACTIONS = (0.70, 0.15, 0.15)  # train / validation / test, ch.3 §4.6
DTYPES = ("float32", "float64")


def _optax():
    try:
        import optax
    except ImportError:
        raise ImportError("training needs optax: pip install 'optax>=0.2.9' (the 'test' or "
                          "'dev' extra of ds_jax)") from None
    return optax


# --------------------------------------------------------------------------- config


def _is_int(v) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Static configuration of :func:`fit_mlp` (hashable: it is a jit static argument).

    Attributes:
        hidden: hidden-layer widths; ``(6,)`` is the thesis's Fig.14 net.
        activation: hidden activation (``"tanh"`` = the thesis's tansig).
        epochs: maximum epochs (passes over the training rows).
        batch_size: rows per Adam step (the remainder of a shuffled epoch is dropped).
        learning_rate: initial Adam step size.
        final_learning_rate: step size reached at the last planned step (cosine decay).
        patience: epochs without a better validation MSE before a seed stops.
        checkpoint_every: epochs per jitted chunk (and between checkpoints).
        dtype: ``"float32"`` or ``"float64"`` for data, parameters and optimiser.
        normaliser: ``"standard"`` or ``"minmax"`` (MATLAB's mapminmax), see
            :func:`~ds_jax.nets.fit_normaliser`.
    """

    hidden: tuple[int, ...] = (6,)
    activation: str = "tanh"
    epochs: int = 60
    batch_size: int = 256
    learning_rate: float = 1e-2
    final_learning_rate: float = 1e-4
    patience: int = 10
    checkpoint_every: int = 5
    dtype: str = "float32"
    normaliser: str = "standard"

    def __post_init__(self):
        try:
            hidden = tuple(self.hidden)
        except TypeError:
            raise TypeError(f"hidden: expected a sequence of positive ints, got "
                            f"{self.hidden!r}") from None
        if not hidden or not all(_is_int(h) and h >= 1 for h in hidden):
            raise ValueError(f"hidden: expected one or more positive ints, got {self.hidden!r}")
        object.__setattr__(self, "hidden", tuple(int(h) for h in hidden))
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"activation: expected one of {sorted(ACTIVATIONS)}, got "
                             f"{self.activation!r}")
        for name in ("epochs", "batch_size", "patience", "checkpoint_every"):
            v = getattr(self, name)
            if not _is_int(v) or v < 1:
                raise ValueError(f"{name}: expected a positive int, got {v!r}")
            object.__setattr__(self, name, int(v))
        for name in ("learning_rate", "final_learning_rate"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (
                    math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: expected a positive finite number, got {v!r}")
            object.__setattr__(self, name, float(v))
        if self.final_learning_rate > self.learning_rate:
            raise ValueError(f"final_learning_rate ({self.final_learning_rate}) must not "
                             f"exceed learning_rate ({self.learning_rate})")
        if self.dtype not in DTYPES:
            raise ValueError(f"dtype: expected one of {DTYPES}, got {self.dtype!r}")
        if self.normaliser not in ("standard", "minmax"):
            raise ValueError(f"normaliser: expected 'standard' or 'minmax', got "
                             f"{self.normaliser!r}")

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["hidden"] = list(self.hidden)
        return d


# ---------------------------------------------------------------------------- state


class Data(NamedTuple):
    """Training and validation rows (in the training dtype)."""

    x_train: jax.Array  # (n_train, n_in) raw inputs
    y_train: jax.Array  # (n_train, n_out) raw targets
    x_val: jax.Array  # (n_val, n_in)
    y_val: jax.Array  # (n_val, n_out)


class TrainState(NamedTuple):
    """The training state of ONE seed (``fit_mlp`` carries a leading seed axis ``S``)."""

    params: MLPParams  # current parameters
    opt_state: Any  # optax state (Adam moments, step count)
    best_params: MLPParams  # parameters of the lowest validation MSE so far
    best_val: jax.Array  # () lowest validation MSE (inf before the first epoch)
    best_epoch: jax.Array  # () int32 epochs trained when best_val was reached (0: none)
    bad_epochs: jax.Array  # () int32 epochs since the last improvement
    epoch: jax.Array  # () int32 epochs trained (stops counting when done)
    done: jax.Array  # () bool early-stopped or out of epochs
    key: jax.Array  # () PRNG key of the seed; epoch e shuffles with fold_in(key, e)
    train_loss: jax.Array  # (epochs,) mean minibatch MSE per epoch (NaN: not trained)
    val_loss: jax.Array  # (epochs,) validation MSE after each epoch (NaN: not trained)


class FitResult(NamedTuple):
    """What :func:`fit_mlp` returns (host values)."""

    params: MLPParams  # best parameters of the best seed (numpy arrays)
    state: TrainState  # final state of every seed, leading axis S (jax arrays)
    seeds: tuple  # the seeds, in the order of the leading axis
    best_seed: int  # index into ``seeds`` of the lowest best_val
    epochs_run: int  # epochs of the host clock (== checkpoint step)
    interrupted: bool  # True when ``stop_after`` ended the run before it finished
    resumed_from: int | None  # checkpoint step resumed from (None: fresh run)
    train_seconds: float  # wall time of this call's training loop (compile included)


# ------------------------------------------------------------------------- helpers


def split_indices(n: int, seed: int, fractions: Sequence[float] = SPLIT_FRACTIONS):
    """Deterministic random train / validation / test split of ``n`` rows.

    Args:
        n: number of rows (>= 3).
        seed: int; the same seed gives the same split (numpy's PCG64 stream of
            ``default_rng([seed, 0x5E1])``, stable across platforms).
        fractions: three non-negative fractions summing to 1 (default 70/15/15).

    Returns:
        ``(train, val, test)`` int64 index arrays, disjoint, covering ``range(n)``;
        ``len(train) = floor(f0 n)``, ``len(val) = floor(f1 n)``, test the rest.

    Example:
        >>> tr, va, te = split_indices(100, 0)
        >>> len(tr), len(va), len(te)
        (70, 15, 15)
    """
    if not _is_int(n) or n < 3:
        raise ValueError(f"n: expected an int >= 3, got {n!r}")
    if not _is_int(seed):
        raise TypeError(f"seed: expected an int, got {type(seed).__name__}")
    f = np.asarray(fractions, dtype=float)
    if f.shape != (3,) or np.any(f < 0) or not np.isfinite(f).all() or abs(f.sum() - 1) > 1e-9:
        raise ValueError(f"fractions: expected three fractions >= 0 summing to 1, got "
                         f"{fractions!r}")
    perm = np.random.default_rng([int(seed) & 0xFFFFFFFF, 0x5E1]).permutation(int(n))
    n_tr, n_va = math.floor(f[0] * n + 1e-9), math.floor(f[1] * n + 1e-9)
    return perm[:n_tr], perm[n_tr:n_tr + n_va], perm[n_tr + n_va:]


def _as_rows(x, y):
    xa = np.asarray(x, dtype=np.float64)
    ya = np.asarray(y, dtype=np.float64)
    if xa.ndim != 2 or xa.shape[0] < 1 or xa.shape[1] < 1:
        raise ValueError(f"x: expected an (N, n_in) array, got shape {xa.shape}")
    if ya.ndim == 1:
        ya = ya[:, None]
    if ya.ndim != 2 or ya.shape[0] != xa.shape[0]:
        raise ValueError(f"y: expected ({xa.shape[0]},) or ({xa.shape[0]}, n_out) targets, "
                         f"got shape {np.shape(y)}")
    if not (np.isfinite(xa).all() and np.isfinite(ya).all()):
        raise ValueError("x, y: expected finite values (found NaN or inf)")
    return xa, ya


def _check_split(split, n):
    try:
        tr, va, te = (np.asarray(s) for s in split)
    except (TypeError, ValueError):
        raise ValueError("split: expected (train, val, test) index arrays "
                         "(split_indices)") from None
    for name, s in (("train", tr), ("val", va), ("test", te)):
        if s.ndim != 1 or not np.issubdtype(s.dtype, np.integer):
            raise ValueError(f"split: {name} indices must be a 1-D int array")
        if s.size and (s.min() < 0 or s.max() >= n):
            raise ValueError(f"split: {name} indices must lie in [0, {n})")
    if tr.size < 1 or va.size < 1:
        raise ValueError("split: expected at least one train and one validation row")
    allidx = np.concatenate([tr, va, te])
    if np.unique(allidx).size != allidx.size:
        raise ValueError("split: train, val and test indices must be disjoint")
    return tr.astype(np.int64), va.astype(np.int64), te.astype(np.int64)


def _check_seeds(seeds) -> tuple[int, ...]:
    if _is_int(seeds):
        seeds = (seeds,)
    try:
        s = tuple(seeds)
    except TypeError:
        raise TypeError(f"seeds: expected an int or a sequence of ints, got {seeds!r}") from None
    if not s or not all(_is_int(v) for v in s):
        raise ValueError(f"seeds: expected one or more ints, got {seeds!r}")
    if len(set(s)) != len(s):
        raise ValueError(f"seeds: expected distinct seeds, got {s}")
    return tuple(int(v) for v in s)


def _fingerprint(*arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _mse(params, x, y):
    e = mlp_core(params, x) - y
    return jnp.mean(e * e)


def _optimizer(config: TrainConfig, steps_per_epoch: int, labels):
    optax = _optax()
    total = config.epochs * steps_per_epoch
    sched = optax.cosine_decay_schedule(
        config.learning_rate, decay_steps=total,
        alpha=config.final_learning_rate / config.learning_rate)
    return optax.multi_transform(
        {"trainable": optax.adam(sched), "frozen": optax.set_to_zero()}, labels)


def _labels(config: TrainConfig, n_in: int, n_out: int):
    # the labels pytree depends only on the structure (layers vs normalisers)
    sizes = (n_in,) + config.hidden + (n_out,)
    shape_tree = jax.eval_shape(lambda k: init_mlp(k, sizes, config.activation),
                                jax.random.key(0))
    return param_labels(shape_tree)


def _init_one(key, x_norm, y_norm, *, config: TrainConfig, n_in: int, n_out: int,
              steps_per_epoch: int) -> TrainState:
    dt = jnp.dtype(config.dtype)
    k_init, k_shuffle = jax.random.split(key)
    sizes = (n_in,) + config.hidden + (n_out,)
    params = init_mlp(k_init, sizes, config.activation, x_norm=x_norm, y_norm=y_norm,
                      dtype=dt)
    opt = _optimizer(config, steps_per_epoch, _labels(config, n_in, n_out))
    nan = jnp.full((config.epochs,), jnp.nan, dt)
    return TrainState(params=params, opt_state=opt.init(params), best_params=params,
                      best_val=jnp.asarray(jnp.inf, dt), best_epoch=jnp.zeros((), jnp.int32),
                      bad_epochs=jnp.zeros((), jnp.int32), epoch=jnp.zeros((), jnp.int32),
                      done=jnp.zeros((), bool), key=k_shuffle, train_loss=nan, val_loss=nan)


@functools.partial(jax.jit, static_argnames=("config", "n_in", "n_out", "steps_per_epoch"))
def _init_states(keys, x_norm, y_norm, *, config, n_in, n_out, steps_per_epoch):
    f = functools.partial(_init_one, config=config, n_in=n_in, n_out=n_out,
                          steps_per_epoch=steps_per_epoch)
    return jax.vmap(f, in_axes=(0, None, None))(keys, x_norm, y_norm)


def _epoch_one(state: TrainState, data: Data, e, *, config: TrainConfig) -> TrainState:
    """One epoch of ONE seed at host-clock epoch ``e`` (identity when stopped)."""
    n_train, n_in = data.x_train.shape
    n_out = data.y_train.shape[1]
    b = config.batch_size
    steps = n_train // b
    opt = _optimizer(config, steps, _labels(config, n_in, n_out))

    def train(st: TrainState) -> TrainState:
        perm = jax.random.permutation(jax.random.fold_in(st.key, e), n_train)
        batches = perm[:steps * b].reshape(steps, b)

        def step(carry, idx):
            params, opt_state = carry
            loss, g = jax.value_and_grad(_mse)(params, data.x_train[idx], data.y_train[idx])
            updates, opt_state = opt.update(g, opt_state, params)
            params = jax.tree.map(lambda p, u: p + u, params, updates)  # optax.apply_updates
            return (params, opt_state), loss

        (params, opt_state), losses = jax.lax.scan(step, (st.params, st.opt_state), batches)
        val = _mse(params, data.x_val, data.y_val)
        better = val < st.best_val
        bad = jnp.where(better, 0, st.bad_epochs + 1).astype(jnp.int32)
        epoch = st.epoch + 1
        best_params = jax.tree.map(lambda new, old: jnp.where(better, new, old), params,
                                   st.best_params)
        done = (bad >= config.patience) | (epoch >= config.epochs) | ~jnp.isfinite(val)
        return st._replace(
            params=params, opt_state=opt_state, best_params=best_params,
            best_val=jnp.where(better, val, st.best_val),
            best_epoch=jnp.where(better, epoch, st.best_epoch).astype(jnp.int32),
            bad_epochs=bad, epoch=epoch, done=done,
            train_loss=st.train_loss.at[e].set(jnp.mean(losses)),
            val_loss=st.val_loss.at[e].set(val))

    return jax.lax.cond(state.done | (e >= config.epochs), lambda st: st, train, state)


@functools.partial(jax.jit, static_argnames=("config", "n_epochs"))
def _run_chunk(states: TrainState, data: Data, start, *, config: TrainConfig,
               n_epochs: int) -> TrainState:
    """``n_epochs`` epochs from host-clock epoch ``start`` for every seed (leading axis)."""

    def one(st):
        def body(st, e):
            return _epoch_one(st, data, e, config=config), None

        st, _ = jax.lax.scan(body, st, start + jnp.arange(n_epochs, dtype=jnp.int32))
        return st

    return jax.vmap(one)(states)


def _meta(config, seeds, fp, n_rows):
    return {"format": DISTIL_FORMAT, "version": DISTIL_VERSION, "config": config.to_dict(),
            "seeds": list(seeds), "data_sha256": fp, "rows": n_rows}


def _check_resume_meta(path, meta, want):
    if not isinstance(meta, dict) or meta.get("format") != DISTIL_FORMAT:
        raise ValueError(f"{str(path)!r} is a ds_jax checkpoint but not a distillation "
                         f"checkpoint (meta format {meta.get('format') if isinstance(meta, dict) else meta!r}, "
                         f"expected {DISTIL_FORMAT!r})")
    if meta.get("version", 0) > DISTIL_VERSION:
        raise ValueError(f"{str(path)!r}: distillation checkpoint version "
                         f"{meta.get('version')} is newer than this ds_jax reads")
    diffs = []
    for k in ("config", "seeds", "data_sha256", "rows"):
        if json.dumps(meta.get(k), sort_keys=True) != json.dumps(want[k], sort_keys=True):
            if k == "config":
                a, b = meta.get(k) or {}, want[k]
                keys = sorted(set(a) | set(b))
                diffs += [f"config.{c}: checkpoint {a.get(c)!r}, now {b.get(c)!r}"
                          for c in keys if a.get(c) != b.get(c)]
            elif k == "data_sha256":
                diffs.append("training data / split differ from the checkpoint's")
            else:
                diffs.append(f"{k}: checkpoint {meta.get(k)!r}, now {want[k]!r}")
    if diffs:
        raise ValueError(f"cannot resume from {str(path)!r}: it was written for another run ("
                         + "; ".join(diffs) + ")")


# ----------------------------------------------------------------------------- fit


def fit_mlp(x, y, split, config: TrainConfig = TrainConfig(), seeds=0, *, checkpoint=None,
            resume: bool = False, stop_after: int | None = None,
            on_checkpoint: Callable[[int, TrainState], None] | None = None) -> FitResult:
    """Fits MLPs (one per seed, vmapped) to rows ``(x, y)`` with early stopping.

    Args:
        x: (N, n_in) raw inputs (finite).
        y: (N,) or (N, n_out) raw targets (the teacher's outputs).
        split: ``(train, val, test)`` row indices (:func:`split_indices`); the test rows
            are not touched here.
        config: :class:`TrainConfig`.
        seeds: an int or a sequence of distinct ints; seed ``s`` initialises with
            ``jax.random.key(s)``. All seeds train in one vmapped program.
        checkpoint: file for atomic checkpoints every ``config.checkpoint_every`` epochs
            (None: no checkpoints).
        resume: continue from ``checkpoint`` (which must exist and match the config,
            seeds, data and split).
        stop_after: end the run after the chunk that reaches this many epochs (a
            planned interruption; the checkpoint is written first). None: run to the end.
        on_checkpoint: called as ``on_checkpoint(epochs_done, states)`` after every
            chunk (after the checkpoint is written); an exception it raises aborts the
            run like a kill would (the checkpoint stays valid).

    Returns:
        :class:`FitResult`.

    Raises:
        ValueError: bad rows, split, seeds, a batch larger than the training rows, a
            missing, truncated, foreign or mismatched checkpoint on resume.

    Example:
        >>> import numpy as np
        >>> x = np.random.default_rng(0).uniform(-1, 1, (400, 2)); y = x[:, 0] * x[:, 1]
        >>> res = fit_mlp(x, y, split_indices(400, 0), TrainConfig(epochs=3, batch_size=32))
        >>> res.params.sizes
        (2, 6, 1)
    """
    if not isinstance(config, TrainConfig):
        raise TypeError(f"config: expected a TrainConfig, got {type(config).__name__}")
    xa, ya = _as_rows(x, y)
    tr, va, _ = _check_split(split, xa.shape[0])
    seeds = _check_seeds(seeds)
    if config.batch_size > tr.size:
        raise ValueError(f"config.batch_size ({config.batch_size}) exceeds the {tr.size} "
                         "training rows")
    if stop_after is not None and (not _is_int(stop_after) or stop_after < 1):
        raise ValueError(f"stop_after: expected a positive int or None, got {stop_after!r}")
    if resume and checkpoint is None:
        raise ValueError("resume=True needs a checkpoint path")
    n_in, n_out = xa.shape[1], ya.shape[1]
    npdt = np.dtype(config.dtype)
    x_tr, y_tr = xa[tr].astype(npdt), ya[tr].astype(npdt)
    x_va, y_va = xa[va].astype(npdt), ya[va].astype(npdt)
    fp = _fingerprint(x_tr, y_tr, x_va, y_va)
    want = _meta(config, seeds, fp, int(xa.shape[0]))
    x_norm = fit_normaliser(x_tr, config.normaliser)
    y_norm = fit_normaliser(y_tr, config.normaliser)
    steps = tr.size // config.batch_size
    if resume:  # the header first: a clear message before any compile
        if not pathlib.Path(checkpoint).exists():
            raise ValueError(f"resume: no checkpoint at {str(checkpoint)!r}")
        header, _ = _checkpoint._read_npz(
            checkpoint, _checkpoint.CHECKPOINT_FORMAT, _checkpoint.CHECKPOINT_VERSION,
            "; expected a training checkpoint")
        _check_resume_meta(checkpoint, header.get("meta"), want)
    t0 = time.perf_counter()
    with jax.enable_x64(True):
        data = Data(jnp.asarray(x_tr), jnp.asarray(y_tr), jnp.asarray(x_va), jnp.asarray(y_va))
        keys = jnp.stack([jax.random.key(s) for s in seeds])
        states = _init_states(keys, x_norm, y_norm, config=config, n_in=n_in, n_out=n_out,
                              steps_per_epoch=steps)
        clock, resumed = 0, None
        if resume:
            states, clock, _ = load_checkpoint(checkpoint, states)
            if clock > config.epochs:
                raise ValueError(f"{str(checkpoint)!r}: step {clock} exceeds the "
                                 f"{config.epochs} epochs of the config")
            resumed = clock
        interrupted = False
        ce = config.checkpoint_every
        while clock < config.epochs and not bool(jnp.all(states.done)):
            n = min(ce - clock % ce, config.epochs - clock)
            states = _run_chunk(states, data, jnp.asarray(clock, jnp.int32), config=config,
                                n_epochs=n)
            clock += n
            if checkpoint is not None:
                save_checkpoint(checkpoint, states, clock, want)
            if on_checkpoint is not None:
                on_checkpoint(clock, states)
            if stop_after is not None and clock >= stop_after and clock < config.epochs \
                    and not bool(jnp.all(states.done)):
                interrupted = True
                break
        jax.block_until_ready(states)
    secs = time.perf_counter() - t0
    best_val = np.asarray(states.best_val, np.float64)
    best = int(np.argmin(np.where(np.isfinite(best_val), best_val, np.inf)))
    params = jax.tree.map(lambda a: np.asarray(a[best]), states.best_params)
    return FitResult(params=params, state=states, seeds=seeds, best_seed=best,
                     epochs_run=clock, interrupted=interrupted, resumed_from=resumed,
                     train_seconds=secs)


_predict = jax.jit(mlp_core)


def mse(params: MLPParams, x, y, *, chunk: int = 1 << 16) -> float:
    """Mean squared error of ``params`` on rows ``(x, y)`` (in the parameters' dtype).

    Args:
        params: :class:`~ds_jax.nets.MLPParams`.
        x: (N, n_in) raw inputs; y: (N,) or (N, n_out) raw targets.
        chunk: rows per evaluation call (bounded memory).

    Returns:
        The MSE over all N rows and outputs, as a Python float (accumulated in float64).
    """
    xa, ya = _as_rows(x, y)
    dt = np.asarray(params.layers[0].w).dtype
    if not _is_int(chunk) or chunk < 1:
        raise ValueError(f"chunk: expected a positive int, got {chunk!r}")
    # every call evaluates blocks of one static size (padded), so one compile serves all
    size = min(int(chunk), 1 << max(10, int(xa.shape[0] - 1).bit_length()))
    with jax.enable_x64(True):
        p = jax.tree.map(jnp.asarray, params)
        tot = 0.0
        for i in range(0, xa.shape[0], size):
            blk = xa[i:i + size].astype(dt)
            n = blk.shape[0]
            if n < size:
                blk = np.concatenate([blk, np.zeros((size - n, blk.shape[1]), dt)])
            yp = np.asarray(_predict(p, jnp.asarray(blk)), np.float64)[:n]
            tot += float(np.sum((yp - ya[i:i + size]) ** 2))
    return tot / ya.size
