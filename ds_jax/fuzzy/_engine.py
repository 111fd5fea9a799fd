"""Inference: one pure step function for every engine type fuzzylite knows.

``step(structure, params, state, x) -> (state, y)`` computes one inference for one
input vector ``x`` (n_inputs,) and returns the outputs ``y`` (n_outputs,). ``state``
carries the previous output values that ``lock-previous`` and chained Function terms read.
The structure is static (a Python object unrolled at trace time); ``params`` and ``x`` are
arrays, so the step is ``jit``-, ``vmap``- and ``grad``-able. Mamdani, Takagi-Sugeno,
Tsukamoto and hybrid engines are the same code: each output is defuzzified by its own
defuzzifier from the rule activations that reach it, in fuzzylite's order.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import _terms
from ._norms import HEDGES, snorm, tnorm
from ._ops import bound, safe_div
from ._structure import (
    EngineParams,
    Operator,
    OutputVariable,
    Proposition,
    Structure,
)

INTEGRAL = ("Centroid", "Bisector", "MeanOfMaximum", "SmallestOfMaximum", "LargestOfMaximum")
WEIGHTED = ("WeightedAverage", "WeightedSum")
EXTENSIONS = ("ExactCentroid", "CenterAverage")
DEFUZZIFIERS = INTEGRAL + WEIGHTED + EXTENSIONS
TSK_KINDS = ("Constant", "Linear", "Function")


class State(NamedTuple):
    value: jax.Array  # (n_outputs,) output values of the last step (NaN before the first)
    previous: jax.Array  # (n_outputs,) last finite value (fuzzylite 6 previousValue)


def init_state(structure: Structure, dtype=None) -> State:
    """The state of a freshly loaded engine: every output NaN."""
    n = len(structure.outputs)
    nan = jnp.full((n,), jnp.nan, dtype=dtype or jnp.result_type(float))
    return State(nan, nan)


class _Chunk(NamedTuple):
    """Rule activations reaching one output, in rule order."""

    terms: np.ndarray  # (k,) static term indices
    degree: jax.Array  # (k,) activation degree after consequent hedges, 0 where not fired
    fired: jax.Array  # (k,) bool
    implication: str | None


def _apply_hedges(hedges, value):
    for h in reversed(hedges):  # fuzzylite applies the hedge closest to the term first
        value = HEDGES[h](value)
    return value


def _term_value(term, p, x, env, n_inputs, xin):
    """Membership of one term at x (inputs and Mamdani outputs)."""
    if term.kind == "Function":
        return term.expr({**env, "x": x})
    if term.kind == "Linear":
        return _linear(p, xin, n_inputs)
    return jnp.where(jnp.isnan(x), jnp.nan, _terms.KINDS[term.kind].membership(p, x))


def _linear(p, xin, n_inputs):
    n_c = p.shape[0]
    out = 0.0
    for i in range(min(n_c, n_inputs)):
        out = out + p[i] * xin[i]
    if n_c > n_inputs:
        out = out + p[n_c - 1]
    return out


def _flatten(node, op):
    """Proposition list of a pure chain of ``op`` (or a single proposition), else None."""
    if isinstance(node, Proposition):
        return [node]
    if node.op != op:
        return None
    left, right = _flatten(node.left, op), _flatten(node.right, op)
    if left is None or right is None:
        return None
    return left + right


def _uses_outputs(node) -> bool:
    if isinstance(node, Proposition):
        return node.output
    return _uses_outputs(node.left) or _uses_outputs(node.right)


def _fold(fn, rows):
    acc = rows[0]
    for r in rows[1:]:
        acc = fn(acc, r)
    return acc


def step(structure: Structure, params: EngineParams, state: State, x):
    """One inference. See the module docstring.

    Args:
        structure: static engine structure.
        params: the engine's parameters.
        state: previous output values (``init_state`` for a fresh engine).
        x: (n_inputs,) input values in the order of ``structure.inputs``.

    Returns:
        ``(new_state, y)`` with ``y`` (n_outputs,).
    """
    S, P = structure, params
    n_in, n_out = len(S.inputs), len(S.outputs)
    x = jnp.asarray(x)
    dtype = x.dtype
    xin = []
    for i, v in enumerate(S.inputs):
        xi = x[i]
        if v.lock_range and S.dialect >= 6:
            xi = bound(xi, P.inputs[i].range[0], P.inputs[i].range[1])
        xin.append(xi)
    env = {v.name: xin[i] for i, v in enumerate(S.inputs)}
    values = [state.value[j] for j in range(n_out)]
    for j, v in enumerate(S.outputs):
        env[v.name] = values[j]

    cache: dict = {}

    def input_mu(i, t):
        if (i, t) not in cache:
            var = S.inputs[i]
            cache[(i, t)] = _term_value(var.terms[t], P.inputs[i].terms[t], xin[i], env,
                                        n_in, xin)
        return cache[(i, t)]

    chunks: list[list[_Chunk]] = [[] for _ in range(n_out)]

    def output_degree(o, t):
        # fuzzylite Aggregated::activationDegree(term): aggregation over the activations
        # of that term so far (sum when the output has no aggregation)
        agg = S.outputs[o].aggregation
        total = jnp.zeros((), dtype)
        for ch in chunks[o]:
            sel = np.nonzero(ch.terms == t)[0]
            for k in sel:
                d = ch.degree[k]
                total = snorm(agg)(total, d) if agg else total + d
        return total

    def prop_value(pr: Proposition):
        if pr.hedges and pr.hedges[-1] == "any":
            return _apply_hedges(pr.hedges[:-1], jnp.ones((), dtype))
        var = S.outputs[pr.var] if pr.output else S.inputs[pr.var]
        if not var.enabled:
            return jnp.zeros((), dtype)
        val = output_degree(pr.var, pr.term) if pr.output else input_mu(pr.var, pr.term)
        return _apply_hedges(pr.hedges, val)

    def tree_value(node, conj, disj):
        if isinstance(node, Proposition):
            return prop_value(node)
        a = tree_value(node.left, conj, disj)
        b = tree_value(node.right, conj, disj)
        return (conj if node.op == "and" else disj)(a, b)

    def emit(block, rule_ids, degree, fired):
        """Adds the activations of rules ``rule_ids`` (degree/fired aligned) to outputs."""
        by_out: dict[int, list] = {}
        for pos, r in enumerate(rule_ids):
            # fuzzylite's Consequent::modify hedges the degree in place, so the hedges of a
            # conclusion also apply to every later conclusion of the same rule (5.x-7.x)
            chain: tuple = ()
            for c in block.rules[r].consequents:
                if S.outputs[c.var].enabled:
                    chain = chain + (c.hedges,)
                by_out.setdefault(c.var, []).append((pos, c, chain))
        for o, items in by_out.items():
            if not S.outputs[o].enabled:
                continue
            pos = np.array([p for p, _, _ in items])
            d = degree[pos]
            f = fired[pos]
            chains = [ch for _, _, ch in items]
            if any(h for ch in chains for h in ch):
                vals = []
                for k, ch in enumerate(chains):
                    v = d[k]
                    for h in ch:
                        v = _apply_hedges(h, v)
                    vals.append(v)
                d = jnp.stack(vals)
            d = jnp.where(f, d, 0.0)
            terms = np.array([c.term for _, c, _ in items])
            chunks[o].append(_Chunk(terms, d, f, block.implication))

    for bi, block in enumerate(S.blocks):
        if not block.enabled or not block.rules:
            continue
        conj = tnorm(block.conjunction) if block.conjunction else None
        disj = snorm(block.disjunction) if block.disjunction else None
        weights = P.weights[bi]
        sequential = any(_uses_outputs(r.antecedent) for r in block.rules)
        if sequential:
            # chained outputs in antecedents: each rule sees the activations before it
            for r, rule in enumerate(block.rules):
                deg = weights[r] * tree_value(rule.antecedent, conj, disj)
                fired = deg >= S.threshold
                emit(block, [r], deg[None], fired[None])
            continue
        degrees = _block_degrees(block, prop_value, tree_value, conj, disj, dtype)
        degrees = weights * degrees
        fired = degrees >= S.threshold  # NaN never fires
        emit(block, list(range(len(block.rules))), degrees, fired)

    out = []
    prev_all = []
    for o, var in enumerate(S.outputs):
        op = P.outputs[o]
        last = state.value[o]
        if S.dialect >= 6:
            prev = jnp.where(jnp.isfinite(last), last, state.previous[o])
        else:
            prev = last
        prev_all.append(prev)
        if not var.enabled:
            out.append(last)
            continue
        chs = chunks[o]
        if chs and var.defuzzifier is not None:
            result, valid = _defuzzify(var, op, chs, env, xin, n_in, dtype)
        else:
            result, valid = jnp.full((), jnp.nan, dtype), jnp.zeros((), bool)
        fallback = jnp.where(var.lock_previous & ~jnp.isnan(prev), prev, op.default)
        value = jnp.where(valid, result, fallback)
        if var.lock_range:
            value = bound(value, op.range[0], op.range[1])
        value = value.astype(dtype)
        env[var.name] = value  # later Function terms see this step's value
        out.append(value)
    y = jnp.stack(out) if out else jnp.zeros((0,), dtype)
    new_prev = jnp.stack(prev_all) if prev_all else y
    if S.dialect < 6:
        new_prev = y
    return State(y, new_prev.astype(dtype)), y


def _block_degrees(block, prop_value, tree_value, conj, disj, dtype):
    """Antecedent degrees (n_rules,) of a block whose rules read only inputs.

    Pure conjunctions and pure disjunctions are evaluated as one gather over the vector
    of distinct proposition values and a fold over the proposition axis; other rules
    are evaluated as trees.
    """
    props: dict = {}

    def pid(pr):
        if pr not in props:
            props[pr] = len(props)
        return props[pr]

    groups = {"and": [], "or": [], "tree": []}
    for r, rule in enumerate(block.rules):
        a = rule.antecedent
        chain = _flatten(a, "and")
        if chain is not None and (len(chain) > 1 and conj is not None or len(chain) == 1):
            groups["and"].append((r, [pid(p) for p in chain]))
            continue
        chain = _flatten(a, "or")
        if chain is not None and disj is not None:
            groups["or"].append((r, [pid(p) for p in chain]))
            continue
        groups["tree"].append((r, None))
    vals = [prop_value(p) for p in props]
    one, zero = len(vals), len(vals) + 1
    pv = jnp.stack([jnp.asarray(v, dtype) for v in vals] + [jnp.ones((), dtype),
                                                           jnp.zeros((), dtype)])
    order, parts = [], []
    for name, pad, fn in (("and", one, conj), ("or", zero, disj)):
        g = groups[name]
        if not g:
            continue
        width = max(len(ix) for _, ix in g)
        idx = np.full((len(g), width), pad, dtype=np.int32)
        for k, (_, ix) in enumerate(g):
            idx[k, : len(ix)] = ix
        m = pv[idx]  # (R_g, width)
        parts.append(m[:, 0] if width == 1 else _fold(fn, [m[:, c] for c in range(width)]))
        order += [r for r, _ in g]
    if groups["tree"]:
        parts.append(jnp.stack([tree_value(block.rules[r].antecedent, conj, disj)
                                for r, _ in groups["tree"]]))
        order += [r for r, _ in groups["tree"]]
    deg = jnp.concatenate(parts)
    inv = np.argsort(np.array(order))
    return deg[inv]


def _grid(op, resolution, dtype):
    lo, hi = op.range[0], op.range[1]
    dx = (hi - lo) / resolution
    return lo + (jnp.arange(resolution, dtype=dtype) + 0.5) * dx


def _aggregate_on(var: OutputVariable, op, chs, xs, env, xin, n_in):
    """Aggregated membership of the output's fuzzy set at points xs (..., m)."""
    terms = var.terms
    same_impl = len({c.implication for c in chs}) == 1
    agg = var.aggregation
    if (agg in ("Maximum", None)) and same_impl:
        # max_r T(mu_t(x), w_r) = T(mu_t(x), max_r w_r): fold the rules per output term
        impl = tnorm(chs[0].implication or "Minimum")
        allterms = np.concatenate([c.terms for c in chs])
        alldeg = jnp.concatenate([c.degree for c in chs])
        used = np.unique(allterms)
        rows = []
        for t in used:
            w = jnp.max(alldeg[np.nonzero(allterms == t)[0]])
            mu = _term_value(terms[t], op.terms[t], xs, env, n_in, xin)
            rows.append(impl(mu, w))
        return _fold(jnp.maximum, rows)
    s = snorm(agg)
    acc = jnp.zeros_like(xs)
    for c in chs:
        impl = tnorm(c.implication or "Minimum")
        for k, t in enumerate(c.terms):
            mu = _term_value(terms[t], op.terms[t], xs, env, n_in, xin)
            acc = s(acc, impl(mu, c.degree[k]))
    return acc


def _defuzzify(var: OutputVariable, op, chs, env, xin, n_in, dtype):
    """(result, valid) for one output from its activations."""
    fired_any = jnp.any(jnp.concatenate([c.fired for c in chs]))
    valid = fired_any
    name = var.defuzzifier
    lo, hi = op.range[0], op.range[1]
    if name in INTEGRAL:
        if var.aggregation is None:
            # fuzzylite cannot aggregate several activations without an S-norm
            n_fired = jnp.sum(jnp.concatenate([c.fired for c in chs]))
            valid = valid & (n_fired <= 1)
        res = var.resolution
        xs = _grid(op, res, dtype)
        mu = _aggregate_on(var, op, chs, xs, env, xin, n_in)
        finite = jnp.isfinite(lo + hi)
        if name == "Centroid":
            out = jnp.sum(mu * xs) / jnp.sum(mu)
        elif name == "Bisector":
            out = _bisector(mu, lo, hi, res)
        else:
            out = _maximum_defuzzifier(name, mu, xs, lo, hi)
        return jnp.where(finite, out, jnp.nan), valid
    if name == "ExactCentroid":
        return _exact_centroid(var, op, chs, env, xin, n_in, dtype), valid
    # weighted defuzzifiers: one (w, z) per activation
    ws, zs = [], []
    kind = var.weighted_type
    if kind == "Automatic":
        first = var.terms[chs[0].terms[0]].kind
        kind = "TakagiSugeno" if first in TSK_KINDS else "Tsukamoto"
    for c in chs:
        impl = tnorm(c.implication) if (name == "CenterAverage" and c.implication) else None
        for k, t in enumerate(c.terms):
            term, p = var.terms[t], op.terms[t]
            w = c.degree[k]
            if name == "CenterAverage":
                # Wang's centre average: height of the implied set times its centre
                h = p[-1] if _terms.KINDS[term.kind].has_height else 1.0
                z = _terms.center(term.kind, p)
                w = impl(jnp.asarray(h, dtype), w) if impl else w
            elif kind == "TakagiSugeno":
                z = _term_value(term, p, w, env, n_in, xin)
            else:
                inv = _terms.KINDS[term.kind].tsukamoto
                if inv is None:
                    raise ValueError(
                        f"output {var.name!r}: term {term.name!r} ({term.kind}) is not "
                        "monotonic; Tsukamoto needs Ramp, Sigmoid, SShape, ZShape or Concave")
                z = inv(p, w, lo, hi)
            ws.append(jnp.where(c.fired[k], w, 0.0))
            zs.append((c.fired[k], z))
    w = jnp.stack(ws)
    wz = jnp.stack([jnp.where(f, wk * z, 0.0) for wk, (f, z) in zip(ws, zs)])
    if name == "WeightedSum":
        return jnp.sum(wz), valid
    return jnp.sum(wz) / jnp.sum(w), valid


def _bisector(mu, lo, hi, res):
    dx = (hi - lo) / res

    def body(_, c):
        left, right, la, ra, xl, xr = c
        go_left = (la < ra) | (jnp.abs(la - ra) < 1e-6) | (la == ra)
        xl_new = lo + (left + 0.5) * dx
        xr_new = hi - (right + 0.5) * dx
        la = jnp.where(go_left, la + mu[jnp.clip(left, 0, res - 1)], la)
        ra = jnp.where(go_left, ra, ra + mu[jnp.clip(res - 1 - right, 0, res - 1)])
        xl = jnp.where(go_left, xl_new, xl)
        xr = jnp.where(go_left, xr, xr_new)
        left = left + go_left
        right = right + (~go_left)
        return left, right, la, ra, xl, xr

    z = jnp.zeros((), mu.dtype)
    init = (jnp.int32(0), jnp.int32(0), z, z, lo + z, hi + z)
    _, _, la, ra, xl, xr = jax.lax.fori_loop(0, res, body, init)
    return (la * xr + ra * xl) / (la + ra)


def _maximum_defuzzifier(name, mu, xs, lo, hi):
    """fuzzylite's Smallest/Largest/Mean of Maximum: a left-to-right scan with its tolerant
    comparisons (the mean is the midpoint of the first plateau of the maximum)."""
    eps = 1e-6
    z = jnp.zeros((), mu.dtype)

    def body(c, xy):
        ymax, xs_, xl_, same = c
        x, y = xy
        gt = (y > ymax) & ~(jnp.abs(y - ymax) < eps)
        eq = (y == ymax) | (jnp.abs(y - ymax) < eps)
        lt = (y < ymax) & ~eq
        if name == "SmallestOfMaximum":
            return (jnp.where(gt, y, ymax), jnp.where(gt, x, xs_), xl_, same), None
        if name == "LargestOfMaximum":
            ge = gt | eq
            return (jnp.where(ge, y, ymax), xs_, jnp.where(ge, x, xl_), same), None
        ymax2 = jnp.where(gt, y, ymax)
        xs2 = jnp.where(gt, x, xs_)
        xl2 = jnp.where(gt | (eq & same), x, xl_)
        same2 = jnp.where(gt, True, jnp.where(lt, False, same))
        return (ymax2, xs2, xl2, same2), None

    init = (z - 1.0, lo + z, hi + z, jnp.zeros((), bool))
    (ymax, xsm, xlg, _), _ = jax.lax.scan(body, init, (xs, mu))
    if name == "SmallestOfMaximum":
        return xsm
    if name == "LargestOfMaximum":
        return xlg
    return 0.5 * (xlg + xsm)


def _term_vertices(term, p):
    """x positions where a piecewise-linear term may bend or jump."""
    k = term.kind
    if k == "Discrete":
        return p[:-1][0::2]
    n = {"Triangle": 3, "Trapezoid": 4, "Rectangle": 2, "Ramp": 2}[k]
    return p[:n]


def exact_centroid_supported(var: OutputVariable, implications) -> str | None:
    """None when the exact centroid applies to this output, else the reason."""
    bad = [t.name for t in var.terms if not _terms.KINDS[t.kind].piecewise_linear]
    if bad:
        return f"terms {bad} are not piecewise linear"
    if var.aggregation not in ("Maximum", None):
        return f"aggregation {var.aggregation} is not Maximum"
    imps = set(implications)
    if not imps <= {"Minimum", "AlgebraicProduct"} or len(imps) > 1:
        return f"implication {sorted(map(str, imps))} is not one of Minimum, AlgebraicProduct"
    return None


def _exact_centroid(var: OutputVariable, op, chs, env, xin, n_in, dtype):
    """Resolution-free centroid of max_t T(mu_t(x), w_t) for piecewise-linear terms.

    Every clipped term is linear between the sorted union U of all term vertices and of
    the points where a term crosses its clipping level. On each interval of U the
    aggregate is the upper envelope of n lines, whose breakpoints are among the pairwise
    line crossings; integrating the envelope between those points with the trapezoid
    rule (and x*f with Simpson's) is exact.
    """
    lo, hi = op.range[0], op.range[1]
    impl_name = chs[0].implication or "Minimum"
    impl = tnorm(impl_name)
    allterms = np.concatenate([c.terms for c in chs])
    alldeg = jnp.concatenate([c.degree for c in chs])
    used = np.unique(allterms)
    ws = [jnp.max(alldeg[np.nonzero(allterms == t)[0]]) for t in used]

    def g(i, x):
        t = used[i]
        mu = _term_value(var.terms[t], op.terms[t], x, env, n_in, xin)
        return impl(mu, ws[i])

    cuts = [jnp.stack([lo, hi])]
    for i, t in enumerate(used):
        v = jnp.clip(_term_vertices(var.terms[t], op.terms[t]), lo, hi)
        cuts.append(v)
        if impl_name == "Minimum":
            # crossings of each segment of mu_t with the level w_t
            a, b = v[:-1], v[1:]
            mu_a = _term_value(var.terms[t], op.terms[t], a + (b - a) / 3, env, n_in, xin)
            mu_b = _term_value(var.terms[t], op.terms[t], a + 2 * (b - a) / 3, env, n_in, xin)
            slope = safe_div(mu_b - mu_a, (b - a) / 3)
            x0 = a + (b - a) / 3
            xc = x0 + safe_div(ws[i] - mu_a, slope)
            xc = jnp.where((slope != 0) & (xc > a) & (xc < b), xc, lo)
            cuts.append(xc)
    u = jnp.sort(jnp.concatenate(cuts))
    a, b = u[:-1], u[1:]
    h = b - a
    # lines of every clipped term on every interval, from two interior samples
    x1, x2 = a + h / 3, a + 2 * h / 3
    g1 = jnp.stack([g(i, x1) for i in range(len(used))])  # (n, m)
    g2 = jnp.stack([g(i, x2) for i in range(len(used))])
    slope = safe_div(g2 - g1, h / 3)
    icpt = g1 - slope * x1
    n = len(used)
    pts = [a[None], b[None]]
    for i in range(n):
        for j in range(i + 1, n):
            xc = safe_div(icpt[j] - icpt[i], slope[i] - slope[j])
            ok = (slope[i] != slope[j]) & (xc > a) & (xc < b)
            pts.append(jnp.where(ok, xc, a)[None])
    s = jnp.sort(jnp.concatenate(pts, axis=0), axis=0)  # (k, m)
    f = jnp.max(slope[:, None, :] * s[None] + icpt[:, None, :], axis=0)  # (k, m)
    f = jnp.maximum(f, 0.0)
    sa, sb, fa, fb = s[:-1], s[1:], f[:-1], f[1:]
    d = sb - sa
    area = jnp.sum(d * (fa + fb) / 2)
    moment = jnp.sum(d / 6 * (sa * (2 * fa + fb) + sb * (fa + 2 * fb)))
    return moment / area
