#!/usr/bin/python3
"""Writes the synthetic point-cloud dataset of the committed test fixtures
(tests/data/rpf-mini/scans): two objects in the official PLY-folder layout, each a sphere
sampled with its outward unit normals and cut into two parts by a plane, as ASCII PLY with
x y z nx ny nz and no faces (the layout of the official ModelNet pairs, whose licence does not
let us commit them). Deterministic: run it again and the files are byte-identical.

usage: scripts/make_test_scans.py [OUT_ROOT]   (default: tests/data/rpf-mini)
"""
import os
import sys

import numpy as np

OBJECTS = [  # (category, object, radius, centre, cut normal, points per object, seed)
    ("sphere", "0", 0.5, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 400, 1),
    ("sphere", "1", 0.8, (0.1, -0.2, 0.3), (1.0, 1.0, 0.0), 300, 2),
]


def f32(v):
    return "%.6g" % v


def write_part(path, pts, nrm):
    lines = ["ply", "format ascii 1.0", f"element vertex {len(pts)}"]
    lines += [f"property float {c}" for c in ("x", "y", "z", "nx", "ny", "nz")]
    lines.append("end_header")
    for p, n in zip(pts, nrm):
        lines.append(" ".join(f32(v) for v in (*p, *n)))
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n")


def main():
    root = sys.argv[1] if len(sys.argv) > 1 else "tests/data/rpf-mini"
    keys = []
    for cat, obj, radius, centre, cut, n, seed in OBJECTS:
        rng = np.random.default_rng(seed)
        d = rng.normal(size=(n, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        pts = np.asarray(centre) + radius * d
        cut = np.asarray(cut) / np.linalg.norm(cut)
        side = d @ cut > 0
        key = f"scans/{cat}/{obj}/fracture_0"
        folder = os.path.join(root, "scans", key)
        os.makedirs(folder, exist_ok=True)
        for i, mask in enumerate((side, ~side)):
            write_part(os.path.join(folder, f"part_{i:03d}.ply"), pts[mask], d[mask])
        keys.append(key)
    os.makedirs(os.path.join(root, "scans", "data_split"), exist_ok=True)
    with open(os.path.join(root, "scans", "data_split", "val.txt"), "w") as f:
        f.write("\n".join(keys) + "\n")


if __name__ == "__main__":
    main()
