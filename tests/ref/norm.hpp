// Double-precision CPU references for the normalisation ops (host/ops/norm.hpp): LayerNorm,
// AdaLN modulation, the per-head L2 QK-norm and BatchNorm1d, forward and backward. Row-major
// plain loops; tests only.
#pragma once
#include <vector>

namespace rpf::ref {

using Vec = std::vector<double>;

// x (rows, c); gamma/beta (c) or empty for no affine. mean/rstd (rows) returned through ptrs.
Vec layer_norm_fwd(const Vec& x, int rows, int c, const Vec& gamma, const Vec& beta, double eps,
                   Vec* mean = nullptr, Vec* rstd = nullptr);
// dx (rows, c); dgamma, dbeta (c) filled when non-null (affine only).
Vec layer_norm_bwd(const Vec& x, const Vec& dy, int rows, int c, const Vec& gamma, double eps,
                   Vec* dgamma, Vec* dbeta);

// x (b, n, c); scale, shift (b, c) contiguous.
Vec adaln_modulate_fwd(const Vec& x, const Vec& scale, const Vec& shift, int b, int n, int c);
void adaln_modulate_bwd(const Vec& x, const Vec& scale, const Vec& dy, int b, int n, int c, Vec* dx,
                        Vec* dscale, Vec* dshift);

// x (t, h*d) contiguous; gamma (h, d).
Vec qk_norm_fwd(const Vec& x, const Vec& gamma, int t, int h, int d, double eps);
void qk_norm_bwd(const Vec& x, const Vec& gamma, const Vec& dy, int t, int h, int d, double eps,
                 Vec* dx, Vec* dgamma);

// x (n, c). Train: batch stats (biased variance), running stats updated in place (unbiased).
// Eval: running stats. mean_used/rstd_used (c) returned when non-null.
Vec batch_norm_fwd(const Vec& x, int n, int c, const Vec& gamma, const Vec& beta, Vec& running_mean,
                   Vec& running_var, bool training, double momentum, double eps);
void batch_norm_bwd(const Vec& x, const Vec& dy, int n, int c, const Vec& gamma,
                    const Vec& running_mean, const Vec& running_var, bool training, double eps,
                    Vec* dx, Vec* dgamma, Vec* dbeta);

}  // namespace rpf::ref
