"""Static structure (hashable) and numeric parameters (pytree) of a fuzzy engine.

The structure holds everything that decides the shape of the computation: variables,
term kinds, rules, operators, defuzzifiers, resolutions. It is a tree of frozen
dataclasses, hashable, so it can be a static argument of ``jax.jit``.

The parameters are NamedTuples of arrays: term parameter vectors, variable ranges,
output defaults and rule weights. They are what ``vmap`` sweeps and ``grad`` tunes.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import numpy as np

from ._expr import Expression


@dataclasses.dataclass(frozen=True)
class Term:
    """A term's static part; its numbers live in the params pytree.

    Attributes:
        name: the term's name in its variable.
        kind: fuzzylite class name (see ``ds_jax.fuzzy.KINDS``).
        expr: the parsed formula of a Function term, else None.
    """

    name: str
    kind: str
    expr: Expression | None = None


@dataclasses.dataclass(frozen=True)
class InputVariable:
    """An input variable's static part; ``semantics`` is the engine's (set by the
    builder, so the term functions of that semantics are used)."""

    name: str
    terms: tuple[Term, ...]
    enabled: bool = True
    lock_range: bool = False
    description: str = ""
    semantics: str = "fuzzylite6"


@dataclasses.dataclass(frozen=True)
class OutputVariable:
    """An output variable's static part.

    Attributes:
        aggregation: S-norm name, or None (fuzzylite ``none``).
        defuzzifier: Centroid, Bisector, MeanOfMaximum, SmallestOfMaximum,
            LargestOfMaximum, WeightedAverage, WeightedSum, or the ds_jax extensions
            ExactCentroid and CenterAverage; None when the file says none.
        resolution: grid size of the integral defuzzifiers.
        weighted_type: TakagiSugeno, Tsukamoto or Automatic (weighted defuzzifiers).
        semantics: the engine's semantics (set by the builder).
    """

    name: str
    terms: tuple[Term, ...]
    enabled: bool = True
    lock_range: bool = False
    lock_previous: bool = False
    aggregation: str | None = "Maximum"
    defuzzifier: str | None = "Centroid"
    resolution: int = 100
    weighted_type: str = "Automatic"
    description: str = ""
    semantics: str = "fuzzylite6"


@dataclasses.dataclass(frozen=True)
class Proposition:
    """``variable is [hedges] term``; ``output`` says whether the variable is an output."""

    output: bool
    var: int
    term: int  # -1 when the only hedge is 'any' with no term
    hedges: tuple[str, ...] = ()


@dataclasses.dataclass(frozen=True)
class Operator:
    """``left and right`` or ``left or right`` in an antecedent."""

    op: str  # "and" | "or"
    left: Antecedent
    right: Antecedent


Antecedent = Proposition | Operator


@dataclasses.dataclass(frozen=True)
class Conclusion:
    """``output is [hedges] term`` in a consequent."""

    var: int
    term: int
    hedges: tuple[str, ...] = ()


@dataclasses.dataclass(frozen=True)
class Rule:
    text: str = dataclasses.field(compare=False)  # as written; not part of identity
    antecedent: Antecedent = None
    consequents: tuple[Conclusion, ...] = ()


@dataclasses.dataclass(frozen=True)
class RuleBlock:
    name: str
    rules: tuple[Rule, ...]
    enabled: bool = True
    conjunction: str | None = None
    disjunction: str | None = None
    implication: str | None = None
    activation: str = "General"
    description: str = ""
    activation_args: tuple = ()  # First/Last (rules, threshold), Highest/Lowest (rules,),
    #                              Threshold (comparator, threshold); () for the others


@dataclasses.dataclass(frozen=True)
class Structure:
    """The static part of an engine.

    Attributes:
        dialect: 5 for fuzzylite 5.x semantics (no input lock-range; previous value is
            the last result), 6 for fuzzylite 6+.
        threshold: a rule fires only when its activation degree is >= this (fuzzylite's
            ``Op::isGt(degree, 0)`` with its 1e-6 tolerance).
        centroid_method: how Centroid sums fuzzylite's grid: ``"grid"`` (aggregate on every
            grid point; cheapest per parameter set) or ``"levels"`` (level-set tables built
            once per parameter set, then O(n log resolution) per inference; fastest for
            large batches sharing one parameter set). Same sum, other order.
        semantics: ``"fuzzylite6"`` (fuzzylite 6.0 C++, the default) or ``"fuzzylite8"``
            (pyfuzzylite 8.0.6 / fuzzylite C++ main); docs/fuzzy.md lists the differences.
            Every variable carries the same value (``Engine.with_semantics`` changes all).
        hedges: formula-defined hedges ``(name, formula in x)`` that rules may use like
            ``very`` (FLL extension ``hedge: NAME HedgeFunction <formula>``).
    """

    name: str
    inputs: tuple[InputVariable, ...]
    outputs: tuple[OutputVariable, ...]
    blocks: tuple[RuleBlock, ...]
    dialect: int = 6
    description: str = ""
    threshold: float = 1e-6
    centroid_method: str = "grid"
    semantics: str = "fuzzylite6"
    hedges: tuple[tuple[str, str], ...] = ()

    def __post_init__(self):
        check_semantics(self.semantics)
        odd = [v.name for v in self.inputs + self.outputs if v.semantics != self.semantics]
        if odd:
            raise ValueError(f"variables {odd} do not carry the engine's semantics "
                             f"{self.semantics!r}; change it with Engine.with_semantics")


SEMANTICS = ("fuzzylite6", "fuzzylite8")


def flatten(node, op):
    """Proposition list of a pure chain of ``op`` (or a single proposition), else None."""
    if isinstance(node, Proposition):
        return [node]
    if node.op != op:
        return None
    left, right = flatten(node.left, op), flatten(node.right, op)
    return None if left is None or right is None else left + right


def uses_outputs(node) -> bool:
    """True when an antecedent reads an output variable (a chained engine: its rules
    are evaluated one after another, each seeing the earlier rules' activations)."""
    if isinstance(node, Proposition):
        return node.output
    return uses_outputs(node.left) or uses_outputs(node.right)


def conclusions_by_output(S: Structure, block: RuleBlock, rule_ids) -> dict:
    """The conclusions of ``block``'s rules ``rule_ids`` on enabled outputs, grouped by
    output: ``{output index: [(position in rule_ids, Conclusion, hedge chain), ...]}``.

    fuzzylite's ``Consequent::modify`` hedges the degree in place (5.x-7.x), so the chain
    of a conclusion holds its own hedges after those of every earlier conclusion of the
    same rule on an enabled output."""
    by_out: dict[int, list] = {}
    for pos, r in enumerate(rule_ids):
        chain: tuple = ()
        for c in block.rules[r].consequents:
            if S.outputs[c.var].enabled:
                chain = chain + (c.hedges,)
                by_out.setdefault(c.var, []).append((pos, c, chain))
    return by_out


def check_semantics(semantics) -> str:
    """``semantics`` itself if it is one of ``SEMANTICS``, else a ValueError naming it."""
    if not isinstance(semantics, str) or semantics not in SEMANTICS:
        raise ValueError(f"semantics must be one of {SEMANTICS}, got {semantics!r}")
    return semantics


class VariableParams(NamedTuple):
    range: Any  # (2,) minimum, maximum
    terms: tuple  # one parameter vector per term, (k_t,)


class OutputParams(NamedTuple):
    range: Any  # (2,) minimum, maximum
    default: Any  # () value when no rule fires
    terms: tuple  # one parameter vector per term, (k_t,)


class EngineParams(NamedTuple):
    inputs: tuple  # VariableParams per input variable
    outputs: tuple  # OutputParams per output variable
    weights: tuple  # (n_rules,) per rule block


def cast_params(params: EngineParams, dtype) -> EngineParams:
    """Casts every leaf of a params pytree to ``dtype`` (e.g. ``jnp.float32``)."""
    import jax.numpy as jnp

    return jax.tree.map(lambda a: jnp.asarray(a, dtype), params)


def numpy_params(params: EngineParams) -> EngineParams:
    """The params pytree as float64 numpy arrays (for writing files)."""
    return jax.tree.map(lambda a: np.asarray(a, np.float64), params)
