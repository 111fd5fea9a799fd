"""CPU checks of a learning run's export against the shipped variants: the quick batch of
seed 90210 (32 kinematic courses, 44 x 36 rays; issue 19's CPU target) and the thesis course
from 8 jittered starts (MJX, full SR4000). Usage: ``python cpu_eval.py RUN_DIR OUT_DIR``."""
import pathlib
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)
from ds_jax import fleet, io  # noqa: E402
from ds_jax.fleet import study  # noqa: E402

run, out = pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2])
out.mkdir(parents=True, exist_ok=True)
new = fleet.load_learned(run)
doc = {}
for name, variant, settings in (("run", "learned", new), ("learned", "learned", None),
                                ("tuned", "tuned", None)):
    t0 = time.time()
    bt = study.batch(out / "cache", quick=True, variant=variant, progress=False, n_courses=32,
                     seed=90210, settings=settings)
    s = study.batch_summary(bt["records"])
    doc[f"batch_{name}"] = {"summary": s, "wall_s": bt["wall_s"]}
    print(name, "success", s["success"], "coll", s["any_collision"], "within", s["within_020"],
          "time", s["time_to_goal_s"], f"{time.time() - t0:.0f} s", flush=True)
    io.atomic_json(out / "cpu_eval.json", doc)
t0 = time.time()
st = study.thesis_starts(variant="learned", settings=new)
doc["starts_run"] = st
print("starts", [(r["max_distance_deviation_m"], r["collisions"], r["time_to_goal_s"])
                 for r in st["records"]], f"{time.time() - t0:.0f} s", flush=True)
io.atomic_json(out / "cpu_eval.json", doc)
