#!/usr/bin/env python3
"""Seeds of the Zarr fuzz targets (tools/test_hardening.sh), written by numcodecs:
zarr_seeds.py ZARR_DIR HTTP_DIR.
ZARR_DIR (tests/fuzz/fuzz_zarr.cpp): a mode byte, two lengths, the metadata text and two chunk
files; v2 (none, zstd, zlib, blosc) and v3 (zstd, a shard with its CRC-32C index).
HTTP_DIR (tests/fuzz/fuzz_zarr_http.cpp): a mode byte, the metadata, then the server's answers
(status selector, flags, length, body); a v2 array answered 200 / 404 and a v3 shard answered by
ranges (206)."""
import json, struct, sys, zlib
from numcodecs import Blosc, Zstd
zarr_dir, http_dir = sys.argv[1], sys.argv[2]
def crc32c(b):
    c = 0xFFFFFFFF
    for x in b:
        c ^= x
        for _ in range(8): c = (c >> 1) ^ (0x82F63B78 if c & 1 else 0)
    return c ^ 0xFFFFFFFF
def seed_zarr(name, mode, meta, a, b):
    m = json.dumps(meta).encode()
    open(f"{zarr_dir}/{name}", "wb").write(bytes([mode]) + struct.pack("<HH", len(m), len(a)) + m + a + b)
raw = bytes(range(2 * 3 * 4 * 2))  # one 2x3x4 uint16 chunk
def v2(comp): return {"zarr_format": 2, "shape": [2, 3, 7], "chunks": [2, 3, 4], "dtype": "<u2", "compressor": comp,
                      "fill_value": 3, "filters": None, "order": "C"}
seed_zarr("v2_none", 0, v2(None), raw, raw)
seed_zarr("v2_zstd", 0, v2({"id": "zstd", "level": 1}), Zstd(1).encode(raw), Zstd(1).encode(raw))
seed_zarr("v2_zlib", 4, dict(v2({"id": "zlib", "level": 1}), dimension_separator="/", order="F"), zlib.compress(raw), b"")
seed_zarr("v2_blosc", 0, v2({"id": "blosc", "cname": "lz4", "clevel": 5, "shuffle": 1}), Blosc("lz4").encode(raw), Blosc("lz4").encode(raw))
bytes_le = {"name": "bytes", "configuration": {"endian": "little"}}
v3 = {"zarr_format": 3, "node_type": "array", "shape": [2, 3, 7], "data_type": "uint16", "fill_value": 0,
      "chunk_grid": {"name": "regular", "configuration": {"chunk_shape": [2, 3, 4]}},
      "chunk_key_encoding": {"name": "default", "configuration": {"separator": "/"}},
      "codecs": [bytes_le, {"name": "zstd", "configuration": {"level": 1}}]}
seed_zarr("v3_zstd", 1, v3, Zstd(1).encode(raw), b"")
# Shards of 2x1x2 with inner chunks of 1x1x2 (4 bytes): the first stored, the second empty.
index = struct.pack("<QQ", 0, 4) + struct.pack("<QQ", 2**64 - 1, 2**64 - 1)
shard = raw[:4] + index + struct.pack("<I", crc32c(index))
sh = dict(v3, chunk_grid={"name": "regular", "configuration": {"chunk_shape": [2, 1, 2]}},
          codecs=[{"name": "sharding_indexed", "configuration": {"chunk_shape": [1, 1, 2], "codecs": [bytes_le],
                   "index_codecs": [bytes_le, {"name": "crc32c"}], "index_location": "end"}}])
seed_zarr("v3_shard", 1, sh, shard, shard)
def answer(sel, flags, body): return bytes([sel, flags]) + struct.pack("<H", len(body)) + body
def seed_http(name, mode, meta, answers):
    m = json.dumps(meta).encode()
    open(f"{http_dir}/{name}", "wb").write(bytes([mode]) + struct.pack("<H", len(m)) + m + b"".join(answers))
v2_plain = {"zarr_format": 2, "shape": [2, 3, 7], "chunks": [2, 3, 4], "dtype": "<u2", "compressor": None,
      "fill_value": 3, "filters": None, "order": "C"}
seed_http("v2_200_404", 0, v2_plain, [answer(0, 0, raw), answer(4, 0, b"")])
seed_http("v2_503_then_200", 0, v2_plain, [answer(5, 0, b""), answer(0, 0, raw), answer(11, 1, b""), answer(0, 0, raw)])
tail = index + struct.pack("<I", crc32c(index))
sh = {"zarr_format": 3, "node_type": "array", "shape": [2, 3, 7], "data_type": "uint16", "fill_value": 0,
      "chunk_grid": {"name": "regular", "configuration": {"chunk_shape": [2, 1, 2]}},
      "codecs": [{"name": "sharding_indexed", "configuration": {"chunk_shape": [1, 1, 2], "codecs": [bytes_le],
                  "index_codecs": [bytes_le, {"name": "crc32c"}], "index_location": "end"}}]}
# The index by a suffix range (206, object size 36 + 4), then inner chunks by ranges.
seed_http("v3_shard_ranges", 1, sh, [answer(1, 4 << 5, tail)] * 4 + [answer(1, 0, raw[:4])] * 8)
seed_http("v3_shard_whole", 1, sh, [answer(0, 0, raw[:4] + tail)] * 4)
