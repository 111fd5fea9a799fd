"""The shipped ``learned`` fleet variant: the eight engines as fuzzylite ``.fll`` files
(``engines/``) and the numeric FleetConfig / FlightConfig settings (``config.json``), byte for
byte the export of ``sims/runs/fleet_map_v5_h100`` (the fifth variant: the second learning
run's controllers, ``sims/runs/fleet_learn_v2_cpu``, with the leader's formation feedback
``leader_wait_m = 0.12`` m, ``cube_half = 0.45`` m and the workers' obstacle map,
``FlightSetup.sp_memory = 16384`` in the config's ``FlightSetup`` block, chosen on validation
courses in MJX by ``sims/fleet_blend.py``; docs/fleet.md, "Fifth variant"). Read them with
``ds_jax.fleet.learned_params()`` and ``ds_jax.fleet.study.variant_sp_memory("learned")``."""
