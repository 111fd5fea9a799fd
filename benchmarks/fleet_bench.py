"""Benchmark of the quadral-fuzzy fleet (thesis ch.4): drone-steps per second with the full
controller stack in the loop, against classic MuJoCo, plus raw physics.

Measured in one run (4-drone fleets, physics dt = 2 ms, control period 25 steps = 50 ms;
a *drone-step* is one drone advanced by one physics step):

* **closed loop, ds_jax** — ``ds_jax.fleet._sim.make_flight``: per control period the
  leader's depth scan (SR4000 176 × 144 rays, or decimated), the m = 32 nearest cloud
  points, the safe-mode latch, the four fuzzy subsystems (``fleet_commands_core``) and 25
  physics steps with the low-level controller, all in one ``lax.scan``; ``fly.batch`` =
  ``jit(vmap)`` over B fleets on B random courses. Physics ``mjx`` and ``kinematic``.
* **raw physics, ds_jax MJX** — the same MJX model and low-level controller (``step.core``
  of ``make_step``) with a constant command, ``jit(vmap(scan))`` over B fleets: what the
  fuzzy stack and the sensor cost on top.
* **classic MuJoCo (CPU)** — the same MJCF model (``FleetModel.mj_model``):
  a Python ``mujoco.mj_step`` loop with the low-level controller written in numpy (checked
  against the JAX one in this script) — raw physics; ``mujoco.rollout.rollout`` with the
  hover thrusts held (open loop, its native multi-step loop) — raw physics; and the closed
  loop: ``mj_step`` + numpy low-level controller at every physics step and, once per
  control period, **the jitted ds_jax sensor + controller stack called from Python**
  (device round trip per period; the fuzzy controllers are not re-written in numpy).

Usage::

    python benchmarks/fleet_bench.py            # CPU, writes the fleet_bench:cpu section
    python benchmarks/fleet_bench.py --quick    # smoke run, writes nothing unless --out
    python benchmarks/fleet_bench.py --gpu      # GPU rows (section fleet_bench:gpu)

``--gpu`` (one H100, about 5 min with compilation): the closed loop with the full SR4000 at
B = 1 and 1,024 fleets in MJX and kinematic mode (once each), the kinematic closed loop
at B = 32,768 with a 44 × 36 sensor and a 96-vector Pv field, raw MJX physics at B = 1,
1,024 and 32,768; MJX contacts off everywhere (``contacts="distance"``: our JAX sphere
checks flag collisions). Both modes print the closed loop as a share of raw MJX physics
and a per-control-period breakdown (sensor / fuzzy stack / physics) naming the part that
limits the throughput.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from _common import (
    fmt_seconds,
    machine_summary,
    markdown_table,
    package_version,
    plain_table,
    utc_now,
    write_markdown_section,
)

N_DRONES = 4
FORMATION = [[0.0, 0.0, 2.0], [-1.5, 0.0, 2.0], [-1.5, 1.5, 2.0], [-1.5, -1.5, 2.0]]
HEADERS = ("what", "engine", "physics", "sensor", "fleets B", "periods", "first call",
           "median", "drone-steps/s", "fleet-periods/s", "note")


def _time(fn, repeats: int):
    t0 = time.perf_counter()
    fn(0)
    first = time.perf_counter() - t0
    times = []
    for i in range(1, repeats + 1):
        t0 = time.perf_counter()
        fn(i)
        times.append(time.perf_counter() - t0)
    return first, float(np.median(times))


def _row(what, engine, physics, sensor, b, periods, substeps, first, med, note=""):
    steps = b * N_DRONES * periods * substeps
    return {"what": what, "engine": engine, "physics": physics, "sensor": sensor, "B": b,
            "periods": periods, "first_s": first, "median_s": med,
            "drone_steps_per_s": steps / med, "fleet_periods_per_s": b * periods / med,
            "note": note}


def _cells(r):
    return (r["what"], r["engine"], r["physics"], r["sensor"], r["B"], r["periods"],
            fmt_seconds(r["first_s"]), fmt_seconds(r["median_s"]),
            f"{r['drone_steps_per_s']:.3g}", f"{r['fleet_periods_per_s']:.3g}", r["note"])


# ----------------------------------------------------------------------------- ds_jax


def bench_closed_loop(args, mode: str, sensor_name: str, batches, n_face: int = 8
                      ) -> list[dict]:
    import jax

    from ds_jax import fleet
    from ds_jax.fleet._sim import FlightSetup, make_flight

    spec = fleet.SR4000 if sensor_name == "176x144" else fleet.SR4000._replace(n_h=44, n_v=36)
    setup = FlightSetup(mode=mode, horizon_s=args.periods * 0.05, log_every_s=0.05,
                        sensor=spec, log_positions=False, n_face=n_face)
    fly = make_flight(setup)
    p, c = fleet.default_params(), fleet.default_config()
    rows = []
    for b in batches:
        keys = jax.random.split(jax.random.key(0), 2 * b)
        courses = jax.vmap(lambda k: fleet.random_course(k, setup.capacity))(keys[:b])

        def call(i, courses=courses, b=b):
            jax.block_until_ready(fly.batch(jax.random.split(jax.random.key(i), b), p, c,
                                            courses))

        first, med = _time(call, args.repeats)
        rows.append(_row("closed loop (sensor + 4 fuzzy subsystems + physics)", "ds_jax "
                         "make_flight, jit(vmap)", mode, sensor_name, b, setup.n_periods,
                         setup.substeps, first, med,
                         f"random courses; {6 * n_face ** 2} Pv vectors per drone"))
        print(plain_table(HEADERS, [_cells(rows[-1])]).splitlines()[-1], flush=True)
    return rows


def bench_raw_mjx(args, batches) -> list[dict]:
    import jax
    import jax.numpy as jnp

    from ds_jax import fleet

    course = fleet.thesis_course()
    fm = fleet.fleet_model(N_DRONES, capacity=course.obstacles.capacity)
    step = fleet.make_step("mjx", fm, substeps=25)
    s0 = fleet.init_state(fm, FORMATION)
    cmd = jnp.zeros((N_DRONES, 4)).at[:, 0].set(0.3)
    periods = args.periods

    def run(states):
        def one(s):
            def body(s, _):
                return step.core(s, cmd, course.obstacles, step.cfg), None
            return jax.lax.scan(body, s, None, length=periods)[0]
        return jax.vmap(one)(states)

    run = jax.jit(run)
    rows = []
    for b in batches:
        states = jax.tree.map(lambda x, b=b: jnp.broadcast_to(x, (b, *x.shape)), s0)

        def call(i, states=states):
            jax.block_until_ready(run(states))

        first, med = _time(call, args.repeats)
        rows.append(_row("raw physics (constant command)", "ds_jax MJX step.core, jit(vmap)",
                         "mjx", "-", b, periods, 25, first, med,
                         "low-level controller every step"))
        print(plain_table(HEADERS, [_cells(rows[-1])]).splitlines()[-1], flush=True)
    return rows


def bench_breakdown(args, mode: str, sensor_name: str, b: int, n_face: int = 8) -> list[dict]:
    """What one control period of B fleets costs, part by part (separately jitted
    ``vmap``s, median of 5 calls each, dispatch included): the leader's scan + nearest
    points, the four fuzzy subsystems, and the 25 physics steps. Prints the shares: the
    largest one is what limits the closed loop's throughput."""
    import jax
    import jax.numpy as jnp

    from ds_jax import fleet
    from ds_jax.fleet._control import DroneObs
    from ds_jax.fleet._sensing import nearest_cloud_points, sense_core

    spec = fleet.SR4000 if sensor_name == "176x144" else fleet.SR4000._replace(n_h=44, n_v=36)
    keys = jax.random.split(jax.random.key(0), b)
    courses = jax.vmap(lambda k: fleet.random_course(k, 8))(keys)
    fm = fleet.fleet_model(N_DRONES, capacity=8)
    step = fleet.make_step(mode, fm, substeps=25)
    s0 = fleet.init_state(fm, FORMATION)
    states = jax.tree.map(lambda x: jnp.broadcast_to(x, (b, *x.shape)), s0)
    params, cfg = fleet.default_params(), fleet.default_config()

    def sense(s, obs):
        scan, _ = sense_core(spec, s.pos[0], s.quat[0], obs)
        return nearest_cloud_points(scan, s.pos[0], 32)

    def control(s, goal, pts, mask):
        pos, rpy, vel = fleet.observe(s)
        return fleet.fleet_commands_core(params, cfg, DroneObs(pos, rpy, vel), goal, pts,
                                         mask, n_face=n_face)[0]

    def physics(s, cmd, obs):
        return step.core(s, cmd, obs, step.cfg)

    f_sense = jax.jit(jax.vmap(sense))
    f_ctrl = jax.jit(jax.vmap(control))
    f_phys = jax.jit(jax.vmap(physics))
    pts, mask = jax.block_until_ready(f_sense(states, courses.obstacles))
    cmd = jax.block_until_ready(f_ctrl(states, courses.goal, pts, mask))
    jax.block_until_ready(f_phys(states, cmd, courses.obstacles))
    parts = {}
    for name, fn in (("sensor", lambda: f_sense(states, courses.obstacles)),
                     ("fuzzy stack", lambda: f_ctrl(states, courses.goal, pts, mask)),
                     ("physics (25 steps)", lambda: f_phys(states, cmd, courses.obstacles))):
        ts = []
        for _ in range(5):
            t0 = time.perf_counter()
            jax.block_until_ready(fn())
            ts.append(time.perf_counter() - t0)
        parts[name] = float(np.median(ts))
    total = sum(parts.values())
    share = ", ".join(f"{k} {1e3 * v:.2f} ms ({100 * v / total:.0f} %)" for k, v in
                      parts.items())
    top = max(parts, key=parts.get)
    print(f"per-period breakdown, {mode}, sensor {sensor_name}, B = {b}: {share}; "
          f"limited by: {top}", flush=True)
    return [{"what": "per-period breakdown", "mode": mode, "sensor": sensor_name, "B": b,
             "parts_s": parts, "limited_by": top}]


# ----------------------------------------------------------------------------- classic


def _np_rotation(q):
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


class NumpyLowLevel:
    """numpy port of ``ds_jax.fleet.low_level_control`` (same equations; one drone)."""

    def __init__(self, cfg):
        self.c = {k: np.asarray(v, float) for k, v in cfg._asdict().items()}
        ang = np.pi / 4 + np.arange(4) * np.pi / 2
        arm = float(self.c["arm"])
        p = np.stack([arm * np.cos(ang), arm * np.sin(ang), 0 * ang], -1)
        s = np.array([1.0, -1.0, 1.0, -1.0])
        self.a = np.stack([np.ones(4), p[:, 1], -p[:, 0], float(self.c["c_tau"]) * s])
        self.row2 = np.sum(self.a * self.a, axis=1)

    def __call__(self, quat, vel, angvel, cmd):
        c = self.c
        r = _np_rotation(quat)
        yaw = np.arctan2(r[1, 0], r[0, 0])
        cy, sy = np.cos(yaw), np.sin(yaw)
        v_d = np.array([cy * cmd[0] - sy * cmd[1], sy * cmd[0] + cy * cmd[1], cmd[2]])
        acc = c["k_vel"] * (v_d - vel) + (c["drag"] / c["mass"]) * v_d
        f = c["mass"] * (acc + np.array([0.0, 0.0, c["gravity"]]))
        fz = max(f[2], 0.2 * c["mass"] * c["gravity"])
        fxy = f[:2]
        nxy = np.hypot(*fxy)
        lim = fz * np.tan(c["max_tilt"])
        if nxy > lim:
            fxy = fxy * (lim / nxy)
        f = np.array([fxy[0], fxy[1], fz])
        b3 = f / np.linalg.norm(f)
        thrust = f @ r[:, 2]
        b1c = np.array([cy, sy, 0.0])
        b2 = np.cross(b3, b1c)
        b2 /= np.linalg.norm(b2)
        b1 = np.cross(b2, b3)
        rd = np.stack([b1, b2, b3], axis=1)
        m = rd.T @ r - r.T @ rd
        e_r = 0.5 * np.array([m[2, 1], m[0, 2], m[1, 0]])
        w_d = r.T @ (rd @ np.array([0.0, 0.0, cmd[3]]))
        e_w = angvel - w_d
        j = c["inertia"]
        tau = j * (-c["k_att"] * e_r - c["k_rate"] * e_w) + np.cross(angvel, j * angvel)
        wrench = np.concatenate([[thrust], tau])
        return np.clip(self.a.T @ (wrench / self.row2), 0.0, float(c["f_max"]))


def _check_numpy_controller(ll, cfg):
    import jax.numpy as jnp

    from ds_jax import fleet

    rng = np.random.default_rng(0)
    for _ in range(5):
        q = rng.normal(size=4) * [1, 0.1, 0.1, 0.5]
        q /= np.linalg.norm(q)
        v, w, cmd = rng.normal(size=3), rng.normal(size=3), rng.normal(size=4) * 0.5
        want = np.asarray(fleet.low_level_control(cfg, jnp.asarray(q), jnp.asarray(v),
                                                  jnp.asarray(w), jnp.asarray(cmd)))
        np.testing.assert_allclose(ll(q, v, w, cmd), want, rtol=1e-4, atol=1e-4)


def bench_classic(args) -> list[dict]:
    import jax
    import jax.numpy as jnp
    import mujoco

    from ds_jax import fleet
    from ds_jax.fleet._control import DroneObs
    from ds_jax.fleet._sensing import nearest_cloud_points, sense_core

    course = fleet.thesis_course()
    fm = fleet.fleet_model(N_DRONES, course.obstacles)
    m = fm.mj_model
    cfg = fleet.default_low_level()
    ll = NumpyLowLevel(cfg)
    _check_numpy_controller(ll, cfg)
    d = mujoco.MjData(m)
    s0 = fleet.init_state(fm, FORMATION)
    qpos0, qvel0 = (np.asarray(x) for x in fleet.to_qpos_qvel(s0))
    periods, sub = args.periods_classic, 25
    rows = []

    def ctrl_all(cmds):
        u = np.empty(4 * N_DRONES)
        for i in range(N_DRONES):
            qp = d.qpos[7 * i:7 * i + 7]
            qv = d.qvel[6 * i:6 * i + 6]
            u[4 * i:4 * i + 4] = ll(qp[3:], qv[:3], qv[3:], cmds[i])
        return u

    hover = np.zeros((N_DRONES, 4))

    def raw(i):
        d.qpos[:], d.qvel[:] = qpos0, qvel0
        mujoco.mj_forward(m, d)
        for _ in range(periods * sub):
            d.ctrl[:] = ctrl_all(hover)
            mujoco.mj_step(m, d)

    first, med = _time(raw, max(1, args.repeats // 2))
    rows.append(_row("raw physics, hover command", "classic MuJoCo mj_step, Python loop",
                     "mujoco", "-", 1, periods, sub, first, med,
                     "low-level controller in numpy every step"))
    print(plain_table(HEADERS, [_cells(rows[-1])]).splitlines()[-1], flush=True)

    try:
        from mujoco import rollout as mj_rollout
    except ImportError:  # pragma: no cover
        mj_rollout = None
    if mj_rollout is not None:
        f_hover = fm.airframe.mass * fm.airframe.gravity / 4
        nstep = periods * sub
        for b in (1, 16):
            state0 = np.zeros((b, mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS)))
            d.qpos[:], d.qvel[:] = qpos0, qvel0
            mujoco.mj_forward(m, d)
            st = np.empty(state0.shape[1])
            mujoco.mj_getState(m, d, st, mujoco.mjtState.mjSTATE_FULLPHYSICS)
            state0[:] = st
            ctrl = np.full((b, nstep, m.nu), f_hover)

            def roll(i, state0=state0, ctrl=ctrl):
                mj_rollout.rollout(m, mujoco.MjData(m), state0, ctrl)

            first, med = _time(roll, max(1, args.repeats // 2))
            rows.append(_row("raw physics, open-loop hover thrusts", "classic MuJoCo "
                             "mujoco.rollout.rollout", "mujoco", "-", b, periods, sub, first,
                             med, "no controller (constant ctrl)"))
            print(plain_table(HEADERS, [_cells(rows[-1])]).splitlines()[-1], flush=True)

    params, fleet_cfg = fleet.default_params(), fleet.default_config()
    spec = fleet.SR4000

    @jax.jit
    def controller(pos, rpy, vel, quat0):
        scan, _ = sense_core(spec, pos[0], quat0, course.obstacles)
        pts, mask = nearest_cloud_points(scan, pos[0], 32)
        cmd, _ = fleet.fleet_commands_core(params, fleet_cfg, DroneObs(pos, rpy, vel),
                                           course.goal, pts, mask)
        return cmd

    observe = jax.jit(fleet.observe)
    template = s0

    def closed(i):
        d.qpos[:], d.qvel[:] = qpos0, qvel0
        mujoco.mj_forward(m, d)
        for _ in range(periods):
            st = fleet.from_qpos_qvel(jnp.asarray(d.qpos), jnp.asarray(d.qvel), template)
            pos, rpy, vel = observe(st)
            cmds = np.asarray(controller(pos, rpy, vel, st.quat[0]))
            for _ in range(sub):
                d.ctrl[:] = ctrl_all(cmds)
                mujoco.mj_step(m, d)

    first, med = _time(closed, max(1, args.repeats // 2))
    rows.append(_row("closed loop (sensor + 4 fuzzy subsystems + physics)",
                     "classic MuJoCo mj_step + jitted ds_jax controller per period", "mujoco",
                     "176x144", 1, periods, sub, first, med,
                     "numpy low-level controller every step; sensing + fuzzy stack: one "
                     "jitted call per 50 ms period"))
    print(plain_table(HEADERS, [_cells(rows[-1])]).splitlines()[-1], flush=True)
    return rows


# ----------------------------------------------------------------------------- main


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="small smoke run; writes nothing")
    ap.add_argument("--gpu", action="store_true", help="GPU rows (section fleet_bench:gpu)")
    ap.add_argument("--out", type=Path, default=None,
                    help="markdown file to update (default docs/benchmarks.md unless --quick)")
    ap.add_argument("--json", type=Path, default=None, help="also write the rows as JSON")
    ap.add_argument("--batches", default=None, help="comma list of fleet batch sizes")
    ap.add_argument("--periods", type=int, default=None, help="control periods per call")
    ap.add_argument("--device-tag", default=None, help="machine description for the table")
    args = ap.parse_args(argv)
    if args.batches:
        batches = [int(x) for x in args.batches.split(",")]
    else:
        batches = [1, 1024, 32768] if args.gpu else ([1, 4] if args.quick else [1, 8, 32])
    args.periods = args.periods or (20 if args.quick else 40)
    args.periods_classic = 10 if args.quick else 20
    args.repeats = 2 if (args.quick or args.gpu) else 3

    import jax

    jax.config.update("jax_enable_x64", False)  # float32: the throughput configuration
    devices = ", ".join(str(dv) for dv in jax.devices())
    tag = args.device_tag or f"{machine_summary()}; JAX devices: {devices}"
    rows, notes = [], []
    print(plain_table(HEADERS, []))
    if args.gpu:
        # one H100, <= ~5 min in all: full sensor for the 1,024-fleet closed loops (once
        # per physics mode), a decimated sensor and a coarser Pv field for the 32,768
        # kinematic batch, raw MJX physics up to 32,768 fleets; MJX contacts off (the
        # analytic distance checks flag collisions)
        big = batches[-1]
        mid = [x for x in batches if 1 < x < big] or [min(big, 1024)]
        rows += bench_closed_loop(args, "mjx", "176x144", [1, mid[-1]])
        rows += bench_closed_loop(args, "kinematic", "176x144", [1, mid[-1]])
        rows += bench_closed_loop(args, "kinematic", "44x36", [big], n_face=4)
        rows += bench_raw_mjx(args, [1, mid[-1], big])
        notes += bench_breakdown(args, "mjx", "176x144", mid[-1])
        notes += bench_breakdown(args, "kinematic", "44x36", big, n_face=4)
    else:
        for mode in ("mjx", "kinematic"):
            for sn in ("44x36", "176x144"):
                bs = batches if sn == "44x36" else batches[:1]
                rows += bench_closed_loop(args, mode, sn, bs)
        rows += bench_raw_mjx(args, batches)
        notes += bench_breakdown(args, "mjx", "44x36", batches[-1], n_face=4)
        rows += bench_classic(args)
    raw = {r["B"]: r["drone_steps_per_s"] for r in rows if r["what"].startswith("raw physics")
           and r["engine"].startswith("ds_jax")}
    for r in rows:
        if r["what"].startswith("closed loop") and r["physics"] == "mjx" and r["B"] in raw:
            msg = (f"closed loop / raw MJX physics at B = {r['B']}, sensor {r['sensor']}: "
                   f"{100 * r['drone_steps_per_s'] / raw[r['B']]:.0f} %")
            print(msg)
            notes.append({"what": "ratio", "text": msg})
    limits = [f"- {n['text']}" if n["what"] == "ratio" else
              (f"- Per control period, {n['mode']}, sensor {n['sensor']}, B = {n['B']}: "
               + ", ".join(f"{k} {1e3 * v:.2f} ms" for k, v in n["parts_s"].items())
               + f"; the largest part ({n['limited_by']}) limits the closed loop.")
              for n in notes]
    md = [f"- Machine: {tag}", f"- Date: {utc_now()}",
          (f"- Software: jax {package_version('jax')}, mujoco {package_version('mujoco')}, "
           f"mujoco-mjx {package_version('mujoco-mjx')}; float32"),
          f"- Rerun: `python benchmarks/fleet_bench.py{' --gpu' if args.gpu else ''}`",
          ("- 4-drone fleets, dt = 2 ms, 25 physics steps per 50 ms control period; "
           "drone-steps/s = B · 4 · periods · 25 / median; 'first call' includes tracing and "
           "compilation; median of the following calls. The CPU is shared with other work: "
           "treat CPU numbers as indicative."),
          ("- Classic MuJoCo closed loop: the fuzzy controllers are the jitted ds_jax stack "
           "called once per control period from Python (not a numpy port); its low-level "
           "controller is a numpy port checked against `low_level_control` (float32, to "
           "1e-4)."),
          *limits, "", markdown_table(HEADERS, [_cells(r) for r in rows])]
    body = f"## Fleet closed-loop benchmark ({'gpu' if args.gpu else 'cpu'})\n\n" + \
        "\n".join(md)
    out = args.out or (None if args.quick else ROOT / "docs" / "benchmarks.md")
    if out is not None:
        write_markdown_section(out, f"fleet_bench:{'gpu' if args.gpu else 'cpu'}", body)
        print(f"wrote {out}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"machine": tag, "rows": rows, "notes": notes},
                                        indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
