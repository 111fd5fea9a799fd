"""Confidence-net distillation (ds_jax.nets._distil, ds_jax.distil, ds_jax._cli_distil; ch.3 §4.6).

Oracles: brute-force numpy neighbour search for the features, the public
``ds_jax.tank.voxel_confidence`` for the targets, the FIS's plateau value worked out by hand
(only 'adjacent' fires below 0.5 m: a symmetric very_high triangle, centroid 0.9), numpy's
variance of the targets (a trained net must beat the constant predictor), separate runs for
vmap over seeds, an uninterrupted run for resume (bit-identical), and onnxruntime for the
exported model.

All data sets here share one voxel capacity (the 10 m tank at 0.4 m voxels, the --quick
grid), so the neighbourhood search and the FIS compile once for the whole module.
"""

from __future__ import annotations

import argparse
import json
import stat
import subprocess
import sys
import warnings
import zipfile

import jax
import numpy as np
import pytest

from ds_jax import _cli_distil as C
from ds_jax import cli, nets
from ds_jax import distil as D
from ds_jax._util import ArtefactWarning, current_umask
from ds_jax.distil import _confidence as DC
from ds_jax.nets import _distil as T

TINY = D.DatasetConfig(diameters=(10.0,), voxel_size=0.4, shares=(0.2, 0.6), seed=0)
CFG = T.TrainConfig(epochs=6, batch_size=64, checkpoint_every=2, patience=100,
                    dtype="float64")


@pytest.fixture(scope="module")
def tiny():
    return D.build_dataset(TINY)


@pytest.fixture(scope="module")
def rows(tiny):
    x, y = tiny.x[:1500], tiny.y[:1500]
    return x, y, T.split_indices(x.shape[0], 0)


@pytest.fixture(scope="module")
def straight(rows, tmp_path_factory):
    x, y, split = rows
    ck = tmp_path_factory.mktemp("straight") / "ck.npz"
    return T.fit_mlp(x, y, split, CFG, 0, checkpoint=ck)


def _leaves(tree):
    out = []
    for a in jax.tree.leaves(tree):
        if jax.dtypes.issubdtype(a.dtype, jax.dtypes.prng_key):
            a = jax.random.key_data(a)
        out.append(np.asarray(a))
    return out


def _assert_bit_identical(a, b):
    la, lb = _leaves(a), _leaves(b)
    assert len(la) == len(lb)
    for u, v in zip(la, lb):
        assert u.dtype == v.dtype and u.shape == v.shape
        np.testing.assert_array_equal(u, v)


# ------------------------------------------------------------------------- data set


def test_dataset_is_deterministic_given_the_seed(tiny):
    again = D.build_dataset(TINY)
    for name in ("x", "y", "experiment", "voxel", "n_voxels", "n_observed"):
        np.testing.assert_array_equal(getattr(tiny, name), getattr(again, name))
    other = D.build_dataset(D.DatasetConfig(**{**TINY.to_dict(), "seed": 1}))
    assert other.x.shape[1] == 4
    assert not (other.x.shape == tiny.x.shape and np.array_equal(other.x, tiny.x))


def test_dataset_counts_and_row_layout(tiny):
    from ds_jax.tank import grid_size

    v = grid_size(5.0, 0.4)
    assert tiny.n_voxels.tolist() == [v] * 4
    # experiment order: diameter, mode (grouped, scattered), share
    want_obs = [round(s * v) for s in (0.2, 0.6)] * 2
    assert tiny.n_observed.tolist() == want_obs
    assert tiny.x.shape == (4 * v - sum(want_obs), 4)
    assert np.bincount(tiny.experiment).tolist() == [v - o for o in want_obs]
    counts = D.dataset_counts(tiny, T.split_indices(tiny.x.shape[0], 0))
    assert counts["ours"]["rows"] == tiny.x.shape[0]
    assert counts["thesis"]["rows"] == 268_705 and "inconsistent" in counts["note"]


def test_coarse_voxels_give_finite_exact_distances():
    """0.6 m voxels in a 6 m tank (coarser than the frontier search covers): every
    unobserved voxel's distance is the brute-force nearest observed one, none infinite."""
    cfg = D.DatasetConfig(diameters=(6.0,), voxel_size=0.6, shares=(0.2,), modes=("grouped",))
    c = D.experiment_case(cfg, 0)
    obs, un = c.voxels[c.observed], c.voxels[~c.observed]
    d = np.sqrt(((un[:, None, :] - obs[None, :, :]) ** 2).sum(-1))
    f = c.features[~c.observed]
    assert np.all(np.isfinite(f)) and np.all(np.isfinite(c.confidence))
    np.testing.assert_allclose(f[:, 2], d.min(1), rtol=0, atol=1e-9)


def test_features_match_brute_force_and_target_matches_tank_api():
    from ds_jax.tank import voxel_confidence

    for k in (0, 3):  # grouped 20 %, scattered 60 %
        c = D.experiment_case(TINY, k)
        obs, un = c.voxels[c.observed], c.voxels[~c.observed]
        d = np.sqrt(((un[:, None, :] - obs[None, :, :]) ** 2).sum(-1))  # brute force
        share = (d <= 1.0).sum(1) / obs.shape[0]
        f = c.features[~c.observed]
        np.testing.assert_allclose(f[:, 0], share, rtol=0, atol=1e-12)
        np.testing.assert_allclose(f[:, 2], d.min(1), rtol=0, atol=1e-9)
        np.testing.assert_array_equal(f[:, 1], 1.0)
        np.testing.assert_array_equal(f[:, 3], 5.0)
        want = np.asarray(voxel_confidence(c.voxels, None, c.observed, 5.0, far="all"))
        np.testing.assert_allclose(c.confidence, want, rtol=0, atol=1e-12)
        # hand check: below 0.5 m only 'adjacent' (and the share booster, also very_high)
        # fires: the very_high triangle (0.8, 0.9, 1.0) defuzzifies to its centre 0.9
        near = f[:, 2] < 0.5
        assert near.any()
        np.testing.assert_allclose(c.confidence[~c.observed][near], 0.9, atol=1e-9)


def test_dataset_cache_round_trip_and_rebuild(tiny, tmp_path):
    p = tmp_path / "ds.npz"
    D.save_dataset(p, tiny)
    got, cached = D.load_or_build_dataset(p, TINY)
    assert cached
    np.testing.assert_array_equal(got.y, tiny.y)
    p.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="not a ds_jax distillation data set"):
        D.load_dataset(p)


def test_dataset_config_rejects_bad_values():
    with pytest.raises(ValueError, match="shares"):
        D.DatasetConfig(shares=(0.0, 0.5))
    with pytest.raises(ValueError, match="modes"):
        D.DatasetConfig(modes=("clustered",))
    with pytest.raises(ValueError, match="diameters"):
        D.DatasetConfig(diameters=(-1.0,))
    with pytest.raises(ValueError, match="voxel_size"):
        D.DatasetConfig(voxel_size=10.0)
    with pytest.raises(TypeError, match="seed"):
        D.DatasetConfig(seed=1.5)
    with pytest.raises(ValueError, match="k: expected"):
        D.experiment_case(TINY, 99)


# --------------------------------------------------------------------------- split


def test_split_is_deterministic_disjoint_and_70_15_15():
    a = T.split_indices(1001, 3)
    b = T.split_indices(1001, 3)
    for u, v in zip(a, b):
        np.testing.assert_array_equal(u, v)
    assert [len(s) for s in a] == [700, 150, 151]
    assert np.array_equal(np.sort(np.concatenate(a)), np.arange(1001))
    assert not np.array_equal(T.split_indices(1001, 4)[0], a[0])
    with pytest.raises(ValueError, match="fractions"):
        T.split_indices(10, 0, (0.5, 0.5, 0.5))
    with pytest.raises(ValueError, match="n:"):
        T.split_indices(2, 0)


# ------------------------------------------------------------------------ training


def test_training_lowers_the_loss_below_the_constant_predictor(rows, straight):
    x, y, (tr, va, _) = rows
    st = straight.state
    vl = np.asarray(st.val_loss[0])
    assert np.all(np.isfinite(vl)) and vl[-1] < vl[0]
    assert straight.epochs_run == CFG.epochs and not straight.interrupted
    var = float(np.var(y[va]))  # MSE of predicting the mean
    assert T.mse(straight.params, x[va], y[va]) < 0.3 * var
    np.testing.assert_allclose(T.mse(straight.params, x[va], y[va]),
                               float(st.best_val[0]), rtol=1e-9)
    assert straight.params.sizes == (4, 6, 1) and straight.params.activation == "tanh"
    # the normalisers are the train rows' statistics, untouched by training
    np.testing.assert_allclose(np.asarray(straight.params.x_norm.mean), x[tr].mean(0))


def test_vmap_over_seeds_equals_separate_runs(rows, straight):
    x, y, split = rows
    both = T.fit_mlp(x, y, split, CFG, (0, 1))
    one = T.fit_mlp(x, y, split, CFG, 1)
    for i, sep in enumerate((straight, one)):
        mine = [u[i] for u in _leaves(both.state.best_params)]
        theirs = [v[0] for v in _leaves(sep.state.best_params)]
        for u, v in zip(mine, theirs):
            np.testing.assert_allclose(u, v, rtol=1e-9, atol=1e-12)
    vals = np.asarray(both.state.best_val)
    assert both.best_seed == int(np.argmin(vals))


def test_resume_after_a_stop_is_bit_identical(rows, straight, tmp_path):
    x, y, split = rows
    ck = tmp_path / "ck.npz"
    first = T.fit_mlp(x, y, split, CFG, 0, checkpoint=ck, stop_after=2)
    assert first.interrupted and first.epochs_run == 2
    rest = T.fit_mlp(x, y, split, CFG, 0, checkpoint=ck, resume=True)
    assert rest.resumed_from == 2 and rest.epochs_run == CFG.epochs
    _assert_bit_identical(rest.state, straight.state)


def test_resume_after_a_crash_in_a_callback_is_bit_identical(rows, straight, tmp_path):
    x, y, split = rows
    ck = tmp_path / "ck.npz"

    def crash(epoch, _states):
        if epoch == 4:
            raise KeyboardInterrupt("simulated kill")

    with pytest.raises(KeyboardInterrupt):
        T.fit_mlp(x, y, split, CFG, 0, checkpoint=ck, on_checkpoint=crash)
    rest = T.fit_mlp(x, y, split, CFG, 0, checkpoint=ck, resume=True)
    assert rest.resumed_from == 4
    _assert_bit_identical(rest.state, straight.state)


def test_bad_checkpoints_give_clear_errors(rows, tmp_path):
    x, y, split = rows
    good = tmp_path / "good.npz"
    T.fit_mlp(x, y, split, CFG, 0, checkpoint=good, stop_after=2)
    data = good.read_bytes()
    trunc = tmp_path / "trunc.npz"
    trunc.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="truncated|corrupt"):
        T.fit_mlp(x, y, split, CFG, 0, checkpoint=trunc, resume=True)
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, w=np.zeros(3))
    with pytest.raises(ValueError, match="not a ds_jax.nets.checkpoint file"):
        T.fit_mlp(x, y, split, CFG, 0, checkpoint=foreign, resume=True)
    other = tmp_path / "other.npz"
    nets.save_checkpoint(other, {"a": np.zeros(2)}, 3)
    with pytest.raises(ValueError, match="not a distillation checkpoint"):
        T.fit_mlp(x, y, split, CFG, 0, checkpoint=other, resume=True)
    params_file = tmp_path / "params.npz"
    nets.save_params(params_file, nets.init_mlp(jax.random.key(0)))
    with pytest.raises(ValueError, match="is a 'ds_jax.nets.mlp' file"):
        T.fit_mlp(x, y, split, CFG, 0, checkpoint=params_file, resume=True)
    wider = T.TrainConfig(**{**CFG.to_dict(), "hidden": (8,)})
    with pytest.raises(ValueError, match="another run.*config.hidden"):
        T.fit_mlp(x, y, split, wider, 0, checkpoint=good, resume=True)
    with pytest.raises(ValueError, match="another run.*seeds"):
        T.fit_mlp(x, y, split, CFG, 5, checkpoint=good, resume=True)
    with pytest.raises(ValueError, match="training data"):
        T.fit_mlp(x, 2 * y, split, CFG, 0, checkpoint=good, resume=True)
    with pytest.raises(ValueError, match="no checkpoint"):
        T.fit_mlp(x, y, split, CFG, 0, checkpoint=tmp_path / "none.npz", resume=True)


def test_train_config_and_fit_reject_bad_input(rows):
    x, y, split = rows
    with pytest.raises(ValueError, match="hidden"):
        T.TrainConfig(hidden=(0,))
    with pytest.raises(ValueError, match="activation"):
        T.TrainConfig(activation="gelu")
    with pytest.raises(ValueError, match="epochs"):
        T.TrainConfig(epochs=0)
    with pytest.raises(ValueError, match="final_learning_rate"):
        T.TrainConfig(learning_rate=1e-3, final_learning_rate=1e-2)
    with pytest.raises(ValueError, match="dtype"):
        T.TrainConfig(dtype="float16")
    with pytest.raises(ValueError, match="batch_size"):
        T.fit_mlp(x, y, split, T.TrainConfig(batch_size=10**6), 0)
    bad = x.copy()
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match="finite"):
        T.fit_mlp(bad, y, split, CFG, 0)
    with pytest.raises(ValueError, match="y: expected"):
        T.fit_mlp(x, y[:-1], split, CFG, 0)
    with pytest.raises(ValueError, match="disjoint"):
        T.fit_mlp(x, y, (split[0], split[0], split[2]), CFG, 0)
    with pytest.raises(ValueError, match="distinct"):
        T.fit_mlp(x, y, split, CFG, (1, 1))
    with pytest.raises(ValueError, match="resume=True needs"):
        T.fit_mlp(x, y, split, CFG, 0, resume=True)
    with pytest.raises(TypeError, match="TrainConfig"):
        T.fit_mlp(x, y, split, {"epochs": 3}, 0)


# ----------------------------------------------------------------------------- CLI


def _parse(argv):
    p = argparse.ArgumentParser(prog="ds-jax")
    sub = p.add_subparsers(dest="command", required=True)
    C.add_parsers(sub)
    return p.parse_args(argv)


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory, tiny):  # tiny first: the compiled search is shared
    out = tmp_path_factory.mktemp("distil")
    args = _parse(["distil", "--quick", "--out", str(out)])
    assert args.distil_handler(args) == 0
    return out


def test_cli_distil_quick_writes_metrics_and_onnx(quick_run):
    import onnx
    import onnxruntime as ort

    m = json.loads((quick_run / "metrics.json").read_text())
    for k in ("train_mse", "val_mse", "test_mse"):
        assert isinstance(m[k], float) and 0 <= m[k] < 0.02
    assert m["architecture"]["sizes"] == [4, 6, 1]
    model = onnx.load(str(quick_run / "confidence_mlp.onnx"))
    (inp,), (out,) = model.graph.input, model.graph.output
    assert inp.type.tensor_type.elem_type == onnx.TensorProto.FLOAT
    dims = [d.dim_value or d.dim_param for d in inp.type.tensor_type.shape.dim]
    assert len(dims) == 2 and isinstance(dims[0], str) and dims[1] == 4
    odims = [d.dim_value or d.dim_param for d in out.type.tensor_type.shape.dim]
    assert len(odims) == 2 and odims[1] == 1
    params, meta = nets.load_params(quick_run / "confidence_mlp.npz")
    assert meta["input_names"] == ["share", "neighbourhood", "distance", "radius"]
    rng = np.random.default_rng(0)
    x = np.stack([rng.uniform(0, 0.1, 500), np.ones(500), rng.uniform(0, 10, 500),
                  rng.choice([3.0, 5.0], 500)], 1).astype(np.float32)
    sess = ort.InferenceSession(str(quick_run / "confidence_mlp.onnx"),
                                providers=["CPUExecutionProvider"])
    (y,) = sess.run(None, {inp.name: x})
    assert y.shape == (500, 1) and y.dtype == np.float32
    want = np.asarray(nets.mlp_apply(params, x))
    np.testing.assert_allclose(y, want, rtol=0, atol=1e-5)
    man = json.loads((quick_run / "confidence_mlp.manifest.json").read_text())
    assert [v["name"] for v in man["inputs"]] == ["share", "neighbourhood", "distance",
                                                  "radius"]
    assert [v["unit"] for v in man["inputs"]] == ["1", "m", "m", "m"]
    for f in ("fig15_maps.png", "fig16_boxplot.png"):
        assert (quick_run / f).read_bytes()[:4] == b"\x89PNG"
    assert set(m["figures"]["difference"]) == {"grouped", "scattered"}
    # issue 18 item 14: results get open()'s mode (0o666 & ~umask), not mkstemp's 0600;
    # no temporary file or lock is left behind
    want = 0o666 & ~current_umask()
    for f in quick_run.iterdir():
        assert stat.S_IMODE(f.stat().st_mode) == want, f.name
        assert not f.name.startswith("."), f.name


def test_cli_resume_matches_the_uninterrupted_run(quick_run, tmp_path, capsys):
    ds = str(quick_run / "dataset.npz")
    base = ["distil", "--quick", "--out", str(tmp_path), "--dataset", ds, "--no-figures"]
    args = _parse(base + ["--stop-after", "4"])
    assert args.distil_handler(args) == 0
    assert not (tmp_path / "metrics.json").exists()
    assert "stopped after 4 epochs in this run (4 in total)" in capsys.readouterr().out
    args = _parse(base + ["--resume"])
    assert args.distil_handler(args) == 0
    # issue 18 item 16: 4 epochs ran after the resume, 8 in all (QUICK_TRAIN: 8 epochs, no
    # early stop with patience 8)
    log = capsys.readouterr().out
    assert "trained 4 epochs in this run (8 in total, resumed at epoch 4)" in log
    assert "trained 8 epochs" not in log
    a, _ = nets.load_params(quick_run / "confidence_mlp.npz")
    b, _ = nets.load_params(tmp_path / "confidence_mlp.npz")
    _assert_bit_identical(a, b)
    assert json.loads((tmp_path / "metrics.json").read_text())["resumed_from"] == 4


_KILLED = """
import os, signal, sys
import jax
jax.config.update("jax_enable_x64", True)  # as the suite (tests/conftest.py)
from ds_jax import distil as D

def die(n, _states):
    if n >= 4:
        os.kill(os.getpid(), signal.SIGKILL)  # kill -9 right after the epoch-4 checkpoint

D.distil(sys.argv[1], quick=True, dataset_path=sys.argv[2], figures=False, onnx=False,
         on_checkpoint=die)
"""


def test_resume_after_kill_9_is_bit_identical_and_takes_over_the_lock(quick_run, tmp_path):
    """A run killed with SIGKILL leaves its checkpoint and its lock file; ``--resume``
    takes the stale lock over (with a warning) and ends bit-identical to the uninterrupted
    run."""
    ds = str(quick_run / "dataset.npz")
    p = subprocess.run([sys.executable, "-c", _KILLED, str(tmp_path), ds],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == -9, p.stderr[-2000:]
    assert (tmp_path / ".ds_jax.lock").exists() and (tmp_path / "checkpoint.npz").exists()
    assert not (tmp_path / "metrics.json").exists()
    args = _parse(["distil", "--quick", "--out", str(tmp_path), "--dataset", ds,
                   "--no-figures", "--resume"])
    with pytest.warns(ArtefactWarning, match="stale lock of pid"):
        assert args.distil_handler(args) == 0
    a, _ = nets.load_params(quick_run / "confidence_mlp.npz")
    b, _ = nets.load_params(tmp_path / "confidence_mlp.npz")
    _assert_bit_identical(a, b)
    assert json.loads((tmp_path / "metrics.json").read_text())["resumed_from"] == 4
    assert not (tmp_path / ".ds_jax.lock").exists()


def test_cli_errors(tmp_path):
    args = _parse(["distil", "--quick", "--out", str(tmp_path), "--resume"])
    with pytest.raises(FileNotFoundError):
        args.distil_handler(args)
    with pytest.raises(SystemExit):
        _parse(["distil", "--out", str(tmp_path), "--hidden", "0"])
    assert C.main(["export", "--out", str(tmp_path), "--only", "nope"]) == 2


def test_cli_export_writes_engines_net_and_index(quick_run, tmp_path):
    from ds_jax.edge import EdgeModel

    args = _parse(["export", "--out", str(tmp_path), "--params",
                   str(quick_run / "confidence_mlp.npz"), "--only",
                   "tank_confidence,confidence_mlp"])
    assert args.distil_handler(args) == 0
    index = json.loads((tmp_path / "index.json").read_text())
    assert index["format"] == "ds_jax.edge.index"
    names = {e["name"]: e for e in index["models"]}
    assert set(names) == {"tank_confidence", "confidence_mlp"}
    for e in names.values():
        assert e["inputs"] == ["share", "neighbourhood", "distance", "radius"]
        assert zipfile.is_zipfile(tmp_path / e["model_file"]) is False  # protobuf, not npz
    fis = EdgeModel(tmp_path / "tank_confidence.onnx", providers=["CPUExecutionProvider"])
    c = D.experiment_case(TINY, 0)
    u = ~c.observed
    got = fis.run(c.features[u][:200].astype(np.float32))[:, 0]
    np.testing.assert_allclose(got, c.confidence[u][:200], atol=1e-4)


# ------------------------------------------------- the data-set file (issue 18 items 4, 12)


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


def test_a_file_that_is_not_a_data_set_is_never_overwritten(tmp_path, capsys, rows):
    mine = tmp_path / "mydata.txt"
    mine.write_text("1 2 3\n4 5 6\n")
    before = mine.read_bytes()
    out = tmp_path / "out"
    assert C.main(["distil", "--quick", "--out", str(out), "--dataset", str(mine)]) == 2
    err = _one_error_line(capsys)
    assert "mydata.txt" in err and "not a ds_jax distillation data set" in err
    assert "refusing to overwrite" in err
    assert mine.read_bytes() == before
    with pytest.raises(SystemExit) as e:  # the same through ds-jax
        cli.main(["distil", "--quick", "--out", str(out), "--dataset", str(mine)])
    assert e.value.code == 2 and "refusing to overwrite" in _one_error_line(capsys)
    assert mine.read_bytes() == before
    # other ds_jax files are not data sets either: a trained net stays a trained net
    x, y, split = rows
    net = nets.save_params(tmp_path / "net.npz", T.fit_mlp(x, y, split, T.TrainConfig(
        epochs=1, batch_size=256), 0).params)
    net_bytes = net.read_bytes()
    for target in (net, tmp_path / "empty.npz", tmp_path):
        if target.name == "empty.npz":
            target.write_bytes(b"")
        with pytest.raises(ValueError, match="not a ds_jax distillation data set|directory"):
            D.load_or_build_dataset(target, TINY)
    assert net.read_bytes() == net_bytes and (tmp_path / "empty.npz").read_bytes() == b""


def test_a_hand_edited_data_set_is_rebuilt(tiny, tmp_path, monkeypatch):
    p = tmp_path / "dataset.npz"
    D.save_dataset(p, tiny)
    with np.load(p) as z:  # y zeroed by hand, the ds_jax header kept
        arrays = {k: z[k] for k in z.files}
    assert np.any(arrays["y"] != 0)
    arrays["y"] = np.zeros_like(arrays["y"])
    np.savez(p, **arrays)
    with pytest.raises(ValueError, match="do not match the data set's sha256"):
        D.load_dataset(p)
    builds = []
    monkeypatch.setattr(DC, "build_dataset", lambda cfg, log=None: builds.append(cfg) or tiny)
    with pytest.warns(ArtefactWarning, match="rebuilding the data set"):
        got, cached = D.load_or_build_dataset(p, TINY)
    assert not cached and builds == [TINY]
    np.testing.assert_array_equal(got.y, tiny.y)
    back = D.load_dataset(p)  # the rebuilt file verifies again
    np.testing.assert_array_equal(back.y, tiny.y)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert D.load_or_build_dataset(p, TINY)[1] is True
    assert builds == [TINY]


def test_a_data_set_without_a_content_hash_is_rebuilt(tiny, tmp_path, monkeypatch):
    p = tmp_path / "dataset.npz"
    blob = np.frombuffer(json.dumps(tiny.meta).encode(), np.uint8)  # the old header
    np.savez(p, __ds_jax_header__=blob, **{k: getattr(tiny, k) for k in DC._ARRAYS})
    monkeypatch.setattr(DC, "build_dataset", lambda cfg, log=None: tiny)
    with pytest.warns(ArtefactWarning, match="no content hash"):
        assert D.load_or_build_dataset(p, TINY)[1] is False
    assert "content_sha256" in DC._dataset_header(p)


# --------------------------------------------------------------- the --out lock (item 7)

_HOLD = """
import sys, time
from ds_jax._util import output_lock
with output_lock(sys.argv[1]):
    print("held", flush=True)
    time.sleep(120)
"""


def test_two_runs_on_one_out_are_refused(tmp_path, capsys):
    out = tmp_path / "out"
    p = subprocess.Popen([sys.executable, "-c", _HOLD, str(out)], stdout=subprocess.PIPE,
                         text=True)
    try:
        assert p.stdout.readline().strip() == "held"
        assert C.main(["distil", "--quick", "--seed", "1", "--out", str(out)]) == 2
        assert f"in use by pid {p.pid}" in _one_error_line(capsys)
        assert C.main(["export", "--out", str(out), "--only", "tank_relevance"]) == 2
        assert f"in use by pid {p.pid}" in _one_error_line(capsys)
        assert sorted(f.name for f in out.iterdir()) == [".ds_jax.lock"]
    finally:
        p.kill()
        p.wait()


def test_trained_line_counts_this_run_and_the_total():
    fresh = T.FitResult(None, None, (0,), 0, 8, False, None, 1.25)
    assert DC._trained_line(fresh) == "trained 8 epochs in 1.2 s: "
    resumed = fresh._replace(epochs_run=8, resumed_from=4)
    assert DC._trained_line(resumed) == ("trained 4 epochs in this run (8 in total, resumed "
                                        "at epoch 4) in 1.2 s: ")
