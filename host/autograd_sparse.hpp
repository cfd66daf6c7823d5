// Differentiable ops of the PTv3 encoder beyond autograd_ops.hpp: the submanifold sparse conv
// over a neighbour table (with the table's transpose CSR cached and shared), BatchNorm1d with
// running statistics, row gather, segment max (serialized pooling) and DropPath. Each wraps the
// device ops of host/ops and accumulates (+=) into its inputs' grads like autograd_ops.
#pragma once
#include <cstdint>
#include <memory>

#include "host/autograd.hpp"
#include "host/ops/gather_scatter.hpp"
#include "host/ops/norm.hpp"
#include "host/ops/sparse_conv.hpp"

namespace rpf::ag {

// A stage's neighbour table, shared by every conv of the stage. Copies share the cache, so the
// transpose CSR (the data backward's (src, offset) -> dst lists, built on the host on first
// use) is built once per table. Set `nbr` once; do not change it after the first backward.
struct NbrTable {
    Tensor nbr;  // (N, Koff) i32, -1 = absent (rule R1 of the spec: may be asymmetric)
    // The transpose for inputs of n_src rows (built on first call; rebuilt if n_src changes).
    // Throws rpf::Error naming the entry when nbr holds a value outside [-1, n_src).
    const ops::SparseConvCsr& transpose(int64_t n_src) const;
    bool has_transpose() const { return cache_ && cache_->csr != nullptr; }
    // The forward's row order (ops::sparse_conv_row_order), built on first call for inputs of
    // n_src rows; undefined for K > 62 or when RPF_SPCONV_ROWS=none (rows in table order).
    const Tensor& row_order(int64_t n_src) const;

    struct Cache {
        std::shared_ptr<const ops::SparseConvCsr> csr;
        Tensor row_order;
        int64_t row_order_src = -1;
    };
    std::shared_ptr<Cache> cache_ = std::make_shared<Cache>();
};

// Submanifold sparse conv: x (N, Cin), nbr (N, Koff) i32 (-1 = zero row), w (Cout, Koff, Cin)
// (spconv KRSC flattened; (Cout, k, k, k, Cin) is accepted as is), b (Cout) or null
// -> (N, Cout). Backward: dX through the CSR transpose of the (src, dst, k) pairs
// (deterministic, correct under R1 duplicates), dW (fixed-order chunk sums), db.
Var sparse_conv(Tape& tape, const Var& x, const NbrTable& nbr, const Var& w, const Var& b);

// BatchNorm1d (N, C): training -> batch statistics (biased variance normalises) and the
// running-stat update r = (1 - momentum) r + momentum * stat with the unbiased variance for
// running_var (as PyTorch); eval -> running stats. running_* are plain Tensors (buffers),
// updated in place in training. gamma, beta (C) required (PTv3's BatchNorms are affine).
Var batch_norm(Tape& tape, const Var& x, const Var& gamma, const Var& beta, Tensor& running_mean,
               Tensor& running_var, bool training, float momentum = ops::kPtv3BnMomentum,
               float eps = ops::kPtv3BnEps);

// out[r] = src[idx[r]]: src (N, C...), idx (M) i32 in [0, N) -> (M, C...). Backward: the
// deterministic scatter-add through the CSR of idx (built on the host by the backward; the
// backward throws if idx holds an index outside [0, N), where the forward gave a zero row).
Var gather_rows(Tape& tape, const Var& src, const Tensor& idx);
// Same with the CSR given (e.g. PTv3 unpooling: perm = order[0] / indices, offsets = idx_ptr).
Var gather_rows(Tape& tape, const Var& src, const Tensor& idx, const ops::IndexCsr& csr);

// Segment max over segments of rows read through perm (PTv3 pooling): segment s covers
// positions [offsets[s], offsets[s+1]) and position p is row perm[p] of x (row p when perm is
// undefined); x (N, C), offsets (S+1) i32, perm (L) i32 with each row at most once -> (S, C).
// Backward via the argmax (ties: the first position in segment order); an empty segment
// gives 0 and no gradient.
Var segment_max(Tape& tape, const Var& x, const Tensor& offsets, const Tensor& perm);

// DropPath: per-row Bernoulli(1-p) mask scaled 1/(1-p) (p == 1 gives zeros), drawn by Philox
// from (seed, stream): row r is kept iff U_r >= p, U_r being value r of the draw keyed (seed,
// offset = stream << 32) (host/ops/random.hpp), so streams never overlap and the mask depends
// on neither the device nor the work-group size. p == 0 or !training -> identity (returns x
// itself). The mask is saved for the backward (dx = dy * mask).
Var drop_path(Tape& tape, const Var& x, float p, bool training, uint64_t seed, uint64_t stream);
// y + drop_path(h) in one kernel (out = y + h * mask[row], the mask of drop_path_mask); with
// p == 0 or !training, y + h. y and h (N, C...) of the same shape. Backward: dy to y,
// dy * mask[row] to h.
Var drop_path_add(Tape& tape, const Var& y, const Var& h, float p, bool training, uint64_t seed,
                  uint64_t stream);
// The mask drop_path applies: (n, 1) f32 holding 1/(1-p) for kept rows and 0 for dropped ones.
Tensor drop_path_mask(Device& dev, int64_t n, float p, uint64_t seed, uint64_t stream);

}  // namespace rpf::ag
