#!/usr/bin/env python3
"""Writes a dense test outline as a pushgrasp shape file on stdout.

    scripts/dense_outline.py N > wavy.json

N vertices on a wavy circle (radius 200 +- 20, seven lobes): the outline the
README's dense-outline speed figures were measured on.
"""
import json
import math
import sys

n = int(sys.argv[1]) if len(sys.argv) > 1 else 10000
vertices = []
for i in range(n):
    a = i * 2 * math.pi / n
    r = 200 + 20 * math.sin(7 * a)
    vertices.append([round(r * math.cos(a), 6), round(r * math.sin(a), 6)])
json.dump({"name": f"wavy{n}", "units": "px", "vertices": vertices}, sys.stdout)
