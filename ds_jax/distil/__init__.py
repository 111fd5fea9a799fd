"""Distilling the tank confidence FIS into the thesis's 4-6-1 net (ch.3 §4.6).

The data set of the thesis's 40 experiments (4 tanks × 5 observed shares × grouped /
scattered observed voxels; the rows are the unobserved voxels, the target the FIS's
confidence), the training (:func:`ds_jax.nets.fit_mlp`), the ONNX export of every fuzzy
model and the trained net, and the Figs. 15-16 equivalents::

    from ds_jax import distil
    metrics = distil.distil("runs/distil", quick=True, seeds=2)   # ds-jax distil --quick
    ds, cached = distil.load_or_build_dataset("runs/distil/dataset.npz",
                                              distil.DatasetConfig(**distil.QUICK_DATASET))
    distil.export_models("runs/onnx")                            # ds-jax export

:mod:`ds_jax.distil.study` is the report's study of it (``ds-jax reproduce --only distil``).
"""

from ._confidence import (
    DATASET_FORMAT,
    DATASET_VERSION,
    FIGURE_CASE,
    FRONTIER_VOXEL,
    INDEX_FORMAT,
    INDEX_VERSION,
    INPUT_DESCRIPTIONS,
    INPUT_UNITS,
    MODES,
    QUICK_DATASET,
    QUICK_TRAIN,
    THESIS_COUNT_NOTE,
    THESIS_COUNTS,
    THESIS_DIAMETERS,
    THESIS_MSE,
    THESIS_SECONDS_PER_VOXEL,
    THESIS_SHARES,
    VOXEL_SIZE,
    Case,
    Dataset,
    DatasetConfig,
    build_dataset,
    dataset_counts,
    distil,
    experiment_case,
    export_confidence_mlp,
    export_models,
    load_dataset,
    load_or_build_dataset,
    net_confidence,
    plot_figures,
    save_dataset,
)

__all__ = [
    "DATASET_FORMAT",
    "DATASET_VERSION",
    "FIGURE_CASE",
    "FRONTIER_VOXEL",
    "INDEX_FORMAT",
    "INDEX_VERSION",
    "INPUT_DESCRIPTIONS",
    "INPUT_UNITS",
    "MODES",
    "QUICK_DATASET",
    "QUICK_TRAIN",
    "THESIS_COUNT_NOTE",
    "THESIS_COUNTS",
    "THESIS_DIAMETERS",
    "THESIS_MSE",
    "THESIS_SECONDS_PER_VOXEL",
    "THESIS_SHARES",
    "VOXEL_SIZE",
    "Case",
    "Dataset",
    "DatasetConfig",
    "build_dataset",
    "dataset_counts",
    "distil",
    "experiment_case",
    "export_confidence_mlp",
    "export_models",
    "load_dataset",
    "load_or_build_dataset",
    "net_confidence",
    "plot_figures",
    "save_dataset",
]
