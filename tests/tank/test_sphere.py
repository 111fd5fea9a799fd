"""Sphere fitting (ds_jax.tank._sphere).

Oracles: exact 4-point spheres (scikit-spatial cases); scipy.optimize.least_squares on the
geometric residuals; a simulated small cap of an 18.25 m LPG sphere (bias table); NIST
DMG_SphereFitting TLS scans against NIST's reference centres; jit vs eager; vmap vs loop.
Compiles dominate on CPU, so every test reuses a few fixed shapes (padding + mask).
"""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ds_jax.tank._sphere import METHODS, fit_sphere, fit_sphere_batch, fit_sphere_core

from ..conftest import data_path

PAD = 64  # small shared shape: exact cases, jit/vmap tests


def _pad(p, n=PAD):
    out = np.zeros((n, 3))
    out[: len(p)] = p
    mask = np.zeros(n, bool)
    mask[: len(p)] = True
    return out, mask


# ------------------------------------------------------------------ exact / failure cases


def _cases():
    return json.loads(data_path("sphere", "sphere_best_fit_cases.json").read_text())


@pytest.mark.parametrize("method", METHODS)
def test_exact_four_point_cases(method):
    for case in _cases()["cases"]:
        p, mask = _pad(np.asarray(case["points"], float))
        f = fit_sphere(p, method=method, mask=mask)
        np.testing.assert_allclose(f.center, case["centre"], rtol=0, atol=1e-9)
        assert abs(float(f.radius) - case["radius"]) <= 1e-9 * case["radius"]
        assert float(f.rms) < 1e-9
        assert np.array_equal(np.asarray(f.inliers), mask)


def test_failure_cases_raise():
    for case in _cases()["failure_cases"]:
        with pytest.raises(ValueError, match="points"):
            fit_sphere(np.asarray(case["points"], float))


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"points": np.zeros((5, 2))}, "points"),
        ({"points": np.zeros((2, 5, 3))}, "points"),
        ({"points": np.array([[0, 0, 1], [1, 0, 0], [0, 1, 0], [np.nan, 0, 0.0]])}, "points"),
        ({"points": np.eye(3)}, "points"),
        ({"points": np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 1e-9]])}, "coplanar"),
        ({"points": np.eye(4)[:, :3], "weights": [1, 1, 1, -1.0]}, "weights"),
        ({"points": np.eye(4)[:, :3], "weights": [1, 1, 1.0]}, "weights"),
        ({"points": np.eye(4)[:, :3], "weights": [1, 1, 1, np.inf]}, "weights"),
        ({"points": np.eye(4)[:, :3], "weights": [1, 1, 1, 0.0]}, "at least 4"),
        ({"points": np.eye(4)[:, :3], "mask": [1, 1, 1, 1]}, "mask"),
        ({"points": np.eye(4)[:, :3], "mask": np.array([1, 1, 1, 0], bool)}, "at least 4"),
        ({"points": np.eye(4)[:, :3], "method": "ls"}, "method"),
        ({"points": np.eye(4)[:, :3], "threshold": -1.0}, "threshold"),
    ],
)
def test_bad_input_names_argument(kwargs, name):
    with pytest.raises(ValueError, match=name):
        fit_sphere(**kwargs)


# ------------------------------------------------------------------ scipy oracle / caps

R_TANK = 9.125  # 18.25 m diameter
C_TANK = np.array([12.0, -3.5, 9.125])
COS_CAP = 1.0 - 2.0 * 0.03  # area fraction 0.03 -> (1 - cos θ) / 2 = 0.03


def _cap(seed, n, n_out, sigma=0.03, r=R_TANK, c=C_TANK, cos_cap=COS_CAP):
    """Bottom cap seen from inside, Gaussian noise, outliers uniform in its box inside."""
    rng = np.random.default_rng(seed)
    cphi = rng.uniform(cos_cap, 1.0, n)
    sphi = np.sqrt(1.0 - cphi**2)
    a = rng.uniform(0.0, 2.0 * np.pi, n)
    p = np.stack([r * sphi * np.cos(a), r * sphi * np.sin(a), -r * cphi], 1)
    p = p + rng.normal(0.0, sigma, (n, 3))
    half = r * np.sqrt(1.0 - cos_cap**2)
    lo, hi = np.array([-half, -half, -r]), np.array([half, half, -r * cos_cap])
    out = np.zeros((0, 3))
    while len(out) < n_out:
        x = rng.uniform(lo, hi, (2 * n_out, 3))
        out = np.concatenate([out, x[np.linalg.norm(x, axis=1) < r]])
    return np.concatenate([p, out[:n_out]]) + c


def test_geometric_matches_scipy_least_squares():
    least_squares = pytest.importorskip("scipy.optimize").least_squares
    n = 500
    for seed in range(4):
        rng = np.random.default_rng(100 + seed)
        r = rng.uniform(0.5, 5.0)
        c = rng.normal(0, 3, 3)
        p = _cap(seed, n, 0, sigma=0.01 * r, r=r, c=c, cos_cap=rng.uniform(0.3, 0.9))
        w = rng.uniform(0.5, 2.0, n)
        f = fit_sphere(p, weights=w, method="geometric")

        def fun(x, p=p, w=w):
            return np.sqrt(w) * (np.linalg.norm(p - x[:3], axis=1) - x[3])

        ref = least_squares(fun, np.r_[p.mean(0), 1.0], xtol=1e-15, ftol=1e-15, gtol=1e-15,
                            method="lm")
        np.testing.assert_allclose(f.center, ref.x[:3], atol=1e-6 * r)
        assert abs(float(f.radius) - ref.x[3]) < 1e-6 * r


N_CAP, N_SEEDS = 18000, 20


def test_small_cap_bias_table():
    """3 % cap of an 18.25 m sphere, 3 cm noise: kasa biased; robust copes with 10 % outliers."""
    ones = jnp.ones(N_CAP)
    mask = jnp.ones(N_CAP, bool)
    n_out = N_CAP // 9  # 10 % of all points
    rows = {m: [] for m in METHODS}
    for seed in range(N_SEEDS):
        clean = _cap(seed, N_CAP, 0)
        for m in ("kasa", "hyper", "geometric"):
            f = fit_sphere_core(clean, ones, mask, None, method=m)
            rows[m].append((float(f.radius) - R_TANK, np.linalg.norm(f.center - C_TANK)))
        dirty = _cap(seed, N_CAP, n_out)
        f = fit_sphere(dirty, method="robust", key=jax.random.key(seed))
        rows["robust"].append((float(f.radius) - R_TANK, np.linalg.norm(f.center - C_TANK)))
    med = {m: (np.median(np.abs(np.array(v)[:, 0])), np.median(np.array(v)[:, 1]),
               np.mean(np.array(v)[:, 0])) for m, v in rows.items()}
    print("\nmethod     data         median|dr| mm  median|dc| mm  mean dr mm")
    for m, (dr, dc, mr) in med.items():
        data = "10% outliers" if m == "robust" else "clean"
        print(f"{m:10s} {data:12s} {dr * 1e3:13.1f}  {dc * 1e3:13.1f}  {mr * 1e3:10.1f}")
    assert med["kasa"][0] > 5 * med["hyper"][0]  # Kåsa shrinks the radius on small caps
    assert med["kasa"][2] < 0
    assert med["robust"][0] <= ROBUST_CAP_DR
    assert med["robust"][1] <= 0.020


# The target (<= 10 mm radius, <= 20 mm centre). Measured 8.7 / 9.1 mm on these 20
# seeds; benchmarks/tank_bench.py reports the median over 100 seeds. The outliers here are
# uniform in the cap's segment, so a third of them fall inside the weighting band, all on one
# side: the one-sided scale and the one-sided background model of "robust" keep the bias down.
ROBUST_CAP_DR = 0.010


def _one_sided_cap(seed, n=4000, n_out=800, sigma=0.005, cos_cap=0.8, depth=0.1):
    """Unit-sphere cap + background only INSIDE the wall, uniform in depth (20 sigma), denser
    towards the cap's centre (so it flattens the cap: the radius bias a fit must undo)."""
    rng = np.random.default_rng(seed)

    def on_wall(k):
        cphi = rng.uniform(cos_cap, 1.0, k)
        sphi = np.sqrt(1.0 - cphi**2)
        a = rng.uniform(0.0, 2.0 * np.pi, k)
        return np.stack([sphi * np.cos(a), sphi * np.sin(a), -cphi], 1), cphi

    u, _ = on_wall(n)
    inl = u + rng.normal(0.0, sigma, (n, 3))
    uo, cphi = on_wall(4 * n_out)
    uo = uo[rng.uniform(0.0, 1.0, 4 * n_out) < (cphi - cos_cap) / (1.0 - cos_cap)][:n_out]
    out = uo * (1.0 - rng.uniform(0.0, depth, n_out))[:, None]
    return inl, np.concatenate([inl, out])


def test_robust_unbiased_against_oracle_on_one_sided_background():
    """robust on inliers + 17 % one-sided background vs geometric on the inliers alone.

    Both fits batched over the 8 seeds (one compiled call each). Measured mean difference
    0.15 mm (sd 0.61 mm per seed; largest centre difference 1.2 mm); the previous Welsch
    weighting gave 1.16 mm (per-seed keys) and plain geometric on all points 62 mm.
    """
    caps = [_one_sided_cap(seed) for seed in range(8)]
    oracle = fit_sphere_batch(np.stack([c[0] for c in caps]), method="geometric")
    f = fit_sphere_batch(np.stack([c[1] for c in caps]), method="robust",
                         key=jax.random.key(0))
    diff = np.asarray(f.radius) - np.asarray(oracle.radius)
    assert np.all(np.linalg.norm(np.asarray(f.center) - np.asarray(oracle.center), axis=1)
                  < 5e-3)
    assert abs(np.mean(diff)) <= 0.5e-3


# ------------------------------------------------------------------ NIST TLS scans


def test_nist_scans_robust():
    base = data_path("external", "sphere-nist")
    ref = json.loads((base / "nist_reference.json").read_text())["files"]
    scans = {k: np.loadtxt(base / "nist_DMG_SphereFitting" / k) for k in sorted(ref)}
    n = max(len(p) for p in scans.values())
    dcs, drs = [], []
    for name, p in scans.items():
        pp, mask = _pad(p, n)
        f = fit_sphere(pp, mask=mask, method="robust")
        dcs.append(np.linalg.norm(np.asarray(f.center) - ref[name]["center_m"]))
        drs.append(float(f.radius) - 0.050)
        print(f"{name}: n={len(p)} inliers={int(f.inliers.sum())} dc={dcs[-1] * 1e3:.3f} mm "
              f"r-50={drs[-1] * 1e3:+.3f} mm rms={float(f.rms) * 1e3:.3f} mm")
    print(f"median |dc| = {np.median(dcs) * 1e3:.3f} mm, median |dr| = "
          f"{np.median(np.abs(drs)) * 1e3:.3f} mm")
    assert np.median(dcs) <= 0.5e-3
    assert np.median(np.abs(drs)) <= 0.5e-3


# ------------------------------------------------------------------ jit / vmap


def _small_sets():
    sets = [_cap(s, 30 + 10 * s, 3 + s, sigma=0.01, r=1.0 + s, c=np.array([s, 0, 1.0]),
                 cos_cap=0.2) for s in range(3)]
    pts = np.zeros((3, PAD, 3))
    mask = np.zeros((3, PAD), bool)
    for i, p in enumerate(sets):
        pts[i, : len(p)], mask[i, : len(p)] = p, True
        pts[i, len(p):] = 1e3  # padding garbage must not matter
    w = np.where(mask, np.random.default_rng(0).uniform(0.5, 1.5, (3, PAD)), 0.0)
    return pts, w, mask


@pytest.mark.parametrize("method", ["hyper", "geometric", "robust"])
def test_vmap_matches_loop_and_jit_matches_eager(method):
    pts, w, mask = _small_sets()
    keys = jax.random.split(jax.random.key(0), 3)
    batch = fit_sphere_batch(pts, w, method=method, mask=mask, key=jax.random.key(0))
    for i in range(3):
        one = fit_sphere(pts[i], w[i], method=method, mask=mask[i], key=keys[i])
        for a, b in zip(batch, one, strict=True):
            # batched LM runs a different iteration count/order of reductions: 1e-7 relative
            np.testing.assert_allclose(np.asarray(a[i]), np.asarray(b), rtol=1e-7, atol=1e-9)
    if method != "robust":  # eager robust is slow; its pieces are covered by hyper/geometric
        with jax.disable_jit():
            eager = fit_sphere_core(pts[0], w[0], mask[0], keys[0], method=method)
        one = fit_sphere(pts[0], w[0], method=method, mask=mask[0], key=keys[0])
        for a, b in zip(eager, one, strict=True):  # same 1e-7 as above (LM stopping point)
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-7, atol=1e-9)
