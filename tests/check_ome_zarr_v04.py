#!/usr/bin/python3
"""Reads an OME-Zarr 0.4 store written by `sparsecast export --format ome-zarr` with zarr-python
(v2) and checks it against the raw exports of each level and the NGFF 0.4 multiscales rules.

usage: check_ome_zarr_v04.py STORE DTYPE SCALE0 TRANSLATION0 LEVEL0.raw LEVEL1.raw ...
SCALE0 and TRANSLATION0 are level 0's expected [z, y, x] as JSON (the .scv spacing and origin).
Prints OK and exits 0, or prints the first failure and exits 1.
"""
import json
import math
import sys

import numpy as np
import zarr


def fail(message):
    print("FAIL: " + message)
    sys.exit(1)


def main():
    store, dtype, raws = sys.argv[1], np.dtype(sys.argv[2]), sys.argv[5:]
    want_scale0, want_trans0 = json.loads(sys.argv[3]), json.loads(sys.argv[4])
    group = zarr.open_group(store, mode="r")
    ms = group.attrs.asdict().get("multiscales")
    if not isinstance(ms, list) or len(ms) != 1:
        fail("multiscales is not a list of one image: %r" % (ms,))
    m = ms[0]
    if m.get("version") != "0.4":
        fail("multiscales version %r" % m.get("version"))
    axes = m.get("axes")
    if [a.get("name") for a in axes] != ["z", "y", "x"] or any(a.get("type") != "space" for a in axes):
        fail("axes %r" % (axes,))
    datasets = m["datasets"]
    if len(datasets) != len(raws):
        fail("%d datasets, %d levels" % (len(datasets), len(raws)))
    prev_shape = prev_scale = None
    for level, d in enumerate(datasets):
        t = d["coordinateTransformations"]
        # NGFF 0.4: exactly one scale, then at most one translation.
        if [x["type"] for x in t] not in (["scale"], ["scale", "translation"]):
            fail("level %d transformations %r" % (level, t))
        scale = t[0]["scale"]
        if len(scale) != 3 or not all(s > 0 for s in scale):
            fail("level %d scale %r" % (level, scale))
        if prev_scale is not None and scale != [2 * s for s in prev_scale]:
            fail("level %d scale %r is not twice %r" % (level, scale, prev_scale))
        if level == 0:
            scale0 = scale
            trans0 = t[1]["translation"] if len(t) > 1 else [0, 0, 0]
            if scale0 != want_scale0 or trans0 != want_trans0:
                fail("level 0 scale %r translation %r, expected %r %r" % (scale0, trans0, want_scale0, want_trans0))
        trans = t[1]["translation"] if len(t) > 1 else [0, 0, 0]
        # The level's voxel centres sit (2^l - 1) / 2 level-0 voxels past level 0's (every level's
        # voxel 0 has its corner at the .scv origin, level 0's translation minus half its scale).
        want = [t0 + s0 * (2 ** level - 1) / 2 for t0, s0 in zip(trans0, scale0)]
        if any(abs(a - b) > 1e-9 * max(1.0, abs(b)) for a, b in zip(trans, want)):
            fail("level %d translation %r, expected %r" % (level, trans, want))
        a = group[d["path"]]
        if a.ndim != 3 or a.dtype != dtype:
            fail("level %d: %r %r" % (level, a.shape, a.dtype))
        if prev_shape is not None and list(a.shape) != [math.ceil(s / 2) for s in prev_shape]:
            fail("level %d shape %r is not ceil(%r / 2)" % (level, a.shape, prev_shape))
        if a.fill_value != 0 or a.order != "C":
            fail("level %d fill_value %r order %r" % (level, a.fill_value, a.order))
        data = a[...]
        raw = np.fromfile(raws[level], dtype=dtype)
        if raw.size != data.size:
            fail("level %d: %d voxels, raw export has %d" % (level, data.size, raw.size))
        if data.tobytes() != raw.reshape(a.shape).tobytes():
            bad = np.argwhere(data != raw.reshape(a.shape))
            fail("level %d differs from the raw export at %d voxels, first (z, y, x) %r" % (level, len(bad), list(bad[0])))
        prev_shape, prev_scale = a.shape, scale
    print("OK %d levels" % len(datasets))


if __name__ == "__main__":
    main()
