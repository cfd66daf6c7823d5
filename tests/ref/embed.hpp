// Double-precision references of the positional encodings in host/ops/embed.hpp: the diffusers
// `Timesteps` sinusoidal embedding and the NeRF encoding, with gradients w.r.t. the input.
#pragma once
#include <vector>

namespace rpf::ref {

using Vec = std::vector<double>;

// t (b) -> (b, dim): freq_k = exp(-ln(max_period) k / (dim/2 - shift)), a = scale t freq_k,
// [sin a, cos a] ([cos, sin] when flip), zero column when dim is odd.
Vec timestep_embedding(const Vec& t, int dim, bool flip, double shift, double max_period,
                       double scale);
Vec timestep_embedding_bwd(const Vec& t, const Vec& dy, int dim, bool flip, double shift,
                           double max_period, double scale);

// x (r, d) -> (r, d * (inc + 2 f)): [x, sin(2^0 x), cos(2^0 x), sin(2^1 x), ...].
Vec nerf_encoding(const Vec& x, int r, int d, int n_freq, bool inc);
Vec nerf_encoding_bwd(const Vec& x, const Vec& dy, int r, int d, int n_freq, bool inc);

}  // namespace rpf::ref
