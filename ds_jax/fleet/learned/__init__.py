"""The shipped ``learned`` fleet variant: the eight engines as fuzzylite ``.fll`` files
(``engines/``) and the numeric FleetConfig / FlightConfig settings (``config.json``), byte for
byte the export of ``sims/runs/fleet_learn_v2_cpu`` (the second learning run: kinematic SNES
from the first learned variant with a faster leader, the mean of generation 15; docs/fleet.md,
"Learning the controllers"). Read them with ``ds_jax.fleet.learned_params()``."""
