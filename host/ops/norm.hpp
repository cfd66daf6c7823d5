// Normalisation ops (cl_kernels/norm.cl) with their backward passes: LayerNorm with or without
// affine, AdaLN modulation, the per-head L2 QK-norm (MultiHeadRMSNorm of the RPF DiT) and
// BatchNorm1d in train and eval mode. Parameter gradients are accumulated:
// d = beta_acc * d + new (beta_acc 0 overwrites). Column reductions are deterministic.
#pragma once
#include "host/tensor.hpp"

namespace rpf::ops {

// ---- LayerNorm over the last dimension. gamma/beta (C) both defined, or both undefined.
struct LayerNormOut {
    Tensor y;     // x.shape()
    Tensor mean;  // (rows,) rows = numel / C
    Tensor rstd;  // (rows,) 1 / sqrt(var + eps), biased variance
};
LayerNormOut layer_norm_fwd(const Tensor& x, const Tensor& gamma, const Tensor& beta,
                            float eps = 1e-5f);
// Same into given contiguous outputs (out.y x.shape(), out.mean/out.rstd (rows,)).
void layer_norm_fwd_into(const Tensor& x, const Tensor& gamma, const Tensor& beta, float eps,
                         LayerNormOut& out);
// dx (x.shape()); dgamma/dbeta (C) accumulated when non-null (affine only).
Tensor layer_norm_bwd(const Tensor& x, const Tensor& dy, const Tensor& mean, const Tensor& rstd,
                      const Tensor& gamma, Tensor* dgamma, Tensor* dbeta, float beta_acc = 0.0f);
void layer_norm_bwd_into(const Tensor& x, const Tensor& dy, const Tensor& mean, const Tensor& rstd,
                         const Tensor& gamma, Tensor& dx, Tensor* dgamma, Tensor* dbeta,
                         float beta_acc = 0.0f);

// ---- AdaLN modulation: y = xhat * (1 + scale[b]) + shift[b] for the N rows of object b.
// xhat (B, N, C) contiguous; scale, shift (B, C) with unit column stride (row stride free,
// e.g. the halves of a (B, 2C) projection).
Tensor adaln_modulate_fwd(const Tensor& xhat, const Tensor& scale, const Tensor& shift);
void adaln_modulate_fwd_into(const Tensor& xhat, const Tensor& scale, const Tensor& shift,
                             Tensor& y);  // y (B, N, C) contiguous
struct AdaLnGrads {
    Tensor dxhat;   // (B, N, C)
    Tensor dscale;  // (B, C)
    Tensor dshift;  // (B, C)
};
AdaLnGrads adaln_modulate_bwd(const Tensor& xhat, const Tensor& scale, const Tensor& dy);
// Writes into given outputs: dxhat contiguous; dscale/dshift (B, C) views with unit column
// stride (e.g. halves of a (B, 2C) gradient), accumulated with beta_acc.
void adaln_modulate_bwd_into(const Tensor& xhat, const Tensor& scale, const Tensor& dy,
                             Tensor& dxhat, Tensor& dscale, Tensor& dshift, float beta_acc);

// ---- QK-norm: per head h of D dims, y = x / max(|x|_2, eps) * gamma[h] * sqrt(D).
// x (T, H*D) with unit column stride and any row stride (e.g. x = qkv.narrow(1, 0, H*D) of a
// packed (T, 3*H*D) tensor); gamma (H, D) contiguous.
constexpr float kQkNormEps = 1e-6f;
Tensor qk_norm_fwd(const Tensor& x, const Tensor& gamma, float eps = kQkNormEps);  // contiguous
// out (T, H*D) with unit column stride; may be x itself (in-place).
void qk_norm_fwd_into(const Tensor& x, const Tensor& gamma, Tensor& out, float eps = kQkNormEps);
// dx (T, H*D) contiguous; dgamma (H, D) accumulated when non-null.
Tensor qk_norm_bwd(const Tensor& x, const Tensor& gamma, const Tensor& dy, Tensor* dgamma,
                   float beta_acc = 0.0f, float eps = kQkNormEps);
// dx any (T, H*D) view with unit column stride (e.g. a block of a (T, 3*H*D) gradient).
void qk_norm_bwd_into(const Tensor& x, const Tensor& gamma, const Tensor& dy, Tensor& dx,
                      Tensor* dgamma, float beta_acc = 0.0f, float eps = kQkNormEps);

// ---- BatchNorm1d over (N, C), affine. PTv3 (Pointcept) uses eps 1e-3 and momentum 0.01;
// PyTorch's defaults are eps 1e-5, momentum 0.1.
constexpr float kPtv3BnEps = 1e-3f;
constexpr float kPtv3BnMomentum = 0.01f;
struct BatchNormOut {
    Tensor y;     // (N, C)
    Tensor mean;  // (C,) statistics used for normalising: batch (train) or running (eval)
    Tensor rstd;  // (C,) 1 / sqrt(var + eps)
};
// Train (N >= 2): batch mean and biased variance normalise; running_mean/var (C) are updated
// in place with momentum m: r = (1 - m) r + m * stat, unbiased variance. Eval: running stats.
BatchNormOut batch_norm_fwd(const Tensor& x, const Tensor& gamma, const Tensor& beta,
                            Tensor& running_mean, Tensor& running_var, bool training,
                            float momentum, float eps);
// Same into given contiguous outputs.
void batch_norm_fwd_into(const Tensor& x, const Tensor& gamma, const Tensor& beta,
                         Tensor& running_mean, Tensor& running_var, bool training, float momentum,
                         float eps, BatchNormOut& out);
// dx (N, C); dgamma/dbeta (C) accumulated when non-null. `training` as in the forward; mean
// and rstd are the forward's out.mean/out.rstd.
Tensor batch_norm_bwd(const Tensor& x, const Tensor& dy, const Tensor& mean, const Tensor& rstd,
                      const Tensor& gamma, bool training, Tensor* dgamma, Tensor* dbeta,
                      float beta_acc = 0.0f);
void batch_norm_bwd_into(const Tensor& x, const Tensor& dy, const Tensor& mean, const Tensor& rstd,
                         const Tensor& gamma, bool training, Tensor& dx, Tensor* dgamma,
                         Tensor* dbeta, float beta_acc = 0.0f);

}  // namespace rpf::ops
