"""Writes the notebooks of this folder (outputs stripped, stable cell ids).

Run ``python notebooks/_make.py`` after editing a cell here; the committed ``.ipynb``
files are this script's output, so a diff of this file is the diff of the notebooks.
Needs ``nbformat``. Every notebook uses only the public API of ``ds_jax``.
"""

from __future__ import annotations

import pathlib
import textwrap

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

HERE = pathlib.Path(__file__).resolve().parent

# The data folder: ../shared/data relative to the repository, or $DS_JAX_SHARED/data
# (the tests set it, as tests/conftest.py does). Cells that need data skip themselves.
DATA_HEADER = '''\
REPO = pathlib.Path.cwd().resolve().parent          # notebooks/ is the working directory
SHARED = pathlib.Path(os.environ.get("DS_JAX_SHARED", REPO.parent / "shared"))
DATA = SHARED / "data"


def have(*paths):
    """True when every path exists; otherwise prints which are missing (the cell skips)."""
    missing = [str(p) for p in paths if not pathlib.Path(p).exists()]
    if missing:
        print("skipped: data not found:", ", ".join(missing),
              "(set DS_JAX_SHARED or provide ../shared/data)")
    return not missing'''


def md(text: str):
    return new_markdown_cell(textwrap.dedent(text).strip("\n"))


def code(*parts: str):
    """A code cell from parts, each dedented on its own, joined by a blank line."""
    return new_code_cell("\n\n".join(textwrap.dedent(p).strip("\n") for p in parts))


def write(name: str, cells: list) -> pathlib.Path:
    nb = new_notebook(cells=cells, metadata={
        "kernelspec": {"display_name": "Python 3", "language": "python", "name": "python3"},
        "language_info": {"name": "python"},
    })
    stem = name.split("_")[0]
    for i, cell in enumerate(nb.cells):  # stable ids, so regenerating gives no diff
        cell["id"] = f"nb{stem}-{i:02d}"
    nbformat.validate(nb)
    path = HERE / f"{name}.ipynb"
    path.write_text(nbformat.writes(nb) + "\n", encoding="utf-8")
    return path


# ------------------------------------------------------------------------------------ 01


NB01 = [
    md("""
    # 01 — Fuzzy engines, parameter sweeps and gradients

    The fuzzy core of `ds_jax` reproduces fuzzylite's inference exactly and makes every
    number of an engine (membership-function vertices, ranges, rule weights) a JAX pytree,
    so one `jax.vmap` sweeps hundreds of parameter sets and `jax.grad` differentiates an
    output with respect to any of them.

    This notebook uses the thesis's **leader position controller** (ch.4 §III-A.1,
    Tables 1–2, Fig. 4) in the two inference variants the chapter names:

    * `"product"` — ch.4 §III: *"product inference engine with center average
      defuzzifier"* (Wang's vocabulary; AlgebraicProduct conjunction and implication,
      CenterAverage defuzzifier);
    * `"mamdani"` — ch.4 §II: the fuzzylite defaults of its ref. [32], minimum
      conjunction and implication, maximum aggregation, centroid defuzzifier.

    Only public names are used: `from ds_jax import fuzzy` and `ds_jax.fuzzy.thesis`.
    """),
    code('''
    import os
    import pathlib

    import jax
    import jax.numpy as jnp
    import matplotlib.pyplot as plt
    import numpy as np

    jax.config.update("jax_enable_x64", True)   # float64: parity with fuzzylite (C++ double)

    from ds_jax import fuzzy
    from ds_jax.fuzzy import thesis

    ''', DATA_HEADER, '''
    print("thesis controllers:", thesis.names())'''),
    md("""
    ## 1. Load a thesis controller, both inference variants

    `thesis.load(name, inference)` reads the shipped `.fll` file (fuzzylite 6 format). The
    membership functions are ch.4 eq.1's pseudo-trapezoids `μ(x; a, b, c, d)` with the
    values of Tables 1–2 (the non-monotonic printed rows are read as sign typos, see
    `docs/thesis-map.md`). Inputs: Euclidean distance to the goal `de` (eq.2), angular
    error `da` (Alg.1), height error `dz` (eq.3); outputs: `vx`, `wz`, `vz`.
    """),
    code('''
    prod = thesis.load("leader_position")               # ch.4 §III (default)
    mam = thesis.load("leader_position", "mamdani")     # ch.4 §II

    print(f"{prod.name}: {prod.n_rules} rules")
    for var in prod.structure.inputs + prod.structure.outputs:
        terms = ", ".join(t.name for t in var.terms)
        print(f"  {var.name:3s} [{terms}]  {var.description}")'''),
    md("""
    ## 2. Evaluate

    `fuzzy.evaluate(engine, inputs)` takes an `(N, n_inputs)` array (columns in the order
    of `engine.input_names`) and returns `(N, n_outputs)`. Three situations: the goal 4 m
    away and 30° to the left and 1 m up; the goal 1 m away but behind; the goal 10 m ahead
    and 5 m below.
    """),
    code('''
    x = np.array([[4.0, 30.0, 1.0],
                  [1.0, -120.0, 0.0],
                  [10.0, 0.0, -5.0]])
    y_prod = fuzzy.evaluate(prod, x)
    y_mam = fuzzy.evaluate(mam, x)

    print("inputs (de, da, dz)     product (vx, wz, vz)       mamdani (vx, wz, vz)")
    for xi, a, b in zip(x, y_prod, y_mam):
        print(f"{xi!s:22s} {np.round(a, 3)!s:26s} {np.round(b, 3)!s}")'''),
    md("""
    ## 3. Membership functions (Tables 1–2)

    `fuzzy.membership(kind, p, x)` evaluates one term; `engine.params.inputs[i].terms[j]`
    is that term's parameter vector (for a Trapezoid: `a, b, c, d` and the height).
    """),
    code('''
    membership = jax.jit(fuzzy.membership, static_argnums=0)   # one compile per term kind


    def draw_variable(ax, var, vparams):
        lo, hi = np.asarray(vparams.range)
        xs = np.linspace(lo, hi, 801)
        for term, p in zip(var.terms, vparams.terms):
            ax.plot(xs, membership(term.kind, p, xs), label=term.name)
        ax.set_title(var.name)
        ax.set_ylim(-0.05, 1.05)
        ax.legend(fontsize=7, loc="center right")


    fig, axes = plt.subplots(2, 3, figsize=(12, 5.5), constrained_layout=True)
    S, P = prod.structure, prod.params
    for ax, var, vp in zip(axes[0], S.inputs, P.inputs):
        draw_variable(ax, var, vp)
    for ax, var, vp in zip(axes[1], S.outputs, P.outputs):
        draw_variable(ax, var, vp)
    axes[0, 0].set_ylabel("membership (inputs)")
    axes[1, 0].set_ylabel("membership (outputs)")
    plt.show()'''),
    md("""
    ## 4. Control surfaces (Fig. 4), product vs Mamdani

    `fuzzy.make_inference(engine)` returns a jitted, pure `f(params, x)` for ONE input
    vector; `jax.vmap(f, in_axes=(None, 0))` evaluates a whole grid in one call. Fig. 4
    shows `vx` and `wz` over (`de`, `da`); here `dz = 0`.
    """),
    code('''
    de, da = np.meshgrid(np.linspace(0.0, 8.0, 41), np.linspace(-180.0, 180.0, 41))
    grid = jnp.asarray(np.stack([de.ravel(), da.ravel(), np.zeros(de.size)], axis=1))

    surfaces = {}
    for label, eng in (("product", prod), ("mamdani", mam)):
        batch = jax.jit(jax.vmap(fuzzy.make_inference(eng), in_axes=(None, 0)))
        surfaces[label] = np.asarray(batch(eng.params, grid)).reshape(*de.shape, -1)

    fig = plt.figure(figsize=(12, 8.5), constrained_layout=True)
    for row, label in enumerate(surfaces):
        for col, out in enumerate(("vx", "wz")):
            ax = fig.add_subplot(2, 2, 2 * row + col + 1, projection="3d")
            Z = surfaces[label][..., prod.output_index(out)]
            ax.plot_surface(de, da, Z, cmap="viridis", linewidth=0)
            ax.set_xlabel("de [m]")
            ax.set_ylabel("da [deg]")
            ax.set_zlabel(out)
            ax.set_title(f"{out} — {label}")
    plt.show()

    diff = surfaces["product"] - surfaces["mamdani"]
    for k, out in enumerate(prod.output_names):
        print(f"{out}: max |product - mamdani| = {np.abs(diff[..., k]).max():.3f}")'''),
    md("""
    ## 5. A parameter sweep with `jax.vmap`

    Because the parameters are a pytree, a sweep is a function of the swept value that
    builds the parameters and evaluates the engine — vmapped. Here the right foot `d` of
    the `de` term `A3` (Table 1: `a, b, c, d = 2, 3, 3, 5` m, "near the goal") is scaled by
    0.7…1.4, and `vx(de)` is evaluated along `da = dz = 0` for every value: 8 parameter
    sets × 161 inputs in one compiled call.
    """),
    code('''
    f = fuzzy.make_inference(prod)
    i_de = prod.input_index("de")
    j_a3 = [t.name for t in prod.structure.inputs[i_de].terms].index("A3")
    K_D = 3                                      # vertex index: a, b, c, d -> 3 is d


    def with_vertex(params, value, i=i_de, j=j_a3, k=K_D):
        """params with vertex k of term j of input i set to value (pure, traceable)."""
        var = params.inputs[i]
        terms = list(var.terms)
        terms[j] = jnp.asarray(terms[j]).at[k].set(value)
        inputs = list(params.inputs)
        inputs[i] = var._replace(terms=tuple(terms))
        return params._replace(inputs=tuple(inputs))


    d0 = float(prod.params.inputs[i_de].terms[j_a3][K_D])
    scales = np.round(np.linspace(0.7, 1.4, 8), 12)   # includes 1.0: the thesis's d
    de_line = jnp.linspace(0.0, 8.0, 161)
    xs = jnp.stack([de_line, jnp.zeros_like(de_line), jnp.zeros_like(de_line)], axis=1)


    def vx_curve(value):
        return jax.vmap(f, in_axes=(None, 0))(with_vertex(prod.params, value), xs)[:, 0]


    sweep = jax.jit(jax.vmap(vx_curve))          # (n_values,) -> (n_values, 161)
    V = np.asarray(sweep(jnp.asarray(scales * d0)))
    base = V[np.flatnonzero(scales == 1.0)[0]]

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4), constrained_layout=True)
    colors = plt.cm.coolwarm(np.linspace(0, 1, len(scales)))
    for s, v, c in zip(scales, V, colors):
        ax1.plot(de_line, v, color=c, label=f"d = {s * d0:.2f} m")
        ax2.plot(de_line, v - base, color=c)
    ax1.set_xlabel("de [m]")
    ax1.set_ylabel("vx [m/s]")
    ax1.set_title("vx along da = dz = 0, A3's d swept")
    ax1.legend(fontsize=7)
    ax2.set_xlabel("de [m]")
    ax2.set_ylabel("vx - vx(thesis d = 5 m)")
    ax2.set_title("change of the output")
    plt.show()'''),
    md("""
    ## 6. `jax.grad` of an output with respect to the term parameters

    `jax.grad` of `vx` with respect to the whole `EngineParams` pytree gives, in one
    call, the sensitivity of the output to every vertex, range and rule weight. At
    `de = 4 m` (halfway down A3's right slope and up A4's left slope) only the vertices
    of those two `de` terms move `vx`; the derivative with respect to A3's `d` is checked
    against a central finite difference of the swept function above. (The backward pass
    of this 60-rule engine takes about 10 s to compile on a CPU; it is compiled once.)
    """),
    code('''
    x0 = jnp.array([4.0, 0.0, 0.0])
    grad_vx = jax.jit(jax.grad(lambda p, x: f(p, x)[0]))
    G = grad_vx(prod.params, x0)                 # an EngineParams, like prod.params

    g = float(G.inputs[i_de].terms[j_a3][K_D])
    h = 1e-5
    fd = (float(f(with_vertex(prod.params, d0 + h), x0)[0])
          - float(f(with_vertex(prod.params, d0 - h), x0)[0])) / (2 * h)
    print(f"d vx / d (A3.d) at de = 4 m: grad {g:.6f}, finite difference {fd:.6f} [1/s]")

    names, values = [], []
    for term, gt in zip(prod.structure.inputs[i_de].terms, G.inputs[i_de].terms):
        for k, vertex in enumerate("abcd"):
            names.append(f"{term.name}.{vertex}")
            values.append(float(gt[k]))
    plt.figure(figsize=(7, 3))
    plt.bar(names, values)
    plt.xticks(rotation=90)
    plt.ylabel("d vx / d vertex [1/s]")
    plt.title("gradient of vx w.r.t. the de vertices at de = 4 m (product)")
    plt.show()'''),
    md("""
    ## 7. Any fuzzylite engine from FLL text

    `fuzzy.load_fll` reads fuzzylite's FLL (5.x and 6.x dialects) from a path or from
    text; `fuzzy.write_fll` writes it back at full precision. A small Mamdani engine
    written inline:
    """),
    code('''
    FLL = """\\
    Engine: fan
    InputVariable: temperature
      range: 10.000 40.000
      term: cold Trapezoid 10.000 10.000 16.000 22.000
      term: warm Triangle 18.000 24.000 30.000
      term: hot Trapezoid 26.000 32.000 40.000 40.000
    OutputVariable: speed
      range: 0.000 1.000
      aggregation: Maximum
      defuzzifier: Centroid 200
      default: 0.000
      term: slow Triangle 0.000 0.000 0.500
      term: medium Triangle 0.250 0.500 0.750
      term: fast Triangle 0.500 1.000 1.000
    RuleBlock: rules
      conjunction: Minimum
      disjunction: Maximum
      implication: Minimum
      rule: if temperature is cold then speed is slow
      rule: if temperature is warm then speed is medium
      rule: if temperature is hot then speed is fast
    """
    fan = fuzzy.load_fll(FLL)
    t = np.linspace(10.0, 40.0, 121)
    speed = fuzzy.evaluate(fan, t[:, None])[:, 0]
    again = fuzzy.load_fll(fuzzy.write_fll(fan))          # round trip through FLL text
    print("round trip identical:", np.array_equal(speed, fuzzy.evaluate(again, t[:, None])[:, 0]))

    plt.figure(figsize=(5, 3))
    plt.plot(t, speed)
    plt.xlabel("temperature")
    plt.ylabel("speed")
    plt.title("inline FLL engine")
    plt.show()'''),
    md("""
    ## 8. Against fuzzylite's own reference outputs

    fuzzylite ships each example engine with its outputs (`.fld`). When the data folder is
    present, `SimpleDimmer` from fuzzylite 6.0 is evaluated on the 1024 reference inputs
    (`docs/fuzzy.md`: every reference of fuzzylite 5.1, 6.0 and 7.0 is reproduced).
    """),
    code('''
    REF = DATA / "fuzzylite" / "fuzzylite-6.0" / "mamdani"
    if have(REF / "SimpleDimmer.fll", REF / "SimpleDimmer.fld"):
        dimmer = fuzzy.load_fll(REF / "SimpleDimmer.fll")
        names, table = fuzzy.read_fld(REF / "SimpleDimmer.fld")
        n_in = len(dimmer.input_names)
        got = fuzzy.evaluate(dimmer, table[:, :n_in], nan_policy="propagate")
        ref = table[:, n_in:]
        both_nan = np.isnan(got) & np.isnan(ref)
        err = np.where(both_nan, 0.0, np.abs(got - ref))
        print(f"{names}: {len(table)} rows, max |ds_jax - fuzzylite| = {err.max():.2e}")'''),
]


# ------------------------------------------------------------------------------------ 02


NB02 = [
    md("""
    # 02 — Tank inspection: from one observation point to a confidence map

    Thesis ch.3 (*Intelligent environment recognition and prediction for NDT inspection
    through autonomous climbing robot*): the AIR-1 robot climbs to a *standard observation
    point* inside a spherical LPG vessel, measures part of the shell with five range
    sensors, fuses the points, fits the sphere, predicts the plates and weld beads, wraps
    the sphere in a grid of voxels and gives every voxel a confidence degree.

    Here every step runs on a simulated **10 m tank** (radius 5 m, resting on z = 0), then a
    batch of tanks of different diameters runs through the whole pipeline in one
    `jax.vmap`. Only public names of `ds_jax.tank` are used (see `docs/tank.md`).
    """),
    md("""
    Section 9 distils the voxel-confidence FIS into the thesis's 4-6-1 net (ch.3 §4.6,
    Fig. 14) with `ds_jax.nets`.
    """),
    code('''
    import time

    import jax
    import matplotlib.pyplot as plt
    import numpy as np
    from scipy.spatial import cKDTree

    jax.config.update("jax_enable_x64", True)   # the sphere fit resolves mm on a 5 m radius

    from ds_jax import tank

    RADIUS = 5.0                                 # 10 m diameter [m]
    CENTER = np.array([0.0, 0.0, RADIUS])        # resting on z = 0
    OUTLIERS = 0.05                              # 5 % of the rays return in front of the wall
    print("sources (Table 1):", list(tank.SENSORS))'''),
    md("""
    ## 1. The robot at its observation point, the tank's true welds

    `tank.shell_pose(center, radius, polar, azimuth)` puts the robot on the inside of the
    shell, `polar` radians up from the bottom; the thesis's robot stood 3.93 m (along the
    shell) from the bottom (ch.3 Table 3), so `polar = 3.93 / r`. The simulated tank has
    the eq.10–11 courses with the bottom seam `z4` at the pipeline's default seam fraction,
    and weld beads (3 cm × 4 mm) on every plate boundary (`tank.weld_set`); those beads are
    what the scans see.
    """),
    code('''
    pos, rpy = tank.shell_pose(CENTER, RADIUS, 3.93 / RADIUS, 0.0)
    z4_true = CENTER[2] - tank.TankSetup().seam_fraction * RADIUS
    true_layout = tank.course_layout(CENTER, RADIUS, z4_true)
    true_welds = tank.weld_set(true_layout)
    print("robot at", np.round(np.asarray(pos), 3), "m; rpy", np.round(np.asarray(rpy), 3), "rad")
    print("sphere type:", tank.sphere_type(2 * RADIUS))
    print("true seams z1..z4 [m]:", np.round(np.asarray(true_layout.z), 3))
    print("weld beads:", int(np.asarray(true_welds.mask).sum()))'''),
    md("""
    ## 2. Multi-measuring (ch.3 §3 Table 1, §4.1–4.2, Figs. 3–4)

    `tank.scan_all` casts the rays of all five sources from one robot pose: the ToF
    camera, scanning range finder and laser on the pitch platform are swept over 0…−15°
    (§4.1), the depth cameras scan once. Every range gets Table 1's error and 5 % of the
    rays an outlier in front of the wall. The imaging sensors are decimated 4× per axis
    (`tank.decimate`) to keep the notebook fast; the call is jitted once.
    """),
    code('''
    SPECS = {name: tank.decimate(spec, 4) if spec.n_h * spec.n_v > 1 and spec.projection == "pinhole"
             else spec for name, spec in tank.SENSORS.items()}
    PITCHES = np.deg2rad([0.0, -5.0, -10.0, -15.0])

    scan_fn = jax.jit(lambda key, p, r: tank.scan_all(
        key, p, r, CENTER, RADIUS, PITCHES, true_welds, specs=SPECS, outlier_rate=OUTLIERS))
    t0 = time.perf_counter()
    scan, source = scan_fn(jax.random.key(0), pos, rpy)
    valid = np.asarray(scan.valid)
    print(f"{valid.sum()} valid of {valid.size} rays ({time.perf_counter() - t0:.1f} s incl. compile)")
    names = {v: k for k, v in tank.SOURCE_IDS.items()}
    src = np.asarray(source)
    for code_, name in names.items():
        print(f"  {name:22s} {np.sum(valid & (src == code_)):6d} points")

    pts = np.asarray(scan.points)
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    for code_, name in names.items():
        m = valid & (src == code_)
        ax.scatter(*pts[m][::3].T, s=1, label=name)
    ax.scatter(*np.asarray(pos), color="k", s=30, label="robot")
    ax.set_xlabel("x [m]"); ax.set_ylabel("y [m]"); ax.set_zlabel("z [m]")
    legend = ax.legend(fontsize=7)
    for handle in legend.legend_handles:
        handle.set_sizes([20])
    ax.set_title("measured points by source")
    plt.show()'''),
    md("""
    ## 3. Relevance and fusion (ch.3 §4.2, Table 2, eq.1)

    `tank.relevance(source, distance)` is the Table 2 rule base (a zero-order TSK engine:
    relevance 0.2…1.0 by source and distance; its `>1`/`<10` headers read as swapped).
    `tank.fuse_measurements` weighs every point with it and fuses the points that fall in
    one 10 cm cell by eq.1, `P = Σ δᵢ Pᵢ / δ_T` with `δ_T = Σ δᵢ`. The result is padded to a
    static `capacity`.
    """),
    code('''
    dist = np.linspace(0.0, 12.0, 241)
    plt.figure(figsize=(6.5, 3.2))
    for name, code_ in tank.SOURCE_IDS.items():
        plt.plot(dist, tank.relevance(np.full(dist.shape, code_), dist), label=name)
    plt.xlabel("distance [m]"); plt.ylabel("relevance δ"); plt.legend(fontsize=7)
    plt.title("Table 2 relevance")
    plt.show()

    fused = tank.fuse_measurements(scan.points, source, scan.range, scan.valid,
                                   cell=0.1, capacity=16384)
    fmask = np.asarray(fused.mask)
    fpts = np.asarray(fused.points)[fmask]
    print(f"{int(fused.n_fused)} fused points from {valid.sum()} measurements "
          f"(mean {np.asarray(fused.count)[fmask].mean():.1f} per cell); "
          f"overflow: {bool(fused.overflow)}")'''),
    md("""
    ## 4. Environment estimation: sphere fit (ch.3 §4.3, eq.5–9 corrected)

    The thesis's linear system (eq.7–8) is dimensionally wrong; `method="kasa"` is its
    corrected form `|p|² = 2 p·c + d`. On the small cap the robot sees (and with outliers
    in front of the wall) it underestimates the radius. `method="robust"` (default: RANSAC
    + one-sided Welsch-weighted Gauss–Newton) does not. Both are weighted by the fused
    relevance, `(AᵀWA)⁻¹AᵀWb`.
    """),
    code('''
    fits = {m: tank.fit_sphere(fused.points, fused.weight, method=m, mask=fused.mask)
            for m in ("kasa", "robust")}
    print("method   radius [m]  radius error [mm]  centre error [mm]")
    for m, fit in fits.items():
        r_err = 1e3 * (float(fit.radius) - RADIUS)
        c_err = 1e3 * np.linalg.norm(np.asarray(fit.center) - CENTER)
        print(f"{m:8s} {float(fit.radius):10.4f} {r_err:18.1f} {c_err:18.1f}")
    fit = fits["robust"]'''),
    md("""
    ## 5. Features: courses, plates, weld beads (ch.3 §4.4, eq.10–11, Fig. 9)

    `tank.course_layout(center, radius, z4)` gives the four seams `z1..z4` and the five
    course heights `h1..h5` of eq.10–11 (with `H = |z4 − c_z|`, erratum 3) on the
    **estimated** sphere; `z4` is the bottom seam observed from the standard observation
    point (§4.1, found by `tank.search_observation_point` on depth images; here the true
    seam plus a 1 cm ToF error). `tank.weld_set` places the predicted weld beads on the
    plate boundaries.
    """),
    code('''
    z4_measured = z4_true + 0.01 * float(jax.random.normal(jax.random.key(1)))
    layout = tank.course_layout(fit.center, fit.radius, z4_measured)
    welds = tank.weld_set(layout)
    print("type:", tank.SPHERE_TYPES[int(layout.kind)])
    print("seams z1..z4 [m]: ", np.round(np.asarray(layout.z), 3), " (true",
          np.round(np.asarray(true_layout.z), 3), ")")
    print("courses h1..h5 [m]:", np.round(np.asarray(layout.h), 3),
          f" sum = {float(np.sum(layout.h)):.3f} = 2 r")
    print("predicted weld beads:", int(np.asarray(welds.mask).sum()))'''),
    md("""
    ## 6. Predicted occupancy grid (ch.3 §4.5, Alg.1 corrected)

    `tank.predicted_grid(center, radius, vs, capacity)` wraps the estimated sphere in
    near-uniform voxels (erratum 2: ring radius √(r² − (z − c_z)²) and round(2πr·cosφ/vs)
    voxels per ring; 7900 voxels on the 10 m tank at vs = 0.2 m, thesis 7926).
    `tank.label_grid` gives each voxel its course and whether it touches a weld bead.
    """),
    code('''
    VS = 0.2
    cap = tank.grid_capacity(RADIUS + 0.5, VS)
    grid = tank.predicted_grid(fit.center, fit.radius, VS, cap)
    labels = tank.label_grid(grid, layout, welds)
    gmask = np.asarray(grid.mask)
    gpts = np.asarray(grid.points)[gmask]
    course = np.asarray(labels.course)[gmask]
    weld = np.asarray(labels.weld)[gmask]
    print(f"{int(grid.n)} voxels (capacity {cap}); {weld.sum()} touch a weld bead")

    fig, ax = plt.subplots(figsize=(6.5, 6))
    front = gpts[:, 1] < 0                      # the half facing the viewer
    COURSES = ("h1 upper head", "h2 upper shell", "h3 equator", "h4 bottom shell", "h5 bottom head")
    for k, label in enumerate(COURSES, start=1):
        m = front & (course == k)
        ax.scatter(gpts[m, 0], gpts[m, 2], s=4, label=label)
    ax.scatter(gpts[front & weld, 0], gpts[front & weld, 2], c="k", s=2, label="touches a weld")
    for z in np.asarray(layout.z):
        ax.axhline(z, color="grey", lw=0.5)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]"); ax.set_ylabel("z [m]")
    ax.set_title("predicted voxels (y < 0) by course; seams z1..z4")
    ax.legend(loc="center left", bbox_to_anchor=(1.0, 0.5), markerscale=3)
    plt.show()'''),
    md("""
    ## 7. Confidence degree (ch.3 §4.6, Figs. 11–13)

    A voxel is *observed* when a fused point lies in it (here: the nearest voxel centre
    within one voxel size, by a k-d tree). `tank.voxel_confidence` gives observed voxels
    1 and every other voxel the fuzzy model's confidence from the share of observed voxels
    in its neighbourhood, its distance to the nearest observed voxel and the tank radius
    (the designed FIS of `docs/tank.md`, erratum 8).
    """),
    code('''
    d, idx = cKDTree(gpts).query(fpts)
    observed_valid = np.zeros(len(gpts), bool)
    observed_valid[idx[d < VS]] = True
    observed = np.zeros(cap, bool)
    observed[np.flatnonzero(gmask)] = observed_valid
    print(f"observed share: {observed_valid.mean():.1%} of the voxels")

    conf = np.asarray(tank.voxel_confidence(grid.points, grid.mask, observed, fit.radius))[gmask]
    print(f"confidence of unobserved voxels: {conf[~observed_valid].min():.3f} .. "
          f"{conf[~observed_valid].max():.3f}")

    fig = plt.figure(figsize=(13, 5.5), constrained_layout=True)
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    sc = ax.scatter(*gpts.T, c=conf, cmap="RdYlGn", vmin=0, vmax=1, s=3)
    ax.scatter(*np.asarray(pos), color="k", s=40)
    ax.set_xlabel("x [m]"); ax.set_ylabel("y [m]"); ax.set_zlabel("z [m]")
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=15, azim=25)              # looking from the robot's side (+x)
    ax.set_title("voxel confidence (robot in black)")
    ax2 = fig.add_subplot(1, 2, 2)              # the shell unrolled: azimuth vs height
    rel = gpts - np.asarray(fit.center)
    ax2.scatter(np.degrees(np.arctan2(rel[:, 1], rel[:, 0])), gpts[:, 2], c=conf,
                cmap="RdYlGn", vmin=0, vmax=1, s=4)
    ax2.plot(0.0, float(pos[2]), "k^", ms=8, label="robot")
    ax2.set_xlabel("azimuth [deg]"); ax2.set_ylabel("z [m]"); ax2.legend()
    ax2.set_title("the same, unrolled")
    fig.colorbar(sc, ax=ax2, label="confidence")
    plt.show()'''),
    md("""
    ## 8. A batch of tanks: the whole pipeline under `jax.vmap` (ch.3 §4–5)

    `tank.make_tank_pipeline(TankSetup(...))` returns `run(key, case)` for ONE tank — all
    of the steps above — and `jax.jit(jax.vmap(run))` runs a batch of `TankCase`s (radius,
    centre, placement, noise, outlier rate) in one program. Six diameters from 6 m to the
    thesis's 18.25 m, without and with 5 % outliers; sensors decimated 8× and voxels of
    0.4 m so that the batch stays small (`TankSetup()` defaults: 4× and 0.2 m).

    The program is compiled ahead of time (`.lower(...).compile()`), so the compile time
    (paid once per `TankSetup` and batch size) is reported apart from the run time.
    """),
    code('''
    setup = tank.TankSetup(decimation=8, vs=0.4, max_radius=9.125, fuse_capacity=16384)
    run = jax.jit(jax.vmap(tank.make_tank_pipeline(setup)))

    radii = np.array([3.0, 4.0, 5.0, 6.5, 8.0, 9.125])
    rates = (0.0, 0.05)
    cases = tank.stack_cases([tank.tank_case(r, outlier_rate=q) for q in rates for r in radii])
    keys = jax.random.split(jax.random.key(2), len(radii) * len(rates))

    t0 = time.perf_counter()
    compiled = run.lower(keys, cases).compile()
    print(f"compiled for {len(keys)} tanks in {time.perf_counter() - t0:.1f} s")'''),
    code('''
    t0 = time.perf_counter()
    res = jax.block_until_ready(compiled(keys, cases))
    print(f"{len(keys)} tanks in {time.perf_counter() - t0:.2f} s; "
          f"fusion overflow: {bool(np.any(res.fused_overflow))}")

    r_err = 1e3 * np.asarray(res.radius_error).reshape(len(rates), -1)
    c_err = 1e3 * np.asarray(res.center_error).reshape(len(rates), -1)
    share = np.asarray(res.observed_share).reshape(len(rates), -1)

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6), constrained_layout=True)
    for k, q in enumerate(rates):
        lab = f"{q:.0%} outliers"
        axes[0].plot(2 * radii, r_err[k], "o-", label=lab)
        axes[1].plot(2 * radii, c_err[k], "o-", label=lab)
        axes[2].plot(2 * radii, 100 * share[k], "o-", label=lab)
    axes[0].axhline(0, color="grey", lw=0.5)
    for ax, yl in zip(axes, ("radius error [mm]", "centre error [mm]", "observed voxels [%]")):
        ax.set_xlabel("tank diameter [m]")
        ax.set_ylabel(yl)
        ax.legend()
    axes[0].set_title("robust fit, one observation point")
    plt.show()'''),
    md("""
    ## 9. Distillation: the confidence FIS as a 4-6-1 net (ch.3 §4.6, Fig. 14, eq.12–13)

    The thesis replaces the per-voxel fuzzy confidence by a multilayer perceptron trained
    on the FIS's outputs (4 inputs, 6 tansig hidden neurons, 1 linear output; MATLAB, a
    70/15/15 split, MSE 8.21e-4 / 8.21e-4 / 8.16e-4 on train / validation / test).

    Here the teacher is `tank.confidence_engine()` (inputs `share`, `neighbourhood`,
    `distance` [m], `radius` [m]; output the confidence in [0, 1]) evaluated by
    `fuzzy.evaluate` on inputs drawn uniformly in its input ranges; `ds_jax.nets` trains
    the student: `split_indices` (70/15/15), `TrainConfig` (Adam, cosine decay, early
    stopping on the validation MSE) and `fit_mlp`, two seeds trained in one vmapped
    program. A tiny run (2000 rows, ≤ 25 epochs); `ds-jax distil` trains on the thesis's
    40-experiment data set.
    """),
    code('''
    from ds_jax import fuzzy, nets

    teacher = tank.confidence_engine()
    lo = np.array([float(v.range[0]) for v in teacher.params.inputs])
    hi = np.array([float(v.range[1]) for v in teacher.params.inputs])
    print("teacher inputs [low, high]:", {n: (float(a), float(b))
                                          for n, a, b in zip(teacher.input_names, lo, hi)})

    rng = np.random.default_rng(0)
    X = rng.uniform(lo, hi, size=(2000, len(lo)))
    Y = np.asarray(fuzzy.evaluate(teacher, X))[:, 0]
    split = nets.split_indices(len(X), seed=0)           # 70 / 15 / 15 % of the rows
    config = nets.TrainConfig(hidden=(6,), activation="tanh", epochs=25, batch_size=64,
                              learning_rate=3e-2, final_learning_rate=1e-3, patience=8,
                              checkpoint_every=25)
    t0 = time.perf_counter()
    res = nets.fit_mlp(X, Y, split, config, seeds=(0, 1))
    print(f"net {res.params.sizes}, {res.epochs_run} epochs, best seed {res.seeds[res.best_seed]}"
          f" ({time.perf_counter() - t0:.1f} s incl. compilation)")
    for name, idx, thesis_mse in zip(("train", "validation", "test"), split,
                                     (8.21e-4, 8.21e-4, 8.16e-4)):
        print(f"  {name:10s} MSE {nets.mse(res.params, X[idx], Y[idx]):.2e}  (thesis {thesis_mse:.2e})")'''),
    code('''
    d = np.linspace(lo[2], hi[2], 200)                   # distance to the nearest observed voxel
    fig, axes = plt.subplots(1, 2, figsize=(12, 3.8), constrained_layout=True)
    for share in (0.2, 0.5, 0.8):
        rows = np.column_stack([np.full_like(d, share), np.full_like(d, 2.5), d,
                                np.full_like(d, 5.0)])
        line, = axes[0].plot(d, np.asarray(fuzzy.evaluate(teacher, rows))[:, 0],
                             label=f"FIS, share {share}")
        axes[0].plot(d, np.asarray(nets.mlp_apply(res.params, rows))[:, 0], "--",
                     color=line.get_color(), label=f"net, share {share}")
    axes[0].set_xlabel("distance to the nearest observed voxel [m]")
    axes[0].set_ylabel("confidence"); axes[0].legend(fontsize=7, ncol=2)
    axes[0].set_title("teacher (FIS) vs student (net); neighbourhood 2.5, radius 5 m")
    best = res.best_seed
    axes[1].semilogy(np.asarray(res.state.train_loss[best]), label="train (minibatch mean)")
    axes[1].semilogy(np.asarray(res.state.val_loss[best]), label="validation")
    axes[1].set_xlabel("epoch"); axes[1].set_ylabel("MSE during training"); axes[1].legend()
    axes[1].set_title("learning curves of the best seed")
    plt.show()'''),
]


# ------------------------------------------------------------------------------------ 03


NB03 = [
    md("""
    # 03 — The quadral-fuzzy fleet: a flight on the thesis course and a small sweep

    Thesis ch.4 (*A quadral-fuzzy control approach to flight formation by a fleet of
    unmanned aerial vehicles*): a leader and three workers fly in formation; the leader
    steers to the goal (position control, Tables 1–2) and around obstacles seen by its
    SR4000 depth camera (obstacle avoidance, Table 3), the workers keep their formation
    slots (worker controllers, §III-B), a formation-deviation FIS swings the formation
    (§III-D.3) and a self-preservation layer keeps every drone out of danger (§III-C).
    The thesis's result (§IV, Figs. 14–15): no collision, worker–leader distances within
    20 cm of the formation.

    This notebook flies the fleet on the Fig.14-like course with the **kinematic** model
    (commanded velocities integrated directly; `ds-jax reproduce` flies the MJX
    quadrotors) and a 4×-decimated SR4000 (44 × 36 rays), for the first 30 s of the
    course only, so that it runs in CI. Names used: `from ds_jax import fleet` and the
    study helpers of `ds_jax.fleet.study` (variants, flights, Fig.14/15 figures).
    """),
    code('''
    import time

    import jax
    import jax.numpy as jnp
    import matplotlib.patches as mpatches
    import matplotlib.pyplot as plt
    import numpy as np

    jax.config.update("jax_enable_x64", True)

    from ds_jax import fleet
    from ds_jax.fleet import study

    params, cfg = fleet.default_params(), fleet.default_config()
    print("engines:", fleet.ENGINES)
    print("worker slots (cruiser formation) relative to the leader [m]:")
    print(np.asarray(cfg.vd_cruiser))'''),
    md("""
    ## 1. One control step of the fuzzy layer

    `fleet.fleet_commands(params, cfg, drones, goal, obstacles)` maps the fleet's state to
    velocity commands `(vx, vy, vz, wz)` in each drone's heading frame (m/s, rad/s): the
    leader from its goal and the obstacle points it sees, the workers from their slots.
    The four drones hover in the cruiser formation (the workers in their slots: zero
    commands) with the goal 20 m ahead, first with nothing in sight, then with one
    obstacle point 1.2 m ahead of the leader, closer than the `switch_distance` at which
    the leader hands over from position control to obstacle avoidance (it stops, sidesteps
    and climbs; the workers' slots move with the formation's new mode).
    """),
    code('''
    drones = fleet.DroneObs(pos=jnp.array([[0., 0, 2], [-1.5, 0, 2], [-1.5, 1.5, 2], [-1.5, -1.5, 2]]),
                            rpy=jnp.zeros((4, 3)), vel=jnp.zeros((4, 4)))
    print(f"switch_distance = {float(cfg.switch_distance)} m")
    for obstacles in (jnp.zeros((0, 3)), jnp.array([[1.2, 0.2, 2.0]])):
        cmd, info = fleet.fleet_commands(params, cfg, drones, goal=jnp.array([20., 0, 2]),
                                         obstacles=obstacles)
        print(f"{len(obstacles)} obstacle point(s): commands (vx, vy, vz, wz) per drone")
        print(np.round(np.asarray(cmd), 3))'''),
    md("""
    ## 2. The Fig.14-like course, flown closed loop

    `fleet.thesis_course(capacity)` is the course of Fig. 14 (start, goal 38 m ahead,
    obstacles padded to `capacity` slots). `study.fly_once(setup, course, variant)` flies
    it with the designed controllers (`"design"`) or the tuned ones (`"tuned"`,
    `study.TUNED`) and returns the flight's metrics, its 0.2 s log (ch.4 §IV: "the
    position of each drone was taken in a rate of 0.2 seconds") and the first call's
    time, compilation included. The setup is the study's CPU batch setup with positions
    logged and a 30 s horizon.
    """),
    code('''
    setup = study.batch_setup(quick=True, gpu=False)._replace(horizon_s=30.0, log_positions=True)
    course = fleet.thesis_course(setup.capacity)
    print(f"{setup.mode} model, sensor {setup.sensor.n_h} x {setup.sensor.n_v} rays, "
          f"{setup.horizon_s:.0f} s; start {np.asarray(course.start)}, goal {np.asarray(course.goal)}, "
          f"{int(np.asarray(course.obstacles.mask).sum())} obstacles")

    metrics, log, first_s, flown_cfg = study.fly_once(setup, course, "design")
    print(f"first flight {first_s:.1f} s incl. compilation")
    for k in ("collisions", "collisions_drone", "collisions_obstacle", "max_distance_deviation_m",
              "deviation_p95_m", "reached_goal"):
        print(f"  {k:26s} {metrics[k]}")
    print(f"  leader at x = {log['pos'][-1, 0, 0]:.1f} m after {log['time'][-1]:.1f} s")'''),
    md("""
    ## 3. Paths (Fig. 14) and the distance deviation (Fig. 15)

    The paths of the four drones in the X-Y (top) and X-Z (side) planes with the obstacles
    in grey, then the deviation `| |w − L| − |slot| |` of each worker from its formation
    distance to the leader over time, against the thesis's 20 cm (samples within 8 s of a
    formation change are left out of the metric: shaded).
    """),
    code('''
    def draw_obstacles(ax, obstacles, j):
        kind, c, h = (np.asarray(a) for a in (obstacles.kind, obstacles.center, obstacles.half_size))
        for k in np.flatnonzero(np.asarray(obstacles.mask)):
            if kind[k] == fleet.SPHERE:
                ax.add_patch(mpatches.Circle((c[k, 0], c[k, j]), h[k, 0], color="0.6"))
            else:
                ax.add_patch(mpatches.Rectangle((c[k, 0] - h[k, 0], c[k, j] - h[k, j]),
                                                2 * h[k, 0], 2 * h[k, j], color="0.6"))

    names = ("leader", "middle", "left", "right")
    fig, axes = plt.subplots(2, 1, figsize=(12, 6.5), sharex=True, constrained_layout=True)
    for ax, j, label in ((axes[0], 1, "y [m]"), (axes[1], 2, "z [m]")):
        draw_obstacles(ax, course.obstacles, j)
        for i, name in enumerate(names):
            ax.plot(log["pos"][:, i, 0], log["pos"][:, i, j], label=name)
        ax.plot(*np.asarray(course.goal)[[0, j]], "r*", ms=12)
        ax.set_ylabel(label); ax.set_aspect("equal", adjustable="datalim"); ax.grid(alpha=0.3)
    axes[0].set_title("X-Y plane (top view)"); axes[1].set_title("X-Z plane (side view)")
    axes[1].set_xlabel("x [m]"); axes[0].legend(ncol=4, fontsize=8)
    plt.show()

    fig, ax = plt.subplots(figsize=(12, 3.2), constrained_layout=True)
    for w in range(log["deviation"].shape[1]):
        ax.plot(log["time"], log["deviation"][:, w], color=f"C{w + 1}", label=names[w + 1])
    ax.axhline(study.THESIS["max_deviation_m"], color="r", ls="--", label="thesis 0.20 m")
    ax.fill_between(log["time"], 0, 1, where=log["transition"], color="0.85",
                    transform=ax.get_xaxis_transform(), label="formation change (excluded)")
    ax.set_xlabel("time [s]"); ax.set_ylabel("distance deviation [m]"); ax.legend(ncol=5, fontsize=8)
    plt.show()'''),
    md("""
    ## 4. A small sweep: the leader's switch distance

    The leader switches from position control to obstacle avoidance when an obstacle is
    closer than `switch_distance` (m; `FleetConfig`). The same compiled flight is flown at
    three values (the settings are arguments of the program: no recompilation), through
    `study.fly_once(..., overrides={name: value})` (names as in `ds-jax fleet sweep
    --axis`, e.g. `mf:deviation.out0` scales the deviation FIS's first output sets).
    `ds-jax fleet sweep` runs such grids over batches of random courses in one vmapped
    program.
    """),
    code('''
    values = (1.5, 2.0, 2.5)
    rows = []
    t0 = time.perf_counter()
    for v in values:
        m, lg, _, _ = study.fly_once(setup, course, "design", overrides={"switch_distance": v})
        rows.append((v, m["collisions"], m["max_distance_deviation_m"], m["deviation_p95_m"],
                     float(lg["pos"][-1, 0, 0])))
    print(f"{len(values)} flights in {time.perf_counter() - t0:.1f} s")
    print("switch [m]  collisions  max deviation [m]  p95 deviation [m]  leader x [m]")
    for r in rows:
        print(f"{r[0]:10.1f}  {r[1]:10d}  {r[2]:17.3f}  {r[3]:17.3f}  {r[4]:12.1f}")

    fig, ax = plt.subplots(figsize=(5.5, 3.2), constrained_layout=True)
    ax.plot(values, [r[2] for r in rows], "o-", label="max")
    ax.plot(values, [r[3] for r in rows], "s-", label="p95")
    ax.axhline(0.2, color="r", ls="--", label="thesis 0.20 m")
    ax.set_xlabel("switch_distance [m]"); ax.set_ylabel("distance deviation [m]"); ax.legend()
    plt.show()'''),
    md("""
    ## Next

    * `ds-jax fleet fly --course thesis --mode mjx --out DIR` — the whole course with the
      MJX quadrotors and the full SR4000 (`metrics.json`, Fig.14/15-like plots);
    * `ds-jax fleet sweep --out DIR --axis switch_distance=1.5,2,2.5 --courses 8`;
    * `ds-jax reproduce --only fleet` — the study of the report (design and tuned
      flights, a batch of random courses with 95 % intervals).
    """),
]


# ------------------------------------------------------------------------------------ 04


NB04 = [
    md("""
    # 04 — DeepSpatial: egomotion, tokens, tracking and prediction

    Thesis ch.5 (*Intelligent 3D perception system for semantic description and dynamic
    interaction*, SD2I) and ch.6 (*DeepSpatial*): an RGB-D sensor with a detector turns
    every frame into **tokens** (lexical analysis), follows them over time (syntax
    analysis) and predicts where the moving ones will be (anticipation), compensating the
    sensor's own motion (egomotion).

    1. egomotion from visual odometry on real RGB-D frames (ch.6 §II-B.1, §III-C), against
       the ground-truth trajectory;
    2. YOLOv3-tiny and the lexical analysis on a real Kinect frame of five people
       (ch.5 §3.1, ch.6 §II-B.2, eq.1–5; the top view of Fig. 5b);
    3. tracking and prediction at 1, 3 and 5 s on a synthetic scene (ch.6 eq.9–10
       corrected, §III-D and Fig. 10).

    Only public names of `ds_jax.spatial` are used. Cells that need the data folder
    print a note and skip when it is absent.
    """),
    code('''
    import os
    import pathlib

    import jax
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.patches import Rectangle

    jax.config.update("jax_enable_x64", True)

    from ds_jax import spatial

    ''', DATA_HEADER, '''
    REDWOOD = DATA / "rgbd" / "open3d_testdata" / "RGBD"           # 5 frames + trajectory.log
    PEOPLE = DATA / "external" / "rgbd-people-pcl"                   # one real Kinect frame
    PEOPLE_RGB = PEOPLE / "five_people_rgb.png"
    PEOPLE_DEPTH = PEOPLE / "five_people_depth_mm.png"
    YOLO = DATA / "models" / "yolov3-tiny" / "yolov3-tiny.onnx"
    KINECT = spatial.Intrinsics.preset("primesense")                 # fx = fy = 525, 640x480
    print("data folder:", DATA, "(present)" if DATA.exists() else "(absent)")'''),
    md("""
    ## 1. Redwood RGB-D frames

    `spatial.open_redwood(folder)` opens a Redwood/Open3D folder (`color/`, `depth/`,
    `trajectory.log`) as a lazily read sequence; its `groundtruth` is the camera-to-world
    trajectory. The five frames are synthetic (ICL-NUIM living room), 640×480, 30 Hz.
    """),
    code('''
    if have(REDWOOD):
        seq = spatial.open_redwood(REDWOOD)
        first, last = seq[0], seq[len(seq) - 1]
        print(f"{len(seq)} frames, t = {np.round(seq.timestamps, 3)} s; "
              f"depth {first.depth.dtype} in m, max {np.nanmax(first.depth):.2f} m")
        fig, axes = plt.subplots(1, 3, figsize=(13, 3.3), constrained_layout=True)
        axes[0].imshow(first.rgb); axes[0].set_title("frame 0")
        axes[1].imshow(last.rgb); axes[1].set_title(f"frame {len(seq) - 1}")
        im = axes[2].imshow(first.depth, cmap="magma"); axes[2].set_title("depth 0 [m]")
        fig.colorbar(im, ax=axes[2])
        for ax in axes:
            ax.axis("off")
        plt.show()'''),
    md("""
    ## 2. Egomotion: odometry against the ground truth (ch.6 §II-B.1, §III-C)

    `spatial.odometry_sequence(frames, intrinsics)` runs frame-to-frame RGB-D odometry
    (OpenCV, photometric + ICP) and returns the poses and the sensor's linear and angular
    velocities (in the camera axes of each earlier pose), which the syntax analysis uses
    to compensate the sensor's own motion (erratum 6). `spatial.ate` / `spatial.rpe` are
    evo's absolute and relative trajectory errors; `spatial.velocities_from_poses` gives
    the ground truth's velocities for comparison.
    """),
    code('''
    if have(REDWOOD):
        gt = seq.groundtruth
        odo = spatial.odometry_sequence(seq, spatial.Intrinsics.preset("redwood"),
                                        initial_pose=gt.poses[0])
        est = spatial.Trajectory(odo.timestamps, odo.poses)
        ate = spatial.ate(gt, est, align="none")
        rpe = spatial.rpe(gt, est)
        print("pairs tracked:", odo.success.tolist())
        print(f"ATE rmse {1e3 * ate.stats.rmse:.2f} mm, RPE rmse {1e3 * rpe.stats.rmse:.2f} mm/frame")

        ref = spatial.velocities_from_poses(gt.poses, gt.timestamps)
        v_est, v_ref = np.asarray(odo.egomotion.linear), np.asarray(ref.linear)
        fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 3.8), constrained_layout=True)
        moved_gt = 1e3 * (gt.poses[:, :3, 3] - gt.poses[0, :3, 3])
        moved_est = 1e3 * (odo.poses[:, :3, 3] - odo.poses[0, :3, 3])
        for k, axis in enumerate("xyz"):
            line, = ax1.plot(moved_gt[:, k], "o-", label=f"{axis} truth")
            ax1.plot(moved_est[:, k], "x--", color=line.get_color(), label=f"{axis} odometry")
        ax1.set_xlabel("frame"); ax1.set_ylabel("mm from frame 0 (world frame)")
        ax1.legend(fontsize=7, ncol=3); ax1.set_title("camera position")
        for k, axis in enumerate("xyz"):
            line, = ax2.plot(v_ref[:, k], "o-", label=f"v{axis} truth")
            ax2.plot(v_est[:, k], "x--", color=line.get_color(), label=f"v{axis} odometry")
        ax2.set_xlabel("frame pair"); ax2.set_ylabel("m/s (camera axes of the earlier frame)")
        ax2.legend(fontsize=7, ncol=3); ax2.set_title("sensor linear velocity")
        plt.show()'''),
    md("""
    ## 3. YOLOv3-tiny and the lexical analysis on a real Kinect frame (Fig. 5)

    `spatial.YoloDetector(model.onnx)` runs the thesis's detector (YOLOv3-tiny, COCO-80)
    on onnxruntime — the same code runs on the Jetson without JAX. `spatial.lexical_analysis`
    turns each box into a token (ch.6 eq.1–5 corrected): class, probability, box centre,
    width and height, grey-histogram peak and sum, and the 3D centre from the valid depth
    in the central 20 % window of the box — in the camera frame (`position`) and the
    sensor frame x forward, y left, z up (`position_sensor`). The frame: five people
    walking away down a corridor 1.8–2.7 m from the camera (PCL test data).
    """),
    code('''
    if have(PEOPLE_RGB, PEOPLE_DEPTH, YOLO):
        frame = spatial.read_frame(PEOPLE_RGB, PEOPLE_DEPTH, depth_scale=1000.0)
        det = spatial.YoloDetector(YOLO).detect(frame.rgb)
        tok = spatial.lexical_analysis(frame.depth, frame.rgb, det.boxes, det.scores,
                                       det.classes, KINECT, capacity=16)
        n = len(det.scores)
        P = np.asarray(tok.position_sensor)[:n]
        ok = np.asarray(tok.valid3d)[:n]
        print(" k class   prob   centre (u, v)   x fwd  y left  z up [m]")
        for k in range(n):
            u, v = np.asarray(tok.center)[k]
            print(f"{k:2d} {det.names[k]:7s} {det.scores[k]:.2f}  ({u:5.0f}, {v:5.0f})  "
                  f"{P[k, 0]:6.2f} {P[k, 1]:6.2f} {P[k, 2]:6.2f}" + ("" if ok[k] else "  no depth"))

        fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(13, 4.5), constrained_layout=True,
                                       gridspec_kw={"width_ratios": [1.4, 1]})
        ax1.imshow(frame.rgb)
        for k, (x0, y0, x1, y1) in enumerate(det.boxes):
            ax1.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, color="lime"))
            ax1.text(x0, y0 - 4, f"{k} {det.names[k]} {det.scores[k]:.2f}", color="lime",
                     fontsize=8)
        ax1.axis("off"); ax1.set_title("YOLOv3-tiny")
        ax2.scatter(P[ok, 1], P[ok, 0], s=60)
        for k in np.flatnonzero(ok):
            ax2.annotate(str(k), (P[k, 1], P[k, 0]), xytext=(5, 5), textcoords="offset points")
        ax2.scatter([0], [0], marker="^", color="k", s=80, label="sensor")
        ax2.set_xlim(2, -2)                         # y left is to the left, as seen
        ax2.set_ylim(-0.2, 3.5)
        ax2.set_xlabel("y (left) [m]"); ax2.set_ylabel("x (forward) [m]")
        ax2.set_aspect("equal"); ax2.grid(True); ax2.legend()
        ax2.set_title("top view of the tokens' 3D centres")
        plt.show()'''),
    md("""
    ## 4. Tracking a synthetic scene

    The thesis's syntax analysis matches "the same token" in two frames by class and
    distance only (ch.6 §II-B.3; `spatial.syntax_sequence` implements both thesis
    matchers). `spatial.track` is ds_jax's tracker for the same job with memory: one
    constant-acceleration Kalman filter per object, gated greedy assignment, the sensor's
    egomotion applied before association; the whole sequence is one `lax.scan`.

    The scene: a still sensor and three people walking at constant velocity for 4 s at
    10 Hz — one straight at the sensor, one across, one slowly — detections with 3 cm
    noise per axis. The targets do not accelerate, so the
    tracker's white-jerk density is lowered from its walking-people default.
    """),
    code('''
    rng = np.random.default_rng(0)
    DT, N = 0.1, 40
    ts = np.arange(N) * DT
    p0 = np.array([[6.0, 1.5, 0.0], [4.0, -3.0, 0.0], [8.0, 0.5, 0.0]])     # m, sensor frame
    vel = np.array([[-0.9, -0.225, 0.0], [0.0, 0.9, 0.0], [-0.2, 0.0, 0.0]])  # m/s
    truth = p0[None] + ts[:, None, None] * vel[None]                         # (N, 3, 3)
    detections = truth + rng.normal(0.0, 0.03, truth.shape)
    classes = np.zeros((N, 3), int)                                          # all "person"

    params = spatial.TrackerParams(meas_std=0.03, jerk_psd=0.05)
    out, final = spatial.track(detections, classes, ts, params=params, capacity=8)
    out = jax.tree.map(np.asarray, out)

    fig, ax = plt.subplots(figsize=(6, 5))
    for slot in range(out.track_id.shape[1]):
        alive = out.confirmed[:, slot]
        if alive.any():
            ax.plot(out.position[alive, slot, 1], out.position[alive, slot, 0], "-",
                    lw=2, label=f"track {out.track_id[alive, slot][-1]}")
    ax.plot(detections[..., 1], detections[..., 0], "k.", ms=2)
    ax.scatter([0], [0], marker="^", color="k", s=80)
    ax.set_xlim(3.5, -3.5); ax.set_aspect("equal"); ax.grid(True)
    ax.set_xlabel("y (left) [m]"); ax.set_ylabel("x (forward) [m]")
    ax.legend(); ax.set_title("detections (dots) and confirmed tracks")
    plt.show()

    last = jax.tree.map(lambda a: a[-1], out)
    for slot in np.flatnonzero(last.confirmed):
        print(f"track {last.track_id[slot]}: speed {last.speed[slot]:.2f} m/s, "
              f"direction {np.degrees(last.direction[slot]):6.1f} deg")
    print("true speeds:", np.round(np.linalg.norm(vel, axis=1), 2), "m/s")'''),
    md("""
    ## 5. Prediction at 1, 3 and 5 s and collision alerts (ch.6 eq.9–10, §IV, Fig. 10)

    `spatial.predict` forecasts every object at the horizons (default 1, 3, 5 s; ch.5 used
    0.5 and 1 s, `spatial.CH5_HORIZONS`) from its position, speed, tangential acceleration
    and direction, relative to the sensor's own predicted motion (eq.9–10 corrected), and
    applies the ch.6 §IV rules: record a predicted collision, stop for one that is not
    exempt. The targets move at constant velocity, so the constant-velocity forecast
    (acceleration 0) is shown against the true future positions.
    """),
    code('''
    mask = last.confirmed
    pred = spatial.predict(last.position, last.speed, np.zeros_like(last.speed),
                           last.direction, mask=mask)
    fut = np.asarray(pred.future)                      # (T, H, 3)
    horizons = (1.0, 3.0, 5.0)

    future_truth = truth[-1][None] + np.linspace(0, 5, 11)[:, None, None] * vel[None]
    fig, ax = plt.subplots(figsize=(6.5, 5.5))
    ax.plot(truth[..., 1], truth[..., 0], color="grey", lw=1)
    ax.plot(future_truth[..., 1], future_truth[..., 0], "--", color="grey", lw=1)
    markers = ("o", "s", "D")
    for slot in np.flatnonzero(mask):
        ax.plot(last.position[slot, 1], last.position[slot, 0], "k*", ms=10)
        for h, mk in zip(range(len(horizons)), markers):
            ax.plot(fut[slot, h, 1], fut[slot, h, 0], mk, color=f"C{h}", ms=7)
        ax.plot([last.position[slot, 1], *fut[slot, :, 1]],
                [last.position[slot, 0], *fut[slot, :, 0]], ":", color="k", lw=0.8)
    for h, mk in zip(horizons, markers):
        ax.plot([], [], mk, color=f"C{horizons.index(h)}", label=f"+{h:g} s")
    ax.scatter([0], [0], marker="^", color="k", s=80)
    ax.add_patch(plt.Circle((0, 0), 0.5, color="r", alpha=0.2, label="collision distance"))
    ax.invert_xaxis(); ax.set_aspect("equal"); ax.grid(True)
    ax.set_xlabel("y (left) [m]"); ax.set_ylabel("x (forward) [m]")
    ax.legend(fontsize=8)
    ax.set_title("now (stars), predicted (markers) and true future (dashed)")
    plt.show()

    t_last = ts[-1]
    for slot in np.flatnonzero(mask):
        j = np.argmin(np.linalg.norm(truth[-1] - last.position[slot], axis=1))   # which target
        err = [np.linalg.norm(fut[slot, h] - (truth[-1, j] + vel[j] * hz))
               for h, hz in enumerate(horizons)]
        print(f"track {last.track_id[slot]}: prediction error at 1/3/5 s = "
              f"{np.round(err, 2)} m; collision at horizons {np.asarray(pred.collision[slot]).tolist()}, "
              f"alert {bool(pred.alert[slot])}")
    print("record (any predicted collision):", bool(pred.record), "| stop:", bool(pred.stop))'''),
]


def main():
    for name, cells in (("01_fuzzy_engines_and_sweeps", NB01),
                        ("02_tank_prediction", NB02),
                        ("03_fleet_flight_and_sweeps", NB03),
                        ("04_deepspatial", NB04)):
        print(write(name, cells).relative_to(HERE.parent))


if __name__ == "__main__":
    main()
