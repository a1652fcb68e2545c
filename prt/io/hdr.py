"""Radiance RGBE (``.hdr``/``.pic``) reader: header parsing in Python, RLE decoding in numba.

Decodes flat, old-style and new-style run-length encoded scanlines to linear float32 RGB
with value = mantissa * 2**(E - 136) and no +0.5 offset (Walter's ``rgbe.c``, stb_image,
OpenCV), so the result is bit-identical to those readers. ``EXPOSURE=`` header values
are divided out (Radiance: "a multiplier that has been applied to all the pixels"), and
``COLORCORR`` is ignored. Only the standard ``-Y H +X W`` (row 0 at the top) and
``+Y H +X W`` (row 0 at the bottom, flipped here) orientations are accepted.
Reference: G. Ward, "Real Pixels", Graphics Gems II (1991).
"""

import math
import re
from pathlib import Path

import numpy as np

from prt._jit import jit
from prt.errors import PrtError

_RES = re.compile(rb"^([+-])Y\s+(\d+)\s+([+-])X\s+(\d+)\s*$")

# Status codes of the decoding kernel (kernels do not raise).
_OK, _TRUNCATED, _BAD_RUN = 0, -1, -2


@jit
def _decode_kernel(data, pos, height, width, out):
    """Decode ``height`` scanlines of ``width`` RGBE pixels from ``data[pos:]`` into
    ``out`` (H, W, 4) uint8. Returns _OK or a negative status code."""
    n = data.shape[0]
    for row in range(height):
        if pos + 4 <= n and width >= 8 and width < 32768 and data[pos] == 2 \
                and data[pos + 1] == 2 and (data[pos + 2] & 0x80) == 0:
            if (data[pos + 2] << 8) | data[pos + 3] != width:
                return _BAD_RUN
            pos += 4
            for ch in range(4):
                col = 0
                while col < width:
                    if pos >= n:
                        return _TRUNCATED
                    count = int(data[pos])
                    pos += 1
                    if count > 128:
                        count -= 128
                        if count > width - col:
                            return _BAD_RUN
                        if pos >= n:
                            return _TRUNCATED
                        v = data[pos]
                        pos += 1
                        for k in range(count):
                            out[row, col + k, ch] = v
                    else:
                        if count == 0 or count > width - col:
                            return _BAD_RUN
                        if pos + count > n:
                            return _TRUNCATED
                        for k in range(count):
                            out[row, col + k, ch] = data[pos + k]
                        pos += count
                    col += count
        else:
            # flat pixels, possibly with old-style (1, 1, 1, n) repeat runs
            col = 0
            shift = 0
            while col < width:
                if pos + 4 > n:
                    return _TRUNCATED
                if data[pos] == 1 and data[pos + 1] == 1 and data[pos + 2] == 1:
                    if col == 0:
                        return _BAD_RUN
                    count = int(data[pos + 3]) << shift
                    if count > width - col:
                        return _BAD_RUN
                    for k in range(count):
                        for ch in range(4):
                            out[row, col + k, ch] = out[row, col - 1, ch]
                    col += count
                    shift += 8
                else:
                    for ch in range(4):
                        out[row, col, ch] = data[pos + ch]
                    col += 1
                    shift = 0
                pos += 4
    return _OK


def _to_float(rgbe):
    """RGBE bytes (H, W, 4) to float32 RGB: mantissa * 2**(E - 136); E = 0 is black."""
    e = rgbe[..., 3].astype(np.int32)
    scale = np.where(e > 0, np.ldexp(np.float32(1.0), e - 136), 0.0).astype(np.float32)
    return rgbe[..., :3].astype(np.float32) * scale[..., None]


def read(path) -> tuple:
    """Read a Radiance HDR file.

    Returns
    -------
    pixels : (H, W, 3) float32
        Linear RGB, row 0 at the top.
    header : dict
        ``format``, ``exposure`` (the product divided out), and the raw header lines.
    """
    p = Path(path)
    if not p.is_file():
        raise PrtError(f"HDR file not found: '{p}'")
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise PrtError(f"cannot read '{p}': {exc.strerror}") from None
    if not data.startswith(b"#?"):
        raise PrtError(f"'{p}' is not a Radiance HDR file (it must start with '#?')")
    pos, lines = 0, []
    while True:
        end = data.find(b"\n", pos)
        if end < 0:
            raise PrtError(f"HDR '{p}' is truncated: the header never ends")
        line = data[pos:end].strip()
        pos = end + 1
        if not line:
            break
        lines.append(line)
    fmt, exposure = None, 1.0
    for line in lines[1:]:
        if line.startswith(b"FORMAT="):
            fmt = line[7:].decode("ascii", "replace")
        elif line.startswith(b"EXPOSURE="):
            try:
                exposure *= float(line[9:])
            except ValueError:
                raise PrtError(f"HDR '{p}': bad EXPOSURE line {line!r}") from None
    if fmt not in (None, "32-bit_rle_rgbe"):
        raise PrtError(f"HDR '{p}' has FORMAT={fmt}; only 32-bit_rle_rgbe is supported")
    if not (math.isfinite(exposure) and exposure > 0):
        raise PrtError(f"HDR '{p}' has a non-positive EXPOSURE product {exposure}")
    end = data.find(b"\n", pos)
    m = _RES.match(data[pos:end if end >= 0 else len(data)].strip())
    if not m or m.group(3) != b"+":
        raise PrtError(f"HDR '{p}': unsupported or missing resolution line (need '-Y H +X W')")
    height, width = int(m.group(2)), int(m.group(4))
    if height == 0 or width == 0:
        raise PrtError(f"HDR '{p}' is empty ({width}x{height} pixels)")
    pos = end + 1
    if len(data) - pos < 4 * height:
        # every encoding spends at least 4 bytes per scanline: a header claiming more rows
        # than that is truncated (and must not allocate H x W first: out of memory)
        raise PrtError(f"HDR '{p}' is truncated: {len(data) - pos} bytes of pixel data "
                       f"cannot hold {height} rows of {width} pixels")
    buf = np.frombuffer(data, dtype=np.uint8)
    rgbe = np.zeros((height, width, 4), dtype=np.uint8)
    status = _decode_kernel(buf, pos, height, width, rgbe)
    if status == _TRUNCATED:
        raise PrtError(f"HDR '{p}' is truncated: the pixel data ends early")
    if status != _OK:
        raise PrtError(f"HDR '{p}' has corrupt run-length data")
    pixels = _to_float(rgbe)
    if m.group(1) == b"+":
        pixels = pixels[::-1].copy()
    if exposure != 1.0:
        pixels /= np.float32(exposure)
    return pixels, {"format": fmt or "32-bit_rle_rgbe", "exposure": exposure,
                    "lines": [s.decode("latin-1") for s in lines]}
