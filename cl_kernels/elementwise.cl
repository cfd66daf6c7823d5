// Element-wise ops: broadcasting binary ops (add/sub/mul over right-aligned 8-d index spaces),
// axpy for gradient accumulation, scale, activations (GELU erf, SiLU, ReLU) and GEGLU, each
// with its backward, sum-to-shape (the backward of broadcasting), and the row-scaled add of
// DropPath residuals.

// Decomposes flat index i over `size` (8 right-aligned dims) and dots with `stride`.
inline int rpf_bcast_offset(int i, int8 size, int8 stride) {
    int sz[8] = {size.s0, size.s1, size.s2, size.s3, size.s4, size.s5, size.s6, size.s7};
    int st[8] = {stride.s0, stride.s1, stride.s2, stride.s3, stride.s4, stride.s5, stride.s6, stride.s7};
    int off = 0;
    for (int d = 7; d >= 0; --d) {
        int c = i % sz[d];
        i /= sz[d];
        off += c * st[d];
    }
    return off;
}

// op: 0 add, 1 sub, 2 mul (ops::Binary)
__kernel void binary_bcast_fwd(__global const float* a, int a_off, int8 a_stride,
                               __global const float* b, int b_off, int8 b_stride,
                               __global float* out, int out_off, int n, int8 size, int op) {
    int i = RPF_GID0;
    if (i >= n) return;
    float x = a[a_off + rpf_bcast_offset(i, size, a_stride)];
    float y = b[b_off + rpf_bcast_offset(i, size, b_stride)];
    float r = op == 0 ? x + y : op == 1 ? x - y : x * y;
    out[out_off + i] = r;
}

// Fast paths: same-shape contiguous operands, and a row vector b (C) broadcast over rows of a.
// Both take 8 elements per work-item (common.clh): out[k] = a[k] op b[k] for k < m (m <= 8).
inline void rpf_binary_chunk(__global const float* a, __global const float* b,
                             __global float* out, int m, int op) {
    float8 x = rpf_load8(a, m), y = rpf_load8(b, m);
    rpf_store8(op == 0 ? x + y : op == 1 ? x - y : x * y, out, m);
}

__kernel void binary_same_fwd(__global const float* a, int a_off, __global const float* b,
                              int b_off, __global float* out, int out_off, int n, int op) {
    int i = RPF_VEC8_BASE;
    if (i >= n) return;
    rpf_binary_chunk(a + a_off + i, b + b_off + i, out + out_off + i, RPF_VEC8_COUNT(i, n), op);
}

// 2-D range (ceil(cols / 8), rows): out[r, c] = a[r, c] op b[c].
__kernel void binary_rowvec_fwd(__global const float* a, int a_off, __global const float* b,
                                int b_off, __global float* out, int out_off, int rows, int cols,
                                int op) {
    int c = RPF_VEC8_BASE, r = (int)get_global_id(1);
    if (c >= cols || r >= rows) return;
    rpf_binary_chunk(a + a_off + r * cols + c, b + b_off + c, out + out_off + r * cols + c,
                     RPF_VEC8_COUNT(c, cols), op);
}

// out[i] = sum over the elements of `in` (shape `size`, contiguous) that map onto output
// element i through `out_stride` (0 on reduced dims). One work-item per output element; the
// reduced elements are enumerated by the reduced sub-shape `rsize`/`rstride` (strides into in).
__kernel void sum_to_shape(__global const float* in, int in_off, __global float* out, int out_off,
                           int n_out, int8 osize, int8 ostride_in, int n_red, int8 rsize,
                           int8 rstride_in, float beta) {
    int i = RPF_GID0;
    if (i >= n_out) return;
    int base = in_off + rpf_bcast_offset(i, osize, ostride_in);
    float acc = 0.0f;
    for (int r = 0; r < n_red; ++r) acc += in[base + rpf_bcast_offset(r, rsize, rstride_in)];
    float prev = beta != 0.0f ? beta * out[out_off + i] : 0.0f;
    out[out_off + i] = prev + acc;
}

__kernel void axpy(__global float* y, int y_off, __global const float* x, int x_off, int n,
                   float alpha) {
    int i = RPF_VEC8_BASE;
    if (i >= n) return;
    y += y_off + i, x += x_off + i;
    int m = RPF_VEC8_COUNT(i, n);
    rpf_store8(rpf_load8(y, m) + alpha * rpf_load8(x, m), y, m);
}

__kernel void scale_fwd(__global const float* x, int x_off, __global float* y, int y_off, int n,
                        float alpha, float beta) {
    int i = RPF_VEC8_BASE;
    if (i >= n) return;
    x += x_off + i, y += y_off + i;
    int m = RPF_VEC8_COUNT(i, n);
    rpf_store8(alpha * rpf_load8(x, m) + beta, y, m);
}

// Activations, 8 elements per work-item. The activation is a compile-time constant (-DACT=0
// gelu (erf), 1 silu, 2 relu: one program per activation), because a run-time switch made PoCL
// evaluate the GELU and SiLU branches element by element (4x slower).
#ifdef ACT
#if ACT == 0
#define RPF_ACT8(x) rpf_gelu_erf8(x)
#define RPF_ACT_GRAD8(x) rpf_gelu_erf_grad8(x)
#elif ACT == 1
#define RPF_ACT8(x) rpf_silu8(x)
#define RPF_ACT_GRAD8(x) rpf_silu_grad8(x)
#else
#define RPF_ACT8(x) fmax((x), 0.0f)
#define RPF_ACT_GRAD8(x) select((float8)(0.0f), (float8)(1.0f), (x) > 0.0f)
#endif

__kernel void activation_fwd(__global const float* x, int x_off, __global float* y, int y_off,
                             int n) {
    int i = RPF_VEC8_BASE;
    if (i >= n) return;
    x += x_off + i, y += y_off + i;
    int m = RPF_VEC8_COUNT(i, n);
    rpf_store8(RPF_ACT8(rpf_load8(x, m)), y, m);
}

__kernel void activation_bwd(__global const float* x, int x_off, __global const float* dy,
                             int dy_off, __global float* dx, int dx_off, int n) {
    int i = RPF_VEC8_BASE;
    if (i >= n) return;
    x += x_off + i, dy += dy_off + i, dx += dx_off + i;
    int m = RPF_VEC8_COUNT(i, n);
    float8 v = rpf_load8(x, m);
    rpf_store8(rpf_load8(dy, m) * RPF_ACT_GRAD8(v), dx, m);
}
#endif  // ACT

// out[r, c] = y[r, c] + h[r, c] * m[r] (has_y) or h[r, c] * m[r] (!has_y); rows of `cols`
// contiguous floats (the DropPath residual: one pass instead of a broadcast multiply and an add).
// 2-D range (cols, rows).
__kernel void row_scale_add(__global const float* y, int y_off, int has_y,
                            __global const float* h, int h_off, __global const float* m,
                            int m_off, __global float* out, int o_off, int rows, int cols) {
    int c = (int)get_global_id(0), r = (int)get_global_id(1);
    if (c >= cols || r >= rows) return;
    int e = r * cols + c;
    float v = h[h_off + e] * m[m_off + r];
    out[o_off + e] = has_y ? y[y_off + e] + v : v;
}

// GEGLU as diffusers computes it: x (rows, 2H) -> [a, g] halves; y = a * gelu(g), (rows, H).
// 2-D range (ceil(h / 8), rows), 8 columns per work-item.
__kernel void geglu_fwd(__global const float* x, int x_off, __global float* y, int y_off,
                        int rows, int h) {
    int c = RPF_VEC8_BASE, r = (int)get_global_id(1);
    if (c >= h || r >= rows) return;
    __global const float* xa = x + x_off + r * 2 * h + c;
    __global const float* xg = xa + h;
    y += y_off + r * h + c;
    int m = RPF_VEC8_COUNT(c, h);
    rpf_store8(rpf_load8(xa, m) * rpf_gelu_erf8(rpf_load8(xg, m)), y, m);
}

__kernel void geglu_bwd(__global const float* x, int x_off, __global const float* dy, int dy_off,
                        __global float* dx, int dx_off, int rows, int h) {
    int c = RPF_VEC8_BASE, r = (int)get_global_id(1);
    if (c >= h || r >= rows) return;
    __global const float* xa = x + x_off + r * 2 * h + c;
    __global const float* xg = xa + h;
    __global float* da = dx + dx_off + r * 2 * h + c;
    __global float* dg = da + h;
    dy += dy_off + r * h + c;
    int m = RPF_VEC8_COUNT(c, h);
    float8 a = rpf_load8(xa, m), g = rpf_load8(xg, m), d = rpf_load8(dy, m);
    rpf_store8(d * rpf_gelu_erf8(g), da, m);
    rpf_store8(d * a * rpf_gelu_erf_grad8(g), dg, m);
}
