"""Tune the fleet's membership functions by gradient descent through the closed loop.

A thin entry point over :func:`ds_jax.fleet.tune`: Adam (optax) on log factors of MF
scalings (``mf:<engine>.<in|out><i>``) and optional config numbers, flying the kinematic
physics with the smooth leader switch (differentiable), then the result is confirmed by
flying the hard-switch loop in MJX mode on the thesis course. Writes ``OUT/tune.json``
(loss history, tuned values, MJX metrics before/after) and ``OUT/loss.png``.

Examples::

    python training/tune_fuzzy.py --quick --out /tmp/tune_smoke     # 2 steps, 10 s flights
    python training/tune_fuzzy.py --out runs/fleet_tune --steps 20
    python training/tune_fuzzy.py --out runs/fleet_tune --course random --courses 4 \\
        --names mf:worker_vx.out0,mf:worker_vx.in0,mf:deviation.out0 --init 1.5,1,0.3
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

DEFAULT_NAMES = ("mf:worker_vx.out0", "mf:worker_vx.in0", "mf:worker_wz.in0",
                 "mf:deviation.out0", "mf:deviation.out1", "switch_distance")


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--names", default=",".join(DEFAULT_NAMES),
                   help="comma-separated tuned quantities (default: %(default)s)")
    p.add_argument("--init", default=None,
                   help="comma-separated starting values (MF scale factors; absolute values "
                        "for config fields); default: the design (1, and the config value)")
    p.add_argument("--course", choices=("thesis", "random"), default="thesis")
    p.add_argument("--courses", type=int, default=1, help="random courses per step")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--steps", type=int, default=15)
    p.add_argument("--lr", type=float, default=0.05, help="Adam learning rate on log factors")
    p.add_argument("--horizon", type=float, default=100.0, help="flight seconds")
    p.add_argument("--sensing", choices=("omniscient", "sr4000"), default="omniscient",
                   help="sensing of the tuning flights (default: %(default)s: the SR4000 ray "
                        "caster's sphere test has a sqrt whose derivative is not finite "
                        "for rays that miss a sphere, so its gradients are NaN on courses "
                        "with balls)")
    p.add_argument("--rays", default="44x36", help="sensor rays NHxNV (--sensing sr4000)")
    p.add_argument("--n-face", type=int, default=4)
    p.add_argument("--jitter", type=float, default=0.02,
                   help="start-position jitter of the tuning flights, m (default: %(default)s)")
    p.add_argument("--no-confirm", action="store_true", help="skip the MJX confirmation")
    p.add_argument("--quick", action="store_true",
                   help="smoke size: 2 steps of a 10 s flight, 2 self-preservation faces, no "
                        "MJX confirmation (explicit flags still win)")
    a = p.parse_args(argv)
    if a.quick:
        given = {t.split("=")[0] for t in (sys.argv[1:] if argv is None else argv)}
        for flag, value in (("--steps", 2), ("--horizon", 10.0), ("--n-face", 2)):
            if flag not in given:
                setattr(a, flag[2:].replace("-", "_"), value)
        a.no_confirm = True
    if a.steps < 1 or a.courses < 1 or not a.lr > 0 or not a.horizon > 0:
        p.error("--steps, --courses, --lr and --horizon must be positive")
    return a


def _json_default(x):
    """numpy scalars and arrays as JSON numbers and lists."""
    import numpy as np

    return np.asarray(x).tolist()


def main(argv=None) -> int:
    a = parse_args(argv)
    import jax
    import jax.numpy as jnp
    import numpy as np

    jax.config.update("jax_enable_x64", True)
    from ds_jax import fleet
    from ds_jax.fleet import (
        FlightSetup,
        confirm,
        default_flight_config,
        make_flight,
        study,
        tune,
        tuned_settings,
    )

    out = pathlib.Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    names = [n.strip() for n in a.names.split(",") if n.strip()]
    nh, nv = (int(x) for x in a.rays.lower().split("x"))
    setup = FlightSetup(mode="kinematic", switch="smooth", remat=True, horizon_s=a.horizon,
                        n_face=a.n_face, sensing=a.sensing,
                        sensor=fleet.SR4000._replace(n_h=nh, n_v=nv))
    fly = make_flight(setup)
    params, cfg, fcfg = fleet.default_params(), fleet.default_config(), default_flight_config()
    # a worker exactly on its slot has the bearing atan2(0, 0), whose derivative is NaN
    # (ds_jax.fleet._control.delta_a); jittered starts keep the gradients finite
    fcfg = fcfg._replace(start_jitter=fcfg.start_jitter * 0 + a.jitter)
    theta0 = None
    if a.init:
        init = [float(x) for x in a.init.split(",")]
        if len(init) != len(names):
            raise SystemExit(f"--init: expected {len(names)} values, got {len(init)}")
        base = []
        for n, v in zip(names, init):
            ref = getattr(cfg, n, None) if not n.startswith("mf:") else None
            ref = getattr(fcfg, n, None) if ref is None and not n.startswith("mf:") else ref
            base.append(np.log(v / float(ref)) if ref is not None else np.log(v))
        theta0 = np.asarray(base)
    b = a.courses if a.course == "random" else 1
    keys = jax.random.split(jax.random.key(a.seed), 2 * b)
    if a.course == "thesis":
        c = fleet.thesis_course(setup.capacity)
        courses = jax.tree.map(lambda x: x[None], c)
    else:
        courses = jax.vmap(lambda k: fleet.random_course(k, setup.capacity))(keys[:b])
    t0 = time.time()

    def progress(k, v):
        print(f"step {k:3d}  loss {v:.5f}  ({time.time() - t0:.0f} s)", flush=True)

    res = tune(fly, keys[b:], params, cfg, courses, names, steps=a.steps, lr=a.lr,
               theta0=theta0, fcfg=fcfg, progress=progress)
    print("tuned:", res.values)
    doc = {"names": list(res.names), "values": res.values, "history": res.history,
           "grad_norms": res.grad_norms,
           "setup": {**setup._asdict(), "sensor": setup.sensor._asdict()},
           "wall_s": time.time() - t0}
    if not a.no_confirm:
        mjx = study.thesis_setup()
        course = fleet.thesis_course(mjx.capacity)
        p1, c1, f1 = tuned_settings(params, cfg, fcfg, res)
        doc["mjx_design"] = confirm(mjx, params, cfg, course, fcfg)
        doc["mjx_tuned"] = confirm(mjx, p1, c1, course, f1)
        for k in ("design", "tuned"):
            m = doc[f"mjx_{k}"]
            print(f"MJX {k}: collisions {m['collisions']}, max deviation "
                  f"{m['max_distance_deviation_m']:.3f} m, reached {m['reached_goal']}")
    (out / "tune.json").write_text(json.dumps(doc, indent=1, default=_json_default)
                                   + "\n")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(res.history, "o-")
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "loss.png", dpi=110)
    del jnp
    print(out / "tune.json")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
