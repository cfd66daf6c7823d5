// Index ops (cl_kernels/gather_scatter.cl): row gather by int32 index, deterministic
// scatter-add of rows (through a CSR of sources per destination, summed in ascending source
// order, no float atomics), and segment reductions (sum, mean, max with argmax) over segments
// given by int32 offsets, optionally read through a permutation, with backward passes.
#pragma once
#include "host/tensor.hpp"

namespace rpf::ops {

// ---- gather: out[r] = src[idx[r]]; src (N, C...) contiguous rows, idx (M,) i32.
// An index outside [0, N) gives a zero row (the device cannot throw; use index_csr to
// validate indices on the host).
Tensor gather_rows(const Tensor& src, const Tensor& idx);  // (M, C...); src may have 0 rows
void gather_rows_into(const Tensor& src, const Tensor& idx, Tensor& out);

// ---- CSR of the sources of every destination: for destination d, perm[offsets[d] ..
// offsets[d+1]) lists the m with idx[m] == d in ascending order. Built on the host (reads idx
// back); throws naming the op when an index is outside [0, n_out). Reusable across calls.
struct IndexCsr {
    Tensor perm;     // (M,) i32
    Tensor offsets;  // (n_out + 1,) i32
    int64_t n_out = 0;
};
IndexCsr index_csr(const Tensor& idx, int64_t n_out);

// ---- scatter-add (the backward of gather_rows): out[d] = beta * out[d] + sum_{idx[m]=d} src[m].
Tensor scatter_add_rows(const Tensor& src, const IndexCsr& csr);               // (n_out, C...)
Tensor scatter_add_rows(const Tensor& src, const Tensor& idx, int64_t n_out);  // builds the CSR
void scatter_add_rows_into(const Tensor& src, const IndexCsr& csr, Tensor& out, float beta);

// ---- segment reductions: segment s covers positions [offsets[s], offsets[s+1]); position p
// is row perm[p] of x when perm is given, else row p. x (N, C...), offsets (S+1,) i32
// non-decreasing, perm (L,) i32 or undefined. Max: argmax (S, C...) i32 holds the source row,
// the first in segment order on ties; an empty segment gives 0 (argmax -1).
enum class SegReduce { kSum = 0, kMean = 1, kMax = 2 };
struct SegmentOut {
    Tensor y;       // (S, C...)
    Tensor argmax;  // (S, C...) i32, max only
};
SegmentOut segment_reduce(const Tensor& x, const Tensor& offsets, SegReduce op,
                          const Tensor& perm = Tensor());
// y (S, C...) contiguous; argmax required for max; sum/mean: y = beta * y + result.
void segment_reduce_into(const Tensor& x, const Tensor& offsets, SegReduce op, const Tensor& perm,
                         Tensor& y, Tensor* argmax, float beta = 0.0f);
// dx (n_rows, C...): the gradient of every row (zero for rows in no segment). With perm, each
// row may appear at most once (a permutation or an injective selection, as PTv3's orders are).
Tensor segment_reduce_bwd(const Tensor& dy, const Tensor& offsets, SegReduce op, int64_t n_rows,
                          const Tensor& argmax, const Tensor& perm = Tensor());
void segment_reduce_bwd_into(const Tensor& dy, const Tensor& offsets, SegReduce op,
                             const Tensor& argmax, const Tensor& perm, Tensor& dx);

}  // namespace rpf::ops
