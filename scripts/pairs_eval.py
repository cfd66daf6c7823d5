#!/usr/bin/python3
"""Registration on the unposed scan pairs of `rpf data gen pairs` (<root>/<name>_scans/): the
classical baseline (Open3D: voxel downsampling, FPFH features, RANSAC on feature matches,
point-to-plane ICP), our model through the path a user takes (`rpf register`, or `rpf assemble`
on the two scan files), and the paper's metrics for every method on the same pairs in one run.

Metrics (one value per pair; every length in OBJECT UNITS: the mesh's bounding-box diagonal is
1, so 0.01 is 1 % of the object's diagonal, about 2 mm on a 20 cm object):
  RE  geodesic angle between the predicted and the true rotation, degrees
  TE  displacement of the source scan's centroid between the predicted and the true pose
      (the corrected official TE, reference-model 12.7 Q4)
  recall@5deg, @10deg: share of pairs with RE <= 5 / 10 degrees; recall@0.01, @0.05: share with
  TE <= 0.01 / 0.05 (the official "1 cm" / "5 cm" thresholds taken as object units).
A method that fails on a pair (no output) counts as a miss with RE 180 and TE 1.

  pairs_eval.py tune  --scans DIR [--limit N]          grid search of the baseline on TRAIN pairs
  pairs_eval.py eval  --scans DIR [--params JSON] [--ours register|assemble|none] [--rpf BIN]
                      [--ckpt FILE] [--generations K] [--steps S] [--predictions FILE ...]
                      [--refine off|on|both] [--no-baseline] [--limit N] [--out FILE]
For our model two rows: its pose as the command returns it, and "+o3d_icp": each of its K
hypotheses refined by the baseline's own point-to-plane ICP (same parameters), the one with the
highest ICP fitness kept, so that the two methods differ only in how they find the initial pose;
with --refine on|both also "rpf_register_refine": `rpf register --refine` (our own ICP, the
user's path).
Run with Debian's /usr/bin/python3 (python3-open3d, python3-numpy, python3-scipy).
"""
import argparse
import itertools
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np
import open3d as o3d

REG = o3d.pipelines.registration

# The baseline's knobs; `tune` chooses them on training pairs (defaults = its choice, see
# model/README.md). Lengths in object units.
DEFAULT_PARAMS = {
    "voxel": 0.02,            # downsampling voxel
    "normal_radius": 2.0,     # x voxel, normals re-estimated on the downsampled cloud
    "fpfh_radius": 5.0,       # x voxel
    "ransac_distance": 1.5,   # x voxel, inlier distance of RANSAC
    "ransac_iterations": 1000000,
    "ransac_confidence": 0.999,
    "mutual_filter": True,
    "icp_distance": 1.0,      # x voxel, correspondence distance of the point-to-plane ICP
    "icp_kernel": "tukey",    # none | tukey (robust loss with k = icp distance)
    "icp_iterations": 60,
}


def load_index(scans):
    with open(os.path.join(scans, "index.json")) as f:
        return json.load(f)["pairs"]


def read_cloud(path):
    pc = o3d.io.read_point_cloud(path)
    if len(pc.points) == 0:
        raise SystemExit(f"{path}: no points")
    return pc


def gt_pose(p):
    return np.array(p["R"], float).reshape(3, 3), np.array(p["t"], float)


def errors(R, t, p, src_centroid):
    """RE (degrees) and TE (centroid displacement, object units) of pose (R, t) on pair p."""
    Rg, tg = gt_pose(p)
    c = np.clip((np.trace(R @ Rg.T) - 1) / 2, -1, 1)
    re = float(np.degrees(np.arccos(c)))
    te = float(np.linalg.norm((R @ src_centroid + t) - (Rg @ src_centroid + tg)))
    return re, te


def baseline(src, tgt, prm, seed):
    """Open3D FPFH + RANSAC + point-to-plane ICP; returns (R, t) with y = R x + t."""
    o3d.utility.random.seed(seed)
    v = prm["voxel"]

    def prep(pc):
        d = pc.voxel_down_sample(v)
        d.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=prm["normal_radius"] * v, max_nn=30))
        d.orient_normals_towards_camera_location(np.zeros(3))  # the sensor sits at the origin
        f = REG.compute_fpfh_feature(d, o3d.geometry.KDTreeSearchParamHybrid(radius=prm["fpfh_radius"] * v, max_nn=100))
        return d, f

    s, sf = prep(src)
    t, tf = prep(tgt)
    dist = prm["ransac_distance"] * v
    res = REG.registration_ransac_based_on_feature_matching(
        s, t, sf, tf, prm["mutual_filter"], dist, REG.TransformationEstimationPointToPoint(False), 3,
        [REG.CorrespondenceCheckerBasedOnEdgeLength(0.9), REG.CorrespondenceCheckerBasedOnDistance(dist)],
        REG.RANSACConvergenceCriteria(prm["ransac_iterations"], prm["ransac_confidence"]))
    icp_d = prm["icp_distance"] * v
    est = REG.TransformationEstimationPointToPlane(REG.TukeyLoss(k=icp_d)) if prm["icp_kernel"] == "tukey" \
        else REG.TransformationEstimationPointToPlane()
    ref = REG.registration_icp(s, t, icp_d, res.transformation, est,
                               REG.ICPConvergenceCriteria(max_iteration=prm["icp_iterations"]))
    T = ref.transformation
    return T[:3, :3].copy(), T[:3, 3].copy()


def ours(kind, rpf, ckpt, tgt_path, src_path, seed, generations=1, steps=None, refine=False):
    """Our model through the user's path: a list of hypotheses (R, t), best first, each moving
    the source onto the target's frame (y = R x + t); None if the command failed."""
    with tempfile.TemporaryDirectory() as d:
        if kind == "register":
            cmd = [rpf, "register", src_path, tgt_path, "--out", d, "--seed", str(seed), "--no-preview"]
            if refine:
                cmd.append("--refine")
        else:  # assemble: the target first, so that it is the anchor (equal point counts)
            cmd = [rpf, "assemble", tgt_path, src_path, "--out", d, "--seed", str(seed)]
        cmd += ["--generations", str(generations)]
        if steps:
            cmd += ["--steps", str(steps)]
        if ckpt:
            cmd += ["--ckpt", ckpt]
        r = subprocess.run(cmd, capture_output=True, text=True)
        if r.returncode != 0:
            sys.stderr.write(f"{' '.join(cmd)} failed:\n{r.stderr}\n")
            return None
        if kind == "register":
            j = json.load(open(os.path.join(d, "registration.json")))
            Ts = [np.array(h["T_target_source"], float) for h in j["hypotheses"]]
            return [(T[:3, :3], T[:3, 3]) for T in Ts]
        j = json.load(open(os.path.join(d, "poses.json")))
    out = []
    for h in j["hypotheses"]:
        T = [np.array(p["transform"], float) for p in h["parts"]]  # x_assembled = R x_file + t
        Trel = np.linalg.inv(T[0]) @ T[1]
        out.append((Trel[:3, :3], Trel[:3, 3]))
    return out


def refine(src, tgt, R, t, prm):
    """The baseline's final stage from another start: point-to-plane ICP on the downsampled
    scans; returns (R, t, fitness)."""
    v = prm["voxel"]

    def prep(pc):
        d = pc.voxel_down_sample(v)
        d.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=prm["normal_radius"] * v, max_nn=30))
        d.orient_normals_towards_camera_location(np.zeros(3))
        return d

    s, tg = prep(src), prep(tgt)
    T0 = np.eye(4)
    T0[:3, :3], T0[:3, 3] = R, t
    icp_d = prm["icp_distance"] * v
    est = REG.TransformationEstimationPointToPlane(REG.TukeyLoss(k=icp_d)) if prm["icp_kernel"] == "tukey" \
        else REG.TransformationEstimationPointToPlane()
    ref = REG.registration_icp(s, tg, icp_d, T0, est, REG.ICPConvergenceCriteria(max_iteration=prm["icp_iterations"]))
    T = ref.transformation
    return T[:3, :3].copy(), T[:3, 3].copy(), ref.fitness


def summarize(rows):
    re = np.array([r[0] for r in rows])
    te = np.array([r[1] for r in rows])
    return {"pairs": len(rows), "recall_5deg": float(np.mean(re <= 5)), "recall_10deg": float(np.mean(re <= 10)),
            "recall_te_0.01": float(np.mean(te <= 0.01)), "recall_te_0.05": float(np.mean(te <= 0.05)),
            "re_median": float(np.median(re)), "re_mean": float(np.mean(re)),
            "te_median": float(np.median(te)), "te_mean": float(np.mean(te))}


def select(pairs, split, limit):
    ps = [p for p in pairs if p["split"] == split]
    if limit:
        # spread over meshes: take pairs round-robin by mesh
        by = {}
        for p in ps:
            by.setdefault(p["mesh"], []).append(p)
        out = []
        for i in itertools.count():
            row = [v[i] for v in by.values() if i < len(v)]
            if not row:
                break
            out += row
        ps = out[:limit]
    if not ps:
        raise SystemExit(f"no {split} pairs")
    return ps


def run_baseline(scans, ps, prm):
    rows, secs = [], 0.0
    for i, p in enumerate(ps):
        src = read_cloud(os.path.join(scans, p["source"]))
        tgt = read_cloud(os.path.join(scans, p["target"]))
        t0 = time.time()
        R, t = baseline(src, tgt, prm, seed=i)
        secs += time.time() - t0
        rows.append(errors(R, t, p, np.asarray(src.points).mean(0)))
    return rows, secs


def cmd_tune(a):
    """Coordinate search on training pairs, by recall at 5 degrees (ties: median RE): first the
    voxel size and the FPFH radius (RANSAC 1e5 iterations), then the ICP kernel and distance,
    then the RANSAC budget (1e6 iterations at confidence 0.999, 4e6 at 0.9999)."""
    pairs = select(load_index(a.scans), "train", a.limit)
    tried = []

    def trial(prm):
        rows, secs = run_baseline(a.scans, pairs, prm)
        s = summarize(rows)
        s["params"], s["seconds_per_pair"] = prm, secs / len(rows)
        tried.append(s)
        print(json.dumps({k: prm[k] for k in ("voxel", "fpfh_radius", "icp_kernel", "icp_distance", "ransac_iterations",
                                              "ransac_confidence")} |
                         {"recall_5deg": s["recall_5deg"], "re_median": round(s["re_median"], 2),
                          "s_per_pair": round(s["seconds_per_pair"], 3)}), flush=True)
        return s

    def better(x, y):
        return (x["recall_5deg"], -x["re_median"]) > (y["recall_5deg"], -y["re_median"])

    best = None
    for v, f in itertools.product([0.01, 0.015, 0.02, 0.03], [3.0, 5.0]):
        s = trial(dict(DEFAULT_PARAMS, voxel=v, fpfh_radius=f, ransac_iterations=a.iterations))
        best = s if best is None or better(s, best) else best
    for kernel, d in itertools.product(["none", "tukey"], [1.0, 2.0]):
        prm = dict(best["params"], icp_kernel=kernel, icp_distance=d)
        if prm == best["params"]:
            continue
        s = trial(prm)
        best = s if better(s, best) else best
    for mult, conf in [(10, 0.999), (40, 0.9999)]:  # a larger RANSAC budget for the chosen setting
        s = trial(dict(best["params"], ransac_iterations=mult * a.iterations, ransac_confidence=conf))
        best = s if better(s, best) else best
    out = {"chosen_on": f"{len(pairs)} train pairs (round-robin over the training meshes)",
           "summary": {k: v for k, v in best.items() if k != "params"}, "params": best["params"],
           "tried": [{k: v for k, v in t.items()} for t in tried]}
    print(json.dumps({"params": best["params"], "recall_5deg": best["recall_5deg"]}, indent=1))
    if a.out:
        with open(a.out, "w") as f:
            json.dump(out, f, indent=1)


def cmd_eval(a):
    ps = select(load_index(a.scans), a.split, a.limit)
    prm = dict(DEFAULT_PARAMS)
    if a.params:
        prm.update(json.load(open(a.params))["params"])
    report = {"split": a.split, "pairs": len(ps), "units": "object bounding-box diagonal = 1", "methods": {}}
    rows, secs = run_baseline(a.scans, ps, prm) if a.baseline else ([(180.0, 1.0)], 1.0)
    report["methods"]["fpfh_ransac_icp"] = summarize(rows) | {"seconds_per_pair": secs / len(ps), "params": prm}
    if not a.baseline:
        del report["methods"]["fpfh_ransac_icp"]
    modes = {"off": [False], "on": [True], "both": [False, True]}[a.refine] if a.ours == "register" else [False]
    for with_refine in modes if a.ours != "none" else []:
        raw, refined, t0 = [], [], time.time()
        for i, p in enumerate(ps):
            tp, sp = os.path.join(a.scans, p["target"]), os.path.join(a.scans, p["source"])
            hyps = ours(a.ours, a.rpf, a.ckpt, tp, sp, seed=i, generations=a.generations, steps=a.steps,
                        refine=with_refine)
            if not hyps:
                raw.append((180.0, 1.0))
                refined.append((180.0, 1.0))
                continue
            src, tgt = read_cloud(sp), read_cloud(tp)
            c = np.asarray(src.points).mean(0)
            raw.append(errors(hyps[0][0], hyps[0][1], p, c))
            if with_refine:
                continue
            # every hypothesis refined by the baseline's ICP; the one with the highest ICP
            # fitness (share of source points matched) wins: no ground truth involved
            best = max((refine(src, tgt, R, t, prm) for R, t in hyps), key=lambda r: r[2])
            refined.append(errors(best[0], best[1], p, c))
        secs = (time.time() - t0) / len(ps)
        name = f"rpf_{a.ours}" + ("_refine" if with_refine else "") + (f"_k{a.generations}" if a.generations > 1 else "")
        report["methods"][name] = summarize(raw) | {"seconds_per_pair": secs, "ckpt": a.ckpt or "(default)"}
        if not with_refine:
            report["methods"][name + "+o3d_icp"] = summarize(refined) | {"ckpt": a.ckpt or "(default)"}
    for path in a.predictions or []:
        pred = {q["key"]: q for q in json.load(open(path))["pairs"]}
        rows = []
        for p in ps:
            q = pred.get(p["key"])
            if q is None:
                rows.append((180.0, 1.0))
                continue
            src = np.asarray(read_cloud(os.path.join(a.scans, p["source"])).points)
            rows.append(errors(np.array(q["R"], float).reshape(3, 3), np.array(q["t"], float), p, src.mean(0)))
        report["methods"][os.path.basename(path)] = summarize(rows)
    print(f"{'method':<28} {'pairs':>5} {'RR@5deg':>8} {'RR@10deg':>8} {'RR@.01':>7} {'RR@.05':>7} {'RE med':>7} {'TE med':>7}")
    for name, s in report["methods"].items():
        print(f"{name:<28} {s['pairs']:>5} {s['recall_5deg']:>8.3f} {s['recall_10deg']:>8.3f} {s['recall_te_0.01']:>7.3f} "
              f"{s['recall_te_0.05']:>7.3f} {s['re_median']:>7.2f} {s['te_median']:>7.4f}")
    if a.out:
        with open(a.out, "w") as f:
            json.dump(report, f, indent=1)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    t = sub.add_parser("tune")
    t.add_argument("--scans", required=True)
    t.add_argument("--limit", type=int, default=40)
    t.add_argument("--iterations", type=int, default=100000, help="RANSAC iterations of the grid (then x10, x40)")
    t.add_argument("--out")
    e = sub.add_parser("eval")
    e.add_argument("--scans", required=True)
    e.add_argument("--split", default="val")
    e.add_argument("--params")
    e.add_argument("--ours", choices=["register", "assemble", "none"], default="none")
    e.add_argument("--rpf", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "build", "rpf"))
    e.add_argument("--ckpt")
    e.add_argument("--generations", type=int, default=1, help="hypotheses of our model (ranked; refined by ICP, best fitness kept)")
    e.add_argument("--steps", type=int, help="ODE steps of our model (default: the command's)")
    e.add_argument("--refine", choices=["off", "on", "both"], default="off",
                   help="register: our pose as returned (off), with rpf register --refine (on), or both rows")
    e.add_argument("--no-baseline", dest="baseline", action="store_false",
                   help="skip the classical baseline (learning curves of our model only)")
    e.add_argument("--predictions", nargs="*")
    e.add_argument("--limit", type=int, default=0)
    e.add_argument("--out")
    a = ap.parse_args()
    (cmd_tune if a.cmd == "tune" else cmd_eval)(a)


if __name__ == "__main__":
    main()
