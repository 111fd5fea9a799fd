"""Property-based fuzzing of every spatial file reader (issue 18).

Each reader gets random bytes and mutations of a valid file (bytes flipped, inserted or
deleted; nasty tokens such as ``nan``, ``1e999``, ``1e20``, 30 nines, NUL, invalid UTF-8,
stray separators; lines duplicated or dropped). The contract: every input either parses
into a well-formed result or raises the library's own clear error, ``ValueError`` itself
(``FileNotFoundError`` where a listed file is missing); never another exception
(IndexError, KeyError, UnicodeDecodeError, struct.error, OverflowError, RecursionError,
numpy's RuntimeWarning as an error, ...), and no call runs longer than a few seconds.

The library has no PCD (point cloud) reader: ``grep -rni pcd ds_jax`` finds none, so PCD
files are not fuzzed here.
"""

from __future__ import annotations

import json
import re
import time
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ds_jax.spatial._darknet import net_size, parse_cfg, read_weights, yolo_heads
from ds_jax.spatial._io import (
    DataWarning,
    open_redwood,
    open_rgbd,
    open_tum_rgbd,
    read_frame,
    read_redwood_log,
    read_tum_list,
    read_tum_trajectory,
)
from ds_jax.spatial._metrics import read_mot
from ds_jax.spatial._stream import read_jsonl

FUZZ = settings(max_examples=150, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
SLOW_CALL_S = 5.0  # no single parse may take longer (a hang guard; inputs are < 4 kB)

NASTY = [b"nan", b"NaN", b"inf", b"-inf", b"1e999", b"-1e999", b"1e20", b"-1e20", b"1e308",
         b"1e200", b"-1e200", b"1e-200", b"9223372036854775808", b"18446744073709551616",
         b"1e-320", b"9" * 30, b"-0", b"0", b"-1", b"0x10", b"1_0", b"+", b"-", b".", b"e5",
         b"\x00", b"\xff\xfe", b"\xe9", "\u00e9\u2028".encode(), b"\r", b"\n", b"\n\n",
         b"\r\n", b",", b";", b"#", b"[", b"]", b"=", b" ", b"\t", b"\x0b", b"\x0c",
         b"[yolo]", b"[net]", b"classes=", b"mask=", b"anchors=", b"width=0", b"height=-5",
         b"[" * 40, b"{" * 3000, b"[" * 3000, b'{"a":', b"null", b"true", b"\"", b"\\",
         b"\x00\x00\xc0\x7f", b"\x00\x00\x80\xff", b"\xff\xff\xff\x7f", b"\xff" * 8]

_op = st.tuples(st.sampled_from(["token", "token", "flip", "insert", "delete", "dup_line",
                                 "drop_line"]),
                st.integers(0, 1 << 20),
                st.one_of(st.sampled_from(NASTY), st.binary(min_size=1, max_size=6)))


def _mutate(seed: bytes, ops) -> bytes:
    b = bytearray(seed)
    for kind, pos, blob in ops:
        if kind == "token":  # replace one whole value (between separators)
            parts = re.split(rb"([,\s=]+)", bytes(b))
            values = list(range(0, len(parts), 2))
            parts[values[pos % len(values)]] = blob
            b = bytearray(b"".join(parts))
            continue
        if kind in ("dup_line", "drop_line"):
            lines = bytes(b).split(b"\n")
            k = pos % len(lines)
            if kind == "dup_line":
                lines.insert(k, lines[k])
            elif len(lines) > 1:
                del lines[k]
            b = bytearray(b"\n".join(lines))
            continue
        p = pos % (len(b) + 1)
        if kind == "flip" and b:
            p = min(p, len(b) - 1)
            b[p:p + len(blob)] = blob
        elif kind == "insert":
            b[p:p] = blob
        elif kind == "delete":
            del b[p:p + 1 + blob[0] % 8]
    return bytes(b)


def _inputs(seed: bytes):
    """Random bytes, or a mutated copy of the valid ``seed``."""
    return st.one_of(st.binary(max_size=400),
                     st.lists(_op, min_size=1, max_size=8).map(lambda ops: _mutate(seed, ops)))


def _call(fn, *args):
    """``fn(*args)``: its result, or None when it raised the library's own error."""
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DataWarning)
            warnings.simplefilter("error", RuntimeWarning)  # numpy overflow / invalid
            out = fn(*args)
    except (ValueError, FileNotFoundError) as e:
        assert type(e) in (ValueError, FileNotFoundError), (
            f"{type(e).__name__} is not the library's error type: {e}")
        assert str(e).strip(), "an error without a message"
        out = None
    assert time.perf_counter() - t0 < SLOW_CALL_S
    return out


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz")


# ------------------------------------------------------------------------ seeds

TUM_LIST = (b"# color images\n# timestamp filename\n1305031102.175304 rgb/1305031102.175304.png\n"
            b"1305031102.211214 rgb/1305031102.211214.png\n"
            b"1305031102.243211 rgb/1305031102.243211.png\n")
TUM_TRAJ = (b"# ground truth trajectory\n# timestamp tx ty tz qx qy qz qw\n"
            b"1305031098.6659 1.3563 0.6305 1.6380 0.6132 0.5962 -0.3311 -0.3986\n"
            b"1305031098.6758 1.3543 0.6306 1.6360 0.6129 0.5966 -0.3316 -0.3980\n"
            b"1305031098.6858 1.3520 0.6314 1.6357 0.6135 0.5961 -0.3321 -0.3970\n")
REDWOOD = (b"0 0 1\n-0.27395 0.02181 -0.96149 -0.31058\n0.0 -0.99974 -0.02268 0.57301\n"
           b"-0.96174 -0.00621 0.27388 2.12648\n0.0 0.0 0.0 1.0\n"
           b"1 1 2\n1 0 0 0.5\n0 1 0 0\n0 0 1 0\n0 0 0 1\n")
MOT = (b"# frame, id, left, top, width, height, conf, x, y, z\n1,1,0,0,10,10,1,0.0,0,0\n"
       b"1,2,50,0,10,10,1,3.0,0,0\n2,1,1,0,10,10,0.9,0.1,0,0\n2,2,51,0,10,10,1,3.1,0,0\n")
CFG = (b"[net]\nwidth=416\nheight=416\nchannels=3\n\n[convolutional]\nbatch_normalize=1\n"
       b"filters=16\nsize=3\nstride=1\npad=1\nactivation=leaky\n\n[maxpool]\nsize=2\n"
       b"stride=2\n\n[convolutional]\nsize=1\nstride=1\npad=1\nfilters=255\n"
       b"activation=linear\n\n[yolo]\nmask = 3,4,5\n"
       b"anchors = 10,14,  23,27,  37,58,  81,82,  135,169,  344,319\nclasses=80\nnum=6\n"
       b"scale_x_y=1.05 ; a comment\n# another\n")
WEIGHTS = np.array([0, 2, 0], "<i4").tobytes() + np.array([1234], "<i8").tobytes() + \
    np.linspace(-1, 1, 24, dtype="<f4").tobytes()
JSONL = (json.dumps({"frame": 0, "time": 0.0, "tokens": [{"id": 1, "box": [0, 0, 1, 1]}]})
         + "\n" + json.dumps({"frame": 1, "time": 0.033, "tokens": []}) + "\n").encode()


def _png(shape, dtype, seed=0):
    import cv2

    img = np.random.default_rng(seed).integers(0, 200, shape).astype(dtype)
    ok, buf = cv2.imencode(".png", img)
    assert ok
    return buf.tobytes()


RGB_PNG = _png((4, 5, 3), np.uint8)
DEPTH_PNG = _png((4, 5), np.uint16, 1)


def _jpg():
    import cv2

    ok, buf = cv2.imencode(".jpg", np.full((4, 5, 3), 90, np.uint8))
    assert ok
    return buf.tobytes()


# ---------------------------------------------------------------------- text readers


def _check_tum_list(out):
    if out is not None:
        t, names = out
        assert t.dtype == np.float64 and t.shape == (len(names),) and np.all(np.isfinite(t))
        assert len(set(t.tolist())) == t.size  # duplicates were dropped
        assert all(isinstance(n, str) and n for n in names)


@FUZZ
@given(data=_inputs(TUM_LIST))
def test_fuzz_read_tum_list(work, data):
    p = work / "rgb.txt"
    p.write_bytes(data)
    _check_tum_list(_call(read_tum_list, p))


def _check_trajectory(tr):
    if tr is not None:
        n = tr.timestamps.size
        assert n >= 1 and tr.poses.shape == (n, 4, 4)
        assert np.all(np.isfinite(tr.timestamps)) and np.all(np.isfinite(tr.poses))
        R = tr.poses[:, :3, :3]
        np.testing.assert_allclose(np.einsum("nji,njk->nik", R, R),
                                   np.broadcast_to(np.eye(3), R.shape), atol=1e-9)


@FUZZ
@given(data=_inputs(TUM_TRAJ))
def test_fuzz_read_tum_trajectory(work, data):
    p = work / "traj.txt"
    p.write_bytes(data)
    _check_trajectory(_call(read_tum_trajectory, p))


@settings(FUZZ, max_examples=300)
@given(data=_inputs(REDWOOD))
def test_fuzz_read_redwood_log(work, data):
    p = work / "trajectory.log"
    p.write_bytes(data)
    out = _call(read_redwood_log, p)
    if out is not None:
        meta, P = out
        assert meta.dtype == np.int64 and meta.shape == (len(P), 3)
        assert P.shape[1:] == (4, 4) and np.all(np.isfinite(P))


def _check_mot(d):
    if d is not None:
        n = d.frame.size
        assert d.frame.dtype == d.id.dtype == np.int64 and d.id.shape == (n,)
        assert d.box.shape == (n, 4) and np.all(np.isfinite(d.box))
        assert np.all(np.abs(d.frame) <= 2**53) and np.all(np.abs(d.id) <= 2**53)
        assert len({(int(f), int(i)) for f, i in zip(d.frame, d.id)}) == n


@FUZZ
@given(data=_inputs(MOT))
def test_fuzz_read_mot_file(work, data):
    p = work / "mot.txt"
    p.write_bytes(data)
    _check_mot(_call(read_mot, p))


@FUZZ
@given(text=st.one_of(st.text(max_size=200).map(lambda s: s + "\n"),
                      _inputs(MOT).map(lambda b: b.decode("utf-8", "replace") + "\n")))
def test_fuzz_read_mot_text(text):
    d = _call(read_mot, text)
    _check_mot(d)
    if d is not None and d.frame.size:  # what parses also evaluates (or refuses cleanly)
        from ds_jax.spatial._metrics import evaluate_mot

        _call(evaluate_mot, d, d)


def _check_cfg(sections):
    if sections is not None:
        assert sections and all(isinstance(k, str) and isinstance(o, dict)
                                for k, o in sections)
        _call(yolo_heads, sections)  # what the detector reads from a cfg
        _call(net_size, sections)


@FUZZ
@given(data=_inputs(CFG))
def test_fuzz_parse_cfg_file(work, data):
    p = work / "net.cfg"
    p.write_bytes(data)
    _check_cfg(_call(parse_cfg, p))


@FUZZ
@given(text=st.one_of(st.text(max_size=300),
                      _inputs(CFG).map(lambda b: b.decode("utf-8", "replace"))))
def test_fuzz_parse_cfg_text(text):
    _check_cfg(_call(parse_cfg, text))


@settings(FUZZ, max_examples=300)
@given(data=_inputs(WEIGHTS))
def test_fuzz_read_weights(work, data):
    p = work / "net.weights"
    p.write_bytes(data)
    out = _call(read_weights, p)
    if out is not None:
        (major, minor, revision, seen), params = out
        assert params.dtype == np.float32 and np.all(np.isfinite(params))


@FUZZ
@given(data=_inputs(JSONL))
def test_fuzz_read_jsonl(work, data):
    p = work / "run.jsonl"
    p.write_bytes(data)
    out = _call(read_jsonl, p)
    assert out is None or isinstance(out, list)


# ------------------------------------------------------------------- images, folders


@settings(FUZZ, max_examples=100)
@given(rgb=st.one_of(_inputs(RGB_PNG), _inputs(_jpg())), depth=_inputs(DEPTH_PNG))
def test_fuzz_read_frame(work, rgb, depth):
    pr, pd = work / "c.png", work / "d.png"
    pr.write_bytes(rgb)
    pd.write_bytes(depth)
    fr = _call(read_frame, pr, pd, 1000.0)
    if fr is not None:
        assert fr.rgb.dtype == np.uint8 and fr.rgb.ndim == 3 and fr.rgb.shape[2] == 3
        assert fr.depth.dtype == np.float32 and fr.depth.shape == fr.rgb.shape[:2]
        assert np.all(np.isfinite(fr.depth)) and np.all(fr.depth >= 0)


@pytest.fixture(scope="module")
def tum_folder(work):
    d = work / "tum"
    (d / "rgb").mkdir(parents=True)
    (d / "depth").mkdir()
    for name in ("1305031102.175304", "1305031102.211214", "1305031102.243211"):
        (d / "rgb" / f"{name}.png").write_bytes(RGB_PNG)
        (d / "depth" / f"{name}.png").write_bytes(DEPTH_PNG)
    return d


@settings(FUZZ, max_examples=100)
@given(rgb=_inputs(TUM_LIST), depth=_inputs(TUM_LIST.replace(b"rgb", b"depth")),
       gt=st.one_of(st.none(), _inputs(TUM_TRAJ)), layout=st.sampled_from(["tum", "auto"]))
def test_fuzz_open_tum_rgbd(tum_folder, rgb, depth, gt, layout):
    (tum_folder / "rgb.txt").write_bytes(rgb)
    (tum_folder / "depth.txt").write_bytes(depth)
    g = tum_folder / "groundtruth.txt"
    if gt is None:
        g.unlink(missing_ok=True)
    else:
        g.write_bytes(gt)
    seq = _call(open_rgbd if layout == "auto" else open_tum_rgbd, tum_folder)
    if seq is not None:
        assert len(seq) >= 1 and np.all(np.isfinite(seq.timestamps))
        _check_trajectory(seq.groundtruth)
        _call(seq.__getitem__, 0)


_stem = st.text(alphabet="0123456789abc._- ", min_size=1, max_size=6)


@settings(FUZZ, max_examples=100)
@given(log=st.one_of(st.none(), _inputs(REDWOOD)),
       stems=st.lists(_stem, min_size=0, max_size=3, unique=True),
       suffix=st.sampled_from([".png", ".jpg", ".PNG", ".txt"]))
def test_fuzz_open_redwood(work, log, stems, suffix):
    import shutil

    d = work / "redwood"
    shutil.rmtree(d, ignore_errors=True)
    (d / "color").mkdir(parents=True)
    (d / "depth").mkdir()
    for k, s in enumerate(stems):
        (d / "color" / f"{s}{suffix}").write_bytes(RGB_PNG if k % 2 == 0 else _jpg())
        (d / "depth" / f"{s}.png").write_bytes(DEPTH_PNG)
    if log is not None:
        (d / "trajectory.log").write_bytes(log)
    seq = _call(open_redwood, d)
    if seq is not None:
        assert len(seq) >= 1
        if seq.groundtruth is not None:
            assert seq.groundtruth.poses.shape == (len(seq), 4, 4)
        _call(seq.__getitem__, -1)


def test_the_library_has_no_pcd_reader():
    # issue 18 asks for PCD fuzzing "of every file reader"; there is no PCD reader to fuzz
    import pathlib

    import ds_jax

    root = pathlib.Path(ds_jax.__file__).parent
    hits = [p for p in root.rglob("*.py") if "pcd" in p.read_text(encoding="utf-8").lower()]
    assert hits == []


# ------------------------------------------- defects the fuzzing found, pinned down


def test_defects_found_by_fuzzing(tmp_path):
    cfg = tmp_path / "latin1.cfg"
    cfg.write_bytes(b"[net]\nwidth=416 # caf\xe9\n")  # was UnicodeDecodeError
    assert parse_cfg(cfg) == [("net", {"width": "416"})]
    with pytest.raises(ValueError, match="file not found"):
        parse_cfg("x" * 5000)  # a one-line string is a path: was OSError (name too long)
    with pytest.raises(ValueError, match=r"\[yolo\] anchors: expected pairs .* got 3"):
        yolo_heads(parse_cfg("[net]\n[yolo]\nanchors=10,14,23\n"))  # was numpy's reshape
    with pytest.raises(ValueError, match=r"\[yolo\] anchors='10,nan' is not .* finite"):
        yolo_heads(parse_cfg("[net]\n[yolo]\nanchors=10,nan\n"))  # was accepted: NaN boxes
    with pytest.raises(ValueError, match=r"\[yolo\] classes='many' is not an integer"):
        yolo_heads(parse_cfg("[net]\n[yolo]\nanchors=10,14\nclasses=many\n"))
    with pytest.raises(ValueError, match=r"\[net\] width=0: expected an integer >= 1"):
        net_size(parse_cfg("[net]\nwidth=0\n"))
    w = tmp_path / "nan.weights"
    w.write_bytes(WEIGHTS[:24] + np.array([np.nan], "<f4").tobytes() + WEIGHTS[28:])
    with pytest.raises(ValueError, match=r"1 parameter\(s\) are NaN or inf \(the first is "
                                         r"float 1 after the header\)"):
        read_weights(w)  # was returned as a parameter
    j = tmp_path / "bad.jsonl"
    j.write_bytes(b'{"frame": 0}\n{"name": "caf\xe9"}\n')
    with pytest.raises(ValueError, match="not UTF-8 text"):
        read_jsonl(j)  # was UnicodeDecodeError
    j.write_text("[" * 100_000 + "\n")
    with pytest.raises(ValueError, match=r"bad\.jsonl:1: not a JSON line \(RecursionError"):
        read_jsonl(j)  # was RecursionError
    with pytest.raises(ValueError, match=r"<text>:1: NaN or inf"):
        read_mot("inf,1,0,0,1,1\n")  # was OverflowError


SMALL_CFG = (b"[net]\nwidth=16\nheight=16\nchannels=3\n[convolutional]\nbatch_normalize=1\n"
             b"filters=4\nsize=3\nstride=1\npad=1\nactivation=leaky\n[maxpool]\nsize=2\n"
             b"stride=2\n[convolutional]\nfilters=8\nsize=1\nstride=1\npad=1\n"
             b"activation=linear\n[shortcut]\nfrom=-1\nactivation=linear\n[yolo]\nmask=0\n"
             b"anchors=4,5,  8,9\nclasses=3\n[route]\nlayers=-2\n[upsample]\nstride=2\n"
             b"[route]\nlayers=-1,0\n[convolutional]\nfilters=16\nsize=1\nactivation=linear\n"
             b"[yolo]\nmask=0,1\nanchors=4,5,  8,9\nclasses=3\n")


@settings(FUZZ, max_examples=300)
@given(data=_inputs(SMALL_CFG))
def test_fuzz_darknet_to_onnx_cfg(data):
    # the importer is the cfg's other reader: a mutated small net converts or is refused
    pytest.importorskip("onnx")
    from ds_jax.spatial._darknet import darknet_to_onnx

    text = data.decode("utf-8", "replace")
    if "[" not in text:  # a one-line string would be taken as a path
        text = "[net]\n" + text
    _call(lambda t: darknet_to_onnx(t, None, random_seed=0), text)


def test_darknet_to_onnx_refuses_options_out_of_range():
    pytest.importorskip("onnx")
    from ds_jax.spatial._darknet import darknet_to_onnx

    base = SMALL_CFG.decode()
    cases = [  # (edit, message); the old importer raised ZeroDivisionError / KeyError, or
        # allocated filters * size² random floats (10**12 of them) before failing
        (("stride=2", "stride=0"), r"layer 1 maxpool\] stride=0: expected an integer >= 1"),
        (("from=-1", "frm=-1"), r"layer 3 \[shortcut\]: no from="),
        (("layers=-2", "layer=-2"), r"layer 5 \[route\]: no layers="),
        (("filters=4", "filters=1000000000000"), r"more than 500000000 parameters"),
        (("size=3\nstride=1\npad=1", "size=99\nstride=1\npad=0"),
         r"layer 0 \[convolutional\]: output size -82x-82"),
        (("width=16", "width=100000"), r"at most 65536 pixels a side"),
    ]
    for (old, new), msg in cases:
        with pytest.raises(ValueError, match=msg):
            darknet_to_onnx(base.replace(old, new, 1), None, random_seed=0)
