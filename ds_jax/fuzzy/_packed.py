"""Term parameters packed into one array per (variable, kind, parameter count).

``EngineParams`` keeps one parameter vector per term: the natural pytree to read, write,
sweep and differentiate. But a jitted program takes every leaf as its own argument, and
XLA's compile time grows steeply with the argument count (measured on the 2-core CPU:
10,000 leaves stacked in a jitted function, 69 s of compile; 1,000 leaves, 1.1 s). The
entry points of ``_api`` therefore pack the terms of each variable *before* the jit
boundary: :func:`pack_params` returns the same ``EngineParams`` whose ``terms`` fields
are :class:`TermTable` pytrees, one ``(n_group, k)`` array per group of terms that share
a kind and a parameter count. Inside the traced step, ``table[t]`` is a row of a group
(one slice), and ``table.group_rows(g)`` the whole group, so term memberships are
evaluated per group, with a cost independent of the number of terms.

Packing concrete parameters runs on the host with numpy (no compile at all); packing
traced parameters (a user's ``vmap`` or ``grad`` over the params) stacks them in the
user's trace, which is cheap for the few terms of an ordinary engine.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from ._structure import EngineParams, OutputParams, Structure, VariableParams


@dataclasses.dataclass(frozen=True)
class Layout:
    """Static grouping of one variable's terms.

    Attributes:
        kinds: the kind of each group.
        members: the term indices of each group, in term order.
        where: ``(group, row)`` of every term.
    """

    kinds: tuple[str, ...]
    members: tuple[tuple[int, ...], ...]
    where: tuple[tuple[int, int], ...]


@jax.tree_util.register_pytree_node_class
class TermTable:
    """The parameter vectors of one variable's terms, packed by group (module docstring).

    Indexing (``table[t]``), ``len`` and iteration give the per-term vectors, so code
    written for a tuple of vectors reads a table unchanged.
    """

    def __init__(self, groups, layout: Layout):
        self.groups = tuple(groups)  # (n_group, k) per group
        self.layout = layout

    def tree_flatten(self):
        return self.groups, self.layout

    @classmethod
    def tree_unflatten(cls, layout, groups):
        return cls(groups, layout)

    def __len__(self):
        return len(self.layout.where)

    def __getitem__(self, t):
        g, r = self.layout.where[t]
        return self.groups[g][r]

    def __iter__(self):
        return (self[t] for t in range(len(self)))

    def group_rows(self, g, rows=None):
        """(n, k) parameters of group ``g``: all rows, or the static ``rows``."""
        arr = self.groups[g]
        if rows is None:
            return arr
        rows = np.asarray(rows)
        if rows.size == arr.shape[0] and np.array_equal(rows, np.arange(arr.shape[0])):
            return arr
        return arr.at[jnp.asarray(rows, np.int32)].get(mode="promise_in_bounds")


def layout(kinds, lengths) -> Layout:
    """Groups terms by (kind, parameter count), groups in order of first appearance."""
    keys: dict = {}
    where = []
    for kind, n in zip(kinds, lengths):
        key = (kind, n)
        if key not in keys:
            keys[key] = []
        where.append((list(keys).index(key), len(keys[key])))
        keys[key].append(len(where) - 1)
    return Layout(tuple(k for k, _ in keys), tuple(tuple(m) for m in keys.values()),
                  tuple(where))


def _is_concrete(leaves) -> bool:
    return not any(isinstance(a, jax.core.Tracer) for a in leaves)


def pack_terms(var, terms) -> TermTable:
    """The terms of ``var`` with parameter vectors ``terms`` as a :class:`TermTable`."""
    if isinstance(terms, TermTable):
        return terms
    terms = tuple(terms)
    lay = layout([t.kind for t in var.terms], [int(np.shape(p)[0]) if np.ndim(p) else 0
                                               for p in terms])
    if _is_concrete(terms):
        host = jax.device_get(list(terms))  # one transfer for all device arrays
        dtype = np.result_type(*[np.asarray(p).dtype for p in host]) if host else np.float64
        groups = [jnp.asarray(np.stack([np.asarray(host[t], dtype) for t in m]).reshape(
            len(m), -1)) for m in lay.members]
    else:
        groups = [jnp.stack([jnp.asarray(terms[t]) for t in m]).reshape(len(m), -1)
                  for m in lay.members]
    return TermTable(groups, lay)


def pack_params(structure: Structure, params: EngineParams) -> EngineParams:
    """``params`` with every variable's terms as a :class:`TermTable` (module docstring).

    The values are unchanged (a row of a group is the term's vector, bit for bit); only the
    pytree has fewer, larger leaves. Idempotent.
    """
    ins = tuple(VariableParams(vp.range, pack_terms(v, vp.terms))
                for v, vp in zip(structure.inputs, params.inputs))
    outs = tuple(OutputParams(op.range, op.default, pack_terms(v, op.terms))
                 for v, op in zip(structure.outputs, params.outputs))
    return EngineParams(ins, outs, tuple(params.weights))


def is_packed(params) -> bool:
    """Whether ``params`` is an ``EngineParams`` whose terms are :class:`TermTable` s."""
    return isinstance(params, EngineParams) and any(
        isinstance(vp.terms, TermTable) for vp in params.inputs + params.outputs)
