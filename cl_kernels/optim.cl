// Optimizer kernels: the AdamW step (PyTorch semantics, decoupled weight decay, bias
// correction), per-chunk sums of squares for the global gradient norm (deterministic: fixed
// chunking, partials summed on the host in double), and in-place scaling for clipping.

__kernel void adamw_step(__global float* p, int p_off, __global const float* g, int g_off,
                         __global float* m, int m_off, __global float* v, int v_off, int n,
                         float lr, float beta1, float beta2, float eps, float weight_decay,
                         float bias_c1, float bias_c2) {
    int i = RPF_VEC8_BASE;  // 8 elements per work-item (common.clh)
    if (i >= n) return;
    p += p_off + i, g += g_off + i, m += m_off + i, v += v_off + i;
    int cnt = RPF_VEC8_COUNT(i, n);
    float8 gi = rpf_load8(g, cnt);
    float8 pi = rpf_load8(p, cnt) * (1.0f - lr * weight_decay);
    float8 mi = beta1 * rpf_load8(m, cnt) + (1.0f - beta1) * gi;
    float8 vi = beta2 * rpf_load8(v, cnt) + (1.0f - beta2) * gi * gi;
    rpf_store8(mi, m, cnt);
    rpf_store8(vi, v, cnt);
    rpf_store8(pi - lr * (mi / bias_c1) / (sqrt(vi / bias_c2) + eps), p, cnt);
}

// partial[c] = sum of x[c*chunk .. min(n,(c+1)*chunk))^2, accumulated in float with Kahan
// compensation.
__kernel void sum_of_squares_partial(__global const float* x, int x_off, int n, int chunk,
                            __global float* partial, int part_off) {
    int c = RPF_GID0;
    int start = c * chunk;
    if (start >= n) return;
    int end = min(n, start + chunk);
    float s = 0.0f, comp = 0.0f;
    for (int i = start; i < end; ++i) {
        float xi = x[x_off + i];
        float y = xi * xi - comp;
        float t = s + y;
        comp = (t - s) - y;
        s = t;
    }
    partial[part_off + c] = s;
}

__kernel void clip_grad_norm_scale(__global float* x, int x_off, int n, float alpha) {
    int i = RPF_GID0;
    if (i >= n) return;
    x[x_off + i] *= alpha;
}
