// Double-precision references for tests/ref/norm.hpp, written directly from the formulas.
// Plain row-major loops in double; LayerNorm/BatchNorm use the two-pass mean/variance.
#include "tests/ref/norm.hpp"

#include <algorithm>
#include <cmath>

namespace rpf::ref {

Vec layer_norm_fwd(const Vec& x, int rows, int c, const Vec& gamma, const Vec& beta, double eps,
                   Vec* mean, Vec* rstd) {
    Vec y(x.size());
    if (mean) mean->assign(rows, 0.0);
    if (rstd) rstd->assign(rows, 0.0);
    for (int r = 0; r < rows; ++r) {
        const double* xr = &x[size_t(r) * c];
        double mu = 0;
        for (int j = 0; j < c; ++j) mu += xr[j];
        mu /= c;
        double var = 0;
        for (int j = 0; j < c; ++j) var += (xr[j] - mu) * (xr[j] - mu);
        var /= c;
        double rs = 1.0 / std::sqrt(var + eps);
        for (int j = 0; j < c; ++j) {
            double v = (xr[j] - mu) * rs;
            if (!gamma.empty()) v = v * gamma[j] + beta[j];
            y[size_t(r) * c + j] = v;
        }
        if (mean) (*mean)[r] = mu;
        if (rstd) (*rstd)[r] = rs;
    }
    return y;
}

Vec layer_norm_bwd(const Vec& x, const Vec& dy, int rows, int c, const Vec& gamma, double eps,
                   Vec* dgamma, Vec* dbeta) {
    Vec mean, rstd;
    layer_norm_fwd(x, rows, c, {}, {}, eps, &mean, &rstd);
    Vec dx(x.size());
    if (dgamma) dgamma->assign(c, 0.0);
    if (dbeta) dbeta->assign(c, 0.0);
    for (int r = 0; r < rows; ++r) {
        double sg = 0, sgx = 0;
        for (int j = 0; j < c; ++j) {
            size_t i = size_t(r) * c + j;
            double xh = (x[i] - mean[r]) * rstd[r];
            double g = dy[i] * (gamma.empty() ? 1.0 : gamma[j]);
            sg += g;
            sgx += g * xh;
            if (dgamma) (*dgamma)[j] += dy[i] * xh;
            if (dbeta) (*dbeta)[j] += dy[i];
        }
        for (int j = 0; j < c; ++j) {
            size_t i = size_t(r) * c + j;
            double xh = (x[i] - mean[r]) * rstd[r];
            double g = dy[i] * (gamma.empty() ? 1.0 : gamma[j]);
            dx[i] = rstd[r] * (g - sg / c - xh * sgx / c);
        }
    }
    return dx;
}

Vec adaln_modulate_fwd(const Vec& x, const Vec& scale, const Vec& shift, int b, int n, int c) {
    Vec y(x.size());
    for (int o = 0; o < b; ++o)
        for (int p = 0; p < n; ++p)
            for (int j = 0; j < c; ++j) {
                size_t i = (size_t(o) * n + p) * c + j;
                y[i] = x[i] * (1.0 + scale[size_t(o) * c + j]) + shift[size_t(o) * c + j];
            }
    return y;
}

void adaln_modulate_bwd(const Vec& x, const Vec& scale, const Vec& dy, int b, int n, int c, Vec* dx,
                        Vec* dscale, Vec* dshift) {
    dx->assign(x.size(), 0.0);
    dscale->assign(size_t(b) * c, 0.0);
    dshift->assign(size_t(b) * c, 0.0);
    for (int o = 0; o < b; ++o)
        for (int p = 0; p < n; ++p)
            for (int j = 0; j < c; ++j) {
                size_t i = (size_t(o) * n + p) * c + j, k = size_t(o) * c + j;
                (*dx)[i] = dy[i] * (1.0 + scale[k]);
                (*dscale)[k] += dy[i] * x[i];
                (*dshift)[k] += dy[i];
            }
}

Vec qk_norm_fwd(const Vec& x, const Vec& gamma, int t, int h, int d, double eps) {
    Vec y(x.size());
    for (int r = 0; r < t; ++r)
        for (int hh = 0; hh < h; ++hh) {
            size_t base = size_t(r) * h * d + size_t(hh) * d;
            double ss = 0;
            for (int j = 0; j < d; ++j) ss += x[base + j] * x[base + j];
            double s = std::max(std::sqrt(ss), eps);
            for (int j = 0; j < d; ++j)
                y[base + j] = x[base + j] / s * gamma[size_t(hh) * d + j] * std::sqrt(double(d));
        }
    return y;
}

void qk_norm_bwd(const Vec& x, const Vec& gamma, const Vec& dy, int t, int h, int d, double eps,
                 Vec* dx, Vec* dgamma) {
    dx->assign(x.size(), 0.0);
    if (dgamma) dgamma->assign(size_t(h) * d, 0.0);
    double sd = std::sqrt(double(d));
    for (int r = 0; r < t; ++r)
        for (int hh = 0; hh < h; ++hh) {
            size_t base = size_t(r) * h * d + size_t(hh) * d;
            double ss = 0;
            for (int j = 0; j < d; ++j) ss += x[base + j] * x[base + j];
            double nrm = std::sqrt(ss), s = std::max(nrm, eps);
            // y_j = x_j / s * g_j * sd;  du_j = dy_j * g_j * sd
            double dot = 0;  // sum_j du_j * x_j / s
            for (int j = 0; j < d; ++j)
                dot += dy[base + j] * gamma[size_t(hh) * d + j] * sd * x[base + j] / s;
            for (int j = 0; j < d; ++j) {
                double du = dy[base + j] * gamma[size_t(hh) * d + j] * sd;
                // d(x/|x|) = (I - u u^T) / |x| when |x| > eps; constant divisor otherwise
                (*dx)[base + j] = nrm > eps ? (du - x[base + j] / s * dot) / s : du / s;
                if (dgamma) (*dgamma)[size_t(hh) * d + j] += dy[base + j] * x[base + j] / s * sd;
            }
        }
}

namespace {
void column_stats(const Vec& x, int n, int c, Vec* mean, Vec* var) {
    mean->assign(c, 0.0);
    var->assign(c, 0.0);
    for (int r = 0; r < n; ++r)
        for (int j = 0; j < c; ++j) (*mean)[j] += x[size_t(r) * c + j];
    for (int j = 0; j < c; ++j) (*mean)[j] /= n;
    for (int r = 0; r < n; ++r)
        for (int j = 0; j < c; ++j) {
            double dd = x[size_t(r) * c + j] - (*mean)[j];
            (*var)[j] += dd * dd;
        }
    for (int j = 0; j < c; ++j) (*var)[j] /= n;
}
}  // namespace

Vec batch_norm_fwd(const Vec& x, int n, int c, const Vec& gamma, const Vec& beta, Vec& running_mean,
                   Vec& running_var, bool training, double momentum, double eps) {
    Vec mean, var;
    if (training) {
        column_stats(x, n, c, &mean, &var);
        for (int j = 0; j < c; ++j) {
            running_mean[j] = (1 - momentum) * running_mean[j] + momentum * mean[j];
            running_var[j] = (1 - momentum) * running_var[j] + momentum * var[j] * n / (n - 1);
        }
    } else {
        mean = running_mean;
        var = running_var;
    }
    Vec y(x.size());
    for (int r = 0; r < n; ++r)
        for (int j = 0; j < c; ++j) {
            size_t i = size_t(r) * c + j;
            y[i] = (x[i] - mean[j]) / std::sqrt(var[j] + eps) * gamma[j] + beta[j];
        }
    return y;
}

void batch_norm_bwd(const Vec& x, const Vec& dy, int n, int c, const Vec& gamma,
                    const Vec& running_mean, const Vec& running_var, bool training, double eps,
                    Vec* dx, Vec* dgamma, Vec* dbeta) {
    Vec mean, var;
    if (training) {
        column_stats(x, n, c, &mean, &var);
    } else {
        mean = running_mean;
        var = running_var;
    }
    Vec sdy(c, 0.0), sdyx(c, 0.0), rs(c);
    for (int j = 0; j < c; ++j) rs[j] = 1.0 / std::sqrt(var[j] + eps);
    for (int r = 0; r < n; ++r)
        for (int j = 0; j < c; ++j) {
            size_t i = size_t(r) * c + j;
            sdy[j] += dy[i];
            sdyx[j] += dy[i] * (x[i] - mean[j]) * rs[j];
        }
    dx->assign(x.size(), 0.0);
    for (int r = 0; r < n; ++r)
        for (int j = 0; j < c; ++j) {
            size_t i = size_t(r) * c + j;
            double d = dy[i];
            if (training) d -= (sdy[j] + (x[i] - mean[j]) * rs[j] * sdyx[j]) / n;
            (*dx)[i] = gamma[j] * rs[j] * d;
        }
    if (dgamma) *dgamma = sdyx;
    if (dbeta) *dbeta = sdy;
}

}  // namespace rpf::ref
