"""Inference: one pure step function for every engine type fuzzylite knows.

``step(structure, params, state, x) -> (state, y)`` computes one inference for one
input vector ``x`` (n_inputs,) and returns the outputs ``y`` (n_outputs,). ``state``
carries the previous output values that ``lock-previous`` and chained Function terms read.
The structure is static (a Python object unrolled at trace time); ``params`` and ``x`` are
arrays, so the step is ``jit``-, ``vmap``- and ``grad``-able. Mamdani, Takagi-Sugeno,
Tsukamoto and hybrid engines are the same code: each output is defuzzified by its own
defuzzifier from the rule activations that reach it, in fuzzylite's order.

The same ``step`` also runs batch-minor: with ``x`` (n_inputs, *batch) every scalar of
the one-sample computation becomes a (*batch) array, so each intermediate is
(..., *batch) with the batch as its minor axis (term memberships (*batch), rule degrees
(n_rules, *batch), level searches (2n, *batch)). XLA's CPU backend vectorises that far
better than the (batch, small) arrays of ``vmap``; ``make_batched_inference`` runs it over
cache-sized chunks. Where an operation needs a different formulation for a batch (the
grid centroid, the level-set searches) the batch-minor form does the same arithmetic per
sample; only sums over the grid may run in another order. ``ExactCentroid`` has no
batch-minor form (``batch_minor_supported``).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import _terms
from ._norms import HEDGES, hedge_table, snorm, tnorm
from ._ops import EXACT, TOL, bound, safe_div
from ._packed import TermTable, pack_terms
from ._structure import (
    EngineParams,
    OutputVariable,
    Proposition,
    Structure,
    conclusions_by_output,
    flatten,
    uses_outputs,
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


def _apply_hedges(hedges, value, table=HEDGES):
    for h in reversed(hedges):  # fuzzylite applies the hedge closest to the term first
        value = table[h](value)
    return value


def _term_value(term, p, x, env, n_inputs, xin, sem="fuzzylite6"):
    """Membership of one term at x (inputs and Mamdani outputs) under semantics ``sem``."""
    if term.kind == "Function":
        return term.expr({**env, "x": x})
    if term.kind == "Linear":
        return _linear(p, xin, n_inputs)
    mu = _terms.membership_fn(term.kind, sem)(p, x)
    return mu if term.kind == "Constant" else jnp.where(jnp.isnan(x), jnp.nan, mu)


def _linear(p, xin, n_inputs):
    n_c = p.shape[0]
    out = 0.0
    for i in range(min(n_c, n_inputs)):
        out = out + p[i] * xin[i]
    if n_c > n_inputs:
        out = out + p[n_c - 1]
    return out


def _fold(fn, rows):
    acc = rows[0]
    for r in rows[1:]:
        acc = fn(acc, r)
    return acc


def step(structure: Structure, params: EngineParams, state: State, x, memberships=None,
         record: dict | None = None):
    """One inference. See the module docstring.

    Args:
        structure: static engine structure.
        params: the engine's parameters.
        state: previous output values (``init_state`` for a fresh engine).
        x: (n_inputs,) input values in the order of ``structure.inputs``; or
            (n_inputs, *batch) for the batch-minor form (module docstring), with
            ``state`` fresh (``init_state``) or (n_outputs, *batch).
        memberships: batch-minor form only: ``input_memberships(structure, params, x)``
            computed by the caller (so XLA materialises them outside a loop over
            chunks instead of recomputing them inside every rule); None computes them.
        record: a dict to fill (``fuzzy.explain``): ``"rules"`` {(block, rule): (degree,
            fired)} and ``"chunks"`` the activations reaching each output.

    Returns:
        ``(new_state, y)`` with ``y`` (n_outputs,), or (n_outputs, *batch).
    """
    S, P = structure, params
    n_in, n_out = len(S.inputs), len(S.outputs)
    x = jnp.asarray(x)
    dtype = x.dtype
    bshape = x.shape[1:]  # () for one sample; the trailing batch shape otherwise
    nb = len(bshape)

    def full(v):
        return jnp.full(bshape, v, dtype)
    fl8 = S.semantics == "fuzzylite8"
    hedges = hedge_table(S.hedges)
    xin = _input_values(S, P, x)
    env = {v.name: xin[i] for i, v in enumerate(S.inputs)}
    values = [jnp.broadcast_to(state.value[j], bshape) for j in range(n_out)]
    for j, v in enumerate(S.outputs):
        env[v.name] = values[j]

    cache: dict = {}
    vectors: dict = {}  # batch-minor: input -> (n_terms, *batch) memberships
    if nb or _packed_inputs(P):
        vectors = dict(input_memberships(S, P, x, xin) if memberships is None else
                       memberships)

    def term_vector(i, hedges_=()):
        """(n_terms, *batch) hedged memberships of all terms of input i, or None."""
        vec = vectors.get(i)
        return None if vec is None or not S.inputs[i].enabled else _apply_hedges(
            hedges_, vec, hedges)

    def input_mu(i, t):
        if (i, t) not in cache and i in vectors:
            cache[(i, t)] = vectors[i][t]
        if (i, t) not in cache:
            var = S.inputs[i]
            cache[(i, t)] = _term_value(var.terms[t], P.inputs[i].terms[t], xin[i], env,
                                        n_in, xin, S.semantics)
        return cache[(i, t)]

    chunks: list[list[_Chunk]] = [[] for _ in range(n_out)]

    def output_degree(o, t):
        # fuzzylite Aggregated::activationDegree(term): aggregation over the activations
        # of that term so far (sum when the output has no aggregation)
        agg = S.outputs[o].aggregation
        total = full(0.0)
        for ch in chunks[o]:
            sel = np.nonzero(ch.terms == t)[0]
            for k in sel:
                d = ch.degree[k]
                total = snorm(agg)(total, d) if agg else total + d
        return total

    def prop_value(pr: Proposition):
        if pr.hedges and pr.hedges[-1] == "any":
            return _apply_hedges(pr.hedges[:-1], full(1.0), hedges)
        var = S.outputs[pr.var] if pr.output else S.inputs[pr.var]
        if not var.enabled:
            return full(0.0)
        val = output_degree(pr.var, pr.term) if pr.output else input_mu(pr.var, pr.term)
        return _apply_hedges(pr.hedges, val, hedges)

    def tree_value(node, conj, disj):
        if isinstance(node, Proposition):
            return prop_value(node)
        a = tree_value(node.left, conj, disj)
        b = tree_value(node.right, conj, disj)
        return (conj if node.op == "and" else disj)(a, b)

    def emit(block, rule_ids, degree, fired):
        """Adds the activations of rules ``rule_ids`` (degree/fired aligned) to outputs."""
        for o, items in conclusions_by_output(S, block, rule_ids).items():
            pos = np.array([p for p, _, _ in items])
            if len(pos) == degree.shape[0] and np.all(pos == np.arange(len(pos))):
                d, f = degree, fired
            else:
                d, f = _select(degree, pos), _select(fired.astype(degree.dtype), pos) > 0
            chains = [ch for _, _, ch in items]
            if len(chains) > UNROLL_MAX and any(h for ch in chains for h in ch):
                # one hedged selection per distinct chain, in place (same values)
                by_chain: dict = {}
                for k, ch in enumerate(chains):
                    if any(ch):
                        by_chain.setdefault(ch, []).append(k)
                for ch, ks in by_chain.items():
                    ks = np.asarray(ks, np.int32)
                    v = _select(d, ks)
                    for h in ch:
                        v = _apply_hedges(h, v, hedges)
                    d = d.at[ks].set(v, mode="promise_in_bounds")
            elif any(h for ch in chains for h in ch):
                vals = []
                for k, ch in enumerate(chains):
                    v = d[k]
                    for h in ch:
                        v = _apply_hedges(h, v, hedges)
                    vals.append(v)
                d = jnp.stack(vals)
            d = jnp.where(f, d, 0.0)
            if fl8:  # pyfuzzylite 8's Activated.degree setter
                d = jnp.nan_to_num(d, nan=0.0, neginf=0.0, posinf=1.0)
            terms = np.array([c.term for _, c, _ in items])
            chunks[o].append(_Chunk(terms, d, f, block.implication))

    for bi, block in enumerate(S.blocks):
        if not block.enabled or not block.rules:
            continue
        conj = tnorm(block.conjunction) if block.conjunction else None
        disj = snorm(block.disjunction) if block.disjunction else None
        weights = P.weights[bi]
        sequential = any(uses_outputs(r.antecedent) for r in block.rules)
        if sequential:
            # chained outputs in antecedents: each rule sees the activations before it
            for r, rule in enumerate(block.rules):
                deg = weights[r] * tree_value(rule.antecedent, conj, disj)
                fired = jnp.ones_like(deg, bool) if fl8 else deg >= S.threshold
                emit(block, [r], deg[None], fired[None])
                if record is not None:
                    record.setdefault("rules", {})[(bi, r)] = (deg, fired)
            continue
        degrees = _block_degrees(block, prop_value, tree_value, conj, disj, dtype,
                                 S.inputs, bshape, term_vector)
        degrees = _lead(weights, nb) * degrees
        degrees, fired = activate(block, degrees, S.threshold, fl8)
        emit(block, list(range(len(block.rules))), degrees, fired)
        if record is not None:
            record.setdefault("rules", {}).update(
                {(bi, r): (degrees[r], fired[r]) for r in range(len(block.rules))})
    if record is not None:
        record["chunks"] = chunks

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
            out.append(jnp.broadcast_to(last, bshape))
            continue
        chs = chunks[o]
        if chs and var.defuzzifier is not None:
            result, valid = _defuzzify(var, op, chs, env, xin, n_in, dtype,
                                       S.centroid_method, bshape)
            if fl8:  # pyfuzzylite 8: a NaN value takes the previous or default value
                valid = ~jnp.isnan(result)
        else:
            result, valid = full(jnp.nan), jnp.zeros(bshape, bool)
        fallback = jnp.where(var.lock_previous & ~jnp.isnan(prev), prev, op.default)
        value = jnp.where(valid, result, fallback)
        if var.lock_range:
            value = bound(value, op.range[0], op.range[1])
        value = jnp.broadcast_to(value.astype(dtype), bshape)
        env[var.name] = value  # later Function terms see this step's value
        out.append(value)
    y = jnp.stack(out) if out else jnp.zeros((0,) + bshape, dtype)
    new_prev = jnp.stack([jnp.broadcast_to(v, bshape) for v in prev_all]) if prev_all else y
    if S.dialect < 6:
        new_prev = y
    return State(y, new_prev.astype(dtype)), y


_COMPARE = {"<": "lt", "<=": "le", "==": "eq", "!=": None, ">=": "ge", ">": "gt"}


def activate(block, degrees, threshold, fl8):
    """``(degrees, fired)`` of a block's rules (n_rules, *batch) by its activation method.

    fuzzylite 6 (C++ ``src/activation/*.cpp``) compares with its 1e-6 tolerance and a
    rule fires only with a degree above 0 (``Rule::trigger``: ``Op::isGt(degree, 0)``,
    here ``degree >= threshold``). pyfuzzylite 8 (``fuzzylite/activation.py``) compares
    exactly, and General triggers every rule, whatever its degree. Highest/Lowest take
    ties in rule order (pyfuzzylite's heap of (degree, index)).
    """
    cmp = EXACT if fl8 else TOL
    name, args = block.activation, block.activation_args
    positive = cmp.gt(degrees, 0.0)
    if name == "General":
        fired = jnp.ones_like(degrees, bool) if fl8 else degrees >= threshold
        return degrees, fired
    if name in ("First", "Last"):
        n, level = args
        ok = positive & cmp.ge(degrees, level)
        count = ok.astype(jnp.int32)
        seen = (jnp.cumsum(count, axis=0) if name == "First"
                else jnp.cumsum(count[::-1], axis=0)[::-1])
        fired = ok & (seen <= n)
    elif name in ("Highest", "Lowest"):
        (n,) = args
        key = jnp.where(positive, -degrees if name == "Highest" else degrees, jnp.inf)
        order = jnp.argsort(key, axis=0, stable=True)
        rank = jnp.argsort(order, axis=0, stable=True)
        fired = positive & (rank < n)
    elif name == "Proportional":
        total = jnp.sum(jnp.where(positive, degrees, 0.0), axis=0, keepdims=True)
        some = positive.any(axis=0, keepdims=True)
        degrees = jnp.where(positive, degrees / jnp.where(some, total, 1.0), degrees)
        fired = positive
    elif name == "Threshold":
        comparator, level = args
        op = _COMPARE[comparator]
        fired = (~cmp.eq(degrees, level)) if op is None else getattr(cmp, op)(degrees, level)
    else:
        raise ValueError(f"rule block {block.name!r}: unknown activation {name!r}")
    if not fl8:  # fuzzylite 6 triggers only rules above 0 (Rule::trigger)
        fired = fired & (degrees >= threshold)
    return degrees, fired


def large(structure: Structure) -> bool:
    """Whether a variable has more than ``UNROLL_MAX`` terms: then the entry points pack
    the term parameters (:func:`._packed.pack_params`) before their jit boundary and the
    step evaluates terms per group of one kind."""
    return any(len(v.terms) > UNROLL_MAX for v in structure.inputs + structure.outputs)


SCAN_DEFUZZIFIERS = ("Bisector", "MeanOfMaximum", "SmallestOfMaximum", "LargestOfMaximum")


def batch_minor_supported(structure: Structure) -> bool:
    """Whether the batched entry points run :func:`step` batch-minor for this structure.

    Every rule form, term and defuzzifier of ``step`` broadcasts over trailing batch
    axes except the ``ExactCentroid`` extension (its sorts of per-sample breakpoints are
    written for one sample). Bisector and the maximum defuzzifiers do broadcast, but
    their loop over the grid points runs once per chunk, slower than vmap's one loop
    over the whole batch; engines with any of these outputs are vmapped instead.
    """
    return not any(v.enabled and v.defuzzifier in ("ExactCentroid",) + SCAN_DEFUZZIFIERS
                   for v in structure.outputs)


def _input_values(S: Structure, P: EngineParams, x):
    """The input values x[i] (each of shape x.shape[1:]), bounded where locked."""
    xin = []
    for i, v in enumerate(S.inputs):
        xi = x[i]
        if v.lock_range and S.dialect >= 6:
            xi = bound(xi, P.inputs[i].range[0], P.inputs[i].range[1])
        xin.append(xi)
    return xin


def input_memberships(structure: Structure, params: EngineParams, x, xin=None) -> dict:
    """Batch-minor term memberships {input index: (n_terms, *batch)} at x (n_inputs,
    *batch) for the inputs whose terms are all of one kind in VECTOR_KINDS (the others
    are computed term by term inside :func:`step`)."""
    xin = _input_values(structure, params, x) if xin is None else xin
    out = {}
    for i, v in enumerate(structure.inputs):
        mu = _memberships(v, params.inputs[i], xin[i])
        if mu is not None:
            out[i] = mu
    return out


# kinds whose membership reads its parameters as p[j] only, elementwise: evaluated for
# all terms of a variable at once with the parameters stacked along a new axis
VECTOR_KINDS = frozenset(k for k in _terms.KINDS
                         if k not in ("Discrete", "Constant", "Linear", "Function"))


def _packed_inputs(P: EngineParams) -> bool:
    """Whether the input terms arrive packed (:mod:`._packed`: a large engine)."""
    return any(isinstance(vp.terms, TermTable) for vp in P.inputs)


def _group_memberships(kind, prm, x, sem="fuzzylite6"):
    """(n, *x.shape) memberships of n terms of one kind, parameters ``prm`` (n, k), at x;
    NaN where x is NaN (but for Constant terms), as :func:`_term_value`."""
    if kind in VECTOR_KINDS:
        p = prm.T.reshape(prm.shape[1:] + prm.shape[:1] + (1,) * x.ndim)
        mu = _terms.membership_fn(kind, sem)(p, x[None])
        mu = jnp.broadcast_to(mu, prm.shape[:1] + x.shape)
    else:
        mu = jax.vmap(lambda q: _terms.membership_fn(kind, sem)(q, x))(prm)
    return mu if kind == "Constant" else jnp.where(jnp.isnan(x)[None], jnp.nan, mu)


def _table_memberships(var, table: TermTable, x, used=None):
    """(len(used), *x.shape) memberships of the terms ``used`` (default: all, in order) of
    ``var`` from its packed parameters: one evaluation per group of terms of one kind, so
    the traced program does not grow with the number of terms. None when a term needs
    the engine's other values (Function, Linear)."""
    lay = table.layout
    if any(k in ("Function", "Linear") for k in lay.kinds):
        return None
    used = np.arange(len(lay.where)) if used is None else np.asarray(used)
    if not len(used):
        return jnp.zeros((0,) + x.shape, x.dtype)
    parts, order = [], []
    for g, (kind, members) in enumerate(zip(lay.kinds, lay.members)):
        rows = [lay.where[t][1] for t in used if lay.where[t][0] == g]
        if not rows:
            continue
        parts.append(_group_memberships(kind, table.group_rows(g, rows), x, var.semantics))
        order += [int(k) for k, t in enumerate(used) if lay.where[t][0] == g]
    mu = parts[0] if len(parts) == 1 else jnp.concatenate(parts)
    inv = np.argsort(np.asarray(order))
    return mu if np.array_equal(inv, np.arange(len(inv))) else _select(mu, inv)


def _memberships(var, vp, x):
    """(n_terms, *batch) memberships of every term of ``var`` at x (*batch) as one
    elementwise computation, when its terms are of one kind in VECTOR_KINDS with
    parameter vectors of one length, or when they come packed (any kinds but Function
    and Linear); else None. The same values as term by term: a stack of per-term results
    is a concatenation, which XLA's CPU backend does not vectorise (a branch per
    element)."""
    if isinstance(vp.terms, TermTable):
        return _table_memberships(var, vp.terms, x)
    kinds = {t.kind for t in var.terms}
    if len(kinds) != 1 or not kinds <= VECTOR_KINDS:
        return None
    if len({tuple(np.shape(p)) for p in vp.terms}) != 1 or np.ndim(vp.terms[0]) != 1:
        return None
    p = jnp.stack([jnp.asarray(q) for q in vp.terms], axis=1)  # (k, n_terms)
    p = p.reshape(p.shape + (1,) * x.ndim)
    mu = _terms.membership_fn(kinds.pop(), var.semantics)(p, x[None])
    return jnp.where(jnp.isnan(x)[None], jnp.nan, jnp.broadcast_to(mu, p.shape[1:2] + x.shape))


def _lead(a, nb):
    """``a`` (n,) as (n, 1, ..., 1) against (n, *batch) arrays with ``nb`` batch axes."""
    return a.reshape(a.shape + (1,) * nb) if nb else a


def _block_degrees(block, prop_value, tree_value, conj, disj, dtype, block_inputs,
                   bshape=(), term_vector=None):
    """Antecedent degrees (n_rules, *bshape) of a block whose rules read only inputs.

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
        chain = flatten(a, "and")
        if chain is not None and (len(chain) > 1 and conj is not None or len(chain) == 1):
            groups["and"].append((r, [pid(p) for p in chain]))
            continue
        chain = flatten(a, "or")
        if chain is not None and disj is not None:
            groups["or"].append((r, [pid(p) for p in chain]))
            continue
        groups["tree"].append((r, None))
    tree_shapes: dict = {}
    if len(groups["tree"]) > UNROLL_MAX:
        # many rules of mixed and/or: one evaluation per distinct tree shape, over the
        # propositions of all rules of that shape
        for r, _ in groups["tree"]:
            key, leaves = _tree_shape(block.rules[r].antecedent)
            tree_shapes.setdefault(key, []).append((r, [pid(p) for p in leaves]))
    plist = list(props)
    one, zero = len(plist), len(plist) + 1
    pv = _proposition_values(plist, prop_value, term_vector, dtype, bshape)
    order, parts = [], []
    for name, pad, fn in (("and", one, conj), ("or", zero, disj)):
        g = groups[name]
        if not g:
            continue
        width = max(len(ix) for _, ix in g)
        idx = np.full((len(g), width), pad, dtype=np.int32)
        for k, (_, ix) in enumerate(g):
            idx[k, : len(ix)] = ix
        cols = []
        for c in range(width):
            col = idx[:, c]
            # a column whose propositions all read one input with the same hedges is a
            # selection from that input's term memberships: often a broadcast (grids)
            key = {(plist[k].output, plist[k].var, plist[k].hedges) if k < len(plist)
                   else None for k in col}
            if len(key) == 1 and None not in key and not next(iter(key))[0] and \
                    "any" not in next(iter(key))[2]:
                _, v, hed = next(iter(key))
                vec = term_vector(v, hed) if term_vector is not None else None
                if vec is None:
                    vec = jnp.stack([jnp.broadcast_to(jnp.asarray(
                        prop_value(Proposition(False, v, t, hed)), dtype), bshape)
                        for t in range(len(block_inputs[v].terms))])
                cols.append(_select(vec, np.array([plist[k].term for k in col])))
            else:
                cols.append(_select(pv, col))
        parts.append(cols[0] if width == 1 else _fold(fn, cols))
        order += [r for r, _ in g]
    if tree_shapes:
        for items in tree_shapes.values():
            idx = np.array([ix for _, ix in items], np.int32)  # (n_shape_rules, n_leaves)
            cols = iter([_select(pv, idx[:, j]) for j in range(idx.shape[1])])
            parts.append(_tree_rows(block.rules[items[0][0]].antecedent, cols, conj, disj))
            order += [r for r, _ in items]
    elif groups["tree"]:
        parts.append(jnp.stack([tree_value(block.rules[r].antecedent, conj, disj)
                                for r, _ in groups["tree"]]))
        order += [r for r, _ in groups["tree"]]
    deg = jnp.concatenate(parts) if len(parts) > 1 else parts[0]
    inv = np.argsort(np.array(order))
    return deg if np.array_equal(inv, np.arange(len(inv))) else deg[inv]


SLICES_MAX = 64  # selections up to this size as static slices (more compile slowly)
ONEHOT_MAX = 1 << 20  # one-sample selections as a one-hot product up to n x size entries
UNROLL_MAX = 32  # terms, activations or propositions traced one by one up to this count
EXACT_MAX_TERMS = 64  # terms of an output defuzzified by ExactCentroid
TERM_BLOCK = 16  # terms (or activations) per step of the scans over large output sets


def _tree_shape(node):
    """(hashable shape of an antecedent with its propositions as blanks, propositions)."""
    if isinstance(node, Proposition):
        return "p", [node]
    ka, la = _tree_shape(node.left)
    kb, lb = _tree_shape(node.right)
    return (node.op, ka, kb), la + lb


def _tree_rows(node, cols, conj, disj):
    """An antecedent tree evaluated on columns of proposition values, in leaf order."""
    if isinstance(node, Proposition):
        return next(cols)
    a = _tree_rows(node.left, cols, conj, disj)
    b = _tree_rows(node.right, cols, conj, disj)
    return (conj if node.op == "and" else disj)(a, b)


def _proposition_values(plist, prop_value, term_vector, dtype, bshape):
    """(len(plist) + 2, *bshape): the value of every distinct proposition, then 1, then 0.

    Up to ``UNROLL_MAX`` propositions one by one; beyond, the propositions on one input
    with one hedge chain are one selection from that input's hedged term memberships,
    so the program grows with the number of (input, hedges) pairs, not of propositions.
    """
    def row(v):
        return jnp.broadcast_to(jnp.asarray(v, dtype), bshape)

    ends = [jnp.ones(bshape, dtype), jnp.zeros(bshape, dtype)]
    if len(plist) <= UNROLL_MAX:
        return jnp.stack([row(prop_value(p)) for p in plist] + ends)
    by_key: dict = {}
    single = []
    for k, pr in enumerate(plist):
        if not pr.output and pr.term >= 0 and "any" not in pr.hedges:
            by_key.setdefault((pr.var, pr.hedges), []).append(k)
        else:
            single.append(k)
    parts, order = [], []
    for (v, hed), ks in by_key.items():
        vec = term_vector(v, hed)
        if vec is None:
            single += ks
            continue
        parts.append(_select(vec.astype(dtype), np.array([plist[k].term for k in ks])))
        order += ks
    if single:
        parts.append(jnp.stack([row(prop_value(plist[k])) for k in single]))
        order += single
    parts.append(jnp.stack(ends))
    order += [len(plist), len(plist) + 1]
    pv = jnp.concatenate(parts)
    inv = np.argsort(np.asarray(order))
    return pv if np.array_equal(inv, np.arange(len(inv))) else _select(pv, inv)


def _select(vec, idx):
    """``vec[idx]`` along axis 0 for a static integer array ``idx``.

    ``vec`` is (n,) for one sample or (n, *batch) in the batch-minor form. For one
    sample a long selection is a one-hot matrix product: XLA's CPU gather is a scalar
    loop; a product with a 0/1 matrix is exact (every sum has one non-zero term) and
    vectorises. NaN entries are carried separately so a NaN proposition poisons only
    the rules that use it, as in fuzzylite. Up to ``SLICES_MAX`` entries (and in the
    batch-minor form, where every selected row is a contiguous batch vector) static row
    slices are cheapest; beyond, slices compile slowly (100 slices of a batch-minor
    vector: 5 s of compile on the 2-core CPU, against 0.7 s for a gather), so a long
    selection is one gather, as is a one-sample selection whose one-hot matrix would
    exceed ``ONEHOT_MAX`` entries.
    """
    idx = np.asarray(idx)
    n, bshape = vec.shape[0], vec.shape[1:]
    if idx.ndim == 1 and idx.size % n == 0:
        # idx == repeat(tile(arange(n), a), b): a broadcast, no data movement
        for b in range(1, idx.size // n + 1):
            if (idx.size // n) % b:
                continue
            a = idx.size // (n * b)
            pat = np.broadcast_to(np.arange(n)[None, :, None], (a, n, b)).reshape(-1)
            if np.array_equal(idx, pat):
                v = vec.reshape((1, n, 1) + bshape)
                return jnp.broadcast_to(v, (a, n, b) + bshape).reshape((-1,) + bshape)
    if idx.size <= SLICES_MAX:
        # static slices, no gather (XLA's CPU gather of a batched operand is slow)
        return jnp.stack([vec[int(k)] for k in idx.reshape(-1)]).reshape(idx.shape + bshape)
    if bshape or n * idx.size > ONEHOT_MAX:
        # large engines: one gather, so the program does not grow with the selection
        out = vec.at[jnp.asarray(idx.reshape(-1), np.int32)].get(mode="promise_in_bounds")
        return out.reshape(idx.shape + bshape)
    onehot = np.zeros((vec.shape[0], idx.size), np.float32)
    onehot[idx.reshape(-1), np.arange(idx.size)] = 1.0
    oh = jnp.asarray(onehot, vec.dtype)
    bad = jnp.isnan(vec)
    clean = jnp.where(bad, 0.0, vec)
    out = jnp.dot(clean, oh, precision=jax.lax.Precision.HIGHEST)
    hit = jnp.dot(bad.astype(vec.dtype), oh) > 0
    return jnp.where(hit, jnp.nan, out).reshape(idx.shape)


def _term_max(terms, degree):
    """(len(used), *batch) max activation degree per used term; ``used`` the sorted term
    ids. ``degree`` is (k,) or (k, *batch) with ``terms`` (k,) static."""
    used = np.unique(terms)
    if np.array_equal(terms, used):
        return used, degree
    if len(terms) > UNROLL_MAX:
        # large engines: one segment maximum (exact, as the folds below)
        seg = jnp.asarray(np.searchsorted(used, terms), np.int32)
        w = jax.ops.segment_max(degree, seg, num_segments=len(used))
        return used, (w if len(used) == 1 else jnp.maximum(w, 0.0))
    if degree.ndim == 1:
        mask = terms[None, :] == used[:, None]  # (n_used, k) static
        return used, jnp.max(jnp.where(mask, degree[None, :], 0.0), axis=1)
    # batch-minor: a fold of maxima over each term's rows (the same values: max is exact;
    # the masked form above also takes the 0.0 of the rows of other terms when any)
    rows = []
    for t in used:
        sel = np.nonzero(terms == t)[0]
        acc = _fold(jnp.maximum, [degree[int(k)] for k in sel])
        rows.append(acc if len(sel) == len(terms) else jnp.maximum(acc, 0.0))
    return used, jnp.stack(rows)


def _grid(op, resolution, dtype):
    lo, hi = op.range[0], op.range[1]
    dx = (hi - lo) / resolution
    return lo + (jnp.arange(resolution, dtype=dtype) + 0.5) * dx


def _on_grid(env, xin, nb):
    """``env`` and ``xin`` shaped (1, *batch) to meet a grid (m, 1, ..., 1)."""
    if not nb:
        return env, xin
    return ({k: v[None] for k, v in env.items()}, [v[None] for v in xin])


def _scanned(var: OutputVariable, op, chs) -> bool:
    """Whether the output's set is aggregated by scans over blocks of terms (or
    activations): more than ``UNROLL_MAX`` of them, and terms that depend on x alone
    (not Function, Linear, Constant)."""
    allterms = np.concatenate([c.terms for c in chs])
    if len(allterms) <= UNROLL_MAX:
        return False
    return all(var.terms[t].kind not in TSK_KINDS for t in np.unique(allterms))


def _output_table(var: OutputVariable, op, used, xs):
    """(len(used), m) memberships of the output terms ``used`` at the points xs (m,)."""
    if len(used) > UNROLL_MAX:
        tab = _table_memberships(var, pack_terms(var, op.terms), xs, used)
        if tab is not None:
            return tab
    return jnp.stack([_term_value(var.terms[t], op.terms[t], xs, {}, 0, [], var.semantics)
                      for t in used])


def _blocks_of(a, fill=0.0):
    """``a`` (n, ...) zero-padded to whole blocks: (n_blocks, TERM_BLOCK, ...)."""
    n = a.shape[0]
    nblk = -(-n // TERM_BLOCK)
    pad = nblk * TERM_BLOCK - n
    if pad:
        a = jnp.concatenate([a, jnp.full((pad,) + a.shape[1:], fill, a.dtype)])
    return a.reshape((nblk, TERM_BLOCK) + a.shape[1:])


def _max_implied(impl, tab, w, nb):
    """max_j impl(tab[j], w[j]) for tab (n, m) and w (n, *batch): (m, *batch).

    A scan over blocks of ``TERM_BLOCK`` terms (padding rows imply 0, which the maximum
    of non-negative values ignores), so the program does not grow with n.
    """
    m = tab.shape[1]
    col = (TERM_BLOCK, m) + (1,) * nb

    def body(acc, tw):
        t, ww = tw
        v = impl(t.reshape(col), ww[:, None])
        return jnp.maximum(acc, jnp.max(v, axis=0)), None

    acc = jnp.zeros((m,) + w.shape[1:], jnp.result_type(tab, w))
    acc, _ = jax.lax.scan(body, acc, (_blocks_of(tab), _blocks_of(w)))
    return acc


def _aggregate_scanned(var: OutputVariable, op, chs, xs, nb):
    """The aggregated set of :func:`_aggregate_on` at xs (m,) for many terms/activations
    (:func:`_scanned`): (m, *batch)."""
    if var.aggregation in ("Maximum", None) and len({c.implication for c in chs}) == 1:
        impl = tnorm(chs[0].implication or "Minimum")
        used, wmax = _term_max(np.concatenate([c.terms for c in chs]),
                               jnp.concatenate([c.degree for c in chs]))
        return _max_implied(impl, _output_table(var, op, used, xs), wmax, nb)
    # any other S-norm: a sequential fold over the activations in rule order
    s = snorm(var.aggregation)
    m = xs.shape[0]
    dtype = jnp.result_type(xs, *[c.degree for c in chs])
    acc = jnp.zeros((m,) + chs[0].degree.shape[1:], dtype)
    for c in chs:
        impl = tnorm(c.implication or "Minimum")
        used = np.unique(c.terms)
        tab = _output_table(var, op, used, xs)
        rows = _blocks_of(jnp.asarray(np.searchsorted(used, c.terms), np.int32), 0)
        col = (m,) + (1,) * nb

        def body(a, rd, tab=tab, impl=impl):
            r, d = rd
            t = tab.at[r].get(mode="promise_in_bounds")  # (TERM_BLOCK, m)
            for j in range(TERM_BLOCK):  # padding degrees are 0: s(a, T(mu, 0)) = a
                a = s(a, impl(t[j].reshape(col), d[j][None]))
            return a, None

        acc, _ = jax.lax.scan(body, acc, (rows, _blocks_of(c.degree)))
    return acc


def _aggregate_on(var: OutputVariable, op, chs, xs, env, xin, n_in, nb=0):
    """Aggregated membership of the output's fuzzy set at points xs (m,), or (m, *batch)
    when the degrees carry ``nb`` trailing batch axes."""
    terms = var.terms
    same_impl = len({c.implication for c in chs}) == 1
    agg = var.aggregation
    if _scanned(var, op, chs):
        return _aggregate_scanned(var, op, chs, xs, nb)
    if nb:
        xs = xs.reshape(xs.shape + (1,) * nb)
        env, xin = _on_grid(env, xin, nb)
    if (agg in ("Maximum", None)) and same_impl:
        # max_r T(mu_t(x), w_r) = T(mu_t(x), max_r w_r): fold the rules per output term
        impl = tnorm(chs[0].implication or "Minimum")
        allterms = np.concatenate([c.terms for c in chs])
        alldeg = jnp.concatenate([c.degree for c in chs])
        used, wmax = _term_max(allterms, alldeg)
        rows = []
        for k, t in enumerate(used):
            mu = _term_value(terms[t], op.terms[t], xs, env, n_in, xin, var.semantics)
            rows.append(impl(mu, wmax[k][None] if nb else wmax[k]))
        return _fold(jnp.maximum, rows)
    s = snorm(agg)
    acc = jnp.zeros_like(xs)
    for c in chs:
        impl = tnorm(c.implication or "Minimum")
        for k, t in enumerate(c.terms):
            mu = _term_value(terms[t], op.terms[t], xs, env, n_in, xin, var.semantics)
            acc = s(acc, impl(mu, c.degree[k][None] if nb else c.degree[k]))
    return acc


def _defuzzify(var: OutputVariable, op, chs, env, xin, n_in, dtype, method="grid",
               bshape=()):
    """(result, valid) for one output from its activations (each of shape ``bshape``)."""
    nb = len(bshape)
    fired_any = jnp.any(jnp.concatenate([c.fired for c in chs]), axis=0)
    valid = fired_any
    name = var.defuzzifier
    lo, hi = op.range[0], op.range[1]
    if name in INTEGRAL:
        if var.aggregation is None:
            # fuzzylite cannot aggregate several activations without an S-norm
            n_fired = jnp.sum(jnp.concatenate([c.fired for c in chs]), axis=0)
            valid = valid & (n_fired <= 1)
        res = var.resolution
        xs = _grid(op, res, dtype)
        finite = jnp.isfinite(lo + hi)
        if name == "Centroid" and method == "levels" and _level_path_ok(var, chs):
            return jnp.where(finite, _centroid_by_levels(var, op, chs, xs), jnp.nan), valid
        if nb and name == "Centroid" and _tabulated(var, chs):
            return jnp.where(finite, _centroid_blocked(var, op, chs, xs, nb), jnp.nan), valid
        mu = _aggregate_on(var, op, chs, xs, env, xin, n_in, nb)
        mu = jnp.broadcast_to(mu, (res,) + bshape)
        if name == "Centroid":
            xg = xs.reshape((res,) + (1,) * nb)
            out = jnp.sum(mu * xg, axis=0) / jnp.sum(mu, axis=0)
        elif var.semantics == "fuzzylite8":
            out = _integral8(name, mu, xs.reshape((res,) + (1,) * nb))
        elif name == "Bisector":
            out = _bisector(mu, lo, hi, res)
        else:
            out = _maximum_defuzzifier(name, mu, xs, lo, hi)
        return jnp.where(finite, out, jnp.nan), valid
    if name == "ExactCentroid":
        if nb:
            # batch_minor_supported() sends ExactCentroid engines to the vmapped path
            raise ValueError("defuzzifier ExactCentroid: expected a per-sample call (its "
                             "sorts have no batch-minor form; use make_inference + vmap)")
        return _exact_centroid(var, op, chs, env, xin, n_in, dtype), valid
    # weighted defuzzifiers: one (w, z) per activation
    ws, zs = [], []
    kind = var.weighted_type
    if kind == "Automatic":
        first = var.terms[chs[0].terms[0]].kind
        kind = "TakagiSugeno" if first in TSK_KINDS else "Tsukamoto"
    fl8 = var.semantics == "fuzzylite8" and name in WEIGHTED
    if fl8:
        chs = [_grouped(var, chs)]
    if _weighted_by_group(var, op, chs):
        w, wz = _weighted_rows(var, op, chs, name, kind, env, xin, n_in, lo, hi, nb)
        return _weighted_result(name, w, wz, fl8), valid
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
                z = _term_value(term, p, w, env, n_in, xin, var.semantics)
            else:
                inv = _terms.tsukamoto_fn(term.kind, var.semantics)
                if inv is None:
                    raise ValueError(
                        f"output {var.name!r}: term {term.name!r} ({term.kind}) is not "
                        f"monotonic; Tsukamoto needs one of {list(_terms.TSUKAMOTO_KINDS)}")
                z = inv(p, w, lo, hi)
            ws.append(jnp.where(c.fired[k], w, 0.0))
            zs.append((c.fired[k], z))
    w = jnp.stack([jnp.broadcast_to(wk, bshape) for wk in ws])
    wz = jnp.stack([jnp.broadcast_to(jnp.where(f, wk * z, 0.0), bshape)
                    for wk, (f, z) in zip(ws, zs)])
    return _weighted_result(name, w, wz, fl8), valid


def _weighted_result(name, w, wz, fl8):
    """Weighted average or sum of the rows (n, *batch); pyfuzzylite 8's WeightedSum is
    (sum w z / sum w) * sum w (NaN when every weight is 0)."""
    num, den = jnp.sum(wz, axis=0), jnp.sum(w, axis=0)
    if name == "WeightedSum":
        return num / den * den if fl8 else num
    return num / den


def _grouped(var: OutputVariable, chs) -> _Chunk:
    """pyfuzzylite 8's ``Aggregated.grouped_terms``: one activation per term, in order of
    first appearance, its degree the aggregation S-norm (UnboundedSum when none) of the
    degrees of that term's activations in rule order."""
    terms = np.concatenate([c.terms for c in chs])
    degree = jnp.concatenate([c.degree for c in chs])
    _, first = np.unique(terms, return_index=True)
    used = terms[np.sort(first)]
    agg = var.aggregation or "UnboundedSum"
    if agg == "UnboundedSum" and len(terms) > UNROLL_MAX:
        seg = jnp.asarray(np.searchsorted(np.sort(used), terms), np.int32)
        total = jax.ops.segment_sum(degree, seg, num_segments=len(used))
        rows = _select(total, np.searchsorted(np.sort(used), used))
    else:
        s = snorm(agg)
        rows = []
        for t in used:
            sel = np.nonzero(terms == t)[0]
            rows.append(_fold(s, [degree[int(k)] for k in sel]))
        rows = jnp.stack(rows)
    impl = {c.implication for c in chs}
    return _Chunk(used, rows, jnp.ones(rows.shape, bool), impl.pop() if len(impl) == 1 else
                  chs[0].implication)


def _integral8(name, mu, xg):
    """pyfuzzylite 8's Bisector and maxima defuzzifiers (``fuzzylite/defuzzifier.py``) of
    ``mu`` (res, *batch) on the grid ``xg`` (res, 1, ...): the bisector is the mean of the
    points whose cumulative area is nearest half the total; the maxima are the points
    where mu is exactly its maximum and above 0 (their min, max or mean). NaN when there
    is none (all-NaN or all-zero sets)."""
    xs = jnp.broadcast_to(xg, mu.shape)
    if name == "Bisector":
        area = jnp.cumsum(jnp.where(jnp.isnan(mu), 0.0, mu), axis=0)
        area = jnp.abs(area / area[-1:] - 0.5)
        hit = area == jnp.min(area, axis=0, keepdims=True)
    else:
        hit = (mu > 0) & (mu == jnp.max(mu, axis=0, keepdims=True))
    n = jnp.sum(hit, axis=0)
    if name == "SmallestOfMaximum":
        out = jnp.min(jnp.where(hit, xs, jnp.inf), axis=0)
    elif name == "LargestOfMaximum":
        out = jnp.max(jnp.where(hit, xs, -jnp.inf), axis=0)
    else:
        out = jnp.sum(jnp.where(hit, xs, 0.0), axis=0) / jnp.where(n > 0, n, 1)
    return jnp.where(n > 0, out, jnp.nan)


def _weighted_by_group(var: OutputVariable, op, chs) -> bool:
    """Whether the weighted defuzzifier runs per group of terms (:func:`_weighted_rows`):
    more than ``UNROLL_MAX`` activations and no Function term."""
    allterms = np.concatenate([c.terms for c in chs])
    return (len(allterms) > UNROLL_MAX and
            all(var.terms[t].kind != "Function" for t in np.unique(allterms)))


def _weighted_rows(var: OutputVariable, op, chs, name, kind, env, xin, n_in, lo, hi, nb):
    """(w, w·z), each (n_activations, *batch) in activation order, for the weighted
    defuzzifiers: the per-activation loop of :func:`_defuzzify` evaluated once per group
    of terms of one kind (:mod:`._packed`), with the same values."""
    table = pack_terms(var, op.terms)  # a no-op for packed params
    lay = table.layout
    ws, wzs = [], []
    for c in chs:
        impl = tnorm(c.implication) if (name == "CenterAverage" and c.implication) else None
        fired = c.fired.astype(c.degree.dtype)
        parts_w, parts_wz, order = [], [], []
        for g, gkind in enumerate(lay.kinds):
            ks = [j for j, t in enumerate(c.terms) if lay.where[t][0] == g]
            if not ks:
                continue
            prm = table.group_rows(g, [lay.where[c.terms[j]][1] for j in ks])  # (n, k)
            d = _select(c.degree, np.array(ks))
            f = _select(fired, np.array(ks)) > 0
            rep = var.terms[c.terms[ks[0]]]
            if name == "CenterAverage":
                h = prm[:, -1] if _terms.KINDS[gkind].has_height else jnp.ones(len(ks),
                                                                                  d.dtype)
                z = _lead(jax.vmap(lambda q, k=gkind: _terms.center(k, q))(prm), nb)
                w = impl(_lead(h.astype(d.dtype), nb), d) if impl else d
            elif kind == "TakagiSugeno":
                z = jax.vmap(lambda q, x, t=rep: _term_value(t, q, x, env, n_in, xin,
                                                             var.semantics))(prm, d)
                w = d
            else:
                inv = _terms.tsukamoto_fn(gkind, var.semantics)
                if inv is None:
                    raise ValueError(
                        f"output {var.name!r}: term {rep.name!r} ({gkind}) is not "
                        f"monotonic; Tsukamoto needs one of {list(_terms.TSUKAMOTO_KINDS)}")
                z = jax.vmap(lambda q, x, inv=inv: inv(q, x, lo, hi))(prm, d)
                w = d
            w = jnp.broadcast_to(w, d.shape)
            parts_w.append(jnp.where(f, w, 0.0))
            parts_wz.append(jnp.where(f, w * z, 0.0))
            order += ks
        inv_order = np.argsort(np.asarray(order))
        for parts, out in ((parts_w, ws), (parts_wz, wzs)):
            a = jnp.concatenate(parts) if len(parts) > 1 else parts[0]
            out.append(a if np.array_equal(inv_order, np.arange(len(order))) else
                       _select(a, inv_order))
    return jnp.concatenate(ws), jnp.concatenate(wzs)


MAX_LEVEL_TERMS = 8
GRID_BLOCK = 100  # grid points per step of the batch-minor grid centroid
PIVOTS = 16  # first level-search steps done as one comparison with P pivots


def _tabulated(var: OutputVariable, chs) -> bool:
    """Whether the aggregate is max_t T(mu_t(x), w_t) with input-independent terms."""
    return (var.aggregation in ("Maximum", None) and len({c.implication for c in chs}) == 1
            and all(var.terms[t].kind not in TSK_KINDS
                    for t in np.unique(np.concatenate([c.terms for c in chs]))))


def _centroid_blocked(var: OutputVariable, op, chs, xs, nb):
    """fuzzylite's grid Centroid for degrees with ``nb`` trailing batch axes.

    The same terms as ``_aggregate_on`` (fold of the rules per output term), with the
    term memberships tabulated once on the grid (independent of the inputs) and the
    grid summed in blocks of ``GRID_BLOCK`` points: a loop keeps XLA from fusing the
    per-term degrees into every grid point (which recomputes the rule folds
    resolution times) and keeps each block's (block, batch) aggregate in cache. The
    sum is the same, in another order.
    """
    impl = tnorm(chs[0].implication or "Minimum")
    used, w = _term_max(np.concatenate([c.terms for c in chs]),
                        jnp.concatenate([c.degree for c in chs]))
    res, n = xs.shape[0], len(used)
    tab = _output_table(var, op, used, xs)
    # at least two blocks: XLA inlines a one-trip loop, and the fusion would come back
    nblk = max(2, -(-res // GRID_BLOCK)) if res > 1 else 1
    g = -(-res // nblk)
    pad = nblk * g - res
    if pad:
        tab = jnp.concatenate([tab, jnp.zeros((n, pad), tab.dtype)], axis=1)
        xs = jnp.concatenate([xs, jnp.zeros((pad,), xs.dtype)])
    ok = jnp.asarray(np.arange(nblk * g) < res)
    col = (g,) + (1,) * nb
    on_cpu = jax.default_backend() == "cpu"

    def body(k, carry):
        num, den = carry
        t = jax.lax.dynamic_slice_in_dim(tab, k * g, g, axis=1)
        x = jax.lax.dynamic_slice_in_dim(xs, k * g, g).reshape(col)
        if n > UNROLL_MAX:
            agg = _max_implied(impl, t, w, nb)
        else:
            agg = _fold(jnp.maximum, [impl(t[j].reshape(col), w[j][None]) for j in range(n)])
        if pad:
            agg = jnp.where(jax.lax.dynamic_slice_in_dim(ok, k * g, g).reshape(col), agg, 0.0)
        if not on_cpu:
            # a reduction fusion: the block's aggregate never goes to memory (as the
            # product's operand it did: the H100/H200 sweep was bandwidth-bound)
            return num + jnp.sum(agg * x, axis=0), den + jnp.sum(agg, axis=0)
        # on CPU both sums over the block's points as one (2, g) x (g, *batch) product
        xo = jnp.stack([x.reshape(g), jnp.ones((g,), x.dtype)])
        nd = jnp.tensordot(xo, agg, axes=1, precision=jax.lax.Precision.HIGHEST)
        return num + nd[0], den + nd[1]

    zero = jnp.zeros(w.shape[1:], w.dtype)
    num, den = jax.lax.fori_loop(0, nblk, body, (zero, zero))
    return num / den


def _level_path_ok(var: OutputVariable, chs) -> bool:
    if var.aggregation not in ("Maximum", None):
        return False
    if {c.implication or "Minimum" for c in chs} != {"Minimum"}:
        return False
    used = np.unique(np.concatenate([c.terms for c in chs]))
    return len(used) <= MAX_LEVEL_TERMS and all(
        var.terms[t].kind not in TSK_KINDS for t in used)


def _centroid_by_levels(var: OutputVariable, op, chs, xs):
    """fuzzylite's midpoint-rule centroid of max_t min(mu_t(x_i), w_t), by level sets.

    min(m, w) is the integral over levels s in [0, w] of [m >= s], so with the degrees
    sorted w_(1) >= ... >= w_(n) >= w_(n+1) = 0 and A_k the k terms of largest degree,

        sum_i x_i agg_i = sum_k H_{A_k}(w_(k)) - H_{A_k}(w_(k+1)),
        H_A(s) = sum_i x_i min(M_A,i, s),   M_A,i = max_{t in A} mu_t(x_i).

    H_A is tabulated once per parameter set for every subset A of the output's terms
    (sorted M_A and prefix sums; 2^n x resolution values, independent of the inputs), so
    each inference costs O(n log resolution) instead of O(n x resolution). The sum is
    the grid sum of fuzzylite's Centroid, only in another order.
    """
    allterms = np.concatenate([c.terms for c in chs])
    alldeg = jnp.concatenate([c.degree for c in chs])
    used, w = _term_max(allterms, alldeg)
    n, res = len(used), xs.shape[0]
    # tables (independent of the inputs; vmap keeps them unbatched)
    mu = jnp.stack([_terms.membership_fn(var.terms[t].kind, var.semantics)(op.terms[t], xs)
                    for t in used])
    subsets = np.array([[(a >> k) & 1 for k in range(n)] for a in range(2 ** n)], bool)
    m_a = jnp.max(jnp.where(subsets[:, :, None], mu[None], 0.0), axis=1)  # (2^n, res)
    order = jnp.argsort(m_a, axis=1)
    m_sorted = jnp.take_along_axis(m_a, order, axis=1)
    x_sorted = xs[order]
    zero = jnp.zeros((2 ** n, 1), xs.dtype)
    pre_xm = jnp.concatenate([zero, jnp.cumsum(x_sorted * m_sorted, axis=1)], axis=1)
    pre_m = jnp.concatenate([zero, jnp.cumsum(m_sorted, axis=1)], axis=1)
    suf_x = jnp.concatenate([jnp.cumsum(x_sorted[:, ::-1], axis=1)[:, ::-1], zero], axis=1)
    # rows padded with +inf to a power of two for a branch-free binary search
    width = 1 << int(np.ceil(np.log2(res + 1)))
    pad = jnp.full((2 ** n, width - res), jnp.inf, xs.dtype)
    flat_m = jnp.concatenate([m_sorted, pad], axis=1).reshape(-1)
    flat_pxm, flat_pm, flat_sx = pre_xm.reshape(-1), pre_m.reshape(-1), suf_x.reshape(-1)
    # per inference, written on scalars (under vmap each is a contiguous batch vector,
    # which XLA's CPU backend vectorises far better than (batch, n) arrays):
    # rank the degrees (descending, ties by index) without a sort
    if w.ndim > 1:
        return _levels_batched(w, n, res, width, flat_m, flat_pxm, flat_pm, flat_sx)
    wl = [w[t] for t in range(n)]
    rank = []
    for t in range(n):
        r = jnp.zeros((), jnp.int32)
        for u in range(n):
            if u != t:
                r = r + ((wl[u] >= wl[t]) if u < t else (wl[u] > wl[t])).astype(jnp.int32)
        rank.append(r)
    ws, masks = [], []
    for k in range(n):
        ws.append(_fold(jnp.add, [jnp.where(rank[t] == k, wl[t], 0.0) for t in range(n)]))
        masks.append(_fold(jnp.add, [jnp.where(rank[t] <= k, 1 << t, 0) for t in range(n)]))
    steps = int(np.ceil(np.log2(res + 1)))

    def h(mask, lev):  # H_A(lev) and sum_i min(M_A,i, lev) for A = mask
        lo_, hi_ = jnp.zeros((), jnp.int32), jnp.full((), res, jnp.int32)
        base = mask * width
        for _ in range(steps):  # lower bound: lo_ = #(m_A < lev)
            mid = (lo_ + hi_) // 2
            go = (flat_m[base + mid] < lev) & (mid < hi_)
            lo_ = jnp.where(go, mid + 1, lo_)
            hi_ = jnp.where(go, hi_, mid)
        j = mask * (res + 1) + lo_
        return flat_pxm[j] + lev * flat_sx[j], flat_pm[j] + lev * (res - lo_)

    num, den = 0.0, 0.0
    for k in range(n):
        nxt = ws[k + 1] if k + 1 < n else jnp.zeros((), ws[0].dtype)
        n_hi, d_hi = h(masks[k], ws[k])
        n_lo, d_lo = h(masks[k], nxt)
        num = num + (n_hi - n_lo)
        den = den + (d_hi - d_lo)
    return num / den


def _levels_batched(w, n, res, width, flat_m, flat_pxm, flat_pm, flat_sx):
    """The per-inference part of ``_centroid_by_levels`` for degrees w (n, *batch).

    The same values as the one-sample form, from stacked arrays so that each step is one
    kernel for a whole chunk: the ranks from one (n, n, *batch) comparison, then the 2n
    searches of every sample together on (2n, *batch) arrays. Each search finds the same
    lower bound #(m_A < lev) in the sorted, +inf-padded row as the bisection: the first
    log2(PIVOTS) steps at once, as the count of the row's PIVOTS - 1 pivots (every
    width/PIVOTS-th value) below lev, from one row gather; then the branch-free
    power-of-two search, one gather per step; then one row gather of the three
    interleaved prefix tables. Sums over k run in the one-sample order.
    """
    nb = w.ndim - 1
    idx = np.arange(n)
    lower = (idx[:, None] < idx[None, :]).reshape((n, n) + (1,) * nb)  # [u, t]: u < t
    wu, wt = w[:, None], w[None, :]
    beats = jnp.where(lower, wu >= wt, wu > wt)  # u beats t (never itself: w > w is False)
    rank = jnp.sum(beats, axis=0, dtype=jnp.int32)  # (n, *batch): descending, ties by index
    ks = idx.reshape((n, 1) + (1,) * nb)
    ws_ = jnp.sum(jnp.where(rank[None] == ks, w[None], 0.0), axis=1)  # (n, *batch) sorted
    bits = (1 << idx).reshape((1, n) + (1,) * nb)
    masks_ = jnp.sum(jnp.where(rank[None] <= ks, bits, 0), axis=1, dtype=jnp.int32)
    # the 2n searches: levels w_(k) then w_(k+1) (w_(n+1) = 0), each for A_k
    lev = jnp.concatenate([ws_, ws_[1:], jnp.zeros((1,) + ws_.shape[1:], ws_.dtype)])
    mask = jnp.concatenate([masks_, masks_])
    # lower bound lo_ = #(m_A < lev): pivots first (one row gather of P values instead
    # of log2(P) dependent gathers), then power-of-two steps in the pivots' segment
    base = mask * width
    p_ = min(PIVOTS, width)
    stride = width // p_
    rows_m = flat_m.reshape(-1, width)
    piv = jnp.concatenate([rows_m[:, stride - 1::stride][:, : p_ - 1],
                           jnp.full((rows_m.shape[0], 1), jnp.inf, rows_m.dtype)], axis=1)
    prow = piv.at[mask].get(mode="promise_in_bounds")  # (2n, *batch, P)
    lo_ = stride * jnp.sum(prow < lev[..., None], axis=-1, dtype=jnp.int32)
    half = stride // 2
    while half:
        lo_ = lo_ + jnp.where(_take(flat_m, base + lo_ + (half - 1)) < lev, half, 0)
        half //= 2
    j = mask * (res + 1) + lo_
    # one row gather of the three prefix tables, interleaved (same values)
    packed = jnp.stack([flat_pxm, flat_sx, flat_pm], axis=1)  # (2^n (res + 1), 3)
    rows = packed.at[j].get(mode="promise_in_bounds")  # (2n, *batch, 3)
    nums = rows[..., 0] + lev * rows[..., 1]
    dens = rows[..., 2] + lev * (res - lo_)
    num, den = 0.0, 0.0
    for k in range(n):
        num = num + (nums[k] - nums[n + k])
        den = den + (dens[k] - dens[n + k])
    return num / den


def _take(table, idx):
    """``table[idx]`` for a 1-D table and in-bounds integer indices of any shape."""
    return table.at[idx].get(mode="promise_in_bounds")


def _pick(mu, i):
    """``mu[i]`` along axis 0; ``i`` an index of shape ``mu.shape[1:]`` (one per sample)."""
    if mu.ndim == 1:
        return mu[i]
    return jnp.take_along_axis(mu, i[None], axis=0)[0]


def _bisector(mu, lo, hi, res):
    """fuzzylite's Bisector of ``mu`` (res,) or (res, *batch)."""
    dx = (hi - lo) / res
    bshape = mu.shape[1:]

    def body(_, c):
        left, right, la, ra, xl, xr = c
        go_left = (la < ra) | (jnp.abs(la - ra) < 1e-6) | (la == ra)
        xl_new = lo + (left + 0.5) * dx
        xr_new = hi - (right + 0.5) * dx
        la = jnp.where(go_left, la + _pick(mu, jnp.clip(left, 0, res - 1)), la)
        ra = jnp.where(go_left, ra, ra + _pick(mu, jnp.clip(res - 1 - right, 0, res - 1)))
        xl = jnp.where(go_left, xl_new, xl)
        xr = jnp.where(go_left, xr, xr_new)
        left = left + go_left
        right = right + (~go_left)
        return left, right, la, ra, xl, xr

    z = jnp.zeros(bshape, mu.dtype)
    i0 = jnp.zeros(bshape, jnp.int32)
    init = (i0, i0, z, z, lo + z, hi + z)
    _, _, la, ra, xl, xr = jax.lax.fori_loop(0, res, body, init)
    return (la * xr + ra * xl) / (la + ra)


def _maximum_defuzzifier(name, mu, xs, lo, hi):
    """fuzzylite's Smallest/Largest/Mean of Maximum: a left-to-right scan with its tolerant
    comparisons (the mean is the midpoint of the first plateau of the maximum)."""
    eps = 1e-6
    z = jnp.zeros(mu.shape[1:], mu.dtype)  # mu (res,) or (res, *batch)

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

    init = (z - 1.0, lo + z, hi + z, jnp.zeros(z.shape, bool))
    (_ymax, xsm, xlg, _), _ = jax.lax.scan(body, init, (xs, mu))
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
    if len(var.terms) > EXACT_MAX_TERMS:
        return (f"it has {len(var.terms)} terms; the exact centroid intersects every pair "
                f"of terms, so it takes at most {EXACT_MAX_TERMS}")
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
    used, wmax = _term_max(np.concatenate([c.terms for c in chs]),
                           jnp.concatenate([c.degree for c in chs]))
    ws = [wmax[k] for k in range(len(used))]

    def g(i, x):
        t = used[i]
        mu = _term_value(var.terms[t], op.terms[t], x, env, n_in, xin, var.semantics)
        return impl(mu, ws[i])

    cuts = [jnp.stack([lo, hi])]
    for i, t in enumerate(used):
        v = jnp.clip(_term_vertices(var.terms[t], op.terms[t]), lo, hi)
        cuts.append(v)
        if impl_name == "Minimum":
            # crossings of each segment of mu_t with the level w_t
            a, b = v[:-1], v[1:]
            mu_a = _term_value(var.terms[t], op.terms[t], a + (b - a) / 3, env, n_in, xin,
                               var.semantics)
            mu_b = _term_value(var.terms[t], op.terms[t], a + 2 * (b - a) / 3, env, n_in, xin,
                               var.semantics)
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
    slope = safe_div(g2 - g1, (h / 3)[None, :])
    icpt = g1 - slope * x1[None, :]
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
