// Fused element-wise ops of the PTv3 encoder (cl_kernels/ptv3_fused.cl): a dedicated GELU
// (exact erf form, the same formula as activation_fwd(Act::kGelu) without its run-time switch)
// the DropPath residual y + h * m[row], which replaces a broadcast multiply and an add, and a
// vectorised row gather.
#pragma once
#include "host/tensor.hpp"

namespace rpf::ops {

// y = GELU(x) (x * Phi(x)), any shape, f32; returns a fresh contiguous tensor.
Tensor ptv3_gelu_fwd(const Tensor& x);
// dx = dy * GELU'(x); dy has x's shape.
Tensor ptv3_gelu_bwd(const Tensor& x, const Tensor& dy);

// out = y + h * m[:, None] for h, y (N, C...) (y undefined: out = h * m[:, None]), m (N) or
// (N, 1) f32. Returns a fresh contiguous (N, C...).
Tensor ptv3_row_scale_add(const Tensor& y, const Tensor& h, const Tensor& m);

// out[r] = src[idx[r]] (a zero row where idx[r] is outside [0, N)), as ops::gather_rows:
// src (N, C...) f32, idx (M) i32 -> (M, C...). Copies float4s when the row width allows.
Tensor ptv3_gather_rows(const Tensor& src, const Tensor& idx);

}  // namespace rpf::ops
