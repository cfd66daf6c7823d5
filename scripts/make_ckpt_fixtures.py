#!/usr/bin/python3
"""Writes the torch.save checkpoints of tests/data/ckpt_* exactly as Lightning and RPF write them,
and the expected outputs of our PyTorch references on them.

The checkpoints hold the whole dict a Lightning 2.5 Trainer saves for RPF's modules
(lightning/pytorch/trainer/connectors/checkpoint_connector.py::dump_checkpoint and
rectified_point_flow/modeling.py::on_save_checkpoint): state_dict (an OrderedDict with its
_metadata), epoch, global_step, pytorch-lightning_version, loops, callbacks (ModelCheckpoint
state with tensors), optimizer_states (a real AdamW state), lr_schedulers (a real MultiStepLR /
CosineAnnealingWarmRestarts state; MultiStepLR holds a collections.Counter), the MixedPrecision
scaler state and, for the flow model, rng_state (Python's random state, numpy's state as an
ndarray, the torch CPU generator state and per-GPU generator states as ByteTensors). The full
checkpoint is saved through a file object as Lightning does (archive folder "archive"), the
pretraining one through a path (folder = the file stem).

Files (run from anywhere; writes into tests/data unless --out):
  ckpt_full.ckpt            full RPF model, tiny: DiT width 64 with 2 heads (head dim 32), PTv3
                            with 8-channel one-head stages (head dim 8); keys flow_model.*,
                            feature_extractor.{encoder,norm,overlap_head}.*
  ckpt_full_encoder.json    its PTv3 config under the official constructor names
                            (the heads, patch sizes and grid size no shape holds)
  ckpt_pretrain.ckpt        encoder pretraining checkpoint of the same PTv3: encoder.*, norm.*,
                            overlap_head.*
  ckpt_batch.safetensors    the model-forward batch (as `rpf debug model-forward` takes it)
  ckpt_expected.safetensors features (PTv3 eval mode, orders as listed), velocity (DiT on those
                            features), overlap_logits (norm + overlap head), all computed in
                            float64 from the float32 weights and stored float32 (and _f64)
  ckpt_dtypes.pt            tensors of every supported dtype, non-contiguous, shared storages,
                            expanded, empty, scalar; ckpt_dtypes_legacy.pt the same in the
                            pre-1.6 format; ckpt_dtypes_expected.safetensors their values
  ckpt_zip64.pt             ckpt_dtypes.pt re-packed as PyTorch >= 2.1 writes (byteorder record,
                            .data/serialization_id, another folder name) with data descriptors
                            and ZIP64 extra fields; ckpt_bigendian.pt the same saying 'big'
  ckpt_evil.ckpt            a pretraining checkpoint whose callbacks would create a file, run a
                            shell command, exec code and import a module when unpickled by
                            Python (verified here with torch.load in a scratch folder), with a
                            clean state_dict; ckpt_evil_state.ckpt: a state_dict entry that is
                            such a call
Run with Debian's /usr/bin/python3 (python3-torch).
"""

import argparse
import builtins
import collections
import importlib
import io
import json
import os
import random
import shutil
import sys
import tempfile
import zipfile

import numpy as np
import torch
import torch.nn as nn

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import dit_reference as dit  # noqa: E402
import ptv3_reference as ptv3  # noqa: E402

# The tiny configs. PTv3: 8-channel one-head stages (head dim 8), mlp_ratio 2 (inferred from the
# shapes), grid 0.05 and these patch sizes (not in any shape: ckpt_full_encoder.json). The
# decoder's patch sizes differ from the encoder's on purpose: the decoder reuses the layout its
# encoder stage cached (ptv3-encoder.md §2.6, §3.1), so they only reach flash as max_seqlen (larger
# here, so that the official behaviour is well defined).
PTV3 = dict(
    in_channels=6, enc_depths=[1, 1, 2], enc_channels=[8, 8, 8], enc_num_head=[1, 1, 1],
    enc_patch_size=[32, 32, 16], dec_depths=[1, 1], dec_channels=[8, 8], dec_num_head=[1, 1],
    dec_patch_size=[64, 64], mlp_ratio=2, grid_size=0.05, order=list(ptv3.ORDERS), drop_path=0.3)
DIT = dict(in_dim=8, embed_dim=64, num_layers=1, num_heads=2)  # head dim 32
# --variant released-heads: the head dims of the released model (PTv3 16, DiT 64), same layout.
RELEASED_HEADS = (dict(PTV3, enc_channels=[16, 16, 16], dec_channels=[16, 16]),
                  dict(DIT, in_dim=16, num_heads=1))
OVERLAP_HIDDEN = 16


class PointCloudEncoder(nn.Module):
    """The parameter layout of rectified_point_flow/encoder/point_cloud_encoder.py."""

    def __init__(self, encoder, feat_dim):
        super().__init__()
        self.encoder = encoder
        self.norm = nn.LayerNorm(feat_dim)
        self.overlap_head = nn.Sequential(nn.Linear(feat_dim, OVERLAP_HIDDEN), nn.ReLU(inplace=True),
                                          nn.Linear(OVERLAP_HIDDEN, 1), nn.Flatten(0, 1))


class RectifiedPointFlow(nn.Module):
    """The module order of rectified_point_flow/modeling.py (feature_extractor, flow_model)."""

    def __init__(self, feature_extractor, flow_model):
        super().__init__()
        self.feature_extractor = feature_extractor
        self.flow_model = flow_model


def progress(n):
    return {"total": {"ready": n, "completed": n, "started": n, "processed": n},
            "current": {"ready": n % 7, "completed": n % 7, "started": n % 7, "processed": n % 7}}


def loops_state(steps, epoch):
    optim = {"optimizer": {"step": {"total": {"ready": steps, "completed": steps},
                                    "current": {"ready": 3, "completed": 3}},
                           "zero_grad": progress(steps)}}
    return {
        "fit_loop": {
            "state_dict": {},
            "epoch_loop.state_dict": {"_batches_that_stepped": steps},
            "epoch_loop.batch_progress": dict(progress(steps), is_last_batch=False),
            "epoch_loop.scheduler_progress": {"total": {"ready": epoch, "completed": epoch},
                                              "current": {"ready": 0, "completed": 0}},
            "epoch_loop.automatic_optimization.state_dict": {},
            "epoch_loop.automatic_optimization.optim_progress": optim,
            "epoch_loop.manual_optimization.state_dict": {},
            "epoch_loop.manual_optimization.optim_step_progress": {
                "total": {"ready": 0, "completed": 0}, "current": {"ready": 0, "completed": 0}},
            "epoch_loop.val_loop.state_dict": {},
            "epoch_loop.val_loop.batch_progress": dict(progress(40), is_last_batch=True),
            "epoch_progress": progress(epoch),
        },
        "validate_loop": {"state_dict": {}, "batch_progress": dict(progress(0), is_last_batch=False)},
        "test_loop": {"state_dict": {}, "batch_progress": dict(progress(0), is_last_batch=False)},
        "predict_loop": {"state_dict": {}, "batch_progress": progress(0)},
    }


def callbacks_state(monitor):
    key = ("ModelCheckpoint{'monitor': '%s', 'mode': 'min', 'every_n_train_steps': 0, "
           "'every_n_epochs': 1, 'train_time_interval': None}" % monitor)
    best = "./output/RPF_base_main/epoch-1990.ckpt"
    return {
        key: {"monitor": monitor, "best_model_score": torch.tensor(0.01234),
              "best_model_path": best, "current_score": torch.tensor(0.01301),
              "dirpath": "./output/RPF_base_main", "best_k_models": {best: torch.tensor(0.01234)},
              "kth_best_model_path": best, "kth_value": torch.tensor(0.01234),
              "last_model_path": "./output/RPF_base_main/last.ckpt"},
        "LearningRateMonitor": {},
    }


def optimizer_and_scheduler(model, milestones, seed):
    """A real AdamW state after two steps on a few parameters (the others had no gradient, as
    with frozen parameters), and the scheduler the official config builds."""
    params = list(model.parameters())
    opt = torch.optim.AdamW(params, lr=1e-4, betas=(0.95, 0.999), weight_decay=1e-6, eps=1e-8)
    sched = (torch.optim.lr_scheduler.MultiStepLR(opt, milestones=milestones, gamma=0.5)
             if milestones else
             torch.optim.lr_scheduler.CosineAnnealingWarmRestarts(opt, T_0=100))
    g = torch.Generator().manual_seed(seed)
    saved = [p.detach().clone() for p in params]
    for _ in range(2):
        opt.zero_grad()
        for p in params[-3:]:
            p.grad = torch.randn(p.shape, generator=g)
        opt.step()
        sched.step()
    with torch.no_grad():  # the weights stay those of the golden files
        for p, s in zip(params, saved):
            p.copy_(s)
    return [opt.state_dict()], [sched.state_dict()]


def rng_state(seed):
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
    random.random(), np.random.rand(3), torch.rand(3)
    cuda = [torch.tensor(list(range(8 * i, 8 * i + 16)), dtype=torch.uint8) for i in range(2)]
    return {"python": random.getstate(), "numpy": np.random.get_state(),
            "torch_cpu": torch.get_rng_state(), "torch_cuda": cuda}


def lightning_dict(module, milestones, seed, epoch, steps, monitor, with_rng):
    opt, sched = optimizer_and_scheduler(module, milestones, seed)
    ck = {
        "epoch": epoch,
        "global_step": steps,
        "pytorch-lightning_version": "2.5.2",
        "state_dict": module.state_dict(),
        "loops": loops_state(steps, epoch),
        "callbacks": callbacks_state(monitor),
        "optimizer_states": opt,
        "lr_schedulers": sched,
        "MixedPrecision": {"scale": 65536.0, "growth_factor": 2.0, "backoff_factor": 0.5,
                           "growth_interval": 2000, "_growth_tracker": 17},
    }
    if with_rng:
        ck["rng_state"] = rng_state(seed)
    return ck


def save_via_file_object(obj, path):
    with open(path, "wb") as f:  # as lightning.fabric.utilities.cloud_io._atomic_save
        torch.save(obj, f)


# --------------------------------------------------------------------------------------------
# The model fixtures
# --------------------------------------------------------------------------------------------

def model_batch(seed):
    batch, depth = ptv3.make_golden_batch(PTV3, seed)
    B, N, _ = batch["pointclouds"].shape
    g = torch.Generator().manual_seed(seed + 7)
    ppp = batch["points_per_part"]
    anchor = np.zeros((B, N), dtype=bool)
    for b in range(B):  # the anchor is the largest part
        counts = [int(c) for c in ppp[b] if c > 0]
        a = int(np.argmax(counts))
        s = sum(counts[:a])
        anchor[b, s:s + counts[a]] = True
    batch["x_t"] = torch.randn(B, N, 3, generator=g).numpy()
    batch["timesteps"] = np.array([0.37, 0.82], dtype=np.float32)[:B]
    batch["scales"] = np.array([0.9, 1.35], dtype=np.float32)[:B]
    batch["anchor_indices"] = anchor
    return batch, depth


def write_model_fixtures(out, seed):
    torch.manual_seed(seed)
    enc = ptv3.randomize(ptv3.PTv3(PTV3), seed)
    fe = PointCloudEncoder(enc, PTV3["dec_channels"][0])
    with torch.no_grad():
        g = torch.Generator().manual_seed(seed + 1)
        fe.norm.weight.copy_(0.8 + 0.4 * torch.rand(fe.norm.weight.shape, generator=g))
        fe.norm.bias.copy_(0.1 * torch.randn(fe.norm.bias.shape, generator=g))
        for m in (fe.overlap_head[0], fe.overlap_head[2]):
            m.weight.uniform_(-0.5, 0.5, generator=g)
            m.bias.uniform_(-0.2, 0.2, generator=g)
    flow = dit.make_weights(DIT, seed + 2)
    model = RectifiedPointFlow(fe, flow)
    for p in model.parameters():  # the file holds float32, as the official ones
        p.data = p.data.float()

    full = lightning_dict(model, [1000, 1200, 1400, 1600, 1800], seed, 1999, 287000,
                          "val/overall/object_chamfer", True)
    save_via_file_object(full, os.path.join(out, "ckpt_full.ckpt"))
    pre = lightning_dict(fe, None, seed + 3, 599, 41000, "val/f1", False)
    torch.save(pre, os.path.join(out, "ckpt_pretrain.ckpt"))
    with open(os.path.join(out, "ckpt_full_encoder.json"), "w") as f:
        json.dump({k: PTV3[k] for k in ("enc_num_head", "enc_patch_size", "dec_num_head",
                                         "dec_patch_size", "grid_size", "order")}, f)
        f.write("\n")

    # Expected outputs in float64 from the float32 weights.
    batch, depth = model_batch(seed + 4)
    dit.st_write(os.path.join(out, "ckpt_batch.safetensors"), batch,
                 {"generator": "scripts/make_ckpt_fixtures.py"})
    enc64 = ptv3.PTv3(PTV3).double()
    enc64.load_state_dict({k: v.double() if v.is_floating_point() else v
                           for k, v in enc.state_dict().items()})
    enc64.eval()
    flow64 = dit.PointCloudDiT(**DIT).double()
    flow64.load_state_dict({k: v.double() for k, v in flow.state_dict().items()})
    pcs, nrm = batch["pointclouds"], batch["pointclouds_normals"]
    B, N, _ = pcs.shape
    coord32, feat, obj = ptv3.batch_inputs(pcs, nrm, torch.float64)
    with torch.no_grad():
        f = enc64(coord32, feat, obj, deterministic=True).reshape(B, N, -1)
        h = torch.nn.functional.layer_norm(f, (f.shape[-1],), fe.norm.weight.double(),
                                           fe.norm.bias.double(), 1e-5)
        w0, b0 = fe.overlap_head[0].weight.double(), fe.overlap_head[0].bias.double()
        w2, b2 = fe.overlap_head[2].weight.double(), fe.overlap_head[2].bias.double()
        logits = (torch.relu(h @ w0.T + b0) @ w2.T + b2)[..., 0]
        t64 = lambda k: torch.from_numpy(np.asarray(batch[k])).double()  # noqa: E731
        v = flow64(t64("x_t"), t64("timesteps"), f, t64("pointclouds"),
                   t64("pointclouds_normals"), t64("scales"),
                   torch.from_numpy(batch["anchor_indices"]),
                   torch.from_numpy(batch["points_per_part"]))
    dit.st_write(os.path.join(out, "ckpt_expected.safetensors"),
                 {"features": f.float(), "velocity": v.float(), "overlap_logits": logits.float(),
                  "features_f64": f, "velocity_f64": v},
                 {"generator": "scripts/make_ckpt_fixtures.py",
                  "note": "PTv3 eval mode (BN running statistics), orders as listed (no shuffle); "
                          "DiT on those features; float64 from the float32 weights",
                  "ptv3_config": json.dumps(PTV3), "dit_config": json.dumps(DIT),
                  "depth": str(depth)})
    return fe


# --------------------------------------------------------------------------------------------
# Dtypes, strides, shared storages; legacy and PyTorch 2.x layouts
# --------------------------------------------------------------------------------------------

def dtype_tensors(seed):
    g = torch.Generator().manual_seed(seed)
    base = torch.randn(6, 5, generator=g)
    shared = torch.randn(40, generator=g)
    t = collections.OrderedDict()
    t["f32"] = torch.randn(3, 4, generator=g)
    t["f32_transposed"] = base.t()                    # non-contiguous
    t["f32_sliced"] = base[1:5:2, 1:4]                # offset and strides
    t["f16"] = torch.randn(2, 3, generator=g).half()
    t["bf16"] = torch.randn(7, generator=g).bfloat16()
    t["f64"] = torch.randn(2, 2, generator=g).double()
    t["i64"] = torch.tensor([[-3, 2 ** 40], [7, 0]], dtype=torch.int64)
    t["i32"] = torch.tensor([-5, 6, 2 ** 30], dtype=torch.int32)
    t["u8"] = torch.tensor([0, 255, 17], dtype=torch.uint8)
    t["bool"] = torch.tensor([True, False, True, True])
    t["scalar_i64"] = torch.tensor(42)
    t["empty"] = torch.zeros(0, 3)
    t["shared_a"] = shared[:10]                       # three views of one storage
    t["shared_b"] = shared[10:30].view(4, 5)
    t["shared_c"] = shared[5:40:5]
    t["expanded"] = torch.randn(1, 3, generator=g).expand(4, 3)  # stride 0
    return t


def repack_like_torch2(src, dst, folder, byteorder):
    """The records of src under another folder, with the byteorder and serialization-id
    records of PyTorch >= 2.1, written through a non-seekable stream (data descriptors) with
    ZIP64 local extra fields."""
    class Stream(io.RawIOBase):
        def __init__(self, f):
            self.f = f

        def writable(self):
            return True

        def write(self, b):
            return self.f.write(b)

    with zipfile.ZipFile(src) as zin, open(dst, "wb") as raw:
        names = zin.namelist()
        old = names[0].split("/")[0]
        with zipfile.ZipFile(Stream(raw), "w", compression=zipfile.ZIP_STORED) as zout:
            recs = [(n.replace(old + "/", folder + "/", 1), zin.read(n)) for n in names
                    if not n.endswith("/version")]
            recs.insert(1, (folder + "/byteorder", byteorder.encode()))
            recs.append((folder + "/.data/version", b"3\n"))
            recs.append((folder + "/.data/serialization_id", b"1234567890123456789012345678901234567890"))
            for n, data in recs:
                with zout.open(zipfile.ZipInfo(n), "w", force_zip64=True) as w:
                    w.write(data)


def write_dtype_fixtures(out, seed):
    t = dtype_tensors(seed)
    obj = {"state_dict": t, "epoch": 3, "note": "dtypes"}
    torch.save(obj, os.path.join(out, "ckpt_dtypes.pt"))
    torch.save(obj, os.path.join(out, "ckpt_dtypes_legacy.pt"), _use_new_zipfile_serialization=False)
    exp = {}
    for k, v in t.items():
        c = v.contiguous()
        exp[k] = c.float() if c.dtype in (torch.float16, torch.bfloat16) else c
    dit.st_write(os.path.join(out, "ckpt_dtypes_expected.safetensors"), exp,
                 {"generator": "scripts/make_ckpt_fixtures.py",
                  "note": "contiguous values; f16 and bf16 widened to float32 (exact)"})
    repack_like_torch2(os.path.join(out, "ckpt_dtypes.pt"), os.path.join(out, "ckpt_zip64.pt"),
                       "model-v2", "little")
    repack_like_torch2(os.path.join(out, "ckpt_dtypes.pt"), os.path.join(out, "ckpt_bigendian.pt"),
                       "archive", "big")
    for name in ("ckpt_dtypes.pt", "ckpt_dtypes_legacy.pt", "ckpt_zip64.pt"):
        back = torch.load(os.path.join(out, name))["state_dict"]
        for k, v in t.items():
            assert torch.equal(back[k], v), (name, k)


# --------------------------------------------------------------------------------------------
# Hostile pickles
# --------------------------------------------------------------------------------------------

MARKERS = ("rpf-pwned-system", "rpf-pwned-open", "rpf-pwned-exec")


class Call:
    """Pickles as a call of fn(*args): what a hostile checkpoint embeds."""

    def __init__(self, fn, *args):
        self.fn, self.args = fn, args

    def __reduce__(self):
        return self.fn, self.args


def evil_payloads():
    return {
        "shell": Call(os.system, "touch " + MARKERS[0]),
        "file": Call(builtins.open, MARKERS[1], "w"),
        "exec": Call(builtins.exec, "open('%s', 'w').close()" % MARKERS[2]),
        "import": Call(importlib.import_module, "colorsys"),
    }


def write_evil_fixtures(out, fe, seed):
    pre = lightning_dict(fe, None, seed, 5, 600, "val/f1", False)
    pre["callbacks"]["EvilCallback"] = evil_payloads()
    p1 = os.path.join(out, "ckpt_evil.ckpt")
    torch.save(pre, p1)
    sd = fe.state_dict()
    bad = {"state_dict": collections.OrderedDict((k, sd[k]) for k in list(sd)[:3]), "epoch": 1}
    bad["state_dict"]["norm.weight"] = Call(os.system, "touch " + MARKERS[0])
    p2 = os.path.join(out, "ckpt_evil_state.ckpt")
    torch.save(bad, p2)
    # Proof that the payloads are live: Python's unpickler runs them.
    cwd = os.getcwd()
    scratch = tempfile.mkdtemp()
    try:
        os.chdir(scratch)
        sys.modules.pop("colorsys", None)
        torch.load(p1, weights_only=False) if "weights_only" in torch.load.__code__.co_varnames \
            else torch.load(p1)
        made = sorted(os.listdir(scratch))
        assert made == sorted(MARKERS), made
        assert "colorsys" in sys.modules
    finally:
        os.chdir(cwd)
        shutil.rmtree(scratch)
    print(f"{p1}: torch.load ran all payloads (created {len(MARKERS)} files, imported colorsys)")


# --------------------------------------------------------------------------------------------
# Plain values pickled with every protocol, and their canonical JSON (pickle-machine tests)
# --------------------------------------------------------------------------------------------

def pickle_values():
    shared = [1, "two"]
    return {
        "ints": [0, 1, -1, 255, 256, 65535, 65536, -129, -2 ** 31, 2 ** 31 - 1, 2 ** 31,
                 2 ** 63 - 1, -2 ** 63, 10 ** 20, -(10 ** 30)],
        "floats": [0.0, -0.0, 0.5, -1.25e-300, 1e300, 3.141592653589793, float("inf"),
                   float("-inf")],
        "strings": ["", "plain", "quote ' and \" and \\ backslash", "new\nline\ttab",
                    "latin é ñ", "euro \u20ac", "emoji \U0001F600", "x" * 300],
        "bytes": [b"", b"\x00\x01\xff", bytes(range(256)), b"y" * 300],
        "tuples": [(), (1,), (1, 2), (1, 2, 3), (1, 2, 3, 4), ((), ((),))],
        "containers": [None, True, False, [], {}, {"k": [1, {"n": None}]}, {1: "int key"},
                       {(1, 2): "tuple key"}, {3, 4}, frozenset([5]), shared, shared],
        "ordered": collections.OrderedDict([("b", 1), ("a", 2)]),
    }


def canonical(v):
    """The JSON form the C++ test builds from our pickle machine's values."""
    if v is None or isinstance(v, bool):
        return v
    if isinstance(v, int):
        return v if -2 ** 63 <= v < 2 ** 63 else {"bigint": True}
    if isinstance(v, float):
        return v if v == v and abs(v) != float("inf") else {"float": repr(v)}
    if isinstance(v, str):
        return v
    if isinstance(v, bytes):
        return {"bytes": v.hex()}
    if isinstance(v, tuple):
        return {"tuple": [canonical(x) for x in v]}
    if isinstance(v, list):
        return [canonical(x) for x in v]
    if isinstance(v, frozenset):
        return {"frozenset": [canonical(x) for x in v]}
    if isinstance(v, set):
        return {"set": [canonical(x) for x in v]}
    if isinstance(v, dict):
        return {"dict": [[canonical(k), canonical(x)] for k, x in v.items()]}
    raise TypeError(type(v))


def write_pickle_fixture(out):
    import pickle
    v = pickle_values()
    t = {f"protocol{p}": np.frombuffer(pickle.dumps(v, protocol=p), dtype=np.uint8).copy()
         for p in range(6)}
    dit.st_write(os.path.join(out, "ckpt_pickles.safetensors"), t,
                 {"generator": "scripts/make_ckpt_fixtures.py",
                  "expected": json.dumps(canonical(v), ensure_ascii=False),
                  "note": "protocolN: pickle.dumps(values, protocol=N) (U8); expected: the values "
                          "in canonical JSON (tuple/set/frozenset/dict/bytes as tagged objects; "
                          "ints beyond int64 as {bigint: true}; inf as {float: repr})"})


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=os.path.join(os.path.dirname(os.path.abspath(__file__)),
                                                  "..", "tests", "data"))
    ap.add_argument("--seed", type=int, default=20251111)
    ap.add_argument("--variant", choices=("narrow", "released-heads"), default="narrow",
                    help="narrow (the committed files): PTv3 head dim 8, DiT head dim 32")
    args = ap.parse_args()
    if args.variant == "released-heads":
        global PTV3, DIT
        PTV3, DIT = RELEASED_HEADS
    torch.set_num_threads(2)
    os.makedirs(args.out, exist_ok=True)
    fe = write_model_fixtures(args.out, args.seed)
    write_dtype_fixtures(args.out, args.seed + 10)
    write_evil_fixtures(args.out, fe, args.seed + 20)
    write_pickle_fixture(args.out)
    for n in sorted(os.listdir(args.out)):
        if n.startswith("ckpt_"):
            print(f"{n}: {os.path.getsize(os.path.join(args.out, n))} bytes")


if __name__ == "__main__":
    main()
