"""rpfcl (the Python package over librpf) on PoCL with Debian's python3-numpy.

Run by ctest (capi_python) with RPF_LIBRARY (the built librpf), PYTHONPATH (host/capi/python),
RPF_CLI (the built rpf), RPF_LAYOUT (tests/capi/layout.c built) and RPF_SHIPPED_MODEL.
"""
import ctypes
import json
import math
import os
import subprocess
import sys
import tempfile
import threading
import unittest

import numpy as np

import rpfcl
from rpfcl import _lib

MODEL = os.environ["RPF_SHIPPED_MODEL"]


def split_cylinder(n, seed, r=0.6, h=0.8):
    """Two halves of a cylinder split at y = 0, each turned about y and shifted."""
    g = np.random.default_rng(seed)
    parts = []
    for part, (turn, shift) in enumerate([(-0.3, -0.4), (0.7, 1.5)]):
        a = 2 * math.pi * g.random(n)
        y = (0.0 if part else -h) + h * g.random(n)
        x, z = r * np.cos(a), r * np.sin(a)
        c, s = math.cos(turn), math.sin(turn)
        parts.append(np.stack([c * x + s * z + shift, y, -s * x + c * z], 1).astype(np.float32))
    return parts


def write_ply(path, pts):
    with open(path, "w") as f:
        f.write("ply\nformat ascii 1.0\nelement vertex %d\nproperty float x\nproperty float y\n"
                "property float z\nend_header\n" % len(pts))
        for p in pts:
            f.write("%.9g %.9g %.9g\n" % tuple(float(v) for v in p))


_MODEL = None


def model():
    global _MODEL
    if _MODEL is None:
        _MODEL = rpfcl.Model(MODEL)
    return _MODEL


class Layout(unittest.TestCase):
    def test_ctypes_structs_match_the_c_header(self):
        out = json.loads(subprocess.check_output([os.environ["RPF_LAYOUT"]]))
        self.assertEqual(out["abi"], _lib.ABI_VERSION)
        self.assertEqual(rpfcl.abi_version(), _lib.ABI_VERSION)
        self.assertEqual(set(out["structs"]), set(_lib.STRUCTS))
        for name, c in out["structs"].items():
            py = _lib.STRUCTS[name]
            self.assertEqual(ctypes.sizeof(py), c["sizeof"], name)
            self.assertEqual([f[0] for f in py._fields_], list(c["fields"]), name)
            for field, off in c["fields"].items():
                self.assertEqual(getattr(py, field).offset, off, "%s.%s" % (name, field))


class Api(unittest.TestCase):
    def test_devices(self):
        d = rpfcl.devices()
        self.assertGreaterEqual(len(d), 1)
        self.assertEqual(sum(x["default"] for x in d), 1)
        self.assertEqual(set(d[0]), {"index", "name", "platform", "type", "global_mem_bytes",
                                     "compute_units", "default"})

    def test_default_model_and_shapes(self):
        m = rpfcl.Model()  # the shipped model, found next to librpf (build/share/rpf)
        self.assertGreater(m.num_points, 0)
        self.assertEqual(m.max_parts, 64)
        parts = split_cylinder(100, 1)
        res = m.assemble(parts, hypotheses=3, steps=2, seed=4)
        self.assertEqual(res.poses.shape, (3, 2, 4, 4))
        self.assertEqual(res.poses.dtype, np.float64)
        self.assertEqual(res.scores.shape, (3,))
        self.assertTrue(np.all(np.diff(res.scores) >= 0))
        for T in res.poses.reshape(-1, 4, 4):
            np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-9)
            np.testing.assert_array_equal(T[3], [0, 0, 0, 1])
        again = m.assemble([p.astype(np.float64) for p in parts], hypotheses=3, steps=2, seed=4)
        np.testing.assert_array_equal(again.poses, res.poses)  # float64 in: converted, same

    def test_same_poses_as_the_cli(self):
        parts = split_cylinder(140, 6)
        with tempfile.TemporaryDirectory() as t:
            files = []
            for i, p in enumerate(parts):
                files.append(os.path.join(t, "%s.ply" % "ab"[i]))
                write_ply(files[-1], p)
            args = ["--steps", "3", "--seed", "8", "--generations", "2", "--no-preview", "--ckpt", MODEL]
            subprocess.check_call([os.environ["RPF_CLI"], "assemble"] + files + ["--out", t + "/asm"] + args,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            with open(t + "/asm/poses.json") as f:
                j = json.load(f)
            res = model().assemble(parts, hypotheses=2, steps=3, seed=8)
            for k in range(2):
                self.assertAlmostEqual(j["hypotheses"][k]["score"], res.scores[k], places=12)
                for i in range(2):
                    np.testing.assert_allclose(np.array(j["hypotheses"][k]["parts"][i]["transform"]),
                                               res.poses[k, i], rtol=0, atol=1e-12)
            subprocess.check_call([os.environ["RPF_CLI"], "register"] + files + ["--out", t + "/reg"] + args,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            with open(t + "/reg/registration.json") as f:
                rj = json.load(f)
            T, full = model().register(parts[0], parts[1], seed=8, steps=3, hypotheses=2, full=True)
            np.testing.assert_allclose(np.array(rj["T_target_source"]), T, rtol=0, atol=1e-12)
            np.testing.assert_array_equal(full.poses[:, 1], np.broadcast_to(np.eye(4), (2, 4, 4)))
            self.assertEqual(T.shape, (4, 4))

    def test_own_sampler(self):
        m = model()
        parts = split_cylinder(150, 4)
        lat = m.encode(parts, seed=21)
        n = lat.num_points
        self.assertEqual(lat.condition.shape, (n, 3))
        self.assertTrue(lat.anchor.any() and not lat.anchor.all())
        noise = np.random.default_rng(5).normal(size=(n, 3)).astype(np.float32)
        x, steps = noise.copy(), 3
        dt = np.float32(1.0 / steps)
        for s in range(steps):
            if not m.anchor_free:
                x[lat.anchor] = lat.condition[lat.anchor]
            v = lat.velocity(x, np.float32(1.0) - np.float32(s) * dt)
            self.assertEqual(v.shape, (n, 3))
            x = (x + (-dt) * v).astype(np.float32)
        if not m.anchor_free:
            x[lat.anchor] = lat.condition[lat.anchor]
        poses, score = lat.fit_poses(x)
        res = m.assemble(parts, steps=steps, seed=21, noise=noise[None])
        np.testing.assert_allclose(poses, res.poses[0], rtol=0, atol=2e-5)
        self.assertAlmostEqual(score, res.scores[0], places=6)
        vb = lat.velocity(np.stack([x, x]), [0.5, 0.5])
        np.testing.assert_array_equal(vb[0], vb[1])

    def test_gil_released_during_calls(self):
        m = model()
        parts = split_cylinder(100, 2)
        count = [0]
        stop = threading.Event()

        def spin():
            while not stop.is_set():
                count[0] += 1

        th = threading.Thread(target=spin)
        th.start()
        try:
            c0 = count[0]
            m.assemble(parts, steps=6, seed=1)
            c1 = count[0]
        finally:
            stop.set()
            th.join()
        self.assertGreater(c1 - c0, 1000, "another Python thread did not run during the call")

    def test_progress_and_abort(self):
        seen = []
        model().assemble(split_cylinder(80, 3), steps=3, progress=lambda d, t: seen.append((d, t)))
        self.assertEqual(seen, [(1, 3), (2, 3), (3, 3)])
        with self.assertRaises(rpfcl.Error) as e:
            model().assemble(split_cylinder(80, 3), steps=3, progress=lambda d, t: d < 2)
        self.assertEqual(e.exception.status_name, "RPF_ERR_ABORTED")


class BadInput(unittest.TestCase):
    def before_the_call(self, fn, text):
        with self.assertRaises(rpfcl.Error) as e:
            fn()
        self.assertIsNone(e.exception.status, "caught by the library, not before the call")
        self.assertIn(text, str(e.exception))

    def from_the_library(self, fn, status, text):
        with self.assertRaises(rpfcl.Error) as e:
            fn()
        self.assertEqual(e.exception.status_name, status)
        self.assertIn(text, str(e.exception))

    def test_shapes_and_dtypes(self):
        m = model()
        a, b = split_cylinder(50, 1)
        self.before_the_call(lambda: m.assemble([a, b[:, :2]]), "parts[1]: shape (50, 2)")
        self.before_the_call(lambda: m.assemble([a, b.reshape(-1)]), "parts[1]: shape (150,)")
        self.before_the_call(lambda: m.assemble([a, b.astype(np.complex64)]), "parts[1]: dtype complex64")
        self.before_the_call(lambda: m.assemble([a, np.array([["x", "y", "z"]])]), "parts[1]: dtype")
        self.before_the_call(lambda: m.assemble([a, np.zeros((0, 3))]), "parts[1]: no points")
        self.before_the_call(lambda: m.assemble([a]), "at least 2 parts")
        self.before_the_call(lambda: m.assemble(a), "a list of (n, 3) arrays")
        self.before_the_call(lambda: m.assemble([a] * 65), "65 parts are more than the model takes (64)")
        self.before_the_call(lambda: m.assemble([a, b], normals=[a]), "normals: 1 arrays for 2 parts")
        self.before_the_call(lambda: m.assemble([a, b], normals=[a, b[:10]]), "normals[1]: shape (10, 3)")
        self.before_the_call(lambda: m.assemble([a, b], hypotheses="2"), "hypotheses")
        self.before_the_call(lambda: m.assemble([a, b], integrator="rk3"), "integrator")
        self.before_the_call(lambda: m.register(a, b[:, :1]), "target: shape (50, 1)")
        self.before_the_call(lambda: rpfcl.Model(device=-2), "device")

    def test_library_errors(self):
        m = model()
        a, b = split_cylinder(50, 1)
        bad = b.copy()
        bad[3, 1] = np.nan
        self.from_the_library(lambda: m.assemble([a, bad]), "RPF_ERR_BAD_INPUT", "part 1 has a NaN or infinite coordinate")
        bad[3, 1] = np.inf
        self.from_the_library(lambda: m.register(a, bad), "RPF_ERR_BAD_INPUT", "the target has a NaN or infinite")
        self.from_the_library(lambda: m.assemble([a, b], hypotheses=0), "RPF_ERR_INVALID_ARGUMENT", "n_hypotheses")
        self.from_the_library(lambda: rpfcl.Model("/nonexistent/model.safetensors"), "RPF_ERR_NOT_FOUND",
                              "/nonexistent/model.safetensors")
        with tempfile.NamedTemporaryFile(suffix=".safetensors") as f:
            f.write(b"garbage, not a model")
            f.flush()
            self.from_the_library(lambda: rpfcl.Model(f.name), "RPF_ERR_BAD_MODEL", f.name)
        self.from_the_library(lambda: rpfcl.Model(device=999), "RPF_ERR_DEVICE", "999")


if __name__ == "__main__":
    r = unittest.main(exit=False, verbosity=2).result
    sys.exit(0 if r.wasSuccessful() else 1)
