"""Sphere fitting under hostile input (issue 18, items 1, 8 and 16).

Oracle throughout: points generated analytically on a sphere of known centre and radius
(exact up to the rounding of ``c + r·u`` in float64), so every method must return that sphere;
the float32 cases run under ``jax.enable_x64(False)`` (the library default a user gets).
Compiles dominate on CPU: every fit here uses N = 100 points (bucket 128) unless the test is
about buckets, so each (method, dtype) compiles once for the whole module.
"""

from __future__ import annotations

import jax
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ds_jax.tank._sphere import (
    BUCKET_FLOOR,
    METHODS,
    bucket_size,
    fit_sphere,
    fit_sphere_batch,
    fit_sphere_core,
)

N = 100


def _sphere_points(centre, radius, n=N, seed=0):
    """``n`` points exactly on the sphere (a cap of 65 % of it: z/r < 0.3)."""
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(4 * n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    u = u[u[:, 2] < 0.3][:n]
    return np.asarray(centre, float) + radius * u


def _assert_sphere(f, centre, radius, rtol):
    """Centre within rtol·radius, radius and rms within rtol·radius of the truth."""
    centre = np.asarray(centre, float)
    assert np.all(np.isfinite(np.asarray(f.center))) and np.isfinite(float(f.radius))
    # relative to the radius first: (1e200)² would overflow
    err = np.linalg.norm((np.asarray(f.center, np.float64) - centre) / radius)
    assert err <= rtol, (f.center, centre)
    assert abs(float(f.radius) - radius) <= rtol * radius, (float(f.radius), radius)
    assert 0.0 <= float(f.rms) <= rtol * radius


# ------------------------------------------------------------------ item 1: far from origin

UTM = (5e5, 4e6, 100.0)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("centre", [UTM, (5e5, 0.0, 0.0)], ids=["utm", "5e5"])
def test_far_from_origin_float32(method, centre):
    """5 cm sphere at survey coordinates in float32: b72483d gave r = 74,627 m (robust) or
    NaN (kasa) at UTM and an 11 mm centre error at 5e5 m; now exact to 1e-5 r (0.5 µm)."""
    p = _sphere_points(centre, 0.05)
    with jax.enable_x64(False):
        f = fit_sphere(p, method=method)
    assert np.asarray(f.center).dtype == np.float64  # float64 survives on the host
    _assert_sphere(f, centre, 0.05, 1e-5)
    assert np.asarray(f.inliers).all()


@pytest.mark.parametrize("method", METHODS)
def test_far_from_origin_float32_batch(method):
    """Two sets 30 km apart in one batch, each in its own float64 frame."""
    cs = [UTM, (5.3e5, 4.01e6, 80.0)]
    p = np.stack([_sphere_points(c, 0.05 + 0.01 * i, seed=i) for i, c in enumerate(cs)])
    with jax.enable_x64(False):
        f = fit_sphere_batch(p, method=method)
    for i, c in enumerate(cs):
        one = type(f)(*(np.asarray(a)[i] for a in f))
        _assert_sphere(one, c, 0.05 + 0.01 * i, 1e-5)


# ------------------------------------------------------------------ item 8: extreme magnitudes

WEIGHT_SCALES = [1e300, 1e-320]
POINT_SCALES = [1e200, 1e-200]


@pytest.mark.parametrize("x64", [False, True], ids=["f32", "f64"])
@pytest.mark.parametrize("method", METHODS)
def test_extreme_weights(method, x64):
    """Weights 1e300 (inf in float32) and 1e-320 (subnormal): only their ratios matter."""
    p = _sphere_points((1.0, -2.0, 0.5), 1.0)
    base = np.random.default_rng(1).uniform(0.5, 2.0, N)
    for scale in WEIGHT_SCALES:
        with jax.enable_x64(x64):
            f = fit_sphere(p, weights=base * scale, method=method)
        _assert_sphere(f, (1.0, -2.0, 0.5), 1.0, 1e-5 if not x64 else 1e-9)


@pytest.mark.parametrize("x64", [False, True], ids=["f32", "f64"])
@pytest.mark.parametrize("method", METHODS)
def test_extreme_point_scales(method, x64):
    """Points x1e200 (squares overflow) and x1e-200 (squares underflow): the fit scales."""
    c0, r0 = np.array([1.0, -2.0, 0.5]), 1.0
    p = _sphere_points(c0, r0)
    for scale in POINT_SCALES:
        with jax.enable_x64(x64):
            f = fit_sphere(p * scale, method=method)
        _assert_sphere(f, c0 * scale, r0 * scale, 1e-5 if not x64 else 1e-9)


def test_result_beyond_float64_raises():
    """A nearly flat cap near 1e304 m whose centre lies beyond float64: ValueError, not inf."""
    rng = np.random.default_rng(2)
    big_r = 1e5
    xy = rng.uniform(-1.0, 1.0, (N, 2))
    z = np.sqrt(big_r**2 - np.sum(xy**2, axis=1)) - big_r  # on the sphere c = (0, 0, -R)
    p = np.column_stack([xy, z]) * 1e304
    with pytest.raises(ValueError, match="finite sphere"):
        fit_sphere(p, method="kasa")


@pytest.mark.parametrize(
    "weights, match",
    [
        (np.zeros(N), "weights"),
        (np.r_[np.ones(N - 1), -1.0], "weights"),
        (np.r_[np.ones(N - 1), np.nan], "weights"),
        (np.r_[np.ones(N - 1), np.inf], "weights"),
    ],
)
def test_bad_weights_name_weights(weights, match):
    with pytest.raises(ValueError, match=match):
        fit_sphere(_sphere_points((0, 0, 0), 1.0), weights=weights, method="kasa")


def test_zero_weight_on_every_valid_point_names_weights():
    p = _sphere_points((0, 0, 0), 1.0)
    mask = np.r_[np.ones(10, bool), np.zeros(N - 10, bool)]
    w = np.r_[np.zeros(10), np.ones(N - 10)]  # weight only where masked out
    with pytest.raises(ValueError, match="weights"):
        fit_sphere(p, weights=w, mask=mask, method="kasa")


def test_relative_weight_below_dtype_counts_as_zero():
    """A weight 1e-60 of the largest is 0 in float32 (smallest normal 1.2e-38): such rows
    are not valid there (not inliers; 3 normal + 3 such rows are refused as < 4 points)."""
    p = _sphere_points((0, 0, 0), 1.0)
    w = np.ones(N)
    w[N - 3:] = 1e-60
    with jax.enable_x64(False):
        with pytest.raises(ValueError, match="at least 4 valid"):
            fit_sphere(p[N - 6:], weights=w[N - 6:], method="kasa")
        f = fit_sphere(p, weights=w, method="kasa")
    _assert_sphere(f, (0, 0, 0), 1.0, 1e-5)
    assert np.array_equal(np.asarray(f.inliers), w == 1.0)


@settings(max_examples=150, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(
    log_scale=st.floats(-150, 150),
    log_weight=st.floats(-300, 300),
    offset=st.tuples(*[st.floats(-1e7, 1e7, allow_nan=False)] * 3),
    seed=st.integers(0, 3),
)
def test_fuzz_offset_scale_weights(log_scale, log_weight, offset, seed):
    """Any offset (|o| <= 1e7 radii), point scale 1e±150 and weight scale 1e±300: the exact
    sphere back to 1e-8 relative (float64, kasa; the frame does not depend on the method)."""
    r = 10.0**log_scale
    c = np.asarray(offset) * r
    p = _sphere_points(c, r, seed=seed)
    w = np.random.default_rng(seed).uniform(0.5, 2.0, N) * 10.0**log_weight
    f = fit_sphere(p, weights=w, method="kasa")
    # the input itself is rounded to eps·|c| in float64; allow that on top of 1e-8 r
    tol = 1e-8 + 4e-16 * np.linalg.norm(offset)
    _assert_sphere(f, c, r, tol)


# ------------------------------------------------------------------ item 16: int options


@pytest.mark.parametrize(
    "kwargs, exc, match",
    [
        ({"n_hypotheses": 2.7}, TypeError, "n_hypotheses"),
        ({"n_hypotheses": 256.0}, TypeError, "n_hypotheses"),
        ({"n_hypotheses": True}, TypeError, "n_hypotheses"),
        ({"n_hypotheses": "256"}, TypeError, "n_hypotheses"),
        ({"n_hypotheses": 0}, ValueError, "n_hypotheses"),
        ({"n_hypotheses": 10**9}, ValueError, "n_hypotheses"),
        ({"rounds": 1.5}, TypeError, "rounds"),
        ({"rounds": -1}, ValueError, "rounds"),
        ({"rounds": 10**6}, ValueError, "rounds"),
        ({"threshold": "0.1"}, TypeError, "threshold"),
        ({"threshold": np.nan}, ValueError, "threshold"),
        ({"key": 0}, TypeError, "key"),
        ({"method": ["kasa"]}, ValueError, "method"),
    ],
)
def test_bad_options_raise(kwargs, exc, match):
    with pytest.raises(exc, match=match):
        fit_sphere(_sphere_points((0, 0, 0), 1.0), **kwargs)


def test_numpy_ints_accepted():
    p = _sphere_points((0, 0, 0), 1.0)
    f = fit_sphere(p, method="robust", n_hypotheses=np.int64(256), rounds=np.int32(5))
    _assert_sphere(f, (0, 0, 0), 1.0, 1e-9)


def test_non_numeric_points_type_error():
    with pytest.raises(TypeError, match="points"):
        fit_sphere(np.array([["a", "b", "c"]] * 5))
    with pytest.raises(TypeError, match="points"):
        fit_sphere(_sphere_points((0, 0, 0), 1.0) * (1 + 1j))


# ------------------------------------------------------------------ item 16: size buckets


def test_bucket_sizes():
    """64 floor, then 2^k and 3·2^(k-1): at most 1.5x padding, two buckets per octave."""
    assert BUCKET_FLOOR == 64
    assert [bucket_size(n) for n in (1, 64, 65, 96, 97, 128, 129, 7242, 18000)] == [
        64, 64, 96, 96, 128, 128, 192, 8192, 24576]
    for n in range(1, 5000, 37):
        b = bucket_size(n)
        assert b >= n and (b <= 1.5 * n or b == 64)
        assert b & (b - 1) == 0 or (b // 3) & (b // 3 - 1) == 0


def test_one_compile_per_bucket():
    """Ten point counts in one bucket (97..128) compile the core at most once (b72483d: ten
    times, 7-12 s each), and every fit is the exact sphere."""
    before = fit_sphere_core._cache_size()
    counts = [97, 100, 103, 106, 110, 114, 118, 121, 125, 128]
    assert {bucket_size(n) for n in counts} == {128}
    for n in counts:
        p = _sphere_points((3.0, 1.0, -2.0), 2.0, n=n, seed=n)
        _assert_sphere(fit_sphere(p, method="kasa"), (3.0, 1.0, -2.0), 2.0, 1e-9)
    assert fit_sphere_core._cache_size() - before <= 1


def _noisy_with_outliers(seed, n=40):
    rng = np.random.default_rng(seed)
    p = _sphere_points((0.5, -1.0, 2.0), 1.5, n=n, seed=seed)
    p = p + rng.normal(0.0, 0.01, p.shape)
    p[: n // 8] *= 0.8  # outliers in front of the wall
    return p


@pytest.mark.parametrize("method", ["geometric", "robust"])
def test_padding_does_not_change_the_fit(method):
    """The core on 40 points, unpadded and padded to 64 and 128 rows with mask=False garbage
    (same key): equal to float rounding. robust scores on a fixed-size random subset, so its
    draws depend on the key and the valid count only (b72483d: on min(N, 1024) draws)."""
    p = _noisy_with_outliers(0)
    key = jax.random.key(3)
    ref = fit_sphere_core(p, np.ones(len(p)), np.ones(len(p), bool), key, method=method)
    for size in (64, 128):
        pp = np.full((size, 3), 1e3)
        pp[: len(p)] = p
        mask = np.arange(size) < len(p)
        f = fit_sphere_core(pp, np.ones(size), mask, key, method=method)
        np.testing.assert_allclose(np.asarray(f.center), np.asarray(ref.center), rtol=0,
                                   atol=1e-10)
        np.testing.assert_allclose(float(f.radius), float(ref.radius), rtol=1e-10)
        assert np.array_equal(np.asarray(f.inliers)[: len(p)], np.asarray(ref.inliers))
        assert not np.asarray(f.inliers)[len(p):].any()


def test_robust_draws_only_unmasked_points():
    """20 valid points exactly on sphere A, 44 masked rows exactly on sphere B: were masked
    rows ever drawn (hypotheses or scoring subset), B would win; A comes back exactly."""
    a = _sphere_points((0.0, 0.0, 0.0), 1.0, n=20, seed=5)
    b = _sphere_points((0.3, 0.0, 0.0), 0.7, n=44, seed=6)
    p = np.concatenate([a, b])
    mask = np.arange(64) < 20
    for seed in range(3):
        f = fit_sphere(p, mask=mask, method="robust", key=jax.random.key(seed))
        _assert_sphere(f, (0, 0, 0), 1.0, 1e-9)
        assert np.array_equal(np.asarray(f.inliers), mask)


def test_robust_key_determinism():
    """Same key: bit-identical; other keys: other draws (fits differ) yet all near the truth;
    the bucket (40 points: 64; padded by hand to 128) does not change a keyed fit."""
    p = _noisy_with_outliers(1)
    k = jax.random.key(7)
    f1, f2 = fit_sphere(p, key=k), fit_sphere(p, key=k)
    for a, b in zip(f1, f2, strict=True):
        assert np.array_equal(np.asarray(a), np.asarray(b))
    radii = []
    for seed in range(4):  # one hypothesis, no reweighting: the draw shows in the result
        f = fit_sphere(p, key=jax.random.key(seed), n_hypotheses=1, rounds=0)
        assert np.isfinite(float(f.radius))
        radii.append(float(f.radius))
    assert len(set(radii)) >= 2  # the key is used
    pp = np.zeros((128, 3))
    pp[:40] = p
    g = fit_sphere(pp, mask=np.arange(128) < 40, key=k)
    np.testing.assert_allclose(np.asarray(g.center), np.asarray(f1.center), atol=1e-10)
    np.testing.assert_allclose(float(g.radius), float(f1.radius), rtol=1e-10)


def test_batch_threshold_matches_single():
    """A metric threshold is converted per set (each its own frame) and traced: the batch
    equals set-by-set fits, and a second threshold value does not recompile."""
    p = np.stack([_noisy_with_outliers(2), _noisy_with_outliers(3) * 2.0 + 1e4])
    keys = jax.random.split(jax.random.key(0), 2)
    batch = fit_sphere_batch(p, method="robust", threshold=0.03, key=jax.random.key(0))
    for i in range(2):
        one = fit_sphere(p[i], method="robust", threshold=0.03, key=keys[i])
        np.testing.assert_allclose(np.asarray(batch.center[i]), np.asarray(one.center),
                                   rtol=0, atol=1e-9)
        np.testing.assert_allclose(float(batch.radius[i]), float(one.radius), rtol=1e-9)
        assert np.array_equal(np.asarray(batch.inliers[i]), np.asarray(one.inliers))
    before = fit_sphere_core._cache_size()
    fit_sphere(p[0], method="robust", threshold=0.05, key=keys[0])
    assert fit_sphere_core._cache_size() == before
