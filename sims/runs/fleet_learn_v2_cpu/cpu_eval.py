import json, sys, time, pathlib
import jax
jax.config.update("jax_enable_x64", True)
from ds_jax import fleet
from ds_jax.fleet import study
run = pathlib.Path(sys.argv[1]); out = pathlib.Path(sys.argv[2]); out.mkdir(parents=True, exist_ok=True)
v2 = fleet.load_learned(run)
doc = {}
for v, st in (("v2", v2), ("learned", None), ("tuned", None)):
    t0 = time.time()
    bt = study.batch(out / "cache", quick=True, variant="learned" if v == "v2" else v, progress=False,
                     n_courses=32, seed=90210, settings=st)
    s = study.batch_summary(bt["records"])
    doc[f"batch_{v}"] = {"summary": s, "wall_s": bt["wall_s"]}
    print(v, "success", s["success"], "coll", s["any_collision"], "within", s["within_020"], "time", s["time_to_goal_s"], f"{time.time()-t0:.0f} s", flush=True)
    (out / "cpu_eval.json").write_text(json.dumps(doc, indent=1, default=str))
t0 = time.time()
st = study.thesis_starts(variant="learned", settings=v2)
doc["starts_v2"] = st
print("starts v2", [ (r["max_distance_deviation_m"], r["collisions"], r["time_to_goal_s"]) for r in st["records"]], f"{time.time()-t0:.0f} s", flush=True)
(out / "cpu_eval.json").write_text(json.dumps(doc, indent=1, default=str))
