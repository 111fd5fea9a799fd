"""Least-squares sphere fitting for tank point clouds (thesis ch.3, corrected).

Thesis erratum (DESIGN.md): ch.3 eq.7-8 use ``B = [x², y², z²]``, which is dimensionally
wrong. The linear (Kåsa) system used here is ``|p|² = 2 p·c + d`` with ``d = r² - |c|²``,
i.e. ``A = [2x 2y 2z 1]``, ``b = x² + y² + z²`` and, weighted, ``(AᵀWA)⁻¹ AᵀWb``.

Methods
-------
``"kasa"``       the corrected linear fit above (biased towards small radii on small caps).
``"hyper"``      Al-Sharadqah & Chernov's "Hyper" algebraic fit: minimise ``aᵀMa`` subject to
                 ``aᵀNa = 1`` for the algebraic sphere ``A|p|² + B·p + E = 0`` with the Hyper
                 constraint ``N = 2·N_Taubin - N_Pratt`` (the 2-D matrix carried to 3-D:
                 ``[[8 mean|p|², 4 mean pᵀ, 2], [4 mean p, I, 0], [2, 0, 0]]``), solved as the
                 smallest positive eigenvalue of ``Y N⁻¹ Y`` with ``Y = M^½``.
``"geometric"``  Levenberg-Marquardt on the orthogonal residuals ``|p - c| - r``, started
                 from ``"hyper"``.
``"robust"``     RANSAC over 4-point minimal samples (``n_hypotheses`` drawn with
                 ``jax.random`` from ``key``) scored by their least-quantile residual on a
                 random subset (MSAC when ``threshold`` is given), then ``rounds`` of
                 iteratively reweighted Gauss-Newton. σ is re-estimated from the cleaner
                 side of the 3σ band (range-sensor outliers lie in front of the surface, on
                 one side; each side's truncation-corrected RMS estimates σ and the smaller
                 is used). Points within 4σ get their inlier posterior under N(0, σ) against
                 a one-sided background ``λ·Φ(-res/σ)`` (clutter only inside the wall). λ is
                 not fitted freely: per ring of the cap (8 equal-area rings about its axis)
                 it is the count at 2.5σ < -res <= 4.5σ minus the mirrored Gaussian tail at
                 2.5σ < res <= 4.5σ, per unit res and per inlier. With the right λ the
                 weighted normal equations are unbiased, and inliers keep weight ~1 (the
                 earlier Welsch weights lost ~40 % efficiency). On a 3 % cap the radius is
                 ~15x more sensitive than the sagitta, so a background that varies from rim
                 to centre matters: see tests/tank/test_sphere.py.

Everything in the core is written for ONE point set ``points (N, 3)``, ``weights (N,)``,
``mask (N,) bool`` (False = padding) and is ``jax.vmap``-able over padded batches; input
checks happen in :func:`fit_sphere` / :func:`fit_sphere_batch` before anything is traced.

Numerics: :func:`fit_sphere` / :func:`fit_sphere_batch` divide the weights by their largest
valid value and move the points, on the host in float64, to a frame centred on their weighted
mean and scaled by their median distance from it (exact power-of-two pre-scaling first), so
the jitted fit sees an O(1) problem in float32 as in float64; the result is mapped back in
float64 and refused (``ValueError``) unless finite. Sets are padded to :func:`bucket_size`
rows, so sizes within a bucket share a compiled program. Inside the core every fit runs on
points centred on their weighted centroid (summed relative to the first valid point) and
scaled to unit RMS radius.
"""

from __future__ import annotations

import functools
import statistics
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

METHODS = ("kasa", "hyper", "geometric", "robust")
COPLANAR_TOL = 1e-6  # smallest / largest singular value of the centred valid points


class SphereFit(NamedTuple):
    """Result of a sphere fit (units of the input, metres)."""

    center: jax.Array  # (3,)
    radius: jax.Array  # ()
    rms: jax.Array  # () weighted RMS of |p - c| - r over the inliers
    inliers: jax.Array  # (N,) bool; for non-robust methods the valid (unmasked) points


# --------------------------------------------------------------------------- helpers


def _normalise(points, w):
    """Weighted centroid ``m``, scale ``s`` and ``q = (p - m) / s`` (zero where w == 0).

    ``points (N, 3)``, ``w (N,)`` non-negative (any scale). The centroid is taken relative to
    the first valid point (the sum then holds differences, not coordinates far from the
    origin) and ``s`` is the weighted RMS radius, computed on ``d / max|d|`` so that squares
    of huge or tiny coordinates neither overflow nor underflow.
    """
    valid = w > 0
    wsum = jnp.sum(w)
    ref = points[jnp.argmax(valid)]
    d0 = jnp.where(valid[:, None], points - ref[None, :], 0.0)
    dm = jnp.sum(w[:, None] * d0, axis=0) / wsum
    d = jnp.where(valid[:, None], d0 - dm[None, :], 0.0)
    amax = jnp.max(jnp.abs(d))
    amax = jnp.where(amax > 0, amax, 1.0)
    e = d / amax
    s = amax * jnp.sqrt(jnp.sum(w * jnp.sum(e * e, axis=1)) / wsum)
    s = jnp.where(s > 0, s, 1.0)
    return d / s, ref + dm, s


def _residuals(q, c, r):
    d = q - c[None, :]
    dist2 = jnp.sum(d * d, axis=1)
    dist = jnp.sqrt(jnp.where(dist2 > 0, dist2, 1.0))
    return jnp.where(dist2 > 0, dist, 0.0) - r, d, dist


# --------------------------------------------------------------------- algebraic fits


def _kasa_q(q, w):
    """Corrected Kåsa fit in normalised coordinates: solve (AᵀWA) x = AᵀWb."""
    a = jnp.concatenate([2.0 * q, jnp.ones_like(q[:, :1])], axis=1)
    b = jnp.sum(q * q, axis=1)
    ata = a.T @ (w[:, None] * a)
    atb = a.T @ (w * b)
    sol = jnp.linalg.solve(ata, atb)
    c, d = sol[:3], sol[3]
    r = jnp.sqrt(jnp.maximum(d + c @ c, 0.0))
    return c, r


def _hyper_q(q, w):
    """Hyper algebraic fit in normalised coordinates."""
    wsum = jnp.sum(w)
    zz = jnp.sum(q * q, axis=1)
    z = jnp.concatenate([zz[:, None], q, jnp.ones_like(zz[:, None])], axis=1)  # (N, 5)
    mm = z.T @ (w[:, None] * z) / wsum
    zbar = jnp.sum(w * zz) / wsum
    qbar = jnp.sum(w[:, None] * q, axis=0) / wsum
    nmat = jnp.zeros((5, 5), q.dtype)
    nmat = nmat.at[0, 0].set(8.0 * zbar)
    nmat = nmat.at[0, 1:4].set(4.0 * qbar).at[1:4, 0].set(4.0 * qbar)
    nmat = nmat.at[1:4, 1:4].set(jnp.eye(3, dtype=q.dtype))
    nmat = nmat.at[0, 4].set(2.0).at[4, 0].set(2.0)

    lam, v = jnp.linalg.eigh(mm)
    # (near-)interpolating data: the null vector of M. "Near" is relative to the rounding of
    # M in its dtype (float32: 64 eps = 7.6e-6), below which the generic path divides by
    # the square root of a rounding-level (or negative) eigenvalue
    eps = jnp.finfo(q.dtype).eps
    exact = lam[0] <= jnp.maximum(1e-12, 64.0 * eps) * lam[-1]
    lam_c = jnp.maximum(lam, eps * lam[-1])
    y = (v * jnp.sqrt(lam_c)[None, :]) @ v.T
    yinv = (v / jnp.sqrt(lam_c)[None, :]) @ v.T
    qm = y @ jnp.linalg.solve(nmat, y)
    qm = 0.5 * (qm + qm.T)
    mu, u = jnp.linalg.eigh(qm)
    idx = jnp.argmin(jnp.where(mu > 0, mu, jnp.inf))
    a_gen = yinv @ u[:, idx]
    a = jnp.where(exact, v[:, 0], a_gen)
    big_a, bb, e = a[0], a[1:4], a[4]
    big_a = jnp.where(big_a == 0, jnp.finfo(q.dtype).tiny, big_a)
    c = -bb / (2.0 * big_a)
    r = jnp.sqrt(jnp.maximum((bb @ bb - 4.0 * big_a * e) / (4.0 * big_a * big_a), 0.0))
    return c, r


# --------------------------------------------------------------------- geometric fit


def _geometric_q(q, w, c0, r0, max_iter=100):
    """Levenberg-Marquardt on sqrt(w)·(|q - c| - r), from (c0, r0)."""
    sw = jnp.sqrt(w)

    def cost(c, r):
        res, _, _ = _residuals(q, c, r)
        return jnp.sum(w * res * res)

    def body(state):
        c, r, lam, f, k, _ = state
        res, d, dist = _residuals(q, c, r)
        u = jnp.where(dist[:, None] > 0, d / dist[:, None], 0.0)
        jac = sw[:, None] * jnp.concatenate([-u, -jnp.ones_like(dist[:, None])], axis=1)
        g = jac.T @ (sw * res)
        h = jac.T @ jac
        hd = h + lam * jnp.diag(jnp.maximum(jnp.diag(h), 1e-12))
        step = -jnp.linalg.solve(hd, g)
        c1, r1 = c + step[:3], r + step[3]
        f1 = cost(c1, r1)
        ok = jnp.isfinite(f1) & (f1 <= f)
        small = jnp.sqrt(step @ step) <= 1e-14 * (1.0 + jnp.sqrt(c @ c + r * r))
        c = jnp.where(ok, c1, c)
        r = jnp.where(ok, r1, r)
        f = jnp.where(ok, f1, f)
        lam = jnp.where(ok, lam / 3.0, lam * 4.0)
        done = small | (lam > 1e12)
        return c, r, lam, f, k + 1, done

    def cond(state):
        return (state[4] < max_iter) & ~state[5]

    init = (c0, r0, jnp.asarray(1e-3, q.dtype), cost(c0, r0), 0, False)
    c, r, *_ = jax.lax.while_loop(cond, body, init)
    return c, r


# ------------------------------------------------------------------------- RANSAC


def _sphere4(p4):
    """Sphere through 4 points (normalised coords) and a validity flag (not coplanar)."""
    e = p4[1:] - p4[0][None, :]
    scale = jnp.max(jnp.sum(e * e, axis=1))
    vol = jnp.linalg.det(e)
    ok = (scale > 0) & (jnp.abs(vol) > 1e-6 * scale ** 1.5)
    a = jnp.concatenate([2.0 * p4, jnp.ones((4, 1), p4.dtype)], axis=1)
    a = jnp.where(ok, a, jnp.eye(4, dtype=p4.dtype))
    sol = jnp.linalg.solve(a, jnp.sum(p4 * p4, axis=1))
    c, d = sol[:3], sol[3]
    r2 = d + c @ c
    ok = ok & (r2 > 0) & jnp.all(jnp.isfinite(sol))
    return jnp.where(ok, c, 0.0), jnp.where(ok, jnp.sqrt(jnp.maximum(r2, 0.0)), 1.0), ok


def _kth_smallest(x, m, k, iters=28):
    """Per-row k-th smallest (0-based) of non-negative ``x (H, n)`` over mask ``m (H, n)``.

    Bisection on the value (no sort: XLA's CPU sort of (H, n) rows costs ~100x more);
    exact to ``max(x) · 2**-iters`` (28: ~4e-9 of the largest residual, far below any
    score difference that matters; each iteration is a full (H, n) pass).
    """
    lo = jnp.zeros(x.shape[0], x.dtype)
    hi = jnp.max(jnp.where(m, x, 0.0), axis=1) * (1.0 + 1e-12) + 1e-300

    def body(_, lh):
        lo, hi = lh
        mid = 0.5 * (lo + hi)
        cnt = jnp.sum(m & (x <= mid[:, None]), axis=1)
        enough = cnt >= k + 1
        return jnp.where(enough, lo, mid), jnp.where(enough, mid, hi)

    return jax.lax.fori_loop(0, iters, body, (lo, hi))[1]


def _gauss_newton_step(q, wt, c, r, res, d, dist):
    """One weighted Gauss-Newton step on the orthogonal residuals ``|q - c| - r``.

    ``res, d, dist`` are :func:`_residuals` ``(q, c, r)``, already computed by the caller.
    """
    u = jnp.where(dist[:, None] > 0, d / dist[:, None], 0.0)
    jac = jnp.concatenate([-u, -jnp.ones_like(dist[:, None])], axis=1)  # (N, 4)
    h = jac.T @ (wt[:, None] * jac)
    g = jac.T @ (wt * res)
    h = h + 1e-12 * jnp.trace(h) * jnp.eye(4, dtype=q.dtype)
    step = -jnp.linalg.solve(h, g)
    ok = jnp.all(jnp.isfinite(step))
    return jnp.where(ok, c + step[:3], c), jnp.where(ok, r + step[3], r)


def _robust_q(q, w, key, threshold, n_hypotheses, rounds, quantile, n_score=1024,
              k_sigma=3.0, k_weight=4.0, far=(2.5, 4.5), n_rings=8):
    valid = w > 0
    # the (j+1)-th valid point of uniform draws j in [0, n_valid): no sort over N needed
    cv = jnp.cumsum(valid)
    n_valid = cv[-1]
    k_draw, k_sub = jax.random.split(key)
    draws = jax.random.randint(k_draw, (n_hypotheses, 4), 0, n_valid)
    pick = jnp.searchsorted(cv, draws + 1, side="left")
    cs, rs, oks = jax.vmap(_sphere4)(q[pick])  # (H, 3), (H,), (H,)
    # hypotheses are scored on a random subset (with replacement) of n_score valid points;
    # n_score does not depend on N, so padding a set (more mask-False rows) leaves every
    # random draw, and so the fit, unchanged
    n_sub = n_score
    sub = jnp.searchsorted(cv, jax.random.randint(k_sub, (n_sub,), 0, n_valid) + 1,
                           side="left")
    qs = q[sub]
    dist2 = (jnp.sum(qs * qs, axis=1)[None, :] - 2.0 * cs @ qs.T
             + jnp.sum(cs * cs, axis=1)[:, None])
    ares = jnp.abs(jnp.sqrt(jnp.maximum(dist2, 0.0)) - rs[:, None])  # (H, n_sub)
    if threshold is None:  # least-quantile residual (LQS)
        kth = max(int(np.ceil(quantile * n_sub)), 4) - 1
        qk = _kth_smallest(ares, jnp.ones_like(ares, bool), kth)
        score = qk
    else:  # MSAC: truncated quadratic cost
        qk = jnp.full((n_hypotheses,), threshold / k_sigma, q.dtype)
        score = jnp.sum(jnp.minimum(ares, threshold) ** 2, axis=1)
    score = jnp.where(oks, score, jnp.inf)
    best = jnp.argmin(score)
    c0, r0 = cs[best], rs[best]
    res0 = _residuals(q, c0, r0)[0]
    # scale of the best hypothesis from its least-quantile residual: |N(0, σ)| has its
    # q-quantile at σ·Φ⁻¹((1 + q) / 2)
    z_q = statistics.NormalDist().inv_cdf(0.5 * (1.0 + quantile))
    # σ never below the rounding of residuals in the compute dtype (~|q - c| · eps): on
    # noise-free float32 data a smaller σ would keep only the points whose residual rounds
    # to exactly 0
    sig_min = jnp.maximum(1e-12, 16.0 * jnp.finfo(q.dtype).eps * jnp.maximum(1.0, r0))
    sigma0 = jnp.maximum(qk[best] / z_q, sig_min)
    if threshold is not None:
        sigma0 = jnp.asarray(threshold / k_sigma, q.dtype)
    inl0 = valid & (jnp.abs(res0) <= k_sigma * sigma0)
    wi0 = jnp.where(inl0, w, 0.0)
    ch, rh = _hyper_q(q, wi0)
    good = jnp.isfinite(rh) & jnp.all(jnp.isfinite(ch))
    c1, r1 = jnp.where(good, ch, c0), jnp.where(good, rh, r0)

    ring = _cap_rings(q, valid, c1, r1, k_sigma * sigma0, n_rings)
    lo, hi = far
    phi_k = 2.0 * statistics.NormalDist().cdf(k_weight) - 1.0  # N(0,1) mass in |z| <= k_weight

    def round_(carry, _):
        c, r, sigma = carry
        res, d, dist = _residuals(q, c, r)
        if threshold is None:
            sigma = jnp.maximum(_one_sided_scale(res, valid & (jnp.abs(res) <= k_sigma * sigma),
                                                 k_sigma, sigma), sig_min)
        z = res / sigma
        # one-sided background level per ring, per unit z and per inlier: counts at
        # lo < -z <= hi (inside the wall) minus the mirrored Gaussian tail at lo < z <= hi
        az = jnp.abs(z)
        far_pt = jnp.where(valid & (az > lo) & (az <= hi), jnp.where(z < 0, 1.0, -1.0), 0.0)
        pos_pt = jnp.where(valid & (z > 0) & (z <= k_weight), 1.0, 0.0)
        n_far = jnp.zeros(n_rings, q.dtype).at[ring].add(w * far_pt)
        n_inl = 2.0 / phi_k * jnp.zeros(n_rings, q.dtype).at[ring].add(w * pos_pt)
        lam = (float(np.sqrt(2.0 * np.pi)) / (hi - lo)) * jnp.maximum(n_far, 0.0) / jnp.maximum(
            n_inl, jnp.finfo(q.dtype).tiny)
        # inlier posterior of N(0, 1) against the background lam · Φ(-z) (logistic Φ)
        g = jnp.exp(-0.5 * z * z)
        t = g / (g + lam[ring] * jax.nn.sigmoid(-1.702 * z))
        wt = jnp.where(valid & (az <= k_weight), w * t, 0.0)
        ok = jnp.sum(wt > 0) >= 4
        c2, r2 = _gauss_newton_step(q, jnp.where(ok, wt, w), c, r, res, d, dist)
        return (c2, r2, sigma), None

    (c, r, sigma), _ = jax.lax.scan(round_, (c1, r1, sigma0), None, length=rounds)
    res = _residuals(q, c, r)[0]
    inl = valid & (jnp.abs(res) <= k_sigma * sigma)
    return c, r, jnp.where(jnp.sum(inl) >= 4, inl, valid)


def _cap_rings(q, valid, c, r, band, n_rings):
    """Ring index (0..n_rings-1) of each point: equal-width bins of ``cos`` of its angle to
    the axis of the points within ``band`` of the sphere ``(c, r)`` (equal-area rings on a
    cap). Background levels are estimated per ring, so they may vary from rim to centre."""
    res, d, dist = _residuals(q, c, r)
    near = valid & (jnp.abs(res) <= band)
    u = d / dist[:, None]
    axis = jnp.sum(jnp.where(near[:, None], u, 0.0), axis=0)
    axis = axis / jnp.maximum(jnp.linalg.norm(axis), jnp.finfo(q.dtype).tiny)
    cu = u @ axis
    lo = jnp.min(jnp.where(near, cu, jnp.inf))
    hi = jnp.max(jnp.where(near, cu, -jnp.inf))
    span = jnp.where(jnp.isfinite(hi - lo) & (hi > lo), hi - lo, 1.0)
    ring = jnp.floor((cu - jnp.where(jnp.isfinite(lo), lo, 0.0)) * (n_rings / span))
    return jnp.clip(jnp.where(jnp.isfinite(ring), ring, 0), 0, n_rings - 1).astype(jnp.int32)


def _one_sided_scale(res, band, k, sigma_prev):
    """Gaussian σ from the cleaner side of the residuals inside ``|res| <= k·σ_prev``.

    Outliers of range sensors lie on one side of the surface (in front of it); each side's
    RMS, corrected for truncation at kσ, estimates σ, and the smaller one is the less
    contaminated. Falls back to ``sigma_prev`` when a side has fewer than 3 points.
    """
    nd = statistics.NormalDist()
    trunc = 1.0 - 2.0 * k * nd.pdf(k) / (2.0 * nd.cdf(k) - 1.0)  # E[x²]/σ² of N(0,σ) on |x|<kσ

    def side(m):
        n = jnp.sum(m)
        s = jnp.sqrt(jnp.sum(jnp.where(m, res * res, 0.0)) / jnp.maximum(n, 1) / trunc)
        return jnp.where(n >= 3, s, jnp.inf)

    s = jnp.minimum(side(band & (res > 0)), side(band & (res < 0)))
    return jnp.where(jnp.isfinite(s) & (s > 0), s, sigma_prev)


# ------------------------------------------------------------------------------ core


@functools.partial(jax.jit, static_argnames=("method", "n_hypotheses", "rounds", "quantile"))
def fit_sphere_core(points, weights, mask, key, *, method="robust", threshold=None,
                    n_hypotheses=256, rounds=5, quantile=0.25):
    """Jitted fit of ONE padded point set; ``jax.vmap`` over leading axes for batches.

    No input checks and no host-side normalisation: use :func:`fit_sphere` for validated
    calls. The core computes in the dtype it is given (float32 unless ``jax_enable_x64``),
    so coordinates must be representable to well below the noise in that dtype: pass
    points relative to a nearby origin (float32 has 24 bits: 4e6 m is resolved to 0.25 m).
    :func:`fit_sphere` and :func:`fit_sphere_batch` centre and scale on the host in float64
    first and are exact far from the origin.

    Args:
      points: (N, 3) [m]; rows where ``mask`` is False may hold anything finite.
      weights: (N,) non-negative, any scale (divided by their valid maximum here).
      mask: (N,) bool, False = padding.
      key: a ``jax.random`` key (used by ``"robust"`` only; ``None`` for the others).
      method: one of :data:`METHODS` (static).
      threshold: ``None`` or a scalar [m], traced (no recompile per value): fixes the
        RANSAC inlier band; ``None`` (static choice) estimates it from the residuals.
      n_hypotheses, rounds: RANSAC samples and reweighting rounds (static ints).
      quantile: least-quantile score of the hypotheses (static).

    Returns:
      :class:`SphereFit` of jax arrays: center (3,), radius (), rms (), inliers (N,) bool.
      The result is NaN when the set is degenerate (callers inside a trace should check).
    """
    points = jnp.asarray(points)
    w = jnp.where(mask, jnp.asarray(weights, points.dtype), 0.0)
    wmax = jnp.max(w)
    w = w / jnp.where(wmax > 0, wmax, 1.0)
    q, m, s = _normalise(points, w)
    inl = w > 0
    if method == "kasa":
        c, r = _kasa_q(q, w)
    elif method == "hyper":
        c, r = _hyper_q(q, w)
    elif method == "geometric":
        c, r = _geometric_q(q, w, *_hyper_q(q, w))
    elif method == "robust":
        thr = None if threshold is None else threshold / s
        c, r, inl = _robust_q(q, w, key, thr, n_hypotheses, rounds, quantile)
    else:
        raise ValueError(f"method: expected one of {METHODS}, got {method!r}")
    res, _, _ = _residuals(q, c, r)
    wi = jnp.where(inl, w, 0.0)
    rms = jnp.sqrt(jnp.sum(wi * res * res) / jnp.maximum(jnp.sum(wi), 1e-30)) * s
    return SphereFit(center=m + s * c, radius=s * r, rms=rms, inliers=inl)


@functools.partial(jax.jit, static_argnames=("method", "n_hypotheses", "rounds", "quantile"))
def _fit_batch_core(points, weights, mask, keys, threshold, *, method, n_hypotheses, rounds,
                    quantile=0.25):
    """:func:`fit_sphere_core` vmapped over ``(B, N, 3)`` sets; ``threshold`` (B,) or None."""

    def one(p, w, m, k, t):
        return fit_sphere_core(p, w, m, k, method=method, threshold=t,
                               n_hypotheses=n_hypotheses, rounds=rounds, quantile=quantile)

    return jax.vmap(one)(points, weights, mask, keys, threshold)


# ---------------------------------------------------------------------------- public

BUCKET_FLOOR = 64  # smallest padded size of fit_sphere / fit_sphere_batch
MAX_HYPOTHESES = 16384  # the (n_hypotheses, 1024) score matrix: 128 MiB in float64
MAX_ROUNDS = 1000


def bucket_size(n: int) -> int:
    """Padded size used for ``n`` points: the smallest of 64, 96, 128, 192, 256, 384, ...
    (``2**k`` and ``3·2**(k-1)``) that holds ``n``.

    :func:`fit_sphere` pads every set to this size with ``mask=False`` rows, so scans of
    different sizes share a compiled program (two per octave of sizes) at the cost of at
    most 1.5x the work of the unpadded set.
    """
    n = max(int(n), 1)
    b = BUCKET_FLOOR
    while b < n:
        b = b * 3 // 2 if b & (b - 1) == 0 else b * 4 // 3
    return b


def _compute_dtype():
    return np.dtype(jax.dtypes.canonicalize_dtype(np.float64))


def _as_float_array(x, name):
    a = np.asarray(x)
    if a.dtype == object or a.dtype.kind not in "biuf":
        raise TypeError(f"{name}: expected a real numeric array, got dtype {a.dtype}")
    return a.astype(np.float64)


def _check_int(value, name, lo, hi):
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name}: expected an int, got {type(value).__name__} {value!r}")
    if not lo <= int(value) <= hi:
        raise ValueError(f"{name}: expected {lo} <= {name} <= {hi}, got {value!r}")
    return int(value)


def _check_options(method, threshold, n_hypotheses, rounds):
    """Validated ``(threshold as float or None, n_hypotheses, rounds)``."""
    if not isinstance(method, str) or method not in METHODS:
        raise ValueError(f"method: expected one of {METHODS}, got {method!r}")
    if threshold is not None:
        if isinstance(threshold, (bool, np.bool_)) or not isinstance(
                threshold, (int, float, np.integer, np.floating)):
            raise TypeError(f"threshold: expected a positive finite distance [m] or None, "
                            f"got {type(threshold).__name__} {threshold!r}")
        if not (np.isfinite(threshold) and threshold > 0):
            raise ValueError(f"threshold: expected a positive finite distance, got "
                             f"{threshold!r}")
        threshold = float(threshold)
    n_hypotheses = _check_int(n_hypotheses, "n_hypotheses", 1, MAX_HYPOTHESES)
    rounds = _check_int(rounds, "rounds", 0, MAX_ROUNDS)
    return threshold, n_hypotheses, rounds


def _check_key(key):
    if key is None:
        return jax.random.key(0)
    dt = getattr(key, "dtype", None)
    if dt is not None and jax.dtypes.issubdtype(dt, jax.dtypes.prng_key) and key.shape == ():
        return key
    if dt == np.uint32 and getattr(key, "shape", None) == (2,):  # legacy PRNGKey
        return key
    raise TypeError(f"key: expected a jax.random.key(seed) (or None), got "
                    f"{type(key).__name__} {getattr(key, 'shape', '')}")


class _Frame(NamedTuple):
    """Host (float64) frame of one set: ``p = origin + scale · q``."""

    q: np.ndarray  # (N, 3) normalised points, 0 on invalid rows
    w: np.ndarray  # (N,) weights / their valid maximum, 0 on invalid rows
    valid: np.ndarray  # (N,) bool: mask and relative weight representable in the dtype
    origin: np.ndarray  # (3,) weighted centroid [m]
    scale: float  # median distance of the valid points from the centroid [m]


def _check_one(points, weights, mask, name="points") -> _Frame:
    """Validate one set and move it to its normalised frame (all on the host, float64).

    Weights are divided by their largest valid value (1e300 and 1e-320 alike become O(1));
    relative weights below the smallest normal number of the compute dtype count as 0.
    Points are divided by a power of two near their largest coordinate (exact), centred on
    their weighted mean and divided by the median distance from it, so the jitted fit sees
    an O(1) problem whatever the offset (UTM coordinates) or the scale (1e-200 .. 1e300).
    """
    p = _as_float_array(points, name)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"{name}: expected an (N, 3) array of 3-D points, got shape {p.shape}")
    n = p.shape[0]
    if not np.all(np.isfinite(p)):
        raise ValueError(f"{name}: expected finite values, got NaN or inf")
    if weights is None:
        wt = np.ones(n)
    else:
        wt = _as_float_array(weights, "weights")
        if wt.shape != (n,):
            raise ValueError(f"weights: expected shape ({n},), got {wt.shape}")
        if not np.all(np.isfinite(wt)) or np.any(wt < 0):
            raise ValueError("weights: expected finite non-negative values")
    if mask is None:
        mk = np.ones(n, bool)
    else:
        mk = np.asarray(mask)
        if mk.shape != (n,) or mk.dtype != bool:
            raise ValueError(f"mask: expected a bool array of shape ({n},), got "
                             f"{mk.dtype} {mk.shape}")
    wmax = float(np.max(wt[mk], initial=0.0))
    if not wmax > 0:
        raise ValueError(f"weights: expected a positive weight on some valid (mask True) "
                         f"point, got all zero ({name})")
    wr = np.where(mk, wt / wmax, 0.0)
    wr = np.where(wr >= np.finfo(_compute_dtype()).tiny, wr, 0.0)
    valid = wr > 0
    nv = int(valid.sum())
    if nv < 4:
        raise ValueError(f"{name}: expected at least 4 valid points (mask True, weight > 0 "
                         f"relative to the largest), got {nv}")
    pv = p[valid]
    amax = float(np.max(np.abs(pv)))
    unit = 2.0 ** np.floor(np.log2(amax)) if amax > 0 else 1.0  # exact division
    p0 = pv / unit  # |p0| < 2
    m0 = np.sum(wr[valid, None] * p0, axis=0) / np.sum(wr[valid])
    d = p0 - m0
    dist = np.sqrt(np.sum(d * d, axis=1))
    s0 = float(np.median(dist))
    s0 = s0 if s0 > 0 else float(np.max(dist))
    if not s0 > 0:
        raise ValueError(f"{name}: expected distinct points, got {nv} copies of one point")
    qv = d / s0
    sv = np.linalg.svd(qv - qv.mean(axis=0), compute_uv=False)
    if not sv[0] > 0 or sv[-1] / sv[0] < COPLANAR_TOL:
        raise ValueError(f"{name}: expected points not (near-)coplanar, got singular value "
                         f"ratio {sv[-1] / sv[0] if sv[0] > 0 else 0.0:.3g} < {COPLANAR_TOL}")
    q = np.zeros((n, 3))
    q[valid] = qv
    return _Frame(q=q, w=wr, valid=valid, origin=m0 * unit, scale=s0 * unit)


def _pad_rows(a, size):
    """``a (N, ...)`` padded with zero rows to ``(size, ...)``."""
    out = np.zeros((size,) + a.shape[1:], a.dtype)
    out[: a.shape[0]] = a
    return out


def _to_metres(fr: _Frame, c, r, rms, method, name):
    """Map a normalised fit back in float64 and refuse a non-finite or degenerate result."""
    with np.errstate(over="ignore", invalid="ignore"):  # checked just below
        center = fr.origin + fr.scale * np.asarray(c, np.float64)
        radius = fr.scale * float(r)
        rms = fr.scale * float(rms)
    if not (np.all(np.isfinite(center)) and np.isfinite(radius) and np.isfinite(rms)
            and radius > 0):
        raise ValueError(f"{name}: the {method!r} fit gave no finite sphere (centre "
                         f"{center.tolist()}, radius {radius!r}, rms {rms!r}); the points "
                         f"do not determine a sphere representable in float64")
    return center, radius, rms


def fit_sphere(points, weights=None, method="robust", mask=None, key=None, *, threshold=None,
               n_hypotheses=256, rounds=5) -> SphereFit:
    """Fit a sphere to ``points (N, 3)`` [m]; see the module docstring for the methods.

    The set is checked, centred on its weighted mean and scaled to O(1) on the host in
    float64, padded to :func:`bucket_size` ``(N)`` rows with ``mask=False`` and fitted by the
    jitted :func:`fit_sphere_core`; the result is mapped back in float64. So far-off
    coordinates (UTM: 5e5, 4e6 m) lose nothing even in float32, weights and coordinates of
    any finite magnitude work, and sets of different sizes share one compiled program per
    bucket (64, 96, 128, 192, ...). ``"robust"`` is deterministic given ``key`` and does
    not depend on the bucket: its random draws depend only on ``key`` and the number of
    valid points (padding changes results by float rounding only).

    Args:
      points: (N, 3) [m], finite.
      weights: (N,) finite, non-negative, not all zero (default 1); only ratios matter.
      method: one of ``"kasa"``, ``"hyper"``, ``"geometric"``, ``"robust"``.
      mask: (N,) bool, True = use the row (default all).
      key: ``jax.random.key`` seeding RANSAC (default ``jax.random.key(0)``).
      threshold: RANSAC inlier band [m] (default: robust scale estimate).
      n_hypotheses: RANSAC samples, int in [1, 16384].
      rounds: reweighting rounds, int in [0, 1000].

    Returns:
      :class:`SphereFit` of numpy arrays: center (3,) float64 [m], radius () [m], rms () [m]
      and inliers (N,) bool.

    Raises:
      ValueError: naming the argument, for non-(N, 3) or non-finite points, bad weights or
        mask, fewer than 4 valid points, (near-)coplanar points, an unknown method, a bad
        threshold/count, or a fit that is not a finite sphere.
      TypeError: for non-numeric arrays, non-int counts (``n_hypotheses=2.7``) or a bad key.

    Example:
      >>> u = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, 0, 1.0], [0, -1, 0]])
      >>> f = fit_sphere(u * 0.05 + [5e5, 4e6, 100.0], method="kasa")
      >>> round(float(f.radius), 6), np.round(f.center, 6).tolist()  # float32 or float64
      (0.05, [500000.0, 4000000.0, 100.0])
    """
    threshold, n_hypotheses, rounds = _check_options(method, threshold, n_hypotheses, rounds)
    fr = _check_one(points, weights, mask)
    key = _check_key(key)
    n = fr.q.shape[0]
    size = bucket_size(n)
    thr = None if threshold is None else threshold / fr.scale
    f = fit_sphere_core(_pad_rows(fr.q, size), _pad_rows(fr.w, size),
                        _pad_rows(fr.valid, size), key, method=method, threshold=thr,
                        n_hypotheses=n_hypotheses, rounds=rounds)
    center, radius, rms = _to_metres(fr, f.center, f.radius, f.rms, method, "points")
    inliers = np.asarray(f.inliers)[:n] & fr.valid
    return SphereFit(center=center, radius=np.float64(radius), rms=np.float64(rms),
                     inliers=inliers)


def fit_sphere_batch(points, weights=None, method="robust", mask=None, key=None, *,
                     threshold=None, n_hypotheses=256, rounds=5) -> SphereFit:
    """Batched :func:`fit_sphere` over padded sets ``points (B, N, 3)``, ``mask (B, N)``.

    Each set is validated and normalised like :func:`fit_sphere` (its own float64 frame);
    N is padded to :func:`bucket_size`; ``key`` is split into one key per set. Returns a
    :class:`SphereFit` of numpy arrays: center (B, 3), radius (B,), rms (B,), inliers (B, N).
    Raises like :func:`fit_sphere`, naming ``points[i]`` for a bad set.
    """
    threshold, n_hypotheses, rounds = _check_options(method, threshold, n_hypotheses, rounds)
    p = _as_float_array(points, "points")
    if p.ndim != 3 or p.shape[2] != 3:
        raise ValueError(f"points: expected a (B, N, 3) batch of 3-D points, got {p.shape}")
    b, n = p.shape[:2]
    if b < 1:
        raise ValueError("points: expected at least one set, got B = 0")
    wt = np.ones((b, n)) if weights is None else _as_float_array(weights, "weights")
    mk = np.ones((b, n), bool) if mask is None else np.asarray(mask)
    if wt.shape != (b, n):
        raise ValueError(f"weights: expected shape ({b}, {n}), got {wt.shape}")
    if mk.shape != (b, n):
        raise ValueError(f"mask: expected shape ({b}, {n}), got {mk.shape}")
    frames = [_check_one(p[i], wt[i], mk[i], name=f"points[{i}]") for i in range(b)]
    keys = jax.random.split(_check_key(key), b)
    size = bucket_size(n)
    thr = None if threshold is None else np.array([threshold / fr.scale for fr in frames])
    f = _fit_batch_core(np.stack([_pad_rows(fr.q, size) for fr in frames]),
                        np.stack([_pad_rows(fr.w, size) for fr in frames]),
                        np.stack([_pad_rows(fr.valid, size) for fr in frames]), keys, thr,
                        method=method, n_hypotheses=n_hypotheses, rounds=rounds)
    cs, rs, rmss = np.asarray(f.center), np.asarray(f.radius), np.asarray(f.rms)
    out = [_to_metres(fr, cs[i], rs[i], rmss[i], method, f"points[{i}]")
           for i, fr in enumerate(frames)]
    inliers = np.asarray(f.inliers)[:, :n] & np.stack([fr.valid for fr in frames])
    return SphereFit(center=np.stack([o[0] for o in out]),
                     radius=np.array([o[1] for o in out]),
                     rms=np.array([o[2] for o in out]), inliers=inliers)
