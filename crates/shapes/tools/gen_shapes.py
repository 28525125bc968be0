#!/usr/bin/env python3
"""Generator for the built-in part library in ../data/*.json.

Each part is drawn by hand below in free "design units" (y axis up, vertices
counter-clockwise).  The script then

  1. scales the outline uniformly so that R_max, the largest distance from the
     area centroid to a vertex, equals TARGET_R (200 px),
  2. translates it so that the area centroid sits at CENTER (256, 256), as if
     the part had been traced in the middle of a 512 x 512 image,
  3. rounds every coordinate to an integer pixel,
  4. checks simplicity, edge lengths and collinearity, and writes the JSON.

A nominal centre of mass that differs from the area centroid is given as an
offset from the centroid in design units (it is scaled with the part).

Usage:  python3 crates/shapes/tools/gen_shapes.py   (stdlib only)

The JSON files are the source of truth for the Rust crate; rerun this script
only when editing the designs, and commit its output together with it.
"""

import json
import math
import os
import sys

TARGET_R = 200.0
CENTER = (256.0, 256.0)

# name -> (description, vertices in design units, CoM offset from centroid or None)
SHAPES = {
    "l_bracket": (
        "L bracket with a raised mounting lug, chamfered corners and a faceted inner fillet; long outer edges",
        [(25, 0), (300, 0), (300, 45), (285, 60), (270, 60), (262, 85), (228, 85),
         (220, 60), (85, 60), (68, 68), (60, 85), (60, 240), (15, 240), (0, 225),
         (0, 25)],
        None,
    ),
    "t_bracket": (
        "T bracket: wide crossbar on a stem with a chamfered foot and faceted junctions",
        [(-20, 0), (20, 0), (35, 15), (35, 205), (60, 230), (160, 230), (180, 250),
         (180, 300), (-180, 300), (-180, 250), (-160, 230), (-60, 230), (-35, 205),
         (-35, 15)],
        None,
    ),
    "z_bracket": (
        "Z bracket: two opposite flanges joined by a vertical web, chamfered tips",
        [(-5, -200), (150, -200), (150, -162), (138, -150), (50, -150), (25, -125),
         (25, 180), (5, 200), (-150, 200), (-150, 162), (-138, 150), (-50, 150),
         (-25, 125), (-25, -180)],
        None,
    ),
    "u_bracket": (
        "U channel bracket with outward lips on both arms and chamfered inner corners",
        [(-130, 0), (130, 0), (150, 20), (150, 215), (200, 215), (200, 260), (95, 260),
         (95, 75), (75, 55), (-75, 55), (-95, 75), (-95, 260), (-200, 260),
         (-200, 215), (-150, 215), (-150, 20)],
        None,
    ),
    "slotted_bracket": (
        "flat plate with an open bolt slot in one end, a square notch and a V notch cut into its long edges",
        [(-170, -80), (20, -80), (20, -35), (70, -35), (70, -80), (170, -80), (190, -60),
         (190, -20), (120, -20), (105, -5), (105, 5), (120, 20), (190, 20), (190, 60),
         (170, 80), (0, 80), (-20, 45), (-40, 80), (-170, 80), (-190, 60), (-190, -60)],
        None,
    ),
    "tabbed_bracket": (
        "plate with two side ears, a top boss and a bottom tongue; heavy insert shifts the centre of mass",
        [(-150, -90), (-25, -90), (-25, -135), (-10, -150), (10, -150), (25, -135),
         (25, -90), (150, -90), (150, -40), (205, -25), (205, 25), (150, 40), (150, 90),
         (90, 90), (80, 125), (30, 125), (20, 90), (-150, 90), (-150, 20), (-200, 10),
         (-200, -40), (-150, -50)],
        (30, 18),
    ),
    "angle_plate": (
        "angle plate: two legs joined by a concave gusset, with a side notch; cast corner makes it corner-heavy",
        [(20, 0), (300, 0), (320, 20), (320, 50), (230, 50), (140, 90), (90, 140),
         (50, 230), (50, 320), (20, 320), (0, 300), (0, 180), (25, 170), (25, 140),
         (0, 130), (0, 20)],
        (-22, -22),
    ),
    "long_strip": (
        "long narrow cranked strip with faceted narrow ends; its long edges lie outside the CoM friction cone",
        [(-180, -8), (-40, -8), (20, -36), (180, -36), (200, -30), (214, -20),
         (214, -8), (200, 2), (180, 8), (40, 8), (-20, 36), (-180, 36), (-200, 30),
         (-214, 20), (-214, 8), (-200, -2)],
        None,
    ),
    "forked_bracket": (
        "clevis: faceted eye end, a waisted body and two narrow tines around an open slot; heavy eye end",
        [(-160, -65), (-100, -65), (-70, -48), (20, -48), (50, -65), (185, -65),
         (210, -45), (210, -28), (200, -20), (95, -20), (80, -8), (80, 8), (95, 20),
         (200, 20), (210, 28), (210, 45), (185, 65), (-160, 65), (-195, 45), (-210, 15),
         (-210, -15), (-195, -45)],
        (-28, 4),
    ),
    "hook_bracket": (
        "J hook hanger: straight shank with a wide mounting tab, faceted bend and a short return arm",
        [(-15, 360), (-30, 345), (-30, 310), (0, 295), (0, 60), (13.4, 10), (50, -26.6),
         (100, -40), (150, -26.6), (186.6, 10), (200, 60), (200, 125), (188, 140),
         (162, 140), (150, 128), (150, 60), (135.4, 24.6), (100, 10), (64.6, 24.6),
         (50, 60), (50, 295), (80, 310), (80, 345), (65, 360)],
        None,
    ),
    "rectangle": (
        "plain 2:1 rectangle",
        [(-150, -75), (150, -75), (150, 75), (-150, 75)],
        None,
    ),
    "trapezoid": (
        "isosceles trapezoid with a long base and a short top",
        [(-170, 0), (170, 0), (90, 160), (-90, 160)],
        None,
    ),
    "l_shape": (
        "simple six-vertex L shape",
        [(0, 0), (300, 0), (300, 90), (100, 90), (100, 250), (0, 250)],
        None,
    ),
    "plug": (
        "electrical plug seen from above: body with rounded back, cable strain relief and two flat prongs",
        [(-205, -20), (-150, -32), (-150, -55), (-135, -72), (-110, -80), (50, -80),
         (70, -66), (70, -54), (180, -54), (190, -44), (190, -28), (70, -28), (70, 28),
         (190, 28), (190, 44), (180, 54), (70, 54), (70, 66), (50, 80), (-110, 80),
         (-135, 72), (-150, 55), (-150, 32), (-205, 20)],
        (22, 6),
    ),
}


def area_centroid(pts):
    a = cx = cy = 0.0
    n = len(pts)
    for i in range(n):
        x0, y0 = pts[i]
        x1, y1 = pts[(i + 1) % n]
        c = x0 * y1 - x1 * y0
        a += c
        cx += (x0 + x1) * c
        cy += (y0 + y1) * c
    a *= 0.5
    return a, (cx / (6 * a), cy / (6 * a))


def r_max(pts, c):
    return max(math.hypot(x - c[0], y - c[1]) for x, y in pts)


def seg_dist(p, q, r, s):
    def pt_seg(a, b, c):
        bx, by = c[0] - b[0], c[1] - b[1]
        t = ((a[0] - b[0]) * bx + (a[1] - b[1]) * by) / (bx * bx + by * by)
        t = max(0.0, min(1.0, t))
        return math.hypot(a[0] - b[0] - t * bx, a[1] - b[1] - t * by)

    return min(pt_seg(p, r, s), pt_seg(q, r, s), pt_seg(r, p, q), pt_seg(s, p, q))


def check(name, pts):
    n = len(pts)
    problems = []
    for i in range(n):
        a, b, c = pts[i - 1], pts[i], pts[(i + 1) % n]
        if math.hypot(b[0] - c[0], b[1] - c[1]) < 8:
            problems.append(f"short edge at {i}")
        cr = (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0])
        if abs(cr) < 1e-9:
            problems.append(f"collinear at {i}")
    # Distance between edges that are not neighbours (at least two edges apart).
    min_gap = float("inf")
    for i in range(n):
        for j in range(n):
            d = (j - i) % n
            if d < 2 or d > n - 2:
                continue
            g = seg_dist(pts[i], pts[(i + 1) % n], pts[j], pts[(j + 1) % n])
            if g < 1e-9:
                problems.append(f"edges {i} and {j} touch")
            if d >= 3 and d <= n - 3:
                min_gap = min(min_gap, g)
    return problems, min_gap


def main():
    out_dir = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "data")
    ok = True
    for name, (desc, pts, com_off) in SHAPES.items():
        area, c = area_centroid(pts)
        assert area > 0, f"{name}: design must be counter-clockwise"
        s = TARGET_R / r_max(pts, c)
        verts = [[round((x - c[0]) * s + CENTER[0]), round((y - c[1]) * s + CENTER[1])]
                 for x, y in pts]
        doc = {"name": name, "description": desc, "units": "px", "vertices": verts}
        if com_off is not None:
            doc["center_of_mass"] = [round(CENTER[0] + com_off[0] * s, 1),
                                     round(CENTER[1] + com_off[1] * s, 1)]
        problems, gap = check(name, [tuple(v) for v in verts])
        a2, c2 = area_centroid([tuple(v) for v in verts])
        print(f"{name:16s} n={len(verts):2d} R_max={r_max(verts, c2):6.1f} "
              f"area={a2:8.0f} min_gap={gap:6.1f} {' '.join(problems)}")
        ok &= not problems
        with open(os.path.join(out_dir, f"{name}.json"), "w") as f:
            # One vertex per line keeps the files readable and diffs small.
            body = ",\n    ".join(json.dumps(v) for v in verts)
            f.write("{\n")
            f.write(f'  "name": {json.dumps(name)},\n')
            f.write(f'  "description": {json.dumps(desc)},\n')
            f.write('  "units": "px",\n')
            f.write(f'  "vertices": [\n    {body}\n  ]')
            if "center_of_mass" in doc:
                f.write(f',\n  "center_of_mass": {json.dumps(doc["center_of_mass"])}')
            f.write("\n}\n")
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
