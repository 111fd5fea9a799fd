"""The ch.3 §4.6 distillation study for ``ds-jax reproduce``: the confidence FIS distilled
into the thesis's 4-6-1 net (:func:`ds_jax.distil.distil`), MSE per split, the data set's
size and the net's time per voxel beside the thesis's numbers.

:func:`distil_study` trains in ``outdir/distil/`` and caches its result in
``distil/study.json`` (a rerun trains nothing).
"""

from __future__ import annotations

import pathlib
import time

import numpy as np

from .._util import cached_json

#: Version of the distil study's cache (``distil/study.json``); bump when its rows change.
DISTIL_VERSION = 1


def _net_seconds_per_voxel(params, x, repeats: int = 5) -> float:
    """Best-of-``repeats`` wall time of the jitted net on every row of ``x``, per row."""
    import jax

    from ..nets import mlp_apply

    f = jax.jit(mlp_apply)
    jax.block_until_ready(f(params, x))  # compile
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(f(params, x))
        best = min(best, time.perf_counter() - t0)
    return best / x.shape[0]


def distil_study(outdir, quick: bool = False, progress: bool = True):
    """ch.3 §4.6: the confidence FIS distilled into the thesis's 4-6-1 net on the
    40-experiment data set (quick: 2 tanks at 0.4 m voxels, 8 epochs); MSE per split and
    the net's time per voxel. Cached in ``distil/study.json`` (a rerun trains nothing).

    Args:
        outdir: the report's folder; the study writes ``outdir/distil/``.
        quick: :data:`ds_jax.distil.QUICK_DATASET` and :data:`~ds_jax.distil.QUICK_TRAIN`
            with 2 seeds (else the thesis's 40 experiments, 4 seeds).
        progress: show a progress bar over the epochs.

    Returns:
        ``(markdown section, headline rows)``.
    """
    from .. import distil as D
    from ..nets import TrainConfig, load_params

    folder = pathlib.Path(outdir) / "distil"
    folder.mkdir(parents=True, exist_ok=True)
    seeds = 2 if quick else 4
    key = {"quick": bool(quick), "seeds": seeds, "version": DISTIL_VERSION,
           "dataset": dict(D.QUICK_DATASET) if quick else {},
           "train": dict(D.QUICK_TRAIN) if quick else {}}

    def compute():
        from tqdm.auto import tqdm

        tcfg = TrainConfig(**key["train"])
        dcfg = D.DatasetConfig(**key["dataset"])
        with tqdm(total=tcfg.epochs, desc="distil", unit="epoch", leave=False,
                  disable=not progress) as bar:
            m = D.distil(folder, seed=0, quick=quick, seeds=seeds, figures=True, onnx=False,
                         train_config=tcfg, dataset_config=dcfg,
                         on_checkpoint=lambda n, _st: bar.update(n - bar.n))
        params, _ = load_params(folder / "confidence_mlp.npz")
        ds, _ = D.load_or_build_dataset(folder / "dataset.npz", dcfg)
        res = {k: m[k] for k in ("train_mse", "val_mse", "test_mse", "architecture",
                                 "counts", "best_seed", "epochs_trained", "timing")}
        res["net_s_per_voxel"] = _net_seconds_per_voxel(params, np.asarray(ds.x))
        res["figures"] = sorted(p.name for p in folder.glob("fig1*.png"))
        return res

    # the figures are hashed with the result: a missing, empty or edited one (or an edited
    # study.json) trains again
    res = cached_json(folder, "study", key, compute, artefacts=lambda r: r["figures"])
    ours = res["counts"]["ours"]
    arch = res["architecture"]
    net = "-".join(str(n) for n in arch["sizes"])
    dcfg = D.DatasetConfig(**key["dataset"])
    tanks = " and ".join(f"{d:g}" for d in dcfg.diameters)
    setting = (f"quick: {tanks} m tanks at {dcfg.voxel_size:g} m voxels, "
               f"{res['epochs_trained']} epochs" if quick else
               f"the thesis's {len(dcfg.experiments)} experiments at {dcfg.voxel_size:g} m "
               f"voxels, {res['epochs_trained']} epochs")
    split_note = (f"{ours['rows']} rows of unobserved voxels ({setting}); 70/15/15 split; "
                  f"Adam, best of {seeds} vmapped seeds")
    rows = [(f"ch.3 §4.6 ANN ({net}, {arch['activation']}) MSE, {label}",
             f"{D.THESIS_MSE[k]:.2e}", f"{res[k]:.2e}", split_note)
            for k, label in (("train_mse", "train"), ("val_mse", "validation"),
                             ("test_mse", "test"))]
    th = D.THESIS_COUNTS
    count_note = (f"{ours['experiments']} experiments ({setting}); train/val/test "
                  f"{ours['train']:,}/{ours['val']:,}/{ours['test']:,}. The thesis's split "
                  f"{th['train']:,}/{th['val']:,}/{th['test']:,} sums to "
                  f"{th['train'] + th['val'] + th['test']:,}, not its {th['rows']:,} rows "
                  "(a digit slip: 70 % of them is 188,093)")
    rows.append(("ch.3 §4.6 distillation data set: rows (unobserved voxels)",
                 f"{th['rows']:,}", f"{ours['rows']:,}", count_note))
    time_note = (f"jitted net on all {ours['rows']} rows in one call, best of 5, this "
                 "machine (fuzzy: see the tank rows)")
    rows.append(("ch.3 §4.6 ANN time per voxel [s]", f"{D.THESIS_SECONDS_PER_VOXEL['net']}",
                 f"{res['net_s_per_voxel']:.2e}", time_note))
    md = ["## Distillation of the confidence FIS (ch.3 §4.6)", "",
          (f"The per-voxel fuzzy confidence (`ds_jax/tank/confidence.fll`) distilled into the "
           f"thesis's {net} {arch['activation']} net ({arch['n_params']} parameters) with "
           f"`ds_jax.nets.fit_mlp` ({setting}; training "
           f"{res['timing']['train_seconds']:.0f} s incl. compilation). Same as `ds-jax "
           f"distil{' --quick' if quick else ''} --seeds {seeds}`."), "",
          "| split | thesis MSE | ds_jax MSE |", "|---|---|---|"]
    for k, label in (("train_mse", "train"), ("val_mse", "validation"), ("test_mse", "test")):
        md.append(f"| {label} | {D.THESIS_MSE[k]:.2e} | {res[k]:.2e} |")
    md.append("")
    for f in res["figures"]:
        md += [f"![{f}](distil/{f})", ""]
    return "\n".join(md), rows

