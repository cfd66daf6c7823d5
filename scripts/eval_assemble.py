#!/usr/bin/python3
"""Accuracy of a model as a user meets it: `rpf assemble` on part files that each arrive under
their own random rigid motion, scored against the truth.

For each of the first --limit objects of a dataset's val split (official HDF5 layout, parts in
their assembled pose), every part is written as a PLY mesh after an independent uniform random
rotation and a translation of up to --shift object diagonals (with --anchor-in-place the anchor,
the part with the largest area, keeps its assembled pose: the protocol of an anchor-fixed
model, which takes the anchor's placement as given). `rpf assemble` then poses the files and its
poses.json (x_assembled = R x_file + t) is applied to 5,000 points sampled on the true parts
(area-proportional, carried through the same motions). Scores, in the dataset's file units:
  part accuracy   the one free global motion of the result removed by aligning the predicted
                  anchor onto the true anchor (Kabsch on the known correspondences, as the
                  official evaluator aligns the anchor), then a part is right when its Chamfer
                  distance to its true part (squared, both directions summed, as pytorch3d) is
                  below 0.01, parts matched by the Hungarian method on that binary cost (official
                  PA); also with the global motion fitted on all points (--report both);
  object Chamfer  the same Chamfer between the aligned prediction and the truth, whole object.
Prints one JSON object (means, and per object with --per-object). Needs rpf built; Debian's
/usr/bin/python3 with numpy, scipy, h5py.
Example: scripts/eval_assemble.py --rpf build/rpf --ckpt model/weights/cylinders-small.safetensors \
  --data DATA --dataset cylinders_random --limit 100
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile

import h5py
import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

PA_THRESHOLD = 0.01


def read_object(f, key):
    g = f[key]
    return [(np.asarray(g[p]["vertices"], dtype=np.float64), np.asarray(g[p]["faces"], dtype=np.int64))
            for p in sorted(g.keys())]


def areas(v, f):
    return 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)


def sample(v, f, n, rng):
    a = areas(v, f)
    face = rng.choice(len(f), size=n, p=a / a.sum())
    r1, r2 = rng.random(n), rng.random(n)
    flip = r1 + r2 > 1
    r1[flip], r2[flip] = 1 - r1[flip], 1 - r2[flip]
    p0, p1, p2 = v[f[face, 0]], v[f[face, 1]], v[f[face, 2]]
    return p0 + r1[:, None] * (p1 - p0) + r2[:, None] * (p2 - p0)


def write_ply(path, v, f):
    with open(path, "w") as out:
        out.write(f"ply\nformat ascii 1.0\nelement vertex {len(v)}\nproperty float x\nproperty float y\n"
                  f"property float z\nelement face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n")
        for p in v:
            out.write(f"{p[0]:.9g} {p[1]:.9g} {p[2]:.9g}\n")
        for t in f:
            out.write(f"3 {t[0]} {t[1]} {t[2]}\n")


def kabsch(src, dst):
    """R, t minimising |src R^T + t - dst| (row vectors), proper rotation."""
    ms, md = src.mean(0), dst.mean(0)
    H = (src - ms).T @ (dst - md)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    R = Vt.T @ np.diag([1, 1, d]) @ U.T
    return R, md - ms @ R.T


def chamfer(a, b):
    da, _ = cKDTree(b).query(a)
    db, _ = cKDTree(a).query(b)
    return float(np.mean(da ** 2) + np.mean(db ** 2))


def part_accuracy(pred, true):
    P = len(true)
    cd = np.array([[chamfer(pred[j], true[i]) for j in range(P)] for i in range(P)])
    rows, cols = linear_sum_assignment((cd >= PA_THRESHOLD).astype(float) + 1e-6 * cd)
    return float(np.mean(cd[rows, cols] < PA_THRESHOLD)), cd


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rpf", default="build/rpf")
    ap.add_argument("--ckpt", default="")
    ap.add_argument("--data", required=True)
    ap.add_argument("--dataset", required=True)
    ap.add_argument("--split", default="val")
    ap.add_argument("--limit", type=int, default=100)
    ap.add_argument("--shift", type=float, default=1.0, help="translation range, object diagonals")
    ap.add_argument("--anchor-in-place", action="store_true")
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--points", type=int, default=5000)
    ap.add_argument("--per-object", action="store_true")
    ap.add_argument("--keep", default="", help="keep the part files and results in this folder")
    a = ap.parse_args()
    rng = np.random.default_rng(a.seed)
    f = h5py.File(os.path.join(a.data, a.dataset + ".hdf5"), "r")
    keys = [k.decode() if isinstance(k, bytes) else str(k) for k in f[f"data_split/{a.dataset}/{a.split}"][()]]
    keys = keys[: a.limit]
    work = a.keep or tempfile.mkdtemp(prefix="rpf-eval-assemble-")
    rows = []
    for oi, key in enumerate(keys):
        parts = read_object(f, key)
        P = len(parts)
        part_area = np.array([areas(v, fc).sum() for v, fc in parts])
        anchor = int(np.argmax(part_area))
        allv = np.concatenate([v for v, _ in parts])
        diag = float(np.linalg.norm(allv.max(0) - allv.min(0)))
        counts = np.maximum(1, np.round(a.points * part_area / part_area.sum()).astype(int))
        truth = [sample(v, fc, int(c), rng) for (v, fc), c in zip(parts, counts)]
        odir = os.path.join(work, f"obj{oi:04d}")
        os.makedirs(odir, exist_ok=True)
        files, motions = [], []
        for p, (v, fc) in enumerate(parts):
            if a.anchor_in_place and p == anchor:
                M, m = np.eye(3), np.zeros(3)
            else:
                M = Rotation.random(random_state=rng).as_matrix()
                m = rng.uniform(-1, 1, 3) * a.shift * diag
            path = os.path.join(odir, f"part_{p:03d}.ply")
            write_ply(path, v @ M.T + m, fc)
            files.append(path)
            motions.append((M, m))
        out = os.path.join(odir, "out")
        cmd = [a.rpf, "assemble", *files, "--out", out, "--steps", str(a.steps), "--seed", str(a.seed + oi)]
        if a.ckpt:
            cmd += ["--ckpt", a.ckpt]
        r = subprocess.run(cmd, capture_output=True, text=True)
        if r.returncode != 0:
            sys.exit(f"{key}: rpf assemble failed: {r.stderr.strip()}")
        poses = json.load(open(os.path.join(out, "poses.json")))["hypotheses"][0]["parts"]
        pred = []
        for p in range(P):
            T = np.array(poses[p]["transform"])
            M, m = motions[p]
            y = truth[p] @ M.T + m  # the sampled points as they sit in the moved file
            pred.append(y @ T[:3, :3].T + T[:3, 3])
        res = {"key": key, "parts": P}
        for mode in ("anchor", "all"):
            if mode == "anchor":
                R, t = kabsch(pred[anchor], truth[anchor])
            else:
                R, t = kabsch(np.concatenate(pred), np.concatenate(truth))
            aligned = [x @ R.T + t for x in pred]
            pa, _ = part_accuracy(aligned, truth)
            res[f"part_accuracy_{mode}_aligned"] = pa
            res[f"object_chamfer_{mode}_aligned"] = chamfer(np.concatenate(aligned), np.concatenate(truth))
        # without removing any motion: only meaningful when the anchor arrived in place
        pa_raw, _ = part_accuracy(pred, truth)
        res["part_accuracy_unaligned"] = pa_raw
        rows.append(res)
        print(f"\r{oi + 1}/{len(keys)} PA(anchor-aligned) so far "
              f"{np.mean([r['part_accuracy_anchor_aligned'] for r in rows]):.3f}", end="", file=sys.stderr)
    print(file=sys.stderr)
    summary = {"dataset": a.dataset, "objects": len(rows), "ckpt": a.ckpt or "(default)",
               "anchor_in_place": a.anchor_in_place, "steps": a.steps, "shift_diagonals": a.shift}
    for k in rows[0]:
        if k not in ("key", "parts"):
            vals = np.array([r[k] for r in rows])
            summary[k] = float(vals.mean())
            if "chamfer" in k:
                summary[k.replace("object_chamfer", "median_object_chamfer")] = float(np.median(vals))
    if a.per_object:
        summary["per_object"] = rows
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
