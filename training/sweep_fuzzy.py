"""Sweep the fleet's controller settings over a batch of random courses (ch.4 fleet).

A thin entry point over :func:`ds_jax.fleet._sweep.sweep` (the same program as
``ds-jax fleet sweep``): every point of the grid of ``--axis`` values (switch threshold,
security-cube size, MF scalings ``mf:<engine>.<in|out><i>``, ...) flies ``--courses`` random
courses in ONE compiled program (vmap over settings of vmap over flights); writes
``OUT/sweep.json``, ``OUT/sweep.npz`` and ``OUT/heatmaps.png`` (collision rate, p95
formation error, success rate over the first two axes).

Examples::

    python training/sweep_fuzzy.py --out runs/fleet_sweep
    python training/sweep_fuzzy.py --out runs/fleet_sweep --courses 32 \\
        --axis switch_distance=1.5,2,2.5 --axis mf:deviation.out0=0.3,0.6,1 \\
        --axis cube_half=0.5,0.75
"""

from __future__ import annotations

import argparse
import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))


def main(argv=None) -> int:
    from ds_jax.fleet import _cli

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    _cli.add_sweep_args(p)
    args = p.parse_args(argv)
    args.fleet_handler = _cli.cmd_sweep
    return _cli.cmd_sweep(args)


if __name__ == "__main__":
    raise SystemExit(main())
