// What every host/ops wrapper shares (include only from host/ops/*.cpp and host/autograd*):
// the argument checks that open each wrapper and the builders of GemmArgs from tensors and
// strided views, so that no caller fills its fields one by one. (The checked conversion of
// sizes, offsets and strides to the kernels' 32-bit cl_int, rpf::as_int, is in cl_check.hpp.) (In
// rpf::ops itself, not a nested `detail`, which would hide rpf::detail::concat_message from the ops
// files.)
#pragma once
#include <cstdint>

#include "host/ops/matmul.hpp"
#include "host/tensor.hpp"

namespace rpf::ops {

// The checks that open a wrapper; each throws rpf::Error naming the op and the argument.
// An f32 input with at least one element.
inline void check_in(const char* op, const char* arg, const Tensor& t) {
    check_dtype(op, arg, t, DType::F32);
    check_nonempty(op, arg, t);
}
// A contiguous output (or gradient) of the given shape and dtype.
inline void check_out(const char* op, const char* arg, const Tensor& t, const Shape& shape,
                      DType dtype = DType::F32) {
    check_dtype(op, arg, t, dtype);
    check_shape(op, arg, t, shape);
    RPF_CHECK(t.is_contiguous(), op, ": ", arg, " must be contiguous, got ", t.describe());
}

// One GEMM operand: element (r, c) of batch z is mem[off + z*bs + r*rs + c*cs].
struct GemmOperand {
    cl_mem mem = nullptr;
    int64_t off = 0, rs = 0, cs = 1, bs = 0;
};
// Row-major rows of `ld` floats starting at element `off` of `mem` (a pooled scratch buffer).
inline GemmOperand gemm_rows(cl_mem mem, int64_t off, int64_t ld) { return {mem, off, ld, 1, 0}; }
// A 2-D tensor with its own strides (a narrow() of rows is a sub-block).
inline GemmOperand gemm_operand(const Tensor& t) {
    RPF_CHECK(t.ndim() == 2, "gemm operand must be 2-D, got ", t.describe());
    return {t.buffer(), t.offset(), t.strides()[0], t.strides()[1], 0};
}
// The transpose of an operand (no copy: the strides swap).
inline GemmOperand transposed(GemmOperand v) {
    const int64_t rs = v.rs;
    v.rs = v.cs;
    v.cs = rs;
    return v;
}

// C (m, n) = A (m, k) @ B (k, n) + beta * C: the GemmArgs of one product, without bias (set
// that field on the result; for a batch, set `batch`: the operands carry
// their batch strides). C needs a unit column stride.
inline GemmArgs gemm_args(int64_t m, int64_t n, int64_t k, const GemmOperand& a,
                          const GemmOperand& b, const GemmOperand& c, float beta = 0.0f) {
    RPF_CHECK(c.cs == 1, "gemm: C needs a unit column stride, got ", c.cs);
    GemmArgs g;
    g.m = m;
    g.n = n;
    g.k = k;
    g.a = a.mem;
    g.a_off = a.off;
    g.a_rs = a.rs;
    g.a_ks = a.cs;
    g.a_bs = a.bs;
    g.b = b.mem;
    g.b_off = b.off;
    g.b_ks = b.rs;
    g.b_ns = b.cs;
    g.b_bs = b.bs;
    g.c = c.mem;
    g.c_off = c.off;
    g.c_rs = c.rs;
    g.c_bs = c.bs;
    g.beta = beta;
    return g;
}
// The bias epilogue (bias (n) contiguous), when `bias` is defined.
inline void set_bias(GemmArgs& g, const Tensor& bias) {
    if (!bias.defined()) return;
    g.bias = bias.buffer();
    g.bias_off = bias.offset();
}

}  // namespace rpf::ops
