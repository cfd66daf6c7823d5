// Submanifold sparse convolution helpers (host/ops/sparse_conv.hpp): the gathers that turn a
// neighbour table into GEMM operands. spconv_im2col builds rows of [x[nbr[i,0]], ...,
// x[nbr[i,K-1]]] (zero for absent neighbours) for the forward and the weight gradient;
// spconv_gather_t builds, for source rows j, [sum_{i: nbr[i,k]=j} dy[i]]_k through the
// transpose CSR (fixed ascending order, no atomics) for the data gradient; spconv_relayout_w
// permutes (Cout, K, Cin) -> (K, Cout, Cin). One work-item per (row, offset).

// out[r, k*cin + c] = x[nbr[row0 + r, k], c], zero when the entry is outside [0, n_src).
// Grid: rows * koff.
__kernel void spconv_im2col(__global const float* x, int x_off, int n_src, int cin,
                            __global const int* nbr, int nbr_off, int koff, int row0, int rows,
                            __global float* out, int o_off) {
    int g = RPF_GID0;
    if (g >= rows * koff) return;
    int r = g / koff, k = g - r * koff;
    int j = nbr[nbr_off + (row0 + r) * koff + k];
    __global float* dst = out + o_off + (long)g * cin;
    if (j < 0 || j >= n_src) {
        int c = 0;
        for (; c + 4 <= cin; c += 4) vstore4((float4)(0.0f), 0, dst + c);
        for (; c < cin; ++c) dst[c] = 0.0f;
        return;
    }
    __global const float* src = x + x_off + (long)j * cin;
    int c = 0;
    for (; c + 4 <= cin; c += 4) vstore4(vload4(0, src + c), 0, dst + c);
    for (; c < cin; ++c) dst[c] = src[c];
}

// out[r, k*cout + o] = sum over p in [off[(row0+r)*koff + k], off[(row0+r)*koff + k + 1]) of
// dy[rows_idx[p], o], in ascending p (the CSR lists destinations in ascending order).
// Grid: rows * koff.
__kernel void spconv_gather_t(__global const float* dy, int dy_off, int cout,
                              __global const int* off, int off_off, __global const int* ridx,
                              int r_off, int koff, int row0, int rows, __global float* out,
                              int o_off) {
    int g = RPF_GID0;
    if (g >= rows * koff) return;
    int key = row0 * koff + g;
    int p0 = off[off_off + key], p1 = off[off_off + key + 1];
    __global float* dst = out + o_off + (long)g * cout;
    int o = 0;
    for (; o + 4 <= cout; o += 4) {
        float4 acc = (float4)(0.0f);
        for (int p = p0; p < p1; ++p)
            acc += vload4(0, dy + dy_off + (long)ridx[r_off + p] * cout + o);
        vstore4(acc, 0, dst + o);
    }
    for (; o < cout; ++o) {
        float acc = 0.0f;
        for (int p = p0; p < p1; ++p) acc += dy[dy_off + (long)ridx[r_off + p] * cout + o];
        dst[o] = acc;
    }
}

// wt[k, o, c] = w[o, k, c]. Grid: koff * cout (one row of cin floats each).
__kernel void spconv_relayout_w(__global const float* w, int w_off, int cout, int koff, int cin,
                                __global float* wt) {
    int g = RPF_GID0;
    if (g >= koff * cout) return;
    int k = g / cout, o = g - k * cout;
    __global const float* src = w + w_off + ((long)o * koff + k) * cin;
    __global float* dst = wt + (long)g * cin;
    for (int c = 0; c < cin; ++c) dst[c] = src[c];
}

// wk[kk, o] = w[o, kk] for the flattened (Cout, KC) weight, KC = K*Cin: the (KC, Cout) GEMM
// operand of the forward. Grid: (cout, kc).
__kernel void spconv_transpose_w(__global const float* w, int w_off, int cout, int kc,
                                 __global float* wk) {
    int o = get_global_id(0), kk = get_global_id(1);
    if (o >= cout || kk >= kc) return;
    wk[(long)kk * cout + o] = w[w_off + (long)o * kc + kk];
}
