"""``explain``: which rules fired for one input, by how much, and the sets they built.

For one input vector the engine is evaluated once (eagerly, the same ``_engine.step`` as
inference, which records what it computed) and the result lists:

- per rule: its activation degree (``weight × antecedent``, before consequent hedges: the
  ``Rule.activation_degree`` of pyfuzzylite), whether it fired, and per output it concludes
  its share of that output: the rule's activation (after consequent hedges) divided by the
  sum of the fired activations reaching the output;
- per output: its value and, for integral defuzzifiers (Centroid, Bisector, maxima), the
  activated set of every activation on the defuzzifier's grid
  (``implication(degree, μ_term(x_i))``, ``x_i = min + (i + ½)·dx``) and their aggregate
  (the aggregation S-norm over them), the set the defuzzifier reads; for weighted
  defuzzifiers (Takagi-Sugeno, Tsukamoto, CenterAverage) the value ``z`` of each activation.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import jax.numpy as jnp
import numpy as np

from . import _engine, _terms
from ._api import Engine, _as_matrix, _check_engine
from ._norms import snorm, tnorm
from ._structure import EngineParams, cast_params


@dataclasses.dataclass(frozen=True)
class RuleActivation:
    """One rule for one input (see the module docstring).

    Attributes:
        block, index: the rule's block and its position in it.
        text: the rule as written.
        degree: ``weight × antecedent`` (NaN where an input was NaN).
        fired: whether it reached its outputs (fuzzylite: degree above 1e-6).
        shares: output name -> share of that output's fired activations (0..1).
    """

    block: int
    index: int
    text: str
    degree: float
    fired: bool
    shares: dict


@dataclasses.dataclass(frozen=True)
class OutputSets:
    """What one output was computed from.

    Attributes:
        name, value, defuzzifier: the output, its value and defuzzifier.
        rules: ((block, index), ...) the rule of each activation, in rule order.
        terms: (k,) the term each activation concludes.
        degrees: (k,) activation degrees after consequent hedges (0 where not fired).
        grid: (resolution,) the defuzzifier's grid, or None (weighted defuzzifiers).
        activated: (k, resolution) the activated sets on the grid, or None.
        aggregated: (resolution,) their aggregate, or None.
        z: (k,) the value of each activation (weighted defuzzifiers), or None.
    """

    name: str
    value: float
    defuzzifier: str | None
    rules: tuple
    terms: tuple
    degrees: np.ndarray
    grid: np.ndarray | None
    activated: np.ndarray | None
    aggregated: np.ndarray | None
    z: np.ndarray | None


@dataclasses.dataclass(frozen=True)
class Explanation:
    """What :func:`explain` returns: ``inputs``/``outputs`` (name -> value), ``rules``
    (:class:`RuleActivation` per rule, all blocks in order), ``sets`` (name ->
    :class:`OutputSets` per enabled output); :meth:`table` formats it."""

    inputs: dict
    outputs: dict
    rules: tuple
    sets: dict

    def table(self, fired_only: bool = False) -> str:
        """A plain-text table: one line per rule (block, rule, degree, fired, shares)."""
        outs = list(self.outputs)
        head = ["block", "rule", "degree", "fired"] + [f"share {o}" for o in outs] + ["text"]
        rows = []
        for r in self.rules:
            if fired_only and not r.fired:
                continue
            rows.append([str(r.block), str(r.index), f"{r.degree:.6g}",
                         "yes" if r.fired else "no"]
                        + [f"{r.shares[o]:.4f}" if o in r.shares else "-" for o in outs]
                        + [r.text])
        widths = [max(len(h), *(len(row[i]) for row in rows)) if rows else len(h)
                  for i, h in enumerate(head)]
        fmt = [h.ljust(w) if i == len(head) - 1 else h.rjust(w)
               for i, (h, w) in enumerate(zip(head, widths))]
        lines = ["  ".join(fmt).rstrip()]
        for row in rows:
            lines.append("  ".join(c.ljust(w) if i == len(row) - 1 else c.rjust(w)
                                   for i, (c, w) in enumerate(zip(row, widths))).rstrip())
        vals = ", ".join(f"{k} = {v:.6g}" for k, v in self.outputs.items())
        ins = ", ".join(f"{k} = {v:.6g}" for k, v in self.inputs.items())
        return f"inputs: {ins}\noutputs: {vals}\n" + "\n".join(lines)


def _one_row(engine: Engine, x) -> np.ndarray:
    if isinstance(x, Mapping):
        xs = _as_matrix(engine, {k: [v] for k, v in x.items()})
    else:
        xs = _as_matrix(engine, np.atleast_2d(np.asarray(x, dtype=object)
                                              if isinstance(x, list | tuple) else x))
    if xs.shape[0] != 1:
        raise ValueError(f"explain takes one input vector ({len(engine.input_names)} values "
                         f"or a mapping name -> value), got {xs.shape[0]} rows")
    return xs[0]


def explain(engine: Engine, x, params: EngineParams | None = None) -> Explanation:
    """Explains one inference of ``engine`` at ``x`` (module docstring).

    Args:
        engine: from :func:`load_fll`.
        x: (n_inputs,) values in ``engine.input_names`` order, or a mapping name -> value.
        params: parameters instead of ``engine.params``.

    Returns:
        An :class:`Explanation`; ``.table()`` formats it.

    Example:
        >>> e = explain(eng, [0.3])                                     # doctest: +SKIP
        >>> [(r.text, r.degree) for r in e.rules if r.fired]            # doctest: +SKIP
    """
    from ._api import _check_params, _default_dtype, _spec

    _check_engine(engine)
    xv = _one_row(engine, x)
    if params is not None:
        _check_params(_spec(engine.params), params, engine.name)
    S = engine.structure
    dt = _default_dtype()
    P = cast_params(params if params is not None else engine.params, dt)
    rec: dict = {}
    xj = jnp.asarray(xv, dt)
    _, y = _engine.step(S, P, _engine.init_state(S, dt), xj, record=rec)
    y = np.asarray(y, np.float64)
    rules_rec = rec.get("rules", {})
    # the activations reaching each output, mapped back to (block, rule, conclusion)
    shares: dict = {}
    sets: dict = {}
    xin = {v.name: float(xv[i]) for i, v in enumerate(S.inputs)}
    for o, var in enumerate(S.outputs):
        if not var.enabled:
            continue
        owners = [(bi, r, c) for bi, b in enumerate(S.blocks) if b.enabled and b.rules
                  for r, rule in enumerate(b.rules) for c in rule.consequents if c.var == o]
        chs = rec["chunks"][o]
        deg = np.concatenate([np.asarray(c.degree, np.float64).reshape(-1) for c in chs]) \
            if chs else np.zeros(0)
        fired = np.concatenate([np.asarray(c.fired).reshape(-1) for c in chs]) \
            if chs else np.zeros(0, bool)
        terms = np.concatenate([c.terms for c in chs]) if chs else np.zeros(0, int)
        impls = [c.implication for c in chs for _ in c.terms]
        assert len(owners) == deg.size, (len(owners), deg.size)
        d = np.where(fired, deg, 0.0)
        total = d.sum()
        for (bi, r, _), dk in zip(owners, d):
            key = (bi, r)
            shares.setdefault(key, {})
            share = dk / total if total > 0 else 0.0
            shares[key][var.name] = shares[key].get(var.name, 0.0) + share
        sets[var.name] = _output_sets(engine, P, o, var, y, owners, terms, d, impls, xj, dt)
    rules = []
    for bi, b in enumerate(S.blocks):
        for r, rule in enumerate(b.rules):
            dg, fi = rules_rec.get((bi, r), (np.nan, False))
            rules.append(RuleActivation(bi, r, rule.text, float(np.asarray(dg)),
                                        bool(np.asarray(fi)), shares.get((bi, r), {})))
    outputs = {v.name: float(y[o]) for o, v in enumerate(S.outputs)}
    return Explanation(xin, outputs, tuple(rules), sets)


def _output_sets(engine, P, o, var, y_all, owners, terms, d, impls, xj, dt) -> OutputSets:
    value = y_all[o]
    op = P.outputs[o]
    lo, hi = float(op.range[0]), float(op.range[1])
    names = tuple(var.terms[t].name for t in terms)
    rules = tuple((bi, r) for bi, r, _ in owners)
    base = {"name": var.name, "value": float(value), "defuzzifier": var.defuzzifier,
            "rules": rules, "terms": names, "degrees": d}
    integral = var.defuzzifier in _engine.INTEGRAL + ("ExactCentroid",)
    if integral and np.isfinite(lo + hi):
        res = var.resolution
        grid = lo + (np.arange(res) + 0.5) * (hi - lo) / res
        gj = jnp.asarray(grid, dt)
        act = []
        for t, dk, impl in zip(terms, d, impls):
            term = var.terms[t]
            mu = _terms.KINDS[term.kind].membership(op.terms[t], gj)
            act.append(np.asarray(tnorm(impl or "Minimum")(jnp.asarray(dk, dt), mu),
                                  np.float64))
        act = np.stack(act) if act else np.zeros((0, res))
        agg = np.zeros(res)
        s = snorm(var.aggregation) if var.aggregation else (lambda a, b: a + b)
        for a in act:
            agg = np.asarray(s(agg, a), np.float64)
        return OutputSets(**base, grid=grid, activated=act, aggregated=agg, z=None)
    if var.defuzzifier in _engine.WEIGHTED + ("CenterAverage",):
        S = engine.structure
        n_in = len(S.inputs)
        xin = [xj[i] for i in range(n_in)]
        env = {v.name: xin[i] for i, v in enumerate(S.inputs)}
        env.update({v.name: jnp.asarray(yo, dt) for v, yo in zip(S.outputs, y_all)})
        zs = []
        for t, dk in zip(terms, d):
            term, p = var.terms[t], op.terms[t]
            if var.defuzzifier == "CenterAverage":
                z = _terms.center(term.kind, p)
            elif term.kind in _engine.TSK_KINDS:
                z = _engine._term_value(term, p, jnp.asarray(dk, dt), env, n_in, xin)
            else:
                z = _terms.KINDS[term.kind].tsukamoto(p, jnp.asarray(dk, dt), lo, hi)
            zs.append(float(np.asarray(z)))
        return OutputSets(**base, grid=None, activated=None, aggregated=None,
                          z=np.asarray(zs))
    return OutputSets(**base, grid=None, activated=None, aggregated=None, z=None)
