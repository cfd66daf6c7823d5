// Double-precision reference of the submanifold sparse conv over a neighbour table
// (host/ops/sparse_conv.hpp), forward and backward, written straight from the definition
// y[i] = b + sum_k W[:, k, :] x[nbr[i, k]] (plain loops, no CSR, no chunking). Tests only.
#pragma once
#include <cstddef>
#include <cstdint>
#include <vector>

namespace rpf::ref {

struct SpConvDims {
    int n_src, n_dst, koff, cin, cout;
};

// x (n_src, cin), nbr (n_dst, koff) with -1 = absent, w (cout, koff, cin), bias (cout) or
// empty -> y (n_dst, cout).
std::vector<double> sparse_conv_fwd(const std::vector<double>& x, const std::vector<int32_t>& nbr,
                                    const std::vector<double>& w, const std::vector<double>& bias,
                                    const SpConvDims& d);
// Gradients of sum(y * dy): dx (n_src, cin), dw (cout, koff, cin), db (cout); any may be null.
void sparse_conv_bwd(const std::vector<double>& x, const std::vector<int32_t>& nbr,
                     const std::vector<double>& w, const std::vector<double>& dy,
                     const SpConvDims& d, std::vector<double>* dx, std::vector<double>* dw,
                     std::vector<double>* db);

}  // namespace rpf::ref
