"""Lexical analysis: detections + RGB-D frame -> tokens (thesis ch.5 §3.1 Alg.1, ch.6 §II-B.2).

A token holds the class and probability from the detector, the box centre, width and height
in pixels (ch.5 eq.1-3), the 3D centre of the object from the valid depth in a central window
of the box (ch.6 eq.1-5, corrected), the grey-level histogram peak and sum of the box (ch.5
Fig.5) and a life time (0 here; the tracker updates it).

Conventions
-----------
* Boxes are ``x0, y0, x1, y1`` in continuous pixel coordinates (pixel ``j`` covers
  ``[j, j+1)``), as the detector returns them. They are first clipped to the image
  ``[0, W] × [0, H]``; width, height and centre describe the clipped (visible) box:
  ``height = y1 - y0`` (eq.1), ``width = x1 - x0`` (eq.2), ``centre = (x0 + width/2,
  y0 + height/2)`` (eq.3, written ``(u, v)`` = (column, row)).
* The pixels of an interval ``[lo, hi)`` are those that overlap it: ``floor(lo) ..
  ceil(hi) - 1`` (at least the pixel holding ``lo``), clipped to the image. The box's pixels
  give the histogram; the central window's pixels give the 3D centre.
* Central window (ch.6 eq.5): ``centre ± (window/2)·height`` in rows and ``centre ±
  (window/2)·width`` in columns, each axis about its own centre coordinate (the thesis's
  eq.5 uses one ``C_timg`` for both axes — erratum 7). ``window = 0.2`` is ch.6's "20 % of
  the box's height and width" (``0.1`` each side): 20 % of each side, i.e. 4 % of the box
  area. ch.5 Alg.1 used ``window = 0.6`` ("reduced 40 %", ``0.3`` each side).
* 3D centre (ch.6 eq.1-4, corrected): the mean of the back-projected valid points of the
  window, divided by the number of valid points (the thesis divides by ``CH_end·CW_end`` —
  erratum 7). A depth pixel is valid when finite and ``> 0`` (Alg.1 ``notNull``). Pixel
  ``(i, j)`` with depth ``z`` back-projects with the pinhole model whose principal point is
  in pixel-index coordinates (Kinect/PCL ``cx = 319.5`` for 640 columns):
  ``x = (j - cx)·z/fx, y = (i - cy)·z/fy``. Camera frame: x right, y down, z forward.
  No valid point -> ``valid3d = False`` and position 0.
* Sensor frame (z up, as ROS ``base_link``): ``x_s = z, y_s = -x, z_s = -y``.
* Grey image: an RGB input is converted as OpenCV's ``COLOR_RGB2GRAY`` does for 8-bit data,
  ``Y = (9798 R + 19235 G + 3735 B + 2^14) >> 15`` (BT.601 weights 0.299/0.587/0.114 in
  15-bit fixed point; equal to OpenCV 5.1 on all 2^24 colours).
  Histogram: 256 bins, exact counts over the box pixels; ``hist_peak`` = argmax bin (lowest
  bin on ties, as ``np.argmax``), ``hist_sum`` = sum of the histogram = number of pixels in
  the clipped box (ch.5: "the sum of all values").

Implementation (no Python loop over boxes; one jitted call per frame for a padded batch of K
boxes):

* window sums: separable masks ``R (K, H)`` and ``C (K, W)``; ``Σ_window f = Σ_j C_kj
  (R @ f)_kj`` for ``f`` = valid count, ``z``, and ``(i - cy)/fy · z``; the column weight
  ``(j - cx)/fx`` gives ``Σ x``. Cost ``O(K·H·W)`` multiply-adds (matmuls), no cancellation
  between large prefix sums (float32-safe, unlike summed-area tables of ``j·z``).
* exact histograms: an integral histogram over ``tile × tile`` pixel tiles gives the counts
  of the tile-aligned interior of each box (4 lookups of 256 bins); the remaining border
  strips (< ``tile`` rows at top and bottom, < ``tile`` columns at left and right) are
  gathered with fixed capacity ``2·(tile-1)·(H + W)`` pixels per box and scattered into the
  box's bins. Exact, and about ``H·W / (2·(tile-1)·(H+W))`` times fewer scatter updates per
  box than a full masked bincount (≈ 9× for 640×480 with ``tile = 16``; measured 20 ms vs
  120 ms for K = 32 on the 2-core CPU).

Fast modes (for >= 1,000 frames/s on a 2-core CPU; the exact modes above touch every pixel of
the frame, ~1 ms for 640x480 there):

* ``samples=S`` (3D centre): instead of every pixel of the central window, a grid of at most
  ``S x S`` pixels of it: along each axis with ``n`` window pixels starting at ``a`` and
  ``m = min(n, S)`` samples, sample ``t = 0..m-1`` is pixel ``a + ((2t + 1)·n) // (2m)``
  (the pixel holding the centre of the t-th of m equal parts; integer arithmetic). A window
  of at most ``S`` rows and ``S`` columns is therefore averaged exactly; a larger one from a
  regular subsample. ``n_valid`` counts the sampled valid points. Cost ``O(K·S²)`` gathers.
* ``hist_samples=S`` (histogram): the same grid over the whole box, ``np.bincount`` of the
  sampled grey levels; ``hist_peak`` is the argmax of that sampled histogram. ``hist_sum``
  is always the exact pixel count of the clipped box (the sum of the full histogram).
* ``histograms=False``: no histogram; ``hist_peak = -1`` (ch.5's matcher then sees equal
  peaks), ``hist_sum`` still the box's pixel count.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

N_BINS = 256
DEFAULT_WINDOW = 0.2  # ch.6 eq.5: ±10 % of height and width about the centre
ALG1_WINDOW = 0.6  # ch.5 Alg.1: ±30 %
DEFAULT_TILE = 16  # fastest measured at 640×480 on the 2-core CPU (tile 4: 10× slower)
_GREY_RGB = (9798, 19235, 3735)  # OpenCV 5 RGB2GRAY, 15-bit fixed point (checked: all 2^24)
_GREY_SHIFT = 15


class Tokens(NamedTuple):
    """Tokens of one frame for a padded batch of K boxes (``mask`` False = padding)."""

    class_id: jax.Array  # (K,) int32 detector class index
    prob: jax.Array  # (K,) detector score
    center: jax.Array  # (K, 2) box centre (u, v) [pixels], ch.5 eq.3
    width: jax.Array  # (K,) box width [pixels], ch.5 eq.2
    height: jax.Array  # (K,) box height [pixels], ch.5 eq.1
    position: jax.Array  # (K, 3) 3D centre, camera frame x right, y down, z forward [m]
    position_sensor: jax.Array  # (K, 3) same point, sensor frame x fwd, y left, z up [m]
    valid3d: jax.Array  # (K,) bool, at least one valid depth point in the window
    n_valid: jax.Array  # (K,) int32 valid depth points averaged
    hist_peak: jax.Array  # (K,) int32 argmax grey bin of the box (0..255; -1 = not computed)
    hist_sum: jax.Array  # (K,) int32 sum of the box histogram (= pixels in the box)
    life_time: jax.Array  # (K,) [s], 0 here; updated by the tracker
    mask: jax.Array  # (K,) bool


# ---------------------------------------------------------------------------- helpers


def rgb_to_grey(rgb):
    """uint8 ``(H, W, 3)`` RGB -> uint8 ``(H, W)`` exactly as OpenCV ``COLOR_RGB2GRAY``."""
    c = jnp.asarray(rgb).astype(jnp.int32)
    y = (c[..., 0] * _GREY_RGB[0] + c[..., 1] * _GREY_RGB[1] + c[..., 2] * _GREY_RGB[2]
         + (1 << (_GREY_SHIFT - 1))) >> _GREY_SHIFT
    return y.astype(jnp.uint8)


def _span(lo, hi, n, nonempty):
    """Inclusive pixel index range ``[a, b]`` overlapping ``[lo, hi)``, clipped to ``0..n-1``.

    At least the pixel holding ``lo``; ``ok`` False when clipped away or ``nonempty`` False.
    """
    a = jnp.floor(lo).astype(jnp.int32)
    b = jnp.maximum(jnp.ceil(hi).astype(jnp.int32) - 1, a)
    a, b = jnp.maximum(a, 0), jnp.minimum(b, n - 1)
    ok = nonempty & (a <= b)
    return a, b, ok


def _range_mask(a, b, ok, n):
    """``(K, n)`` bool: index ``t`` in ``[a_k, b_k]`` and ``ok_k``."""
    t = jnp.arange(n, dtype=jnp.int32)[None, :]
    return (t >= a[:, None]) & (t <= b[:, None]) & ok[:, None]


def _integral_histogram(grey, tile):
    """Integral histogram over complete ``tile × tile`` tiles: ``(ny+1, nx+1, 256)`` int32."""
    h, w = grey.shape
    ny, nx = h // tile, w // tile
    g = grey[: ny * tile, : nx * tile].astype(jnp.int32)
    ty = jnp.arange(ny * tile, dtype=jnp.int32)[:, None] // tile
    tx = jnp.arange(nx * tile, dtype=jnp.int32)[None, :] // tile
    flat = ((ty * nx + tx) * N_BINS + g).reshape(-1)
    counts = jnp.zeros(ny * nx * N_BINS, jnp.int32).at[flat].add(1).reshape(ny, nx, N_BINS)
    # 2-D prefix sums as two matmuls with triangular ones: exact in float32 while every
    # count < 2^24, else integer (jnp.cumsum lowers to an O(n²) reduce_window on XLA:CPU)
    acc = jnp.float32 if h * w < 2 ** 24 else jnp.int32
    ly = jnp.tril(jnp.ones((ny, ny), acc))
    lx = jnp.tril(jnp.ones((nx, nx), acc))
    integ = jnp.einsum("ab,bcn,dc->adn", ly, counts.astype(acc), lx).astype(jnp.int32)
    return jnp.pad(integ, ((1, 0), (1, 0), (0, 0)))


def _box_histograms(grey, ra, rb, ca, cb, ok, tile):
    """Exact 256-bin histograms ``(K, 256)`` int32 of the pixel boxes rows ``ra..rb``, columns
    ``ca..cb`` (inclusive, ``ok`` False -> zeros): tile-aligned interior from the integral
    histogram plus the border strips (see the module docstring)."""
    h, w = grey.shape
    k = ra.shape[0]
    if k == 0:
        return jnp.zeros((0, N_BINS), jnp.int32)
    g = grey.astype(jnp.int32)
    integ = _integral_histogram(grey, tile)

    def split(a, b):
        # rows a..b (inclusive) = top [a, m0) + middle [m0, m1) (whole tiles) + bottom [m1, b]
        end = b + 1
        m0 = jnp.minimum(((a + tile - 1) // tile) * tile, end)
        m1 = jnp.maximum((end // tile) * tile, m0)
        return m0, m1, end

    r0, r1, rend = split(ra, rb)
    c0, c1, cend = split(ca, cb)
    okf = ok.astype(jnp.int32)

    # interior: integral-histogram lookups at tile corners
    ty0, ty1, tx0, tx1 = r0 // tile, r1 // tile, c0 // tile, c1 // tile
    interior = (integ[ty1, tx1] - integ[ty0, tx1] - integ[ty1, tx0] + integ[ty0, tx0])
    hist = interior * okf[:, None]

    def strip(row0, nrows_max, row_end, col0, ncols_max, col_end):
        # (K, nrows_max, ncols_max) pixels rows row0+t < row_end, cols col0+s < col_end
        t = jnp.arange(nrows_max, dtype=jnp.int32)
        s = jnp.arange(ncols_max, dtype=jnp.int32)
        rows = row0[:, None] + t[None, :]  # (K, R)
        cols = col0[:, None] + s[None, :]  # (K, S)
        vr = rows < row_end[:, None]
        vc = cols < col_end[:, None]
        vals = g[jnp.clip(rows, 0, h - 1)[:, :, None], jnp.clip(cols, 0, w - 1)[:, None, :]]
        wgt = (vr[:, :, None] & vc[:, None, :] & ok[:, None, None]).astype(jnp.int32)
        return vals.reshape(k, -1), wgt.reshape(k, -1)

    n = tile - 1
    parts = [strip(ra, n, r0, ca, w, cend),  # top rows, whole box width
             strip(r1, n, rend, ca, w, cend),  # bottom rows
             strip(r0, h, r1, ca, n, c0),  # middle rows, left columns
             strip(r0, h, r1, c1, n, cend)]  # middle rows, right columns
    vals = jnp.concatenate([p[0] for p in parts], axis=1)
    wgt = jnp.concatenate([p[1] for p in parts], axis=1)
    kk = jnp.broadcast_to(jnp.arange(k, dtype=jnp.int32)[:, None], vals.shape)
    return hist.at[kk, vals].add(wgt)


def _grid(a, b, ok, s):
    """Sample indices ``(K, s)`` int32 and validity ``(K, s)`` of the inclusive ranges
    ``a..b`` (at most ``s`` samples each; see the module docstring, "Fast modes")."""
    n = jnp.where(ok, b - a + 1, 0)
    m = jnp.minimum(n, s)
    t = jnp.arange(s, dtype=jnp.int32)[None, :]
    idx = a[:, None] + ((2 * t + 1) * n[:, None]) // jnp.maximum(2 * m[:, None], 1)
    return idx, t < m[:, None]


def _sampled_window_sums(depth, wra, wrb, wca, wcb, win_ok, fx, fy, cx, cy, s):
    """(n, Σx, Σy, Σz) of the valid depth points on the sample grid of each window."""
    h, w = depth.shape
    ri, rv = _grid(wra, wrb, win_ok, s)  # (K, s)
    ci, cv = _grid(wca, wcb, win_ok, s)
    ri, ci = jnp.clip(ri, 0, h - 1), jnp.clip(ci, 0, w - 1)
    z = depth[ri[:, :, None], ci[:, None, :]]  # (K, s, s)
    ok = rv[:, :, None] & cv[:, None, :] & jnp.isfinite(z) & (z > 0)
    z = jnp.where(ok, z, 0.0)
    fdt = depth.dtype
    yw = (ri.astype(fdt) - cy) / fy  # (K, s)
    xw = (ci.astype(fdt) - cx) / fx
    n = jnp.sum(ok, axis=(1, 2)).astype(fdt)
    s_z = jnp.sum(z, axis=(1, 2))
    s_x = jnp.sum(z * xw[:, None, :], axis=(1, 2))
    s_y = jnp.sum(z * yw[:, :, None], axis=(1, 2))
    return n, s_x, s_y, s_z


def _sampled_histograms(grey, ra, rb, ca, cb, ok, s):
    """``(K, 256)`` int32 histograms of the sample grid of each box (``ok`` False: zeros);
    ``grey`` may be RGB ``(H, W, 3)``: only the samples are converted."""
    h, w = grey.shape[:2]
    k = ra.shape[0]
    ri, rv = _grid(ra, rb, ok, s)
    ci, cv = _grid(ca, cb, ok, s)
    g = grey[jnp.clip(ri, 0, h - 1)[:, :, None], jnp.clip(ci, 0, w - 1)[:, None, :]]
    if g.ndim == 4:
        g = rgb_to_grey(g)
    wgt = (rv[:, :, None] & cv[:, None, :]).astype(jnp.int32).reshape(k, -1)
    kk = jnp.broadcast_to(jnp.arange(k, dtype=jnp.int32)[:, None], wgt.shape)
    return jnp.zeros((k, N_BINS), jnp.int32).at[kk, g.reshape(k, -1).astype(jnp.int32)].add(wgt)


# ------------------------------------------------------------------------------- core


def lexical_tokens(depth, grey, boxes, scores, classes, box_mask, intrinsics,
                   window=DEFAULT_WINDOW, *, tile: int = DEFAULT_TILE,
                   samples: int | None = None, histograms: bool = True,
                   hist_samples: int | None = None) -> Tokens:
    """Tokens of ONE frame (pure, unchecked; jit with :data:`lexical_core`, vmap over frames).

    Args:
      depth: ``(H, W)`` float depth [m]; 0, negative, NaN or inf = invalid.
      grey: ``(H, W)`` uint8 grey image, or ``(H, W, 3)`` uint8 RGB (converted).
      boxes: ``(K, 4)`` x0, y0, x1, y1 [pixels] with x1 >= x0, y1 >= y0.
      scores: ``(K,)`` detector scores.  classes: ``(K,)`` int class indices.
      box_mask: ``(K,)`` bool, False = padding.
      intrinsics: ``(4,)`` fx, fy, cx, cy [pixels].
      window: central window fraction of height and width (ch.6: 0.2; ch.5 Alg.1: 0.6).
      tile: static tile size of the integral histogram.
      samples: static; None = every window pixel (exact), S = at most S x S grid samples of
        the window ("Fast modes" in the module docstring).
      histograms: static; False = no histogram (``hist_peak`` = -1; ``grey`` unused, may be
        any array).
      hist_samples: static; None = exact histogram of every box pixel, S = of an S x S grid.

    Returns:
      :class:`Tokens` with K entries.
    """
    depth = jnp.asarray(depth)
    fdt = depth.dtype if jnp.issubdtype(depth.dtype, jnp.floating) else jnp.float32
    depth = depth.astype(fdt)
    grey = jnp.asarray(grey)
    if histograms and hist_samples is None and grey.ndim == 3:
        grey = rgb_to_grey(grey)  # (the sampled histogram converts its samples only)
    h, w = depth.shape
    boxes = jnp.asarray(boxes, fdt)
    box_mask = jnp.asarray(box_mask, bool)
    fx, fy, cx, cy = (jnp.asarray(intrinsics, fdt)[i] for i in range(4))
    window = jnp.asarray(window, fdt)

    # clip to the image; ch.5 eq.1-3 on the visible box
    x0 = jnp.clip(boxes[:, 0], 0, w)
    x1 = jnp.clip(boxes[:, 2], 0, w)
    y0 = jnp.clip(boxes[:, 1], 0, h)
    y1 = jnp.clip(boxes[:, 3], 0, h)
    bw, bh = x1 - x0, y1 - y0  # eq.2, eq.1
    uc, vc = x0 + bw / 2, y0 + bh / 2  # eq.3
    nonempty = box_mask & (bw > 0) & (bh > 0)

    # box pixels (histogram) and central-window pixels (3D centre, ch.6 eq.5 corrected:
    # rows about the row centre, columns about the column centre)
    ra, rb, rok = _span(y0, y1, h, nonempty)
    ca, cb, cok = _span(x0, x1, w, nonempty)
    box_ok = rok & cok
    half = window / 2
    wra, wrb, wrok = _span(vc - half * bh, vc + half * bh, h, nonempty)
    wca, wcb, wcok = _span(uc - half * bw, uc + half * bw, w, nonempty)
    win_ok = wrok & wcok
    # ch.6 eq.1-4 (corrected: divide by the count of valid points)
    if samples is None:
        rmask = _range_mask(wra, wrb, win_ok, h).astype(fdt)  # (K, H)
        cmask = _range_mask(wca, wcb, win_ok, w).astype(fdt)  # (K, W)
        valid = jnp.isfinite(depth) & (depth > 0)
        z = jnp.where(valid, depth, 0.0)
        ii = jnp.arange(h, dtype=fdt)
        jj = jnp.arange(w, dtype=fdt)
        a_n = rmask @ valid.astype(fdt)  # (K, W) valid count per column
        a_z = rmask @ z  # (K, W) Σ z per column
        a_y = (rmask * ((ii - cy) / fy)[None, :]) @ z  # (K, W) Σ y per column
        xw = ((jj - cx) / fx)[None, :]
        n = jnp.sum(cmask * a_n, axis=1)
        s_z = jnp.sum(cmask * a_z, axis=1)
        s_x = jnp.sum(cmask * xw * a_z, axis=1)
        s_y = jnp.sum(cmask * a_y, axis=1)
    else:
        n, s_x, s_y, s_z = _sampled_window_sums(depth, wra, wrb, wca, wcb, win_ok, fx, fy,
                                                cx, cy, int(samples))
    n_valid = jnp.round(n).astype(jnp.int32)
    valid3d = n_valid > 0
    inv = jnp.where(valid3d, 1.0 / jnp.where(valid3d, n, 1.0), 0.0)
    pos = jnp.stack([s_x * inv, s_y * inv, s_z * inv], axis=1)  # camera frame
    pos_s = jnp.stack([pos[:, 2], -pos[:, 0], -pos[:, 1]], axis=1)  # x fwd, y left, z up

    # the sum of the full histogram = the clipped box's pixel count (exact in every mode)
    total = jnp.where(box_ok, (rb - ra + 1) * (cb - ca + 1), 0).astype(jnp.int32)
    if not histograms:
        peak = jnp.full(ra.shape, -1, jnp.int32)
    else:
        if hist_samples is None:
            hist = _box_histograms(grey, ra, rb, ca, cb, box_ok, tile)
        else:
            hist = _sampled_histograms(grey, ra, rb, ca, cb, box_ok, int(hist_samples))
        peak = jnp.where(box_ok, jnp.argmax(hist, axis=1).astype(jnp.int32), 0)

    m = box_mask
    zf = jnp.zeros((), fdt)
    return Tokens(
        class_id=jnp.where(m, jnp.asarray(classes).astype(jnp.int32), 0),
        prob=jnp.where(m, jnp.asarray(scores).astype(fdt), zf),
        center=jnp.where(m[:, None], jnp.stack([uc, vc], axis=1), zf),
        width=jnp.where(m, bw, zf),
        height=jnp.where(m, bh, zf),
        position=pos,
        position_sensor=pos_s,
        valid3d=valid3d,
        n_valid=n_valid,
        hist_peak=peak,
        hist_sum=total,
        life_time=jnp.zeros(m.shape, fdt),
        mask=m,
    )


lexical_core = jax.jit(lexical_tokens,
                       static_argnames=("tile", "samples", "histograms", "hist_samples"))
lexical_core.__doc__ = "Jitted :func:`lexical_tokens` (one frame; ``jax.vmap`` for batches)."


# ----------------------------------------------------------------------------- public


def _as_intrinsics(intrinsics, shape):
    if hasattr(intrinsics, "fx"):  # ds_jax.spatial.Intrinsics or any object with fx..cy
        size = (getattr(intrinsics, "height", None), getattr(intrinsics, "width", None))
        if None not in size and tuple(size) != tuple(shape):
            raise ValueError(f"intrinsics: made for {size[1]}x{size[0]} images, the frame is "
                             f"{shape[1]}x{shape[0]}")
        intrinsics = (intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy)
    try:
        k = np.asarray(intrinsics, dtype=float).reshape(-1)
    except (TypeError, ValueError) as e:
        raise ValueError(f"intrinsics: expected (fx, fy, cx, cy), got {intrinsics!r}") from e
    if k.shape != (4,) or not np.all(np.isfinite(k)) or k[0] <= 0 or k[1] <= 0:
        raise ValueError(f"intrinsics: expected 4 finite numbers (fx, fy, cx, cy) with "
                         f"fx, fy > 0, got {intrinsics!r}")
    return k


def _check_frame(depth, image):
    d = np.asarray(depth)
    if not np.issubdtype(d.dtype, np.floating):
        raise TypeError(f"depth: expected a float array in metres (0/NaN = invalid), got "
                        f"dtype {d.dtype}; for uint16 millimetres use depth_mm / 1000.0")
    if d.ndim != 2 or d.size == 0:
        raise ValueError(f"depth: expected a non-empty (H, W) array, got shape {d.shape}")
    im = np.asarray(image)
    if im.dtype != np.uint8:
        raise TypeError(f"image: expected uint8 grey (H, W) or RGB (H, W, 3), got dtype "
                        f"{im.dtype}")
    if not (im.ndim == 2 or (im.ndim == 3 and im.shape[2] == 3)):
        raise ValueError(f"image: expected shape (H, W) or (H, W, 3), got {im.shape}")
    if im.shape[:2] != d.shape:
        raise ValueError(f"image: size {im.shape[:2]} does not match depth {d.shape}")
    return d, im


def _check_boxes(boxes, scores, classes, box_mask):
    b = np.asarray(boxes, dtype=float)
    if b.size == 0:
        b = b.reshape(0, 4)
    if b.ndim != 2 or b.shape[1] != 4:
        raise ValueError(f"boxes: expected (K, 4) x0, y0, x1, y1, got shape {b.shape}")
    k = b.shape[0]
    if not np.all(np.isfinite(b)):
        raise ValueError("boxes: expected finite values, got NaN or inf")
    if np.any(b[:, 2] < b[:, 0]) or np.any(b[:, 3] < b[:, 1]):
        raise ValueError("boxes: expected x1 >= x0 and y1 >= y0 (x0, y0, x1, y1 order)")
    s = np.asarray(scores, dtype=float).reshape(-1) if np.size(scores) else np.zeros(0)
    if s.shape != (k,) or not np.all(np.isfinite(s)):
        raise ValueError(f"scores: expected {k} finite values, got shape {s.shape}")
    c = np.asarray(classes).reshape(-1) if np.size(classes) else np.zeros(0, np.int64)
    if c.shape != (k,):
        raise ValueError(f"classes: expected shape ({k},), got {c.shape}")
    if not np.issubdtype(c.dtype, np.integer):
        raise TypeError(f"classes: expected integer class indices, got dtype {c.dtype}")
    if box_mask is None:
        m = np.ones(k, bool)
    else:
        m = np.asarray(box_mask)
        if m.shape != (k,) or m.dtype != bool:
            raise ValueError(f"box_mask: expected a bool array of shape ({k},), got "
                             f"{m.dtype} {m.shape}")
    return b, s, c, m


def lexical_analysis(depth, image, boxes, scores, classes, intrinsics, *, box_mask=None,
                     window: float = DEFAULT_WINDOW, capacity: int | None = None,
                     tile: int = DEFAULT_TILE, samples: int | None = None,
                     histograms: bool = True, hist_samples: int | None = None) -> Tokens:
    """Validated lexical analysis of one RGB-D frame (ch.5 §3.1, ch.6 §II-B.2).

    Args:
      depth: ``(H, W)`` float depth [m], registered to ``image``; 0/NaN = invalid.
      image: ``(H, W)`` uint8 grey or ``(H, W, 3)`` uint8 RGB.
      boxes: ``(K, 4)`` x0, y0, x1, y1 [pixels]; may extend past the image (clipped).
      scores: ``(K,)``.  classes: ``(K,)`` integer.  box_mask: ``(K,)`` bool (default all).
      intrinsics: ``(fx, fy, cx, cy)`` [pixels] of the depth camera, or an object with
        those attributes (:class:`ds_jax.spatial.Intrinsics`; its width/height must match).
      window: central window fraction of box height and width (``0 < window <= 1``).
      capacity: pad to this many boxes (static; the same capacity never retraces).
      tile: integral-histogram tile size (static, ``>= 2``).
      samples: None (exact: every window pixel) or ``S >= 1``: the 3D centre from at most
        ``S x S`` grid samples of the window (exact for windows of <= S rows and columns).
      histograms: False skips the grey histogram (``hist_peak`` = -1).
      hist_samples: None (exact histogram) or ``S >= 1``: histogram of an ``S x S`` grid.

    Returns:
      :class:`Tokens` with ``capacity`` (or K) entries; padding has ``mask`` False.

    Raises:
      TypeError: non-float depth, non-uint8 image, non-integer classes.
      ValueError: shape mismatches, non-finite or inverted boxes, bad intrinsics/window,
        ``capacity < K``.

    Example::

        tok = lexical_analysis(depth_mm / 1000.0, rgb, det.boxes, det.scores, det.classes,
                               (525.0, 525.0, 319.5, 239.5), capacity=32)
        tok.position[tok.valid3d]
    """
    d, im = _check_frame(depth, image)
    b, s, c, m = _check_boxes(boxes, scores, classes, box_mask)
    kin = _as_intrinsics(intrinsics, d.shape)
    if not (np.isfinite(window) and 0.0 < float(window) <= 1.0):
        raise ValueError(f"window: expected a fraction in (0, 1], got {window!r}")
    if int(tile) < 2:
        raise ValueError(f"tile: expected an integer >= 2, got {tile!r}")
    for name, v in (("samples", samples), ("hist_samples", hist_samples)):
        if v is not None and not (isinstance(v, (int, np.integer)) and v >= 1):
            raise ValueError(f"{name}: expected None or an integer >= 1, got {v!r}")
    if not isinstance(histograms, (bool, np.bool_)):
        raise TypeError(f"histograms: expected a bool, got {type(histograms).__name__}")
    k = b.shape[0]
    cap = k if capacity is None else int(capacity)
    if cap < k:
        raise ValueError(f"capacity: {cap} is smaller than the {k} boxes given")
    pb = np.zeros((cap, 4))
    pb[:k] = b
    ps = np.zeros(cap)
    ps[:k] = s
    pc = np.zeros(cap, np.int32)
    pc[:k] = c
    pm = np.zeros(cap, bool)
    pm[:k] = m
    return lexical_core(jnp.asarray(d), jnp.asarray(im), jnp.asarray(pb), jnp.asarray(ps),
                        jnp.asarray(pc), jnp.asarray(pm), jnp.asarray(kin), float(window),
                        tile=int(tile), samples=None if samples is None else int(samples),
                        histograms=bool(histograms),
                        hist_samples=None if hist_samples is None else int(hist_samples))


def lexical_from_detections(detections, depth, image, intrinsics, *, capacity: int = 32,
                            window: float = DEFAULT_WINDOW) -> Tokens:
    """:func:`lexical_analysis` of a :class:`~ds_jax.spatial.Detections` (best ``capacity``
    detections kept, padded to ``capacity``)."""
    kk = min(len(detections.scores), int(capacity))
    return lexical_analysis(depth, image, detections.boxes[:kk], detections.scores[:kk],
                            detections.classes[:kk], intrinsics, window=window,
                            capacity=capacity)
