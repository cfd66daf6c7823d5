#!/usr/bin/python3
"""Writes tests/data/st_fixture.safetensors with numpy and torch: every dtype the C++ reader
converts, each half-precision tensor next to its float64 value as numpy / torch convert it (the
independent expectation of tests/test_core_safetensors.cpp), a scalar, an empty tensor and
metadata. Bytes are laid out by dtype size then name, not in name order, like the reference
writer does. Usage: /usr/bin/python3 scripts/make_st_fixture.py [OUT]"""

import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from dit_reference import st_read, st_write  # noqa: E402


def main():
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = sys.argv[1] if len(sys.argv) > 1 else os.path.join(root, "tests", "data",
                                                             "st_fixture.safetensors")
    f16 = np.array([0.0, -0.0, 1.0, -2.0, 65504.0, 2.0 ** -24, 2.0 ** -14, 0.333, np.inf,
                    -np.inf, 1.0e-5, -1234.5], dtype=np.float16)
    bf16 = torch.tensor([1.0, -3.140625, 1.0e30, -1.0e-30, 0.1, 65536.0, float("inf")],
                        dtype=torch.bfloat16)
    t = {
        "f32": (np.arange(6, dtype=np.float32).reshape(2, 3) * 0.5 - 1.0),
        "f64": np.array([[1e-300, -2.5], [3.0, np.pi]], dtype=np.float64),
        "f16": f16,
        "f16_as_f64": f16.astype(np.float64),
        "bf16": bf16,
        "bf16_as_f64": bf16.to(torch.float64).numpy(),
        "i64": np.array([-(2 ** 40), 0, 7, 2 ** 62], dtype=np.int64),
        "i32": np.array([[-5, 6], [2 ** 31 - 1, -(2 ** 31)]], dtype=np.int32),
        "i16": np.array([-32768, 32767, 3], dtype=np.int16),
        "i8": np.array([-128, 127], dtype=np.int8),
        "u8": np.array([0, 255, 1], dtype=np.uint8),
        "bool": np.array([True, False, True, True], dtype=np.bool_),
        "scalar": np.array(2.5, dtype=np.float32),
        "empty": np.zeros((0, 4), dtype=np.float32),
        "torch_f32": torch.linspace(-1, 1, 5),
    }

    def size(v):
        return v.element_size() if isinstance(v, torch.Tensor) else v.dtype.itemsize

    order = sorted(t, key=lambda k: (-size(t[k]), k))
    st_write(out, t, {"format": "pt", "note": "scripts/make_st_fixture.py",
                      "config": '{"in_dim":16}'}, order=order)
    back, meta = st_read(out)
    assert set(back) == set(t) and meta["format"] == "pt"
    print(f"{out}: {os.path.getsize(out)} bytes, {len(t)} tensors")


if __name__ == "__main__":
    main()
