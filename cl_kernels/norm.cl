// Normalisation kernels with their backward passes: LayerNorm (optional affine; saves mean and
// rstd per row), AdaLN modulation (per-object scale/shift rows), the per-head L2 QK-norm on
// strided row blocks, BatchNorm1d (train: batch statistics; eval: running statistics).
// Column reductions (dgamma, dbeta, batch statistics) are deterministic: fixed chunks of
// RPF_NORM_CHUNK rows give partial sums, a second kernel adds the chunks in order.

#define RPF_NORM_CHUNK 64

// ---------------------------------------------------------------- LayerNorm

// Sum of the 8 lanes.
inline float rpf_hsum8(float8 v) {
    float4 h = v.lo + v.hi;
    float2 q = h.lo + h.hi;
    return q.x + q.y;
}

// One work-item per row, the row in float8 chunks (c8 = c rounded down to 8) and a scalar tail.
// x, y: (rows, c) contiguous; mean, rstd: (rows).
__kernel void layer_norm_fwd(__global const float* x, int x_off, __global float* y, int y_off,
                             __global const float* gamma, int g_off, __global const float* beta,
                             int b_off, __global float* mean, int m_off, __global float* rstd,
                             int r_off, int rows, int c, float eps, int affine) {
    int r = RPF_GID0;
    if (r >= rows) return;
    __global const float* xr = x + x_off + (long)r * c;
    __global float* yr = y + y_off + (long)r * c;
    gamma += g_off, beta += b_off;
    int c8 = c & ~7;
    float8 s8 = 0.0f;
    for (int j = 0; j < c8; j += 8) s8 += vload8(0, xr + j);
    float s = rpf_hsum8(s8);
    for (int j = c8; j < c; ++j) s += xr[j];
    float mu = s / (float)c;
    float8 v8 = 0.0f;
    for (int j = 0; j < c8; j += 8) {
        float8 d = vload8(0, xr + j) - mu;
        v8 += d * d;
    }
    float v = rpf_hsum8(v8);
    for (int j = c8; j < c; ++j) {
        float d = xr[j] - mu;
        v += d * d;
    }
    float rs = 1.0f / sqrt(v / (float)c + eps);
    if (affine) {
        for (int j = 0; j < c8; j += 8)
            vstore8((vload8(0, xr + j) - mu) * rs * vload8(0, gamma + j) + vload8(0, beta + j), 0,
                    yr + j);
        for (int j = c8; j < c; ++j) yr[j] = (xr[j] - mu) * rs * gamma[j] + beta[j];
    } else {
        for (int j = 0; j < c8; j += 8) vstore8((vload8(0, xr + j) - mu) * rs, 0, yr + j);
        for (int j = c8; j < c; ++j) yr[j] = (xr[j] - mu) * rs;
    }
    mean[m_off + r] = mu;
    rstd[r_off + r] = rs;
}

// dx per row: g = dy*gamma; dx = rstd * (g - mean(g) - xhat * mean(g * xhat)).
__kernel void layer_norm_bwd_dx(__global const float* x, int x_off, __global const float* dy,
                                int dy_off, __global const float* mean, int m_off,
                                __global const float* rstd, int r_off,
                                __global const float* gamma, int g_off, __global float* dx,
                                int dx_off, int rows, int c, int affine) {
    int r = RPF_GID0;
    if (r >= rows) return;
    __global const float* xr = x + x_off + (long)r * c;
    __global const float* dyr = dy + dy_off + (long)r * c;
    __global float* dxr = dx + dx_off + (long)r * c;
    gamma += g_off;
    float mu = mean[m_off + r], rs = rstd[r_off + r];
    int c8 = c & ~7;
    float8 sg8 = 0.0f, sgx8 = 0.0f;
    for (int j = 0; j < c8; j += 8) {
        float8 g = affine ? vload8(0, dyr + j) * vload8(0, gamma + j) : vload8(0, dyr + j);
        sg8 += g;
        sgx8 += g * (vload8(0, xr + j) - mu) * rs;
    }
    float sg = rpf_hsum8(sg8), sgx = rpf_hsum8(sgx8);
    for (int j = c8; j < c; ++j) {
        float g = affine ? dyr[j] * gamma[j] : dyr[j];
        sg += g;
        sgx += g * (xr[j] - mu) * rs;
    }
    float inv_c = 1.0f / (float)c;
    sg *= inv_c;
    sgx *= inv_c;
    for (int j = 0; j < c8; j += 8) {
        float8 g = affine ? vload8(0, dyr + j) * vload8(0, gamma + j) : vload8(0, dyr + j);
        float8 xh = (vload8(0, xr + j) - mu) * rs;
        vstore8(rs * (g - sg - xh * sgx), 0, dxr + j);
    }
    for (int j = c8; j < c; ++j) {
        float g = affine ? dyr[j] * gamma[j] : dyr[j];
        float xh = (xr[j] - mu) * rs;
        dxr[j] = rs * (g - sg - xh * sgx);
    }
}

// ---------------------------------------------------------------- shared column reductions

// Partial column sums over chunks of RPF_NORM_CHUNK rows, within `groups` groups of
// `group_rows` rows each (groups = objects for AdaLN, 1 otherwise). One work-item per
// (group, chunk, column). With xhat = x normalised by `stats_mode`:
//   0: xhat = x;  1: (x - a[row]) * b[row];  2: (x - a[col]) * b[col];
//   3: x * b[row * heads + col / head_dim]   (QK-norm: b holds sqrt(D) / max(|x|, eps))
// writes p_xdy[(g, k, col)] = sum dy * xhat and, when want_dy, p_dy[(g, k, col)] = sum dy.
__kernel void norm_grad_partials(__global const float* x, int x_off, int ldx,
                            __global const float* dy, int dy_off, int lddy,
                            __global const float* a, int a_off, __global const float* b,
                            int b_off, int stats_mode, int head_dim, int heads,
                            __global float* p_xdy, __global float* p_dy, int want_dy,
                            int groups, int group_rows, int c, int nchunk) {
    int i = RPF_GID0;
    if (i >= groups * nchunk * c) return;
    int col = i % c, k = (i / c) % nchunk, g = i / (c * nchunk);
    int r0 = g * group_rows + k * RPF_NORM_CHUNK;
    int r1 = min(r0 + RPF_NORM_CHUNK, (g + 1) * group_rows);
    float sxd = 0.0f, sd = 0.0f;
    for (int r = r0; r < r1; ++r) {
        float xv = x[x_off + (long)r * ldx + col];
        float d = dy[dy_off + (long)r * lddy + col];
        float xh;
        if (stats_mode == 0) xh = xv;
        else if (stats_mode == 1) xh = (xv - a[a_off + r]) * b[b_off + r];
        else if (stats_mode == 2) xh = (xv - a[a_off + col]) * b[b_off + col];
        else xh = xv * b[b_off + r * heads + col / head_dim];
        sxd += d * xh;
        sd += d;
    }
    p_xdy[i] = sxd;
    if (want_dy) p_dy[i] = sd;
}

// out[g * out_ld + col] = beta * out[...] + alpha * sum_k partial[(g, k, col)], k in order.
__kernel void norm_partials_finish(__global const float* partial, int nchunk, int c, int groups,
                              __global float* out, int out_off, int out_ld, float alpha,
                              float beta) {
    int i = RPF_GID0;
    if (i >= groups * c) return;
    int col = i % c, g = i / c;
    float s = 0.0f;
    for (int k = 0; k < nchunk; ++k) s += partial[((long)g * nchunk + k) * c + col];
    int o = out_off + g * out_ld + col;
    out[o] = beta != 0.0f ? beta * out[o] + alpha * s : alpha * s;
}

// out = beta * out + in (n elements).
__kernel void norm_accumulate(__global const float* in, __global float* out, int out_off, int n,
                         float beta) {
    int i = RPF_GID0;
    if (i >= n) return;
    out[out_off + i] = beta != 0.0f ? beta * out[out_off + i] + in[i] : in[i];
}

// ---------------------------------------------------------------- AdaLN modulation

// y[r, j] = x[r, j] * (1 + scale[b, j]) + shift[b, j], b = r / n_per (x, y contiguous;
// scale/shift rows may be strided views, e.g. the two halves of a (B, 2C) tensor).
__kernel void adaln_modulate_fwd(__global const float* x, int x_off, __global const float* scale,
                                 int s_off, int s_ld, __global const float* shift, int t_off,
                                 int t_ld, __global float* y, int y_off, int n_per, int c,
                                 int rows) {
    int j = RPF_VEC8_BASE, r = (int)get_global_id(1);
    if (j >= c || r >= rows) return;
    int b = r / n_per;
    x += x_off + r * c + j, y += y_off + r * c + j;
    scale += s_off + b * s_ld + j, shift += t_off + b * t_ld + j;
    int m = RPF_VEC8_COUNT(j, c);
    rpf_store8(rpf_load8(x, m) * (1.0f + rpf_load8(scale, m)) + rpf_load8(shift, m), y, m);
}

// dx = dy * (1 + scale[b]).
__kernel void adaln_modulate_bwd_dx(__global const float* dy, int dy_off,
                                    __global const float* scale, int s_off, int s_ld,
                                    __global float* dx, int dx_off, int n_per, int c, int rows) {
    int j = RPF_VEC8_BASE, r = (int)get_global_id(1);
    if (j >= c || r >= rows) return;
    int b = r / n_per;
    dy += dy_off + r * c + j, dx += dx_off + r * c + j, scale += s_off + b * s_ld + j;
    int m = RPF_VEC8_COUNT(j, c);
    rpf_store8(rpf_load8(dy, m) * (1.0f + rpf_load8(scale, m)), dx, m);
}

// ---------------------------------------------------------------- QK-norm (MultiHeadRMSNorm)

// Sum of squares of x[0..d) in float8 chunks and a scalar tail.
inline float rpf_sumsq(__global const float* x, int d) {
    int d8 = d & ~7;
    float8 s8 = 0.0f;
    for (int j = 0; j < d8; j += 8) {
        float8 v = vload8(0, x + j);
        s8 += v * v;
    }
    float s = rpf_hsum8(s8);
    for (int j = d8; j < d; ++j) s += x[j] * x[j];
    return s;
}

// One work-item per (row, head): y = x / max(|x|, eps) * gamma[h] * sqrt(D). x and y are row
// blocks of H*D columns with row strides ldx/ldy (they may alias: in-place normalisation).
__kernel void qk_norm_fwd(__global const float* x, int x_off, int ldx,
                          __global const float* gamma, int g_off, __global float* y, int y_off,
                          int ldy, int rows, int heads, int d, float eps) {
    int i = RPF_GID0;
    if (i >= rows * heads) return;
    int r = i / heads, h = i % heads;
    __global const float* xr = x + x_off + (long)r * ldx + h * d;
    __global float* yr = y + y_off + (long)r * ldy + h * d;
    __global const float* gr = gamma + g_off + h * d;
    int d8 = d & ~7;  // float8 chunks, then a scalar tail
    float ss = rpf_sumsq(xr, d);
    float f = sqrt((float)d) / fmax(sqrt(ss), eps);
    for (int j = 0; j < d8; j += 8) vstore8(vload8(0, xr + j) * f * vload8(0, gr + j), 0, yr + j);
    for (int j = d8; j < d; ++j) yr[j] = xr[j] * f * gr[j];
}

// u = x / s, s = max(|x|, eps); du = dy * gamma * sqrt(D);
// dx = (du - u (u . du)) / s when |x| > eps, else du / eps. Writes rinv[r, h] = sqrt(D) / s
// for the dgamma reduction.
__kernel void qk_norm_bwd_dx(__global const float* x, int x_off, int ldx,
                             __global const float* gamma, int g_off, __global const float* dy,
                             int dy_off, int lddy, __global float* dx, int dx_off, int lddx,
                             __global float* rinv, int rows, int heads, int d, float eps) {
    int i = RPF_GID0;
    if (i >= rows * heads) return;
    int r = i / heads, h = i % heads;
    __global const float* xr = x + x_off + (long)r * ldx + h * d;
    __global const float* dyr = dy + dy_off + (long)r * lddy + h * d;
    __global float* dxr = dx + dx_off + (long)r * lddx + h * d;
    __global const float* gr = gamma + g_off + h * d;
    float sd = sqrt((float)d);
    int d8 = d & ~7;  // float8 chunks, then a scalar tail
    float ss = rpf_sumsq(xr, d);
    float n = sqrt(ss);
    float s = fmax(n, eps);
    float inv_s = 1.0f / s;
    float dot = 0.0f;
    if (n > eps) {
        float8 dot8 = 0.0f;
        for (int j = 0; j < d8; j += 8)
            dot8 += vload8(0, xr + j) * inv_s * vload8(0, dyr + j) * vload8(0, gr + j) * sd;
        dot = rpf_hsum8(dot8);
        for (int j = d8; j < d; ++j) dot += xr[j] * inv_s * dyr[j] * gr[j] * sd;
    }
    for (int j = 0; j < d8; j += 8) {
        float8 du = vload8(0, dyr + j) * vload8(0, gr + j) * sd;
        vstore8((du - vload8(0, xr + j) * inv_s * dot) * inv_s, 0, dxr + j);
    }
    for (int j = d8; j < d; ++j) {
        float du = dyr[j] * gr[j] * sd;
        dxr[j] = (du - xr[j] * inv_s * dot) * inv_s;
    }
    rinv[i] = sd * inv_s;
}

// ---------------------------------------------------------------- BatchNorm1d

// Partial column sums of x (mode 0) or (x - mean[col])^2 (mode 1) over chunks of rows.
__kernel void batch_norm_stat_partials(__global const float* x, int x_off, __global const float* mean,
                               int m_off, int mode, __global float* partial, int rows, int c,
                               int nchunk) {
    int i = RPF_GID0;
    if (i >= nchunk * c) return;
    int col = i % c, k = i / c;
    int r0 = k * RPF_NORM_CHUNK, r1 = min(r0 + RPF_NORM_CHUNK, rows);
    float s = 0.0f;
    float mu = mode == 1 ? mean[m_off + col] : 0.0f;
    for (int r = r0; r < r1; ++r) {
        float v = x[x_off + (long)r * c + col];
        if (mode == 1) {
            v -= mu;
            v *= v;
        }
        s += v;
    }
    partial[i] = s;
}

// Train: rstd from the biased batch variance; running stats updated with the unbiased one.
__kernel void batch_norm_finalize_train(__global const float* var, __global float* rstd, int r_off,
                                __global const float* mean, int m_off, __global float* run_mean,
                                int rm_off, __global float* run_var, int rv_off, int c, int rows,
                                float eps, float momentum) {
    int j = RPF_GID0;
    if (j >= c) return;
    float v = var[j];
    rstd[r_off + j] = 1.0f / sqrt(v + eps);
    float unbiased = v * (float)rows / (float)(rows - 1);
    float mu = mean[m_off + j];
    run_mean[rm_off + j] = (1.0f - momentum) * run_mean[rm_off + j] + momentum * mu;
    run_var[rv_off + j] = (1.0f - momentum) * run_var[rv_off + j] + momentum * unbiased;
}

// Eval: mean and rstd from the running statistics.
__kernel void batch_norm_finalize_eval(__global const float* run_mean, int rm_off,
                               __global const float* run_var, int rv_off, __global float* mean,
                               int m_off, __global float* rstd, int r_off, int c, float eps) {
    int j = RPF_GID0;
    if (j >= c) return;
    mean[m_off + j] = run_mean[rm_off + j];
    rstd[r_off + j] = 1.0f / sqrt(run_var[rv_off + j] + eps);
}

__kernel void batch_norm_apply(__global const float* x, int x_off, __global const float* mean,
                       int m_off, __global const float* rstd, int r_off,
                       __global const float* gamma, int g_off,
                       __global const float* beta, int b_off, __global float* y, int y_off,
                       int c, int rows) {
    // 2-D range (ceil(c / 8), rows), 8 columns per work-item (common.clh).
    int j = RPF_VEC8_BASE, r = (int)get_global_id(1);
    if (j >= c || r >= rows) return;
    x += x_off + r * c + j, y += y_off + r * c + j;
    mean += m_off + j, rstd += r_off + j, gamma += g_off + j, beta += b_off + j;
    int m = RPF_VEC8_COUNT(j, c);
    float8 xh = (rpf_load8(x, m) - rpf_load8(mean, m)) * rpf_load8(rstd, m);
    rpf_store8(xh * rpf_load8(gamma, m) + rpf_load8(beta, m), y, m);
}

// dx = gamma * rstd * (dy - [train] (sum_dy + xhat * sum_dyxhat) / N).
__kernel void batch_norm_bwd_dx(__global const float* x, int x_off, __global const float* dy, int dy_off,
                        __global const float* mean, int m_off, __global const float* rstd,
                        int r_off, __global const float* gamma, int g_off,
                        __global const float* sum_dy,
                        __global const float* sum_dyxh, __global float* dx, int dx_off, int c,
                        int rows, int training) {
    // 2-D range (ceil(c / 8), rows), 8 columns per work-item (common.clh).
    int j = RPF_VEC8_BASE, r = (int)get_global_id(1);
    if (j >= c || r >= rows) return;
    x += x_off + r * c + j, dy += dy_off + r * c + j, dx += dx_off + r * c + j;
    mean += m_off + j, rstd += r_off + j, gamma += g_off + j, sum_dy += j, sum_dyxh += j;
    float inv_n = 1.0f / (float)rows;
    int m = RPF_VEC8_COUNT(j, c);
    float8 rs = rpf_load8(rstd, m), d = rpf_load8(dy, m);
    if (training) {
        float8 xh = (rpf_load8(x, m) - rpf_load8(mean, m)) * rs;
        d -= rpf_load8(sum_dy, m) * inv_n + xh * rpf_load8(sum_dyxh, m) * inv_n;
    }
    rpf_store8(rpf_load8(gamma, m) * rs * d, dx, m);
}
