"""Learning the fleet's controllers: every fuzzy set of the eight ch.4 engines and the
numeric :class:`~ds_jax.fleet.FleetConfig` settings, jointly, over batches of random courses.

Three parts, each usable alone:

**The search space** (:func:`make_space`, :func:`theta_to_params`, :func:`params_to_theta`).
A flat real vector ``θ (D,)`` maps to a ``(FleetParams, FleetConfig)`` pair such that *any*
real vector (``±1e6`` included) gives a valid engine, and ``θ = 0`` gives the starting
variant (the base, normally ``study.TUNED``) exactly:

- *membership-function vertices* (every Triangle/Trapezoid of every engine, heights
  excluded): ``v = sort_per_term(v₀ + s·θ)``, with ``s`` the width of the variable's range
  (θ is in units of the universe's width). The sort keeps a ≤ b ≤ c ≤ d for any θ and is
  the identity at θ = 0. Vertices of an *input* variable (inputs are clamped to their range:
  lock-range) that lie on or outside the universe's boundary are pinned (not in θ): they
  are the outer edges of the shoulder sets, whose plateau at the universe's edge must stay.
- *whole output universes* (:data:`UNIVERSE_BOUNDS`: the leader's forward speed): the
  upper edge ``x = clip(x₀ + (hi - lo)·θ, lo, hi)``, and the range and every vertex of the
  variable multiplied by ``x / x₀`` after the sort (order kept: ``x > 0``).
- *rule weights* (only with ``learn_weights``): ``w = clip(w₀ + θ, 0, max(1, w₀))``.
- *configuration numbers* (:data:`CONFIG_BOUNDS`): ``x = clip(x₀ + (hi - lo)·θ, lo, hi)``,
  the box ``[lo, hi]`` inside what :func:`~ds_jax.fleet.check_config` accepts (widened to
  contain the base value). ``vd_cruiser``, ``vd_safe`` (the formation is the task, not
  the controller), ``delta_roll_deg`` (no effect: the line is roll-invariant) and
  ``switch_width`` (a setting of the smooth surrogate only) are kept; so are variable
  ranges (but those of :data:`UNIVERSE_BOUNDS`), term heights and output defaults. The :class:`~ds_jax.fleet.FlightConfig`
  (memory, rate limit, hold) is the base's.

:func:`params_to_theta` is the inverse: ``theta_to_params(params_to_theta(p, c)) == (p, c)``
(to rounding) for any pair in the space. The θ read back is canonical: vertices tied at the
base (b = c) that a step swapped, and numbers clipped at a box's edge, come back as the
θ of the same controllers, not as the θ that was put in.

**The fitness** of one flight (:func:`fitness_terms`; lower is better; ``H`` the flight's
horizon in s, ``L`` the course's start–goal distance in m)::

    J = 1000 · (1 - S)                          S = goal reached, no collision, no divergence
      +  200 · min(collisions, 10) / 10         contact events (drone-drone + drone-obstacle)
      +   10 · tanh(e_max / 0.2 m)              e_max: max distance deviation (transitions
                                                excluded; non-finite counts as inf)
      +   50 · sigmoid((e_max - 0.18 m) / 0.01 m)   a soft "e_max > 0.18 m"
      +   40 · τ,   τ = t_goal / H              when the goal was reached,
                    τ = 1 + min(d_end / L, 1)   otherwise (d_end: leader–goal distance at the end)

The weights are :class:`FitnessWeights` (``LearnConfig.fitness``). Success comes first:
one more failed flight (1000) outweighs everything below it (at most 200 + 10 + 50 + 80);
then collisions (20 an event), then the two targets the deviation and time terms aim at
(max deviation ≤ 0.20 m, with a 0.02 m margin for the kinematic → MJX gap; time to goal).
J ∈ [0, 1340]; a controller's fitness is the mean of J over the courses, so
``fitness / 1000`` is about its failure rate. The first learned variant was learned with
:data:`FITNESS_V1` (no margin term, time weight 1: time was only a tie-breaker, and the
learned fleet flew as slowly as the tuned one).

**The learner** (:func:`learn`): evolution strategies from ``evosax`` (``method="es"``;
SNES by default, OpenAI-ES, CMA-ES, Sep-CMA-ES) or Adam on θ through the kinematic model with
the smooth switch (``method="grad"``, the loss of ``ds_jax.fleet._tune``; optax). Each
generation flies the population × the training courses, the distribution's mean on the same
courses and on the validation courses in ONE compiled, vmapped program
(:func:`make_evaluator`: θ rows and course seeds in, fitness terms out), in kinematic or MJX
mode; a checkpoint after every generation (atomic) lets a run go on across device calls.

Courses are split by seed (:data:`TRAIN_SEEDS`, :data:`VAL_SEEDS`, :data:`TEST_SEEDS`;
course ``s`` is ``random_course(jax.random.key(s))``, its start jitter drawn from
``fold_in(key(s), 1)``): the ranges start at 1,000,000, so they never hold the study's seed
2021, the CLI's default seeds 0 and 2021, nor 90210; ``ds-jax fleet batch`` draws its courses
from ``split(key(seed))``, a different derivation. With ``resample`` each generation flies
fresh training courses (generation g: training seeds ``1e6 + g·C … 1e6 + g·C + C - 1``,
wrapping inside the range).

``evosax`` (and with it ``flax``) is an optional dependency, imported only inside the ES
path: ``pip install ds_jax[learn]``.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import pathlib
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ._config import (
    ENGINES,
    FleetConfig,
    FleetParams,
    _engines,
    check_config,
    check_params,
    float_dtype,
)
from ._sweep import parse_mf, scale_variable

# --------------------------------------------------------------------------- seeds

#: Course seeds of the three splits (disjoint; none below 1,000,000).
TRAIN_SEEDS = range(1_000_000, 2_000_000)
VAL_SEEDS = range(2_000_000, 2_100_000)
TEST_SEEDS = range(3_000_000, 3_100_000)
#: Seeds the CLI and the studies evaluate with (the study's 2021, the CLI defaults 0 and 2021,
#: the 90210 of issue 19's new-user trial); no split holds them.
RESERVED_SEEDS = (0, 2021, 90210)
SPLITS = {"train": TRAIN_SEEDS, "val": VAL_SEEDS, "test": TEST_SEEDS}


def split_seeds(split: str, n: int, generation: int = 0, resample: bool = False) -> np.ndarray:
    """(n,) int32 course seeds of a split.

    Args:
        split: ``"train"``, ``"val"`` or ``"test"``.
        n: number of courses (at most the split's size).
        generation: for ``"train"`` with ``resample``: which block of n seeds.
        resample: ``"train"`` only: generation g takes the g-th block of n seeds (wrapping
            inside the range); otherwise always the first n.

    Example:
        >>> split_seeds("val", 3).tolist()
        [2000000, 2000001, 2000002]
    """
    if split not in SPLITS:
        raise ValueError(f"split: expected one of {list(SPLITS)}, got {split!r}")
    r = SPLITS[split]
    if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or not 0 <= n <= len(r):
        raise ValueError(f"n: expected an int in [0, {len(r)}] ({split} courses), got {n!r}")
    start = (int(generation) * n) % len(r) if (resample and split == "train") else 0
    return np.asarray([r.start + (start + i) % len(r) for i in range(n)], np.int32)


def _check_splits():
    sets = [set(range(r.start, r.stop)) for r in (TRAIN_SEEDS, VAL_SEEDS, TEST_SEEDS)]
    assert not (sets[0] & sets[1] or sets[0] & sets[2] or sets[1] & sets[2])
    assert not any(s in r for s in RESERVED_SEEDS for r in SPLITS.values())
    assert TEST_SEEDS.stop < 2 ** 31


_check_splits()


# --------------------------------------------------------------------------- the space

#: Learned FleetConfig fields and their boxes [lo, hi] (units of the field; a box is widened
#: to contain the base value). Everything inside is accepted by check_config.
CONFIG_BOUNDS = {
    "switch_distance": (0.0, 5.0),  # m; the obstacle-avoidance δe universe is [0, 5]
    "avoid_yaw_weight": (0.0, 1.0),
    "cube_half": (0.2, 1.5),  # m
    "body_radius": (0.0, 0.5),  # m
    "obstacle_radius": (0.0, 0.5),  # m
    "escape_speed": (0.05, 2.0),  # m/s
    "sp_override": (0.0, 1.0),
    "safe_distance": (0.0, 3.0),  # m
    "safe_lateral_min": (0.0, 1.0),  # m
    "tilt_weight": (0.0, 1.0),
    "worker_align_radius": (0.0, 0.5),  # m
    "worker_heading_gate": (0.0, 1.0),
    "worker_lookahead_m": (0.0, 1.0),  # m
    "worker_lateral_gain": (0.0, 3.0),  # 1/s
    "leader_wait_m": (0.0, 0.5),  # m
    "max_vxy": (0.1, 4.0),  # m/s
    "max_vz": (0.1, 4.0),  # m/s
    "max_wz": (0.1, 4.0),  # rad/s
}
_SORTED_KINDS = ("Triangle", "Trapezoid", "Rectangle")

#: Output universes that are learned as a whole, and the box of their upper edge ``x``
#: (units of the variable; widened to contain the base): the range and every vertex of the
#: variable are multiplied by ``x / x₀``. ``leader_position.out0`` is the leader's forward
#: speed vx, m/s: the design's universe is [0, 1], ``study.TUNED`` shrank it to [0, 0.37],
#: which caps the leader near 0.3 m/s (a 30 m course then takes over 100 s).
UNIVERSE_BOUNDS = {"leader_position.out0": (0.2, 1.0)}


class ParamSpace(NamedTuple):
    """Static description of the θ ↔ (FleetParams, FleetConfig) map (host numpy arrays;
    built by :func:`make_space`, read by :func:`theta_to_params` / :func:`params_to_theta`).

    Shapes: P leaves' total size of the FleetParams; A vertices of sortable terms; Dv
    learned vertices; Dw learned weights; Dc learned config fields; Du learned universes
    (:data:`UNIVERSE_BOUNDS`); D = Dv + Dw + Dc + Du, θ in that order.
    """

    base_flat: np.ndarray  # (P,) the base FleetParams, flattened (jax.tree.leaves order)
    leaf_shapes: tuple  # shape of every FleetParams leaf
    treedef: object  # jax PyTreeDef of FleetParams
    vertex_pos: np.ndarray  # (A,) int, position of each vertex in base_flat
    groups: tuple  # ((n_k, k) int index into the A vertices, one per term arity k)
    learned: np.ndarray  # (Dv,) int, which of the A vertices θ moves
    scale: np.ndarray  # (Dv,) units of θ for each learned vertex (range width)
    weight_pos: np.ndarray  # (Dw,) int, positions of learned rule weights in base_flat
    weight_max: np.ndarray  # (Dw,) upper clip of each weight
    config_base: FleetConfig  # the base config (numpy)
    config_fields: tuple  # (Dc,) learned field names
    config_lo: np.ndarray  # (Dc,)
    config_hi: np.ndarray  # (Dc,)
    universes: tuple = ()  # (Du,) (field, "in"|"out", i) of each learned universe
    universe_edge: np.ndarray = np.zeros(0, np.int64)  # (Du,) flat position of the upper edge
    universe_lo: np.ndarray = np.zeros(0)  # (Du,) box of the upper edge
    universe_hi: np.ndarray = np.zeros(0)  # (Du,)
    labels: tuple = ()  # (D,) a name per θ entry, e.g. "worker_vx.in0.A2[1]", "cfg.cube_half"

    @property
    def size(self) -> int:
        """D, the length of θ."""
        return len(self.labels)


def make_space(params: FleetParams, cfg: FleetConfig, learn_weights: bool = False) -> ParamSpace:
    """The search space around a base ``(params, cfg)`` (``θ = 0`` gives them back).

    Args:
        params: base :class:`~ds_jax.fleet.FleetParams` (e.g. ``study.flight_settings(
            "tuned")[0]``); every term must be a Triangle, Trapezoid or Rectangle.
        cfg: base :class:`~ds_jax.fleet.FleetConfig`.
        learn_weights: also learn the rule weights (260 more entries for the ch.4 engines).

    Returns:
        :class:`ParamSpace` (module docstring for the map).

    Raises:
        ValueError: invalid base, or a term kind without ordered vertices.

    Example:
        >>> from ds_jax import fleet
        >>> space = make_space(fleet.default_params(), fleet.default_config())
        >>> p, c = theta_to_params(space, np.zeros(space.size))
    """
    params = check_params(params)
    cfg = check_config(cfg)
    leaves, treedef = jax.tree.flatten(params)
    leaves = [np.asarray(x, np.float64) for x in leaves]
    shapes = tuple(x.shape for x in leaves)
    base_flat = np.concatenate([x.ravel() for x in leaves])
    offsets = np.cumsum([0] + [x.size for x in leaves])
    pos_tree = jax.tree.unflatten(treedef, [np.arange(offsets[i], offsets[i + 1]).reshape(
        shapes[i]) for i in range(len(leaves))])
    eng = _engines("product")
    vertex_pos, groups, learned, scale, labels = [], {}, [], [], []
    weight_pos, weight_max = [], []
    uni = {}  # "engine.outK" -> (edge position, lo, hi)
    for field in ENGINES:
        s = eng[field].structure
        ep, pp = getattr(params, field), getattr(pos_tree, field)
        for side, vars_, pvars, ppvars in (("in", s.inputs, ep.inputs, pp.inputs),
                                           ("out", s.outputs, ep.outputs, pp.outputs)):
            for i, (var, pv, ppv) in enumerate(zip(vars_, pvars, ppvars)):
                lo, hi = (float(x) for x in np.asarray(pv.range, np.float64))
                width = hi - lo if hi > lo else 1.0
                pin = side == "in" and var.lock_range
                uname = f"{field}.{side}{i}"
                if uname in UNIVERSE_BOUNDS:
                    ulo, uhi = UNIVERSE_BOUNDS[uname]
                    if not hi > 0:
                        raise ValueError(f"params.{field}: the universe of {var.name!r} is "
                                         f"learned by scaling; its upper edge must be > 0, "
                                         f"got {hi}")
                    uni[uname] = (int(np.asarray(ppv.range)[1]), min(ulo, hi), max(uhi, hi))
                for t, pt, ppt in zip(var.terms, pv.terms, ppv.terms):
                    if t.kind not in _SORTED_KINDS:
                        raise ValueError(f"params.{field}: term {t.name!r} of {var.name!r} is "
                                         f"a {t.kind}; the learning space supports "
                                         f"{_SORTED_KINDS}")
                    k = 2 if t.kind == "Rectangle" else 3 if t.kind == "Triangle" else 4
                    vals = np.asarray(pt, np.float64)[:k]
                    row = []
                    for j in range(k):
                        a = len(vertex_pos)
                        vertex_pos.append(int(np.asarray(ppt)[j]))
                        row.append(a)
                        if pin and (vals[j] <= lo or vals[j] >= hi):
                            continue
                        learned.append(a)
                        scale.append(width)
                        labels.append(f"{field}.{side}{i}.{t.name}[{j}]")
                    groups.setdefault(k, []).append(row)
        if learn_weights:
            for b, (w, pw) in enumerate(zip(ep.weights, pp.weights)):
                w = np.atleast_1d(np.asarray(w, np.float64))
                for r, (wr, pr) in enumerate(zip(w, np.atleast_1d(np.asarray(pw)))):
                    weight_pos.append(int(pr))
                    weight_max.append(max(1.0, float(wr)))
                    if wr < 0:
                        raise ValueError(f"params.{field}: rule weight {wr} < 0 (block {b}, "
                                         f"rule {r}); expected weights >= 0")
                    labels.append(f"{field}.w{b}[{r}]")
    cbase = FleetConfig(*(np.asarray(v, np.float64) for v in cfg))
    lo_c, hi_c = [], []
    for name, (lo, hi) in CONFIG_BOUNDS.items():
        x = float(getattr(cbase, name))
        lo_c.append(min(lo, x))
        hi_c.append(max(hi, x))
        labels.append(f"cfg.{name}")
    for uname in UNIVERSE_BOUNDS:
        if uname not in uni:
            raise ValueError(f"UNIVERSE_BOUNDS: no variable {uname!r} in the engines")
        labels.append(f"universe.{uname}")
    return ParamSpace(
        base_flat=base_flat, leaf_shapes=shapes, treedef=treedef,
        vertex_pos=np.asarray(vertex_pos, np.int64),
        groups=tuple(np.asarray(groups[k], np.int64) for k in sorted(groups)),
        learned=np.asarray(learned, np.int64), scale=np.asarray(scale, np.float64),
        weight_pos=np.asarray(weight_pos, np.int64),
        weight_max=np.asarray(weight_max, np.float64), config_base=cbase,
        config_fields=tuple(CONFIG_BOUNDS), config_lo=np.asarray(lo_c),
        config_hi=np.asarray(hi_c),
        universes=tuple(parse_mf(f"mf:{u}") for u in UNIVERSE_BOUNDS),
        universe_edge=np.asarray([uni[u][0] for u in UNIVERSE_BOUNDS], np.int64),
        universe_lo=np.asarray([uni[u][1] for u in UNIVERSE_BOUNDS], np.float64),
        universe_hi=np.asarray([uni[u][2] for u in UNIVERSE_BOUNDS], np.float64),
        labels=tuple(labels))


def _segments(space: ParamSpace):
    """(Dv, Dw, Dc); the Du universe entries are θ's last ``len(space.universes)``."""
    dv, dw = len(space.learned), len(space.weight_pos)
    return dv, dw, len(space.config_fields)


def theta_to_params(space: ParamSpace, theta) -> tuple[FleetParams, FleetConfig]:
    """``θ (D,) -> (FleetParams, FleetConfig)`` (module docstring); jit/vmap/grad-able.

    Args:
        space: from :func:`make_space`.
        theta: (D,) real vector (any values; non-finite entries are not allowed).

    Returns:
        ``(params, cfg)`` of the dtype of ``theta`` (floating).
    """
    theta = jnp.asarray(theta)
    if not jnp.issubdtype(theta.dtype, jnp.floating):
        theta = theta.astype(jnp.float64 if jax.config.jax_enable_x64 else jnp.float32)
    if theta.shape != (space.size,):
        raise ValueError(f"theta: expected shape ({space.size},), got {theta.shape}")
    dt = theta.dtype
    dv, dw, dc = _segments(space)
    flat = jnp.asarray(space.base_flat, dt)
    vtx = flat[space.vertex_pos]
    vtx = vtx.at[space.learned].add(jnp.asarray(space.scale, dt) * theta[:dv])
    for g in space.groups:  # per arity: sort each term's vertices
        flat = flat.at[space.vertex_pos[g]].set(jnp.sort(vtx[g], axis=1))
    if dw:
        w0 = flat[space.weight_pos]
        w = jnp.clip(w0 + theta[dv:dv + dw], 0.0, jnp.asarray(space.weight_max, dt))
        flat = flat.at[space.weight_pos].set(w)
    offs = np.cumsum([0] + [int(np.prod(s)) for s in space.leaf_shapes])
    leaves = [flat[offs[i]:offs[i + 1]].reshape(s) for i, s in enumerate(space.leaf_shapes)]
    params = jax.tree.unflatten(space.treedef, leaves)
    for u, var in enumerate(space.universes):  # scale a whole universe (after the sort)
        x0 = float(space.base_flat[space.universe_edge[u]])
        lo, hi = float(space.universe_lo[u]), float(space.universe_hi[u])
        x = jnp.clip(x0 + (hi - lo) * theta[dv + dw + dc + u], lo, hi)
        params = scale_variable(params, *var, x / x0)
    tc = theta[dv + dw:dv + dw + dc]
    lo, hi = jnp.asarray(space.config_lo, dt), jnp.asarray(space.config_hi, dt)
    base = jnp.asarray([float(getattr(space.config_base, f)) for f in space.config_fields], dt)
    vals = jnp.clip(base + (hi - lo) * tc, lo, hi)
    cfg = FleetConfig(*(jnp.asarray(v, dt) for v in space.config_base))
    cfg = cfg._replace(**{f: vals[j] for j, f in enumerate(space.config_fields)})
    return params, cfg


def params_to_theta(space: ParamSpace, params: FleetParams, cfg: FleetConfig) -> np.ndarray:
    """The inverse of :func:`theta_to_params`: ``(params, cfg) -> θ (D,)`` float64 numpy.

    Raises:
        ValueError: ``(params, cfg)`` is not in the space (a kept number — range, height,
            default, pinned vertex, kept config field — differs from the base, a term's
            vertices are out of order, a weight or config value outside its box), naming
            the first such number.
    """
    params, cfg = check_params(params), check_config(cfg)
    dv, dw, dc = _segments(space)
    theta = np.zeros(space.size)
    for u, var in enumerate(space.universes):  # undo the universe scales first
        field, io, i = var
        group = getattr(params, field).inputs if io == "in" else getattr(params, field).outputs
        x0, x = float(space.base_flat[space.universe_edge[u]]), float(group[i].range[1])
        lo, hi = space.universe_lo[u], space.universe_hi[u]
        if not lo <= x <= hi:
            raise ValueError(f"params: the upper edge of {space.labels[dv + dw + dc + u]} is "
                             f"{x}, outside the space's box [{lo}, {hi}]")
        theta[dv + dw + dc + u] = (x - x0) / (hi - lo)
        params = scale_variable(params, *var, x0 / x)
    flat = np.concatenate([np.asarray(x, np.float64).ravel() for x in jax.tree.leaves(params)])
    if flat.shape != space.base_flat.shape:
        raise ValueError(f"params: expected {space.base_flat.size} numbers, got {flat.size}")
    flat[space.universe_edge] = space.base_flat[space.universe_edge]  # exact, whatever rounding
    is_learned = np.zeros(len(space.vertex_pos), bool)
    is_learned[space.learned] = True
    slot = -np.ones(len(space.vertex_pos), np.int64)
    slot[space.learned] = np.arange(dv)
    touched = np.zeros(flat.size, bool)
    for g in space.groups:
        for row in g:
            vals = flat[space.vertex_pos[row]]
            if np.any(np.diff(vals) < 0):
                raise ValueError(f"params: term vertices {vals.tolist()} are not ordered "
                                 f"(entry {space.vertex_pos[row[0]]} of the flat params)")
            rest = list(vals)
            for a in row:  # remove the pinned vertices (one occurrence each)
                if not is_learned[a]:
                    v0 = space.base_flat[space.vertex_pos[a]]
                    if v0 not in rest:
                        raise ValueError(f"params: a pinned vertex {v0} (on the boundary of "
                                         f"an input universe) was moved: term {vals.tolist()}")
                    rest.remove(v0)
            learned_rows = [a for a in row if is_learned[a]]
            for a, v in zip(learned_rows, sorted(rest)):
                j = slot[a]
                theta[j] = (v - space.base_flat[space.vertex_pos[a]]) / space.scale[j]
            touched[space.vertex_pos[row]] = True
    if dw:
        w = flat[space.weight_pos]
        if np.any(w < 0) or np.any(w > space.weight_max):
            raise ValueError("params: a rule weight is outside [0, max(1, base weight)]")
        theta[dv:dv + dw] = w - space.base_flat[space.weight_pos]
        touched[space.weight_pos] = True
    bad = np.nonzero(~touched & (flat != space.base_flat))[0]
    if bad.size:
        raise ValueError(f"params: entry {int(bad[0])} of the flat params (a range, height, "
                         f"default or unlearned weight) is {flat[bad[0]]}, the space keeps "
                         f"{space.base_flat[bad[0]]}")
    for j, f in enumerate(space.config_fields):
        x = float(getattr(cfg, f))
        lo, hi = space.config_lo[j], space.config_hi[j]
        if not lo <= x <= hi:
            raise ValueError(f"cfg.{f}: {x} is outside the space's box [{lo}, {hi}]")
        theta[dv + dw + j] = (x - float(getattr(space.config_base, f))) / (hi - lo)
    for f in FleetConfig._fields:
        if f not in space.config_fields and not np.array_equal(
                np.asarray(getattr(cfg, f), np.float64), getattr(space.config_base, f)):
            raise ValueError(f"cfg.{f}: the space keeps {getattr(space.config_base, f)}, got "
                             f"{np.asarray(getattr(cfg, f)).tolist()}")
    return theta


def space_digest(space: ParamSpace) -> str:
    """sha256 of everything that defines the space (base values, layout, boxes)."""
    h = hashlib.sha256()
    for a in (space.base_flat, space.vertex_pos, space.learned, space.scale, space.weight_pos,
              space.weight_max, space.config_lo, space.config_hi, *space.groups,
              space.universe_edge, space.universe_lo, space.universe_hi,
              *(np.asarray(v) for v in space.config_base)):
        a = np.ascontiguousarray(a)
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
    h.update(json.dumps([space.labels, space.config_fields, str(space.treedef)]).encode())
    return h.hexdigest()


# --------------------------------------------------------------------------- fitness

class FitnessWeights(NamedTuple):
    """Weights of the fitness J of one flight (module docstring; Python floats).

    Attributes:
        fail: per failed flight (not S). 1000.
        collision: at ``COLLISION_CAP`` (10) contact events or more; linear below. 200.
        deviation: ``· tanh(e_max / 0.2 m)``. 10.
        margin: ``· sigmoid((e_max - margin_m) / 0.01 m)``, a soft count of the flights
            whose max deviation exceeds ``margin_m``. 50.
        margin_m: that threshold, m. 0.18 (the 0.20 m target with a margin for the
            kinematic -> MJX deviation gap).
        time: ``· τ`` (time to goal over the horizon). 40.
    """

    fail: float = 1000.0
    collision: float = 200.0
    deviation: float = 10.0
    margin: float = 50.0
    margin_m: float = 0.18
    time: float = 40.0

    @property
    def bound(self) -> float:
        """The largest J (τ ≤ 2)."""
        return self.fail + self.collision + self.deviation + self.margin + 2 * self.time


#: The weights of generation 1 (sims/runs/fleet_learn_kinematic_h200): no margin term,
#: time weight 1 — the learned controllers were as slow as the tuned ones.
FITNESS_V1 = FitnessWeights(margin=0.0, time=1.0)
COLLISION_CAP, DEVIATION_SCALE_M, MARGIN_SCALE_M = 10, 0.2, 0.01


class FitnessTerms(NamedTuple):
    """The fitness of ONE flight and its parts (module docstring; lower is better)."""

    total: jax.Array  # () J
    success: jax.Array  # () bool, S
    collision: jax.Array  # () w_c·min(collisions, 10)/10
    deviation: jax.Array  # () w_d·tanh(e_max / 0.2) + w_m·sigmoid((e_max - e*) / 0.01)
    time: jax.Array  # () τ


def fitness_terms(metrics, course, horizon_s, weights: FitnessWeights | None = None
                  ) -> FitnessTerms:
    """Fitness of one flight from its :class:`~ds_jax.fleet.FlightMetrics`.

    Args:
        metrics: FlightMetrics of ONE flight.
        course: its :class:`~ds_jax.fleet.Course` (for the start-goal distance L, m).
        horizon_s: the flight's horizon H, s (``FlightSetup.horizon_s``).
        weights: :class:`FitnessWeights` (None: the defaults).

    Returns:
        :class:`FitnessTerms`; ``total`` = J of the module docstring, in
        ``[0, weights.bound]``.

    Example:
        A flight that reached the goal at 60 s of a 120 s horizon, no collision, max
        deviation 0.2 m: J = 10·tanh(1) + 50·sigmoid(2) + 40·0.5 = 71.64.
    """
    w = FitnessWeights() if weights is None else weights
    dt = float_dtype()
    n = jnp.asarray(metrics.collisions)
    success = metrics.reached_goal & (n == 0) & ~metrics.diverged
    e = jnp.asarray(metrics.max_distance_deviation_m, dt)
    e = jnp.where(jnp.isfinite(e), e, jnp.inf)
    dev = w.deviation * jnp.tanh(e / DEVIATION_SCALE_M)
    if w.margin:
        dev = dev + w.margin * jax.nn.sigmoid((jnp.minimum(e, 1e3) - w.margin_m)
                                              / MARGIN_SCALE_M)
    col = w.collision * jnp.minimum(n, COLLISION_CAP).astype(dt) / COLLISION_CAP
    d = jnp.asarray(course.goal - course.start, dt)
    length = jnp.maximum(jnp.sqrt(jnp.sum(d * d)), 1e-9)
    dend = jnp.asarray(metrics.final_goal_distance_m, dt)
    dend = jnp.where(jnp.isfinite(dend), dend, jnp.inf)
    t_goal = jnp.asarray(metrics.time_to_goal_s, dt)
    reached = metrics.reached_goal & jnp.isfinite(t_goal)
    tau = jnp.where(reached, jnp.clip(jnp.where(reached, t_goal, 0.0) / horizon_s, 0.0, 1.0),
                    1.0 + jnp.minimum(dend / length, 1.0))
    total = w.fail * (1.0 - success.astype(dt)) + col + dev + w.time * tau
    return FitnessTerms(total, success, col, dev, tau)


# --------------------------------------------------------------------------- evaluator


class RowResult(NamedTuple):
    """What the evaluator returns per flight row (R,)."""

    fitness: jax.Array  # (R,) J
    success: jax.Array  # (R,) bool
    collisions: jax.Array  # (R,) int32 events
    max_deviation_m: jax.Array  # (R,) m
    reached: jax.Array  # (R,) bool
    time_to_goal_s: jax.Array  # (R,) s (inf when not reached)
    diverged: jax.Array  # (R,) bool


def course_and_key(seed, capacity: int):
    """Course ``random_course(key(seed))`` and its flight key ``fold_in(key(seed), 1)``."""
    from ._scene import random_course

    k = jax.random.key(seed)
    return random_course(k, capacity), jax.random.fold_in(k, 1)


def make_evaluator(fly, space: ParamSpace, fcfg, chunk: int | None = None,
                   weights: FitnessWeights | None = None):
    """``evaluate(thetas (R, D), seeds (R,) int32) -> RowResult (R,)``: row r flies course
    ``seeds[r]`` (its key :func:`course_and_key`) with the controllers
    ``theta_to_params(thetas[r])`` — ONE jitted program (a vmap over rows; with ``chunk``,
    ``lax.map`` over blocks of ``chunk`` rows inside it, to bound memory).

    Args:
        fly: from :func:`~ds_jax.fleet.make_flight` (hard switch for the fitness).
        space: from :func:`make_space`.
        fcfg: the :class:`~ds_jax.fleet.FlightConfig` of every flight.
        chunk: rows per vmapped block (None: all rows at once).
        weights: :class:`FitnessWeights` (None: the defaults).
    """
    horizon = float(fly.setup.n_logs * fly.setup.log_every_s)
    cap = fly.setup.capacity
    low = fly.low

    def one(theta, seed):
        params, cfg = theta_to_params(space, theta)
        course, key = course_and_key(seed, cap)
        m = fly.core(key, params, cfg, course, fcfg, low).metrics
        ft = fitness_terms(m, course, horizon, weights)
        return RowResult(ft.total, ft.success, m.collisions, m.max_distance_deviation_m,
                         m.reached_goal, m.time_to_goal_s, m.diverged)

    def evaluate(thetas, seeds):
        if chunk:
            return jax.lax.map(lambda a: one(*a), (thetas, seeds), batch_size=int(chunk))
        return jax.vmap(one)(thetas, seeds)

    return jax.jit(evaluate)


def compiled_evaluator(setup, space: ParamSpace, fcfg, rows: int, chunk: int | None = None,
                       weights: FitnessWeights | None = None):
    """:func:`make_evaluator` for ``rows`` rows, compiled ahead of time and memoised (on the
    setup, the space's digest, ``fcfg``, ``rows``, ``chunk`` and the x64 flag): ``(evaluate,
    compile seconds)``. The setup is flown with the hard switch and without position log,
    as :func:`learn` flies it."""
    from ._sim import cached_flight, check_setup

    setup = check_setup(setup)._replace(log_positions=False, switch="hard", remat=False)
    x64 = bool(jax.config.jax_enable_x64)
    dtype = jnp.float64 if x64 else jnp.float32
    fkey = json.dumps({k: float(v) for k, v in fcfg._asdict().items()}, sort_keys=True)
    weights = FitnessWeights() if weights is None else weights
    key = ("eval", setup, space_digest(space), fkey, int(rows), chunk, x64, weights)
    return _cached(key, lambda: _compile(
        make_evaluator(cached_flight(setup), space, fcfg, chunk, weights),
        jnp.zeros((rows, space.size), dtype), jnp.zeros((rows,), jnp.int32)))


# --------------------------------------------------------------------------- settings


STRATEGIES = ("snes", "open_es", "sep_cma_es", "cma_es")
METHODS = ("es", "grad")


class LearnConfig(NamedTuple):
    """Settings of :func:`learn` (static; Python values).

    Attributes:
        method: ``"es"`` (evosax) or ``"grad"`` (Adam through the kinematic model).
        strategy: ES: ``"snes"`` (default; diagonal, scales to the ~400 dims),
            ``"open_es"`` (antithetic, Adam on the mean; even population),
            ``"sep_cma_es"``, ``"cma_es"`` (full covariance, D² memory).
        generations: total generations (ES) or steps (grad) of the run; a resumed run goes
            on to this number.
        population: ES population size P (>= 2).
        courses: training courses C per generation (the gradient's batch for ``grad``).
        val_courses: validation courses V (the mean is flown on them every generation).
        test_courses: test courses T, flown once at the end by the base and the result.
        sigma: initial ES standard deviation, in θ units (a fraction of each universe's
            width / config box).
        lr: learning rate (Adam) of ``open_es`` and ``grad``.
        resample: fresh training courses every generation (module docstring).
        learn_weights: also learn the rule weights.
        seed: RNG seed of the learner (ES samples); courses come from the splits.
        chunk: flight rows per vmapped block inside the one program (None: all).
        start_jitter: start-position jitter of every flight, m (the study's 0.1).
        fitness: :class:`FitnessWeights` of J.
    """

    method: str = "es"
    strategy: str = "snes"
    generations: int = 20
    population: int = 16
    courses: int = 16
    val_courses: int = 16
    test_courses: int = 32
    sigma: float = 0.01
    lr: float = 0.02
    resample: bool = True
    learn_weights: bool = False
    seed: int = 0
    chunk: int | None = None
    start_jitter: float = 0.1
    fitness: FitnessWeights = FitnessWeights()


def check_learn_config(lc) -> LearnConfig:
    """Validates a :class:`LearnConfig`; returns it."""
    if not isinstance(lc, LearnConfig):
        raise TypeError(f"config: expected a LearnConfig, got {type(lc).__name__}")
    if lc.method not in METHODS:
        raise ValueError(f"config.method: expected one of {METHODS}, got {lc.method!r}")
    if lc.strategy not in STRATEGIES:
        raise ValueError(f"config.strategy: expected one of {STRATEGIES}, got "
                         f"{lc.strategy!r}")

    def is_int(v):
        return isinstance(v, (int, np.integer)) and not isinstance(v, bool)

    for name, lo in (("generations", 1), ("population", 2), ("courses", 1),
                     ("val_courses", 1), ("test_courses", 0)):
        v = getattr(lc, name)
        if not is_int(v) or v < lo:
            raise ValueError(f"config.{name}: expected an int >= {lo}, got {v!r}")
    for name, r in (("courses", TRAIN_SEEDS), ("val_courses", VAL_SEEDS),
                    ("test_courses", TEST_SEEDS)):
        if getattr(lc, name) > len(r):
            raise ValueError(f"config.{name}: at most {len(r)} (the split's seeds), got "
                             f"{getattr(lc, name)}")
    if lc.method == "es" and lc.strategy == "open_es" and lc.population % 2:
        raise ValueError(f"config.population: open_es samples antithetic pairs, expected an "
                         f"even population, got {lc.population}")
    for name in ("sigma", "lr"):
        v = getattr(lc, name)
        if not isinstance(v, (int, float, np.floating, np.integer)) or isinstance(v, bool) \
                or not (math.isfinite(v) and v > 0):
            raise ValueError(f"config.{name}: expected a finite number > 0, got {v!r}")
    if not isinstance(lc.start_jitter, (int, float)) or not (
            math.isfinite(lc.start_jitter) and lc.start_jitter >= 0):
        raise ValueError(f"config.start_jitter: expected a finite number >= 0 (m), got "
                         f"{lc.start_jitter!r}")
    if not isinstance(lc.fitness, FitnessWeights):
        raise TypeError(f"config.fitness: expected a FitnessWeights, got "
                        f"{type(lc.fitness).__name__}")
    for name, v in lc.fitness._asdict().items():
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not (
                math.isfinite(v) and v >= 0):
            raise ValueError(f"config.fitness.{name}: expected a finite number >= 0, got {v!r}")
    if not is_int(lc.seed):
        raise ValueError(f"config.seed: expected an int, got {lc.seed!r}")
    if lc.chunk is not None and (not is_int(lc.chunk) or lc.chunk < 1):
        raise ValueError(f"config.chunk: expected None or an int >= 1, got {lc.chunk!r}")
    return lc


def learn_setup(mode: str = "kinematic"):
    """The flight setup of learning: the fleet study's batch setups with the tuned horizon
    (``kinematic``: the quick CPU batch, 44 × 36 sensor, 16 points, 24 Pv vectors, 170 s;
    ``mjx``: the GPU batch, full SR4000, 384 Pv vectors, 180 s); no position log."""
    from . import study

    if mode not in ("kinematic", "mjx"):
        raise ValueError(f"mode: expected 'kinematic' or 'mjx', got {mode!r}")
    return study.batch_setup(quick=mode == "kinematic", gpu=mode == "mjx", variant="tuned")


def base_settings(base="tuned"):
    """``(params, cfg, fcfg)`` of the starting point: a variant name (``"tuned"``,
    ``"design"``, ``"learned"``: ``study.flight_settings``) or a tuple."""
    from . import study

    if isinstance(base, str):
        if base not in study.VARIANTS:
            raise ValueError(f"base: expected one of {study.VARIANTS} or a (params, cfg, "
                             f"fcfg) tuple, got {base!r}")
        return study.flight_settings(base)
    if not (isinstance(base, tuple) and len(base) == 3):
        raise ValueError(f"base: expected one of {study.VARIANTS} or a (params, cfg, fcfg) "
                         f"tuple")
    return base


def _strategy(lc: LearnConfig, d: int, dtype):
    """(evosax strategy object, its params); evosax imported here only."""
    try:
        import evosax.algorithms as ea
    except ImportError:
        raise ImportError("ds_jax.fleet.learn with method='es' needs evosax: pip install "
                          "'ds_jax[learn]' (or pip install 'evosax>=0.3.2')") from None
    import optax

    x0 = jnp.zeros((d,), dtype)
    if lc.strategy == "snes":
        es = ea.SNES(population_size=lc.population, solution=x0)
    elif lc.strategy == "open_es":
        es = ea.Open_ES(population_size=lc.population, solution=x0,
                        optimizer=optax.adam(lc.lr),
                        std_schedule=optax.constant_schedule(lc.sigma))
    elif lc.strategy == "sep_cma_es":
        es = ea.Sep_CMA_ES(population_size=lc.population, solution=x0)
    else:
        es = ea.CMA_ES(population_size=lc.population, solution=x0)
    p = es.default_params
    if hasattr(p, "std_init"):
        p = p.replace(std_init=jnp.asarray(lc.sigma, dtype))
    return es, p


# --------------------------------------------------------------------------- programs

_PROGRAMS: dict = {}


def _cached(key, build):
    if key not in _PROGRAMS:
        if len(_PROGRAMS) > 16:
            _PROGRAMS.pop(next(iter(_PROGRAMS)))
        _PROGRAMS[key] = build()
    return _PROGRAMS[key]


def _compile(fn, *args):
    """AOT-compiles ``fn`` for ``args``: ``(compiled, seconds)``."""
    t0 = time.perf_counter()
    c = fn.lower(*args).compile()
    return c, time.perf_counter() - t0


class LearnResult(NamedTuple):
    """What :func:`learn` returns (also written to ``out/learn.json``)."""

    params: FleetParams  # the learned controllers (exported)
    cfg: FleetConfig
    fcfg: object  # FlightConfig (the base's)
    theta: np.ndarray  # (D,) their θ
    history: list  # one dict per generation
    summary: dict  # final evaluation (train/val/test of base and result, gaps, throughput)
    out: pathlib.Path


def _summary(rr: RowResult, sl) -> dict:
    """Host summary of the rows ``sl`` of a RowResult."""
    f = np.asarray(rr.fitness)[sl]
    s = np.asarray(rr.success)[sl]
    c = np.asarray(rr.collisions)[sl]
    e = np.asarray(rr.max_deviation_m, float)[sl]
    r = np.asarray(rr.reached)[sl]
    t = np.asarray(rr.time_to_goal_s, float)[sl]
    return {"n": int(f.size), "fitness": float(f.mean()), "success": float(s.mean()),
            "collision": float((c > 0).mean()), "collisions_mean": float(c.mean()),
            "within_020": float((np.isfinite(e) & (e <= 0.20)).mean()),
            "max_deviation_mean_m": float(e[np.isfinite(e)].mean()) if np.isfinite(e).any()
            else None,
            "reached": float(r.mean()),
            "time_to_goal_mean_s": float(t[r].mean()) if r.any() else None,
            "diverged": float(np.asarray(rr.diverged)[sl].mean())}


def _settings_doc(lc: LearnConfig, setup, space: ParamSpace, fcfg) -> dict:
    from . import study

    d = lc._asdict()
    d.pop("generations")
    d["fitness"] = lc.fitness._asdict()
    return {"learn": d, "setup": study._setup_dict(setup), "space": space_digest(space),
            "dims": space.size, "fcfg": {k: float(v) for k, v in fcfg._asdict().items()},
            "x64": bool(jax.config.jax_enable_x64), "format": 1}


# --------------------------------------------------------------------------- learn


def learn(out, config: LearnConfig = LearnConfig(), setup=None, base="tuned",
          progress: bool = True, on_generation=None) -> LearnResult:
    """Learns the fleet's controllers; resumes from ``out/checkpoint.npz`` when present.

    Each generation (ES): the strategy's population (P, D) is flown on the C training
    courses, the distribution's mean on the same C courses and on the V validation
    courses, all P·C + C + V flights in one call of one compiled program
    (:func:`make_evaluator`); the population's fitness (mean J over the C courses) goes
    to the strategy. The best θ so far is the mean with the lowest validation fitness.
    ``method="grad"``: per step one Adam update of θ on the smooth surrogate loss over
    the C training courses (kinematic, smooth switch), and θ flown on the C + V courses
    with the hard switch for the same records.

    Args:
        out: output folder (created). Holds ``checkpoint.npz`` (after every generation:
            the optimiser state — the ES state, or θ and the Adam state —, the last
            population and its fitness, the best θ so far with its validation fitness and
            generation, the RNG key, the generation; the history in its header),
            ``learn.json`` and ``learning_curve.png`` (after every generation), and at the
            end ``engines/<name>.fll`` (the learned engines, fuzzylite-readable) and
            ``config.json`` (FleetConfig, FlightConfig, θ).
        config: :class:`LearnConfig`.
        setup: :class:`~ds_jax.fleet.FlightSetup` of the flights (None:
            :func:`learn_setup` for kinematic mode); its switch, position log and remat
            are set by the learner. ``method="grad"`` needs ``mode="kinematic"``.
        base: the starting controllers, ``"tuned"`` (default), ``"design"`` or a
            ``(params, cfg, fcfg)`` tuple; ``θ = 0`` is the base.
        progress: a tqdm bar over generations.
        on_generation: optional ``callable(generation, record)`` called after each
            generation's checkpoint is written (raising from it interrupts the run; the
            next call resumes after that generation).

    Returns:
        :class:`LearnResult`.

    Raises:
        ValueError: bad settings; the flights of one generation would not fit in memory
            (``_sim.check_memory``); ``out`` holds a run with other settings.
        ImportError: ``method="es"`` without evosax installed.
        OutputLockedError: another live process is learning into ``out``
            (``ds_jax._util.output_lock``; an ``OSError``).

    Example::

        res = learn("runs/learn", LearnConfig(generations=5, population=8, courses=8,
                                              val_courses=8, test_courses=16))
        res.summary["learned"]["test"]["success"]
    """
    from .._util import output_lock
    from ._sim import (
        SWEEP_LOG_FIELDS,
        cached_flight,
        check_flight_config,
        check_memory,
        check_setup,
    )

    lc = check_learn_config(config)
    setup = learn_setup("kinematic") if setup is None else check_setup(setup)
    if lc.method == "grad" and setup.mode != "kinematic":
        raise ValueError(f"setup.mode: the gradient path needs the kinematic mode "
                         f"(differentiable), got {setup.mode!r}")
    setup = setup._replace(log_positions=False, switch="hard", remat=False)
    p0, c0, f0 = base_settings(base)
    fcfg = check_flight_config(f0)
    fcfg = fcfg._replace(start_jitter=jnp.asarray(lc.start_jitter, fcfg.start_jitter.dtype))
    space = make_space(p0, c0, lc.learn_weights)
    dtype = jnp.float64 if jax.config.jax_enable_x64 else jnp.float32
    n_rows = (lc.population * lc.courses if lc.method == "es" else 0) + lc.courses + \
        lc.val_courses
    check_memory(setup, min(n_rows, lc.chunk or n_rows), courses=n_rows,
                 fields=SWEEP_LOG_FIELDS, what=f"learn ({n_rows} flights per generation)")
    if lc.method == "grad":  # the position log of every training flight, and its backward
        check_memory(setup._replace(log_positions=True), 2 * lc.courses,
                     courses=lc.courses, what=f"learn --method grad ({lc.courses} courses)")
    if lc.method == "es":  # fail fast when evosax is missing
        es, esp, ask, tell = _cached(
            ("es", lc.strategy, lc.population, lc.courses, space.size, lc.sigma, lc.lr,
             jnp.dtype(dtype).name), lambda: _es_programs(lc, space.size, dtype))
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with output_lock(out):  # one run per folder: two would overwrite each other's state
        settings = _settings_doc(lc, setup, space, fcfg)
        skey = hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()
        d, c, v, es_path = space.size, lc.courses, lc.val_courses, lc.method == "es"
        pc = lc.population * c if es_path else 0
        rows = pc + c + v
        ev, compile_s = compiled_evaluator(setup, space, fcfg, rows, lc.chunk, lc.fitness)
        pkey = (setup, settings["space"], json.dumps(settings["fcfg"], sort_keys=True), lc.chunk,
                bool(jax.config.jax_enable_x64))
        key0 = jax.random.key(lc.seed)
        if es_path:
            with _evosax_numpy():
                s0 = es.init(jax.random.fold_in(key0, 0x5EED), jnp.zeros((d,), dtype), esp)
            state = {"es": _strong(s0),
                     "population": jnp.zeros((lc.population, d), dtype),
                     "population_fitness": jnp.zeros((lc.population,), dtype)}
        else:
            import optax

            opt = optax.adam(lc.lr)
            state = {"theta": jnp.zeros((d,), dtype), "adam": opt.init(jnp.zeros((d,), dtype))}
            gsetup = setup._replace(switch="smooth", remat=True, log_positions=True)
            grad_step, grad_compile_s = _cached(("grad", pkey, gsetup, c, lc.lr), lambda: _compile(
                _grad_program(cached_flight(gsetup), space, fcfg, opt), state["theta"],
                state["adam"], jnp.zeros((c,), jnp.int32)))
            compile_s += grad_compile_s
        state.update(best_theta=jnp.zeros((d,), dtype), best_val=jnp.asarray(np.inf, dtype),
                     best_generation=jnp.asarray(-1, jnp.int32), key=key0,
                     generation=jnp.asarray(0, jnp.int32))
        ckpt = out / "checkpoint.npz"
        history, gen = [], 0
        if ckpt.exists():
            from ..nets import load_checkpoint

            try:
                loaded, step, meta = load_checkpoint(ckpt, state)
            except ValueError as e:
                raise ValueError(f"{ckpt}: not a checkpoint of this learning run ({e}); use "
                                 f"another output folder or delete it") from None
            if meta.get("settings_key") != skey:
                raise ValueError(f"{ckpt}: a learning run with other settings (method, sizes, "
                                 f"strategy, setup, base or seed differ); use another output "
                                 f"folder or delete it")
            state, history, gen = loaded, list(meta.get("history", [])), int(step)
        bar = None
        if progress:
            from tqdm.auto import tqdm

            bar = tqdm(total=lc.generations, initial=min(gen, lc.generations), unit="gen",
                       desc=f"fleet learn ({lc.method})")
        first = True
        try:
            while gen < lc.generations:
                t0 = time.perf_counter()
                k_ask, k_tell = jax.random.split(jax.random.fold_in(state["key"], gen))
                tr = split_seeds("train", c, gen, lc.resample)
                va = split_seeds("val", v)
                if es_path:
                    pop, asked = ask(k_ask, state["es"])
                    mean = asked.mean
                    thetas = jnp.concatenate([jnp.repeat(pop, c, axis=0),
                                              jnp.broadcast_to(mean, (c + v, d))])
                    seeds = np.concatenate([np.tile(tr, lc.population), tr, va])
                else:
                    mean = state["theta"]
                    thetas = jnp.broadcast_to(mean, (c + v, d))
                    seeds = np.concatenate([tr, va])
                t1 = time.perf_counter()
                rr = ev(jnp.asarray(thetas, dtype), jnp.asarray(seeds, jnp.int32))
                jax.block_until_ready(rr)
                fly_s = time.perf_counter() - t1
                rec = {"generation": gen, "train_seeds": [int(tr[0]), int(tr[-1])],
                       "train": _summary(rr, slice(pc, pc + c)),
                       "val": _summary(rr, slice(pc + c, pc + c + v))}
                rec["gap_fitness"] = rec["val"]["fitness"] - rec["train"]["fitness"]
                if es_path:
                    new_es, fit = tell(k_tell, pop, rr.fitness[:pc], asked)
                    fit = np.asarray(fit)
                    rec["population"] = {
                        "fitness_mean": float(fit.mean()), "fitness_best": float(fit.min()),
                        "fitness_worst": float(fit.max()),
                        "success_mean": float(np.asarray(rr.success)[:pc].mean()),
                        "collision_mean": float((np.asarray(rr.collisions)[:pc] > 0).mean())}
                    std = getattr(new_es, "std", None)
                    if std is not None:
                        rec["sigma_mean"] = float(jnp.mean(jnp.asarray(std)))
                    new = dict(state, es=_strong(new_es), population=pop,
                               population_fitness=jnp.asarray(fit, dtype))
                else:
                    t2 = time.perf_counter()
                    th, adam, loss, gnorm, bad = jax.block_until_ready(grad_step(
                        state["theta"], state["adam"], jnp.asarray(tr, jnp.int32)))
                    grad_s = time.perf_counter() - t2
                    rec.update(loss=float(loss), grad_norm=float(gnorm),
                               nonfinite_grad_entries=int(bad), grad_s=grad_s,
                               grad_flights_per_s=c / grad_s)
                    new = dict(state, theta=th, adam=_strong(adam))
                if rec["val"]["fitness"] < float(state["best_val"]):
                    new.update(best_theta=jnp.asarray(mean, dtype),
                               best_val=jnp.asarray(rec["val"]["fitness"], dtype),
                               best_generation=jnp.asarray(gen, jnp.int32))
                new["generation"] = jnp.asarray(gen + 1, jnp.int32)
                rec.update(best_generation=int(new["best_generation"]), flights=int(seeds.size),
                           fly_s=fly_s, flights_per_s=float(seeds.size / fly_s),
                           wall_s=time.perf_counter() - t0,
                           compile_s=compile_s if first else None)
                first = False
                state, gen = new, gen + 1
                history.append(rec)
                _save(ckpt, state, gen, {"settings_key": skey, "settings": settings,
                                         "history": history})
                _write_progress(out, settings, history, lc)
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(val=f"{rec['val']['fitness']:.1f}",
                                    ok=f"{rec['val']['success']:.2f}")
                if on_generation is not None:
                    on_generation(gen, rec)
        finally:
            if bar is not None:
                bar.close()
        return _finish(out, lc, space, fcfg, state, history, settings, ev, rows, dtype,
                       compile_s)


def _es_programs(lc: LearnConfig, d: int, dtype):
    """``(strategy, its params, ask, tell)``; ``tell(key, pop, fit_rows (P·C,), state) ->
    (state', fitness (P,))`` averages the rows over the C courses first."""
    es, esp = _strategy(lc, d, dtype)
    ask_jit = jax.jit(lambda k, s: es.ask(k, s, esp))

    def ask(k, s):
        with _evosax_numpy():
            return ask_jit(k, s)

    def _tell(k, pop, fit_rows, s):
        fit = jnp.mean(fit_rows.reshape(lc.population, lc.courses), axis=1)
        s2, _ = es.tell(k, pop, fit, s, esp)
        return s2, fit

    tell_jit = jax.jit(_tell)

    def tell(*a):
        with _evosax_numpy():
            return tell_jit(*a)

    return es, esp, ask, tell


def _evosax_numpy():
    """evosax broadcasts ranks implicitly: allow it inside its calls, whatever the caller's
    ``jax_numpy_rank_promotion`` (the test suite raises)."""
    return jax.numpy_rank_promotion("allow")


def _strong(tree):
    """``tree`` with every numeric leaf a strongly typed array (a weak type, which a
    checkpoint cannot keep, would otherwise make a resumed run trace differently)."""
    def f(x):
        if isinstance(x, jax.Array) and jnp.issubdtype(x.dtype, jax.dtypes.prng_key):
            return x
        return jnp.asarray(np.asarray(x))

    return jax.tree.map(f, tree)


def _save(path, state, gen, meta):
    from ..nets import save_checkpoint

    save_checkpoint(path, state, gen, meta=meta)


def _grad_program(gfly, space: ParamSpace, fcfg, opt):
    """``step(theta, adam_state, seeds (C,)) -> (theta', adam', loss, |g|, n_nonfinite)``:
    one Adam step on the mean ``_tune.flight_loss`` over the C courses (entries of the
    gradient that are not finite are set to 0 and counted)."""
    import optax

    from ._tune import flight_loss

    cap = gfly.setup.capacity
    radius = gfly.model.airframe.radius

    def loss(theta, seeds):
        params, cfg = theta_to_params(space, theta)

        def one(seed):
            course, key = course_and_key(seed, cap)
            fl = gfly.core(key, params, cfg, course, fcfg, gfly.low)
            return flight_loss(fl, course, radius=radius)

        return jnp.mean(jax.vmap(one)(seeds))

    def step(theta, adam, seeds):
        val, g = jax.value_and_grad(loss)(theta, seeds)
        # entries whose derivative is not finite (the closed loop has a few, e.g. through
        # the deviation FIS on some courses) are left out of this step; a non-finite loss
        # skips the step
        ok = jnp.isfinite(g) & jnp.isfinite(val)
        g = jnp.where(ok, g, 0.0)
        upd, adam2 = opt.update(g, adam, theta)
        return (optax.apply_updates(theta, upd), adam2, val, jnp.linalg.norm(g),
                jnp.sum(~ok).astype(jnp.int32))

    return jax.jit(step)


def _write_progress(out, settings, history, lc):
    from .._util import atomic_json

    atomic_json(out / "learn.json", {"settings": settings, "history": history})
    plot_learning_curve(history, out / "learning_curve.png",
                        f"fleet learn: {lc.method}"
                        + (f" ({lc.strategy})" if lc.method == "es" else "")
                        + f", P = {lc.population}, C = {lc.courses}, V = {lc.val_courses}")


def _finish(out, lc, space, fcfg, state, history, settings, ev, rows, dtype, compile_s):
    """The final evaluation, the export and ``learn.json``.

    Flies the last mean on the validation courses (it has not been flown yet) and the
    first block of training courses, and the base (θ = 0), the best mean and the last mean
    on the T test courses; exports whichever of the best mean so far and the last mean
    has the lower validation fitness (generation 0's mean is the base, so the export is
    never worse than the base on the validation courses).
    """
    from .._util import atomic_json

    d = space.size
    last = state["es"].mean if lc.method == "es" else state["theta"]
    best = state["best_theta"]
    c, v, t = lc.courses, lc.val_courses, lc.test_courses
    tr, va, te = split_seeds("train", c), split_seeds("val", v), split_seeds("test", t)
    blocks = [(last, tr), (last, va), (jnp.zeros((d,), dtype), te), (best, te), (last, te)]
    thetas = jnp.concatenate([jnp.broadcast_to(jnp.asarray(th, dtype), (len(s), d))
                              for th, s in blocks])
    seeds = np.concatenate([s for _, s in blocks]).astype(np.int32)
    res = _run_rows(ev, thetas, seeds, rows, dtype)
    o = np.cumsum([0] + [len(s) for _, s in blocks])

    def part(k):
        return _summary(res, slice(o[k], o[k + 1])) if o[k + 1] > o[k] else None

    last_val = part(1)
    bg = int(state["best_generation"])
    use_last = bg < 0 or last_val["fitness"] < float(state["best_val"])
    theta = last if use_last else best
    by_gen = {h["generation"]: h for h in history}
    base_rec = by_gen.get(0)
    learned = ({"train": part(0), "val": last_val, "test": part(4)} if use_last else
               {"train": by_gen[bg]["train"] if bg in by_gen else None,
                "val": by_gen[bg]["val"] if bg in by_gen else None, "test": part(3)})
    summary = {
        "exported": "the last mean" if use_last else f"the mean of generation {bg}",
        "generations": len(history),
        "base": {"train": base_rec["train"] if base_rec else None,
                 "val": base_rec["val"] if base_rec else None, "test": part(2)},
        "learned": learned,
        "last_mean": {"train_first_block": part(0), "val": last_val},
        "compile_s": compile_s,
        "flights_per_s_median": float(np.median([h["flights_per_s"] for h in history]))
        if history else None,
        "seeds": {"train": [TRAIN_SEEDS.start, TRAIN_SEEDS.stop - 1],
                  "val": [int(va[0]), int(va[-1])],
                  "test": [int(te[0]), int(te[-1])] if t else None,
                  "reserved": list(RESERVED_SEEDS)},
    }
    gap = {}
    for split in ("val", "test"):
        if learned["train"] and learned[split]:
            gap[f"{split}_minus_train_fitness"] = (learned[split]["fitness"]
                                                   - learned["train"]["fitness"])
            gap[f"{split}_minus_train_success"] = (learned[split]["success"]
                                                   - learned["train"]["success"])
    summary["generalisation_gap"] = gap
    params, cfg = theta_to_params(space, jnp.asarray(theta, dtype))
    export_learned(out, params, cfg, fcfg, np.asarray(theta), space)
    atomic_json(out / "learn.json", {"settings": settings, "history": history,
                                     "summary": summary})
    return LearnResult(params, cfg, fcfg, np.asarray(theta), history, summary, out)


def _run_rows(ev, thetas, seeds, rows: int, dtype) -> RowResult:
    """Flies any number of rows with the compiled ``rows``-row evaluator (padding the last
    call with copies of row 0)."""
    n = int(seeds.size)
    parts = []
    for lo in range(0, max(n, 1), rows):
        idx = np.arange(lo, lo + rows)
        idx = np.where(idx < n, idx, 0)
        r = ev(jnp.asarray(thetas, dtype)[idx], jnp.asarray(seeds[idx], jnp.int32))
        k = min(rows, n - lo)
        parts.append(jax.tree.map(lambda x, k=k: np.asarray(x)[:k], r))
    return RowResult(*(np.concatenate([getattr(p, f) for p in parts])
                       for f in RowResult._fields))


def export_learned(out, params: FleetParams, cfg: FleetConfig, fcfg, theta=None,
                   space=None, sp_memory: int = 0):
    """Writes ``out/engines/<engine>.fll`` (the eight engines with ``params``: the shipped
    structure and operators, so fuzzylite opens them; ds_jax flies them with
    ``inference="product"``) and ``out/config.json`` (``cfg``, ``fcfg``, if given θ with
    its labels, and a nonzero ``sp_memory``: the ``FlightSetup.sp_memory`` the variant flies
    with, read back by :func:`learned_sp_memory`). Atomic writes."""
    if not isinstance(sp_memory, int) or isinstance(sp_memory, bool) or sp_memory < 0:
        raise ValueError(f"sp_memory: expected an int >= 0, got {sp_memory!r}")
    from .._util import atomic_json, atomic_write
    from ..fuzzy import write_fll

    out = pathlib.Path(out)
    (out / "engines").mkdir(parents=True, exist_ok=True)
    mam = _engines("mamdani")
    for field, name in ENGINES.items():
        ep = jax.tree.map(lambda x: np.asarray(x, np.float64), getattr(params, field))
        text = write_fll(mam[field], ep)
        atomic_write(out / "engines" / f"{name}.fll",
                     lambda fh, text=text: fh.write(text.encode("utf-8")))
    doc = {"FleetConfig": {k: np.asarray(v, np.float64).tolist() for k, v in
                           cfg._asdict().items()},
           "FlightConfig": {k: float(v) for k, v in fcfg._asdict().items()},
           "engines": {f: f"engines/{n}.fll" for f, n in ENGINES.items()}}
    if sp_memory:
        doc["FlightSetup"] = {"sp_memory": sp_memory}
    if theta is not None and space is not None:
        doc["theta"] = dict(zip(space.labels, np.asarray(theta, float).tolist()))
        doc["config_bounds"] = {f: [float(space.config_lo[j]), float(space.config_hi[j])]
                                for j, f in enumerate(space.config_fields)}
    atomic_json(out / "config.json", doc)


def load_learned(folder):
    """``(params, cfg, fcfg)`` from a folder written by :func:`export_learned` / :func:`learn`.

    The engines are read with ``ds_jax.fuzzy.load_fll`` (their structure must match the
    shipped engines'); values are checked by ``check_params`` / ``check_config``.
    """
    from ..fuzzy import load_fll
    from ._sim import FlightConfig, check_flight_config

    folder = pathlib.Path(folder)
    doc = json.loads((folder / "config.json").read_text())
    ref = _engines("product")
    fields = {}
    for field, name in ENGINES.items():
        eng = load_fll(folder / "engines" / f"{name}.fll")
        if jax.tree.structure(eng.params) != jax.tree.structure(ref[field].params):
            raise ValueError(f"{folder}/engines/{name}.fll: not the structure of the shipped "
                             f"{name!r} engine")
        fields[field] = eng.params
    dt = jnp.float64 if jax.config.jax_enable_x64 else jnp.float32
    params = check_params(jax.tree.map(lambda x: jnp.asarray(x, dt), FleetParams(**fields)))
    try:
        cfg = FleetConfig(**{k: jnp.asarray(doc["FleetConfig"][k], dt)
                             for k in FleetConfig._fields})
        fcfg = FlightConfig(**{k: jnp.asarray(doc["FlightConfig"][k], dt)
                               for k in FlightConfig._fields})
    except (KeyError, TypeError) as e:
        raise ValueError(f"{folder}/config.json: missing or malformed field ({e})") from None
    return params, check_config(cfg), check_flight_config(fcfg)


def learned_sp_memory(folder) -> int:
    """The ``FlightSetup.sp_memory`` an exported variant flies with (its ``config.json``'s
    ``FlightSetup`` block; 0 when it has none, as every export before 2026-12-24)."""
    path = pathlib.Path(folder) / "config.json"
    v = json.loads(path.read_text()).get("FlightSetup", {}).get("sp_memory", 0)
    if not isinstance(v, int) or isinstance(v, bool) or v < 0:
        raise ValueError(f"{path}: FlightSetup.sp_memory: expected an int >= 0, got {v!r}")
    return v


# --------------------------------------------------------------------------- figure


def plot_learning_curve(history, path, title: str = ""):
    """Fitness, success and collision rate per generation (population, the mean on the
    training and the validation courses). Writes ``path`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    g = [h["generation"] for h in history]
    fig, axs = plt.subplots(1, 3, figsize=(15, 4))
    has_pop = bool(history) and "population" in history[0]
    for ax, key, lab in ((axs[0], "fitness", "fitness (lower is better)"),
                         (axs[1], "success", "success rate"),
                         (axs[2], "collision", "flights with a collision")):
        ax.plot(g, [h["train"][key] for h in history], "o-", label="mean θ, training courses")
        ax.plot(g, [h["val"][key] for h in history], "s-", label="mean θ, validation courses")
        if has_pop:
            pk = {"fitness": "fitness_mean", "success": "success_mean",
                  "collision": "collision_mean"}[key]
            ax.plot(g, [h["population"][pk] for h in history], "--", color="0.5",
                    label="population mean")
            if key == "fitness":
                ax.plot(g, [h["population"]["fitness_best"] for h in history], ":",
                        color="0.3", label="population best")
        ax.set_xlabel("generation")
        ax.set_title(lab)
        ax.grid(True, alpha=0.3)
    axs[0].legend(fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    from .._util import atomic_write

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    atomic_write(path, lambda fh: fh.write(buf.getvalue()))
    return path


__all__ = ["CONFIG_BOUNDS", "FITNESS_V1", "UNIVERSE_BOUNDS", "FitnessTerms", "FitnessWeights",
           "LearnConfig", "LearnResult", "METHODS",
           "ParamSpace", "RESERVED_SEEDS", "RowResult", "STRATEGIES", "TEST_SEEDS",
           "TRAIN_SEEDS", "VAL_SEEDS", "compiled_evaluator", "learn_setup", "export_learned",
           "fitness_terms", "learn", "load_learned", "make_evaluator", "make_space",
           "params_to_theta", "plot_learning_curve", "split_seeds", "theta_to_params"]
