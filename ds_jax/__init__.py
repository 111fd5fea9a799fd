"""ds_jax: JAX-vectorised methods of Teixeira (UTFPR 2021).

Subpackages: :mod:`ds_jax.fuzzy` (fuzzy inference core), :mod:`ds_jax.tank` (ch.3 tank
inspection), :mod:`ds_jax.fleet` (ch.4 quadral-fuzzy fleet), :mod:`ds_jax.spatial` (ch.5-6
DeepSpatial), :mod:`ds_jax.nets` (pure-JAX MLP, checkpoints), :mod:`ds_jax.distil` (the ch.3 §4.6
confidence FIS distilled into the 4-6-1 net), :mod:`ds_jax.edge` (ONNX export and a JAX-free
runtime for the Jetson). Each system's study for ``ds-jax reproduce`` is the ``study``
module of its package; :mod:`ds_jax.reproduce` runs them.
"""

__version__ = "0.1.0"
