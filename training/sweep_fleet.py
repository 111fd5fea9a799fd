"""Sweep the fleet's controller settings over a batch of random courses (ch.4 fleet).

The same program as ``ds-jax fleet sweep`` (:func:`ds_jax.fleet.sweep`): every point of the
grid of ``--axis`` values (switch threshold, security-cube size, MF scalings
``mf:<engine>.<in|out><i>``, ...) flies ``--courses`` random courses in ONE compiled program
(vmap over settings of vmap over flights); writes
``OUT/sweep.json``, ``OUT/sweep.npz`` and ``OUT/heatmaps.png`` (collision rate, p95
formation error, success rate over the first two axes).

Examples::

    python training/sweep_fleet.py --quick --out /tmp/sweep_smoke   # 2 kinematic courses, 5 s
    python training/sweep_fleet.py --out runs/fleet_sweep
    python training/sweep_fleet.py --out runs/fleet_sweep --courses 32 \\
        --axis switch_distance=1.5,2,2.5 --axis mf:deviation.out0=0.3,0.6,1 \\
        --axis cube_half=0.5,0.75
"""

from __future__ import annotations

import sys

from ds_jax.cli import main as _cli_main


#: ``--quick``: a smoke-sized sweep (flags given explicitly win).
QUICK = {"--courses": "2", "--mode": "kinematic", "--horizon": "5", "--sensing": "omniscient",
         "--axis": "switch_distance=1.5,2.5"}


def main(argv=None) -> int:
    """``main(["--out", DIR, "--axis", ...])``: ``ds-jax fleet sweep`` with these flags
    (``--quick``: :data:`QUICK` for the flags not given)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if "--quick" in argv:
        argv.remove("--quick")
        given = {t.split("=")[0] for t in argv}
        for flag, value in QUICK.items():
            if flag not in given:
                argv += [flag, value]
    if any(a in ("-h", "--help") for a in argv):
        print("training/sweep_fleet.py [--quick] FLAGS: --quick = "
              + " ".join(f"{k} {v}" for k, v in QUICK.items()) + "; the flags are:")
    return _cli_main(["fleet", "sweep", *argv])


if __name__ == "__main__":
    raise SystemExit(main())
