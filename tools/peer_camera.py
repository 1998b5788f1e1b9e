#!/usr/bin/env python3
"""sparsecast's default view (core/camera.cpp default_view) written out for the peers: prints
"EYE AT SAMPLING" for a volume of dims WxHxD (unit spacing). Fov 30, the eye at 1.05 x the
bounding sphere's radius / sin(15 deg) along -(0.45, 0.35, 1), up -y. SAMPLING is the --sampling
factor f that gives 0.5 voxel along the central ray: Eqn 2 takes n = f max(d) |span / d| samples,
so f = 2 / (max(d) |v / d|) for the unit view direction v. Used by tools/bench_peers.sh and
tools/bench_ab.sh.
    tools/peer_camera.py 416x208x124
"""
import math
import sys

d = [float(x) for x in sys.argv[1].split('x')]
c = [x / 2 for x in d]
r = 0.5 * math.sqrt(sum(x * x for x in d))
dist = 1.05 * r / math.sin(math.radians(15))
v = [-0.45, -0.35, -1.0]; n = math.sqrt(sum(x * x for x in v)); v = [x / n for x in v]
eye = [c[i] + v[i] * dist for i in range(3)]
k = max(d) * math.sqrt(sum((v[i] / d[i]) ** 2 for i in range(3)))  # Eqn 2's samples per voxel at f = 1
print(",".join(f"{x:.6f}" for x in eye), ",".join(f"{x:.6f}" for x in c), f"{2.0 / k:.6f}")
