#!/usr/bin/python3
"""PyTorch reference of RPF's PTv3 encoder (PointTransformerV3Objcentric as RPF configures it).

Plain torch (no spconv / torch_scatter / flash-attn), the official parameter names, float64 by
default. Sparse submanifold convolutions are computed densely on each object's voxel bounding
box with conv3d (exact for inputs without shared voxels); patch attention loops over patches
with the flash (varlen) padding semantics. Written from shared/docs/ptv3-encoder.md. Modes:
  --golden OUTDIR                write tests/data/ptv3_tiny_{weights,batch,out}.safetensors
  --forward WEIGHTS BATCH OUT    one deterministic forward (config from the weights' metadata)
  --check-names [LISTING]        official config vs shared/docs/ptv3-state-dict.txt
  --selftest                     independent checks (curves, padding, conv, pooling, gradients)
  --bench --points N --batch B --reps R --config official|small   (JSON lines)
Run with Debian's /usr/bin/python3 (python3-torch). Facts and decisions: scripts/PTV3_FACTS.md.
"""

import argparse
import json
import math
import os
import resource
import statistics
import sys
import time

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
import torch.utils.checkpoint

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from dit_reference import st_read, st_write  # noqa: E402  (hand-written safetensors I/O)

ORDERS = ("z", "z-trans", "hilbert", "hilbert-trans")

# --------------------------------------------------------------------------------------------
# Configurations (official constructor names; drop_path added; stride is fixed at 2)
# --------------------------------------------------------------------------------------------

OFFICIAL = dict(
    in_channels=6, enc_depths=[2, 2, 2, 6, 2], enc_channels=[32, 64, 128, 256, 512],
    enc_num_head=[2, 4, 8, 16, 32], enc_patch_size=[1024] * 5, dec_depths=[2, 2, 2, 2],
    dec_channels=[64, 64, 128, 256], dec_num_head=[4, 4, 8, 16], dec_patch_size=[1024] * 4,
    mlp_ratio=4, grid_size=0.02, order=list(ORDERS), drop_path=0.3)

SMALL = dict(
    in_channels=6, enc_depths=[1, 1, 1, 2, 1], enc_channels=[16, 32, 64, 128, 256],
    enc_num_head=[1, 2, 4, 8, 16], enc_patch_size=[256] * 5, dec_depths=[1, 1, 1, 1],
    dec_channels=[32, 32, 64, 128], dec_num_head=[2, 2, 4, 8], dec_patch_size=[256] * 4,
    mlp_ratio=4, grid_size=0.02, order=list(ORDERS), drop_path=0.3)

# The golden files' config. Widths are 16 (one head) except dec0 (32 wide, 2 heads, so the
# qkv head layout is exercised at full resolution with several patches); enc2 has 4 blocks so
# that all four order rows drive attention at a stage whose objects span several patches.
GOLDEN = dict(
    in_channels=6, enc_depths=[2, 1, 4, 1, 1], enc_channels=[16, 16, 16, 16, 16],
    enc_num_head=[1, 1, 1, 1, 1], enc_patch_size=[32, 32, 16, 16, 16], dec_depths=[1, 1, 1, 1],
    dec_channels=[32, 16, 16, 16], dec_num_head=[2, 1, 1, 1], dec_patch_size=[32, 32, 16, 16],
    mlp_ratio=4, grid_size=0.05, order=list(ORDERS), drop_path=0.3)

PRESETS = {"official": OFFICIAL, "small": SMALL, "golden": GOLDEN}
CONFIG_KEYS = list(OFFICIAL)


def check_config(cfg):
    missing = [k for k in CONFIG_KEYS if k not in cfg]
    if missing:
        raise ValueError(f"config lacks {missing}")
    s = len(cfg["enc_depths"])
    for k in ("enc_channels", "enc_num_head", "enc_patch_size"):
        if len(cfg[k]) != s:
            raise ValueError(f"config: {k} has {len(cfg[k])} entries, enc_depths has {s}")
    for k in ("dec_depths", "dec_channels", "dec_num_head", "dec_patch_size"):
        if len(cfg[k]) != s - 1:
            raise ValueError(f"config: {k} needs {s - 1} entries, has {len(cfg[k])}")
    for c, h in list(zip(cfg["enc_channels"], cfg["enc_num_head"])) + \
            list(zip(cfg["dec_channels"], cfg["dec_num_head"])):
        if c % h:
            raise ValueError(f"config: channels {c} not divisible by {h} heads")
    for o in cfg["order"]:
        if o not in ORDERS:
            raise ValueError(f"config: unknown order '{o}'")
    return cfg


# --------------------------------------------------------------------------------------------
# Serialization (§2): grid, curves, packing, sort
# --------------------------------------------------------------------------------------------

def grid_coords(coord32, grid_size):
    """g = trunc((p - batch-global min) / grid_size) in fp32 true division; depth = bit_length
    of the single largest grid value. coord32: (N, 3) float32. Returns ((N, 3) int64, depth)."""
    if coord32.dtype != torch.float32:
        raise TypeError("grid_coords wants float32 coordinates")
    if coord32.shape[0] == 0:
        raise ValueError("no points")
    m = coord32.min(dim=0).values
    g = torch.div(coord32 - m, torch.tensor(grid_size, dtype=torch.float32),
                  rounding_mode="trunc").to(torch.int64)
    depth = int(g.max()).bit_length()
    if depth > 16:
        raise ValueError(f"serialization depth {depth} > 16: points span more than 2^16 cells")
    return g, depth


def z_order(g, depth):
    """Morton key over `depth` bits, x most significant in each triplet. g: (N, 3) int64."""
    x, y, z = g[:, 0], g[:, 1], g[:, 2]
    key = torch.zeros_like(x)
    for i in range(depth):
        key |= ((x >> i) & 1) << (3 * i + 2)
        key |= ((y >> i) & 1) << (3 * i + 1)
        key |= ((z >> i) & 1) << (3 * i)
    return key


def hilbert(g, depth):
    """Skilling's transpose (levels q = 2^(nb-1) .. 2), interleave X0 X1 X2 from the top bit,
    then Gray decode (prefix xor). g: (N, 3) int64 -> (N,) int64 with 3*depth bits."""
    X = [g[:, 0].clone(), g[:, 1].clone(), g[:, 2].clone()]
    q = 1 << (depth - 1) if depth > 0 else 0
    while q > 1:
        p = q - 1
        for i in range(3):
            on = (X[i] & q) != 0
            if i == 0:
                X[0] = torch.where(on, X[0] ^ p, X[0])
            else:
                t = (X[0] ^ X[i]) & p
                t = torch.where(on, torch.zeros_like(t), t)
                X[0] = torch.where(on, X[0] ^ p, X[0] ^ t)
                X[i] = X[i] ^ t
        q >>= 1
    h = torch.zeros_like(X[0])
    for j in range(depth - 1, -1, -1):
        h = (h << 3) | (((X[0] >> j) & 1) << 2) | (((X[1] >> j) & 1) << 1) | ((X[2] >> j) & 1)
    for s in (1, 2, 4, 8, 16, 32):
        h ^= h >> s
    return h


def encode(g, obj, depth, order):
    """code = object << 3*depth | curve(g); "-trans" swaps x and y."""
    if order.endswith("-trans"):
        g = g[:, [1, 0, 2]]
    spatial = z_order(g, depth) if order.startswith("z") else hilbert(g, depth)
    return (obj.to(torch.int64) << (3 * depth)) | spatial


def sort_rows(code):
    """order[k, j] = original index at sorted position j (stable), inverse[k, order[k, j]] = j."""
    order = torch.sort(code, dim=1, stable=True).indices
    inverse = torch.empty_like(order)
    ar = torch.arange(code.shape[1]).expand_as(order)
    inverse.scatter_(1, order, ar)
    return order, inverse


class Stage:
    """One resolution level: geometry, serialization rows and the cached patch layout."""

    def __init__(self, grid, obj, depth, code, order, inverse, rows):
        self.grid, self.obj, self.depth = grid, obj, depth  # (N,3) i64, (N) i64, int
        self.code, self.order, self.inverse = code, order, inverse  # (R, N) i64 each
        self.rows = rows  # order kind of each row, e.g. ["z", "z-trans", ...]
        num_obj = int(obj.max()) + 1
        self.counts = torch.bincount(obj, minlength=num_obj).tolist()
        if bool((obj[1:] < obj[:-1]).any()):
            raise RuntimeError("objects are not contiguous")
        self.layout = None  # (pad, unpad, cu_seqlens) set by the first block (patch size)
        self.cluster = None  # pooling_inverse from the finer stage (stage >= 1)
        self.idx_ptr = None
        self.conv = "dense"  # how SubMConv3d is evaluated: "dense" (conv3d) or "gather"
        self.nbr = {}  # kernel size -> neighbour table, for conv == "gather"
        self.checkpoint = False  # dense conv: recompute the boxes in backward


def draw_perm(n, deterministic, gen):
    return list(range(n)) if deterministic else torch.randperm(n, generator=gen).tolist()


def serialize(grid, obj, depth, orders, perm):
    code = torch.stack([encode(grid, obj, depth, o) for o in orders])
    order, inverse = sort_rows(code)
    code, order, inverse = code[perm], order[perm], inverse[perm]
    return Stage(grid, obj, depth, code, order, inverse, [orders[p] for p in perm])


# --------------------------------------------------------------------------------------------
# Patch layout (§3.1, flash/varlen semantics) and patch attention (§3.2)
# --------------------------------------------------------------------------------------------

def patch_layout(counts, K):
    """Closed forms: pad (N') sorted position of each padded slot, unpad (N) padded slot of
    each sorted position, cu_seqlens (patches + 1). Objects with n <= K are not padded."""
    pad, unpad, cu = [], [], []
    o = op = 0
    for n in counts:
        n_pad = n if n <= K else -(-n // K) * K
        l = torch.arange(n_pad)
        pad.append(o + torch.where(l < n, l, l - K))
        unpad.append(torch.arange(n) + op)
        cu.extend(op + t * K for t in range(max(1, -(-n_pad // K))))
        o += n
        op += n_pad
    cu.append(op)
    return torch.cat(pad), torch.cat(unpad), torch.tensor(cu, dtype=torch.int64)


def patch_attention(qkv_pad, cu, heads, scale):
    """qkv_pad (N', 3C) channel = s*C + h*D + d; softmax(Q K^T * scale) V per patch, no mask.
    Consecutive patches of equal length are batched. Returns (N', C)."""
    n_pad, c3 = qkv_pad.shape
    C = c3 // 3
    D = C // heads
    cu = cu.tolist()
    outs = []
    t = 0
    while t < len(cu) - 1:
        L = cu[t + 1] - cu[t]
        u = t
        while u + 1 < len(cu) - 1 and cu[u + 2] - cu[u + 1] == L:
            u += 1
        P = u - t + 1
        blk = qkv_pad[cu[t]:cu[u + 1]].reshape(P, L, 3, heads, D).permute(2, 0, 3, 1, 4)
        q, k, v = blk[0], blk[1], blk[2]  # (P, H, L, D)
        a = torch.softmax(torch.matmul(q, k.transpose(-1, -2)) * scale, dim=-1)
        outs.append(torch.matmul(a, v).permute(0, 2, 1, 3).reshape(P * L, C))
        t = u + 1
    return torch.cat(outs, dim=0)


# --------------------------------------------------------------------------------------------
# Submanifold sparse convolution, computed densely (§4.1)
# --------------------------------------------------------------------------------------------

def _dense_one(xs, w, bias, idx, dims, pad):
    """One object's conv on its voxel box: scatter (n, Cin) into the box, conv3d, read back."""
    dense = xs.new_zeros((dims[0], dims[1], dims[2], xs.shape[1])).index_put(idx, xs)
    y = F.conv3d(dense.permute(3, 0, 1, 2).unsqueeze(0), w, bias, padding=pad)
    return y[0].permute(1, 2, 3, 0)[idx]


def subm_conv_dense(x, weight, bias, st):
    """x (N, Cin) at stage st; weight (Cout, k, k, k, Cin) spconv KRSC; cross-correlation with
    padding k//2 evaluated at the active sites, separately per object (points of one object are
    contiguous). Exact when no two points of an object share a voxel. With st.checkpoint the
    dense boxes are recomputed in the backward pass instead of kept (memory for large batches)."""
    k = weight.shape[1]
    w = weight.permute(0, 4, 1, 2, 3)
    outs = []
    start = 0
    for n in st.counts:
        g = st.grid[start:start + n]
        lo = g.min(dim=0).values
        dims = (g.max(dim=0).values - lo + 1).tolist()
        gl = g - lo
        idx = (gl[:, 0], gl[:, 1], gl[:, 2])
        xs = x[start:start + n]
        if st.checkpoint and torch.is_grad_enabled() and xs.requires_grad:
            outs.append(torch.utils.checkpoint.checkpoint(
                lambda a, b, c, idx=idx, dims=dims: _dense_one(a, b, c, idx, dims, k // 2),
                xs, w, bias, use_reentrant=False))
        else:
            outs.append(_dense_one(xs, w, bias, idx, dims, k // 2))
        start += n
    return torch.cat(outs, dim=0)


def neighbour_table(grid, obj, k):
    """(N, k^3) int64, -1 absent, centre = self, offset index k^2*a + k*b + c for the offset
    (a-r, b-r, c-r) over (x, y, z). Built with a dictionary (first point of a voxel wins)."""
    r = k // 2
    g = grid.tolist()
    o = obj.tolist()
    where = {}
    for i, (gg, oo) in enumerate(zip(g, o)):
        where.setdefault((oo, gg[0], gg[1], gg[2]), i)
    offs = [(a - r, b - r, c - r) for a in range(k) for b in range(k) for c in range(k)]
    out = np.full((len(g), k ** 3), -1, dtype=np.int64)
    for i, (gg, oo) in enumerate(zip(g, o)):
        for j, (dx, dy, dz) in enumerate(offs):
            out[i, j] = where.get((oo, gg[0] + dx, gg[1] + dy, gg[2] + dz), -1)
        out[i, (k ** 3) // 2] = i
    return torch.from_numpy(out)


def neighbour_table_sorted(grid, obj, k):
    """The same table, vectorised: binary search of packed (object, x, y, z) keys in a stable
    sort (the first point of a voxel wins, as in the dictionary version)."""
    r = k // 2

    def pack(g):
        return (obj << 51) | ((g[:, 0] + r) << 34) | ((g[:, 1] + r) << 17) | (g[:, 2] + r)

    sk, si = torch.sort(pack(grid), stable=True)
    offs = [(a - r, b - r, c - r) for a in range(k) for b in range(k) for c in range(k)]
    out = torch.empty((grid.shape[0], k ** 3), dtype=torch.int64)
    for j, d in enumerate(offs):
        nk = pack(grid + torch.tensor(d))
        pos = torch.searchsorted(sk, nk).clamp(max=sk.shape[0] - 1)
        out[:, j] = torch.where(sk[pos] == nk, si[pos], torch.full_like(pos, -1))
    out[:, (k ** 3) // 2] = torch.arange(grid.shape[0])
    return out


def subm_conv_gather(x, weight, bias, nbr):
    """The same conv through a neighbour table (--selftest, and --bench --conv gather)."""
    cout, k = weight.shape[0], weight.shape[1]
    w = weight.reshape(cout, k ** 3, -1)
    xz = torch.cat([x, x.new_zeros((1, x.shape[1]))], dim=0)
    g = xz[torch.where(nbr < 0, torch.full_like(nbr, x.shape[0]), nbr)]  # (N, K3, Cin)
    y = g.reshape(g.shape[0], -1) @ w.reshape(cout, -1).T
    return y if bias is None else y + bias


# --------------------------------------------------------------------------------------------
# Modules (attribute names = the official state_dict names)
# --------------------------------------------------------------------------------------------

def bn(c):
    return nn.BatchNorm1d(c, eps=1e-3, momentum=0.01)


class SubMConv3d(nn.Module):
    def __init__(self, cin, cout, k, bias):
        super().__init__()
        self.weight = nn.Parameter(torch.empty(cout, k, k, k, cin))
        if bias:
            self.bias = nn.Parameter(torch.empty(cout))
        else:
            self.register_parameter("bias", None)
        bound = 1.0 / math.sqrt(k ** 3 * cin)
        nn.init.uniform_(self.weight, -bound, bound)
        if bias:
            nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, x, st):
        if st.conv == "gather":
            k = self.weight.shape[1]
            if k not in st.nbr:
                st.nbr[k] = neighbour_table_sorted(st.grid, st.obj, k)
            return subm_conv_gather(x, self.weight, self.bias, st.nbr[k])
        return subm_conv_dense(x, self.weight, self.bias, st)


class Stem(nn.Module):
    def __init__(self, cin, cout):
        super().__init__()
        self.conv = SubMConv3d(cin, cout, 5, bias=False)
        self.norm = bn(cout)


class Embedding(nn.Module):
    def __init__(self, cin, cout):
        super().__init__()
        self.stem = Stem(cin, cout)

    def forward(self, x, st):
        return F.gelu(self.stem.norm(self.stem.conv(x, st)))


class SerializedAttention(nn.Module):
    def __init__(self, channels, heads):
        super().__init__()
        self.heads = heads
        self.scale = (channels // heads) ** -0.5
        self.qkv = nn.Linear(channels, 3 * channels)
        self.proj = nn.Linear(channels, channels)

    def forward(self, x, st, k):
        pad, unpad, cu = st.layout
        order_pad = st.order[k][pad]  # (N') original index of each padded slot
        inv_pad = unpad[st.inverse[k]]  # (N) padded slot of each original point
        out = patch_attention(self.qkv(x)[order_pad], cu, self.heads, self.scale)
        return self.proj(out[inv_pad])


class MLP(nn.Module):
    def __init__(self, c, hidden):
        super().__init__()
        self.fc1 = nn.Linear(c, hidden)
        self.fc2 = nn.Linear(hidden, c)

    def forward(self, x):
        return self.fc2(F.gelu(self.fc1(x)))


class Block(nn.Module):
    def __init__(self, c, heads, patch_size, mlp_ratio, drop_path, order_index):
        super().__init__()
        self.cpe = nn.Sequential(SubMConv3d(c, c, 3, bias=True), nn.Linear(c, c), nn.LayerNorm(c))
        self.norm1 = nn.Sequential(nn.LayerNorm(c))
        self.attn = SerializedAttention(c, heads)
        self.norm2 = nn.Sequential(nn.LayerNorm(c))
        self.mlp = nn.Sequential(MLP(c, int(c * mlp_ratio)))
        self.patch_size = patch_size
        self.drop_prob = drop_path
        self.order_index = order_index

    def drop_path(self, h, ctx):
        if self.drop_prob == 0.0 or not self.training or ctx["deterministic"]:
            return h
        keep = 1.0 - self.drop_prob
        mask = (torch.rand((h.shape[0], 1), generator=ctx["gen"]) < keep).to(h.dtype) / keep
        return h * mask

    def forward(self, x, x_sp, st, ctx):
        """x (N, C) the point features; x_sp (N, C) what the CPE conv sees (sparse_conv_feat:
        equal to x except in a decoder stage's first block, §6.3)."""
        if st.layout is None:  # cached on the stage by its first block (as the official Point)
            st.layout = patch_layout(st.counts, self.patch_size)
        x = x + self.cpe[2](self.cpe[1](self.cpe[0](x_sp, st)))
        x = x + self.drop_path(self.attn(self.norm1[0](x), st, self.order_index), ctx)
        x = x + self.drop_path(self.mlp[0](self.norm2[0](x)), ctx)
        return x


def segment_max(y, cluster, idx_ptr):
    """Per-cluster max of rows of y (N, C) -> (M, C), differentiable (via a -inf padded tensor)."""
    counts = idx_ptr[1:] - idx_ptr[:-1]
    order = torch.sort(cluster, stable=True).indices
    cs = cluster[order]
    pos = torch.arange(y.shape[0]) - idx_ptr[cs]
    dense = y.new_full((counts.shape[0], int(counts.max()), y.shape[1]), float("-inf"))
    dense = dense.index_put((cs, pos), y[order])
    return dense.max(dim=1).values


class SerializedPooling(nn.Module):
    def __init__(self, cin, cout):
        super().__init__()
        self.proj = nn.Linear(cin, cout)
        self.norm = nn.Sequential(bn(cout))

    def forward(self, x, st, ctx):
        shift = 1 if st.depth >= 1 else 0  # official: pooling_depth 1, or 0 if 1 > depth
        code = st.code >> (3 * shift)
        _, cluster, counts = torch.unique(code[0], sorted=True, return_inverse=True,
                                          return_counts=True)
        indices = torch.sort(cluster, stable=True).indices
        idx_ptr = torch.cat([counts.new_zeros(1), torch.cumsum(counts, 0)])
        head = indices[idx_ptr[:-1]]
        ccode = code[:, head]
        order, inverse = sort_rows(ccode)
        perm = draw_perm(ccode.shape[0], ctx["deterministic"], ctx["gen"])
        coarse = Stage(st.grid[head] >> shift, st.obj[head], st.depth - shift, ccode[perm],
                       order[perm], inverse[perm], [st.rows[p] for p in perm])
        coarse.cluster, coarse.idx_ptr = cluster, idx_ptr
        coarse.conv, coarse.checkpoint = st.conv, st.checkpoint
        feat = segment_max(self.proj(x), cluster, idx_ptr)
        return F.gelu(self.norm[0](feat)), coarse


class SerializedUnpooling(nn.Module):
    def __init__(self, cin, cskip, cout):
        super().__init__()
        self.proj = nn.Sequential(nn.Linear(cin, cout), bn(cout))
        self.proj_skip = nn.Sequential(nn.Linear(cskip, cout), bn(cout))

    def forward(self, x_coarse, x_skip, cluster):
        skip = F.gelu(self.proj_skip(x_skip))
        return skip + F.gelu(self.proj(x_coarse))[cluster], skip


class Container(nn.Module):
    pass


class PTv3(nn.Module):
    """PointTransformerV3 with use_object_level_block, pre-norm, flash patch semantics."""

    def __init__(self, cfg):
        super().__init__()
        self.cfg = check_config(dict(cfg))
        c = self.cfg
        S = len(c["enc_depths"])
        self.embedding = Embedding(c["in_channels"], c["enc_channels"][0])
        n_orders = len(c["order"])
        enc_dp = [v.item() for v in torch.linspace(0, c["drop_path"], sum(c["enc_depths"]))]
        self.enc = Container()
        for s in range(S):
            e = Container()
            if s > 0:
                e.add_module("down", SerializedPooling(c["enc_channels"][s - 1],
                                                       c["enc_channels"][s]))
            dps = enc_dp[sum(c["enc_depths"][:s]):sum(c["enc_depths"][:s + 1])]
            for i in range(c["enc_depths"][s]):
                e.add_module(f"block{i}", Block(c["enc_channels"][s], c["enc_num_head"][s],
                                                c["enc_patch_size"][s], c["mlp_ratio"], dps[i],
                                                i % n_orders))
            self.enc.add_module(f"enc{s}", e)
        dec_dp = [v.item() for v in torch.linspace(0, c["drop_path"], sum(c["dec_depths"]))]
        dch = list(c["dec_channels"]) + [c["enc_channels"][-1]]
        self.dec = Container()
        for s in reversed(range(S - 1)):
            d = Container()
            d.add_module("up", SerializedUnpooling(dch[s + 1], c["enc_channels"][s], dch[s]))
            dps = dec_dp[sum(c["dec_depths"][:s]):sum(c["dec_depths"][:s + 1])][::-1]
            for i in range(c["dec_depths"][s]):
                d.add_module(f"block{i}", Block(dch[s], c["dec_num_head"][s],
                                                c["dec_patch_size"][s], c["mlp_ratio"], dps[i],
                                                i % n_orders))
            self.dec.add_module(f"dec{s}", d)

    def forward(self, coord32, feat, obj, deterministic=True, gen=None, record=None,
                conv="dense", decoder_quirk=True, checkpoint=False):
        """coord32 (N, 3) float32 (grid only), feat (N, in_channels) model dtype, obj (N) int64
        object index (non-decreasing). Returns the decoder output (N, dec_channels[0]) in the
        input order. record: optional dict receiving stages and per-stage features."""
        ctx = {"deterministic": deterministic, "gen": gen}
        c = self.cfg
        S = len(c["enc_depths"])
        grid, depth = grid_coords(coord32, c["grid_size"])
        perm = draw_perm(len(c["order"]), deterministic, gen)
        st = serialize(grid, obj, depth, list(c["order"]), perm)
        st.conv, st.checkpoint = conv, checkpoint
        x = self.embedding(feat, st)
        stages, skips = [], []
        for s in range(S):
            e = getattr(self.enc, f"enc{s}")
            if s > 0:
                x, st = e.down(x, st, ctx)
            for i in range(c["enc_depths"][s]):
                x = getattr(e, f"block{i}")(x, x, st, ctx)
            stages.append(st)
            skips.append(x)
        if record is not None:
            record["stages"] = stages
            record["enc"] = list(skips)
            record["dec"] = [None] * (S - 1)
        for s in reversed(range(S - 1)):
            d = getattr(self.dec, f"dec{s}")
            x, x_sp = d.up(x, skips[s], stages[s + 1].cluster)
            for i in range(c["dec_depths"][s]):
                x = getattr(d, f"block{i}")(x, x_sp if i == 0 and decoder_quirk else x,
                                            stages[s], ctx)
            if record is not None:
                record["dec"][s] = x
        return x


def batch_inputs(pointclouds, normals, dtype):
    """(B, N, 3) float32 arrays -> coord32 (B*N, 3), feat (B*N, 6) in dtype, obj (B*N)."""
    p = torch.as_tensor(np.asarray(pointclouds, dtype=np.float32))
    n = torch.as_tensor(np.asarray(normals, dtype=np.float32))
    B, N, _ = p.shape
    coord32 = p.reshape(B * N, 3)
    feat = torch.cat([coord32, n.reshape(B * N, 3)], dim=1).to(dtype)
    obj = torch.arange(B).repeat_interleave(N)
    return coord32, feat, obj


# --------------------------------------------------------------------------------------------
# Weights: random init (seeded), safetensors load
# --------------------------------------------------------------------------------------------

def randomize(model, seed):
    """Seeded random weights; BatchNorm and LayerNorm get non-trivial affine parameters and
    BatchNorm non-trivial running statistics so that both BN modes matter."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name, mod in model.named_modules():
            if isinstance(mod, nn.Linear):
                bound = 1.0 / math.sqrt(mod.in_features)
                mod.weight.copy_((torch.rand(mod.weight.shape, generator=g) * 2 - 1) * bound)
                mod.bias.copy_((torch.rand(mod.bias.shape, generator=g) * 2 - 1) * bound)
            elif isinstance(mod, SubMConv3d):
                k, cin = mod.weight.shape[1], mod.weight.shape[4]
                bound = 1.5 / math.sqrt(k ** 3 * cin)
                mod.weight.copy_((torch.rand(mod.weight.shape, generator=g) * 2 - 1) * bound)
                if mod.bias is not None:
                    mod.bias.copy_((torch.rand(mod.bias.shape, generator=g) * 2 - 1) * 0.1)
            elif isinstance(mod, (nn.LayerNorm, nn.BatchNorm1d)):
                mod.weight.copy_(0.6 + 0.8 * torch.rand(mod.weight.shape, generator=g))
                mod.bias.copy_(0.2 * torch.randn(mod.bias.shape, generator=g))
                if isinstance(mod, nn.BatchNorm1d):
                    mod.running_mean.copy_(0.3 * torch.randn(mod.running_mean.shape, generator=g))
                    mod.running_var.copy_(0.5 + 1.5 * torch.rand(mod.running_var.shape,
                                                                  generator=g))
                    mod.num_batches_tracked.fill_(int(torch.randint(1, 100, (1,), generator=g)))
    return model


def load_model(weights_path, dtype):
    tensors, meta = st_read(weights_path)
    if "config" not in meta:
        raise ValueError(f"{weights_path}: no __metadata__.config")
    cfg = json.loads(meta["config"])
    for k, v in OFFICIAL.items():
        cfg.setdefault(k, v)
    model = PTv3(cfg).to(dtype)
    sd = model.state_dict()
    missing = [k for k in sd if k not in tensors]
    extra = [k for k in tensors if k not in sd]
    if missing or extra:
        raise ValueError(f"{weights_path}: missing {missing[:5]}, unexpected {extra[:5]}")
    for k, v in sd.items():
        t = torch.from_numpy(tensors[k])
        if list(t.shape) != list(v.shape):
            raise ValueError(f"{weights_path}: {k} has shape {list(t.shape)}, "
                             f"config wants {list(v.shape)}")
        v.copy_(t.to(v.dtype))
    return model


def state_tensors(model):
    """state_dict as f32 numpy (num_batches_tracked stays int64, shape [])."""
    out = {}
    for k, v in model.state_dict().items():
        v = v.detach()
        out[k] = v.numpy().astype(np.int64) if k.endswith("num_batches_tracked") \
            else v.to(torch.float32).numpy()
    return out


# --------------------------------------------------------------------------------------------
# Golden batch: 2 objects, unequal parts, parts centred and overlapping, one point per voxel
# --------------------------------------------------------------------------------------------

def box_surface(half):
    """Integer voxel cells on the surface of the box [-h, h] per axis, with face normals."""
    hx, hy, hz = half
    cells, normals = [], []
    for x in range(-hx, hx + 1):
        for y in range(-hy, hy + 1):
            for z in range(-hz, hz + 1):
                on = [abs(x) == hx, abs(y) == hy, abs(z) == hz]
                if any(on):
                    a = on.index(True)
                    nrm = [0.0, 0.0, 0.0]
                    nrm[a] = 1.0 if (x, y, z)[a] > 0 else -1.0
                    cells.append((x, y, z))
                    normals.append(nrm)
    return np.array(cells, dtype=np.int64), np.array(normals, dtype=np.float64)


GOLDEN_PARTS = [  # (points, box half extents in cells); the largest sets the depth
    [(64, (11, 2, 1)), (50, (3, 4, 3)), (36, (2, 6, 1))],
    [(88, (5, 7, 2)), (62, (8, 3, 3))],
]


def make_golden_batch(cfg, seed):
    """Jittered distinct cells: coordinates (cell + 0.5 + j) * gs with j in [0.15, 0.45], except
    j = 0.1 on the cells at the batch-global minimum of an axis. Then (p - min) / gs has a
    fractional part in {0} or [0.05, 0.35]: far from rounding boundaries, and the grid cell is
    exactly cell - min cell. Raises if a voxel is shared within an object."""
    rng = np.random.default_rng(seed)
    gs = cfg["grid_size"]
    objs = []
    for parts in GOLDEN_PARTS:
        used = set()
        cells, normals, counts = [], [], []
        for n, half in parts:
            c, nr = box_surface(half)
            free = [i for i in range(len(c)) if tuple(c[i]) not in used]
            pick = rng.choice(free, size=n, replace=False)
            for i in pick:
                used.add(tuple(c[i]))
            cells.append(c[pick])
            normals.append(nr[pick])
            counts.append(n)
        objs.append((np.concatenate(cells), np.concatenate(normals), counts))
    n_per = {sum(o[2]) for o in objs}
    if len(n_per) != 1:
        raise RuntimeError("golden objects must have equal point counts")
    all_cells = np.concatenate([o[0] for o in objs])
    lo = all_cells.min(axis=0)
    pcs, nrms, ppp = [], [], []
    for cells, normals, counts in objs:
        j = rng.uniform(0.15, 0.45, size=cells.shape)
        j[cells == lo] = 0.1
        pcs.append(((cells + 0.5 + j) * gs).astype(np.float32))
        nz = normals + 0.2 * rng.standard_normal(normals.shape)
        nrms.append((nz / np.linalg.norm(nz, axis=1, keepdims=True)).astype(np.float32))
        row = np.zeros(64, dtype=np.int64)
        row[:len(counts)] = counts
        ppp.append(row)
    pcs = np.stack(pcs)
    B, N, _ = pcs.shape
    batch = {"pointclouds": pcs, "pointclouds_normals": np.stack(nrms),
             "points_per_part": np.stack(ppp)}
    # checks: the grid is the intended lattice and no voxel is shared within an object
    coord32, _, obj = batch_inputs(pcs, batch["pointclouds_normals"], torch.float64)
    g, depth = grid_coords(coord32, gs)
    want = torch.from_numpy(np.concatenate([o[0] for o in objs]) - lo)
    if not torch.equal(g, want):
        raise RuntimeError("golden batch: grid coordinates are not the intended cells")
    keys = set(zip(obj.tolist(), map(tuple, g.tolist())))
    if len(keys) != B * N:
        raise RuntimeError("golden batch: two points of an object share a voxel")
    frac = ((coord32 - coord32.min(0).values).double() / gs) % 1.0
    if not bool(((frac < 1e-6) | ((frac > 0.04) & (frac < 0.96))).all()):
        raise RuntimeError("golden batch: a coordinate lies near a voxel boundary")
    return batch, depth


# --------------------------------------------------------------------------------------------
# --golden
# --------------------------------------------------------------------------------------------

def run_golden(outdir, seed):
    cfg = GOLDEN
    torch.manual_seed(seed)
    batch, depth = make_golden_batch(cfg, seed + 1)
    model = randomize(PTv3(cfg), seed).to(torch.float64)
    weights = state_tensors(model)  # before any train-mode forward updates the running stats
    # The model computes from the f32 weights (as stored) widened to f64.
    with torch.no_grad():
        for k, v in model.state_dict().items():
            v.copy_(torch.from_numpy(weights[k]).to(v.dtype))
    pcs, nrm = batch["pointclouds"], batch["pointclouds_normals"]
    B, N, _ = pcs.shape
    coord32, feat, obj = batch_inputs(pcs, nrm, torch.float64)
    C0 = cfg["dec_channels"][0]

    model.eval()
    with torch.no_grad():
        f_eval = model(coord32, feat, obj, deterministic=True)
    model.train()
    rec = {}
    f_train = model(coord32, feat, obj, deterministic=True, record=rec)
    lw = torch.from_numpy(np.random.default_rng(seed + 2).standard_normal((B * N, C0)))
    loss = (f_train * lw).sum()
    params = dict(model.named_parameters())
    grads = torch.autograd.grad(loss, list(params.values()))

    out = {
        "features_eval": f_eval.reshape(B, N, C0).to(torch.float32),
        "features": f_train.detach().reshape(B, N, C0).to(torch.float32),
        "loss_weight": lw.reshape(B, N, C0).to(torch.float32),
        "loss": torch.tensor(loss.item(), dtype=torch.float64),
    }
    gmax = max(gr.abs().max().item() for gr in grads)
    zero_grads = []
    for (name, _), gr in zip(params.items(), grads):
        out[f"grad.{name}"] = gr.to(torch.float32)
        if gr.abs().max().item() < 1e-10 * gmax:
            zero_grads.append(name)
    for name, mod in model.named_modules():  # running statistics after the train forward
        if isinstance(mod, nn.BatchNorm1d):
            out[f"updated.{name}.running_mean"] = mod.running_mean.to(torch.float32)
            out[f"updated.{name}.running_var"] = mod.running_var.to(torch.float32)
    stages = rec["stages"]
    st0 = stages[0]
    out["grid.0"] = st0.grid
    out["code"] = st0.code
    out["order"] = st0.order
    out["inverse"] = st0.inverse
    out["nbr0"] = neighbour_table(st0.grid, st0.obj, 5)
    out["nbr1_stage0"] = neighbour_table(st0.grid, st0.obj, 3)
    for s, st in enumerate(stages):
        out[f"depth.{s}"] = torch.tensor(st.depth, dtype=torch.int64)
        out[f"counts.{s}"] = torch.tensor(st.counts, dtype=torch.int64)
        pad, unpad, cu = st.layout
        out[f"pad.{s}"], out[f"unpad.{s}"], out[f"cu_seqlens.{s}"] = pad, unpad, cu
        out[f"feat.enc{s}"] = rec["enc"][s].detach().to(torch.float32)
        if s >= 1:
            out[f"cluster.{s}"] = st.cluster
            out[f"idx_ptr.{s}"] = st.idx_ptr
            out[f"grid.{s}"] = st.grid
            out[f"code.{s}"] = st.code
            out[f"order.{s}"] = st.order
        if s < len(stages) - 1:
            out[f"feat.dec{s}"] = rec["dec"][s].detach().to(torch.float32)

    os.makedirs(outdir, exist_ok=True)
    cfg_json = json.dumps(cfg, separators=(",", ":"))
    wp = os.path.join(outdir, "ptv3_tiny_weights.safetensors")
    bp = os.path.join(outdir, "ptv3_tiny_batch.safetensors")
    op = os.path.join(outdir, "ptv3_tiny_out.safetensors")
    st_write(wp, weights, metadata={
        "config": cfg_json, "format": "pt", "producer": "scripts/ptv3_reference.py --golden",
        "note": "random weights (seeded), official PTv3 state_dict names, no prefix; f32"},
        order=list(weights))
    st_write(bp, batch, metadata={
        "producer": "scripts/ptv3_reference.py --golden",
        "note": "2 objects of 150 points, parts centred and overlapping, one point per voxel "
                "within an object; points_per_part zero-padded to 64"})
    st_write(op, out, metadata={
        "producer": "scripts/ptv3_reference.py --golden", "config": cfg_json,
        "note": ("deterministic mode (rows in listed order at every stage, no DropPath), "
                 "computed in float64, stored f32 (indices i64). features_eval: BN running stats; "
                 "features, feat.enc<s>, feat.dec<s>, grad.<param>, updated.<bn>.running_*: BN "
                 "train mode, loss = sum(features * loss_weight); code/order/inverse/grid.0: "
                 "stage 0 (4, B*N) rows z, z-trans, hilbert, hilbert-trans; nbr0 (k=5), "
                 "nbr1_stage0 (k=3): -1 absent, centre = self, offset k^2*a + k*b + c over "
                 "(x, y, z) offsets (a-r, b-r, c-r); per stage s: pad/unpad/cu_seqlens/depth/"
                 "counts; s >= 1: cluster.s (N_{s-1}) = pooling_inverse, idx_ptr.s (M+1), "
                 "grid.s, code.s, order.s. Stage-s features are in stage-s point order."),
        "zero_grads": json.dumps(zero_grads),
        "zero_grads_note": ("gradients that are exactly zero in exact arithmetic (a per-channel "
                            "constant feeding a train-mode BatchNorm); stored values are f64 "
                            "round-off: compare them with an absolute tolerance")})
    sizes = {p: os.path.getsize(p) for p in (wp, bp, op)}
    n_params = sum(p.numel() for p in model.parameters())
    print(json.dumps({"golden": outdir, "depth": depth, "counts": [st.counts for st in stages],
                      "patches": [len(st.layout[2]) - 1 for st in stages],
                      "params": n_params, "zero_grads": zero_grads, "bytes": sizes,
                      "total_bytes": sum(sizes.values()),
                      "loss": loss.item()}))


def run_forward(weights, batch_path, out_path, dtype, train, conv):
    model = load_model(weights, dtype)
    model.train(train)
    b, _ = st_read(batch_path)
    coord32, feat, obj = batch_inputs(b["pointclouds"], b["pointclouds_normals"], dtype)
    B, N, _ = b["pointclouds"].shape
    with torch.no_grad():
        f = model(coord32, feat, obj, deterministic=True, conv=conv)
    st_write(out_path, {"features": f.reshape(B, N, -1).to(torch.float32)},
             metadata={"producer": "scripts/ptv3_reference.py --forward",
                       "mode": "train" if train else "eval", "conv": conv})


# --------------------------------------------------------------------------------------------
# --check-names
# --------------------------------------------------------------------------------------------

def check_names(listing):
    model = PTv3(OFFICIAL)
    ours = [(k, list(v.shape)) for k, v in model.state_dict().items()]
    theirs = []
    header = ""
    with open(listing) as f:
        for line in f:
            if line.startswith("#"):
                header = line.strip()
                continue
            if line.strip():
                name, shape = line.rstrip("\n").split("\t")
                theirs.append((name, json.loads(shape)))
    n_params = sum(p.numel() for p in model.parameters())
    n_bn = sum(1 for k, _ in ours if k.endswith("num_batches_tracked"))
    print(f"official config: {len(ours)} tensors ({n_bn} num_batches_tracked), "
          f"{n_params} parameters; listing: {len(theirs)} tensors ({header[:60]}...)")
    od, td = dict(ours), dict(theirs)
    for k in sorted(set(od) ^ set(td)):
        print(f"  only in {'ours' if k in od else 'listing'}: {k}")
    for k in sorted(set(od) & set(td)):
        if od[k] != td[k]:
            print(f"  shape differs: {k}: ours {od[k]}, listing {td[k]}")
    ok = ours == theirs and n_params == 46166272
    print("names, shapes, order and parameter count match" if ok else "MISMATCH")
    return ok


# --------------------------------------------------------------------------------------------
# --selftest
# --------------------------------------------------------------------------------------------

def _all_cells(nb):
    r = torch.arange(1 << nb)
    return torch.stack(torch.meshgrid(r, r, r, indexing="ij"), -1).reshape(-1, 3)


def _spread3(v):
    """The spec's 64-bit 'spread by 3' mask sequence (§2.2), as a second Morton encoder."""
    v = v & 0x1FFFFF
    v = (v | v << 32) & 0x1F00000000FFFF
    v = (v | v << 16) & 0x1F0000FF0000FF
    v = (v | v << 8) & 0x100F00F00F00F00F
    v = (v | v << 4) & 0x10C30C30C30C30C3
    v = (v | v << 2) & 0x1249249249249249
    return v


def _pad_by_copying(counts, K):
    """§3.1's padding procedure step by step (slice copies into an identity), for comparison
    with the closed forms."""
    n_pad = [n if n <= K else -(-n // K) * K for n in counts]
    o = [0] + list(np.cumsum(counts))
    op = [0] + list(np.cumsum(n_pad))
    pad = list(range(op[-1]))
    unpad = list(range(o[-1]))
    cu = []
    for i, n in enumerate(counts):
        for j in range(o[i], o[i + 1]):
            unpad[j] += op[i] - o[i]
        if n != n_pad[i]:
            r = n % K
            dst = range(op[i + 1] - K + r, op[i + 1])
            src = [pad[s] for s in range(op[i + 1] - 2 * K + r, op[i + 1] - K)]
            for d, s in zip(dst, src):
                pad[d] = s
        for p in range(op[i], op[i + 1]):
            pad[p] -= op[i] - o[i]
        cu.extend(range(op[i], op[i + 1], K))
    cu.append(op[-1])
    return pad, unpad, cu


def selftest():
    ok = True

    def report(name, cond, detail=""):
        nonlocal ok
        ok &= bool(cond)
        print(f"{'ok  ' if cond else 'FAIL'} {name}{(': ' + detail) if detail else ''}")

    # Curves ------------------------------------------------------------------------------
    for nb in (1, 2, 3, 4):
        cells = _all_cells(nb)
        h = hilbert(cells, nb)
        bij = torch.equal(torch.sort(h).values, torch.arange(8 ** nb))
        seq = cells[torch.argsort(h)]
        step = (seq[1:] - seq[:-1]).abs().sum(1)
        report(f"hilbert depth {nb}: bijection onto [0, {8 ** nb})", bij)
        report(f"hilbert depth {nb}: consecutive cells are face-adjacent",
               bool((step == 1).all()), f"max L1 step {int(step.max())}")
        z = z_order(cells, nb)
        report(f"z-order depth {nb}: bijection", torch.equal(torch.sort(z).values,
                                                               torch.arange(8 ** nb)))
    report("hilbert depth 1 starts at the origin and ends on a neighbouring corner",
           hilbert(torch.tensor([[0, 0, 0]]), 1).item() == 0 and
           int((_all_cells(1)[torch.argsort(hilbert(_all_cells(1), 1))][-1]).sum()) == 1)
    g = torch.Generator().manual_seed(1)
    for nb in range(2, 17):
        p = torch.randint(0, 1 << nb, (4000, 3), generator=g)
        hs = hilbert(p, nb) >> 3
        hc = hilbert(p >> 1, nb - 1)
        zs = z_order(p, nb) >> 3
        zc = z_order(p >> 1, nb - 1)
        if nb in (2, 3, 8, 16):
            report(f"self-similarity H_{nb}(p)>>3 == H_{nb - 1}(p>>1), Z likewise",
                   torch.equal(hs, hc) and torch.equal(zs, zc))
        elif not (torch.equal(hs, hc) and torch.equal(zs, zc)):
            report(f"self-similarity at depth {nb}", False)
    for nb in (3, 4):
        cells = _all_cells(nb)
        report(f"self-similarity on every cell of depth {nb}",
               torch.equal(hilbert(cells, nb) >> 3, hilbert(cells >> 1, nb - 1)))
    p = torch.randint(0, 1 << 16, (4000, 3), generator=g)
    zm = _spread3(p[:, 0]) << 2 | _spread3(p[:, 1]) << 1 | _spread3(p[:, 2])
    report("z-order == spread-by-3 mask sequence (depth 16)", torch.equal(z_order(p, 16), zm))
    report("z-order bit layout: x=1 -> 4, y=1 -> 2, z=1 -> 1, x=2 -> 32",
           z_order(torch.tensor([[1, 0, 0], [0, 1, 0], [0, 0, 1], [2, 0, 0]]), 2).tolist()
           == [4, 2, 1, 32])
    q = torch.tensor([[3, 1, 2]])
    report("-trans swaps x and y", encode(q, torch.tensor([0]), 2, "hilbert-trans").item()
           == hilbert(torch.tensor([[1, 3, 2]]), 2).item() and
           encode(q, torch.tensor([0]), 2, "z-trans").item() == z_order(q[:, [1, 0, 2]], 2).item())
    report("object bits packed above 3*depth",
           encode(q, torch.tensor([5]), 2, "z").item() == (5 << 6) | z_order(q, 2).item())
    x = float(np.float32(5) * np.float32(0.02))  # fp32: x / 0.02f = 5 but x * 50f < 5
    gt = torch.tensor([[0.0, 0.0, 0.0], [x, 0.02, 0.0399], [0.13, 0.0, 0.0]], dtype=torch.float32)
    gg, d = grid_coords(gt, 0.02)
    by_mul = int(torch.trunc(gt[1, 0] * torch.tensor(50.0, dtype=torch.float32)))
    by_f64 = int(np.trunc(np.float64(np.float32(x)) / 0.02))
    report("grid: fp32 true division (not * 50, not f64), depth = bit_length(max g)",
           gg.tolist() == [[0, 0, 0], [5, 1, 1], [6, 0, 0]] and d == 3 and by_mul == 4
           and by_f64 == 4, f"{gg.tolist()}, depth {d}; x*50 -> {by_mul}, f64 -> {by_f64}")

    # Padding -----------------------------------------------------------------------------
    rng = np.random.default_rng(3)
    good = True
    for _ in range(200):
        K = int(rng.choice([4, 7, 16, 64]))
        counts = [int(x) for x in rng.integers(1, 5 * K, size=int(rng.integers(1, 5)))]
        pad, unpad, cu = patch_layout(counts, K)
        pad2, unpad2, cu2 = _pad_by_copying(counts, K)
        good &= pad.tolist() == pad2 and unpad.tolist() == unpad2 and cu.tolist() == cu2
        o = 0
        cul = cu.tolist()
        for n in counts:  # the last patch of an object holds its last min(n, K) points once
            u = int(unpad[o + n - 1])
            t = max(i for i in range(len(cul) - 1) if cul[i] <= u)
            good &= sorted(pad[cul[t]:cul[t + 1]].tolist()) == list(range(o + max(0, n - K), o + n))
            o += n
    report("pad/unpad/cu_seqlens closed forms == the slice-copy procedure (200 cases)", good)
    pad, unpad, cu = patch_layout([5000], 1024)
    report("worked example n=5000, K=1024: n'=5120, slots 5000..5119 hold 3976..4095",
           len(pad) == 5120 and pad[5000:].tolist() == list(range(3976, 4096))
           and cu.tolist() == [0, 1024, 2048, 3072, 4096, 5120])

    # Attention vs the pad-free form (§3.4) -------------------------------------------------
    counts = [37, 9, 70]
    K, H, D = 16, 2, 16
    N = sum(counts)
    x = torch.randn(N, 3 * H * D, dtype=torch.float64, generator=g)
    pad, unpad, cu = patch_layout(counts, K)
    out = patch_attention(x[pad], cu, H, D ** -0.5)[unpad]
    ref = torch.empty(N, H * D, dtype=torch.float64)
    o = 0
    for n in counts:
        for t in range(-(-n // K)):
            qs = range(o + t * K, o + min((t + 1) * K, n))
            s = min(t * K, n - K) if n > K else 0
            ks = slice(o + s, o + s + min(K, n))
            qkv = x.view(N, 3, H, D)
            for h in range(H):
                qq = qkv[list(qs), 0, h]
                a = torch.softmax(qq @ qkv[ks, 1, h].T * D ** -0.5, -1)
                ref[list(qs), h * D:(h + 1) * D] = a @ qkv[ks, 2, h]
        o += n
    report("padded patch attention == pad-free form (§3.4)",
           torch.allclose(out, ref, atol=1e-12, rtol=0))

    # Sparse conv: dense == gather through the neighbour table ------------------------------
    cells = torch.randint(0, 12, (400, 3), generator=g)
    obj = torch.cat([torch.zeros(200, dtype=torch.int64), torch.ones(200, dtype=torch.int64)])
    keep = []
    seen = set()
    for i in range(400):
        key = (int(obj[i]), *cells[i].tolist())
        if key not in seen:
            seen.add(key)
            keep.append(i)
    cells, obj = cells[keep], obj[keep]
    st = Stage(cells, obj, 4, torch.zeros(1, len(keep), dtype=torch.int64), None, None, ["z"])
    for k in (3, 5):
        xin = torch.randn(len(keep), 6, dtype=torch.float64, generator=g)
        w = torch.randn(8, k, k, k, 6, dtype=torch.float64, generator=g)
        b = torch.randn(8, dtype=torch.float64, generator=g)
        nbr = neighbour_table(cells, obj, k)
        report(f"neighbour table: dictionary == sorted binary search, k={k}",
               torch.equal(nbr, neighbour_table_sorted(cells, obj, k)))
        dense = subm_conv_dense(xin, w, b, st)
        gath = subm_conv_gather(xin, w, b, nbr)
        sym = all(int(nbr[j, k ** 3 - 1 - kk]) == i
                  for i in range(len(keep)) for kk in range(k ** 3)
                  for j in [int(nbr[i, kk])] if j >= 0)
        report(f"dense conv3d (KRSC permuted) == neighbour-table gather, k={k}",
               torch.allclose(dense, gath, atol=1e-10), f"{(dense - gath).abs().max():.1e}")
        report(f"neighbour table symmetric (nbr[i,k]=j <=> nbr[j,K-1-k]=i), k={k}", sym)
    w = torch.zeros(1, 3, 3, 3, 1, dtype=torch.float64)
    w[0, 2, 1, 1, 0] = 1.0  # offset a=2 -> (+1, 0, 0): reads the neighbour at x+1
    cc = torch.tensor([[0, 0, 0], [1, 0, 0]])
    s2 = Stage(cc, torch.zeros(2, dtype=torch.int64), 1, torch.zeros(1, 2, dtype=torch.int64),
               None, None, ["z"])
    y = subm_conv_dense(torch.tensor([[1.0], [10.0]], dtype=torch.float64), w, None, s2)
    report("cross-correlation: W[:, 2, 1, 1] reads the neighbour at x + 1",
           y[:, 0].tolist() == [10.0, 0.0])

    # Pooling bookkeeping and the full model's gradients -------------------------------------
    cfg = dict(GOLDEN)
    batch, depth = make_golden_batch(cfg, 11)
    model = randomize(PTv3(cfg), 12).to(torch.float64)
    coord32, feat, obj = batch_inputs(batch["pointclouds"], batch["pointclouds_normals"],
                                      torch.float64)
    rec = {}
    model.train()
    f0 = model(coord32, feat, obj, record=rec)
    good = True
    for s in range(1, len(rec["stages"])):
        fine, coarse = rec["stages"][s - 1], rec["stages"][s]
        sh = 1 if fine.depth >= 1 else 0
        key = torch.stack([fine.obj, *(fine.grid >> sh).T], 1)
        uk, inv = torch.unique(key, dim=0, return_inverse=True)  # lexicographic (obj, x, y, z)
        # same partition as cluster (ids may be numbered differently)
        pairs = set(zip(inv.tolist(), coarse.cluster.tolist()))
        good &= len(pairs) == len(uk) == coarse.grid.shape[0] == len(set(inv.tolist()))
        for r, kind in enumerate(coarse.rows):
            good &= torch.equal(coarse.code[r], encode(coarse.grid, coarse.obj, coarse.depth, kind))
    report("pooling: clusters = (object, grid >> 1) cells; coarse codes = re-encoding", good)
    torch.manual_seed(0)
    names = [n for n, _ in model.named_parameters()]
    lw = torch.randn_like(f0)
    grads = torch.autograd.grad((f0 * lw).sum(), list(model.parameters()))
    good = True
    worst = 0.0
    for trial in range(3):
        vs = [torch.randn_like(p) for p in model.parameters()]
        eps = 1e-7  # small: segment max switches its argmax within larger steps
        with torch.no_grad():
            def loss_at(sign):
                for p, v in zip(model.parameters(), vs):
                    p.add_(sign * eps * v)
                m = model(coord32, feat, obj)
                for p, v in zip(model.parameters(), vs):
                    p.sub_(sign * eps * v)
                return (m * lw).sum().item()
            fd = (loss_at(1.0) - loss_at(-1.0)) / (2 * eps)
        an = sum((gr * v).sum().item() for gr, v in zip(grads, vs))
        rel = abs(fd - an) / max(abs(an), 1e-12)
        worst = max(worst, rel)
        good &= rel < 1e-6
    report(f"directional finite differences vs autograd over all {len(names)} parameters "
           "(train-mode BN, 3 directions)", good, f"worst rel {worst:.1e}")
    fc = model(coord32, feat, obj, checkpoint=True)
    gc = torch.autograd.grad((fc * lw).sum(), list(model.parameters()))
    report("checkpointed dense conv: same output and gradients",
           torch.allclose(fc, f0, atol=1e-12, rtol=0) and
           all(torch.allclose(a, b, atol=1e-9, rtol=1e-9) for a, b in zip(gc, grads)))
    model.eval()
    with torch.no_grad():
        fe = model(coord32, feat, obj)
        fq = model(coord32, feat, obj, decoder_quirk=False)
        fg = model(coord32, feat, obj, conv="gather")
        fs = model(coord32, feat, obj, deterministic=False, gen=torch.Generator().manual_seed(5))
    report("eval (running stats) and train (batch stats) outputs differ",
           (fe - f0).abs().max().item() > 1e-3, f"{(fe - f0).abs().max().item():.2f}")
    report("whole model: dense conv3d path == neighbour-table gather path (no shared voxels)",
           torch.allclose(fe, fg, atol=1e-10, rtol=0), f"{(fe - fg).abs().max().item():.1e}")
    report("the golden config detects a missing decoder quirk (CPE conv fed the full sum)",
           (fq - fe).abs().max().item() > 1e-3, f"max change {(fq - fe).abs().max().item():.3f}")
    report("the golden config's output depends on the order rows (objects span patches)",
           (fs - fe).abs().max().item() > 1e-3,
           f"shuffled rows: max change {(fs - fe).abs().max().item():.3f}")
    return ok


# --------------------------------------------------------------------------------------------
# --bench
# --------------------------------------------------------------------------------------------

def bench_batch(B, N, seed):
    """B objects of N points: 4 parts per object, points on the surfaces of random boxes centred
    at the origin and randomly rotated, object scaled so max |coord| = 1 (like RPF's
    normalisation). Shared voxels occur as in real data (they do not change the timing)."""
    rng = np.random.default_rng(seed)
    pcs, nrms = [], []
    for _ in range(B):
        counts = [int(N * f) for f in (0.4, 0.3, 0.2)]
        counts.append(N - sum(counts))
        pts, nr = [], []
        for n in counts:
            half = rng.uniform(0.15, 0.6, size=3)
            area = np.array([half[1] * half[2], half[0] * half[2], half[0] * half[1]])
            axis = rng.choice(3, size=n, p=area / area.sum())
            sign = rng.choice([-1.0, 1.0], size=n)
            p = rng.uniform(-1, 1, size=(n, 3)) * half
            p[np.arange(n), axis] = sign * half[axis]
            nn_ = np.zeros((n, 3))
            nn_[np.arange(n), axis] = sign
            qm, _ = np.linalg.qr(rng.standard_normal((3, 3)))
            pts.append(p @ qm.T)
            nr.append(nn_ @ qm.T)
        p = np.concatenate(pts)
        pcs.append(p / np.abs(p).max())
        nrms.append(np.concatenate(nr))
    return np.stack(pcs).astype(np.float32), np.stack(nrms).astype(np.float32)


def run_bench(config, points, batch, reps, warmup, threads, seed, batch_file, conv,
              cases, checkpoint):
    torch.set_num_threads(threads)
    cfg = PRESETS[config]
    model = randomize(PTv3(cfg), seed)
    if batch_file:
        b, _ = st_read(batch_file)
        pcs, nrm = b["pointclouds"], b["pointclouds_normals"]
    else:
        pcs, nrm = bench_batch(batch, points, seed + 1)
    B, N, _ = pcs.shape
    coord32, feat, obj = batch_inputs(pcs, nrm, torch.float32)
    g, _ = grid_coords(coord32, cfg["grid_size"])
    distinct = len(set(zip(obj.tolist(), map(tuple, g.tolist()))))
    gen = torch.Generator().manual_seed(seed + 2)
    model.train()  # flow training fine-tunes the encoder in train mode (BN batch stats)
    lw = torch.randn(B * N, cfg["dec_channels"][0])

    def forward():
        with torch.no_grad():
            model(coord32, feat, obj, deterministic=False, gen=gen, conv=conv)

    def train():
        model.zero_grad(set_to_none=True)
        out = model(coord32, feat, obj, deterministic=False, gen=gen, conv=conv,
                    checkpoint=checkpoint)
        (out * lw).sum().backward()

    res = {}
    for name, fn in (("forward", forward), ("train", train)):
        if name not in cases:
            continue
        for _ in range(warmup):
            fn()
        ms, cpu = [], []
        for _ in range(reps):
            t0, c0 = time.perf_counter(), time.process_time()
            fn()
            ms.append(1000.0 * (time.perf_counter() - t0))
            cpu.append(1000.0 * (time.process_time() - c0))
        res[name] = ms
        res[name + "_cpu"] = cpu
    line = {"impl": "pytorch", "case": f"{config}-b{B}-n{N}"}
    for name in ("forward", "train"):
        if name in res:
            line[f"{name}_ms"] = round(statistics.median(res[name]), 2)
    for name in ("forward", "train"):
        if name in res:
            line[f"{name}_runs_ms"] = [round(x, 2) for x in res[name]]
            line[f"{name}_cpu_ms"] = round(statistics.median(res[name + "_cpu"]), 2)
    line.update({
        "conv": conv + ("-checkpointed" if checkpoint and conv == "dense" else ""),
        "dtype": "float32", "threads": threads, "reps": reps,
        "warmup": warmup, "distinct_voxel_frac": round(distinct / (B * N), 4),
        "torch": torch.__version__, "load_avg_1m": round(os.getloadavg()[0], 2),
        "max_rss_mib": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1)})
    print(json.dumps(line), flush=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--golden", metavar="OUTDIR")
    ap.add_argument("--forward", nargs=3, metavar=("WEIGHTS", "BATCH", "OUT"))
    ap.add_argument("--train-mode", action="store_true", help="--forward with BN batch stats")
    ap.add_argument("--check-names", nargs="?", const="", metavar="LISTING")
    ap.add_argument("--selftest", action="store_true")
    ap.add_argument("--bench", action="store_true")
    ap.add_argument("--config", default="official", choices=("official", "small"))
    ap.add_argument("--points", type=int, default=5000)
    ap.add_argument("--batch", type=int, default=1)
    ap.add_argument("--reps", type=int, default=1)
    ap.add_argument("--warmup", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--batch-file", help="--bench on this batch safetensors instead")
    ap.add_argument("--conv", choices=("dense", "gather"), default="dense",
                    help="--bench/--forward: sparse conv as dense conv3d (the baseline) or as a "
                         "gather-GEMM over the neighbour table (rule R1 for shared voxels)")
    ap.add_argument("--cases", default="forward,train", help="--bench: forward,train")
    ap.add_argument("--checkpoint-conv", action="store_true",
                    help="--bench: recompute dense conv boxes in backward (batch 8 memory)")
    ap.add_argument("--seed", type=int, default=20251213)
    ap.add_argument("--dtype", choices=("float32", "float64"), default="float64")
    a = ap.parse_args()
    try:
        if a.golden:
            run_golden(a.golden, a.seed)
        elif a.forward:
            run_forward(*a.forward, getattr(torch, a.dtype), a.train_mode, a.conv)
        elif a.check_names is not None:
            listing = a.check_names or os.path.join(
                os.path.dirname(os.path.abspath(__file__)), "..", "..", "shared", "docs",
                "ptv3-state-dict.txt")
            sys.exit(0 if check_names(listing) else 1)
        elif a.selftest:
            sys.exit(0 if selftest() else 1)
        elif a.bench:
            if a.points < 2 or a.batch < 1 or a.reps < 1:
                sys.exit("--bench: need --points >= 2, --batch >= 1, --reps >= 1")
            cases = [c for c in a.cases.split(",") if c]
            if not cases or any(c not in ("forward", "train") for c in cases):
                sys.exit("--cases: a comma list of forward, train")
            run_bench(a.config, a.points, a.batch, a.reps, a.warmup, a.threads, a.seed,
                      a.batch_file, a.conv, cases, a.checkpoint_conv)
        else:
            ap.print_help()
            sys.exit(2)
    except (ValueError, RuntimeError, OSError, KeyError) as e:
        sys.exit(f"ptv3_reference.py: error: {e}")


if __name__ == "__main__":
    main()
