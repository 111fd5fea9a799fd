"""Configuration and controller parameters of the quadral-fuzzy fleet (thesis ch.4).

Two pytrees, both made of arrays only so that ``jax.vmap`` sweeps them and ``jax.grad``
differentiates through them:

- :class:`FleetParams`: the ``EngineParams`` of the eight shipped ch.4 fuzzy engines
  (``ds_jax/fuzzy/thesis/*.fll``): membership-function vertices, variable ranges, rule
  weights.
- :class:`FleetConfig`: every other number of the control layer (switch threshold,
  security cube, formation offsets, speed limits, ...). The thesis gives values for few
  of them; each field's docstring says where its value comes from.

The static part, which inference scheme the engines use (``"product"``: §III product
inference with centre-average defuzzifier, the default; ``"mamdani"``: §II min/max/
centroid), is a Python string passed as a keyword to the control functions, never a
pytree leaf.

Frames and units used everywhere in ``ds_jax.fleet``:

- **world**: right-handed, z up; positions in metres.
- **heading frame** of a drone: the world frame turned by the drone's yaw about +z
  (x forward horizontal, y left, z up). It equals the body frame when the drone is level.
  All velocity commands ``(vx, vy, vz, wz)`` are in this frame: m/s, m/s, m/s, rad/s,
  ``wz > 0`` counter-clockwise seen from above.
- angles: attitudes ``rpy`` in radians (roll about x, pitch about y, yaw about z, the
  rotation of :func:`ds_jax.tank._geometry.rotation`); the fuzzy angle inputs/outputs
  (δa, δyaw, δpitch, δroll, escape directions) in **degrees**, as the engines expect.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..fuzzy import KINDS, EngineParams, center, make_inference, membership, thesis
from ..fuzzy._ops import bound
from ..fuzzy._structure import Operator, Proposition

INFERENCES = thesis.INFERENCES  # ("product", "mamdani")

#: FleetParams field -> shipped engine name.
ENGINES = {
    "leader_position": "leader_position",
    "obstacle_avoidance": "obstacle_avoidance",
    "worker_vx": "worker_vx",
    "worker_vz": "worker_vz",
    "worker_wz": "worker_wz",
    "sp_linear": "self_preservation_linear",
    "sp_angular": "self_preservation_angular",
    "deviation": "deviation",
}


class FleetParams(NamedTuple):
    """Parameters of the eight ch.4 fuzzy engines (one ``EngineParams`` each)."""

    leader_position: EngineParams  # ch.4 §III-A.1 Tables 1-2: (de, da, dz) -> (vx, wz, vz)
    obstacle_avoidance: EngineParams  # ch.4 §III-A.2 Table 3: (de, dy, dz) -> (vy, vz)
    worker_vx: EngineParams  # ch.4 §III-B: de -> vx
    worker_vz: EngineParams  # ch.4 §III-B: dz -> vz
    worker_wz: EngineParams  # ch.4 §III-B: da -> wz
    sp_linear: EngineParams  # ch.4 §III-C linear module: (de, da, vx) -> possibility
    sp_angular: EngineParams  # ch.4 §III-C angular module: (de, da, wz) -> possibility
    deviation: EngineParams  # ch.4 §III-D.3 Fig.13: (de, dy, dz) -> (dyaw, dpitch) [deg]


class FleetConfig(NamedTuple):
    """Numbers of the fleet's control layer (a pytree of float arrays).

    Build with :func:`default_config` and change fields with ``cfg._replace(...)``. Every
    field may carry a leading batch axis under ``jax.vmap``. The number of workers is the
    static leading size of ``vd_cruiser`` (3 in the thesis).

    Attributes:
        switch_distance: () m. ch.4 §III-A.2 switch: the leader flies on obstacle
            avoidance when the nearest obstacle is closer than this, on position control
            otherwise. Thesis: "a threshold", no value. 2.5 m: the obstacle-avoidance rules
            give exactly 0 from δe = 2.7 m (``SoFar``), and at 2.5 m ``Far`` peaks, so the
            avoider takes over with authority (|vy| up to 0.3 m/s, vz 0.3 m/s head-on)
            instead of hovering.
        switch_width: () m. Width of the smooth (``switch="smooth"``) blend
            ``s = sigmoid((switch_distance - d) / switch_width)`` used by the kinematic
            tuning mode; ignored by the hard switch of the thesis. 0.1 m: s is within 1 % of
            the hard switch 0.46 m from the threshold (within 3e-7 at 1.5 m): narrow next to
            the 2.5 m threshold, smooth enough for useful gradients.
        avoid_yaw_weight: () 1. Share of the position controller's ωz kept while the
            leader avoids. Thesis (Fig.3): the switch "turns off the motion controller", so
            0 (the default, literal); 1 reads §III-A.2's "the leader drone is ever oriented
            to the goal position" as keeping the position controller's yaw rate.
        cube_half: () m. Half-size h of the self-preservation security cube (§III-C; no
            value in the thesis). 0.75 m = half the 1.5 m formation spacing: two drones in
            their slots are never inside each other's cube, whatever their headings (a
            neighbour 1.5 m away in a horizontal diagonal direction is 0.44 m from the
            cube); with ``body_radius`` a neighbour is detected closer than 0.95 m in a face
            direction and 1.26 m in a horizontal diagonal direction. (Every cube point is
            then within 1.3 m of the centre, so the self-preservation δe input is always
            ``Close``: only a cube of half-size ≥ 1.33 m reaches the Far/SoFar sets.)
        body_radius: () m. Radius of the sphere that stands for a drone's body in the
            interception test (a ~0.35 m quadrotor plus margin). 0.2 m.
        obstacle_radius: () m. Radius given to each obstacle point passed to the
            self-preservation system (a point has no surface to intercept). 0.1 m.
        escape_speed: () m/s. Speed of the self-preservation slide at repulsive force 1
            (§III-C "linear velocities on the x and y-axis, weighted by the repulsive
            force"; no value). 1.0 m/s = the top of the worker's vx universe.
        sp_override: () 1. How the slide enters the command while a neighbour is inside
            the cube: the horizontal command becomes ``(1 - sp_override·F)·cmd_xy + slide``
            with F the repulsive force. 1 (default): a force-weighted interleave, the slide
            replaces the position command at F = 1 (§III-D: "Each worker drone tracks its
            desired position all the time except when it slides"); 0 adds the slide.
        vd_cruiser: (W, 3) m. Cruiser-formation offsets Vd of the workers in the leader's
            frame (Fig.12A: leader in front, the back line behind it). Order: middle, left,
            right. Thesis: no numbers; "the three workers ... keep the same Euclidean
            distance from the leader" cannot hold for a straight back line, so we put
            them 1.5 m behind, the side ones ±1.5 m sideways: middle 1.5 m, sides 2.12 m
            from the leader, neighbours 1.5 m apart (twice ``cube_half``, so cubes of
            drones in their slots touch but never contain each other).
        vd_safe: (W, 3) m. Safe (line) formation offsets (Fig.12B: workers in a line
            behind the leader, "at a predefined order"): middle, left, right at 1.5, 3.0,
            4.5 m behind, the cruiser's spacing.
        safe_distance: () m. §III-D.2: safe mode when there are obstacles "on both sides of
            the leader drone, at a distance of fewer than one meter on each leader side".
            1.0 m (thesis).
        safe_lateral_min: () m. An obstacle point counts as on the left (right) when its
            heading-frame δy > this (< -this). 0 (literal: any side).
        delta_roll_deg: () deg. δroll of the safe formation (§III-D, eq.5; applied only in
            safe mode). The thesis computes no δroll; 0. (A line along the leader's x axis
            is invariant under roll anyway.)
        tilt_weight: () 1. Weight of the leader's measured roll and pitch in the
            formation rotations (eq.5-7 use Lw.x, Lw.y). 0 (default) rotates the formation
            with the leader's yaw only: a quadrotor's roll/pitch are its thrust-vectoring
            attitude (≈ 10° to accelerate), and with weight 1 (literal) a worker 1.5 m
            behind would bob 0.26 m with every acceleration of the leader.
        worker_align_radius: () m. A worker whose slot is closer than this horizontally
            turns to the leader's yaw instead of towards the slot (Alg.1's bearing
            atan2(0, 0) is meaningless there). 0.05 m = end of the worker δe A1 plateau,
            where vx is ~0. 0 gives the thesis's literal behaviour.
        worker_heading_gate: () 1. Weight g of the worker's heading gate (ours): its vx
            is multiplied by ``(1 - g) + g·max(cos δa, 0)``, so a worker whose slot is to its
            side turns before it drives, as the leader's position rules do (Fig.4A: "the
            drone must first correct its orientation angle"). 0 (default) is the thesis's
            literal single-input worker (§III-B), which drives forward at the speed of δe
            whatever the bearing and overshoots when its slot moves sideways.
        worker_lookahead_m: () m. Look-ahead ℓ of the worker's heading (ours): the
            worker turns towards the point ℓ ahead of its slot along the formation's
            heading (the leader's yaw), while its speed (δe, the heading gate) still
            refers to the slot itself. Aiming at the slot itself makes δa
            hypersensitive near it (a 3 cm lateral offset 7 cm behind the slot is 23°), and
            with the heading gate the worker stops and goes: on the thesis course its speed
            swung between 0.07 and 0.55 m/s behind a leader cruising at 0.25 m/s. A
            worker ahead of its slot waits, facing forward, instead of turning round.
            0 (default): the thesis's bearing to the slot.
        worker_lateral_gain: () 1/s. A lateral command for the workers (ours): vy = k ·
            (the slot's lateral offset in the worker's heading frame, left > 0), clipped
            to ±1 m/s (the worker vx universe), so a slot that moves sideways is followed
            sideways instead of only by turning. 0 (default): the thesis's three
            single-input workers (§III-B), which have no vy.
        leader_wait_m: () m. Formation feedback to the leader (ours): with e the largest
            worker–leader distance deviation |‖w − l‖ − ‖Vd‖| of the current positions,
            the leader's nominal command (vx, vy, vz, ωz; not its self-preservation
            correction) is multiplied by ``max(0.25, 1 - relu(e - d) / d)`` for d =
            ``leader_wait_m``: full speed while every worker is within d of its distance,
            a quarter of it from 2d on, so the slots stop running away from lagging
            workers. 0 (default) turns it off: the thesis's leader ignores the workers.
        max_vxy: () m/s. Final clip of the horizontal command norm. 2.0 m/s: never binds
            for the default settings (vx ≤ 1, |vy| ≤ 1, slide ≤ 1 m/s; override mode).
        max_vz: () m/s. Final clip of |vz|. 4.0 m/s = the worker vz universe (§III-B).
        max_wz: () rad/s. Final clip of |ωz|. 4.0 rad/s = the worker ωz universe (§III-B).
    """

    switch_distance: jax.Array  # () m
    switch_width: jax.Array  # () m
    avoid_yaw_weight: jax.Array  # () 1
    cube_half: jax.Array  # () m
    body_radius: jax.Array  # () m
    obstacle_radius: jax.Array  # () m
    escape_speed: jax.Array  # () m/s
    sp_override: jax.Array  # () 1
    vd_cruiser: jax.Array  # (W, 3) m, leader frame
    vd_safe: jax.Array  # (W, 3) m, leader frame
    safe_distance: jax.Array  # () m
    safe_lateral_min: jax.Array  # () m
    delta_roll_deg: jax.Array  # () deg
    tilt_weight: jax.Array  # () 1
    worker_align_radius: jax.Array  # () m
    worker_heading_gate: jax.Array  # () 1
    worker_lookahead_m: jax.Array  # () m
    worker_lateral_gain: jax.Array  # () 1/s
    leader_wait_m: jax.Array  # () m
    max_vxy: jax.Array  # () m/s
    max_vz: jax.Array  # () m/s
    max_wz: jax.Array  # () rad/s

    @property
    def n_workers(self) -> int:
        """Number of workers W (static: the leading size of ``vd_cruiser``)."""
        return int(np.shape(self.vd_cruiser)[-2])


def default_config(dtype=None) -> FleetConfig:
    """The default :class:`FleetConfig` (values and reasons in its docstring).

    Example:
        >>> cfg = default_config()
        >>> float(cfg.switch_distance), cfg.n_workers
        (2.5, 3)
    """
    dtype = dtype or (jnp.float64 if jax.config.jax_enable_x64 else jnp.float32)

    def a(v):
        return jnp.asarray(v, dtype)

    return FleetConfig(
        switch_distance=a(2.5),
        switch_width=a(0.1),
        avoid_yaw_weight=a(0.0),
        cube_half=a(0.75),
        body_radius=a(0.2),
        obstacle_radius=a(0.1),
        escape_speed=a(1.0),
        sp_override=a(1.0),
        vd_cruiser=a([[-1.5, 0.0, 0.0], [-1.5, 1.5, 0.0], [-1.5, -1.5, 0.0]]),
        vd_safe=a([[-1.5, 0.0, 0.0], [-3.0, 0.0, 0.0], [-4.5, 0.0, 0.0]]),
        safe_distance=a(1.0),
        safe_lateral_min=a(0.0),
        delta_roll_deg=a(0.0),
        tilt_weight=a(0.0),
        worker_align_radius=a(0.05),
        worker_heading_gate=a(0.0),
        worker_lookahead_m=a(0.0),
        worker_lateral_gain=a(0.0),
        leader_wait_m=a(0.0),
        max_vxy=a(2.0),
        max_vz=a(4.0),
        max_wz=a(4.0),
    )


@functools.cache
def _engines(inference: str):
    if inference not in INFERENCES:
        raise ValueError(f"inference: expected one of {INFERENCES}, got {inference!r}")
    return {f: thesis.load(n, inference=inference) for f, n in ENGINES.items()}


def _conjuncts(node):
    """Propositions of a pure ``and`` chain, or None."""
    if isinstance(node, Proposition):
        return [node]
    if isinstance(node, Operator) and node.op == "and":
        a, b = _conjuncts(node.left), _conjuncts(node.right)
        return None if a is None or b is None else a + b
    return None


def _memberships(terms, tparams, x):
    """(T,) memberships of ``x`` in a variable's terms; one vectorised call when the terms
    share a kind and a parameter count."""
    kinds = {t.kind for t in terms}
    sizes = {np.shape(p) for p in tparams}
    if len(kinds) == 1 and len(sizes) == 1:
        kind = terms[0].kind
        return jax.vmap(lambda p: membership(kind, p, x))(jnp.stack(tparams))
    return jnp.stack([membership(t.kind, p, x) for t, p in zip(terms, tparams)])


def _table_inference(engine):
    """A compact evaluator of a product / centre-average engine, or None if unsupported.

    Same semantics as ``ds_jax.fuzzy.make_inference`` for engines whose rules are pure
    conjunctions of un-hedged input propositions with un-hedged conclusions, AlgebraicProduct
    conjunction and implication and CenterAverage outputs (all eight ch.4 engines under
    ``inference="product"``): rule degree = weight·Π μ (fires when ≥ the 1e-6 threshold),
    activation = height·degree, y = Σ activation·centre / Σ activation, the output's default
    when nothing fires. It gathers the rule table in one vectorised step instead of one
    operation per rule, which makes the fleet programs several times cheaper to compile
    (tests/fleet/test_control.py checks it against ``make_inference``).
    """
    S = engine.structure
    if S.dialect < 6:
        return None
    n_in = len(S.inputs)
    if not all(v.enabled for v in S.inputs + S.outputs):
        return None
    for v in S.inputs + S.outputs:
        for t in v.terms:
            k = KINDS.get(t.kind)
            if k is None or k.membership is None or t.kind == "Constant":
                return None
    for v in S.outputs:
        if v.defuzzifier != "CenterAverage" or v.lock_previous:
            return None
    idx, wsel, out_var, out_term = [], [], [], []
    for bi, b in enumerate(S.blocks):
        if not b.enabled:
            continue
        if b.implication != "AlgebraicProduct":
            return None
        for ri, rule in enumerate(b.rules):
            props = _conjuncts(rule.antecedent)
            if props is None or (len(props) > 1 and b.conjunction != "AlgebraicProduct"):
                return None
            row = [-1] * n_in
            for pr in props:
                if pr.output or pr.hedges or pr.term < 0 or row[pr.var] != -1:
                    return None
                row[pr.var] = pr.term
            for c in rule.consequents:
                if c.hedges:
                    return None
                idx.append(row)
                wsel.append((bi, ri))
                out_var.append(c.var)
                out_term.append(c.term)
    if not idx:
        return None
    idx = np.asarray(idx)  # (A, n_in), -1 = input not mentioned
    out_var, out_term = np.asarray(out_var), np.asarray(out_term)
    n_terms = [len(v.terms) for v in S.inputs]
    gather = np.where(idx < 0, np.asarray(n_terms)[None, :], idx)  # absent -> the "1" slot
    # rule rows as one-hot (T_i + 1, A) matrices: a product instead of a gather (a batched
    # gather is slow on the CPU; adding exact zeros keeps the values exact)
    onehot = [np.eye(n + 1)[gather[:, i]].T for i, n in enumerate(n_terms)]
    threshold = S.threshold
    blocks = sorted({bi for bi, _ in wsel})
    offsets = np.cumsum([0] + [len(S.blocks[bi].rules) for bi in blocks])
    wpos = np.asarray([offsets[blocks.index(bi)] + ri for bi, ri in wsel])

    def f(params, x):
        # x: (n_in,) array, or a tuple of n_in scalars: then an input that does not vary
        # along a vmapped axis keeps its memberships unbatched (computed once)
        xs = list(x) if isinstance(x, tuple) else [jnp.asarray(x)[i] for i in range(n_in)]
        dtype = jnp.result_type(*xs)
        deg = jnp.ones((idx.shape[0],), dtype)
        for i, v in enumerate(S.inputs):
            xi = xs[i]
            if v.lock_range:
                xi = bound(xi, params.inputs[i].range[0], params.inputs[i].range[1])
            mu = jnp.concatenate([_memberships(v.terms, params.inputs[i].terms, xi),
                                  jnp.ones((1,), dtype)])
            mu = jnp.where(jnp.isnan(mu), 0.0, mu)  # NaN never fires, and 0 never fires either
            deg = deg * jnp.dot(mu, onehot[i].astype(dtype),
                                precision=jax.lax.Precision.HIGHEST)  # = mu[gather[:, i]]
        w = jnp.concatenate([jnp.atleast_1d(params.weights[bi]) for bi in blocks])[wpos]
        deg = w * deg
        fired = deg >= threshold  # NaN never fires
        ys = []
        for o, v in enumerate(S.outputs):
            sel = np.nonzero(out_var == o)[0]
            op = params.outputs[o]
            if sel.size == 0:
                ys.append(jnp.asarray(op.default, dtype))
                continue
            heights = jnp.stack([op.terms[j][-1] if KINDS[t.kind].has_height else
                                 jnp.ones((), dtype) for j, t in enumerate(v.terms)])
            centres = jnp.stack([center(t.kind, op.terms[j]) for j, t in enumerate(v.terms)])
            tt = out_term[sel]
            every = sel.size == deg.shape[0]  # one output: no gather of the rule rows
            d_o, f_o = (deg, fired) if every else (deg[sel], fired[sel])
            a = jnp.where(f_o, heights[tt] * d_o, 0.0)
            den = jnp.sum(a)
            ok = den > 0
            y = jnp.sum(a * centres[tt]) / jnp.where(ok, den, 1.0)
            y = jnp.where(jnp.any(f_o) & ok, y, op.default)
            if v.lock_range:
                y = bound(y, op.range[0], op.range[1])
            ys.append(y.astype(dtype))
        return jnp.stack(ys)

    f.takes_tuple = True
    return f


@functools.cache
def _inference_fns(inference: str):
    """field -> single-sample ``f(engine_params, x) -> y`` (cached).

    ``"product"``: the compact table evaluator (:func:`_table_inference`) where it applies,
    ``ds_jax.fuzzy.make_inference`` otherwise; ``"mamdani"``: ``make_inference``.
    """
    fns = {}
    for f, e in _engines(inference).items():
        table = _table_inference(e) if inference == "product" else None
        fns[f] = table if table is not None else make_inference(e)
    return fns


def engine(field: str, inference: str = "product"):
    """The ``ds_jax.fuzzy.Engine`` behind FleetParams field ``field``."""
    if field not in ENGINES:
        raise ValueError(f"field: expected one of {list(ENGINES)}, got {field!r}")
    return _engines(inference)[field]


def default_params(inference: str = "product", dtype=None) -> FleetParams:
    """Default :class:`FleetParams`: the shipped engines' parameters as jax arrays.

    The parameter pytree is the same for both inference schemes (they differ only in the
    static operators), so one ``FleetParams`` serves both.
    """
    dtype = dtype or (jnp.float64 if jax.config.jax_enable_x64 else jnp.float32)
    eng = _engines(inference)
    return FleetParams(**{f: jax.tree.map(lambda x: jnp.asarray(x, dtype), eng[f].params)
                          for f in ENGINES})


def check_inference(inference) -> str:
    if inference not in INFERENCES:
        raise ValueError(f"inference: expected one of {INFERENCES}, got {inference!r}")
    return inference


def float_dtype():
    """The default float dtype (float64 under ``jax_enable_x64``, else float32)."""
    return jnp.float64 if jax.config.jax_enable_x64 else jnp.float32


def as_float(x):
    """``x`` as a strongly typed array of the default float dtype (tracers: unchanged
    unless integer/bool), so that Python floats and weak types never cause a retrace."""
    if isinstance(x, jax.core.Tracer):
        return x if jnp.issubdtype(x.dtype, jnp.floating) else x.astype(float_dtype())
    return jnp.asarray(x, float_dtype())


def check_config(cfg) -> FleetConfig:
    """Validates a concrete :class:`FleetConfig` (shapes, finiteness, signs); returns it
    with every field as a default-float array.

    Traced fields are checked for shape only.
    """
    if not isinstance(cfg, FleetConfig):
        raise TypeError(f"cfg: expected a FleetConfig (see default_config()), got "
                        f"{type(cfg).__name__}")
    cfg = FleetConfig(*(as_float(getattr(cfg, f)) for f in FleetConfig._fields))
    w = cfg.n_workers
    for name in FleetConfig._fields:
        v = getattr(cfg, name)
        shape = np.shape(v)
        want = (w, 3) if name in ("vd_cruiser", "vd_safe") else ()
        if shape != want:
            raise ValueError(f"cfg.{name}: expected shape {want}, got {shape}")
        if isinstance(v, jax.core.Tracer):
            continue
        arr = np.asarray(v, dtype=float)
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"cfg.{name}: expected finite values, got {arr}")
        if name in ("switch_width", "cube_half", "escape_speed", "max_vxy", "max_vz",
                    "max_wz") and not np.all(arr > 0):
            raise ValueError(f"cfg.{name}: expected > 0, got {arr}")
        if name in ("switch_distance", "body_radius", "obstacle_radius", "safe_distance",
                    "safe_lateral_min", "worker_align_radius", "worker_lookahead_m",
                    "worker_lateral_gain", "leader_wait_m") and not np.all(
                arr >= 0):
            raise ValueError(f"cfg.{name}: expected >= 0, got {arr}")
        if name in ("avoid_yaw_weight", "sp_override", "tilt_weight",
                    "worker_heading_gate") and not np.all(
                (arr >= 0) & (arr <= 1)):
            raise ValueError(f"cfg.{name}: expected a weight in [0, 1], got {arr}")
    return cfg


def check_params(params) -> FleetParams:
    """Validates that ``params`` is a FleetParams whose engine pytrees match the shipped
    engines' structure; returns it."""
    if not isinstance(params, FleetParams):
        raise TypeError(f"params: expected a FleetParams (see default_params()), got "
                        f"{type(params).__name__}")
    eng = _engines("product")
    for f, name in ENGINES.items():  # structure and leaf shapes of every engine
        want = jax.tree.structure(eng[f].params)
        got = jax.tree.structure(getattr(params, f))
        if want != got:
            raise ValueError(f"params.{f}: expected the pytree structure of engine "
                             f"{name!r}, got {got}")
        for leaf, ref in zip(jax.tree.leaves(getattr(params, f)),
                             jax.tree.leaves(eng[f].params)):
            if np.shape(leaf) != np.shape(ref):
                raise ValueError(f"params.{f}: expected leaf shape {np.shape(ref)}, got "
                                 f"{np.shape(leaf)}")
            if not isinstance(leaf, jax.core.Tracer) and not np.all(
                    np.isfinite(np.asarray(leaf, dtype=float))):
                raise ValueError(f"params.{f}: expected finite values")
    return jax.tree.map(as_float, params)
