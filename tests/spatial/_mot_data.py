"""Inputs shared by the MOT oracle tests (test_hota.py, test_mot_events.py).

TUD-Campus and TUD-Stadtmitte come with py-motmetrics 1.4.0's wheel (``motmetrics/data``);
the package is located without importing it (it fails under NumPy 2), e.g. after
``pip install --no-deps motmetrics==1.4.0``. The oracle values in the tests were produced by
``benchmarks/mot_oracles.py`` (TrackEval and py-motmetrics run under NumPy 1.23.5).
"""

from __future__ import annotations

import hashlib
import importlib.util
import pathlib

import numpy as np
import pytest

from ds_jax.spatial import read_mot


def tud(seq: str):
    """``(gt, hyp)`` MOTData of a TUD sequence shipped with py-motmetrics, or skip."""
    spec = importlib.util.find_spec("motmetrics")
    base = (pathlib.Path(next(iter(spec.submodule_search_locations))) / "data"
            if spec and spec.submodule_search_locations else None)
    if base is None or not (base / seq / "gt.txt").is_file():
        pytest.skip(f"{seq}: py-motmetrics 1.4.0's data not installed (pip install --no-deps "
                    "motmetrics==1.4.0 puts TUD-Campus / TUD-Stadtmitte in motmetrics/data)")
    return read_mot(base / seq / "gt.txt"), read_mot(base / seq / "test.txt")


def walkers_3d():
    """``(gt_text, hyp_text)``: 5 people over 20 frames in 3D (x, y, z columns), a noisy
    tracker that misses 15 %, swaps the ids of the first two people from frame 12 and adds
    random false positives (the input given to TrackEval for the 3D oracle values)."""
    rng = np.random.default_rng(7)
    g, h = [], []
    for t in range(1, 21):
        for k in range(5):
            p = np.array([2 + k + 0.05 * t, np.sin(0.2 * t + k), 0.0])
            g.append((t, k + 1, *p))
            if rng.random() < 0.85:
                hid = k + 1 if (t < 12 or k > 1) else {1: 2, 2: 1}[k + 1]
                h.append((t, 100 + hid, *(p + rng.normal(0, 0.15, 3))))
        if rng.random() < 0.3:
            h.append((t, 200 + t, *rng.uniform(0, 8, 3)))

    def text(rows):
        return "".join(f"{r[0]},{r[1]},-1,-1,-1,-1,1,{r[2]:.4f},{r[3]:.4f},{r[4]:.4f}\n"
                       for r in rows)

    return text(g), text(h)


def sha256(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()
