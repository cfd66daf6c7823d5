// Fused element-wise ops of the PTv3 encoder (cl_kernels/ptv3_fused.cl): a dedicated GELU
// (exact erf form, the same formula as activation_fwd(Act::kGelu) without its run-time switch)
// and the DropPath residual y + h * m[row], which replaces a broadcast multiply and an add.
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

}  // namespace rpf::ops
