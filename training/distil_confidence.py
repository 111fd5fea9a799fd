"""Distil the tank confidence FIS into the thesis's 4-6-1 net (ch.3 §4.6, Figs. 14-16).

The same program as ``ds-jax distil`` / ``ds-jax export`` (the library is
:mod:`ds_jax.distil`, so it works without this folder)::

    python training/distil_confidence.py --out runs/distil               # thesis net, 40 experiments
    python training/distil_confidence.py --out runs/distil --quick       # CI-sized
    python training/distil_confidence.py --out runs/d16 --hidden 16,16 --seeds 4
    python training/distil_confidence.py --out runs/distil --resume      # continue a killed run
    python training/distil_confidence.py export --out runs/onnx --params runs/distil/confidence_mlp.npz

Outputs: ``DIR/metrics.json`` (train_mse, val_mse, test_mse, counts beside the thesis's,
timings, ...), ``DIR/confidence_mlp.npz`` / ``.onnx``, ``DIR/fig15_maps.png``,
``DIR/fig16_boxplot.png``, the data-set cache ``DIR/dataset.npz`` and ``DIR/checkpoint.npz``.
From Python: ``ds_jax.distil.distil(DIR, quick=True)``.
"""

from __future__ import annotations

import sys

from ds_jax.cli import main as _cli_main


def main(argv=None) -> int:
    """``main(["--out", DIR, ...])`` runs ``distil``; ``main(["export", ...])`` exports."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] not in ("distil", "export"):
        argv = ["distil"] + argv
    return _cli_main(argv)


if __name__ == "__main__":
    sys.exit(main())
