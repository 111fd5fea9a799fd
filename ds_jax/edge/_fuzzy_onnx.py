"""ONNX export of ``ds_jax.fuzzy`` engines (Mamdani, Takagi-Sugeno, Tsukamoto, hybrid).

The graph reproduces ``ds_jax.fuzzy``'s step for a fresh engine (fuzzylite 6 semantics)
with ONNX operators, vectorised over a batch ``x`` (N, n_inputs):

1. inputs under ``lock-range`` are clipped with fuzzylite's tolerant ``Op::bound``;
2. the memberships of every term a rule reads are computed per kind in one go
   (``(N, K)`` columns, parameters as ``(1, K)`` constants), NaN for NaN inputs;
3. propositions (with hedges, applied closest-to-term first; ``any``), then rule
   degrees: pure ``and`` / ``or`` chains as folds over gathered columns, other
   antecedents as trees; times the rule weight; a rule fires when its degree is
   ``>= threshold`` (fuzzylite's ``Op::isGt(degree, 0)``, 1e-6); rule blocks whose
   antecedents read outputs are evaluated rule by rule, seeing earlier activations;
4. per output: Centroid is fuzzylite's midpoint rule on ``resolution`` points
   ``x_i = min + (i + 1/2) dx``, ``sum mu x / sum mu`` over the aggregated implied
   sets (the output-term tables are constants); WeightedAverage / WeightedSum
   (Takagi-Sugeno: Constant, Linear or membership-at-w consequents; Tsukamoto: the
   monotonic inverses), and ds_jax's CenterAverage (Wang) with the implied heights;
5. no rule fired (or, without aggregation, more than one fired for an integral
   defuzzifier) -> the output's default (NaN when the default is NaN), then the
   output's ``lock-range`` bound.

What cannot be exported raises ``ValueError`` naming the feature: Function terms,
the Bisector and maximum defuzzifiers, ExactCentroid, Linear terms inside a Centroid
output, and ``lock-previous`` outputs (the model is stateless).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ds_jax.fuzzy._structure import (
    Proposition,
    conclusions_by_output,
    flatten,
    numpy_params,
    uses_outputs,
)

from . import _export as E
from ._export import (
    abs_,
    add,
    and_,
    concat,
    cos,
    cumsum,
    div,
    eq,
    exp,
    ge,
    gt,
    ieee_div,
    is_eq,
    is_ge,
    is_gt,
    is_le,
    is_lt,
    isnan,
    le,
    log,
    maximum,
    minimum,
    mul,
    neg,
    or_,
    pow_,
    reduce_max,
    reduce_sum,
    safe_div,
    sqrt,
    sub,
    take,
    to_float,
    unsqueeze,
    variadic,
    where,
)
from ._runtime import IOVariable, Manifest

SUPPORTED_TERMS = ("Triangle", "Trapezoid", "Rectangle", "Ramp", "Gaussian",
                   "GaussianProduct", "Bell", "Sigmoid", "SigmoidDifference",
                   "SigmoidProduct", "SShape", "ZShape", "PiShape", "Spike", "Cosine",
                   "Concave", "Discrete", "Constant", "Linear")
"""Term kinds the exporter translates (every fuzzylite 6 kind except Function)."""

SUPPORTED_DEFUZZIFIERS = ("Centroid", "WeightedAverage", "WeightedSum", "CenterAverage")
TSK_KINDS = ("Constant", "Linear", "Function")
TSUKAMOTO_KINDS = ("Ramp", "Sigmoid", "SShape", "ZShape", "Concave")
PARAM_COUNT = {"Triangle": 3, "Trapezoid": 4, "Rectangle": 2, "Ramp": 2, "Gaussian": 2,
               "GaussianProduct": 4, "Bell": 3, "Sigmoid": 2, "SigmoidDifference": 4,
               "SigmoidProduct": 4, "SShape": 2, "ZShape": 2, "PiShape": 4, "Spike": 2,
               "Cosine": 2, "Concave": 2}  # shape parameters; a height follows


def _fail(msg):
    raise ValueError(msg)


# ------------------------------------------------------------------ term memberships
# Each takes the parameter rows p[j] (constants broadcastable against x) and x (a graph
# tensor or a numpy constant) and follows ds_jax.fuzzy._terms (fuzzylite 6) exactly.


def _triangle(p, x):
    a, b, c, h = p
    left = where(a == -np.inf, 1.0, safe_div(sub(x, a), b - a))
    right = where(c == np.inf, 1.0, safe_div(sub(c, x), c - b))
    mu = where(is_lt(x, b), left, right)
    mu = where(is_eq(x, b), 1.0, mu)
    mu = where(or_(is_lt(x, a), is_gt(x, c)), 0.0, mu)
    return mul(h, mu)


def _trapezoid(p, x):  # also the thesis's pseudo-trapezoid, ch.4 eq.1
    a, b, c, d, h = p
    rise = where(a == -np.inf, 1.0, minimum(1.0, safe_div(sub(x, a), b - a)))
    fall = where(d == np.inf, 1.0, safe_div(sub(d, x), d - c))
    mu = where(is_lt(x, d), fall, np.where(d == np.inf, 1.0, 0.0))
    mu = where(is_le(x, c), 1.0, mu)
    mu = where(is_lt(x, b), rise, mu)
    mu = where(or_(is_lt(x, a), is_gt(x, d)), 0.0, mu)
    return mul(h, mu)


def _rectangle(p, x):
    s, e, h = p
    return mul(h, where(or_(is_lt(x, s), is_gt(x, e)), 0.0, 1.0))


def _ramp(p, x):
    s, e, h = p
    up = where(is_le(x, s), 0.0, where(is_ge(x, e), 1.0, safe_div(sub(x, s), e - s)))
    down = where(is_ge(x, s), 0.0, where(is_le(x, e), 1.0, safe_div(sub(s, x), s - e)))
    mu = where(is_lt(s, e), up, down)
    return mul(h, where(is_eq(s, e), 0.0, mu))


def _sq(v):
    return mul(v, v)


def _gauss(x, m, s):
    return exp(ieee_div(neg(_sq(sub(x, m))), 2.0 * s * s))


def _gaussian(p, x):
    m, s, h = p
    return mul(h, _gauss(x, m, s))


def _gaussian_product(p, x):
    ma, sa, mb, sb, h = p
    a = where(is_lt(x, ma), _gauss(x, ma, sa), 1.0)
    b = where(is_gt(x, mb), _gauss(x, mb, sb), 1.0)
    return mul(mul(h, a), b)


def _bell(p, x):
    c, w, s, h = p
    z = abs_(ieee_div(sub(x, c), w))
    pw = pow_(z, 2.0 * s)  # C pow: pow(0, 2s) = 0, 1, inf for s > 0, = 0, < 0
    if np.any(np.asarray(w) == 0):  # z = 0/0 = NaN at x = c: ds_jax gives NaN there
        pw = where(isnan(z), np.nan, pw)
    return div(h, add(1.0, pw))


def _sig(x, inflection, slope):
    return div(1.0, add(1.0, exp(mul(neg(slope), sub(x, inflection)))))


def _sigmoid(p, x):
    i, s, h = p
    return mul(h, _sig(x, i, s))


def _sigmoid_difference(p, x):
    left, rising, falling, right, h = p
    return mul(h, abs_(sub(_sig(x, left, rising), _sig(x, right, falling))))


def _sigmoid_product(p, x):
    left, rising, falling, right, h = p
    return mul(h, mul(_sig(x, left, rising), _sig(x, right, falling)))


def _sshape_raw(s, e, x):
    d = e - s
    lo = mul(2.0, _sq(safe_div(sub(x, s), d)))
    hi = sub(1.0, mul(2.0, _sq(safe_div(sub(x, e), d))))
    mu = where(is_lt(x, e), hi, 1.0)
    mu = where(is_le(x, 0.5 * (s + e)), lo, mu)
    return where(is_le(x, s), 0.0, mu)


def _zshape_raw(s, e, x):
    d = e - s
    hi = sub(1.0, mul(2.0, _sq(safe_div(sub(x, s), d))))
    lo = mul(2.0, _sq(safe_div(sub(x, e), d)))
    mu = where(is_lt(x, e), lo, 0.0)
    mu = where(is_le(x, 0.5 * (s + e)), hi, mu)
    return where(is_le(x, s), 1.0, mu)


def _sshape(p, x):
    return mul(p[2], _sshape_raw(p[0], p[1], x))


def _zshape(p, x):
    return mul(p[2], _zshape_raw(p[0], p[1], x))


def _pishape(p, x):
    return mul(mul(p[4], _sshape_raw(p[0], p[1], x)), _zshape_raw(p[2], p[3], x))


def _spike(p, x):
    c, w, h = p
    k = ieee_div(10.0, w)
    return mul(h, exp(neg(abs_(mul(k, sub(x, c))))))


def _cosine(p, x):
    c, w, h = p
    out = or_(is_lt(x, c - 0.5 * w), is_gt(x, c + 0.5 * w))
    k = np.where(np.asarray(w) != 0, 2.0 / np.where(np.asarray(w) != 0, w, 1.0), 0.0)
    mu = mul(0.5, add(1.0, cos(mul(k * np.pi, sub(x, c)))))
    return mul(h, where(out, 0.0, mu))


def _concave(p, x):
    i, e, h = p
    inc = where(is_lt(x, e), safe_div(e - i, sub(2.0 * e - i, x)), 1.0)
    dec = where(is_gt(x, e), safe_div(i - e, add(i - 2.0 * e, x)), 1.0)
    return mul(h, where(is_le(i, e), inc, dec))


_MU = {"Triangle": _triangle, "Trapezoid": _trapezoid, "Rectangle": _rectangle,
       "Ramp": _ramp, "Gaussian": _gaussian, "GaussianProduct": _gaussian_product,
       "Bell": _bell, "Sigmoid": _sigmoid, "SigmoidDifference": _sigmoid_difference,
       "SigmoidProduct": _sigmoid_product, "SShape": _sshape, "ZShape": _zshape,
       "PiShape": _pishape, "Spike": _spike, "Cosine": _cosine, "Concave": _concave}


def _discrete(p, x):
    """Discrete term of parameter vector ``p = [x0, y0, ..., height]`` at a column
    ``x`` (..., 1): linear interpolation between the sorted points, exact (tolerant) hits
    return the point's y, and constant extrapolation (ds_jax.fuzzy._terms._discrete)."""
    p = np.asarray(p, np.float64)
    xy, h = p[:-1], p[-1]
    xv, yv = xy[0::2], xy[1::2]
    n = xv.shape[0]
    if n == 1:
        return where(isnan(x), np.nan, h * yv[0])  # isnan(x) carries x's shape
    row = lambda v: np.asarray(v, np.float64)[None, :]
    count = reduce_sum(to_float(le(row(xv), x)), -1)  # searchsorted(..., side="right")
    k = minimum(maximum(sub(count, 1.0), 0.0), float(n - 2))
    seg = eq(k, row(np.arange(n - 1, dtype=np.float64)))

    def pick(v):
        return reduce_sum(where(seg, row(v), 0.0), -1)

    x0, x1, y0, y1 = pick(xv[:-1]), pick(xv[1:]), pick(yv[:-1]), pick(yv[1:])
    mu = add(y0, safe_div(mul(sub(x, x0), sub(y1, y0)), sub(x1, x0)))
    hit = is_eq(x, row(xv))
    hits = to_float(hit)
    first = and_(hit, eq(cumsum(hits, -1), 1.0))
    mu = where(gt(reduce_sum(hits, -1), 0.0), reduce_sum(where(first, row(yv), 0.0), -1), mu)
    mu = where(is_le(x, xv[0]), yv[0], mu)
    mu = where(is_ge(x, xv[-1]), yv[-1], mu)
    return mul(h, mu)


def _center(kind, p):
    """Centre used by CenterAverage (ds_jax.fuzzy._terms.center)."""
    if kind == "Triangle":
        return p[1]
    if kind in ("Trapezoid", "PiShape"):
        return 0.5 * (p[1] + p[2])
    if kind == "Rectangle":
        return 0.5 * (p[0] + p[1])
    if kind in ("Gaussian", "Bell", "Spike", "Cosine", "Constant", "Sigmoid"):
        return p[0]
    if kind == "GaussianProduct":
        return 0.5 * (p[0] + p[2])
    if kind in ("Ramp", "SShape", "ZShape", "Concave"):
        return p[1]
    if kind == "Discrete":
        xs, ys = p[:-1][0::2], p[:-1][1::2]
        top = ys >= ys.max()
        return float(np.sum(np.where(top, xs, 0.0)) / np.sum(top))
    _fail(f"cannot export term {kind} with CenterAverage to ONNX: it has no centre")


def _has_height(kind):
    return kind not in ("Constant", "Linear", "Function")


def _tsukamoto(kind, p, w):
    """Tsukamoto's inverse z(w) of a monotonic term (fuzzylite 7 form, as ds_jax)."""
    h = p[-1]
    wr = div(w, h)
    if kind == "Ramp":
        return add(p[0], mul(wr, p[1] - p[0]))
    if kind == "Sigmoid":
        return add(p[0], div(log(sub(div(1.0, wr), 1.0)), -p[1]))
    if kind in ("SShape", "ZShape"):
        s, e = p[0], p[1]
        d = e - s
        lo = sqrt(maximum(div(wr, 2.0), 0.0))
        hi = sqrt(maximum(div(sub(1.0, wr), 2.0), 0.0))
        if kind == "SShape":
            return where(le(wr, 0.5), add(s, mul(d, lo)), sub(e, mul(d, hi)))
        return where(le(wr, 0.5), sub(e, mul(d, lo)), add(s, mul(d, hi)))
    if kind == "Concave":
        i, e = p[0], p[1]
        inc = sub(2.0 * e - i, div(e - i, wr))
        dec = add(div(i - e, wr), 2.0 * e - i)
        return where(is_le(i, e), inc, dec)
    _fail(f"cannot export term {kind} as a Tsukamoto consequent: it is not monotonic "
          f"(Tsukamoto needs {', '.join(TSUKAMOTO_KINDS)})")


# ---------------------------------------------------------------------- norms, hedges


def _tnorm(name):
    if name == "Minimum":
        return minimum
    if name == "AlgebraicProduct":
        return mul
    if name == "BoundedDifference":
        return lambda a, b: maximum(0.0, sub(add(a, b), 1.0))
    if name == "DrasticProduct":
        return lambda a, b: where(is_eq(maximum(a, b), 1.0), minimum(a, b), 0.0)
    if name == "EinsteinProduct":
        return lambda a, b: div(mul(a, b), sub(2.0, sub(add(a, b), mul(a, b))))
    if name == "HamacherProduct":
        return lambda a, b: where(
            not_zero(add(a, b)), safe_div(mul(a, b), sub(add(a, b), mul(a, b))), 0.0)
    if name == "NilpotentMinimum":
        return lambda a, b: where(is_gt(add(a, b), 1.0), minimum(a, b), 0.0)
    _fail(f"cannot export T-norm {name!r} to ONNX")


def _snorm(name):
    if name == "Maximum":
        return maximum
    if name == "AlgebraicSum":
        return lambda a, b: sub(add(a, b), mul(a, b))
    if name == "BoundedSum":
        return lambda a, b: minimum(1.0, add(a, b))
    if name == "DrasticSum":
        return lambda a, b: where(is_eq(minimum(a, b), 0.0), maximum(a, b), 1.0)
    if name == "EinsteinSum":
        return lambda a, b: div(add(a, b), add(1.0, mul(a, b)))
    if name == "HamacherSum":
        return lambda a, b: where(
            not_zero(sub(mul(a, b), 1.0)),
            safe_div(sub(add(a, b), mul(2.0, mul(a, b))), sub(1.0, mul(a, b))), 1.0)
    if name == "NilpotentMaximum":
        return lambda a, b: where(is_lt(add(a, b), 1.0), maximum(a, b), 1.0)
    if name == "NormalizedSum":
        return lambda a, b: div(add(a, b), maximum(1.0, add(a, b)))
    if name == "UnboundedSum":
        return add
    _fail(f"cannot export S-norm {name!r} to ONNX")


def not_zero(v):
    return E.not_(eq(v, 0.0))


def _hedge(name, v):
    if name == "not":
        return sub(1.0, v)
    if name == "very":
        return mul(v, v)
    if name == "somewhat":
        return sqrt(v)
    if name == "seldom":
        return where(is_le(v, 0.5), sqrt(mul(0.5, v)), sub(1.0, sqrt(mul(0.5, sub(1.0, v)))))
    if name == "extremely":
        return where(is_le(v, 0.5), mul(2.0, mul(v, v)),
                     sub(1.0, mul(2.0, mul(sub(1.0, v), sub(1.0, v)))))
    if name == "any":
        return where(isnan(v), 1.0, 1.0) if isinstance(v, E.Sym) else np.ones_like(v)
    _fail(f"cannot export hedge {name!r} to ONNX")


def _apply_hedges(hedges, v):
    for h in reversed(hedges):  # closest to the term first, as fuzzylite
        v = _hedge(h, v)
    return v


# ------------------------------------------------------------------------ the compiler


@dataclasses.dataclass
class _Chunk:
    terms: np.ndarray  # (k,) output term indices
    degree: E.Sym  # (N, k) activation degrees, 0 where not fired
    fired: E.Sym  # (N, k) bool
    implication: str | None


class _Compiler:
    def __init__(self, engine, params):
        self.S = S = engine.structure
        self.P = numpy_params(params)
        self.g = E.Graph(len(S.inputs))
        self.chunks = [[] for _ in S.outputs]
        self.n_in = len(S.inputs)

    # -------------------------------------------------------------------- inputs

    def _inputs(self):
        S, P = self.S, self.P
        lock = np.array([v.lock_range and S.dialect >= 6 for v in S.inputs])[None, :]
        lo = np.array([P.inputs[i].range[0] for i in range(self.n_in)])[None, :]
        hi = np.array([P.inputs[i].range[1] for i in range(self.n_in)])[None, :]
        x = self.g.x
        self.X = where(lock, E.bound(x, lo, hi), x) if lock.any() else x

    def _used_input_terms(self):
        used = set()

        def walk(node):
            if isinstance(node, Proposition):
                if (not node.output and not (node.hedges and node.hedges[-1] == "any")
                        and self.S.inputs[node.var].enabled):
                    used.add((node.var, node.term))
                return
            walk(node.left)
            walk(node.right)

        for b in self.S.blocks:
            if b.enabled:
                for r in b.rules:
                    walk(r.antecedent)
        return sorted(used)

    def _linear(self, p, xin=None):
        """ds_jax.fuzzy._engine._linear: sum_i p_i x_i (i < min(n_c, n_in)) [+ p_last]."""
        xin = self.X if xin is None else xin
        n_c = p.shape[0]
        m = min(n_c, self.n_in)
        out = 0.0
        if m:
            out = E.matmul(take(xin, np.arange(m)), p[:m].reshape(m, 1))
        if n_c > self.n_in:
            out = add(out, p[n_c - 1])
        return out if isinstance(out, E.Sym) else np.full((1, 1), out)

    def _memberships(self):
        """M (N, n_used) memberships of the used input terms; self.col[(i, t)] -> column."""
        S, P = self.S, self.P
        used = self._used_input_terms()
        groups: dict = {}
        parts, order = [], []
        for i, t in used:
            term = S.inputs[i].terms[t]
            kind = term.kind
            if kind not in SUPPORTED_TERMS:
                _fail(f"cannot export term {kind} to ONNX (input {S.inputs[i].name!r}, term "
                      f"{term.name!r})")
            groups.setdefault(kind, []).append((i, t))
        for kind, pairs in groups.items():
            if kind in _MU:
                vars_ = np.array([i for i, _ in pairs])
                pm = np.stack([P.inputs[i].terms[t] for i, t in pairs])  # (K, n_params+1)
                rows = [pm[:, j][None, :] for j in range(pm.shape[1])]
                xc = take(self.X, vars_)
                mu = _MU[kind](rows, xc)
                parts.append(where(isnan(xc), np.nan, mu))
                order += pairs
                continue
            for i, t in pairs:
                p = P.inputs[i].terms[t]
                if kind == "Constant":
                    parts.append(np.full((1, 1), p[0]))
                elif kind == "Linear":
                    parts.append(self._linear(p))
                else:  # Discrete
                    xc = take(self.X, [i])
                    parts.append(where(isnan(xc), np.nan, _discrete(p, xc)))
                order.append((i, t))
        self.col = {pair: k for k, pair in enumerate(order)}
        self.M = self.g.batch(concat(parts)) if parts else None

    # ---------------------------------------------------------------- propositions

    def _special(self, pr):
        """Constant value of a proposition that does not read a membership, else None."""
        if pr.hedges and pr.hedges[-1] == "any":
            return _apply_hedges(pr.hedges[:-1], np.ones((1, 1)))
        if not pr.output and not self.S.inputs[pr.var].enabled:
            return np.zeros((1, 1))
        if pr.output and not self.S.outputs[pr.var].enabled:
            return np.zeros((1, 1))
        return None

    def _prop(self, pr):
        """(N, 1) value of one proposition (input propositions and chained outputs)."""
        c = self._special(pr)
        if c is not None:
            return c
        if pr.output:
            val = self._output_degree(pr.var, pr.term)
        else:
            val = take(self.M, [self.col[(pr.var, pr.term)]])
        return _apply_hedges(pr.hedges, val)

    def _output_degree(self, o, t):
        # fuzzylite Aggregated::activationDegree: aggregation of that term's activations
        agg = self.S.outputs[o].aggregation
        total = np.zeros((1, 1))
        s = _snorm(agg) if agg else add
        for ch in self.chunks[o]:
            for k in np.nonzero(ch.terms == t)[0]:
                total = s(total, take(ch.degree, [int(k)]))
        return total

    def _tree(self, node, conj, disj, block, rule):
        if isinstance(node, Proposition):
            return self._prop(node)
        a = self._tree(node.left, conj, disj, block, rule)
        b = self._tree(node.right, conj, disj, block, rule)
        fn = conj if node.op == "and" else disj
        if fn is None:
            word = "conjunction" if node.op == "and" else "disjunction"
            _fail(f"rule block {block.name!r}: rule {rule.text!r} uses {node.op!r} but the "
                  f"block has no {word} (fuzzylite cannot evaluate it either)")
        return fn(a, b)

    # ------------------------------------------------------------------- rules

    def _block_degrees(self, block, conj, disj, conj_name, disj_name):
        """(N, n_rules) antecedent degrees of a block whose rules read only inputs."""
        props: dict = {}

        def pid(pr):
            if pr not in props:
                props[pr] = len(props)
            return props[pr]

        groups = {"and": [], "or": [], "tree": []}
        for r, rule in enumerate(block.rules):
            chain = flatten(rule.antecedent, "and")
            if chain is not None and ((len(chain) > 1 and conj is not None) or len(chain) == 1):
                groups["and"].append((r, [pid(p) for p in chain]))
                continue
            chain = flatten(rule.antecedent, "or")
            if chain is not None and disj is not None:
                groups["or"].append((r, [pid(p) for p in chain]))
                continue
            groups["tree"].append((r, None))
        plist = list(props)
        # the proposition matrix: plain memberships, hedged groups, constants, 1, 0
        col_of, parts, width = {}, [], 0
        plain = [k for k, pr in enumerate(plist)
                 if self._special(pr) is None and not pr.hedges]
        hedged: dict = {}
        consts = []
        for k, pr in enumerate(plist):
            if self._special(pr) is not None:
                consts.append(k)
            elif pr.hedges:
                hedged.setdefault(pr.hedges, []).append(k)
        if plain:
            parts.append(take(self.M, [self.col[(plist[k].var, plist[k].term)] for k in plain]))
            for j, k in enumerate(plain):
                col_of[k] = width + j
            width += len(plain)
        for hed, ks in hedged.items():
            base = take(self.M, [self.col[(plist[k].var, plist[k].term)] for k in ks])
            parts.append(_apply_hedges(hed, base))
            for j, k in enumerate(ks):
                col_of[k] = width + j
            width += len(ks)
        if consts:
            parts.append(np.concatenate([self._special(plist[k]) for k in consts], axis=1))
            for j, k in enumerate(consts):
                col_of[k] = width + j
            width += len(consts)
        one, zero = width, width + 1
        parts.append(np.array([[1.0, 0.0]]))
        pv = self.g.batch(concat(parts))
        order, out = [], []
        for name, pad, fn, fname in (("and", one, conj, conj_name),
                                     ("or", zero, disj, disj_name)):
            g = groups[name]
            if not g:
                continue
            w = max(len(ix) for _, ix in g)
            idx = np.full((len(g), w), pad, dtype=np.int64)
            for k, (_, ix) in enumerate(g):
                idx[k, : len(ix)] = [col_of[i] for i in ix]
            cols = [take(pv, idx[:, c]) for c in range(w)]
            if w == 1:
                out.append(cols[0])
            elif fname in ("Minimum", "Maximum"):  # exact in any order: one node
                out.append(variadic("Min" if fname == "Minimum" else "Max", cols))
            else:
                out.append(E.fold(fn, cols))
            order += [r for r, _ in g]
        for r, _ in groups["tree"]:
            out.append(self.g.batch(self._tree(block.rules[r].antecedent, conj, disj, block,
                                               block.rules[r])))
            order.append(r)
        deg = concat(out)
        inv = np.argsort(np.array(order))
        return take(deg, inv)

    def _emit(self, block, rule_ids, degree, fired):
        S = self.S
        for o, items in conclusions_by_output(S, block, rule_ids).items():
            pos = np.array([p for p, _, _ in items])
            d, f = take(degree, pos), take(fired, pos)
            chains = [ch for _, _, ch in items]
            if any(h for ch in chains for h in ch):
                cols = []
                for k, ch in enumerate(chains):
                    v = take(d, [k])
                    for h in ch:
                        v = _apply_hedges(h, v)
                    cols.append(self.g.batch(v))
                d = concat(cols)
            d = where(f, d, 0.0)
            terms = np.array([c.term for _, c, _ in items])
            self.chunks[o].append(_Chunk(terms, d, f, block.implication))

    def _rules(self):
        S, P = self.S, self.P
        for bi, block in enumerate(S.blocks):
            if not block.enabled or not block.rules:
                continue
            conj = _tnorm(block.conjunction) if block.conjunction else None
            disj = _snorm(block.disjunction) if block.disjunction else None
            weights = np.asarray(P.weights[bi], np.float64)
            thr = S.threshold
            if any(uses_outputs(r.antecedent) for r in block.rules):
                for r, rule in enumerate(block.rules):  # each rule sees earlier activations
                    deg = self.g.batch(mul(weights[r], self._tree(rule.antecedent, conj, disj,
                                                                  block, rule)))
                    self._emit(block, [r], deg, ge(deg, thr))
                continue
            deg = self._block_degrees(block, conj, disj, block.conjunction, block.disjunction)
            deg = self.g.batch(mul(weights[None, :], deg))
            self._emit(block, list(range(len(block.rules))), deg, ge(deg, thr))  # NaN: no

    # ------------------------------------------------------------------ outputs

    def _table(self, o, t, xs):
        """Membership (res,) of output term t on the grid xs (numpy constant)."""
        var = self.S.outputs[o]
        term = var.terms[t]
        p = self.P.outputs[o].terms[t]
        if term.kind in _MU:
            return np.asarray(_MU[term.kind]([np.asarray(v) for v in p], xs), np.float64)
        if term.kind == "Constant":
            return np.full(xs.shape, p[0])
        if term.kind == "Discrete":
            return np.asarray(_discrete(p, xs[:, None]), np.float64).reshape(xs.shape)
        _fail(f"cannot export term {term.kind} in the {var.defuzzifier} output {var.name!r} "
              f"(term {term.name!r}) to ONNX")

    def _centroid(self, o, chs, lo, hi):
        var = self.S.outputs[o]
        res = var.resolution
        if not math.isfinite(lo + hi):
            return np.full((1, 1), np.nan)
        xs = lo + (np.arange(res, dtype=np.float64) + 0.5) * ((hi - lo) / res)
        agg = var.aggregation
        if agg in ("Maximum", None) and len({c.implication for c in chs}) == 1:
            # max_r T(mu_t(x), w_r) = T(mu_t(x), max_r w_r): one row per output term
            impl = _tnorm(chs[0].implication or "Minimum")
            terms = np.concatenate([c.terms for c in chs])
            d = concat([c.degree for c in chs])
            used = np.unique(terms)
            if np.array_equal(terms, used):
                wmax = d
            else:
                wmax = concat([variadic("Max", [take(d, [int(k)]) for k in
                                                np.nonzero(terms == t)[0]] + [np.zeros((1, 1))])
                               for t in used])
            table = np.stack([self._table(o, int(t), xs) for t in used])  # (n_used, res)
            mu = reduce_max(impl(table[None], unsqueeze(wmax, 2)), 1, keepdims=False)
        else:
            s = _snorm(agg)
            mu = np.zeros((1, res))
            for c in chs:
                impl = _tnorm(c.implication or "Minimum")
                for k, t in enumerate(c.terms):
                    row = self._table(o, int(t), xs)[None, :]
                    mu = s(mu, impl(row, take(c.degree, [k])))
        num = reduce_sum(mul(mu, xs[None, :]), 1)
        return div(num, reduce_sum(mu, 1))

    def _linear_cols(self, o, terms):
        """term -> (N, 1) value of the output's Linear terms (one MatMul per width)."""
        P, out = self.P.outputs[o], {}
        by_m: dict = {}
        for t in sorted({int(t) for t in terms}):
            if self.S.outputs[o].terms[t].kind == "Linear":
                p = P.terms[t]
                by_m.setdefault(min(p.shape[0], self.n_in), []).append(t)
        for m, ts in by_m.items():
            coef = np.stack([P.terms[t][:m] for t in ts], axis=1)  # (m, K)
            c0 = np.array([P.terms[t][-1] if P.terms[t].shape[0] > self.n_in else 0.0
                           for t in ts])[None, :]
            lin = E.matmul(take(self.X, np.arange(m)), coef) if m else np.zeros((1, len(ts)))
            lin = add(lin, c0)
            for j, t in enumerate(ts):
                out[t] = take(lin, [j])
        return out

    def _weighted(self, o, chs):
        var, P = self.S.outputs[o], self.P.outputs[o]
        name = var.defuzzifier
        kind = var.weighted_type
        if kind == "Automatic":
            first = var.terms[chs[0].terms[0]].kind
            kind = "TakagiSugeno" if first in TSK_KINDS else "Tsukamoto"
        lin = self._linear_cols(o, np.concatenate([c.terms for c in chs])) \
            if name != "CenterAverage" and kind == "TakagiSugeno" else {}
        ws, wzs = [], []
        for c in chs:
            w = c.degree
            terms = [var.terms[int(t)] for t in c.terms]
            ps = [P.terms[int(t)] for t in c.terms]
            for term in terms:
                if term.kind not in SUPPORTED_TERMS:
                    _fail(f"cannot export term {term.kind} to ONNX (output {var.name!r}, term "
                          f"{term.name!r})")
            if name == "CenterAverage":
                # Wang's centre average: height of the implied set times its centre
                h = np.array([p[-1] if _has_height(t.kind) else 1.0
                              for t, p in zip(terms, ps)])[None, :]
                z = np.array([_center(t.kind, p) for t, p in zip(terms, ps)])[None, :]
                if c.implication:
                    w = _tnorm(c.implication)(h, w)
            elif kind == "TakagiSugeno":
                cols = []
                for k, (t, term, p) in enumerate(zip(c.terms, terms, ps)):
                    if term.kind == "Constant":
                        cols.append(np.full((1, 1), p[0]))
                    elif term.kind == "Linear":
                        cols.append(lin[int(t)])
                    elif term.kind == "Discrete":
                        cols.append(_discrete(p, take(w, [k])))
                    else:  # fuzzylite evaluates the term's membership at the degree
                        cols.append(_MU[term.kind]([np.asarray(v) for v in p], take(w, [k])))
                z = concat(cols) if not all(E._is_const(v) for v in cols) else \
                    np.concatenate(cols, axis=1)
            else:
                cols = []
                for k, (term, p) in enumerate(zip(terms, ps)):
                    cols.append(self.g.batch(_tsukamoto(term.kind, p, take(w, [k]))))
                z = concat(cols)
            ws.append(where(c.fired, w, 0.0))
            wzs.append(where(c.fired, mul(w, z), 0.0))
        wz = reduce_sum(concat([self.g.batch(v) for v in wzs]), 1)
        if name == "WeightedSum":
            return wz
        return div(wz, reduce_sum(concat([self.g.batch(v) for v in ws]), 1))

    def _output(self, o):
        var, op = self.S.outputs[o], self.P.outputs[o]
        if not var.enabled:
            return np.full((1, 1), np.nan)  # a fresh engine's value
        if var.lock_previous:
            _fail(f"cannot export output {var.name!r} to ONNX: lock-previous makes it "
                  "stateful (the exported model is stateless)")
        chs = self.chunks[o]
        lo, hi = float(op.range[0]), float(op.range[1])
        name = var.defuzzifier
        if name is not None and name not in SUPPORTED_DEFUZZIFIERS:
            _fail(f"cannot export defuzzifier {name} (output {var.name!r}) to ONNX; "
                  f"supported: {', '.join(SUPPORTED_DEFUZZIFIERS)}")
        if not chs or name is None:
            result, valid = np.full((1, 1), np.nan), np.zeros((1, 1), bool)
        else:
            fired = to_float(concat([c.fired for c in chs]))
            valid = gt(reduce_max(fired, 1), 0.0)
            if name == "Centroid":
                if var.aggregation is None:
                    # fuzzylite cannot aggregate several activations without an S-norm
                    valid = and_(valid, le(reduce_sum(fired, 1), 1.0))
                result = self._centroid(o, chs, lo, hi)
            else:
                result = self._weighted(o, chs)
        # fresh engine: no previous value, so the fallback is the default
        value = where(valid, result, np.full((1, 1), float(op.default)))
        if var.lock_range:
            value = E.bound(value, lo, hi)
        return value

    def build(self):
        self._inputs()
        self._memberships()
        self._rules()
        outs = [self.g.batch(self._output(o)) for o in range(len(self.S.outputs))]
        return self.g, concat(outs)


# ------------------------------------------------------------------------- public API


def _check_engine(engine):
    from ds_jax.fuzzy import Engine

    if not isinstance(engine, Engine):
        raise TypeError(f"engine must be a ds_jax.fuzzy.Engine (from load_fll or "
                        f"thesis.load), got {type(engine).__name__}")
    if not engine.structure.outputs:
        _fail(f"engine {engine.name!r} has no outputs to export")
    if not engine.structure.inputs:
        _fail(f"engine {engine.name!r} has no inputs; the ONNX model needs x (N, n_in)")


def _check_semantics(engine):
    """The graph computes fuzzylite 6 with General activation: refuse anything else."""
    S = engine.structure
    if S.semantics != "fuzzylite6":
        _fail(f"cannot export engine {engine.name!r} to ONNX with semantics {S.semantics!r}: "
              "the graph computes fuzzylite 6's (use engine.with_semantics('fuzzylite6'))")
    odd = [f"{b.name or i} ({b.activation})" for i, b in enumerate(S.blocks)
           if b.activation != "General"]
    if odd:
        _fail(f"cannot export rule blocks {odd} to ONNX: the graph computes the General "
              "activation only")


def engine_graph(engine, params=None):
    """``(graph, y)`` of an engine (``ds_jax.edge._export.Graph``; for tests/inspection)."""
    _check_engine(engine)
    _check_semantics(engine)
    return _Compiler(engine, engine.params if params is None else params).build()


def exportable(engine) -> str | None:
    """None when :func:`export_engine` can translate ``engine``, else the reason."""
    try:
        engine_graph(engine)
    except ValueError as e:
        return str(e)
    return None


def engine_manifest(engine, params=None, *, units=None) -> Manifest:
    """The manifest of an engine: inputs/outputs with their universes as ranges, the
    variables' descriptions, optional ``units`` (name -> unit), the engine's name."""
    _check_engine(engine)
    P = numpy_params(engine.params if params is None else params)
    S = engine.structure
    units = dict(units or {})
    names = set(engine.input_names) | set(engine.output_names)
    bad = sorted(set(units) - names)
    if bad:
        raise ValueError(f"units name unknown variables {bad}; variables are {sorted(names)}")

    def var(v, rng):
        return IOVariable(v.name, float(rng[0]), float(rng[1]), str(units.get(v.name, "")),
                          v.description)

    ins = tuple(var(v, P.inputs[i].range) for i, v in enumerate(S.inputs))
    outs = tuple(var(v, P.outputs[j].range) for j, v in enumerate(S.outputs))
    extra = {"engine": S.name,
             "defuzzifiers": {v.name: v.defuzzifier for v in S.outputs},
             "resolutions": {v.name: v.resolution for v in S.outputs
                             if v.defuzzifier == "Centroid"},
             "lock_range_inputs": [v.name for v in S.inputs if v.lock_range],
             "n_rules": engine.n_rules}
    return Manifest(ins, outs, kind="fuzzy", name=S.name, description=S.description,
                    extra=extra)


def _probe(engine, params):
    """Three rows (universe midpoints, 30 % and 80 % points) and ds_jax's outputs there."""
    import jax
    import jax.numpy as jnp

    from ds_jax.fuzzy import cast_params, make_inference

    P = numpy_params(params)
    lo = np.array([P.inputs[i].range[0] for i in range(len(engine.input_names))])
    hi = np.array([P.inputs[i].range[1] for i in range(len(engine.input_names))])
    fin = np.isfinite(lo) & np.isfinite(hi)
    mid = np.where(fin, 0.5 * (lo + hi), 0.0)
    rows = [mid, np.where(fin, lo + 0.3 * (hi - lo), 0.0), np.where(fin, hi - 0.2 * (hi - lo),
                                                                    0.0)]
    x = np.asarray(rows, np.float32)
    # float32 like the model, so the check compares like with like (a float64 reference
    # can differ from any float32 evaluation where a term or norm is ill-conditioned)
    f = jax.vmap(make_inference(engine), in_axes=(None, 0))
    y = np.asarray(f(cast_params(params, jnp.float32), jnp.asarray(x)), np.float64)
    x = x.astype(np.float64)
    olo = np.array([P.outputs[j].range[0] for j in range(y.shape[1])])
    ohi = np.array([P.outputs[j].range[1] for j in range(y.shape[1])])
    width = np.where(np.isfinite(ohi - olo), np.abs(ohi - olo), 1.0)
    return x, y, 1e-4 * np.maximum(1.0, width)


def export_engine(engine, path, *, manifest=None, params=None, units=None, probe=True):
    """Exports a fuzzy engine to ONNX (float32) with its manifest.

    Args:
        engine: a :class:`ds_jax.fuzzy.Engine` (``load_fll``, ``thesis.load``).
        path: the ``.onnx`` file; the manifest goes to ``manifest_path(path)``.
        manifest: None for :func:`engine_manifest` (universes as ranges), or a
            :class:`Manifest` / ``make_manifest`` keyword dict with the same columns.
        params: parameters to bake in instead of ``engine.params`` (e.g. tuned ones).
        units: name -> unit for the default manifest.
        probe: store three probe rows evaluated by ``ds_jax.fuzzy`` in the manifest, so
            the runtime verifies each execution provider against them.

    Returns:
        ``(model_path, manifest_path)``.

    Raises:
        ValueError: a feature ONNX export does not support, named (see the module
            docstring).
    """
    _check_engine(engine)
    params = engine.params if params is None else params
    g, y = _Compiler(engine, params).build()
    n_in, n_out = len(engine.input_names), len(engine.output_names)
    if manifest is None:
        m = engine_manifest(engine, params, units=units)
    else:
        m = E.as_manifest(manifest, n_in, n_out, "fuzzy")
        if m.input_names != engine.input_names or m.output_names != engine.output_names:
            _fail(f"manifest columns {m.input_names} -> {m.output_names} differ from the "
                  f"engine's {engine.input_names} -> {engine.output_names}")
    if probe:
        px, py, atol = _probe(engine, params)
        m = E.with_probe(m, px, py, atol)
    model = g.model(y, m.output_name, doc=f"ds_jax fuzzy engine {engine.name!r}")
    return E.save_model(model, path, m)
