"""Membership functions ("terms") of fuzzylite 6 and 8 and the thesis's pseudo-trapezoid.

Every term is a pure function ``membership(p, x)`` of its parameter vector ``p`` (a 1-D
array, the last entry the term's height where the kind has one) and the point ``x``
(any shape; broadcasting). The functions follow fuzzylite 6's definitions, tolerant
comparisons included, return NaN for NaN ``x`` and are safe under ``jit``/``vmap``/``grad``.

Monotonic kinds also have ``tsukamoto(p, w, lo, hi)``, the inverse used by Tsukamoto
inference (fuzzylite 7 form; see docs/fuzzy.md for why 5.x/6.0 references differ).

Under ``semantics="fuzzylite8"`` (pyfuzzylite 8.0.6, ``fuzzylite/term.py``) a kind may
have other functions (``membership8``, ``tsukamoto8``): pyfuzzylite compares with plain
IEEE comparisons instead of fuzzylite 6's 1e-6 tolerance, a Ramp with start == end is
NaN, Discrete interpolates with ``numpy.interp``, Rectangle takes its ends in either
order, and the SShape/ZShape inverses are NaN outside [0, height] (no clamp).
:func:`membership_fn` and :func:`tsukamoto_fn` pick the function of a semantics.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable

import jax.numpy as jnp
import numpy as np

from ._ops import EXACT, TOL, safe_div


@dataclasses.dataclass(frozen=True)
class TermKind:
    """Static description of a kind of term.

    Attributes:
        name: fuzzylite class name.
        params: names of the shape parameters (None: variable count, e.g. Discrete).
        membership: ``(p, x) -> mu``.
        has_height: whether an optional trailing height parameter exists.
        tsukamoto: inverse ``(p, w, lo, hi) -> z`` for monotonic kinds, else None.
        piecewise_linear: whether the exact centroid can integrate it.
        order: ordering constraint checked at load time, as pairs of parameter indices
            ``(i, j)`` that must satisfy ``p[i] <= p[j]``.
        membership8, tsukamoto8: the pyfuzzylite 8 functions where they differ (None:
            the same as ``membership``/``tsukamoto``).
    """

    name: str
    params: tuple[str, ...] | None
    membership: Callable
    has_height: bool = True
    tsukamoto: Callable | None = None
    piecewise_linear: bool = False
    order: tuple[tuple[int, int], ...] = ()
    membership8: Callable | None = None
    tsukamoto8: Callable | None = None


def _h(p):
    return p[-1]


def _div(num, den):
    """IEEE ``num / den`` (x/0 = +-inf, 0/0 = NaN, as fuzzylite's C++) with a gradient-safe
    denominator, so degenerate terms (zero width) give fuzzylite's values."""
    ok = den != 0
    q = num / jnp.where(ok, den, 1.0)
    return jnp.where(ok, q, jnp.where(num == 0, jnp.nan, jnp.sign(num) * jnp.inf))


def _w(p, w):
    """Tsukamoto degree relative to the term's height (fuzzylite 7)."""
    return w / p[-1]


def _triangle(p, x, cmp=TOL):  # fuzzylite Triangle
    a, b, c = p[0], p[1], p[2]
    left = jnp.where(a == -jnp.inf, 1.0, safe_div(x - a, b - a))
    right = jnp.where(c == jnp.inf, 1.0, safe_div(c - x, c - b))
    mu = jnp.where(cmp.lt(x, b), left, right)
    mu = jnp.where(cmp.eq(x, b), 1.0, mu)
    mu = jnp.where(cmp.lt(x, a) | cmp.gt(x, c), 0.0, mu)
    return _h(p) * mu


def _trapezoid(p, x, cmp=TOL):  # fuzzylite Trapezoid; ch.4 eq.1 pseudo-trapezoid
    a, b, c, d = p[0], p[1], p[2], p[3]
    rise = jnp.where(a == -jnp.inf, 1.0, jnp.minimum(1.0, safe_div(x - a, b - a)))
    fall = jnp.where(d == jnp.inf, 1.0, safe_div(d - x, d - c))
    mu = jnp.where(cmp.lt(x, d), fall, jnp.where(d == jnp.inf, 1.0, 0.0))
    mu = jnp.where(cmp.le(x, c), 1.0, mu)
    mu = jnp.where(cmp.lt(x, b), rise, mu)
    mu = jnp.where(cmp.lt(x, a) | cmp.gt(x, d), 0.0, mu)
    return _h(p) * mu


def _rectangle(p, x, cmp=TOL):
    s, e = p[0], p[1]
    return _h(p) * jnp.where(cmp.lt(x, s) | cmp.gt(x, e), 0.0, 1.0)


def _ramp(p, x, cmp=TOL):
    s, e = p[0], p[1]
    up = jnp.where(cmp.le(x, s), 0.0, jnp.where(cmp.ge(x, e), 1.0, safe_div(x - s, e - s)))
    down = jnp.where(cmp.ge(x, s), 0.0, jnp.where(cmp.le(x, e), 1.0, safe_div(s - x, s - e)))
    mu = jnp.where(cmp.lt(s, e), up, down)
    return _h(p) * jnp.where(cmp.eq(s, e), 0.0, mu)


def _ramp8(p, x):  # pyfuzzylite 8: NaN when start == end
    return jnp.where(p[0] == p[1], jnp.nan, _ramp(p, x, EXACT))


def _rectangle8(p, x):  # pyfuzzylite 8: the ends in either order
    q = jnp.stack([jnp.minimum(p[0], p[1]), jnp.maximum(p[0], p[1]), p[-1]])
    return _rectangle(q, x, EXACT)


def _root(v, inside, clamp):
    """sqrt(v) where ``inside`` (0 elsewhere, so no NaN gradient leaks from outside);
    ``clamp``: max(v, 0) first (fuzzylite 6 style), else a rounding-negative v at an
    end point is NaN, as pyfuzzylite 8 computes it."""
    v = jnp.where(inside, v, 0.0)
    return jnp.sqrt(jnp.maximum(v, 0.0) if clamp else v)


def _arc(p, x, cmp=TOL, clamp=True):  # pyfuzzylite 8 Arc: a quarter circle, start to end
    s, e = p[0], p[1]
    r = e - s
    left, right = s > e, s < e  # c = s + r = e: the centre of the circle
    inside = (left & cmp.le(e, x) & cmp.le(x, s)) | (right & cmp.le(s, x) & cmp.le(x, e))
    beyond = (left & cmp.lt(x, e)) | (right & cmp.gt(x, e))
    root = _root(r * r - (x - e) ** 2, inside, clamp)
    return _h(p) * jnp.where(inside, safe_div(root, jnp.abs(r)), jnp.where(beyond, 1.0, 0.0))


def _arc_inv(p, w, lo, hi):
    s, e = p[0], p[1]
    r = e - s
    sign = jnp.where(s < e, -1.0, 1.0)
    return e + sign * jnp.sqrt(r * r - (_w(p, w) * r) ** 2)


def _binary(p, x, cmp=TOL):  # pyfuzzylite 8 Binary: 1 from start towards direction
    s, d = p[0], p[1]
    on = ((d > s) & cmp.ge(x, s)) | ((d < s) & cmp.le(x, s))
    return _h(p) * jnp.where(on, 1.0, 0.0)


def _semi_ellipse(p, x, cmp=TOL, clamp=True):  # pyfuzzylite 8 SemiEllipse, [start, end]
    s, e = jnp.minimum(p[0], p[1]), jnp.maximum(p[0], p[1])
    r = (e - s) / 2.0
    inside = cmp.ge(x, s) & cmp.le(x, e)
    root = _root(r * r - (x - (s + r)) ** 2, inside, clamp)
    return _h(p) * jnp.where(inside, _div(root, r), 0.0)


def _ramp_inv(p, w, lo, hi):
    return p[0] + _w(p, w) * (p[1] - p[0])


def _gaussian(p, x):
    m, s = p[0], p[1]
    return _h(p) * jnp.exp(_div(-((x - m) ** 2), 2.0 * s * s))


def _gaussian_product(p, x, cmp=TOL):
    ma, sa, mb, sb = p[0], p[1], p[2], p[3]
    a = jnp.where(cmp.lt(x, ma), jnp.exp(_div(-((x - ma) ** 2), 2.0 * sa * sa)), 1.0)
    b = jnp.where(cmp.gt(x, mb), jnp.exp(_div(-((x - mb) ** 2), 2.0 * sb * sb)), 1.0)
    return _h(p) * a * b


def _bell(p, x):
    c, w, s = p[0], p[1], p[2]
    z = jnp.abs(_div(x - c, w))
    # |z|^(2s) written as exp(2s log z) with guards at z = 0 and z = inf (grad-safe);
    # pow(0, 2s) is 0, 1 or inf for s > 0, = 0, < 0 as in C
    ok = (z > 0) & jnp.isfinite(z)
    zpos = jnp.where(ok, z, 1.0)
    at0 = jnp.where(s > 0, 0.0, jnp.where(s < 0, jnp.inf, 1.0))
    atinf = jnp.where(s > 0, jnp.inf, jnp.where(s < 0, 0.0, 1.0))
    pw = jnp.where(ok, jnp.exp(2.0 * s * jnp.log(zpos)),
                   jnp.where(z == 0, at0, jnp.where(jnp.isnan(z), jnp.nan, atinf)))
    return _h(p) / (1.0 + pw)


def _sig(x, inflection, slope):
    return 1.0 / (1.0 + jnp.exp(-slope * (x - inflection)))


def _sigmoid(p, x):
    return _h(p) * _sig(x, p[0], p[1])


def _sigmoid_inv(p, w, lo, hi):
    # z = inflection + ln(1/w - 1) / -slope  (fuzzylite 7; w = 1 or 0 give +-inf)
    return p[0] + jnp.log(1.0 / _w(p, w) - 1.0) / -p[1]


def _sigmoid_difference(p, x):
    a = _sig(x, p[0], p[1])
    b = _sig(x, p[3], p[2])
    return _h(p) * jnp.abs(a - b)


def _sigmoid_product(p, x):
    return _h(p) * _sig(x, p[0], p[1]) * _sig(x, p[3], p[2])


def _sshape_raw(s, e, x, cmp=TOL):
    d = e - s
    lo = 2.0 * safe_div(x - s, d) ** 2
    hi = 1.0 - 2.0 * safe_div(x - e, d) ** 2
    mu = jnp.where(cmp.lt(x, e), hi, 1.0)
    mu = jnp.where(cmp.le(x, 0.5 * (s + e)), lo, mu)
    return jnp.where(cmp.le(x, s), 0.0, mu)


def _zshape_raw(s, e, x, cmp=TOL):
    d = e - s
    hi = 1.0 - 2.0 * safe_div(x - s, d) ** 2
    lo = 2.0 * safe_div(x - e, d) ** 2
    mu = jnp.where(cmp.lt(x, e), lo, 0.0)
    mu = jnp.where(cmp.le(x, 0.5 * (s + e)), hi, mu)
    return jnp.where(cmp.le(x, s), 1.0, mu)


def _sshape(p, x, cmp=TOL):
    return _h(p) * _sshape_raw(p[0], p[1], x, cmp)


def _zshape(p, x, cmp=TOL):
    return _h(p) * _zshape_raw(p[0], p[1], x, cmp)


def _sqrt0(v):
    return jnp.sqrt(jnp.maximum(v, 0.0))


def _sshape_inv(p, w, lo, hi, root=_sqrt0):
    s, e, w = p[0], p[1], _w(p, w)
    d = e - s
    return jnp.where(w <= 0.5, s + d * root(w / 2.0), e - d * root((1.0 - w) / 2.0))


def _zshape_inv(p, w, lo, hi, root=_sqrt0):
    s, e, w = p[0], p[1], _w(p, w)
    d = e - s
    return jnp.where(w <= 0.5, e - d * root(w / 2.0), s + d * root((1.0 - w) / 2.0))


def _pishape(p, x, cmp=TOL):
    return _h(p) * _sshape_raw(p[0], p[1], x, cmp) * _zshape_raw(p[2], p[3], x, cmp)


def _spike(p, x):
    c, w = p[0], p[1]
    return _h(p) * jnp.exp(-jnp.abs(_div(10.0, w) * (x - c)))


def _cosine(p, x, cmp=TOL):
    c, w = p[0], p[1]
    out = cmp.lt(x, c - 0.5 * w) | cmp.gt(x, c + 0.5 * w)
    mu = 0.5 * (1.0 + jnp.cos(safe_div(2.0, w) * jnp.pi * (x - c)))
    return _h(p) * jnp.where(out, 0.0, mu)


def _concave(p, x, cmp=TOL):
    i, e = p[0], p[1]
    inc = jnp.where(cmp.lt(x, e), safe_div(e - i, 2.0 * e - i - x), 1.0)
    dec = jnp.where(cmp.gt(x, e), safe_div(i - e, i - 2.0 * e + x), 1.0)
    return _h(p) * jnp.where(cmp.le(i, e), inc, dec)


def _concave_inv(p, w, lo, hi):
    i, e, w = p[0], p[1], _w(p, w)
    return (i - e) / w + 2.0 * e - i  # both branches of fuzzylite's inverse


def _discrete(p, x, cmp=TOL):
    # p = [x0, y0, x1, y1, ..., height]; points sorted by x at load time
    xy = p[:-1]
    xs, ys = xy[0::2], xy[1::2]
    n = xs.shape[0]
    if n == 1:
        return _h(p) * jnp.broadcast_to(ys[0], jnp.shape(x))
    xa = jnp.asarray(x)
    # index of the segment [xs[k], xs[k+1]] containing x
    k = jnp.clip(jnp.searchsorted(xs, xa, side="right") - 1, 0, n - 2)
    x0, x1, y0, y1 = xs[k], xs[k + 1], ys[k], ys[k + 1]
    mu = y0 + safe_div((xa - x0) * (y1 - y0), x1 - x0)
    # exact hits (within tolerance) of a vertex return that vertex's y
    hit = cmp.eq(xa[..., None], xs.reshape((1,) * xa.ndim + xs.shape))
    first_hit = jnp.argmax(hit, axis=-1)
    mu = jnp.where(hit.any(axis=-1), ys[first_hit], mu)
    mu = jnp.where(cmp.le(xa, xs[0]), ys[0], mu)
    mu = jnp.where(cmp.ge(xa, xs[-1]), ys[-1], mu)
    return _h(p) * mu


def _discrete8(p, x):  # pyfuzzylite 8: numpy.interp of the points (sorted at load)
    xy = p[:-1]
    xa = jnp.asarray(x)
    return _h(p) * jnp.interp(xa, xy[0::2], xy[1::2])


def _constant(p, x):
    return jnp.broadcast_to(p[0], jnp.shape(x))


def _exact(fn, **kw):
    """``fn`` with pyfuzzylite 8's exact comparisons."""
    return functools.partial(fn, cmp=EXACT, **kw)


def _no_clamp(inv):
    """A Tsukamoto inverse without the clamp: NaN outside [0, height] (pyfuzzylite 8)."""
    return functools.partial(inv, root=jnp.sqrt)


KINDS: dict[str, TermKind] = {
    k.name: k
    for k in [
        TermKind("Triangle", ("vertexA", "vertexB", "vertexC"), _triangle,
                 piecewise_linear=True, order=((0, 1), (1, 2)), membership8=_exact(_triangle)),
        TermKind("Trapezoid", ("vertexA", "vertexB", "vertexC", "vertexD"), _trapezoid,
                 piecewise_linear=True, order=((0, 1), (1, 2), (2, 3)),
                 membership8=_exact(_trapezoid)),
        TermKind("Rectangle", ("start", "end"), _rectangle, piecewise_linear=True,
                 order=((0, 1),), membership8=_rectangle8),
        TermKind("Ramp", ("start", "end"), _ramp, tsukamoto=_ramp_inv, piecewise_linear=True,
                 membership8=_ramp8),
        TermKind("Gaussian", ("mean", "standardDeviation"), _gaussian),
        TermKind("GaussianProduct", ("meanA", "standardDeviationA", "meanB",
                                     "standardDeviationB"), _gaussian_product,
                 membership8=_exact(_gaussian_product)),
        TermKind("Bell", ("center", "width", "slope"), _bell),
        TermKind("Sigmoid", ("inflection", "slope"), _sigmoid, tsukamoto=_sigmoid_inv),
        TermKind("SigmoidDifference", ("left", "rising", "falling", "right"),
                 _sigmoid_difference),
        TermKind("SigmoidProduct", ("left", "rising", "falling", "right"), _sigmoid_product),
        TermKind("SShape", ("start", "end"), _sshape, tsukamoto=_sshape_inv,
                 membership8=_exact(_sshape), tsukamoto8=_no_clamp(_sshape_inv)),
        TermKind("ZShape", ("start", "end"), _zshape, tsukamoto=_zshape_inv,
                 membership8=_exact(_zshape), tsukamoto8=_no_clamp(_zshape_inv)),
        TermKind("PiShape", ("bottomLeft", "topLeft", "topRight", "bottomRight"), _pishape,
                 membership8=_exact(_pishape)),
        TermKind("Spike", ("center", "width"), _spike),
        TermKind("Cosine", ("center", "width"), _cosine, membership8=_exact(_cosine)),
        TermKind("Concave", ("inflection", "end"), _concave, tsukamoto=_concave_inv,
                 membership8=_exact(_concave)),
        TermKind("Arc", ("start", "end"), _arc, tsukamoto=_arc_inv, membership8=_exact(_arc, clamp=False)),
        TermKind("Binary", ("start", "direction"), _binary, membership8=_exact(_binary)),
        TermKind("SemiEllipse", ("start", "end"), _semi_ellipse,
                 membership8=_exact(_semi_ellipse, clamp=False)),
        TermKind("Discrete", None, _discrete, piecewise_linear=True, membership8=_discrete8),
        TermKind("Constant", ("value",), _constant, has_height=False),
        TermKind("Linear", None, None, has_height=False),
        TermKind("Function", (), None, has_height=False),
    ]
}
"""Every supported term kind by fuzzylite class name."""


TSUKAMOTO_KINDS = tuple(k for k, v in KINDS.items() if v.tsukamoto is not None)
"""The monotonic kinds: those a Tsukamoto output may use."""


def membership_fn(kind_name: str, semantics: str = "fuzzylite6") -> Callable | None:
    """``(p, x) -> mu`` of kind ``kind_name`` under ``semantics``."""
    k = KINDS[kind_name]
    return k.membership8 if semantics == "fuzzylite8" and k.membership8 else k.membership


def tsukamoto_fn(kind_name: str, semantics: str = "fuzzylite6") -> Callable | None:
    """The Tsukamoto inverse ``(p, w, lo, hi) -> z`` of a kind, None if not monotonic."""
    k = KINDS[kind_name]
    return k.tsukamoto8 if semantics == "fuzzylite8" and k.tsukamoto8 else k.tsukamoto


def kind(name: str) -> TermKind:
    """The term kind called ``name``; ValueError listing the known kinds otherwise."""
    try:
        return KINDS[name]
    except KeyError:
        raise ValueError(f"unknown term kind {name!r}; expected one of {sorted(KINDS)}") from None


def check_params(kind_name: str, term_name: str, values) -> np.ndarray:
    """Validates and completes the parameters of one term as written in a file or by a user.

    Appends the default height 1.0 where the kind has a height and it was omitted; sorts
    Discrete pairs by x. Raises ValueError naming the term for a wrong count or order.

    Returns:
        float64 parameter vector.
    """
    k = kind(kind_name)
    v = [float(t) for t in values]
    if k.name == "Linear" or k.name == "Function":
        return np.asarray(v, dtype=np.float64)
    if k.name == "Discrete":
        if len(v) < 2:
            raise ValueError(f"term {term_name!r} (Discrete) needs at least one x y pair")
        h = v.pop() if len(v) % 2 else 1.0
        pts = sorted(zip(v[0::2], v[1::2]), key=lambda t: t[0])
        flat = [c for xy in pts for c in xy]
        return np.asarray(flat + [h], dtype=np.float64)
    n = len(k.params)
    if len(v) not in ((n, n + 1) if k.has_height else (n,)):
        want = f"{n} or {n + 1} (with height)" if k.has_height else f"{n}"
        raise ValueError(
            f"term {term_name!r} ({k.name}) expects {want} parameters "
            f"{list(k.params)}, got {len(v)}: {v}")
    for i, j in k.order:
        if v[i] > v[j]:
            raise ValueError(
                f"term {term_name!r} ({k.name}) needs {k.params[i]} <= {k.params[j]}, "
                f"got {v[i]} > {v[j]}")
    if k.has_height and len(v) == n:
        v.append(1.0)
    return np.asarray(v, dtype=np.float64)


def membership(kind_name: str, p, x, semantics: str = "fuzzylite6"):
    """Membership of ``x`` in a term of kind ``kind_name`` with parameter vector ``p``,
    under ``semantics`` (``"fuzzylite6"`` or ``"fuzzylite8"``).

    NaN ``x`` gives NaN, as in fuzzylite.

    Example:
        >>> import numpy as np
        >>> float(membership("Triangle", np.array([0.0, 1.0, 2.0, 1.0]), 0.5))
        0.5
    """
    k = kind(kind_name)
    if k.membership is None:
        raise ValueError(f"{kind_name} terms need the engine's inputs; use the engine")
    from ._structure import check_semantics

    x = jnp.asarray(x)
    mu = membership_fn(k.name, check_semantics(semantics))(jnp.asarray(p), x)
    return mu if k.name == "Constant" else jnp.where(jnp.isnan(x), jnp.nan, mu)


def center(kind_name: str, p):
    """Centre of a term's core, the value the centre-average defuzzifier uses (Wang 1997).

    For trapezoid-like kinds the midpoint of the plateau, for symmetric kinds the centre,
    for shoulders (Ramp, SShape, ZShape, Concave) the end where the term reaches 1.
    A jax.numpy expression of ``p``, so sweeps over parameters move the centres too.
    """
    p = jnp.asarray(p)
    n = kind_name
    if n == "Triangle":
        return p[1]
    if n in ("Trapezoid", "PiShape"):
        return 0.5 * (p[1] + p[2])
    if n == "Rectangle":
        return 0.5 * (p[0] + p[1])
    if n in ("Gaussian", "Bell", "Spike", "Cosine", "Constant", "Sigmoid"):
        return p[0]
    if n == "GaussianProduct":
        return 0.5 * (p[0] + p[2])
    if n in ("Ramp", "SShape", "ZShape", "Concave", "Arc"):
        return p[1]
    if n == "SemiEllipse":
        return 0.5 * (p[0] + p[1])
    if n == "Binary":
        return p[0]
    if n == "Discrete":
        xs, ys = p[:-1][0::2], p[:-1][1::2]
        top = ys >= ys.max()
        return jnp.sum(jnp.where(top, xs, 0.0)) / jnp.sum(top)
    raise ValueError(f"no centre is defined for {kind_name} terms")
