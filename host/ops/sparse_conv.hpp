// Submanifold sparse convolution over a neighbour table (PTv3 spec §4.2, §5). Forward: a direct
// implicit-GEMM kernel (register blocks, x rows read through nbr, weight packed once per call;
// for at most 512 rows (RPF_SPCONV_NT_ROWS) and Cin % 8 == 0 an unpacked one-row kernel that
// streams the weight once instead; chunked im2col + GEMM for Cin < 16, i.e. the stem).
// Data backward through the CSR transpose of the (dst, src, offset) pairs (deterministic,
// correct for asymmetric tables); weight backward over present neighbours only (split-N
// partials + fixed-order reduction; im2col GEMM when Cin % 16 != 0); db = colsum(dY). Each has
// the other variant behind RPF_SPCONV_FWD/DX/DW=direct|gemm (rpf-bench sparse_conv times both).
#pragma once
#include <cstdint>

#include "host/tensor.hpp"

namespace rpf::ops {

// Transpose of a neighbour table nbr (N_dst, K): for every key j*K + k (source row j, offset
// k), rows[offsets[key] .. offsets[key+1]) lists the destinations i with nbr[i, k] == j in
// ascending order. Built on the host (reads nbr back); throws rpf::Error naming the entry when
// nbr holds a value outside [-1, n_src).
struct SparseConvCsr {
    Tensor offsets;  // (n_src * K + 1) i32
    Tensor rows;     // (pairs) i32, or undefined when pairs == 0
    int64_t n_src = 0, n_dst = 0, koff = 0, pairs = 0;
};
SparseConvCsr sparse_conv_transpose(const Tensor& nbr /* (N_dst, K) i32 */, int64_t n_src);

// y[i] = bias + sum_k W[:, k, :] x[nbr[i, k]] (absent (-1) neighbours contribute zero; on the
// device an entry outside [-1, N_src) also counts as absent: sparse_conv_transpose validates).
// x (N_src, Cin) f32, nbr (N_dst, K) i32, w (Cout, K, Cin) f32 (or any (Cout, ..., Cin) whose
// middle dims multiply to K, e.g. spconv's (Cout, 3, 3, 3, Cin)), bias (Cout) or undefined.
// Returns (N_dst, Cout).
// row_order (optional, (N_dst) i32 permutation, e.g. sparse_conv_row_order(nbr)): the order
// in which the direct kernel's row blocks take the rows; only speed depends on it (each row's
// sum runs in the same order), the GEMM variant ignores it.
Tensor sparse_conv_fwd(const Tensor& x, const Tensor& nbr, const Tensor& w, const Tensor& bias,
                       const Tensor& row_order = Tensor());
void sparse_conv_fwd_into(const Tensor& x, const Tensor& nbr, const Tensor& w, const Tensor& bias,
                          Tensor& y /* (N_dst, Cout) contiguous */,
                          const Tensor& row_order = Tensor());

// Rows of nbr (N, K) stably sorted by their presence mask (bit k: nbr[i, k] in [0, n_src)),
// so that the direct forward's blocks of consecutive rows share absent offsets and skip them.
// (N) i32 permutation; K must be <= 62 (throws otherwise).
Tensor sparse_conv_row_order(const Tensor& nbr, int64_t n_src);
// Whether sparse_conv_fwd's kernel for these sizes uses a row order at all (the panel kernel
// does; the one-row "nt" kernel and the GEMM variant do not), so callers can skip building it.
bool sparse_conv_fwd_uses_row_order(int64_t n_dst, int64_t cin);

// Backward given dy (N_dst, Cout):
//   returns dx (N_src, Cin) with dx[j] = sum_{(i,k): nbr[i,k]=j} W[:, k, :]^T dy[i] when want_dx
//     (needs csr = sparse_conv_transpose(nbr, N_src); undefined Tensor otherwise),
//   dw = grad_beta * dw + sum_i dy[i] (x) x[nbr[i, k]]  (w's shape, contiguous) when dw != nullptr
//     (direct kernel when Cin % 16 == 0, else the im2col GEMM; RPF_SPCONV_DW forces one),
//   db = grad_beta * db + colsum(dy)                     (Cout) when db != nullptr.
// Every sum runs in a fixed order: results are bitwise reproducible run to run.
Tensor sparse_conv_bwd(const Tensor& x, const Tensor& nbr, const SparseConvCsr* csr,
                       const Tensor& w, const Tensor& dy, Tensor* dw, Tensor* db,
                       bool want_dx = true, float grad_beta = 1.0f);

// Rows per gather chunk of the GEMM variants for a row width of `width` floats (the im2col
// buffer stays near 32 MiB; RPF_SPCONV_CHUNK_ROWS overrides, for tuning and tests).
int64_t sparse_conv_chunk_rows(int64_t width, int64_t rows);

}  // namespace rpf::ops
