// Row softmax over the last dimension (cl_kernels/softmax.cl). Rows of all -inf give zeros,
// never NaN. The backward takes the forward output y.
#pragma once
#include "host/tensor.hpp"

namespace rpf::ops {

Tensor softmax_fwd(const Tensor& x);                   // x (..., C) -> (..., C)
void softmax_fwd_into(const Tensor& x, Tensor& y);     // y contiguous, x.shape()
Tensor softmax_bwd(const Tensor& y, const Tensor& dy);  // dx = y * (dy - sum(y * dy))
void softmax_bwd_into(const Tensor& y, const Tensor& dy, Tensor& dx);

}  // namespace rpf::ops
