#!/usr/bin/env python3
"""PyTorch CPU baseline of `rpf-bench attention` (bench/bench_attention.cpp runs it in the same
invocation, just before our rounds of each case).

Equal-length segments are one batched call: q, k, v (S, H, L, D). PyTorch 2:
torch.nn.functional.scaled_dot_product_attention (its fused CPU kernel); PyTorch 1.x (Debian's
python3-torch 1.13 has no SDPA): softmax(q k^T * scale) v as matmul, softmax, matmul. The
backward pass times autograd's backward of the forward's output with a given dO (the forward
runs outside the timed region). Prints one JSON object: min and median ms over the rounds.

usage: attention_torch.py --segments S --len L --heads H --dim D --pass fwd|bwd
                          [--reps R] [--threads N]
"""
import argparse
import json
import math
import statistics
import time

import torch


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--segments", type=int, required=True)
    ap.add_argument("--len", type=int, required=True)
    ap.add_argument("--heads", type=int, required=True)
    ap.add_argument("--dim", type=int, required=True)
    ap.add_argument("--pass", dest="which", choices=["fwd", "bwd"], required=True)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    sdpa = getattr(torch.nn.functional, "scaled_dot_product_attention", None)
    scale = 1.0 / math.sqrt(a.dim)
    shape = (a.segments, a.heads, a.len, a.dim)
    q, k, v = (torch.randn(shape, requires_grad=a.which == "bwd") for _ in range(3))
    dout = torch.randn(shape)

    def fwd():
        if sdpa is not None:
            return sdpa(q, k, v)
        p = torch.softmax(torch.matmul(q, k.transpose(-1, -2)) * scale, dim=-1)
        return torch.matmul(p, v)

    times = []
    for _ in range(a.reps + 1):  # the first round warms up
        if a.which == "fwd":
            with torch.no_grad():
                t0 = time.perf_counter()
                fwd()
                times.append(time.perf_counter() - t0)
        else:
            out = fwd()
            q.grad = k.grad = v.grad = None
            t0 = time.perf_counter()
            out.backward(dout)
            times.append(time.perf_counter() - t0)
    times = times[1:]
    print(json.dumps({
        "impl": "sdpa" if sdpa is not None else "matmul-softmax-matmul",
        "torch": torch.__version__,
        "threads": a.threads,
        "ms": min(times) * 1e3,
        "ms_median": statistics.median(times) * 1e3,
    }))


if __name__ == "__main__":
    main()
