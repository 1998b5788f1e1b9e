"""Fixtures of the Python suite: small synthetic volumes made by the `sparsecast` command (ctest
passes SPARSECAST_EXE; otherwise build/sparsecast), so every comparison is against the CLI."""
import os
import struct
import subprocess
import zlib

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
EXE = os.environ.get("SPARSECAST_EXE", os.path.join(ROOT, "build", "sparsecast"))


def cli(*args, check=True):
    """Runs `sparsecast ARGS`; returns the CompletedProcess (text)."""
    r = subprocess.run([EXE, *map(str, args)], capture_output=True, text=True)
    if check and r.returncode != 0:
        raise AssertionError(f"sparsecast {' '.join(map(str, args))} failed: {r.stderr}")
    return r


def read_png(path):
    """8-bit RGB/RGBA PNG -> (h, w, channels) uint8 (the standard library only: zlib)."""
    data = open(path, "rb").read()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    pos, idat, width = 8, b"", 0
    while pos < len(data):
        n, kind = struct.unpack(">I4s", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + n]
        if kind == b"IHDR":
            width, height, depth, colour = struct.unpack(">IIBB", body[:10])
            assert depth == 8 and colour in (2, 6)
            channels = 3 if colour == 2 else 4
        elif kind == b"IDAT":
            idat += body
        pos += 12 + n
    raw = zlib.decompress(idat)
    stride = width * channels
    out = np.zeros((height, stride), np.int32)
    prev = np.zeros(stride, np.int32)
    for y in range(height):
        f = raw[y * (stride + 1)]
        line = np.frombuffer(raw, np.uint8, stride, y * (stride + 1) + 1).astype(np.int32)
        cur = np.zeros(stride, np.int32)
        for x in range(stride):
            a = cur[x - channels] if x >= channels else 0
            b = prev[x]
            c = prev[x - channels] if x >= channels else 0
            if f == 0:
                p = 0
            elif f == 1:
                p = a
            elif f == 2:
                p = b
            elif f == 3:
                p = (a + b) // 2
            else:
                pa, pb, pc = abs(b - c), abs(a - c), abs(a + b - 2 * c)
                p = a if pa <= pb and pa <= pc else (b if pb <= pc else c)
            cur[x] = (line[x] + p) & 255
        out[y] = cur
        prev = cur
    return out.reshape(height, width, channels).astype(np.uint8)


@pytest.fixture(scope="session")
def data(tmp_path_factory):
    """A blobs volume 48x40x32 uint8 (x, y, z), its .scv, and a two-channel .scv."""
    d = tmp_path_factory.mktemp("data")
    raw = d / "blobs_48x40x32_uint8.raw"
    cli("synth", "--shape", "blobs", "--dims", "48x40x32", "--type", "uint8", "--occupancy", "0.3", "-o", raw)
    raw16 = d / "shells_40x36x30_uint16.raw"
    cli("synth", "--shape", "shells", "--dims", "40x36x30", "--type", "uint16", "-o", raw16)
    scv = d / "blobs.scv"
    cli("convert", raw, "-o", scv, "--spacing", "1,1,2")
    other = d / "blobs2_48x40x32_uint8.raw"
    cli("synth", "--shape", "blobs", "--dims", "48x40x32", "--type", "uint8", "--seed", "7", "-o", other)
    two = d / "two.scv"
    cli("convert", raw, other, "-o", two)
    return {"dir": d, "raw": raw, "raw16": raw16, "scv": scv, "two": two, "other": other}


def volume_of(raw, shape, dtype):
    return np.fromfile(raw, dtype=dtype).reshape(shape)
