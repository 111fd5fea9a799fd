"""The shipped ``learned`` fleet variant: the eight engines as fuzzylite ``.fll`` files
(``engines/``) and the numeric FleetConfig / FlightConfig settings (``config.json``), byte for
byte the export of ``sims/runs/fleet_blend_v4_h200`` (the fourth variant: the second learning
run's controllers, ``sims/runs/fleet_learn_v2_cpu``, with the leader's formation feedback
``leader_wait_m = 0.12`` m chosen on validation courses in MJX by ``sims/fleet_blend.py``;
docs/fleet.md, "Fourth variant"). Read them with ``ds_jax.fleet.learned_params()``."""
