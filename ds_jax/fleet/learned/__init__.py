"""The shipped ``learned`` fleet variant: the eight engines as fuzzylite ``.fll`` files
(``engines/``) and the numeric FleetConfig / FlightConfig settings (``config.json``), byte for
byte the export of ``sims/runs/fleet_learn_kinematic_h200`` (kinematic SNES on an H200, the
mean of generation 39; docs/fleet.md, "Learning the controllers"). Read them with
``ds_jax.fleet.learned_params()``."""
