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
All fits run on points centred on their weighted centroid and scaled to unit RMS radius.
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
    """Weighted centroid ``m``, scale ``s`` and ``q = (p - m) / s`` (zero where w == 0)."""
    wsum = jnp.sum(w)
    m = jnp.sum(w[:, None] * points, axis=0) / wsum
    d = jnp.where(w[:, None] > 0, points - m[None, :], 0.0)
    s = jnp.sqrt(jnp.sum(w * jnp.sum(d * d, axis=1)) / wsum)
    s = jnp.where(s > 0, s, 1.0)
    return d / s, m, s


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
    exact = lam[0] <= 1e-12 * lam[-1]  # (near-)interpolating data: null vector of M
    lam_c = jnp.maximum(lam, 1e-300)
    y = (v * jnp.sqrt(lam_c)[None, :]) @ v.T
    yinv = (v / jnp.sqrt(lam_c)[None, :]) @ v.T
    qm = y @ jnp.linalg.solve(nmat, y)
    qm = 0.5 * (qm + qm.T)
    mu, u = jnp.linalg.eigh(qm)
    idx = jnp.argmin(jnp.where(mu > 0, mu, jnp.inf))
    a_gen = yinv @ u[:, idx]
    a = jnp.where(exact, v[:, 0], a_gen)
    big_a, bb, e = a[0], a[1:4], a[4]
    big_a = jnp.where(big_a == 0, 1e-300, big_a)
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
    # hypotheses are scored on a random subset (with replacement) of n_score valid points
    n_sub = min(q.shape[0], n_score)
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
    sigma0 = jnp.maximum(qk[best] / z_q, 1e-12)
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
            sigma = _one_sided_scale(res, valid & (jnp.abs(res) <= k_sigma * sigma), k_sigma,
                                     sigma)
        z = res / sigma
        # one-sided background level per ring, per unit z and per inlier: counts at
        # lo < -z <= hi (inside the wall) minus the mirrored Gaussian tail at lo < z <= hi
        az = jnp.abs(z)
        far_pt = jnp.where(valid & (az > lo) & (az <= hi), jnp.where(z < 0, 1.0, -1.0), 0.0)
        pos_pt = jnp.where(valid & (z > 0) & (z <= k_weight), 1.0, 0.0)
        n_far = jnp.zeros(n_rings, q.dtype).at[ring].add(w * far_pt)
        n_inl = 2.0 / phi_k * jnp.zeros(n_rings, q.dtype).at[ring].add(w * pos_pt)
        lam = (float(np.sqrt(2.0 * np.pi)) / (hi - lo)) * jnp.maximum(n_far, 0.0) / jnp.maximum(
            n_inl, 1e-300)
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
    axis = axis / jnp.maximum(jnp.linalg.norm(axis), 1e-300)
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


@functools.partial(
    jax.jit, static_argnames=("method", "threshold", "n_hypotheses", "rounds", "quantile")
)
def fit_sphere_core(points, weights, mask, key, *, method="robust", threshold=None,
                    n_hypotheses=256, rounds=5, quantile=0.25):
    """Jitted fit of ONE padded point set; ``jax.vmap`` over leading axes for batches.

    ``points (N, 3)``, ``weights (N,)`` non-negative, ``mask (N,) bool`` (False = padding),
    ``key`` a ``jax.random`` key (used by ``"robust"`` only). No input checks: use
    :func:`fit_sphere` for validated calls. ``threshold`` (static, metres) fixes the
    RANSAC inlier band; ``None`` estimates it as 3·1.4826·median|residual| of the inliers.
    """
    points = jnp.asarray(points)
    w = jnp.where(mask, jnp.asarray(weights, points.dtype), 0.0)
    q, m, s = _normalise(points, w)
    inl = w > 0
    if method == "kasa":
        c, r = _kasa_q(q, w)
    elif method == "hyper":
        c, r = _hyper_q(q, w)
    elif method == "geometric":
        c, r = _geometric_q(q, w, *_hyper_q(q, w))
    elif method == "robust":
        c, r, inl = _robust_scaled(q, w, key, threshold, s, n_hypotheses, rounds, quantile)
    else:
        raise ValueError(f"method: expected one of {METHODS}, got {method!r}")
    res, _, _ = _residuals(q, c, r)
    wi = jnp.where(inl, w, 0.0)
    rms = jnp.sqrt(jnp.sum(wi * res * res) / jnp.maximum(jnp.sum(wi), 1e-300)) * s
    return SphereFit(center=m + s * c, radius=s * r, rms=rms, inliers=inl)


def _robust_scaled(q, w, key, threshold, s, n_hypotheses, rounds, quantile):
    """RANSAC with a metric threshold converted to normalised units (s is traced)."""
    if threshold is None:
        return _robust_q(q, w, key, None, n_hypotheses, rounds, quantile)
    return _robust_q(q, w, key, threshold / s, n_hypotheses, rounds, quantile)


# ---------------------------------------------------------------------------- public


def _check_one(points, weights, mask, name="points"):
    p = np.asarray(points, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"{name}: expected an (N, 3) array of 3-D points, got shape {p.shape}")
    n = p.shape[0]
    if not np.all(np.isfinite(p)):
        raise ValueError(f"{name}: expected finite values, got NaN or inf")
    if weights is None:
        wt = np.ones(n)
    else:
        wt = np.asarray(weights, dtype=float)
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
    valid = mk & (wt > 0)
    nv = int(valid.sum())
    if nv < 4:
        raise ValueError(f"{name}: expected at least 4 valid points (mask True, weight > 0), "
                         f"got {nv}")
    pv = p[valid]
    sv = np.linalg.svd(pv - pv.mean(axis=0), compute_uv=False)
    if not sv[0] > 0 or sv[-1] / sv[0] < COPLANAR_TOL:
        raise ValueError(f"{name}: expected points not (near-)coplanar, got singular value "
                         f"ratio {sv[-1] / sv[0] if sv[0] > 0 else 0.0:.3g} < {COPLANAR_TOL}")
    return p, wt, mk


def _check_options(method, threshold, n_hypotheses, rounds):
    if method not in METHODS:
        raise ValueError(f"method: expected one of {METHODS}, got {method!r}")
    if threshold is not None and not (np.isfinite(threshold) and threshold > 0):
        raise ValueError(f"threshold: expected a positive finite distance, got {threshold!r}")
    if int(n_hypotheses) < 1:
        raise ValueError(f"n_hypotheses: expected >= 1, got {n_hypotheses!r}")
    if int(rounds) < 0:
        raise ValueError(f"rounds: expected >= 0, got {rounds!r}")


def fit_sphere(points, weights=None, method="robust", mask=None, key=None, *, threshold=None,
               n_hypotheses=256, rounds=5) -> SphereFit:
    """Fit a sphere to ``points (N, 3)`` [m]; see the module docstring for the methods.

    ``weights (N,)`` non-negative (default 1), ``mask (N,) bool`` marks valid rows (padding
    False), ``key`` seeds RANSAC (default ``jax.random.key(0)``), ``threshold`` [m] fixes
    the RANSAC inlier band (default: robust scale estimate). Raises ``ValueError`` naming the
    argument for non-(N, 3) or non-finite input, fewer than 4 valid points, (near-)coplanar
    points, bad weights/mask, or an unknown method.
    """
    _check_options(method, threshold, n_hypotheses, rounds)
    p, wt, mk = _check_one(points, weights, mask)
    key = jax.random.key(0) if key is None else key
    t = None if threshold is None else float(threshold)
    return fit_sphere_core(jnp.asarray(p), jnp.asarray(wt), jnp.asarray(mk), key,
                           method=method, threshold=t, n_hypotheses=int(n_hypotheses),
                           rounds=int(rounds))


def fit_sphere_batch(points, weights=None, method="robust", mask=None, key=None, *,
                     threshold=None, n_hypotheses=256, rounds=5) -> SphereFit:
    """Batched :func:`fit_sphere` over padded sets ``points (B, N, 3)``, ``mask (B, N)``.

    Each set is validated like :func:`fit_sphere`; ``key`` is split into one key per set.
    """
    _check_options(method, threshold, n_hypotheses, rounds)
    p = np.asarray(points, dtype=float)
    if p.ndim != 3 or p.shape[2] != 3:
        raise ValueError(f"points: expected a (B, N, 3) batch of 3-D points, got {p.shape}")
    b, n = p.shape[:2]
    wt = np.ones((b, n)) if weights is None else np.asarray(weights, dtype=float)
    mk = np.ones((b, n), bool) if mask is None else np.asarray(mask)
    if wt.shape != (b, n):
        raise ValueError(f"weights: expected shape ({b}, {n}), got {wt.shape}")
    if mk.shape != (b, n):
        raise ValueError(f"mask: expected shape ({b}, {n}), got {mk.shape}")
    for i in range(b):
        _check_one(p[i], wt[i], mk[i], name=f"points[{i}]")
    key = jax.random.key(0) if key is None else key
    keys = jax.random.split(key, b)
    t = None if threshold is None else float(threshold)
    fn = functools.partial(fit_sphere_core, method=method, threshold=t,
                           n_hypotheses=int(n_hypotheses), rounds=int(rounds))
    return jax.vmap(fn)(jnp.asarray(p), jnp.asarray(wt), jnp.asarray(mk), keys)
