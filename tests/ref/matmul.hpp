// Double-precision references of the GEMM family: a strided, batched gemm with alpha/beta and
// bias, and the forward and backward of a torch-layout linear layer.
#pragma once
#include <cstdint>
#include <vector>

namespace rpf::ref {

// c[z*c_bs + m*c_rs + n] = alpha * sum_k A(m,k) B(k,n) + beta * c[..] + bias[n],
// with A(m,k) = a[z*a_bs + m*a_rs + k*a_ks], B(k,n) = b[z*b_bs + k*b_ks + n*b_ns].
// beta == 0 ignores the old c (as BLAS does). bias may be empty.
void gemm(int64_t batch, int64_t m, int64_t n, int64_t k, const std::vector<double>& a,
          int64_t a_rs, int64_t a_ks, int64_t a_bs, const std::vector<double>& b, int64_t b_ks,
          int64_t b_ns, int64_t b_bs, std::vector<double>& c, int64_t c_rs, int64_t c_bs,
          const std::vector<double>& bias, double alpha, double beta);

// y (M, N) = x (M, K) @ w (N, K)^T + bias (N); bias may be empty.
std::vector<double> linear_fwd(const std::vector<double>& x, const std::vector<double>& w,
                               const std::vector<double>& bias, int64_t m, int64_t k, int64_t n);

// Backward of linear_fwd for dy (M, N): dx (M, K), dw (N, K), db (N).
struct LinearGrads {
    std::vector<double> dx, dw, db;
};
LinearGrads linear_bwd(const std::vector<double>& x, const std::vector<double>& w,
                       const std::vector<double>& dy, int64_t m, int64_t k, int64_t n);

}  // namespace rpf::ref
