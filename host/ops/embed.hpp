// Positional encodings (cl_kernels/embed.cl) with backward w.r.t. their inputs: the diffusers
// `Timesteps` sinusoidal embedding (RPF: dim 256, flip_sin_to_cos, shift 0, raw t) and the
// NeRF encoding (10 frequencies 2^k, no pi; 63 columns for 3-d input, 21 for 1-d). Outputs may
// be column blocks of a wider tensor (unit column stride, any row stride).
#pragma once
#include "host/tensor.hpp"

namespace rpf::ops {

struct TimestepEmbedConfig {
    int dim = 256;
    bool flip_sin_to_cos = true;        // [cos, sin] instead of [sin, cos]
    float downscale_freq_shift = 0.0f;  // freq_k = exp(-ln(max_period) k / (dim/2 - shift))
    float max_period = 10000.0f;
    float scale = 1.0f;  // multiplies the argument
};
// t (B,) -> (B, dim).
Tensor timestep_embedding_fwd(const Tensor& t, const TimestepEmbedConfig& cfg = {});
void timestep_embedding_fwd_into(const Tensor& t, const TimestepEmbedConfig& cfg, Tensor& out);
// dt (B,) from dy (B, dim) (unit column stride).
Tensor timestep_embedding_bwd(const Tensor& t, const Tensor& dy,
                              const TimestepEmbedConfig& cfg = {});
void timestep_embedding_bwd_into(const Tensor& t, const Tensor& dy, const TimestepEmbedConfig& cfg,
                                 Tensor& dt);

// x (R, d) -> (R, d * (include_input + 2 * n_freq)), layout p, sin(f0 p), cos(f0 p), sin(f1 p)...
int64_t nerf_width(int64_t d, int n_freq = 10, bool include_input = true);
Tensor nerf_encoding_fwd(const Tensor& x, int n_freq = 10, bool include_input = true);
void nerf_encoding_fwd_into(const Tensor& x, int n_freq, bool include_input, Tensor& out);
// dx (R, d) from dy (R, width) (unit column stride, e.g. a column block of a wider gradient).
Tensor nerf_encoding_bwd(const Tensor& x, const Tensor& dy, int n_freq = 10,
                         bool include_input = true);
void nerf_encoding_bwd_into(const Tensor& x, const Tensor& dy, int n_freq, bool include_input,
                            Tensor& dx);  // dx (R, d) contiguous

}  // namespace rpf::ops
