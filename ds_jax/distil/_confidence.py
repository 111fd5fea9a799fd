"""Distilling the tank confidence FIS into the thesis's net (``ds-jax distil`` / ``export``).

Thesis ch.3 §4.6: the per-voxel fuzzy confidence model (4 inputs: share of observed voxels
in the neighbourhood, neighbourhood, distance to the nearest observed voxel, sphere
radius; ``ds_jax/tank/confidence.fll``) is replaced by a 4-6-1 tansig/purelin network
(Fig.14, eq.12-13) trained on 40 experiments: 4 tanks (diameters 6, 10, 14.6, 18.25 m) ×
observed shares {1, 20, 40, 60, 99 %} × {grouped, scattered} observed voxels. The rows
are the UNOBSERVED voxels (observed ones are 1 by definition), split 70/15/15. Thesis:
MSE 8.21e-4 (train), 8.21e-4 (validation), 8.16e-4 (test); 0.05 s per voxel for the fuzzy
model against 0.03 s for the net (Figs. 15-16 compare them on the 10 m sphere with 20 %
grouped and scattered observed voxels).

Pieces (``ds_jax/_cli_distil.py`` only parses the command lines' flags):

* :class:`DatasetConfig`, :func:`experiment_case`, :func:`build_dataset`,
  :func:`load_or_build_dataset` — the 40-experiment data set, deterministic given the
  seed (observed masks from ``fold_in(key(seed), k)``), cached as ``.npz``;
* :func:`distil` — build/load the data, split, train (``ds_jax.nets.fit_mlp``: optax
  Adam, one jitted scan per chunk of epochs, vmap over seeds, early stopping,
  checkpoints, resume), report MSE per split, export ONNX, draw Figs. 15-16;
* :func:`export_models` — ONNX of the thesis controllers, the tank confidence and
  relevance FIS and (optionally) a trained net, with an ``index.json``.

Where the thesis is silent (chosen here, stated once):

* voxel size 0.2 m (DESIGN.md erratum 2: 7926 voxels on the 10 m tank ⇔ vs ≈ 0.2 m);
* neighbourhood 1 m for every experiment (the thesis gives none; it is then a
  constant column — the net is valid for that neighbourhood only; ``neighbourhoods``
  adds experiments at other radii);
* grouped voxels = the ``round(share·V)`` voxels nearest a random voxel (a cap),
  scattered = uniform without replacement (``ds_jax.tank.observed_mask``);
* rows split at random (not by experiment), as the thesis's counts suggest;
* training: Adam, cosine decay 1e-2 → 1e-4, minibatch 256, 60 epochs, patience 10
  (the thesis does not say; MATLAB's default would be Levenberg-Marquardt stopping after
  6 validation failures, which optax lacks). With seed 0 the 4-6-1 net reaches a test
  MSE of 7.8e-5, 10× below the thesis's 8.16e-4; other init seeds land at 0.8-2.7e-4
  (local minima of a 37-parameter net), so ``seeds=4`` (vmapped) keeps the best.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import os
import pathlib
import time
import warnings
from typing import NamedTuple

import numpy as np

from .._util import (
    ArtefactWarning,
    atomic_savefig,
    atomic_savez,
    atomic_text,
    output_lock,
)

THESIS_DIAMETERS = (6.0, 10.0, 14.6, 18.25)  # m, ch.3 §4.6
THESIS_SHARES = (0.01, 0.20, 0.40, 0.60, 0.99)  # observed fractions, ch.3 §4.6
MODES = ("grouped", "scattered")
VOXEL_SIZE = 0.2  # m
THESIS_COUNTS = {"points": 539_410, "observed": 270_705, "rows": 268_705,
                 "train": 188_793, "val": 40_456, "test": 40_456, "voxels_10m": 7926}
THESIS_MSE = {"train_mse": 8.21e-4, "val_mse": 8.21e-4, "test_mse": 8.16e-4}
THESIS_SECONDS_PER_VOXEL = {"fuzzy": 0.05, "net": 0.03}
THESIS_COUNT_NOTE = (
    "The thesis's counts are inconsistent: 539,410 - 270,705 = 268,705 rows, but its split "
    "188,793 + 40,456 + 40,456 = 269,705 (70 % of 268,705 is 188,093: a digit slip in the "
    "train count), and 270,705 observed voxels are 50.2 % of its points while the shares "
    "1/20/40/60/99 % average 44 %.")
QUICK_DATASET = {"diameters": (6.0, 10.0), "voxel_size": 0.4}
QUICK_TRAIN = {"epochs": 8, "batch_size": 128, "checkpoint_every": 4, "patience": 8}
FIGURE_CASE = (10.0, 0.20)  # Figs. 15-16: the 10 m sphere with 20 % observed voxels
DATASET_FORMAT = "ds_jax.distil.dataset"
DATASET_VERSION = 1
INDEX_FORMAT = "ds_jax.edge.index"
INDEX_VERSION = 1
_HEADER = "__ds_jax_header__"
FRONTIER_VOXEL = 0.5  # voxel size / neighbourhood above which the far search is exhaustive
INPUT_UNITS = {"share": "1", "neighbourhood": "m", "distance": "m", "radius": "m",
               "confidence": "1"}
INPUT_DESCRIPTIONS = {
    "share": "observed voxels within the neighbourhood / all observed voxels",
    "neighbourhood": "neighbourhood radius used for the share",
    "distance": "distance from the voxel to the nearest observed voxel",
    "radius": "radius of the spherical vessel",
}


def _is_num(v) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)


# ------------------------------------------------------------------------ data set


@dataclasses.dataclass(frozen=True)
class DatasetConfig:
    """The experiments of the distillation data set (defaults: the thesis's 40).

    Attributes:
        diameters: tank diameters [m] (> 0).
        voxel_size: voxel spacing of the predicted grid [m].
        shares: observed fractions in (0, 1).
        modes: subset of ``("grouped", "scattered")``.
        neighbourhoods: neighbourhood radii [m] (> 0); default the tank default, 1 m.
        seed: int; experiment ``k`` draws its observed mask with
            ``jax.random.fold_in(jax.random.key(seed), k)``.
    """

    diameters: tuple = THESIS_DIAMETERS
    voxel_size: float = VOXEL_SIZE
    shares: tuple = THESIS_SHARES
    modes: tuple = MODES
    neighbourhoods: tuple = (1.0,)
    seed: int = 0

    def __post_init__(self):
        for name in ("diameters", "shares", "modes", "neighbourhoods"):
            v = getattr(self, name)
            if isinstance(v, (str, bytes)) or not hasattr(v, "__iter__"):
                raise TypeError(f"{name}: expected a sequence, got {v!r}")
            object.__setattr__(self, name, tuple(v))
            if not getattr(self, name):
                raise ValueError(f"{name}: expected at least one value")
        for name in ("diameters", "neighbourhoods"):
            vals = getattr(self, name)
            if not all(_is_num(d) and math.isfinite(d) and d > 0 for d in vals):
                raise ValueError(f"{name}: expected positive finite numbers [m], got {vals!r}")
            object.__setattr__(self, name, tuple(float(d) for d in vals))
        if not all(_is_num(s) and 0 < s < 1 for s in self.shares):
            raise ValueError(f"shares: expected fractions in (0, 1), got {self.shares!r}")
        object.__setattr__(self, "shares", tuple(float(s) for s in self.shares))
        if not all(m in MODES for m in self.modes) or len(set(self.modes)) != len(self.modes):
            raise ValueError(f"modes: expected distinct values of {MODES}, got {self.modes!r}")
        if not (_is_num(self.voxel_size) and math.isfinite(self.voxel_size)
                and 0 < self.voxel_size <= min(self.diameters) / 2):
            raise ValueError(f"voxel_size: expected 0 < vs <= the smallest radius "
                             f"({min(self.diameters) / 2} m), got {self.voxel_size!r}")
        object.__setattr__(self, "voxel_size", float(self.voxel_size))
        if not isinstance(self.seed, (int, np.integer)) or isinstance(self.seed, bool):
            raise TypeError(f"seed: expected an int, got {type(self.seed).__name__}")
        object.__setattr__(self, "seed", int(self.seed))

    @property
    def experiments(self) -> tuple:
        """``(diameter, share, mode, neighbourhood)`` per experiment, in index order
        (diameter, then mode, then share, then neighbourhood)."""
        return tuple((d, s, m, nb) for d in self.diameters for m in self.modes
                     for s in self.shares for nb in self.neighbourhoods)

    @property
    def capacity(self) -> int:
        """Padded voxel count shared by every tank (one compiled program for all)."""
        from ..tank._grid import grid_size

        return max(grid_size(d / 2, self.voxel_size) for d in self.diameters)

    def to_dict(self) -> dict:
        return {"diameters": list(self.diameters), "voxel_size": self.voxel_size,
                "shares": list(self.shares), "modes": list(self.modes),
                "neighbourhoods": list(self.neighbourhoods), "seed": self.seed}

    def index(self, diameter, share, mode, neighbourhood=None) -> int | None:
        """Index of an experiment (None when the config does not hold it)."""
        nb = self.neighbourhoods[0] if neighbourhood is None else neighbourhood
        for k, (d, s, m, n) in enumerate(self.experiments):
            if abs(d - diameter) < 1e-9 and abs(s - share) < 1e-9 and m == mode and \
                    abs(n - nb) < 1e-9:
                return k
        return None


class Case(NamedTuple):
    """One experiment: a tank grid, its observed voxels and the fuzzy confidence."""

    voxels: np.ndarray  # (V, 3) voxel centres [m] (tank centred at the origin)
    observed: np.ndarray  # (V,) bool
    features: np.ndarray  # (V, 4) float64 FIS inputs (share, nb, distance, radius); 0 if observed
    confidence: np.ndarray  # (V,) float64 fuzzy confidence, 1 on observed voxels
    radius: float  # m


class Dataset(NamedTuple):
    """The distillation rows (one per unobserved voxel of every experiment)."""

    x: np.ndarray  # (N, 4) float64 FIS inputs in INPUT_NAMES order
    y: np.ndarray  # (N,) float64 FIS confidence
    experiment: np.ndarray  # (N,) int32 experiment index
    voxel: np.ndarray  # (N,) int32 voxel index within the experiment's grid
    n_voxels: np.ndarray  # (E,) int64 voxels of each experiment's grid
    n_observed: np.ndarray  # (E,) int64 observed voxels of each experiment
    meta: dict  # config, FLL hash, build time


def _fll_sha256() -> str:
    from ..tank._confidence import FLL_PATH

    return hashlib.sha256(pathlib.Path(FLL_PATH).read_bytes()).hexdigest()


@functools.lru_cache(maxsize=1)
def _fis_batch():
    import jax

    from .. import fuzzy
    from ..tank._confidence import confidence_engine

    return jax.jit(jax.vmap(fuzzy.make_inference(confidence_engine(), centroid="levels"),
                            in_axes=(None, 0)))


def experiment_case(config: DatasetConfig, k: int) -> Case:
    """Grid, observed mask, FIS inputs and fuzzy confidence of experiment ``k``.

    The FIS inputs come from :func:`ds_jax.tank.neighbourhood_stats_core` (exact search)
    and the target from the confidence engine (``make_inference``, the same grid sum as
    :func:`ds_jax.tank.voxel_confidence`), both in float64 whatever the caller's x64
    setting, on grids padded to ``config.capacity`` so all tanks share one program.
    """
    import jax
    import jax.numpy as jnp

    from .. import fuzzy
    from ..tank._confidence import (
        confidence_engine,
        neighbourhood_stats_core,
        observed_mask_core,
    )
    from ..tank._grid import predicted_grid_core

    if not isinstance(config, DatasetConfig):
        raise TypeError(f"config: expected a DatasetConfig, got {type(config).__name__}")
    exps = config.experiments
    if not isinstance(k, (int, np.integer)) or not 0 <= k < len(exps):
        raise ValueError(f"k: expected an experiment index in [0, {len(exps)}), got {k!r}")
    d, share, mode, nb = exps[int(k)]
    r = d / 2
    cap = config.capacity
    with jax.enable_x64(True):
        f64 = jnp.float64
        g = predicted_grid_core(jnp.zeros(3, f64), jnp.asarray(r, f64),
                                jnp.asarray(config.voxel_size, f64), capacity=cap)
        key = jax.random.fold_in(jax.random.key(config.seed), int(k))
        obs = observed_mask_core(key, g.points, g.mask, jnp.asarray(share, f64), mode=mode)
        # the frontier search is exact only for voxels up to ~0.5 neighbourhoods (0.4 m at 1 m measured exact)
        # (ds_jax.tank._confidence: covering radius < FRONTIER·nb/2); coarser grids take
        # the exhaustive nearest-observed search instead of leaving distances infinite
        far = "frontier" if config.voxel_size <= FRONTIER_VOXEL * nb else "all"
        st = neighbourhood_stats_core(g.points, g.mask, obs, jnp.asarray(nb, f64), far=far)
        x = jnp.stack([st.share, jnp.full((cap,), nb, f64), st.distance,
                       jnp.full((cap,), r, f64)], axis=1)  # ch.3 §4.6 inputs, INPUT_NAMES
        eng = confidence_engine()
        y = _fis_batch()(fuzzy.cast_params(eng.params, f64), x)[:, 0]
        mask = np.asarray(g.mask)
        obs_np = np.asarray(obs)[mask]
        feats = np.where(obs_np[:, None], 0.0, np.asarray(x)[mask])
        conf = np.where(obs_np, 1.0, np.asarray(y)[mask])
        if not (np.all(np.isfinite(feats)) and np.all(np.isfinite(conf))):
            raise ValueError(f"experiment {k} {exps[int(k)]}: non-finite FIS inputs or targets "
                             f"(voxel_size {config.voxel_size} m; an observation share that "
                             f"leaves no observed voxel?)")
        return Case(np.asarray(g.points)[mask], obs_np, feats, conf, r)


def build_dataset(config: DatasetConfig = DatasetConfig(), *, log=None) -> Dataset:
    """Builds the distillation rows of every experiment of ``config`` (deterministic).

    Returns:
        :class:`Dataset`; rows ordered by experiment, then voxel index.
    """
    if not isinstance(config, DatasetConfig):
        raise TypeError(f"config: expected a DatasetConfig, got {type(config).__name__}")
    t0 = time.perf_counter()
    xs, ys, es, vs, nv, no = [], [], [], [], [], []
    for k in range(len(config.experiments)):
        c = experiment_case(config, k)
        u = ~c.observed
        idx = np.flatnonzero(u).astype(np.int32)
        xs.append(c.features[u])
        ys.append(c.confidence[u])
        es.append(np.full(idx.size, k, np.int32))
        vs.append(idx)
        nv.append(c.observed.size)
        no.append(int(c.observed.sum()))
        if log is not None and (k + 1) % max(1, len(config.experiments) // 4) == 0:
            log(f"  data set: {k + 1}/{len(config.experiments)} experiments "
                f"({time.perf_counter() - t0:.1f} s)")
    meta = {"format": DATASET_FORMAT, "version": DATASET_VERSION, "config": config.to_dict(),
            "fll_sha256": _fll_sha256(), "build_seconds": time.perf_counter() - t0,
            "input_names": ["share", "neighbourhood", "distance", "radius"]}
    return Dataset(np.concatenate(xs), np.concatenate(ys), np.concatenate(es),
                   np.concatenate(vs), np.asarray(nv, np.int64), np.asarray(no, np.int64), meta)


_ARRAYS = ("x", "y", "experiment", "voxel", "n_voxels", "n_observed")


def _content_sha256(arrays: dict) -> str:
    """sha256 over the data set's arrays (name, dtype, shape and bytes of each, in
    :data:`_ARRAYS` order): stored in the header, checked on every load."""
    h = hashlib.sha256()
    for name in _ARRAYS:
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}:{a.dtype.str}:{a.shape};".encode())
        h.update(memoryview(a).cast("B"))
    return h.hexdigest()


def save_dataset(path, ds: Dataset) -> pathlib.Path:
    """Writes ``ds`` as an ``.npz`` (no pickle) atomically, with a header naming the
    format (``DATASET_FORMAT``) and a sha256 of the arrays (``content_sha256``)."""
    path = pathlib.Path(path)
    arrays = {k: getattr(ds, k) for k in _ARRAYS}
    meta = {**ds.meta, "content_sha256": _content_sha256(arrays)}
    blob = np.frombuffer(json.dumps(meta).encode(), np.uint8)
    atomic_savez(path, **{_HEADER: blob}, **arrays)
    return path


def _dataset_header(path: pathlib.Path):
    """The JSON header of a ds_jax data-set file, or None when ``path`` is not one (not
    an ``.npz``, no ds_jax header, another ds_jax format)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            if _HEADER not in z.files:
                return None
            meta = json.loads(z[_HEADER].tobytes().decode())
    except Exception:  # noqa: BLE001 - whatever it is, it is not a data set of ours
        return None
    return meta if isinstance(meta, dict) and meta.get("format") == DATASET_FORMAT else None


def load_dataset(path) -> Dataset:
    """Reads a data set written by :func:`save_dataset`.

    Raises:
        FileNotFoundError: ``path`` does not exist.
        ValueError: not a ds_jax data set, inconsistent shapes, or arrays that do not match
            the header's ``content_sha256`` (edited after ds_jax wrote it, or written by an
            older ds_jax without the hash).
    """
    path = pathlib.Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            if _HEADER not in z.files:
                raise ValueError("no ds_jax header")
            meta = json.loads(z[_HEADER].tobytes().decode())
            arrs = {k: z[k] for k in _ARRAYS}
    except FileNotFoundError:
        raise
    except Exception as e:  # noqa: BLE001 - every unreadable file is the same error
        raise ValueError(f"{str(path)!r} is not a ds_jax distillation data set ({e})") from None
    if not isinstance(meta, dict) or meta.get("format") != DATASET_FORMAT:
        raise ValueError(f"{str(path)!r} is not a ds_jax distillation data set")
    if arrs["x"].ndim != 2 or arrs["x"].shape[1] != 4 or arrs["y"].shape != arrs["x"].shape[:1]:
        raise ValueError(f"{str(path)!r}: inconsistent array shapes")
    want = meta.pop("content_sha256", None)
    if want is None:
        raise ValueError(f"{str(path)!r}: the data set has no content hash (written by an "
                         f"older ds_jax)")
    if _content_sha256(arrs) != want:
        raise ValueError(f"{str(path)!r}: the arrays do not match the data set's sha256 "
                         f"(edited after ds_jax wrote it?)")
    return Dataset(meta=meta, **arrs)


def load_or_build_dataset(path, config: DatasetConfig, *, log=None) -> tuple[Dataset, bool]:
    """The cached data set at ``path`` if it was built for ``config`` and the current
    ``confidence.fll`` and its arrays match its sha256, else a fresh one (written to
    ``path``). Returns ``(ds, cached)``.

    A ds_jax data set that fails its hash is rebuilt with an
    :class:`~ds_jax._util.ArtefactWarning`; one built for other settings is rebuilt
    silently. A file at ``path`` that is not a ds_jax data set is never overwritten.

    Raises:
        ValueError: ``path`` exists and is not a ds_jax distillation data set (another
            file, a directory, another ds_jax format such as a trained net).
    """
    path = pathlib.Path(path)
    if path.is_dir():
        raise ValueError(f"dataset: {str(path)!r} is a directory; expected a data-set file "
                         f"(.npz)")
    if path.exists():
        if _dataset_header(path) is None:
            raise ValueError(f"dataset: {str(path)!r} exists and is not a ds_jax distillation "
                             f"data set; refusing to overwrite it (choose another file or "
                             f"remove it)")
        try:
            ds = load_dataset(path)
        except ValueError as e:
            warnings.warn(f"rebuilding the data set: {e}", ArtefactWarning, stacklevel=2)
            ds = None
        if ds is not None:
            if ds.meta.get("config") == config.to_dict() and \
                    ds.meta.get("fll_sha256") == _fll_sha256():
                return ds, True
            if log is not None:
                log(f"  rebuilding {path} (it was built for another configuration or "
                    f"confidence.fll)")
    ds = build_dataset(config, log=log)
    save_dataset(path, ds)
    return ds, False


def dataset_counts(ds: Dataset, split) -> dict:
    """Our row counts beside the thesis's (with the note on the thesis's arithmetic)."""
    tr, va, te = split
    ours = {"points": int(ds.n_voxels.sum()), "observed": int(ds.n_observed.sum()),
            "rows": int(ds.x.shape[0]), "train": len(tr), "val": len(va),
            "test": len(te), "experiments": int(ds.n_voxels.size)}
    cfg = ds.meta.get("config", {})
    if 10.0 in cfg.get("diameters", []) and abs(cfg.get("voxel_size", 0) - VOXEL_SIZE) < 1e-12:
        from ..tank._grid import grid_size

        ours["voxels_10m"] = grid_size(5.0, VOXEL_SIZE)
    return {"ours": ours, "thesis": dict(THESIS_COUNTS), "note": THESIS_COUNT_NOTE}


# ------------------------------------------------------------------------- figures


def _lat_lon(p):
    r = np.linalg.norm(p, axis=1)
    return (np.degrees(np.arcsin(np.clip(p[:, 2] / r, -1, 1))),
            np.degrees(np.arctan2(p[:, 1], p[:, 0])))


def net_confidence(params, case: Case) -> np.ndarray:
    """The net's confidence on a case: the net on unobserved voxels, 1 on observed ones."""
    from ..nets import mlp_apply

    y = np.asarray(mlp_apply(params, np.asarray(case.features, np.asarray(
        params.layers[0].w).dtype)), np.float64)[:, 0]
    return np.where(case.observed, 1.0, y)


def plot_figures(out_dir, cases: dict, nets_conf: dict) -> dict:
    """Figs. 15-16 equivalents: fuzzy vs net maps (lat/long) and boxplots of fuzzy − net.

    Args:
        out_dir: folder for ``fig15_maps.png`` and ``fig16_boxplot.png``.
        cases: mode -> :class:`Case` (the 10 m sphere with 20 % observed voxels).
        nets_conf: mode -> (V,) net confidence (:func:`net_confidence`).

    Returns:
        Paths and the statistics of fuzzy − net per mode (unobserved voxels).
    """
    from matplotlib.figure import Figure

    out_dir = pathlib.Path(out_dir)
    modes = list(cases)
    lo = min(min(c.confidence.min(), nets_conf[m].min()) for m, c in cases.items())
    fig = Figure(figsize=(11, 6.5), layout="constrained")
    axes = fig.subplots(2, len(modes), squeeze=False, sharex=True, sharey=True)
    sc = None
    for j, m in enumerate(modes):
        c = cases[m]
        lat, lon = _lat_lon(c.voxels)
        for i, (label, val) in enumerate((("Fuzzy", c.confidence), ("ANN", nets_conf[m]))):
            ax = axes[i, j]
            sc = ax.scatter(lon, lat, c=val, s=3, cmap="viridis", vmin=lo, vmax=1.0,
                            linewidths=0)
            ax.set_title(f"{label}, {m} observed voxels ({c.observed.mean():.0%})")
            if i == 1:
                ax.set_xlabel("longitude [deg]")
            if j == 0:
                ax.set_ylabel("latitude [deg]")
    fig.colorbar(sc, ax=axes, label="confidence degree [0-1]", shrink=0.9)
    fig.suptitle(f"Fuzzy vs ANN confidence, {2 * cases[modes[0]].radius:g} m sphere "
                 "(cf. thesis ch.3 Fig. 15)")
    p15 = out_dir / "fig15_maps.png"
    atomic_savefig(fig, p15, dpi=110)

    stats, diffs = {}, []
    for m in modes:
        u = ~cases[m].observed
        dlt = cases[m].confidence[u] - nets_conf[m][u]
        diffs.append(dlt)
        q1, med, q3 = np.percentile(dlt, [25, 50, 75])
        stats[m] = {"n": int(dlt.size), "mean": float(dlt.mean()), "median": float(med),
                    "q1": float(q1), "q3": float(q3), "min": float(dlt.min()),
                    "max": float(dlt.max()), "mse": float(np.mean(dlt ** 2))}
    fig = Figure(figsize=(6.5, 4.5), layout="constrained")
    ax = fig.subplots()
    ax.boxplot(diffs, tick_labels=[f"{m} ({cases[m].observed.mean():.0%})" for m in modes])
    ax.axhline(0.0, color="0.6", lw=0.8)
    ax.set_ylabel("fuzzy − ANN confidence [0-1 scale]")
    ax.set_xlabel("observed voxels (share of the grid)")
    ax.set_title(f"{2 * cases[modes[0]].radius:g} m sphere, unobserved voxels "
                 "(cf. thesis ch.3 Fig. 16)")
    p16 = out_dir / "fig16_boxplot.png"
    atomic_savefig(fig, p16, dpi=110)
    return {"fig15": str(p15), "fig16": str(p16), "difference": stats}


# -------------------------------------------------------------------------- export


def _fis_ranges() -> dict:
    from ..tank._confidence import confidence_engine

    eng = confidence_engine()
    return {n: [float(v) for v in np.asarray(eng.params.inputs[i].range)]
            for i, n in enumerate(eng.input_names)}


def export_confidence_mlp(params, path, *, input_ranges=None, extra=None):
    """Writes the confidence net as ONNX (x: (N, 4) float32 in INPUT_NAMES order -> y:
    (N, 1)) with a manifest naming the inputs, their ranges and units.

    Args:
        params: a 4-input, 1-output :class:`~ds_jax.nets.MLPParams`.
        path: the ``.onnx`` file (manifest beside it).
        input_ranges: name -> (min, max) the net was trained on (default: the FIS
            universes).
        extra: JSON-serialisable mapping stored in the manifest.
    """
    from .. import edge
    from ..tank._confidence import INPUT_NAMES

    if params.sizes[0] != 4 or params.sizes[-1] != 1:
        raise ValueError(f"params: expected a 4-input, 1-output net, got sizes {params.sizes}")
    fis = _fis_ranges()
    ranges = dict(input_ranges or fis)
    inputs = [{"name": n, "min": ranges[n][0], "max": ranges[n][1], "unit": INPUT_UNITS[n],
               "description": INPUT_DESCRIPTIONS[n] + f" (FIS universe {fis[n][0]:g}..{fis[n][1]:g})"}
              for n in INPUT_NAMES]
    manifest = edge.make_manifest(
        inputs, [{"name": "confidence", "min": 0.0, "max": 1.0, "unit": "1",
                  "description": "confidence degree of an unobserved voxel"}],
        kind="mlp", name="confidence_mlp",
        description="ch.3 §4.6 Fig.14 ANN distilled from ds_jax/tank/confidence.fll; input "
                    "ranges are those of the training data",
        extra={"fis_universes": fis, **dict(extra or {})})
    return edge.export_mlp(params, path, manifest=manifest)


def export_models(out_dir, *, params=None, params_meta=None, inference: str = "product",
                  only=None, log=None) -> dict:
    """Exports the fuzzy engines (and a trained net) to ONNX with ``index.json``.

    Models: ``fuzzy_<name>`` for every thesis controller (``ds_jax.fuzzy.thesis``, with
    ``inference``), ``tank_confidence`` and ``tank_relevance`` (ch.3 §4.6 and Table 2),
    ``confidence_mlp`` when ``params`` is given.

    Args:
        out_dir: folder (created).
        params: trained :class:`~ds_jax.nets.MLPParams` (None: no net).
        params_meta: the meta saved with the params (for the input ranges).
        inference: ``"product"`` or ``"mamdani"`` for the thesis controllers.
        only: iterable of model names to export (None: all).

    Returns:
        The index dict (also written to ``out_dir/index.json``).

    Raises:
        ValueError: unknown names in ``only``.
        ds_jax._util.OutputLockedError: another run is writing ``out_dir``.
    """
    from .. import __version__, edge
    from ..fuzzy import thesis
    from ..tank._confidence import confidence_engine
    from ..tank._fusion import relevance_engine

    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    jobs = {}
    for name in thesis.names():
        jobs[f"fuzzy_{name}"] = ("fuzzy", lambda p, n=name: edge.export_engine(
            thesis.load(n, inference), p), f"ds_jax/fuzzy/thesis/{name}.fll ({inference})")
    jobs["tank_confidence"] = ("fuzzy", lambda p: edge.export_engine(
        confidence_engine(), p, units={k: v for k, v in INPUT_UNITS.items()}),
        "ds_jax/tank/confidence.fll")
    jobs["tank_relevance"] = ("fuzzy", lambda p: edge.export_engine(
        relevance_engine(), p, units={"distance": "m", "relevance": "1"}),
        "ds_jax/tank/relevance.fll")
    if params is not None:
        ranges = (params_meta or {}).get("input_ranges")
        jobs["confidence_mlp"] = ("mlp", lambda p: export_confidence_mlp(
            params, p, input_ranges=ranges), "trained confidence net")
    if only is not None:
        only = list(only)
        bad = sorted(set(only) - set(jobs))
        if bad:
            raise ValueError(f"only: unknown models {bad}; available: {sorted(jobs)}"
                             + ("" if params is not None else
                                " (confidence_mlp needs --params)"))
        jobs = {k: v for k, v in jobs.items() if k in only}
    with output_lock(out):
        entries = []
        for name, (kind, job, source) in jobs.items():
            model_path, man_path = job(out / f"{name}.onnx")
            man = edge.read_manifest(man_path)
            entries.append({"name": name, "kind": kind, "model_file": model_path.name,
                            "manifest_file": man_path.name, "model_sha256": man.model_sha256,
                            "inputs": list(man.input_names), "outputs": list(man.output_names),
                            "source": source})
            if log is not None:
                log(f"  {model_path}")
        index = {"format": INDEX_FORMAT, "version": INDEX_VERSION, "ds_jax_version": __version__,
                 "models": entries}
        atomic_text(out / "index.json", json.dumps(index, indent=2) + "\n")
    return index


# -------------------------------------------------------------------------- distil


def _split_mse(params, ds: Dataset, split) -> dict:
    from ..nets._distil import mse

    return {f"{name}_mse": mse(params, ds.x[idx], ds.y[idx])
            for name, idx in zip(("train", "val", "test"), split)}


def _group_mse(params, ds: Dataset, config: DatasetConfig, test_idx) -> dict:
    """Test MSE by tank diameter and by mode (where the net is weaker)."""
    from ..nets._distil import mse

    exps = config.experiments
    e = ds.experiment[test_idx]
    out = {}
    for key, sel in [(f"d={d:g}m", lambda x, d=d: x[0] == d) for d in config.diameters] + \
                    [(m, lambda x, m=m: x[2] == m) for m in config.modes]:
        ks = np.array([k for k, x in enumerate(exps) if sel(x)])
        rows = test_idx[np.isin(e, ks)]
        if rows.size:
            out[key] = mse(params, ds.x[rows], ds.y[rows])
    return out


def _loadavg():
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:
        return None


def _trained_line(res) -> str:
    """``"trained N epochs in T s: "``; after a resume ``"trained N epochs in this run (M in
    total, resumed at epoch R) in T s: "`` (N = epochs this call ran)."""
    ran = res.epochs_run - (res.resumed_from or 0)
    if res.resumed_from is None:
        return f"trained {ran} epochs in {res.train_seconds:.1f} s: "
    return (f"trained {ran} epochs in this run ({res.epochs_run} in total, resumed at epoch "
            f"{res.resumed_from}) in {res.train_seconds:.1f} s: ")


def distil(out_dir, *, seed: int = 0, quick: bool = False, seeds: int = 1,
           train_config=None, dataset_config=None, dataset_path=None, resume: bool = False,
           stop_after=None, on_checkpoint=None, figures: bool = True, onnx: bool = True,
           log=None) -> dict:
    """Builds the data set, trains the confidence net and writes the results to ``out_dir``.

    Files: ``dataset.npz`` (cache, unless ``dataset_path``), ``checkpoint.npz``,
    ``confidence_mlp.npz`` (:func:`ds_jax.nets.save_params`), ``confidence_mlp.onnx`` (+
    manifest), ``fig15_maps.png``, ``fig16_boxplot.png``, ``metrics.json``.

    Args:
        out_dir: output folder (created).
        seed: data-set seed (observed masks), split seed and first init seed.
        quick: small data set (6 and 10 m tanks at 0.4 m voxels) and 8 epochs (CI).
        seeds: number of init seeds ``seed .. seed + seeds - 1`` trained together (vmap);
            the one with the lowest validation MSE is kept.
        train_config: :class:`ds_jax.nets.TrainConfig` (default: thesis net, see the
            module docstring; ``quick`` shortens it).
        dataset_config: :class:`DatasetConfig` (default: the thesis's 40 experiments;
            its seed is replaced by ``seed``).
        dataset_path: data-set cache file (default ``out_dir/dataset.npz``); reused when
            its settings and sha256 match, rebuilt when it is a ds_jax data set that does
            not, refused when it is any other file.
        resume: continue ``out_dir/checkpoint.npz``.
        stop_after: stop after this many epochs (checkpoint kept; a planned interruption).
        on_checkpoint: callback of :func:`ds_jax.nets.fit_mlp`.
        figures, onnx: write the figures / the ONNX model.
        log: callable for progress lines (None: silent).

    Returns:
        The metrics dict (also ``metrics.json``); ``{"interrupted": True, ...}`` only when
        ``stop_after`` ended the run (no other files then).

    Raises:
        ValueError: bad settings, or a ``dataset_path`` that exists and is not a ds_jax
            distillation data set (it is never overwritten).
        ds_jax._util.OutputLockedError: another run is writing ``out_dir`` (the folder holds
            ``.ds_jax.lock`` while this runs; see :func:`ds_jax._util.output_lock`).
    """
    from ..nets import save_params
    from ..nets._distil import TrainConfig, fit_mlp, split_indices

    t_start = time.perf_counter()
    load0 = _loadavg()
    out = pathlib.Path(out_dir)
    if not isinstance(seeds, int) or isinstance(seeds, bool) or seeds < 1:
        raise ValueError(f"seeds: expected a positive int, got {seeds!r}")
    dcfg = dataset_config or DatasetConfig(**(QUICK_DATASET if quick else {}))
    if not isinstance(dcfg, DatasetConfig):
        raise TypeError(f"dataset_config: expected a DatasetConfig, got {type(dcfg).__name__}")
    dcfg = dataclasses.replace(dcfg, seed=int(seed))
    tcfg = train_config or TrainConfig(**(QUICK_TRAIN if quick else {}))
    say = log or (lambda *_: None)

    with output_lock(out):  # one run per folder: two would mix their files
        t0 = time.perf_counter()
        ds, cached = load_or_build_dataset(dataset_path or out / "dataset.npz", dcfg, log=say)
        t_data = time.perf_counter() - t0
        split = split_indices(ds.x.shape[0], int(seed))
        counts = dataset_counts(ds, split)
        say(f"data set: {counts['ours']['rows']} rows from {counts['ours']['experiments']} "
            f"experiments ({'cached' if cached else f'built in {t_data:.1f} s'})")

        if not resume and (out / "checkpoint.npz").exists():
            say(f"starting afresh: {out / 'checkpoint.npz'} is overwritten (--resume continues it)")
        res = fit_mlp(ds.x, ds.y, split, tcfg, tuple(range(seed, seed + seeds)),
                      checkpoint=out / "checkpoint.npz", resume=resume, stop_after=stop_after,
                      on_checkpoint=on_checkpoint)
        if res.interrupted:
            say(f"stopped after {res.epochs_run - (res.resumed_from or 0)} epochs in this run "
                f"({res.epochs_run} in total); continue with --resume")
            return {"interrupted": True, "epochs_run": res.epochs_run}
        params = res.params
        m = _split_mse(params, ds, split)
        say(_trained_line(res) + ", ".join(f"{k} {v:.3e}" for k, v in m.items()))
        tr = split[0]
        ranges = {n: [float(ds.x[tr, i].min()), float(ds.x[tr, i].max())]
                  for i, n in enumerate(("share", "neighbourhood", "distance", "radius"))}
        st = res.state
        b = res.best_seed
        metrics = {
            **m,
            "thesis": dict(THESIS_MSE),
            "architecture": {"sizes": list(params.sizes), "activation": params.activation,
                             "n_params": int(sum(np.size(w) + np.size(bb)
                                                 for w, bb in params.layers))},
            "test_mse_by_group": _group_mse(params, ds, dcfg, split[2]),
            "seeds": list(res.seeds), "best_seed": int(res.seeds[b]),
            "val_mse_per_seed": [float(v) for v in np.asarray(st.best_val)],
            "best_epoch": int(np.asarray(st.best_epoch)[b]),
            "epochs_trained": int(np.asarray(st.epoch)[b]), "epochs_run": res.epochs_run,
            "early_stopped": bool(np.asarray(st.epoch)[b] < tcfg.epochs),
            "resumed_from": res.resumed_from,
            "history": {"train_loss": [None if not math.isfinite(v) else float(v)
                                       for v in np.asarray(st.train_loss[b], np.float64)],
                        "val_loss": [None if not math.isfinite(v) else float(v)
                                     for v in np.asarray(st.val_loss[b], np.float64)]},
            "counts": counts, "input_ranges": ranges,
            "train_config": tcfg.to_dict(), "dataset_config": dcfg.to_dict(),
            "quick": bool(quick),
            "timing": {"dataset_seconds": t_data, "dataset_cached": cached,
                       "train_seconds": res.train_seconds,
                       "note": "train_seconds covers only this call's epochs (after a resume: "
                               "the remaining ones); compile time included"},
        }
        save_params(out / "confidence_mlp.npz", params,
                    {"input_names": ["share", "neighbourhood", "distance", "radius"],
                     "input_ranges": ranges, **m, "source": "ds_jax distil (ch.3 §4.6)"})
        if onnx:
            mp, man = export_confidence_mlp(params, out / "confidence_mlp.onnx",
                                            input_ranges=ranges, extra={**m})
            metrics["onnx"] = {"model": str(mp), "manifest": str(man),
                               "max_abs_diff_vs_jax_test": _onnx_check(mp, params, ds.x[split[2]])}
        if figures:
            d, s = FIGURE_CASE
            ks = {mo: dcfg.index(d, s, mo) for mo in dcfg.modes}
            if all(k is not None for k in ks.values()):
                cases = {mo: experiment_case(dcfg, k) for mo, k in ks.items()}
                metrics["figures"] = plot_figures(out, cases, {
                    mo: net_confidence(params, c) for mo, c in cases.items()})
            else:
                metrics["figures"] = None
        metrics["timing"]["total_seconds"] = time.perf_counter() - t_start
        metrics["timing"]["loadavg_start"] = load0
        metrics["timing"]["loadavg_end"] = _loadavg()
        metrics["timing"]["cpus"] = os.cpu_count()
        atomic_text(out / "metrics.json", json.dumps(metrics, indent=2) + "\n")
        return metrics


def _onnx_check(model_path, params, x) -> float | None:
    """max |onnxruntime(x) - mlp_apply(x)| on float32 rows (None without onnxruntime)."""
    try:
        import onnxruntime as ort
    except ImportError:
        return None
    from ..nets import mlp_apply

    x32 = np.asarray(x, np.float32)
    sess = ort.InferenceSession(str(model_path), providers=["CPUExecutionProvider"])
    (y,) = sess.run(None, {sess.get_inputs()[0].name: x32})
    want = np.asarray(mlp_apply(params, x32.astype(np.asarray(params.layers[0].w).dtype)))
    return float(np.max(np.abs(np.asarray(y, np.float64) - want)))
