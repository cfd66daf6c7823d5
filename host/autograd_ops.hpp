// Differentiable ops on Vars: each runs the device forward, and when an input needs a gradient
// records a closure that runs the device backward ops and accumulates (+=) into the inputs.
// Families beyond element-wise (linear, norms, attention, ...) live beside their kernels in
// host/ops and are wrapped here as they land.
#pragma once
#include "host/autograd.hpp"
#include "host/ops/attention.hpp"
#include "host/ops/elementwise.hpp"
#include "host/ops/matmul.hpp"
#include "host/ops/norm.hpp"

namespace rpf::ag {

Var add(Tape& tape, const Var& a, const Var& b);  // broadcasting
Var sub(Tape& tape, const Var& a, const Var& b);
Var mul(Tape& tape, const Var& a, const Var& b);
Var scale(Tape& tape, const Var& x, float alpha, float beta = 0);
Var activation(Tape& tape, ops::Act act, const Var& x);
inline Var gelu(Tape& tape, const Var& x) { return activation(tape, ops::Act::kGelu, x); }  // erf
Var geglu(Tape& tape, const Var& x);
Var view(Tape& tape, const Var& x, const Shape& shape);

// nn.Linear: x (..., K), w (N, K), b (N) or null -> (..., N).
Var linear(Tape& tape, const Var& x, const Var& w, const Var& b);
// LayerNorm over the last dim; gamma/beta null for elementwise_affine=False.
Var layer_norm(Tape& tape, const Var& x, const Var& gamma, const Var& beta, float eps = 1e-5f);
// AdaLN: LN_noaffine(h) * (1 + scale[b]) + shift[b]; h (B, N, C), mod (B, 2C) = [scale, shift].
Var adaln(Tape& tape, const Var& h, const Var& mod, float eps = 1e-5f);
// Column concatenation of 2-D Vars with equal rows: (R, sum C_i).
Var concat_cols(Tape& tape, const std::vector<Var>& parts);
// Columns [start, start + len) of a 2-D Var.
Var slice_cols(Tape& tape, const Var& x, int64_t start, int64_t len);
// QK-norm of a packed qkv (T, 3*H*D): q and k blocks normalised with gains gq, gk (H, D);
// the v block passes through. Returns a new packed (T, 3*H*D).
Var qk_norm_packed(Tape& tape, const Var& qkv, const Var& gq, const Var& gk, int heads);
// a (M, K) @ b (K, N).
Var matmul(Tape& tape, const Var& a, const Var& b);
// Variable-length multi-head self-attention over packed qkv (T, 3*H*D) (channel s*H*D + h*D + d
// for s = q, k, v); segments [cu[i], cu[i+1]) attend within themselves; softmax scale
// 1/sqrt(D). Returns (T, H*D).
Var attention(Tape& tape, const Var& qkv, const ops::AttnSegments& seg, int heads);
// mean((pred - target)^2) over every element (F.mse_loss, reduction "mean").
Var mse_loss(Tape& tape, const Var& pred, const Tensor& target);

}  // namespace rpf::ag
