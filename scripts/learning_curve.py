#!/usr/bin/python3
"""Validation curves of training runs through `rpf sample`: every RUN/step-<S>.safetensors
(written by `rpf train --save-every` or scripts/train_reference.py --save-every) is sampled on
the same validation objects with the same noise, and the training loss is read from RUN/log.jsonl.
Prints one JSON object per run and step, then a markdown table (step, loss EMA, PA, object CD,
RE per run; with several runs whose names end in -s<seed>, also their mean per group).

  scripts/learning_curve.py --rpf build/rpf --data D --dataset cylinders --limit 64 RUN...
"""

import argparse
import glob
import json
import os
import re
import subprocess
import sys
from collections import defaultdict


def loss_at(run, step):
    """The logged loss EMA at `step` (the last line at or before it)."""
    best = None
    try:
        for line in open(os.path.join(run, "log.jsonl")):
            j = json.loads(line)
            if "loss_ema" in j and j["step"] <= step:
                best = j
    except OSError:
        return None
    return best


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--rpf", default="build/rpf")
    ap.add_argument("--data", required=True)
    ap.add_argument("--dataset", default="cylinders")
    ap.add_argument("--limit", type=int, default=64)
    ap.add_argument("--steps", type=int, default=20, help="Euler steps of the sampler")
    ap.add_argument("--every", type=int, default=0, help="only steps that are a multiple of this")
    ap.add_argument("--cache", default="", help="JSON file caching evaluations across calls")
    a = ap.parse_args()
    cache = {}
    if a.cache and os.path.exists(a.cache):
        cache = json.load(open(a.cache))
    rows = []
    for run in a.runs:
        for ck in sorted(glob.glob(os.path.join(run, "step-*.safetensors"))):
            step = int(re.search(r"step-(\d+)", ck).group(1))
            if a.every and step % a.every:
                continue
            key = f"{os.path.abspath(ck)}|{a.dataset}|{a.limit}|{a.steps}|{os.path.getmtime(ck)}"
            if key not in cache:
                r = subprocess.run([a.rpf, "sample", "--ckpt", ck, "--data", a.data, "--datasets", a.dataset,
                                    "--split", "val", "--limit", str(a.limit), "--steps", str(a.steps), "--json"],
                                   capture_output=True, text=True)
                if r.returncode != 0:
                    sys.exit(f"{ck}: rpf sample failed: {r.stderr.strip()}")
                cache[key] = json.loads(r.stdout.strip().splitlines()[-1])
                if a.cache:
                    json.dump(cache, open(a.cache, "w"))
            e = cache[key]
            lg = loss_at(run, step)
            row = {"run": os.path.basename(os.path.normpath(run)), "step": step,
                   "loss_ema": lg["loss_ema"] if lg else None, "cpu_s": lg.get("cpu_s") if lg else None,
                   "part_accuracy": e["part_accuracy"], "object_chamfer": e["object_chamfer"],
                   "rotation_error_deg": e["rotation_error_deg"], "objects": e["objects"]}
            rows.append(row)
            print(json.dumps(row))
    print("\n| run | step | loss (EMA) | PA % | object CD | RE deg |\n|---|---|---|---|---|---|")
    for r in rows:
        loss = f"{r['loss_ema']:.4f}" if r["loss_ema"] is not None else "-"
        print(f"| {r['run']} | {r['step']} | {loss} | {100 * r['part_accuracy']:.1f} | "
              f"{r['object_chamfer']:.4f} | {r['rotation_error_deg']:.1f} |")
    groups = defaultdict(lambda: defaultdict(list))
    for r in rows:
        g = re.sub(r"-s\d+$", "", r["run"])
        groups[g][r["step"]].append(r)
    if any(len(v) > 1 for g in groups.values() for v in g.values()):
        print("\nmean over seeds\n\n| group | step | seeds | loss (EMA) | PA % | object CD | RE deg |\n|---|---|---|---|---|---|---|")
        for g, by_step in groups.items():
            for step in sorted(by_step):
                rs = by_step[step]
                m = lambda k: sum(x[k] for x in rs) / len(rs)  # noqa: E731
                loss = (f"{sum(x['loss_ema'] for x in rs) / len(rs):.4f}"
                        if all(x["loss_ema"] is not None for x in rs) else "-")
                print(f"| {g} | {step} | {len(rs)} | {loss} | {100 * m('part_accuracy'):.1f} | "
                      f"{m('object_chamfer'):.4f} | {m('rotation_error_deg'):.1f} |")


if __name__ == "__main__":
    main()
