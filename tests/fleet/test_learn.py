"""Learning the fleet's controllers (ds_jax.fleet._learn, ``ds-jax fleet learn``).

Oracles: the base variant's own arrays (θ = 0 gives them back bit for bit); the FLL
reader's order checks (``ds_jax.fuzzy._terms.check_params``, fuzzylite's rules) and the
config validator on any θ; hand-computed fitness values (``math.tanh``); the fitness's
lexicographic property on random metrics; an uninterrupted run as the oracle of a resumed
one (bit-identical); disjointness of the seed splits from the evaluation seeds.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ds_jax import fleet
from ds_jax.fleet import _learn as L
from ds_jax.fleet import study
from ds_jax.fleet._config import ENGINES, _engines
from ds_jax.fleet._sensing import SR4000
from ds_jax.fleet._sim import FlightMetrics, FlightSetup
from ds_jax.fuzzy import load_fll, write_fll
from ds_jax.fuzzy._terms import check_params as check_term

P_T, C_T, F_T = study.flight_settings("tuned")
SPACE = L.make_space(P_T, C_T)
TO_PARAMS = jax.jit(lambda th: L.theta_to_params(SPACE, th))
# tiny flights: 2 s, a 8 x 6 sensor, 6 Pv vectors (compiles in ~15 s on the 2-core CPU)
TINY = FlightSetup(mode="kinematic", dt=0.01, substeps=5, horizon_s=2.0, n_face=1,
                   sensor=SR4000._replace(n_h=8, n_v=6), n_points=4)
LC = L.LearnConfig(generations=2, population=4, courses=2, val_courses=2, test_courses=2)
FUZZ = settings(max_examples=100, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow])


def leaves(tree):
    return [np.asarray(x) for x in jax.tree.leaves(tree)]


def term_rows(params):
    """(field, io, var index, term name, kind, vertices) of every term of ``params``."""
    out = []
    for field in ENGINES:
        s, ep = _engines("product")[field].structure, getattr(params, field)
        for io, vars_, pv in (("in", s.inputs, ep.inputs), ("out", s.outputs, ep.outputs)):
            for i, (var, p) in enumerate(zip(vars_, pv)):
                for t, vec in zip(var.terms, p.terms):
                    out.append((field, io, i, t.name, t.kind, np.asarray(vec, float)))
    return out


# ----------------------------------------------------------------------------- space


@pytest.mark.parametrize("variant", ["tuned", "design"])
def test_theta_zero_is_the_base_exactly(variant):
    p0, c0, _ = study.flight_settings(variant)
    space = SPACE if variant == "tuned" else L.make_space(p0, c0)
    p, c = L.theta_to_params(space, np.zeros(space.size))
    for a, b in zip(leaves(p), leaves(p0)):
        np.testing.assert_array_equal(a, b)
    for f in fleet.FleetConfig._fields:
        np.testing.assert_array_equal(np.asarray(getattr(c, f)), np.asarray(getattr(c0, f)))
    np.testing.assert_array_equal(L.params_to_theta(space, p0, c0), np.zeros(space.size))


def test_space_layout():
    # the eight engines have 502 Triangle/Trapezoid vertices; those of the input universes'
    # shoulders (on/outside the lock-range boundary) are pinned; 18 config fields
    n_vertices = sum({"Triangle": 3, "Trapezoid": 4}[r[4]] for r in term_rows(P_T))
    assert n_vertices == 502 == SPACE.vertex_pos.size
    assert SPACE.size == SPACE.learned.size + len(L.CONFIG_BOUNDS) + len(L.UNIVERSE_BOUNDS)
    assert SPACE.size == len(set(SPACE.labels))
    assert "cfg.worker_lateral_gain" in SPACE.labels
    assert "worker_vx.in0.A1[2]" in SPACE.labels and "worker_vx.in0.A1[0]" not in SPACE.labels
    assert "worker_vx.out0.A1[0]" in SPACE.labels  # outputs are not pinned
    with_w = L.make_space(P_T, C_T, learn_weights=True)
    assert with_w.size == SPACE.size + 260  # 60 + 18 + 4 + 5 + 5 + 75 + 75 + 18 rules


def test_theta_moves_one_vertex_by_its_universe_width():
    j = SPACE.labels.index("worker_vx.in0.A2[1]")  # tuned: range [0, 0.6], A2 b = 0.06
    th = np.zeros(SPACE.size)
    th[j] = 0.05
    p, _ = L.theta_to_params(SPACE, th)
    got = np.asarray(p.worker_vx.inputs[0].terms[1])
    want = np.asarray(P_T.worker_vx.inputs[0].terms[1]).copy()  # [0.03, 0.06, 0.06, 0.09]
    want[1] += 0.05 * 0.6  # b -> 0.09, past c: the term is re-sorted
    np.testing.assert_allclose(got, np.r_[np.sort(want[:4]), want[4]], rtol=0, atol=1e-15)
    k = SPACE.labels.index("cfg.cube_half")  # box [0.2, 1.5], tuned 0.6
    th = np.zeros(SPACE.size)
    th[k] = 0.1
    assert float(L.theta_to_params(SPACE, th)[1].cube_half) == pytest.approx(0.6 + 0.13, abs=1e-15)
    th[k] = 100.0
    assert float(L.theta_to_params(SPACE, th)[1].cube_half) == 1.5


def test_theta_scales_the_leader_speed_universe():
    # tuned: vx universe [0, 0.37]; the box of its upper edge is [0.2, 1.0] m/s
    j = SPACE.labels.index("universe.leader_position.out0")
    assert j == SPACE.size - 1
    th = np.zeros(SPACE.size)
    th[j] = 0.2  # x = 0.37 + 0.8 * 0.2 = 0.53 m/s
    p, _ = L.theta_to_params(SPACE, th)
    f = 0.53 / 0.37
    vx, vx0 = p.leader_position.outputs[0], P_T.leader_position.outputs[0]
    np.testing.assert_allclose(np.asarray(vx.range), [0.0, 0.53], rtol=1e-15)
    for t, t0 in zip(vx.terms, vx0.terms):
        np.testing.assert_allclose(np.asarray(t)[:4], np.asarray(t0)[:4] * f, rtol=1e-14)
        assert float(np.asarray(t)[4]) == float(np.asarray(t0)[4])  # height kept
    wz = p.leader_position.outputs[1]  # the other outputs keep their universe
    np.testing.assert_array_equal(np.asarray(wz.range),
                                  np.asarray(P_T.leader_position.outputs[1].range))
    np.testing.assert_allclose(L.params_to_theta(SPACE, p, C_T)[j], 0.2, rtol=1e-12)
    th[j] = -50.0  # clipped at the box: 0.2 m/s
    p, _ = L.theta_to_params(SPACE, th)
    assert float(np.asarray(p.leader_position.outputs[0].range)[1]) == pytest.approx(0.2)


def test_theta_to_params_jit_vmap_and_grad():
    rng = np.random.default_rng(0)
    ths = rng.normal(0, 0.1, (3, SPACE.size))
    batched = jax.jit(jax.vmap(lambda th: L.theta_to_params(SPACE, th)))(jnp.asarray(ths))
    for i in range(3):
        one = L.theta_to_params(SPACE, ths[i]) if i == 0 else TO_PARAMS(jnp.asarray(ths[i]))
        for a, b in zip(leaves(one), leaves(batched)):  # eager/jit == vmap
            np.testing.assert_allclose(a, b[i], rtol=0, atol=1e-14)

    def total(th):
        p, c = L.theta_to_params(SPACE, th)
        return sum(jnp.sum(x) for x in jax.tree.leaves(p)) + c.switch_distance

    g = np.asarray(jax.jit(jax.grad(total))(jnp.zeros(SPACE.size)))
    assert np.all(np.isfinite(g))
    # d(sum of vertices)/dθ_j = the universe width of vertex j (a sort permutes, keeps sums)
    np.testing.assert_allclose(g[:SPACE.learned.size], SPACE.scale, rtol=1e-12)


def random_theta(seed, scale, kind):
    rng = np.random.default_rng(seed)
    if kind == "normal":
        return rng.normal(0.0, scale, SPACE.size)
    if kind == "signs":
        return scale * rng.choice([-1.0, 1.0], SPACE.size)
    return np.full(SPACE.size, scale * (1.0 if kind == "plus" else -1.0))


THETAS = st.tuples(st.integers(0, 2 ** 31), st.sampled_from([1e-3, 0.1, 1.0, 30.0, 1e3, 1e6]),
                   st.sampled_from(["normal", "signs", "plus", "minus"]))


@FUZZ
@given(THETAS)
def test_any_theta_is_a_valid_engine(args):
    th = random_theta(*args)
    p, c = TO_PARAMS(jnp.asarray(th))
    fleet.check_params(p)
    fleet.check_config(c)
    for field, io, i, name, kind, vec in term_rows(p):
        assert np.all(np.isfinite(vec)), (field, name)
        check_term(kind, name, vec)  # the FLL reader's rule: ordered vertices
    # config: strictly inside what check_config accepts, and inside the boxes
    for j, f in enumerate(SPACE.config_fields):
        x = float(getattr(c, f))
        assert SPACE.config_lo[j] <= x <= SPACE.config_hi[j]
    # the round trip: theta_to_params(params_to_theta(theta_to_params(θ))) == theta_to_params(θ)
    th2 = L.params_to_theta(SPACE, p, c)
    p2, c2 = TO_PARAMS(jnp.asarray(th2))
    for a, b in zip(leaves(p2), leaves(p)):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * max(1.0, args[1]))
    for a, b in zip(leaves(c2), leaves(c)):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)


@FUZZ
@given(st.integers(0, 2 ** 31))
def test_params_to_theta_inverts_for_small_theta(seed):
    # small steps: θ comes back itself, except for vertices tied at the base (b = c of a
    # triangular trapezoid), which a step may swap (the θ read back is the swapped one),
    # and config numbers clipped at the edge of their box
    th = np.random.default_rng(seed).normal(0.0, 1e-4, SPACE.size)
    p, c = TO_PARAMS(jnp.asarray(th))
    back = L.params_to_theta(SPACE, p, c)
    base_v = SPACE.base_flat[SPACE.vertex_pos]
    tied = np.zeros(SPACE.size, bool)
    for g in SPACE.groups:
        for row in g:
            for a in row:
                if np.sum(base_v[row] == base_v[a]) > 1 and a in SPACE.learned:
                    tied[int(np.nonzero(SPACE.learned == a)[0][0])] = True
    # a config number at its box's edge (a weight of 0 or 1) is clipped by a step outwards
    dv = SPACE.learned.size
    for j, f in enumerate(SPACE.config_fields):
        x = float(getattr(C_T, f))
        if x in (SPACE.config_lo[j], SPACE.config_hi[j]):
            tied[dv + j] = True
    assert 0 < tied.sum() < SPACE.size / 2
    np.testing.assert_allclose(back[~tied], th[~tied], rtol=0, atol=1e-11)


def test_params_to_theta_refuses_what_the_space_does_not_hold():
    with pytest.raises(ValueError, match="cfg.vd_cruiser"):
        L.params_to_theta(SPACE, P_T, C_T._replace(vd_cruiser=C_T.vd_cruiser * 2))
    rng = P_T.worker_vx.inputs[0]._replace(range=jnp.asarray([0.0, 0.7]))
    p = P_T._replace(worker_vx=P_T.worker_vx._replace(inputs=(rng,)))
    with pytest.raises(ValueError, match="range, height"):
        L.params_to_theta(SPACE, p, C_T)
    with pytest.raises(ValueError, match="cube_half"):
        L.params_to_theta(SPACE, P_T, C_T._replace(cube_half=jnp.asarray(9.0)))


def test_learned_engines_round_trip_through_fll():
    th = random_theta(3, 0.5, "normal")
    p, c = TO_PARAMS(jnp.asarray(th))
    mam = _engines("mamdani")
    for field, name in ENGINES.items():
        ep = jax.tree.map(lambda x: np.asarray(x, float), getattr(p, field))
        eng = load_fll(write_fll(mam[field], ep))  # the reader's checks pass
        for a, b in zip(leaves(eng.params), leaves(ep)):
            np.testing.assert_array_equal(a, b)


# ----------------------------------------------------------------------------- fitness


def metrics(collisions=0, dev=0.1, reached=True, t=60.0, d_end=0.5, diverged=False):
    f = {k: jnp.asarray(0.0) for k in FlightMetrics._fields}
    f.update(collisions=jnp.asarray(collisions, jnp.int32), max_distance_deviation_m=jnp.asarray(
        dev), reached_goal=jnp.asarray(reached), time_to_goal_s=jnp.asarray(
        t if reached else np.inf), final_goal_distance_m=jnp.asarray(d_end),
        diverged=jnp.asarray(diverged))
    return FlightMetrics(**f)


COURSE = fleet.Course(jnp.asarray([0.0, 0.0, 2.0]), jnp.asarray([30.0, 0.0, 2.0]),
                      fleet.empty_obstacles(2))


def sig(x):
    return 1.0 / (1.0 + math.exp(-x))


# FitnessWeights(): 1000 fail, 200 at 10 collisions, 10 tanh(e / 0.2), 50 sigmoid((e - 0.18) /
# 0.01), 40 tau
@pytest.mark.parametrize("m, want", [
    # success at 60 of 120 s, 0.2 m: 10 tanh(1) + 50 sigmoid(2) + 40 * 60/120
    (metrics(dev=0.2, t=60.0), 10 * math.tanh(1.0) + 50 * sig(2.0) + 20.0),
    # 3 collisions, goal at 100 s, 0.1 m
    (metrics(collisions=3, dev=0.1, t=100.0),
     1000 + 60 + 10 * math.tanh(0.5) + 50 * sig(-8.0) + 40 * 100 / 120),
    # 50 collisions are capped at 10: + 200; e = 0: sigmoid(-18)
    (metrics(collisions=50, dev=0.0, t=120.0), 1000 + 200 + 50 * sig(-18.0) + 40.0),
    # goal not reached, 15 m of the 30 m left: tau = 1 + 0.5
    (metrics(dev=0.4, reached=False, d_end=15.0),
     1000 + 10 * math.tanh(2.0) + 50 * sig(22.0) + 40 * 1.5),
    # a non-finite deviation counts as infinite: 10 + 50
    (metrics(dev=np.nan, t=0.0), 60.0),
])
def test_fitness_hand_values(m, want):
    ft = L.fitness_terms(m, COURSE, 120.0)
    assert float(ft.total) == pytest.approx(want, rel=1e-12)
    assert bool(ft.success) == (want < 1000)


# FITNESS_V1, the weights of the first learned variant: no margin term, time weight 1
@pytest.mark.parametrize("m, want", [
    (metrics(dev=0.2, t=60.0), 10 * math.tanh(1.0) + 0.5),
    (metrics(collisions=3, dev=0.1, t=100.0), 1000 + 60 + 10 * math.tanh(0.5) + 100 / 120),
    (metrics(collisions=50, dev=0.0, t=120.0), 1000 + 200 + 0.0 + 1.0),
    (metrics(dev=0.4, reached=False, d_end=15.0), 1000 + 10 * math.tanh(2.0) + 1.5),
    # further than the course length from the goal: tau capped at 2
    (metrics(dev=0.0, reached=False, d_end=45.0), 1000 + 2.0),
    # diverged counts as a failure even at the goal
    (metrics(dev=0.0, t=12.0, diverged=True), 1000 + 0.1),
    (metrics(dev=np.nan, t=0.0), 10.0),
])
def test_fitness_v1_hand_values(m, want):
    ft = L.fitness_terms(m, COURSE, 120.0, L.FITNESS_V1)
    assert float(ft.total) == pytest.approx(want, rel=1e-12)


FIT = jax.jit(lambda m: L.fitness_terms(m, COURSE, 120.0).total)
FIT_V1 = jax.jit(lambda m: L.fitness_terms(m, COURSE, 120.0, L.FITNESS_V1).total)
METRICS = st.builds(lambda c, e, r, t, d, v: metrics(c, e, r, t, d, v),
                    st.integers(0, 30), st.floats(0, 5), st.booleans(), st.floats(0, 120),
                    st.floats(0, 60), st.booleans())


@FUZZ
@given(METRICS, METRICS)
def test_fitness_is_lexicographic_in_effect(a, b):
    fa, fb = float(FIT(a)), float(FIT(b))
    assert 0.0 <= fa <= L.FitnessWeights().bound == 1340.0

    def ok(m):
        return bool(m.reached_goal) and int(m.collisions) == 0 and not bool(m.diverged)

    if ok(a) and not ok(b):
        assert fa < fb
    # v1 is lexicographic in collisions too (one event, 20, outweighs deviation and time, 12)
    va, vb = float(FIT_V1(a)), float(FIT_V1(b))
    assert 0.0 <= va <= L.FITNESS_V1.bound == 1212.0
    if ok(a) and not ok(b):
        assert va < vb
    if ok(a) == ok(b) and min(int(a.collisions), 10) < min(int(b.collisions), 10):
        assert va < vb


# ----------------------------------------------------------------------------- seeds


def test_seed_splits_are_disjoint_and_hold_no_evaluation_seed():
    ranges = [L.TRAIN_SEEDS, L.VAL_SEEDS, L.TEST_SEEDS]
    for i, a in enumerate(ranges):
        for b in ranges[i + 1:]:
            assert a.stop <= b.start or b.stop <= a.start
        for s in (0, 2021, 90210, *L.RESERVED_SEEDS):
            assert s not in a
    tr0 = L.split_seeds("train", 8, 0, True)
    tr1 = L.split_seeds("train", 8, 1, True)
    assert not set(tr0) & set(tr1) and set(tr0) == set(L.split_seeds("train", 8, 5, False))
    assert L.split_seeds("train", 3, len(L.TRAIN_SEEDS), True).tolist() == [1_000_000,
                                                                          1_000_001,
                                                                          1_000_002]
    # no course key of a split equals a key the study batch (split(key(2021), 2048)) or the
    # CLI (key(seed), fold_in(key(seed), 1), split(key(0), 2 B)) flies with
    def raw(keys):
        return {tuple(r) for r in np.asarray(jax.random.key_data(keys)).reshape(-1, 2)}

    evals = raw(jax.random.split(jax.random.key(2021), 2048)) | raw(
        jax.random.split(jax.random.key(0), 64))
    for s in L.RESERVED_SEEDS:
        evals |= raw(jax.random.key(s)[None]) | raw(jax.random.fold_in(jax.random.key(s),
                                                                       1)[None])
    ours = np.concatenate([L.split_seeds("train", 512, g, True) for g in range(4)]
                          + [L.split_seeds("val", 512), L.split_seeds("test", 512)])
    keys = jax.vmap(jax.random.key)(jnp.asarray(ours))
    assert not raw(keys) & evals
    assert not raw(jax.vmap(lambda k: jax.random.fold_in(k, 1))(keys)) & evals
    with pytest.raises(ValueError, match="split"):
        L.split_seeds("holdout", 2)
    with pytest.raises(ValueError, match="n: expected"):
        L.split_seeds("val", len(L.VAL_SEEDS) + 1)


# ----------------------------------------------------------------------------- flights


ROWS = LC.population * LC.courses + LC.courses + LC.val_courses  # learn's program size


@pytest.fixture(scope="module")
def tiny_eval():
    """The compiled evaluator learn(LC, TINY) uses (memoised: compiled once per module)."""
    fcfg = F_T._replace(start_jitter=jnp.asarray(0.1))
    return L.compiled_evaluator(TINY, SPACE, fcfg, ROWS)[0]


def test_extreme_thetas_fly_finite(tiny_eval):
    ths = np.stack([np.zeros(SPACE.size), random_theta(0, 1e6, "plus"),
                    random_theta(0, 1e6, "minus"), random_theta(1, 1e6, "signs"),
                    random_theta(2, 1e3, "normal"), random_theta(3, 1.0, "normal")])
    ths = np.concatenate([ths, ths])
    seeds = np.asarray(L.split_seeds("val", ROWS), np.int32)
    r = tiny_eval(jnp.asarray(ths), jnp.asarray(seeds))
    f = np.asarray(r.fitness)
    assert np.all(np.isfinite(f)) and np.all((f >= 0) & (f <= 1212))
    assert np.all(np.isfinite(np.asarray(r.max_deviation_m)))
    assert not np.any(np.asarray(r.diverged))
    # rows are independent: swapping two rows swaps their results
    r2 = tiny_eval(jnp.asarray(ths[::-1]), jnp.asarray(seeds[::-1]))
    np.testing.assert_array_equal(np.asarray(r2.fitness), f[::-1])


# ----------------------------------------------------------------------------- learn


def strip(history):
    timing = ("fly_s", "wall_s", "flights_per_s", "compile_s")
    return [{k: v for k, v in h.items() if k not in timing} for h in history]


def checkpoint_arrays(path):
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files if k != "__ds_jax_header__"}


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    out = tmp_path_factory.mktemp("learn_a")
    return L.learn(out, LC, TINY, progress=False)


class Interrupt(Exception):
    pass


def test_resume_after_an_interruption_is_bit_identical(uninterrupted, tmp_path):
    seen = []

    def stop(gen, rec):
        seen.append(gen)
        if gen == 1:
            raise Interrupt

    with pytest.raises(Interrupt):
        L.learn(tmp_path, LC, TINY, progress=False, on_generation=stop)
    assert seen == [1] and (tmp_path / "checkpoint.npz").exists()
    assert not (tmp_path / "engines").exists()  # exported only at the end
    res = L.learn(tmp_path, LC, TINY, progress=False)
    a = checkpoint_arrays(uninterrupted.out / "checkpoint.npz")
    b = checkpoint_arrays(tmp_path / "checkpoint.npz")
    assert sorted(a) == sorted(b)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    np.testing.assert_array_equal(res.theta, uninterrupted.theta)
    assert strip(res.history) == strip(uninterrupted.history)
    for name in ENGINES.values():
        assert ((tmp_path / "engines" / f"{name}.fll").read_text()
                == (uninterrupted.out / "engines" / f"{name}.fll").read_text())
    # going on to more generations continues the same run; other settings are refused
    with pytest.raises(ValueError, match="other settings"):
        L.learn(tmp_path, LC._replace(seed=1), TINY, progress=False)


def test_learn_outputs(uninterrupted):
    out, res = uninterrupted.out, uninterrupted
    doc = json.loads((out / "learn.json").read_text())
    assert [h["generation"] for h in doc["history"]] == [0, 1]
    h0 = doc["history"][0]
    assert h0["flights"] == 4 * 2 + 2 + 2 and h0["train_seeds"] == [1_000_000, 1_000_001]
    assert doc["history"][1]["train_seeds"] == [1_000_002, 1_000_003]  # resampled
    assert h0["gap_fitness"] == pytest.approx(h0["val"]["fitness"] - h0["train"]["fitness"])
    s = doc["summary"]
    assert s["seeds"]["test"] == [3_000_000, 3_000_001]
    assert set(s["generalisation_gap"]) >= {"val_minus_train_fitness",
                                           "test_minus_train_fitness"}
    # the exported θ is never worse than the base on the validation courses
    assert s["learned"]["val"]["fitness"] <= s["base"]["val"]["fitness"]
    assert (out / "learning_curve.png").stat().st_size > 10_000
    # the exported engines and config read back as the result's controllers
    p, c, f = L.load_learned(out)
    for a, b in zip(leaves(p), leaves(res.params)):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(leaves(c), leaves(res.cfg)):
        np.testing.assert_array_equal(a, b)
    assert float(f.start_jitter) == 0.1 and float(f.memory_s) == 30.0
    theta_doc = json.loads((out / "config.json").read_text())["theta"]
    np.testing.assert_array_equal(np.asarray(list(theta_doc.values())), res.theta)


def test_learn_config_errors(tmp_path):
    for bad, match in ((LC._replace(population=1), "population"),
                       (LC._replace(method="adam"), "method"),
                       (LC._replace(strategy="open_es", population=5), "even population"),
                       (LC._replace(sigma=float("nan")), "sigma"),
                       (LC._replace(courses=0), "courses"),
                       (LC._replace(val_courses=len(L.VAL_SEEDS) + 1), "val_courses"),
                       (LC._replace(chunk=0), "chunk"),
                       (LC._replace(fitness=L.FitnessWeights(time=-1.0)), "fitness.time")):
        with pytest.raises(ValueError, match=match):
            L.learn(tmp_path, bad, TINY, progress=False)
    with pytest.raises(ValueError, match="kinematic"):
        L.learn(tmp_path, LC._replace(method="grad"), TINY._replace(mode="mjx"),
                progress=False)
    with pytest.raises(ValueError, match="base"):
        L.learn(tmp_path, LC, TINY, base="thesis", progress=False)
    assert not list(tmp_path.iterdir())


def test_a_generation_that_does_not_fit_in_memory_is_refused(tmp_path, monkeypatch):
    from ds_jax.fleet import _sim

    one = _sim.log_bytes(TINY, None)  # what check_setup needs for one flight
    monkeypatch.setattr(_sim, "memory_budget", lambda: int(1.5 * one))
    big = LC._replace(population=8, courses=4, val_courses=4)  # 40 flights per program
    with pytest.raises(ValueError, match=r"learn \(40 flights per generation\)"):
        L.learn(tmp_path, big, TINY, progress=False)
    assert not list(tmp_path.iterdir())


def test_a_second_run_on_one_folder_is_refused(tmp_path):
    from ds_jax._util import OutputLockedError

    code = ("import sys, time; from ds_jax._util import output_lock\n"
            "with output_lock(sys.argv[1]):\n    print('held', flush=True); time.sleep(60)")
    holder = subprocess.Popen([sys.executable, "-c", code, str(tmp_path)],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(OutputLockedError, match=str(holder.pid)):
            L.learn(tmp_path, LC, TINY, progress=False)
    finally:
        holder.kill()
        holder.wait()
    assert not (tmp_path / "checkpoint.npz").exists()


def test_missing_evosax_is_one_clear_error(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "evosax", None)
    monkeypatch.setitem(sys.modules, "evosax.algorithms", None)
    with pytest.raises(ImportError, match=r"pip install 'ds_jax\[learn\]'"):
        L.learn(tmp_path, LC._replace(strategy="cma_es"), TINY, progress=False)
    from ds_jax.cli import main

    with pytest.raises(SystemExit) as e:
        main(["fleet", "learn", "--out", str(tmp_path / "x"), "--generations", "1"])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "ds_jax[learn]" in err[0]


def test_nothing_else_imports_evosax():
    code = ("import sys, ds_jax, ds_jax.cli, ds_jax.fleet, ds_jax.fleet._learn, "
            "ds_jax.fleet._cli_learn, ds_jax.fleet.study; "
            "assert 'evosax' not in sys.modules and 'flax' not in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True)
    import pathlib

    pkg = pathlib.Path(L.__file__).resolve().parents[1]
    users = [p.relative_to(pkg).as_posix() for p in pkg.rglob("*.py")
             if "evosax" in p.read_text(encoding="utf-8") and "import evosax" in
             p.read_text(encoding="utf-8")]
    assert users == ["fleet/_learn.py"]


def test_cli_maps_its_arguments(monkeypatch, tmp_path, capsys):
    got = {}

    def fake(out, lc, setup, base):
        got.update(out=out, lc=lc, setup=setup, base=base)
        raise ValueError("stop here")

    monkeypatch.setattr(L, "learn", fake)
    from ds_jax.cli import main

    with pytest.raises(SystemExit) as e:
        main(["fleet", "learn", "--out", str(tmp_path), "--generations", "7",
              "--population", "6", "--courses", "5", "--mode", "mjx", "--seed", "3",
              "--method", "es", "--strategy", "open_es", "--fixed-courses",
              "--horizon", "30", "--rays", "22x18", "--base", "learned", "--test-courses", "0",
              "--time-weight", "12.5", "--margin-m", "0.15", "--margin-weight", "0"])
    assert e.value.code == 2 and "stop here" in capsys.readouterr().err
    lc, setup = got["lc"], got["setup"]
    assert (lc.generations, lc.population, lc.courses, lc.seed, lc.strategy, lc.resample,
            lc.test_courses) == (7, 6, 5, 3, "open_es", False, 0)
    assert (setup.mode, setup.horizon_s, setup.sensor.n_h, setup.sensor.n_v) == (
        "mjx", 30.0, 22, 18)
    assert got["base"] == "learned"
    assert lc.fitness == L.FitnessWeights(time=12.5, margin=0.0, margin_m=0.15)
    with pytest.raises(SystemExit) as e:
        main(["fleet", "learn", "--out", str(tmp_path), "--time-weight", "-1"])
    assert e.value.code == 2 and "--time-weight" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        main(["fleet", "learn", "--out", str(tmp_path), "--population", "0"])
    assert e.value.code == 2
