#!/usr/bin/env python3
"""Benchmarks of the Python module (docs/benchmarks.md, "Python"), interleaved in rounds on one
warm device:
  1. a frame from Python (Renderer.render(): draw, read back, the (h, w, 4) uint8 array) against
     the same frame from C++ alone (Renderer._time_render: the same draw and read-back in a C++
     loop, no Python between frames), wall clock, medians;
  2. a whole level read through Python (numpy.asarray(level)) against `sparsecast export --level`
     of that level to /dev/null (the command's wall clock), in MB/s of voxels.
  PYTHONPATH=build/python python3 tools/bench_python.py [--rounds 5] [--frames 20] [--json out.json]
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import time

import numpy as np

import sparsecast

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXE = os.path.join(ROOT, "build", "sparsecast")
DATA = os.path.join(ROOT, "..", "shared", "data")


def render_case(name, source, rounds, frames, **options):
    r = sparsecast.Renderer(source, **options)
    for _ in range(3):
        r.render()
    py, cpp = [], []
    for k in range(rounds):
        order = [0, 1] if k % 2 == 0 else [1, 0]
        for which in order:
            if which == 0:
                ms = []
                for _ in range(frames):
                    t0 = time.perf_counter()
                    r.render()
                    ms.append((time.perf_counter() - t0) * 1e3)
                py.append(statistics.median(ms))
            else:
                cpp.append(statistics.median(r._time_render(frames)))
    p, c = statistics.median(py), statistics.median(cpp)
    return {"case": name, "python_ms": p, "cpp_ms": c, "ratio": p / c, "python_rounds": py, "cpp_rounds": cpp,
            "size": options.get("size"), "device": r.stats()["device"]}


def read_case(scv, level, rounds):
    v = sparsecast.open(scv)
    lv = v.levels[level]
    py, ex = [], []
    for k in range(rounds):
        for which in ([0, 1] if k % 2 == 0 else [1, 0]):
            t0 = time.perf_counter()
            if which == 0:
                a = np.asarray(lv)
                assert a.nbytes == lv.nbytes
                del a
                py.append(lv.nbytes / 1e6 / (time.perf_counter() - t0))
            else:
                subprocess.run([EXE, "export", scv, "-o", "/dev/null", "--level", str(level)], check=True,
                               capture_output=True)
                ex.append(lv.nbytes / 1e6 / (time.perf_counter() - t0))
    p, e = statistics.median(py), statistics.median(ex)
    return {"case": f"{os.path.basename(scv)} level {level}", "shape": lv.shape, "python_mb_s": p, "export_mb_s": e,
            "ratio": p / e, "python_rounds": py, "export_rounds": ex}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--json")
    ap.add_argument("--work", default=os.path.join(ROOT, "out", "bench_python"))
    a = ap.parse_args()
    os.makedirs(a.work, exist_ok=True)
    snake = os.path.join(DATA, "osv_kingsnake", "osv_kingsnake_256x256x199_uint8_from_zfp.raw")
    beetle_raw = os.path.join(DATA, "osv_stag_beetle", "osv_stag_beetle_416x208x124_uint16_from_zfp.raw")
    beetle = os.path.join(a.work, "beetle.scv")
    if not os.path.exists(beetle):
        sparsecast.convert(beetle_raw, beetle)
    blobs_raw = os.path.join(a.work, "blobs_512x512x512_uint8.raw")
    blobs = os.path.join(a.work, "blobs512.scv")
    if not os.path.exists(blobs):
        subprocess.run([EXE, "synth", "--shape", "blobs", "--dims", "512x512x512", "--type", "uint8", "-o", blobs_raw],
                       check=True, capture_output=True)
        sparsecast.convert(blobs_raw, blobs)
        os.remove(blobs_raw)
    results = {"render": [], "read": []}
    snake_volume = np.fromfile(snake, np.uint8).reshape(199, 256, 256)
    results["render"].append(render_case("kingsnake (numpy array) 512x512 composite", snake_volume, a.rounds, a.frames,
                                         size=(512, 512), tf="ramp:80:200"))
    results["render"].append(render_case("kingsnake (numpy array) 512x512 +z MIP", snake_volume, a.rounds, a.frames,
                                         size=(512, 512), view="+z", blend="mip", tf="ramp:80:200"))
    results["render"].append(render_case("stag beetle .scv (sparse) 384x256", beetle, a.rounds, a.frames,
                                         size=(384, 256), tf="ramp:600:4095"))
    for level in (0, 1):
        results["read"].append(read_case(blobs, level, a.rounds))
    print("| frame | Python render() median ms | C++ loop median ms | Python / C++ |")
    print("|---|---|---|---|")
    for r in results["render"]:
        print(f"| {r['case']} | {r['python_ms']:.2f} | {r['cpp_ms']:.2f} | {r['ratio']:.3f} |")
    print()
    print("| level | shape | Python MB/s | export MB/s | Python / export |")
    print("|---|---|---|---|---|")
    for r in results["read"]:
        print(f"| {r['case']} | {r['shape']} | {r['python_mb_s']:.0f} | {r['export_mb_s']:.0f} | {r['ratio']:.2f} |")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(results, f, indent=2)


if __name__ == "__main__":
    sys.exit(main())
