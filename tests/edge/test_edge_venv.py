"""The edge-only install, proven: a throwaway venv with only numpy + onnxruntime and
ds_jax_edge (packaging/ds_jax_edge) runs the edge CLI on exported models and on the real
Kinect frame, and never imports anything else (jax, mujoco, optax, cv2, matplotlib, ...).

Oracles: the JAX path in this process (``ds_jax.fuzzy.evaluate`` of the engines,
``ds_jax.nets.mlp_apply`` of the net, ``ds_jax.spatial``'s YOLO decoding, lexical
analysis, tracker and prediction on frames read by OpenCV).

The venv is packaging/ds_jax_edge/make_venv.py's: numpy and onnxruntime from wheels of
this interpreter's versions in a wheelhouse (``DS_JAX_WHEELHOUSE``, default
``~/.cache/ds_jax/wheelhouse``, downloaded once with ``pip download``) installed
``--no-index``; offline and without them the tests skip with the reason.
"""

from __future__ import annotations

import importlib.util
import json
import pathlib
import shutil
import subprocess

import numpy as np
import pytest

from ..conftest import REPO, data_path

pytestmark = pytest.mark.xdist_group("edge_venv")

KINECT = (525.0, 525.0, 319.5, 239.5)
FORBIDDEN = ("jax", "jaxlib", "mujoco", "optax", "cv2", "matplotlib", "onnx", "scipy",
             "tqdm", "onnxconverter_common")
CONTROLLERS = ("leader_position", "deviation", "worker_vx")  # benchmarks/edge_bench.py: all
N_ROWS = 64

# runs a module as __main__ in the venv, then prints the non-stdlib top-level modules loaded
_WRAP = """
import json, runpy, sys
sys.argv = ["ds-jax-edge"] + sys.argv[1:]
try:
    runpy.run_module("ds_jax.edge", run_name="__main__", alter_sys=True)
except SystemExit as e:
    code = e.code
else:
    code = 0
std = set(sys.stdlib_module_names)
mods = sorted({m.split(".")[0] for m in sys.modules} - std - {"__main__"})
print("MODULES " + json.dumps(mods))
sys.exit(code)
"""


def _make_venv_module():
    spec = importlib.util.spec_from_file_location(
        "ds_jax_edge_make_venv", REPO / "packaging" / "ds_jax_edge" / "make_venv.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def venv(tmp_path_factory):
    """(python of the venv, the packages in its site-packages)."""
    if importlib.util.find_spec("venv") is None:
        pytest.skip("the venv module is not available")
    mv = _make_venv_module()
    env_dir = tmp_path_factory.mktemp("edge_venv") / "venv"
    try:
        py = mv.make_venv(env_dir)
    except mv.Unavailable as e:
        pytest.skip(str(e))
    code = "import sysconfig; print(sysconfig.get_paths()['purelib'])"
    site = subprocess.run([str(py), "-c", code], capture_output=True, text=True, check=True,
                          timeout=60, cwd=str(env_dir)).stdout.strip()
    listing = sorted(p.name for p in pathlib.Path(site).iterdir()
                     if not p.name.endswith((".dist-info", ".libs", ".pth"))
                     and p.name != "__pycache__")
    return py, listing


def _edge(venv, *args, check=True):
    py, _ = venv
    r = subprocess.run([str(py), "-c", _WRAP, *map(str, args)], capture_output=True,
                       text=True, timeout=300, check=False, cwd=str(py.parent))
    mods = json.loads(r.stdout.rsplit("MODULES ", 1)[1]) if "MODULES " in r.stdout else None
    if check:
        assert r.returncode == 0, r.stderr[-3000:]
    assert mods is not None, r.stderr[-3000:]
    assert not set(mods) & set(FORBIDDEN), mods
    assert set(mods) <= {"numpy", "onnxruntime", "ds_jax"}, mods
    return r


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """Float32 and FP16 models of the controllers, the tank confidence FIS and a 4-6-1
    net, with uniform input rows and the JAX path's outputs for them."""
    import jax

    from ds_jax import edge, fuzzy, nets
    from ds_jax.fuzzy import thesis
    from ds_jax.tank import confidence_engine

    d = tmp_path_factory.mktemp("edge_models")
    rng = np.random.default_rng(7)
    out = {}
    engines = {f"fuzzy_{n}": thesis.load(n, "product") for n in CONTROLLERS}
    engines["tank_confidence"] = confidence_engine()
    for name, eng in engines.items():
        p, _ = edge.export_engine(eng, d / f"{name}.onnx")
        man = edge.read_manifest(edge.manifest_path(p))
        lo = np.array([v.min for v in man.inputs])
        hi = np.array([v.max for v in man.inputs])
        x = rng.uniform(lo, hi, (N_ROWS, lo.size)).astype(np.float32)
        want = np.asarray(fuzzy.evaluate(eng, x.astype(np.float64)), np.float64)
        out[name] = (p, x, want, man)
    fis = confidence_engine()
    ranges = {n: tuple(float(v) for v in np.asarray(fis.params.inputs[i].range))
              for i, n in enumerate(fis.input_names)}
    params = nets.init_mlp(jax.random.key(3), (4, 6, 1),
                           x_norm=nets.Normaliser(np.array([0.5, 1.0, 2.0, 9.0]),
                                                  np.array([0.3, 0.6, 1.5, 5.0])))
    p, _ = edge.export_mlp(params, d / "confidence_mlp.onnx", manifest={
        "inputs": list(fis.input_names), "outputs": [{"name": "confidence", "min": 0.0,
                                                        "max": 1.0}], "ranges": ranges})
    man = edge.read_manifest(edge.manifest_path(p))
    lo, hi = (np.array([ranges[n][i] for n in fis.input_names]) for i in (0, 1))
    x = rng.uniform(lo, hi, (N_ROWS, 4)).astype(np.float32)
    out["confidence_mlp"] = (p, x, np.asarray(nets.mlp_apply(params, x.astype(np.float64)),
                                              np.float64), man)
    fp16 = {name: edge.to_fp16(p, d / f"{name}_fp16.onnx")[0]
            for name, (p, *_rest) in out.items()}
    return out, fp16


def test_venv_holds_only_numpy_onnxruntime_and_ds_jax(venv):
    _, listing = venv
    assert listing == ["ds_jax", "numpy", "onnxruntime"]
    r = _edge(venv, "providers")
    assert "CPUExecutionProvider" in r.stdout
    r = _edge(venv, "--version")
    assert r.stdout.startswith("ds-jax-edge ")
    script = venv[0].parent / "ds-jax-edge"  # the wheel's console script
    r = subprocess.run([str(script), "--version"], capture_output=True, text=True, timeout=60,
                       check=False, cwd=str(script.parent))
    assert r.returncode == 0 and r.stdout.startswith("ds-jax-edge "), r.stderr[-1000:]


def test_exporters_refused_clearly_in_the_edge_install(venv):
    py, _ = venv
    r = subprocess.run([str(py), "-c", "from ds_jax import edge; edge.export_engine"],
                       capture_output=True, text=True, timeout=60, check=False,
                       cwd=str(py.parent))
    assert r.returncode != 0 and "full ds_jax" in r.stderr, r.stderr[-1000:]


def test_models_through_the_edge_cli_match_jax(venv, exported, tmp_path):
    from ds_jax import edge

    models, fp16 = exported
    r = _edge(venv, "info", fp16["fuzzy_leader_position"])
    assert "precision float16" in r.stdout and "input de [0.0, 20.0]" in r.stdout
    for name, (path, x, want, man) in models.items():
        width = np.array([v.max - v.min for v in man.outputs])
        inp = tmp_path / f"{name}.csv"
        inp.write_text(",".join(man.input_names) + "\n"
                       + "".join(",".join(repr(float(v)) for v in row) + "\n" for row in x))
        for model, tol in ((path, 1e-5), (fp16[name], edge.FP16_BOUND)):
            outp = tmp_path / f"{model.stem}.npy"
            r = _edge(venv, "run", model, "--input", inp, "--out", outp)
            assert "provider: CPUExecutionProvider" in r.stderr and "inferences/s" in r.stderr
            y = np.load(outp).astype(np.float64)
            assert y.shape == want.shape
            assert np.array_equal(np.isnan(y), np.isnan(want)), name
            err = np.nan_to_num(np.abs(y - want)) / width  # in units of the output range
            assert err.max() <= tol, (name, model.name, err.max(axis=0))


def test_spatial_pipeline_on_the_kinect_frame_matches_jax(venv, tmp_path):
    import cv2

    from ds_jax import spatial

    rgb_p = data_path("external", "rgbd-people-pcl", "five_people_rgb.png")
    dep_p = data_path("external", "rgbd-people-pcl", "five_people_depth_mm.png")
    model = data_path("models", "yolov3-tiny", "yolov3-tiny.onnx")
    folder = tmp_path / "tum"
    (folder / "rgb").mkdir(parents=True)
    (folder / "depth").mkdir()
    ts = [10.0, 10.1, 10.2]
    for t in ts:
        shutil.copy(rgb_p, folder / "rgb" / f"{t:.6f}.png")
        shutil.copy(dep_p, folder / "depth" / f"{t + 0.004:.6f}.png")
    (folder / "rgb.txt").write_text("# colour\n" + "".join(f"{t:.6f} rgb/{t:.6f}.png\n"
                                                          for t in ts))
    (folder / "depth.txt").write_text("".join(f"{t + 0.004:.6f} depth/{t + 0.004:.6f}.png\n"
                                              for t in ts))
    out = tmp_path / "run.jsonl"
    r = _edge(venv, "spatial", folder, "--model", model, "--intrinsics", *KINECT,
              "--depth-scale", 1000, "--capacity", 8, "--out", out)
    assert "provider: CPUExecutionProvider" in r.stdout and "frames/s" in r.stdout
    recs = [json.loads(line) for line in out.read_text().splitlines()]
    assert [rec["time"] for rec in recs] == ts

    # the JAX path on the same frames (OpenCV reads them; numpy resize as in the venv)
    import jax.numpy as jnp

    rgb = cv2.cvtColor(cv2.imread(str(rgb_p)), cv2.COLOR_BGR2RGB)
    depth = cv2.imread(str(dep_p), cv2.IMREAD_UNCHANGED).astype(np.float32) / np.float32(1000)
    det = spatial.YoloDetector(model, resize="numpy").detect(rgb)
    tok = spatial.lexical_analysis(depth, rgb, det.boxes, det.scores, det.classes, KINECT,
                                   capacity=8)
    st = spatial.tracker_init(8, jnp.float64)
    use = (np.asarray(tok.mask) & np.asarray(tok.valid3d)
           & np.asarray(spatial.is_dynamic(tok.class_id)))
    hz = jnp.asarray(spatial.DEFAULT_HORIZONS)
    for i, rec in enumerate(recs):
        m = np.asarray(tok.mask)
        assert len(rec["tokens"]) == int(m.sum())
        for k, t in zip(np.flatnonzero(m), rec["tokens"]):
            assert t["class_id"] == int(tok.class_id[k])
            np.testing.assert_allclose(t["center"], np.asarray(tok.center[k]), atol=1e-5)
            np.testing.assert_allclose(t["probability"], float(tok.prob[k]), atol=1e-5)
            if t["position"] is not None:
                np.testing.assert_allclose(t["position"], np.asarray(tok.position[k]),
                                           atol=1e-5)
            assert (t["hist_peak"], t["hist_sum"]) == (int(tok.hist_peak[k]),
                                                       int(tok.hist_sum[k]))
        st, trk = spatial.tracker_core(spatial.DEFAULT_TRACKER, st,
                                       jnp.asarray(tok.position_sensor, jnp.float64),
                                       jnp.asarray(tok.class_id), jnp.asarray(use),
                                       jnp.asarray(ts[i]), jnp.eye(4))
        pred = spatial.prediction_core(spatial.DEFAULT_PREDICTION, trk.position, trk.speed,
                                       trk.acceleration_tangential, trk.direction,
                                       trk.confirmed, jnp.zeros(3), jnp.zeros(3), hz)
        conf = np.flatnonzero(np.asarray(trk.confirmed))
        assert [tr["slot"] for tr in rec["tracks"]] == conf.tolist()
        for s, tr in zip(conf, rec["tracks"]):
            assert tr["id"] == int(trk.track_id[s])
            np.testing.assert_allclose(tr["position"], np.asarray(trk.position[s]), atol=1e-5)
            np.testing.assert_allclose(tr["velocity"], np.asarray(trk.velocity[s]), atol=1e-5)
            np.testing.assert_allclose(tr["predictions"]["1"], np.asarray(pred.future[s, 0]),
                                       atol=1e-5)
            assert tr["alert"] == bool(pred.alert[s])
        assert rec["stop"] == bool(pred.stop)
    people = [t for t in recs[0]["tokens"] if t["class"] == "person" and t["position"]]
    assert len(people) >= 4 and len(recs[-1]["tracks"]) >= 4  # the five people, tracked
