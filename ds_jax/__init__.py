"""ds_jax: JAX-vectorised methods of Teixeira (UTFPR 2021).

Subpackages: :mod:`ds_jax.fuzzy` (fuzzy inference core).
"""

__version__ = "0.1.0"
