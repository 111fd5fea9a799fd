"""Fuzzy inference core: fuzzylite-exact, differentiable and vmappable.

Load an engine from fuzzylite's FLL, evaluate it in batches, sweep its parameters with
``jax.vmap`` and tune them with ``jax.grad``::

    from ds_jax import fuzzy
    eng = fuzzy.load_fll("SimpleDimmer.fll")
    y = fuzzy.evaluate(eng, [[0.3], [0.6]])          # (2, n_outputs) numpy
    f = fuzzy.make_inference(eng)                    # f(params, x) -> y, one sample
    ys = jax.vmap(f, in_axes=(None, 0))(eng.params, xs)
    g = fuzzy.make_batched_inference(eng)            # g(params, xs) -> ys, same values,
    ys = g(eng.params, xs)                           # several times faster on CPU

See docs/fuzzy.md for the semantics and the fuzzylite references reproduced.
"""

from ._api import (
    Engine,
    evaluate,
    init_state,
    load_fll,
    make_batched_inference,
    make_inference,
    make_step,
    make_sweep,
    read_fld,
    write_fll,
)
from ._engine import DEFUZZIFIERS, State
from ._errors import FllError
from ._explain import Explanation, OutputSets, RuleActivation, explain
from ._expr import Expression, parse_expression
from ._fcl import load_fcl, write_fcl
from ._fis import load_fis, write_fis
from ._fit import (
    TRAINABLE,
    FitResult,
    ParamSpace,
    fit,
    genfis,
    mackey_glass,
    mackey_glass_pairs,
    make_loss,
    param_space,
)
from ._load import load, save
from ._norms import HEDGES, SNORMS, TNORMS
from ._ops import MACHEPS
from ._structure import (
    SEMANTICS,
    EngineParams,
    OutputParams,
    Structure,
    VariableParams,
    cast_params,
)
from ._terms import KINDS, center, membership

__all__ = [
    "DEFUZZIFIERS",
    "HEDGES",
    "KINDS",
    "MACHEPS",
    "SEMANTICS",
    "SNORMS",
    "TNORMS",
    "TRAINABLE",
    "Engine",
    "EngineParams",
    "Explanation",
    "Expression",
    "FitResult",
    "FllError",
    "OutputParams",
    "OutputSets",
    "ParamSpace",
    "RuleActivation",
    "State",
    "Structure",
    "VariableParams",
    "cast_params",
    "center",
    "evaluate",
    "explain",
    "fit",
    "genfis",
    "init_state",
    "load",
    "load_fcl",
    "load_fis",
    "load_fll",
    "mackey_glass",
    "mackey_glass_pairs",
    "make_batched_inference",
    "make_inference",
    "make_loss",
    "make_step",
    "make_sweep",
    "membership",
    "param_space",
    "parse_expression",
    "read_fld",
    "save",
    "write_fcl",
    "write_fis",
    "write_fll",
]
