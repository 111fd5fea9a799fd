"""PNG reading with numpy and the standard library only (the edge runtime has no OpenCV).

Reads what an RGB-D folder holds: 8-bit colour (RGB, RGBA, palette, grey, grey + alpha)
and 16-bit grey depth images (PNG spec, W3C 2003: chunks ``IHDR``, ``PLTE``, ``IDAT``,
``IEND``; zlib stream; one filter type byte per row). The five row filters (None, Sub,
Up, Average, Paeth) are undone on the anti-diagonals of the image: pixel (r, c) needs only
(r, c-1), (r-1, c) and (r-1, c-1), which all lie on earlier anti-diagonals, so every
diagonal is one vectorised numpy step (H + W - 1 steps instead of H x W Python ones).
Rows of the Sub filter only (OpenCV's and PCL's choice) take a per-row cumulative sum.

Not read (ValueError naming the file): interlaced (Adam7) images and bit depths other
than 8 and 16 (16-bit colour is read as uint16).
"""

from __future__ import annotations

import pathlib
import struct
import zlib

import numpy as np

SIGNATURE = b"\x89PNG\r\n\x1a\n"
_CHANNELS = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}  # colour type -> samples per pixel


def _chunks(data: bytes, where: str):
    i = len(SIGNATURE)
    while i + 8 <= len(data):
        (n,) = struct.unpack(">I", data[i:i + 4])
        kind = data[i + 4:i + 8]
        body = data[i + 8:i + 8 + n]
        if len(body) != n:
            raise ValueError(f"{where}: truncated PNG ({kind!r} chunk cut short)")
        yield kind, body
        if kind == b"IEND":
            return
        i += 12 + n
    raise ValueError(f"{where}: truncated PNG (no IEND chunk)")


def _unfilter(rows: np.ndarray, h: int, w: int, bpp: int) -> np.ndarray:
    """Undoes the row filters: ``rows`` (h, 1 + w * bpp) uint8 -> (h, w, bpp) uint8."""
    ftype = rows[:, 0]
    if ftype.max(initial=0) > 4:
        raise ValueError(f"unknown PNG row filter type {int(ftype.max())}")
    filt = rows[:, 1:].reshape(h, w, bpp)
    if np.all(ftype == 1):  # Sub everywhere: a running sum along each row
        return np.cumsum(filt, axis=1, dtype=np.uint8)
    out = np.zeros((h + 1, w + 1, bpp), np.int16)  # a zero row and column in front
    f = filt.astype(np.int16)
    kind = ftype.astype(np.int16)
    for t in range(h + w - 1):  # anti-diagonal r + c = t
        r = np.arange(max(0, t - w + 1), min(h - 1, t) + 1)
        c = t - r
        a, b, d = out[r + 1, c], out[r, c + 1], out[r, c]  # left, up, up-left
        p = a + b - d
        pa, pb, pc = np.abs(p - a), np.abs(p - b), np.abs(p - d)
        paeth = np.where((pa <= pb) & (pa <= pc), a, np.where(pb <= pc, b, d))
        k = kind[r][:, None]
        pred = np.where(k == 1, a, np.where(k == 2, b, np.where(
            k == 3, (a + b) >> 1, np.where(k == 4, paeth, 0))))
        out[r + 1, c + 1] = (f[r, c] + pred) & 255
    return out[1:, 1:].astype(np.uint8)


def read_png(path) -> np.ndarray:
    """Reads a PNG file.

    Args:
        path: the file.

    Returns:
        uint8 (H, W, 3) for colour (alpha dropped; palette expanded), uint8 (H, W) for
        8-bit grey, uint16 (H, W) for 16-bit grey (depth images), uint16 (H, W, 3) for
        16-bit colour.

    Raises:
        FileNotFoundError: no such file. ValueError: not a PNG, truncated or corrupt, or
        a kind of PNG this reader does not handle (interlaced, 1/2/4-bit).
    """
    path = pathlib.Path(path)
    if not path.is_file():
        raise FileNotFoundError(2, "no such image file", str(path))
    data = path.read_bytes()
    where = str(path)
    if not data.startswith(SIGNATURE):
        raise ValueError(f"{where}: not a PNG file (the edge runtime reads PNG only)")
    header, palette, idat = None, None, []
    for kind, body in _chunks(data, where):
        if kind == b"IHDR":
            if len(body) != 13:
                raise ValueError(f"{where}: malformed IHDR chunk")
            header = struct.unpack(">IIBBBBB", body)
        elif kind == b"PLTE":
            palette = np.frombuffer(body, np.uint8).reshape(-1, 3)
        elif kind == b"IDAT":
            idat.append(body)
    if header is None or not idat:
        raise ValueError(f"{where}: not a complete PNG (no IHDR or no image data)")
    w, h, depth, colour, _, _, interlace = header
    if colour not in _CHANNELS or depth not in (8, 16) or (colour == 3 and depth != 8):
        raise ValueError(f"{where}: PNG colour type {colour} at {depth} bits is not read "
                         "here (8-bit grey/RGB/RGBA/palette or 16-bit only)")
    if interlace:
        raise ValueError(f"{where}: interlaced PNG is not read here")
    if not (0 < w <= 1 << 15 and 0 < h <= 1 << 15):
        raise ValueError(f"{where}: image size {w}x{h} outside 1..32768")
    ch = _CHANNELS[colour]
    bpp = ch * depth // 8
    try:
        raw = zlib.decompress(b"".join(idat))
    except zlib.error as e:
        raise ValueError(f"{where}: corrupt PNG image data ({e})") from None
    if len(raw) != h * (1 + w * bpp):
        raise ValueError(f"{where}: PNG image data has {len(raw)} bytes, expected "
                         f"{h * (1 + w * bpp)} for {w}x{h}")
    try:
        px = _unfilter(np.frombuffer(raw, np.uint8).reshape(h, 1 + w * bpp), h, w, bpp)
    except ValueError as e:
        raise ValueError(f"{where}: {e}") from None
    if depth == 16:
        px = (px[..., 0::2].astype(np.uint16) << 8) | px[..., 1::2]  # big-endian samples
    if colour == 3:
        if palette is None:
            raise ValueError(f"{where}: palette PNG without a PLTE chunk")
        idx = px[..., 0]
        if idx.max(initial=0) >= len(palette):
            raise ValueError(f"{where}: palette index beyond the {len(palette)} colours")
        return palette[idx]
    if ch == 1:
        return px[..., 0]
    if ch == 2:  # grey + alpha
        return px[..., 0]
    return np.ascontiguousarray(px[..., :3])


def read_rgb(path) -> np.ndarray:
    """A colour PNG as uint8 (H, W, 3) RGB (grey images repeated over 3 channels)."""
    im = read_png(path)
    if im.dtype != np.uint8:
        raise ValueError(f"{path}: expected an 8-bit colour image, got 16-bit samples")
    return np.repeat(im[..., None], 3, axis=2) if im.ndim == 2 else im


def read_depth(path, depth_scale: float) -> np.ndarray:
    """A 16-bit depth PNG as float32 (H, W) metres (``depth_scale`` units per metre,
    0 = no depth), as ``ds_jax.spatial.read_frame``."""
    im = read_png(path)
    if im.dtype != np.uint16 or im.ndim != 2:
        raise ValueError(f"{path}: expected a single-channel 16-bit depth PNG, got "
                         f"{im.dtype} with shape {im.shape}")
    return (im.astype(np.float32) / np.float32(depth_scale)).astype(np.float32)
