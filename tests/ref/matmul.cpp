// Double-precision GEMM and linear-layer references (plain loops, no BLAS).
#include "tests/ref/matmul.hpp"

#include <algorithm>

namespace rpf::ref {

void gemm(int64_t batch, int64_t m, int64_t n, int64_t k, const std::vector<double>& a,
          int64_t a_rs, int64_t a_ks, int64_t a_bs, const std::vector<double>& b, int64_t b_ks,
          int64_t b_ns, int64_t b_bs, std::vector<double>& c, int64_t c_rs, int64_t c_bs,
          const std::vector<double>& bias, double alpha, double beta) {
    std::vector<double> row(n);
    for (int64_t z = 0; z < batch; ++z)
        for (int64_t i = 0; i < m; ++i) {
            std::fill(row.begin(), row.end(), 0.0);
            for (int64_t p = 0; p < k; ++p) {
                double av = a[z * a_bs + i * a_rs + p * a_ks];
                const double* bp = b.data() + z * b_bs + p * b_ks;
                for (int64_t j = 0; j < n; ++j) row[j] += av * bp[j * b_ns];
            }
            for (int64_t j = 0; j < n; ++j) {
                double& cv = c[z * c_bs + i * c_rs + j];
                double x = alpha * row[j] + (beta != 0.0 ? beta * cv : 0.0);
                if (!bias.empty()) x += bias[j];
                cv = x;
            }
        }
}

std::vector<double> linear_fwd(const std::vector<double>& x, const std::vector<double>& w,
                               const std::vector<double>& bias, int64_t m, int64_t k, int64_t n) {
    std::vector<double> y(m * n);
    gemm(1, m, n, k, x, k, 1, 0, w, 1, k, 0, y, n, 0, bias, 1.0, 0.0);
    return y;
}

LinearGrads linear_bwd(const std::vector<double>& x, const std::vector<double>& w,
                       const std::vector<double>& dy, int64_t m, int64_t k, int64_t n) {
    LinearGrads g;
    g.dx.assign(m * k, 0.0);
    g.dw.assign(n * k, 0.0);
    g.db.assign(n, 0.0);
    for (int64_t i = 0; i < m; ++i)
        for (int64_t j = 0; j < n; ++j) {
            double d = dy[i * n + j];
            g.db[j] += d;
            for (int64_t p = 0; p < k; ++p) {
                g.dx[i * k + p] += d * w[j * k + p];
                g.dw[j * k + p] += d * x[i * k + p];
            }
        }
    return g;
}

}  // namespace rpf::ref
