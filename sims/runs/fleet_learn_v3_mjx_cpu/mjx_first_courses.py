"""The first N of the fleet study's 1,024 random MJX courses (seed 2021, the GPU batch setup:
MJX, full SR4000, 180 s, start jitter 0.1 m; the keys of the 1,024-course batch) for a
learning run's export, on the CPU. Usage: ``python mjx_first_courses.py N RUN_DIR OUT.json``.
A run artefact: it reads the flights with ``study._records`` (private), as ``study.batch``
does."""
import json, sys, time, pathlib
import jax
jax.config.update("jax_enable_x64", True)
from ds_jax import fleet
from ds_jax.fleet import study
n, chunk, run, out = int(sys.argv[1]), 16, pathlib.Path(sys.argv[2]), pathlib.Path(sys.argv[3])
setup = study.batch_setup(quick=False, gpu=True, variant="learned")
fly = fleet.cached_flight(setup)
keys = jax.random.split(jax.random.key(2021), 2 * 1024)
ckeys, fkeys = keys[:1024][:n], keys[1024:][:n]
courses = jax.vmap(lambda k: fleet.random_course(k, setup.capacity))(ckeys)
p, c, f = fleet.load_learned(run)
f = f._replace(start_jitter=f.start_jitter * 0 + 0.1)
recs, t0 = [], time.time()
for lo in range(0, n, chunk):
    sub = jax.tree.map(lambda x, lo=lo: x[lo:lo + chunk], courses)
    fl = fly.batch(fkeys[lo:lo + chunk], p, c, sub, f)
    recs += study._records(fl, min(chunk, n - lo))
    print(lo + chunk, f"{time.time() - t0:.0f} s", flush=True)
doc = {"run": str(run), "summary": study.batch_summary(recs), "records": recs, "s": time.time() - t0}
s = doc["summary"]
print("success", s["success"], "coll", s["any_collision"], "within", s["within_020"], "time", s["time_to_goal_s"], flush=True)
out.write_text(json.dumps(doc, indent=1, default=str))
