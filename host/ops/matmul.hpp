// GEMM on the device (cl_kernels/matmul.cl): the raw strided, batched gemm() with alpha/beta
// and a bias epilogue, and the Tensor-level matmul, linear_fwd and linear_bwd. CPU devices get
// the register-blocked kernel over B packed into column panels: a weight's panels (B marked in
// host/derived_cache.hpp, as every ParamStore parameter is) are packed once per write of the
// weight and reused until it is written again, any other B is packed on every call. GPUs get
// the local-memory tile kernel (RPF_GEMM_VARIANT=cpu|gpu, or GemmArgs::variant, forces one).
// Activations are separate ops (ops::activation_fwd/bwd and their Act enum, elementwise.hpp).
#pragma once
#include <cstdint>

#include "host/tensor.hpp"

namespace rpf::ops {

enum class GemmVariant { kAuto = -1, kCpu = 0, kGpu = 1 };

// C[z](m, n) = alpha * sum_k A[z](m, k) * B[z](k, n) + beta * C[z](m, n) + bias(n)
// for z < batch, m < m, n < n, with every element addressed through element strides:
//   A[z](m, k) = a[a_off + z*a_bs + m*a_rs + k*a_ks]
//   B[z](k, n) = b[b_off + z*b_bs + k*b_ks + n*b_ns]
//   C[z](m, n) = c[c_off + z*c_bs + m*c_rs + n]        (unit column stride)
// A batch stride of 0 shares the operand across the batch. beta == 0 never reads C (so C may
// hold NaN garbage). bias == nullptr: no bias. All sizes must be >= 1.
struct GemmArgs {
    int64_t batch = 1, m = 0, n = 0, k = 0;
    cl_mem a = nullptr;
    int64_t a_off = 0, a_rs = 0, a_ks = 1, a_bs = 0;
    cl_mem b = nullptr;
    int64_t b_off = 0, b_ks = 0, b_ns = 1, b_bs = 0;
    cl_mem c = nullptr;
    int64_t c_off = 0, c_rs = 0, c_bs = 0;
    cl_mem bias = nullptr;
    int64_t bias_off = 0;
    float alpha = 1.0f, beta = 0.0f;
    GemmVariant variant = GemmVariant::kAuto;
};

// Validates (throws rpf::Error naming "gemm" and the sizes) and enqueues; does not wait.
void gemm(Device& dev, const GemmArgs& args);

// The variant gemm() picks for `dev` with GemmVariant::kAuto (RPF_GEMM_VARIANT overrides).
GemmVariant gemm_default_variant(const Device& dev);

// op(a) @ op(b): a (M, K) or (B, M, K), b (K, N) or (B, K, N) (a 2-D b is shared by the
// batch); trans_* transposes the last two dims first. Any strides; returns a fresh (.., M, N).
Tensor matmul(const Tensor& a, const Tensor& b, bool trans_a = false, bool trans_b = false);

// Torch nn.Linear: y = x @ w^T + bias. x (..., K), w (N, K), bias (N) or an undefined Tensor;
// returns (..., N).
Tensor linear_fwd(const Tensor& x, const Tensor& w, const Tensor& bias);

// Backward of linear_fwd, given dy = dL/dy (..., N):
//   returns dx = dy @ w (..., K) (undefined Tensor when want_dx is false),
//   dw = grad_beta * dw + dy^T @ x   (N, K)  when dw != nullptr,
//   db = grad_beta * db + sum_rows dy (N)     when db != nullptr.
Tensor linear_bwd(const Tensor& x, const Tensor& w, const Tensor& dy, Tensor* dw, Tensor* db,
                  bool want_dx = true, float grad_beta = 1.0f);

// out = beta * out + sum over rows of x: x (M, N) with unit column stride, out (N) contiguous.
void sum_rows_into(const Tensor& x, Tensor& out, float beta);

}  // namespace rpf::ops
