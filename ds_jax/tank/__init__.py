"""Tank inspection of spherical LPG vessels (thesis ch.3).

Written for one tank; ``jax.vmap`` batches tanks. Modules land one step at a time
(see the open tank issue); so far: sphere fitting (ch.3 eq.5-9, corrected).
"""

from ._sphere import SphereFit, fit_sphere, fit_sphere_batch, fit_sphere_core

__all__ = ["SphereFit", "fit_sphere", "fit_sphere_batch", "fit_sphere_core"]
