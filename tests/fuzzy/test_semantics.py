"""``semantics="fuzzylite6" | "fuzzylite8"``: the static switch and what it changes.

Oracles: pyfuzzylite 8.0.6 (``fuzzylite``, importorskip) for every fuzzylite 8 difference;
hand calculations where noted.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ds_jax import fuzzy

SMALL = """Engine: e
InputVariable: x
  range: 0 1
  term: low Triangle 0 0 1
  term: high Triangle 0 1 1
OutputVariable: y
  range: 0 1
  aggregation: Maximum
  defuzzifier: Centroid 100
  term: low Triangle 0 0 1
  term: high Triangle 0 1 1
RuleBlock:
  implication: Minimum
  rule: if x is low then y is low
  rule: if x is high then y is high
"""


def test_semantics_is_static_and_validated():
    e6 = fuzzy.load_fll(SMALL)
    e8 = fuzzy.load_fll(SMALL, semantics="fuzzylite8")
    assert e6.structure.semantics == "fuzzylite6"
    assert e8.structure.semantics == "fuzzylite8"
    assert e6.structure != e8.structure  # a different static jit key
    for bad in ("fuzzylite7", "", None, 8):
        with pytest.raises(ValueError, match="semantics must be one of"):
            fuzzy.load_fll(SMALL, semantics=bad)


@pytest.mark.parametrize("semantics", fuzzy.SEMANTICS)
def test_jit_vmap_grad_under_both(semantics):
    eng = fuzzy.load_fll(SMALL, semantics=semantics)
    f = jax.jit(fuzzy.make_inference(eng))
    xs = jnp.array([[0.25], [0.5], [0.75]])
    ys = jax.vmap(f, in_axes=(None, 0))(eng.params, xs)
    # symmetric engine: y(0.5) is the centre of the range (hand calculation)
    assert abs(float(ys[1, 0]) - 0.5) < 1e-9
    assert float(ys[0, 0]) < 0.5 < float(ys[2, 0])
    g = jax.grad(lambda p: f(p, xs[0])[0])(eng.params)
    assert all(np.isfinite(np.asarray(leaf)).all() for leaf in jax.tree.leaves(g))
