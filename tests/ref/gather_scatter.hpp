// Double-precision references of the index ops in host/ops/gather_scatter.hpp: row gather,
// scatter-add, segment sum/mean/max with argmax and their backward passes. Tests only.
#pragma once
#include <cstddef>
#include <cstdint>
#include <vector>

namespace rpf::ref {

using Vec = std::vector<double>;
using Idx = std::vector<int32_t>;

// src (n, c); out (idx.size(), c); an index outside [0, n) gives a zero row.
Vec gather_rows(const Vec& src, int n, int c, const Idx& idx);
// out (n_out, c): out[idx[m]] += src[m].
Vec scatter_add_rows(const Vec& src, int c, const Idx& idx, int n_out);
// x (n, c); offsets (S+1); perm empty = identity. mode 0 sum, 1 mean, 2 max (argmax: first
// source row in segment order on ties, -1 for an empty segment).
Vec segment_reduce(const Vec& x, int n, int c, const Idx& offsets, const Idx& perm, int mode,
                   Idx* argmax);
// dx (n_rows, c); for max, argmax from segment_reduce.
Vec segment_reduce_bwd(const Vec& dy, int c, const Idx& offsets, const Idx& perm, int mode,
                       const Idx& argmax, int n_rows);

}  // namespace rpf::ref
