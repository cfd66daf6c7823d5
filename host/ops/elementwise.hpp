// Element-wise device ops with NumPy broadcasting, their backward passes, and activations.
// Conventions for every host/ops wrapper: inputs are validated (dtype, shape, non-empty)
// before any enqueue and errors name the op and the shapes; outputs are fresh pooled tensors
// unless the name ends in '_' (in place) or the op takes an explicit `beta` accumulate factor.
#pragma once
#include "host/tensor.hpp"

namespace rpf::ops {

enum class Binary { kAdd = 0, kSub = 1, kMul = 2 };
enum class Act { kGelu = 0, kSilu = 1, kRelu = 2 };  // GELU is the exact erf form

Shape broadcast_shape(const char* op, const Shape& a, const Shape& b);

Tensor binary(Binary op, const Tensor& a, const Tensor& b);  // any strides, broadcasting
inline Tensor add(const Tensor& a, const Tensor& b) { return binary(Binary::kAdd, a, b); }
inline Tensor sub(const Tensor& a, const Tensor& b) { return binary(Binary::kSub, a, b); }
inline Tensor mul(const Tensor& a, const Tensor& b) { return binary(Binary::kMul, a, b); }

// Backward of broadcasting: sums `grad` (the broadcast shape) down to `shape`.
// out = beta * out + reduced (out must have `shape`, contiguous).
Tensor sum_to_shape(const Tensor& grad, const Shape& shape);
void sum_to_shape_into(const Tensor& grad, Tensor& out, float beta);

void axpy_(Tensor& y, float alpha, const Tensor& x);  // y += alpha * x (same numel, contiguous)
Tensor scale(const Tensor& x, float alpha, float beta = 0);  // alpha * x + beta

Tensor activation_fwd(Act act, const Tensor& x);
Tensor activation_bwd(Act act, const Tensor& x, const Tensor& dy);  // dL/dx

// out = y + h * m[:, None] for h, y (N, C...) (y undefined: out = h * m[:, None]), m (N) or
// (N, 1) f32 (the DropPath residual and its backward). Returns a fresh contiguous (N, C...).
Tensor row_scale_add(const Tensor& y, const Tensor& h, const Tensor& m);

// GEGLU (diffusers): x (..., 2H) -> a * GELU(g) with [a, g] the two halves; (..., H).
Tensor geglu_fwd(const Tensor& x);
Tensor geglu_bwd(const Tensor& x, const Tensor& dy);  // (..., 2H)

}  // namespace rpf::ops
