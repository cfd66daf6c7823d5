// Row softmax over the last dimension, forward and backward. A row whose entries are all -inf
// gives zeros (no NaN); its gradient is zero too. One work-item per row.

__kernel void softmax_fwd(__global const float* x, int x_off, __global float* y, int y_off,
                          int rows, int c) {
    int r = RPF_GID0;
    if (r >= rows) return;
    __global const float* xr = x + x_off + (long)r * c;
    __global float* yr = y + y_off + (long)r * c;
    float m = -INFINITY;
    for (int j = 0; j < c; ++j) m = fmax(m, xr[j]);
    if (m == -INFINITY) {
        for (int j = 0; j < c; ++j) yr[j] = 0.0f;
        return;
    }
    float s = 0.0f;
    for (int j = 0; j < c; ++j) s += exp(xr[j] - m);
    float inv = 1.0f / s;
    for (int j = 0; j < c; ++j) yr[j] = exp(xr[j] - m) * inv;
}

// dx = y * (dy - sum_j y_j dy_j).
__kernel void softmax_bwd(__global const float* y, int y_off, __global const float* dy,
                          int dy_off, __global float* dx, int dx_off, int rows, int c) {
    int r = RPF_GID0;
    if (r >= rows) return;
    __global const float* yr = y + y_off + (long)r * c;
    __global const float* dyr = dy + dy_off + (long)r * c;
    __global float* dxr = dx + dx_off + (long)r * c;
    float s = 0.0f;
    for (int j = 0; j < c; ++j) s += yr[j] * dyr[j];
    for (int j = 0; j < c; ++j) dxr[j] = yr[j] * (dyr[j] - s);
}
