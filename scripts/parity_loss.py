#!/usr/bin/python3
"""Scores checkpoints of either trainer (rpf train, scripts/train_reference.py) on the SAME
batches with the official flow loss, so that training losses can be compared without the noise
of each run's own data, timestep and noise draws.

The batches come from train_reference.py's data pipeline with fixed seeds (data, t, eps); the
loss is the reference's (MSE over B x N x 3; anchor-fixed: x_t = x0 and target 0 on the anchor),
reported overall and per timestep bin. Prints one JSON object per checkpoint.

Usage: scripts/parity_loss.py --data D [--dataset cylinders] [--split train] [--batches 40]
           [--points 128] [--batch-size 8] [--seed 123] CKPT...
"""
import argparse
import json
import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import dit_reference as dr  # noqa: E402
import train_reference as tr  # noqa: E402

BINS = [0.0, 0.1, 0.3, 0.7, 0.9, 1.01]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("ckpts", nargs="+")
    ap.add_argument("--data", required=True)
    ap.add_argument("--dataset", default="cylinders")
    ap.add_argument("--split", default="train")
    ap.add_argument("--batches", type=int, default=40)
    ap.add_argument("--points", type=int, default=128)
    ap.add_argument("--batch-size", type=int, default=8)
    ap.add_argument("--seed", type=int, default=123)
    a = ap.parse_args()
    torch.set_num_threads(1)
    ds = tr.H5Dataset(os.path.join(a.data, a.dataset + ".hdf5"), a.dataset, a.split)
    rng = np.random.default_rng(a.seed)
    gen = torch.Generator().manual_seed(a.seed)
    batches = []
    for _ in range(a.batches):
        idx = rng.integers(0, len(ds), a.batch_size)
        parts = [ds.parts(int(i)) for i in idx]
        b = tr.collate([tr.make_sample(p, a.points, False, True, rng) for p in parts],
                       max(len(p) for p in parts))
        batches.append((b, tr.sample_t("u_shaped", a.batch_size, gen),
                        torch.randn(b["x0"].shape, generator=gen)))
    for path in a.ckpts:
        st, meta = dr.st_read(path)
        cfg = {k: v for k, v in json.loads(meta["config"]).items() if k != "out_dim"}
        model = tr.Model(cfg, json.loads(meta["encoder"])["hidden"])
        model.load_rpf_state(st, path)
        anchor_free = json.loads(meta.get("objective", "{}")).get("anchor_free", False)
        model.eval()
        losses, per_bin = [], [[] for _ in BINS[:-1]]
        with torch.no_grad():
            for b, t, eps in batches:
                x0 = b["x0"]
                tt = t.view(-1, 1, 1)
                x_t, v = (1 - tt) * x0 + tt * eps, eps - x0
                if not anchor_free:
                    m = b["anchor"]
                    x_t[m], v[m] = x0[m], 0.0
                per = ((model(x_t, t, b) - v) ** 2).mean(dim=(1, 2))
                losses.append(float(per.mean()))
                for j, tj in enumerate(t.tolist()):
                    k = next(i for i in range(len(BINS) - 1) if BINS[i] <= tj < BINS[i + 1])
                    per_bin[k].append(float(per[j]))
        print(json.dumps({"ckpt": path, "split": a.split, "loss": float(np.mean(losses)),
                          "loss_by_t": {f"{BINS[i]}-{BINS[i + 1]}": [float(np.mean(v)) if v else None, len(v)]
                                        for i, v in enumerate(per_bin)}}), flush=True)


if __name__ == "__main__":
    main()
