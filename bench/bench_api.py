"""Part of `rpf-bench api`: rpfcl's Model.assemble against the bare ctypes call of rpf_assemble
with prepared arguments, alternated call by call in this one process. Prints one JSON line.
Usage: bench_api.py MODEL REPEATS STEPS POINTS_PER_PART (RPF_LIBRARY, PYTHONPATH set by rpf-bench)."""
import ctypes
import json
import os
import sys
import time

import numpy as np

import rpfcl
from rpfcl import _lib

model_path, repeats, steps, n = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
g = np.random.default_rng(1)
v = g.normal(size=(2 * n, 3))
v /= np.linalg.norm(v, axis=1, keepdims=True)
v[:n, 1], v[n:, 1] = -np.abs(v[:n, 1]), np.abs(v[n:, 1])
v[n:] += 0.5
parts = [v[:n].astype(np.float32), v[n:].astype(np.float32)]

m = rpfcl.Model(model_path)
lib = rpfcl._L()
cat = np.ascontiguousarray(np.concatenate(parts), np.float32)
sizes = np.array([n, n], np.int64)
p = _lib.AssembleParams()
lib.rpf_assemble_params_init_v(ctypes.byref(p), ctypes.sizeof(p))
p.n_steps, p.seed = steps, 3
fp = cat.ctypes.data_as(ctypes.POINTER(ctypes.c_float))
sp = sizes.ctypes.data_as(ctypes.POINTER(ctypes.c_int64))


def raw():
    r = ctypes.c_void_p()
    assert lib.rpf_assemble(m._h, fp, None, sp, 2, ctypes.byref(p), ctypes.byref(r)) == 0
    score = lib.rpf_result_score(r, 0)
    lib.rpf_result_free(r)
    return score


m.assemble(parts, steps=steps, seed=3)
raw()
t_py, t_c, same = [], [], True
for _ in range(repeats):
    t0 = time.perf_counter()
    res = m.assemble(parts, steps=steps, seed=3)
    t1 = time.perf_counter()
    s = raw()
    t2 = time.perf_counter()
    t_py.append(1e3 * (t1 - t0))
    t_c.append(1e3 * (t2 - t1))
    same = same and res.scores[0] == s
med = lambda x: float(np.median(x))
print(json.dumps({"bench": "api", "case": "python", "device": m.device_name, "points": 2 * n,
                  "steps": steps, "repeats": repeats, "c_ms": round(med(t_c), 3),
                  "python_ms": round(med(t_py), 3), "overhead_ms": round(med(t_py) - med(t_c), 3),
                  "c_mad_ms": round(med(np.abs(np.array(t_c) - med(t_c))), 3), "same_result": bool(same),
                  "load1": os.getloadavg()[0]}))
