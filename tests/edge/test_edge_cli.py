"""The edge CLI's readers and writers, its errors, FP16 copies and the Python 3.8 floor.

Oracles: OpenCV's PNG decoder (images encoded here with every PNG row filter, by the
PNG spec's predictor definitions); ``ds_jax.spatial.open_tum_rgbd`` for the TUM pairs;
hand-written tables; ``vermin`` (the minimum Python version of the runtime files); the
float32 model (and JAX's probe values) for the FP16 copies.
"""

from __future__ import annotations

import importlib.util
import shutil
import struct
import subprocess
import sys
import zlib

import numpy as np
import pytest

from ds_jax import edge
from ds_jax.edge import __main__ as cli
from ds_jax.edge import _files, _png

from ..conftest import REPO, data_path


def _runtime_files():
    spec = importlib.util.spec_from_file_location(
        "ds_jax_edge_backend", REPO / "packaging" / "ds_jax_edge" / "_backend.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.RUNTIME_FILES


# ------------------------------------------------------------------------------- PNG


def _encode_png(img: np.ndarray, filters, bits: int = 8) -> bytes:
    """A PNG of ``img`` whose row r uses filter ``filters[r]`` (PNG spec §9 predictors)."""
    h, w = img.shape[:2]
    px = img.reshape(h, w, -1)
    ch = px.shape[2]
    raw = (px.astype(">u2").view(np.uint8).reshape(h, w, 2 * ch) if bits == 16
           else px.astype(np.uint8))
    x = raw.astype(np.int32)
    bpp = x.shape[2]
    pad = np.zeros((h + 1, w + 1, bpp), np.int32)
    pad[1:, 1:] = x
    a, b, c = pad[1:, :-1], pad[:-1, 1:], pad[:-1, :-1]
    p = a + b - c
    pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
    paeth = np.where((pa <= pb) & (pa <= pc), a, np.where(pb <= pc, b, c))
    preds = (0 * a, a, b, (a + b) // 2, paeth)
    body = b"".join(bytes([f]) + ((x[r] - preds[f][r]) % 256).astype(np.uint8).tobytes()
                    for r, f in enumerate(filters))
    colour = {1: 0, 3: 2, 4: 6}[ch]

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(
            ">I", zlib.crc32(kind + data))

    return (_png.SIGNATURE + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, bits, colour, 0, 0,
                                                        0))
            + chunk(b"IDAT", zlib.compress(body)) + chunk(b"IEND", b""))


@pytest.mark.parametrize("shape,bits", [((23, 31, 3), 8), ((17, 29), 16), ((9, 12, 4), 8),
                                        ((11, 7), 8)])
def test_png_every_filter_equals_opencv(tmp_path, shape, bits):
    import cv2

    rng = np.random.default_rng(sum(shape))
    img = rng.integers(0, 2 ** bits, shape).astype(np.uint16 if bits == 16 else np.uint8)
    filters = rng.integers(0, 5, shape[0])
    filters[:5] = np.arange(5)
    path = tmp_path / "x.png"
    path.write_bytes(_encode_png(img, filters, bits))
    ref = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if ref.ndim == 3:
        ref = cv2.cvtColor(ref, cv2.COLOR_BGRA2RGBA if ref.shape[2] == 4 else cv2.COLOR_BGR2RGB)
    got = _png.read_png(path)
    want = ref[..., :3] if ref.ndim == 3 else ref
    assert got.dtype == want.dtype
    np.testing.assert_array_equal(got, want)


def test_png_palette_equals_opencv(tmp_path):
    import cv2

    rng = np.random.default_rng(4)
    palette = rng.integers(0, 256, (7, 3)).astype(np.uint8)
    idx = rng.integers(0, 7, (13, 10)).astype(np.uint8)
    data = bytearray(_encode_png(idx, rng.integers(0, 5, 13)))
    data[25] = 3  # colour type: palette (IHDR byte 9), then a PLTE chunk before IDAT
    body = palette.tobytes()
    plte = struct.pack(">I", len(body)) + b"PLTE" + body + struct.pack(
        ">I", zlib.crc32(b"PLTE" + body))
    ihdr_crc = zlib.crc32(bytes(data[12:29]))
    data[29:33] = struct.pack(">I", ihdr_crc)
    path = tmp_path / "pal.png"
    path.write_bytes(bytes(data[:33]) + plte + bytes(data[33:]))
    np.testing.assert_array_equal(_png.read_png(path),
                                  cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB))
    np.testing.assert_array_equal(_png.read_png(path), palette[idx])


def test_png_real_kinect_frame_equals_opencv():
    import cv2

    rgb_p = data_path("external", "rgbd-people-pcl", "five_people_rgb.png")
    dep_p = data_path("external", "rgbd-people-pcl", "five_people_depth_mm.png")
    np.testing.assert_array_equal(_png.read_rgb(rgb_p),
                                  cv2.cvtColor(cv2.imread(str(rgb_p)), cv2.COLOR_BGR2RGB))
    raw = cv2.imread(str(dep_p), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(_png.read_depth(dep_p, 1000.0),
                                  raw.astype(np.float32) / np.float32(1000.0))


def test_png_errors(tmp_path):
    good = _encode_png(np.zeros((4, 5, 3), np.uint8), [0] * 4)
    cases = {"notpng": b"GIF89a....", "truncated": good[:40],
             "corrupt": good[:41] + b"\x00" * 8 + good[49:]}
    for name, data in cases.items():
        p = tmp_path / f"{name}.png"
        p.write_bytes(data)
        with pytest.raises(ValueError, match=name[:3] if name == "notpng" else "PNG"):
            _png.read_png(p)
    with pytest.raises(FileNotFoundError):
        _png.read_png(tmp_path / "missing.png")
    p = tmp_path / "grey.png"
    p.write_bytes(good)
    with pytest.raises(ValueError, match="16-bit depth"):
        _png.read_depth(p, 1000.0)


# ------------------------------------------------------------------------ TUM lists


def test_tum_pairs_equal_spatial_open_tum_rgbd(tmp_path):
    from ds_jax import spatial

    rng = np.random.default_rng(5)
    t_rgb = np.round(10 + np.cumsum(rng.uniform(0.025, 0.04, 12)), 6)
    t_dep = np.round(np.sort(np.concatenate([t_rgb[::2] + rng.uniform(-0.019, 0.019, 6),
                                             t_rgb[1::3] + 0.05])), 6)
    im = _encode_png(np.zeros((2, 2, 3), np.uint8), [0, 0])
    dm = _encode_png(np.zeros((2, 2), np.uint16), [0, 0], 16)
    lines_r, lines_d = ["# rgb"], ["# depth"]
    for t in t_rgb:
        (tmp_path / f"r{t:.6f}.png").write_bytes(im)
        lines_r.append(f"{t:.6f} r{t:.6f}.png")
    lines_r.append(lines_r[1])  # a repeated timestamp: the first line is kept
    for t in t_dep:
        (tmp_path / f"d{t:.6f}.png").write_bytes(dm)
        lines_d.append(f"{t:.6f},d{t:.6f}.png")
    (tmp_path / "rgb.txt").write_text("\n".join(lines_r) + "\n")
    (tmp_path / "depth.txt").write_text("\n".join(lines_d) + "\n")
    frames = _files.tum_frames(tmp_path)
    with pytest.warns(Warning):
        ref = spatial.open_tum_rgbd(tmp_path)
    assert [f[0] for f in frames] == list(ref.timestamps)
    assert [f[1] for f in frames] == list(ref.rgb_paths)
    assert [f[2] for f in frames] == list(ref.depth_paths)
    assert 4 <= len(frames) < 12


# --------------------------------------------------------------------------- tables


def test_read_table_header_order_and_errors(tmp_path):
    p = tmp_path / "x.csv"
    p.write_text("# comment\nb, a\n2, 1\n4 3\nnan,5\n")
    np.testing.assert_array_equal(_files.read_table(p, ["a", "b"]),
                                  [[1, 2], [3, 4], [5, np.nan]])
    p.write_text("1,2\n3,4\n")
    np.testing.assert_array_equal(_files.read_table(p, ["a", "b"]), [[1, 2], [3, 4]])
    for text, msg in (("a,c\n1,2\n", "header"), ("1,2\n3\n", "expected 2"),
                      ("1,2\n3,x\n", "numbers")):
        p.write_text(text)
        with pytest.raises(ValueError, match=msg):
            _files.read_table(p, ["a", "b"])
    q = tmp_path / "x.npy"
    np.save(q, np.ones((3, 3)))
    with pytest.raises(ValueError, match=r"\(N, 2\)"):
        _files.read_table(q, ["a", "b"])
    y = np.array([[0.25, np.nan]])
    out = _files.write_table(tmp_path / "y.csv", y, ["u", "v"])
    assert out.read_text() == "u,v\n0.25,nan\n"


def test_cli_errors_one_line_status_2(tmp_path, capsys):
    assert cli.main(["run", str(tmp_path / "none.onnx"), "--input", "x.csv"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("ds-jax-edge: error:") and err.count("\n") == 1
    (tmp_path / "rgb.txt").write_text("")
    assert cli.main(["spatial", str(tmp_path), "--model", str(tmp_path / "m.onnx"),
                     "--intrinsics", "1", "1", "0", "0", "--out", str(tmp_path / "o")]) == 2
    assert "ds-jax-edge: error:" in capsys.readouterr().err
    assert cli.main(["providers"]) == 0
    assert "CPUExecutionProvider" in capsys.readouterr().out


# -------------------------------------------------------------------------- vermin


def test_runtime_files_need_python_3_8():
    vermin = shutil.which("vermin")
    if vermin is None:
        pytest.skip("vermin is not installed (pip install 'ds_jax[test]')")
    files = [str(REPO / f) for f in _runtime_files() if f.endswith(".py")]
    r = subprocess.run([vermin, "--no-tips", "--violations", "-t=3.8-", *files],
                       capture_output=True, text=True, timeout=120, check=False)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-1000:]
    r = subprocess.run([vermin, "--no-tips", *files],
                       capture_output=True, text=True, timeout=120, check=False)
    assert "Minimum required versions: 3.8" in r.stdout, r.stdout[-2000:]


def test_runtime_files_are_the_edge_imports():
    """Every module the edge runtime imports (CLI included) is in the wheel's list."""
    code = ("import sys; import ds_jax.edge, ds_jax.edge.__main__, ds_jax.edge._replay; "
            "print(sorted(m for m in sys.modules if m.startswith('ds_jax')))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       check=True, timeout=120, cwd=REPO)
    mods = eval(r.stdout)
    files = {f[:-3].replace("/", ".").removesuffix(".__init__") for f in _runtime_files()
             if f.endswith(".py")}
    assert set(mods) <= files, sorted(set(mods) - files)


# ---------------------------------------------------------------------------- FP16


@pytest.fixture(scope="module")
def leader(tmp_path_factory):
    from ds_jax.fuzzy import thesis

    d = tmp_path_factory.mktemp("fp16")
    p, _ = edge.export_engine(thesis.load("leader_position", "product"), d / "lp.onnx")
    return p


def test_fp16_manifest_precision_and_verified_run(leader):
    p16, m16 = edge.to_fp16(leader, leader.with_name("lp_fp16.onnx"))
    man = edge.read_manifest(m16)
    assert man.precision == "float16" and man.dtype == "float32"
    assert edge.read_manifest(edge.manifest_path(leader)).precision == "float32"
    m = edge.EdgeModel(p16, ["CPUExecutionProvider"])  # verifies the probe on load
    assert m.manifest.precision == "float16"
    ref = edge.EdgeModel(leader, ["CPUExecutionProvider"])
    rng = np.random.default_rng(11)  # not the export check's rows
    lo = np.array([v.min for v in man.inputs])
    hi = np.array([v.max for v in man.inputs])
    x = rng.uniform(lo, hi, (5000, lo.size))
    width = np.array([v.max - v.min for v in man.outputs])
    err = np.abs(m.run(x).astype(float) - ref.run(x)) / width
    assert err.max() <= edge.FP16_BOUND
    assert err.max() > 1e-5  # it really is float16 arithmetic
    with pytest.raises(ValueError, match="misses the bound"):
        edge.to_fp16(leader, leader.with_name("tight.onnx"), bound=1e-6)
    with pytest.raises(ValueError, match="float32 model"):
        edge.to_fp16(p16, leader.with_name("again.onnx"))


def test_fp16_yolo_detections_match_float32(tmp_path):
    import cv2

    from ds_jax.spatial import YoloDetector

    model = data_path("models", "yolov3-tiny", "yolov3-tiny.onnx")
    rgb_p = data_path("external", "rgbd-people-pcl", "five_people_rgb.png")
    p16, man = edge.to_fp16(model, tmp_path / "yolo_fp16.onnx")
    assert man is None
    rgb = cv2.cvtColor(cv2.imread(str(rgb_p)), cv2.COLOR_BGR2RGB)
    d32 = YoloDetector(model).detect(rgb)
    d16 = YoloDetector(p16).detect(rgb)
    assert len(d32.scores) >= 5 and list(d16.classes) == list(d32.classes)
    np.testing.assert_allclose(d16.boxes, d32.boxes, atol=2.0)  # px, of a 640x480 image
    np.testing.assert_allclose(d16.scores, d32.scores, atol=0.02)


def test_ds_jax_export_fp16(tmp_path, capsys):
    """``ds-jax export --fp16``: copies within the bound, refusals recorded (the relevance
    FIS's no-rule NaNs move in float16), manifests and index say the precision."""
    import json

    from ds_jax import cli as ds_cli

    out = tmp_path / "onnx"
    assert ds_cli.main(["export", "--out", str(out), "--only",
                        "fuzzy_worker_vx,tank_relevance", "--fp16"]) == 0
    index = json.loads((out / "index.json").read_text())
    by = {e["name"]: e for e in index["models"]}
    assert by["fuzzy_worker_vx"]["precision"] == "float32"
    f16 = by["fuzzy_worker_vx"]["fp16"]
    man = edge.read_manifest(out / f16["manifest_file"])
    assert man.precision == "float16" and man.model_sha256 == f16["model_sha256"]
    assert "misses the bound" in by["tank_relevance"]["fp16"]["refused"]
    assert not (out / "tank_relevance_fp16.onnx").exists()
    m = edge.EdgeModel(out / f16["model_file"], ["CPUExecutionProvider"])
    ref = edge.EdgeModel(out / by["fuzzy_worker_vx"]["model_file"], ["CPUExecutionProvider"])
    x = np.linspace([man.inputs[0].min], [man.inputs[0].max], 301)
    w = man.outputs[0].max - man.outputs[0].min
    assert np.abs(m.run(x) - ref.run(x)).max() <= edge.FP16_BOUND * w
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:
        ds_cli.main(["export", "--out", str(out), "--yolo", "x.onnx"])
    assert e.value.code == 2
    assert "--yolo" in capsys.readouterr().err
