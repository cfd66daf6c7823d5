#!/usr/bin/python3
"""PyTorch reference training loop of Rectified Point Flow, for parity with `rpf train`.

Trains the official PointCloudDiT (scripts/dit_reference.py) with the point-wise MLP encoder of
rpf-cl on a dataset in the official HDF5 layout (read with h5py), as the official code trains:
  data     the official per-object pipeline written afresh in numpy (reference-model.md 9, 13.4):
           20 + floor((N - 20 P) A_i / A) points per part (remainder to the largest part),
           trimesh-style sample_surface_even (3x candidates, greedy cull at sqrt(A / 3n), top up),
           face normals, anchor = most points, centre, scale = max|x| * U(0.75, 1.25), a uniform
           random rotation of the object, per-part centring and rotation of the non-anchor
           parts (anchor-fixed: the anchor stays where it is), per-part shuffles;
  loss     x_t = (1 - t) x0 + t eps, target eps - x0, MSE mean over B x N x 3; anchor-fixed:
           x_t = x0 and target 0 on the anchor (modeling.py);
  t        u_shaped a = 4 (or logit_normal / uniform), clamped to [0.01, 1] (_sample_timesteps);
  optim    AdamW lr, betas (0.95, 0.999), eps 1e-8, weight decay 1e-6 on every parameter;
           MultiStepLR at 50/60/70/80/90 % of the steps, gamma 0.5 (as `rpf train` scales the
           official epoch milestones); clip_grad_norm_ 0.5.
Every --save-every steps it writes OUT/step-<S>.safetensors in rpf-cl's checkpoint layout (the
official tensor names, encoder.mlp.*, __metadata__ config/encoder/objective), so the same
`rpf sample` evaluates both implementations; OUT/log.jsonl has one line per --log-every steps
(step, loss, loss_ema, lr, grad_norm, wall_s, cpu_s), as rpf train's.

Run with Debian's /usr/bin/python3 (python3-torch, python3-h5py, python3-scipy). Example:
  scripts/train_reference.py --data D --dataset cylinders --out OUT --preset small \
      --num-points 256 --batch-size 8 --steps 1000 --lr 1e-3 --anchor-fixed --seed 0
"""

import argparse
import json
import math
import os
import sys
import time

import h5py
import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import dit_reference as dr  # noqa: E402

PRESETS = {  # model/flow/config.cpp
    "official": dict(in_dim=64, embed_dim=512, num_layers=6, num_heads=8),
    "small": dict(in_dim=32, embed_dim=128, num_layers=4, num_heads=2),
    "tiny": dict(in_dim=16, embed_dim=64, num_layers=2, num_heads=4),
}
MIN_POINTS_PER_PART = 20


# --------------------------------------------------------------------------------------------
# Data: the official layout and pipeline
# --------------------------------------------------------------------------------------------

class H5Dataset:
    def __init__(self, path, name, split):
        self.f = h5py.File(path, "r")
        self.keys = [k.decode() if isinstance(k, bytes) else str(k)
                     for k in self.f[f"data_split/{name}/{split}"][()]]
        self.cache = {}

    def __len__(self):
        return len(self.keys)

    def parts(self, i):
        """[(vertices (n, 3) float64, faces (m, 3) int64)] in sorted() order of the part names."""
        if i not in self.cache:
            g = self.f[self.keys[i]]
            self.cache[i] = [(np.asarray(g[p]["vertices"], dtype=np.float64),
                              np.asarray(g[p]["faces"], dtype=np.int64)) for p in sorted(g.keys())]
        return self.cache[i]


def face_areas(v, f):
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    cr = np.cross(b - a, c - a)
    return 0.5 * np.linalg.norm(cr, axis=1), cr


def sample_surface(v, f, areas, n, rng):
    face = rng.choice(len(f), size=n, p=areas / areas.sum())
    r1, r2 = rng.random(n), rng.random(n)
    flip = r1 + r2 > 1
    r1[flip], r2[flip] = 1 - r1[flip], 1 - r2[flip]
    a, b, c = v[f[face, 0]], v[f[face, 1]], v[f[face, 2]]
    return a + r1[:, None] * (b - a) + r2[:, None] * (c - a), face


def sample_surface_even(v, f, n, rng):
    """trimesh.sample.sample_surface_even: 3n candidates, cull those within sqrt(A / 3n) of an
    earlier kept one, take the first n, top up with plain samples. Returns points, normals."""
    areas, cr = face_areas(v, f)
    normals = cr / np.maximum(np.linalg.norm(cr, axis=1, keepdims=True), 1e-30)
    radius = math.sqrt(areas.sum() / (3 * n))
    cand, face = sample_surface(v, f, areas, 3 * n, rng)
    tree = cKDTree(cand)
    keep = np.ones(len(cand), dtype=bool)
    for i in range(len(cand)):
        if not keep[i]:
            continue
        for j in tree.query_ball_point(cand[i], radius):
            if j > i:
                keep[j] = False
    pts, fc = cand[keep][:n], face[keep][:n]
    if len(pts) < n:
        extra, ef = sample_surface(v, f, areas, n - len(pts), rng)
        pts, fc = np.concatenate([pts, extra]), np.concatenate([fc, ef])
    return pts, normals[fc]


def make_sample(parts, n_points, anchor_free, train, rng):
    P = len(parts)
    areas = np.array([face_areas(v, f)[0].sum() for v, f in parts])
    free = n_points - MIN_POINTS_PER_PART * P
    counts = MIN_POINTS_PER_PART + np.floor(free * areas / areas.sum()).astype(int)
    counts[int(np.argmax(areas))] += n_points - counts.sum()
    pts, nrm = zip(*[sample_surface_even(v, f, int(c), rng) for (v, f), c in zip(parts, counts)])
    anchor = int(np.argmax(counts))
    g = np.concatenate(pts)
    gn = np.concatenate(nrm)
    g = g - g.mean(axis=0)
    scale = np.abs(g).max() * (rng.uniform(0.75, 1.25) if train else 1.0)
    g = g / scale
    if train:
        G = Rotation.random(random_state=rng).as_matrix()
        g, gn = g @ G.T, gn @ G.T
    cond, cond_n, gt, gt_n, anc = [], [], [], [], []
    off = 0
    for p, c in enumerate(counts):
        sl = slice(off, off + c)
        x, xn = g[sl], gn[sl]
        is_anchor = p == anchor
        mu = np.zeros(3) if (is_anchor and not anchor_free) else x.mean(axis=0)
        Q = np.eye(3) if is_anchor else Rotation.random(random_state=rng).as_matrix()
        perm = rng.permutation(c)
        cond.append(((x - mu) @ Q.T)[perm])
        cond_n.append((xn @ Q.T)[perm])
        gt.append(x[perm])
        gt_n.append(xn[perm])
        anc.append(np.full(c, is_anchor))
        off += c
    return dict(pointclouds=np.concatenate(cond), normals=np.concatenate(cond_n),
                pointclouds_gt=np.concatenate(gt), anchor=np.concatenate(anc),
                points_per_part=counts, scale=scale)


def collate(samples, max_parts):
    B = len(samples)
    ppp = np.zeros((B, max_parts), dtype=np.int64)
    for i, s in enumerate(samples):
        ppp[i, :len(s["points_per_part"])] = s["points_per_part"]
    t = lambda k: torch.from_numpy(np.stack([s[k] for s in samples])).float()  # noqa: E731
    return dict(coords=t("pointclouds"), normals=t("normals"), x0=t("pointclouds_gt"),
                anchor=torch.from_numpy(np.stack([s["anchor"] for s in samples])),
                scales=torch.tensor([s["scale"] for s in samples], dtype=torch.float32),
                points_per_part=torch.from_numpy(ppp))


# --------------------------------------------------------------------------------------------
# Model: MLP encoder + PointCloudDiT with rpf-cl's tensor names
# --------------------------------------------------------------------------------------------

class MaskedPartDiTLayer(dr.DiTLayer):
    """dr.DiTLayer with the part-wise attention as one masked attention per object (the same
    function: attention within each part; faster than one call per part)."""

    def forward(self, h, t, segments, part_mask):
        x = self.self_prenorm(h, t)
        q, k, v = self._qkv(x, self.self_qkv_proj, self.self_q_norm, self.self_k_norm)
        q, k, v = (z.transpose(1, 2) for z in (q, k, v))
        s = torch.matmul(q, k.transpose(-1, -2)) * (q.shape[-1] ** -0.5)
        o = torch.matmul(torch.softmax(s.masked_fill(~part_mask, float("-inf")), dim=-1), v)
        h = h + self.self_out_proj(o.transpose(1, 2).reshape(h.shape))
        h = h + self._global_attention(self.global_prenorm(h, t))
        return h + self.ff(self.ff_norm(h))


class Model(nn.Module):
    def __init__(self, cfg, hidden):
        super().__init__()
        self.encoder = nn.Module()
        self.encoder.mlp = nn.Sequential(nn.Linear(6, hidden), nn.GELU(), nn.Linear(hidden, hidden),
                                         nn.GELU(), nn.Linear(hidden, cfg["in_dim"]))
        self.dit = dr.PointCloudDiT(**cfg)
        self.dit.transformer_layers = nn.ModuleList(
            [MaskedPartDiTLayer(cfg["embed_dim"], cfg["num_heads"]) for _ in range(cfg["num_layers"])])

    def forward(self, x_t, t, b):
        feat = self.encoder.mlp(torch.cat([b["coords"], b["normals"]], dim=-1))
        d = self.dit
        B, N, _ = x_t.shape
        h = d.encoding_manager(x_t, feat, b["coords"], b["normals"], b["scales"])
        w = d.anchor_part_emb.weight
        h = h + torch.where(b["anchor"][..., None], w[1], w[0])
        part_id = torch.zeros(B, N, dtype=torch.long)
        for i, row in enumerate(b["points_per_part"].tolist()):
            part_id[i] = torch.repeat_interleave(torch.arange(len(row)), torch.tensor(row))
        mask = (part_id[:, :, None] == part_id[:, None, :])[:, None]  # (B, 1, N, N)
        for layer in d.transformer_layers:
            h = layer(h, t, None, mask)
        return d.final_mlp(h)

    def load_rpf_state(self, st, path):
        """Loads rpf_state()'s names (e.g. a step-<S>.safetensors of either trainer)."""
        sd = {("" if k.startswith("encoder.") else "dit.") + k: torch.from_numpy(np.array(v))
              for k, v in st.items()}
        mine = self.state_dict()
        bad = sorted(set(mine) ^ set(sd)) + [k for k in sd if k in mine and sd[k].shape != mine[k].shape]
        if bad:
            sys.exit(f"{path}: does not match the model ({len(bad)} names or shapes differ, e.g. {bad[0]})")
        self.load_state_dict(sd)

    def rpf_state(self):
        """name -> tensor in rpf-cl's checkpoint names."""
        out = {f"encoder.mlp.{k}": v for k, v in self.encoder.mlp.state_dict().items()}
        out.update(self.dit.state_dict())
        return out


def sample_t(kind, B, gen):
    if kind == "u_shaped":
        a = 4.0
        u = torch.rand(B, generator=gen) * 2 - 1
        t = (torch.asinh(u * math.sinh(a)) / a + 1) / 2
    elif kind == "logit_normal":
        t = torch.sigmoid(torch.randn(B, generator=gen))
    else:
        t = torch.rand(B, generator=gen)
    return t.clamp(0.01, 1.0)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--dataset", default="cylinders")
    ap.add_argument("--out", required=True)
    ap.add_argument("--preset", default="small", choices=sorted(PRESETS))
    ap.add_argument("--encoder-hidden", type=int, default=64)
    ap.add_argument("--num-points", type=int, default=256)
    ap.add_argument("--batch-size", type=int, default=8)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--lr", type=float, default=1e-4)
    ap.add_argument("--clip", type=float, default=0.5)
    ap.add_argument("--t-sampling", default="u_shaped", choices=("u_shaped", "logit_normal", "uniform"))
    ap.add_argument("--anchor-fixed", action="store_true")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--save-every", type=int, default=250)
    ap.add_argument("--log-every", type=int, default=10)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--init", help="start from these weights (a checkpoint in rpf-cl's layout), "
                    "as rpf train --init")
    ap.add_argument("--milestones", help="LR milestones in steps, comma-separated "
                    "(default 50,60,70,80,90 %% of --steps), as rpf train --milestones")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)
    rng = np.random.default_rng(a.seed)
    gen = torch.Generator().manual_seed(a.seed + 1)
    os.makedirs(a.out, exist_ok=True)
    cfg = PRESETS[a.preset]
    model = Model(cfg, a.encoder_hidden)
    if a.init:
        model.load_rpf_state(dr.st_read(a.init)[0], a.init)
    ds = H5Dataset(os.path.join(a.data, a.dataset + ".hdf5"), a.dataset, "train")
    opt = torch.optim.AdamW(model.parameters(), lr=a.lr, betas=(0.95, 0.999), eps=1e-8,
                            weight_decay=1e-6)
    milestones = ([int(m) for m in a.milestones.split(",")] if a.milestones else
                  [int(f * a.steps) for f in (0.5, 0.6, 0.7, 0.8, 0.9)])
    sched = torch.optim.lr_scheduler.MultiStepLR(opt, milestones=milestones, gamma=0.5)
    meta = {"config": json.dumps({**cfg, "out_dim": 3}),
            "encoder": json.dumps({"kind": "mlp", "out_dim": cfg["in_dim"], "hidden": a.encoder_hidden}),
            "objective": json.dumps({"anchor_free": not a.anchor_fixed}), "format": "pt",
            "train_state": json.dumps({"step": 0, "num_points": a.num_points, "preset": a.preset,
                                       "trainer": "scripts/train_reference.py"})}
    log = open(os.path.join(a.out, "log.jsonl"), "w")
    print(f"reference: {sum(p.numel() for p in model.parameters())} parameters, {len(ds)} training "
          f"objects, batch {a.batch_size}, {a.num_points} points, "
          f"{'anchor-fixed' if a.anchor_fixed else 'anchor-free'}", file=sys.stderr)
    order = rng.permutation(len(ds))
    pos, epoch = 0, 0
    t0, c0 = time.time(), time.process_time()
    loss_ema = None
    for step in range(a.steps):
        if pos + a.batch_size > len(order):  # drop_last, reshuffle each epoch
            order, pos, epoch = rng.permutation(len(ds)), 0, epoch + 1
        idx = order[pos:pos + a.batch_size]
        pos += a.batch_size
        b = collate([make_sample(ds.parts(int(i)), a.num_points, not a.anchor_fixed, True, rng)
                     for i in idx], max(len(ds.parts(int(i))) for i in idx))
        x0 = b["x0"]
        B = x0.shape[0]
        t = sample_t(a.t_sampling, B, gen)
        eps = torch.randn(x0.shape, generator=gen)
        tt = t.view(-1, 1, 1)
        x_t = (1 - tt) * x0 + tt * eps
        v = eps - x0
        if a.anchor_fixed:
            m = b["anchor"]
            x_t[m] = x0[m]
            v[m] = 0.0
        pred = model(x_t, t, b)
        loss = F.mse_loss(pred, v)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        gnorm = float(torch.nn.utils.clip_grad_norm_(model.parameters(), a.clip))
        lr = opt.param_groups[0]["lr"]
        opt.step()
        sched.step()
        lv = float(loss)
        loss_ema = lv if loss_ema is None else 0.95 * loss_ema + 0.05 * lv
        done = step + 1
        if done % a.log_every == 0 or done == a.steps:
            log.write(json.dumps({"step": done, "epoch": epoch, "loss": lv, "loss_ema": loss_ema,
                                  "lr": lr, "grad_norm": gnorm, "wall_s": time.time() - t0,
                                  "cpu_s": time.process_time() - c0}) + "\n")
            log.flush()
            print(f"\rreference step {done}/{a.steps} loss {loss_ema:.4f} lr {lr:.2g} "
                  f"{done / (time.time() - t0):.2f} step/s", end="", file=sys.stderr)
        if (a.save_every and done % a.save_every == 0) or done == a.steps:
            ts = json.loads(meta["train_state"])
            ts["step"] = done
            meta["train_state"] = json.dumps(ts)
            dr.st_write(os.path.join(a.out, f"step-{done:07d}.safetensors"),
                        {k: v.detach().float() for k, v in model.rpf_state().items()}, meta)
    print(file=sys.stderr)


if __name__ == "__main__":
    main()
