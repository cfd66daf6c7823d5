// Positional encodings with their backward passes: the diffusers `Timesteps` sinusoidal
// embedding of raw t (freq_k = exp(-ln(max_period) k / (dim/2 - shift)), [sin, cos] halves,
// flip_sin_to_cos puts cos first, odd dim zero-padded) and the NeRF encoding
// gamma(p) = [p, sin(2^0 p), cos(2^0 p), ..., sin(2^(F-1) p), cos(2^(F-1) p)] (no pi), each
// term covering all d input dims. Outputs and output gradients are row blocks with a row
// stride, so an encoding can be written straight into its columns of a wider feature tensor.

inline float rpf_ts_freq(int k, int nhalf, float shift, float log_max_period) {
    return exp(-log_max_period * (float)k / ((float)nhalf - shift));
}

// One work-item per (b, j): out[b, j], j < dim.
__kernel void timestep_embed_fwd(__global const float* t, int t_off, __global float* out,
                                 int o_off, int o_ld, int batch, int dim, int flip, float shift,
                                 float log_max_period, float scale) {
    int i = RPF_GID0;
    if (i >= batch * dim) return;
    int b = i / dim, j = i % dim, nhalf = dim / 2;
    float v = 0.0f;
    if (j < 2 * nhalf) {
        int k = j % nhalf;
        bool first = j < nhalf;                  // first nhalf: sin, or cos when flipped
        bool is_sin = flip ? !first : first;
        float a = scale * t[t_off + b] * rpf_ts_freq(k, nhalf, shift, log_max_period);
        v = is_sin ? sin(a) : cos(a);
    }
    out[o_off + b * o_ld + j] = v;
}

// dt[b] = sum_k scale freq_k (cos(a_k) dsin_k - sin(a_k) dcos_k).
__kernel void timestep_embed_bwd(__global const float* t, int t_off, __global const float* dy,
                                 int dy_off, int dy_ld, __global float* dt, int dt_off,
                                 int batch, int dim, int flip, float shift, float log_max_period,
                                 float scale) {
    int b = RPF_GID0;
    if (b >= batch) return;
    int nhalf = dim / 2;
    float acc = 0.0f;
    __global const float* d = dy + dy_off + b * dy_ld;
    for (int k = 0; k < nhalf; ++k) {
        float f = scale * rpf_ts_freq(k, nhalf, shift, log_max_period);
        float a = f * t[t_off + b];
        float ds = flip ? d[nhalf + k] : d[k], dc = flip ? d[k] : d[nhalf + k];
        acc += f * (cos(a) * ds - sin(a) * dc);
    }
    dt[dt_off + b] = acc;
}

// One work-item per (row, coordinate e); width = d * (inc + 2 * n_freq). The frequencies go
// eight at a time through float8 sin/cos (PoCL's per-element sin/cos calls were 20 ns each).
// 2^k p is exact (power-of-two scaling), as the scalar ldexp(p, k) was.
__kernel void nerf_embed_fwd(__global const float* x, int x_off, __global float* out, int o_off,
                             int o_ld, int rows, int d, int n_freq, int inc) {
    int i = RPF_GID0;
    if (i >= rows * d) return;
    int r = i / d, e = i % d;
    float p = x[x_off + i];
    __global float* o = out + o_off + r * o_ld + e;
    if (inc) o[0] = p;
    o += inc * d;
    const float8 pow2 = (float8)(1.0f, 2.0f, 4.0f, 8.0f, 16.0f, 32.0f, 64.0f, 128.0f);
    for (int k0 = 0; k0 < n_freq; k0 += 8) {
        float8 a = p * ldexp(1.0f, k0) * pow2;
        float8 sn = sin(a), cs = cos(a);
        float sv[8], cv[8];
        vstore8(sn, 0, sv);
        vstore8(cs, 0, cv);
        int m = min(8, n_freq - k0);
        for (int j = 0; j < m; ++j) {
            o[(2 * (k0 + j)) * d] = sv[j];
            o[(2 * (k0 + j) + 1) * d] = cv[j];
        }
    }
}

// dx[r, e] = [inc] dy_p + sum_k 2^k (cos(2^k p) dy_sin_k - sin(2^k p) dy_cos_k).
__kernel void nerf_embed_bwd(__global const float* x, int x_off, __global const float* dy,
                             int dy_off, int dy_ld, __global float* dx, int dx_off, int rows,
                             int d, int n_freq, int inc) {
    int i = RPF_GID0;
    if (i >= rows * d) return;
    int r = i / d, e = i % d;
    float p = x[x_off + i];
    __global const float* g = dy + dy_off + r * dy_ld;
    float acc = inc ? g[e] : 0.0f;
    for (int k = 0; k < n_freq; ++k) {
        float f = ldexp(1.0f, k);
        float a = f * p;
        int base = (inc + 2 * k) * d + e;
        acc += f * (cos(a) * g[base] - sin(a) * g[base + d]);
    }
    dx[dx_off + i] = acc;
}
