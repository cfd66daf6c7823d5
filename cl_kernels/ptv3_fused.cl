// Fused element-wise kernels of the PTv3 encoder (host/ops/ptv3_fused.hpp): GELU (exact erf
// form, common.clh's rpf_gelu_erf) forward/backward as straight-line kernels (PoCL vectorises
// them; the generic activation kernel's run-time switch made it ~10x slower), and the DropPath
// residual out = y + h * m[row] with its row-scale backward. One element per work-item.

__kernel void ptv3_gelu_fwd(__global const float* x, int x_off, __global float* y, int y_off,
                            int n) {
    int i = RPF_GID0;
    if (i >= n) return;
    y[y_off + i] = rpf_gelu_erf(x[x_off + i]);
}

// dx = dy * GELU'(x).
__kernel void ptv3_gelu_bwd(__global const float* x, int x_off, __global const float* dy,
                            int dy_off, __global float* dx, int dx_off, int n) {
    int i = RPF_GID0;
    if (i >= n) return;
    dx[dx_off + i] = dy[dy_off + i] * rpf_gelu_erf_grad(x[x_off + i]);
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
