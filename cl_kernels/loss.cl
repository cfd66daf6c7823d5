// Scalar losses and full reductions: sum, MSE (mean), BCE-with-logits (mean, stable form),
// with backward passes. A reduction is two fixed-shape passes, independent of the device and
// its work-group size: RPF_RED_PARTIALS work-items each add an interleaved slice (Kahan
// compensated), then one work-item adds the partials as a pairwise tree.

#define RPF_RED_PARTIALS 4096

// mode 0: a;  1: (a - b)^2;  2: max(a, 0) - a * b + log1p(exp(-|a|))  (a logits, b targets)
inline float rpf_loss_term(float a, float b, int mode) {
    if (mode == 0) return a;
    if (mode == 1) {
        float d = a - b;
        return d * d;
    }
    return fmax(a, 0.0f) - a * b + log1p(exp(-fabs(a)));
}

__kernel void loss_reduce_partials(__global const float* a, int a_off, __global const float* b,
                              int b_off, int n, int mode, __global float* partials) {
    int g = RPF_GID0;
    if (g >= RPF_RED_PARTIALS) return;
    float s = 0.0f, comp = 0.0f;
    for (int i = g; i < n; i += RPF_RED_PARTIALS) {
        float v = rpf_loss_term(a[a_off + i], mode == 0 ? 0.0f : b[b_off + i], mode) - comp;
        float t = s + v;
        comp = (t - s) - v;
        s = t;
    }
    partials[g] = s;
}

// Single work-item: pairwise tree over the partials (in place), out[out_off] = alpha * total.
__kernel void loss_reduce_finish(__global float* partials, __global float* out, int out_off,
                            float alpha) {
    if (RPF_GID0 != 0) return;
    for (int s = RPF_RED_PARTIALS / 2; s > 0; s >>= 1)
        for (int i = 0; i < s; ++i) partials[i] += partials[i + s];
    out[out_off] = alpha * partials[0];
}

// MSE: dpred = 2 (pred - target) / n * dloss.
__kernel void mse_bwd(__global const float* p, int p_off, __global const float* t, int t_off,
                      __global const float* dloss, int dl_off, __global float* dp, int dp_off,
                      int n) {
    int i = RPF_GID0;
    if (i >= n) return;
    float k = 2.0f * dloss[dl_off] / (float)n;
    dp[dp_off + i] = k * (p[p_off + i] - t[t_off + i]);
}

// BCE with logits: dlogit = (sigmoid(x) - y) / n * dloss.
__kernel void bce_logits_bwd(__global const float* x, int x_off, __global const float* y,
                             int y_off, __global const float* dloss, int dl_off,
                             __global float* dx, int dx_off, int n) {
    int i = RPF_GID0;
    if (i >= n) return;
    float v = x[x_off + i];
    float e = exp(-fabs(v));  // stable sigmoid
    float sig = v >= 0.0f ? 1.0f / (1.0f + e) : e / (1.0f + e);
    dx[dx_off + i] = (sig - y[y_off + i]) * dloss[dl_off] / (float)n;
}
