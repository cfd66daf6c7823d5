// Fused element-wise kernels of the PTv3 encoder (host/ops/ptv3_fused.hpp): GELU (exact erf
// form, common.clh's rpf_gelu_erf) forward/backward as straight-line kernels (PoCL vectorises
// them; the generic activation kernel's run-time switch made it ~10x slower), the DropPath
// residual out = y + h * m[row] with its row-scale backward, and a row gather that copies
// float4s (the generic one divides per element).

// rpf_gelu_erf / rpf_gelu_erf_grad of common.clh on float8 (same formulas; 8 elements per
// work-item run ~1.6x faster than one on PoCL).
inline float8 ptv3_cdf8(float8 x) {
    float8 z = fabs(x) * 0.70710678118654752f;
    float8 t = 1.0f / (1.0f + 0.5f * z);
    float8 p = -1.26551223f + t * (1.00002368f + t * (0.37409196f + t * (0.09678418f +
               t * (-0.18628806f + t * (0.27886807f + t * (-1.13520398f + t * (1.48851587f +
               t * (-0.82215223f + t * 0.17087277f))))))));
    float8 h = 0.5f * t * exp(p - z * z);
    return select(1.0f - h, h, x < 0.0f);
}

// y = GELU(x) for n elements: work-item i handles elements [8i, 8i + 8) (the last one the
// n % 8 tail, scalar). Grid: ceil(n / 8).
__kernel void ptv3_gelu_fwd(__global const float* x, int x_off, __global float* y, int y_off,
                            int n) {
    int i = RPF_GID0, e = i * 8;
    if (e >= n) return;
    if (e + 8 <= n) {
        float8 v = vload8(0, x + x_off + e);
        vstore8(v * ptv3_cdf8(v), 0, y + y_off + e);
        return;
    }
    for (; e < n; ++e) y[y_off + e] = rpf_gelu_erf(x[x_off + e]);
}

// dx = dy * GELU'(x), GELU'(x) = Phi(x) + x phi(x). Grid: ceil(n / 8), as ptv3_gelu_fwd.
__kernel void ptv3_gelu_bwd(__global const float* x, int x_off, __global const float* dy,
                            int dy_off, __global float* dx, int dx_off, int n) {
    int i = RPF_GID0, e = i * 8;
    if (e >= n) return;
    if (e + 8 <= n) {
        float8 v = vload8(0, x + x_off + e);
        float8 pdf = 0.39894228040143268f * exp(-0.5f * v * v);
        float8 g = ptv3_cdf8(v) + v * pdf;
        vstore8(vload8(0, dy + dy_off + e) * g, 0, dx + dx_off + e);
        return;
    }
    for (; e < n; ++e) dx[dx_off + e] = dy[dy_off + e] * rpf_gelu_erf_grad(x[x_off + e]);
}

// out[r, c] = y[r, c] + h[r, c] * m[r] (has_y) or h[r, c] * m[r] (!has_y); rows of `cols`
// contiguous floats. 2-D range (cols, rows).
__kernel void ptv3_row_scale_add(__global const float* y, int y_off, int has_y,
                                 __global const float* h, int h_off, __global const float* m,
                                 int m_off, __global float* out, int o_off, int rows, int cols) {
    int c = (int)get_global_id(0), r = (int)get_global_id(1);
    if (c >= cols || r >= rows) return;
    int e = r * cols + c;
    float v = h[h_off + e] * m[m_off + r];
    out[o_off + e] = has_y ? y[y_off + e] + v : v;
}

// out[r, :] = src[idx[r], :] (zero row when idx[r] is outside [0, n_src)), rows of c floats.
// Work-item (q, r) copies the 4 floats [4q, 4q + 4) of row r when c % 4 == 0 (vec4), else
// one float. 2-D range (c / 4 or c, m).
__kernel void ptv3_gather_rows(__global const float* src, int s_off, __global const int* idx,
                               int i_off, __global float* out, int o_off, int m, int c,
                               int n_src, int vec4) {
    int q = (int)get_global_id(0), r = (int)get_global_id(1);
    if (r >= m) return;
    int s = idx[i_off + r];
    bool ok = s >= 0 && s < n_src;
    if (vec4) {
        if (q * 4 >= c) return;
        float4 v = ok ? vload4(0, src + s_off + (long)s * c + q * 4) : (float4)(0.0f);
        vstore4(v, 0, out + o_off + (long)r * c + q * 4);
    } else {
        if (q >= c) return;
        out[o_off + (long)r * c + q] = ok ? src[s_off + (long)s * c + q] : 0.0f;
    }
}
