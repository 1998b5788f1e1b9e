#!/usr/bin/env python3
"""Checks that each room in src/ includes only rooms below it (docs/architecture.md's order) and
prints each file's line count over the limit. Exits 1 on a violation.
  python3 tools/check_rooms.py [--max-lines 500]"""
import argparse, os, re, sys

# Lowest first. A room may include itself and any room before it.
ORDER = ["util", "core", "maps", "io", "convert", "gpu", "reference", "render", "stream", "scene", "app", "view"]
# Rooms side by side (neither above the other): convert and gpu/reference/render never include each other.
root = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "src")
ap = argparse.ArgumentParser()
ap.add_argument("--max-lines", type=int, default=500)
args = ap.parse_args()
bad = 0
for room in ORDER:
    folder = os.path.join(root, room)
    # A room's files, its subfolders' too (io/ffmpeg: the encoder module, part of io).
    names = sorted(os.path.relpath(os.path.join(d, f), folder) for d, _, fs in os.walk(folder) for f in fs)
    for name in names:
        path = os.path.join(folder, name)
        text = open(path, encoding="utf-8").read()
        lines = text.count("\n")
        if lines > args.max_lines:
            print(f"long: src/{room}/{name}: {lines} lines")
        for inc in re.findall(r'#include "([a-z_]+)/', text):
            if inc in ORDER and ORDER.index(inc) > ORDER.index(room):
                print(f"upward include: src/{room}/{name} includes {inc}/")
                bad += 1
# The Python binding (python/src) is above every room: it may include any; only its lengths are checked.
binding = os.path.join(root, "..", "python", "src")
for name in sorted(os.listdir(binding)) if os.path.isdir(binding) else []:
    lines = open(os.path.join(binding, name), encoding="utf-8").read().count("\n")
    if lines > args.max_lines:
        print(f"long: python/src/{name}: {lines} lines")
print(f"rooms: {bad} upward includes")
sys.exit(1 if bad else 0)
