// Double-precision reference for varlen attention (see attention.hpp). The backward does not
// use the saved O or logsumexp: it rebuilds P and applies the softmax Jacobian row by row.
#include "tests/ref/attention.hpp"

#include <algorithm>
#include <cmath>

namespace rpf::ref {

namespace {
// Probabilities P (n, n) of segment [b, b+n) and head h; lse_row (n) when non-null.
void probabilities(const Vec& q, const Vec& k, int b, int n, int h, int H, int D, double scale,
                   Vec& P, Vec* lse_row) {
    const size_t W = size_t(H) * D;
    P.assign(size_t(n) * n, 0.0);
    for (int i = 0; i < n; ++i) {
        double mx = -INFINITY;
        for (int j = 0; j < n; ++j) {
            double s = 0;
            for (int d = 0; d < D; ++d)
                s += q[(b + i) * W + h * D + d] * k[(b + j) * W + h * D + d];
            s *= scale;
            P[size_t(i) * n + j] = s;
            mx = std::max(mx, s);
        }
        double sum = 0;
        for (int j = 0; j < n; ++j) sum += std::exp(P[size_t(i) * n + j] - mx);
        const double L = mx + std::log(sum);
        for (int j = 0; j < n; ++j) P[size_t(i) * n + j] = std::exp(P[size_t(i) * n + j] - L);
        if (lse_row) (*lse_row)[i] = L;
    }
}
}  // namespace

void attention_fwd(const Vec& q, const Vec& k, const Vec& v, const std::vector<int32_t>& cu, int H,
                   int D, double scale, Vec* o, Vec* lse) {
    const int T = cu.back();
    const size_t W = size_t(H) * D;
    o->assign(size_t(T) * W, 0.0);
    lse->assign(size_t(T) * H, 0.0);
    Vec P, L;
    for (size_t s = 0; s + 1 < cu.size(); ++s) {
        const int b = cu[s], n = cu[s + 1] - cu[s];
        if (n == 0) continue;
        L.assign(n, 0.0);
        for (int h = 0; h < H; ++h) {
            probabilities(q, k, b, n, h, H, D, scale, P, &L);
            for (int i = 0; i < n; ++i) {
                (*lse)[size_t(b + i) * H + h] = L[i];
                for (int d = 0; d < D; ++d) {
                    double a = 0;
                    for (int j = 0; j < n; ++j)
                        a += P[size_t(i) * n + j] * v[(b + j) * W + h * D + d];
                    (*o)[(b + i) * W + h * D + d] = a;
                }
            }
        }
    }
}

void attention_bwd(const Vec& q, const Vec& k, const Vec& v, const Vec& dout,
                   const std::vector<int32_t>& cu, int H, int D, double scale, Vec* dq, Vec* dk,
                   Vec* dv) {
    const int T = cu.back();
    const size_t W = size_t(H) * D;
    dq->assign(size_t(T) * W, 0.0);
    dk->assign(size_t(T) * W, 0.0);
    dv->assign(size_t(T) * W, 0.0);
    Vec P, dP;
    for (size_t s = 0; s + 1 < cu.size(); ++s) {
        const int b = cu[s], n = cu[s + 1] - cu[s];
        if (n == 0) continue;
        dP.assign(size_t(n) * n, 0.0);
        for (int h = 0; h < H; ++h) {
            probabilities(q, k, b, n, h, H, D, scale, P, nullptr);
            auto at = [&](int t, int d) { return (b + t) * W + h * D + d; };
            for (int i = 0; i < n; ++i) {
                double rowdot = 0;  // sum_j P_ij dP_ij
                for (int j = 0; j < n; ++j) {
                    double g = 0;
                    for (int d = 0; d < D; ++d) g += dout[at(i, d)] * v[at(j, d)];
                    dP[size_t(i) * n + j] = g;
                    rowdot += P[size_t(i) * n + j] * g;
                }
                for (int j = 0; j < n; ++j) {
                    const double p = P[size_t(i) * n + j];
                    const double ds = p * (dP[size_t(i) * n + j] - rowdot) * scale;
                    for (int d = 0; d < D; ++d) {
                        (*dv)[at(j, d)] += p * dout[at(i, d)];
                        (*dq)[at(i, d)] += ds * k[at(j, d)];
                        (*dk)[at(j, d)] += ds * q[at(i, d)];
                    }
                }
            }
        }
    }
}

}  // namespace rpf::ref
