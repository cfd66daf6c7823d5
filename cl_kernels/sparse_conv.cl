// Submanifold sparse convolution (host/ops/sparse_conv.hpp). Direct kernels (the defaults):
// sparse_conv_fwd_direct (implicit GEMM, x rows read through nbr), sparse_conv_dx_direct (through the
// transpose CSR, ascending destination order), sparse_conv_dw_partial + sparse_conv_dw_reduce (present
// neighbours only, split-N partials summed in fixed order), with the weight packers. GEMM
// variants: sparse_conv_im2col (rows of [x[nbr[i,0]], ..., x[nbr[i,K-1]]], zero when absent) and
// sparse_conv_gather_t ([sum_{i: nbr[i,k]=j} dy[i]]_k), fed to ops::gemm. No atomics anywhere: every
// result is bitwise reproducible run to run. CPU-style: no barriers, no local memory.

// out[r, k*cin + c] = x[nbr[row0 + r, k], c], zero when the entry is outside [0, n_src).
// Grid: rows * koff.
__kernel void sparse_conv_im2col(__global const float* x, int x_off, int n_src, int cin,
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
__kernel void sparse_conv_gather_t(__global const float* dy, int dy_off, int cout,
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
__kernel void sparse_conv_relayout_w(__global const float* w, int w_off, int cout, int koff, int cin,
                                __global float* wt) {
    int g = RPF_GID0;
    if (g >= koff * cout) return;
    int k = g / cout, o = g - k * cout;
    __global const float* src = w + w_off + ((long)o * koff + k) * cin;
    __global float* dst = wt + (long)g * cin;
    for (int c = 0; c < cin; ++c) dst[c] = src[c];
}

// Weight gradient without im2col, present neighbours only: partial[s, o, k, c] =
// sum over rows i in split s (rows [s*rps, min((s+1)*rps, n)) ) with j = nbr[i, k] >= 0 of
// dy[i, o] * x[j, c], ascending i. One work-item holds a DW_MR (o) x 16 (c) block of one
// offset k in registers (two float8). Grid: (o tiles * c tiles, koff, splits), local (16,1,1).
#define DW_MR 6
__kernel void sparse_conv_dw_partial(__global const float* x, int x_off, int n_src, int cin,
                                __global const int* nbr, int nbr_off, int koff,
                                __global const float* dy, int dy_off, int cout, int n,
                                int rps, __global float* partial) {
    int t = get_global_id(0), k = get_global_id(1), s = get_global_id(2);
    int ct = (cin + 15) / 16, ot = (cout + DW_MR - 1) / DW_MR;
    if (t >= ct * ot) return;
    int o0 = (t / ct) * DW_MR, c0 = (t % ct) * 16;
    int i0 = s * rps, i1 = min(n, i0 + rps);
    float8 a0[DW_MR], a1[DW_MR];
#pragma unroll
    for (int r = 0; r < DW_MR; ++r) a0[r] = a1[r] = (float8)(0.0f);
    int oc[DW_MR];
#pragma unroll
    for (int r = 0; r < DW_MR; ++r) oc[r] = min(o0 + r, cout - 1);  // rows past cout: unused
    const bool full = c0 + 16 <= cin;
    __global const int* nb = nbr + nbr_off + k;
    __global const float* dyp = dy + dy_off;
    for (int i = i0; i < i1; ++i) {
        int j = nb[(long)i * koff];
        if (j < 0 || j >= n_src) continue;
        __global const float* xr = x + x_off + (long)j * cin + c0;
        float8 x0, x1;
        if (full) {
            x0 = vload8(0, xr);
            x1 = vload8(1, xr);
        } else {
            float tmp[16];
            for (int c = 0; c < 16; ++c) tmp[c] = c0 + c < cin ? xr[c] : 0.0f;
            x0 = vload8(0, tmp);
            x1 = vload8(1, tmp);
        }
        __global const float* dr = dyp + (long)i * cout;
#pragma unroll
        for (int r = 0; r < DW_MR; ++r) {
            float8 d = (float8)(dr[oc[r]]);
            a0[r] = fma(d, x0, a0[r]);
            a1[r] = fma(d, x1, a1[r]);
        }
    }
    __global float* out = partial + (long)s * cout * koff * cin;
#pragma unroll
    for (int r = 0; r < DW_MR; ++r) {
        if (o0 + r >= cout) continue;
        __global float* orow = out + ((long)(o0 + r) * koff + k) * cin + c0;
        if (full) {
            vstore8(a0[r], 0, orow);
            vstore8(a1[r], 1, orow);
        } else {
            float tmp[16];
            vstore8(a0[r], 0, tmp);
            vstore8(a1[r], 1, tmp);
            for (int c = 0; c < 16 && c0 + c < cin; ++c) orow[c] = tmp[c];
        }
    }
}

// dw[e] = beta * dw[e] + sum_{s < splits} partial[s, e], s ascending (beta 0 never reads dw).
__kernel void sparse_conv_dw_reduce(__global const float* partial, int splits, int numel,
                               __global float* dw, int dw_off, float beta) {
    int e = RPF_GID0;
    if (e >= numel) return;
    float acc = 0.0f;
    for (int s = 0; s < splits; ++s) acc += partial[(long)s * numel + e];
    __global float* d = dw + dw_off + e;
    *d = beta == 0.0f ? acc : beta * *d + acc;
}

// Direct (implicit-GEMM) forward: one work-item holds FW_MR rows x 16 outputs in registers and
// loops over the offsets k and input channels c, reading x rows through nbr (absent rows point
// at zrow, a row of cin zeros; an offset absent for all FW_MR rows is skipped). wp is the
// weight packed in panels of 16 outputs, (cpad / 16, K*Cin, 16), zero padded beyond Cout
// (sparse_conv_pack_w), so that the inner loop reads it contiguously. With has_rows, block b
// computes rows rows[b*FW_MR ..] (a permutation of [0, n), e.g. rows grouped by neighbour
// mask, sparse_conv_row_mask) instead of b*FW_MR ..; each row's sum runs in the same order either
// way, so the result is bitwise the same. Grid: (cpad / 16, ceil(n / FW_MR)), local (1, 16).
#define FW_MR 6
__kernel void sparse_conv_fwd_direct(__global const float* x, int x_off, int n_src, int cin,
                                __global const int* nbr, int nbr_off, int koff,
                                __global const float* wp,
                                __global const float* bias, int bias_off, int has_bias,
                                __global float* y, int y_off, int cout, int n,
                                __global const float* zrow, __global const int* rows,
                                int rows_off, int has_rows) {
    int pj = get_global_id(0), i0 = get_global_id(1) * FW_MR;
    if (pj * 16 >= cout || i0 >= n) return;
    float8 a0[FW_MR], a1[FW_MR];
#pragma unroll
    for (int r = 0; r < FW_MR; ++r) a0[r] = a1[r] = (float8)(0.0f);
    int row[FW_MR];
#pragma unroll
    for (int r = 0; r < FW_MR; ++r) {
        int p = min(i0 + r, n - 1);  // positions past n repeat the last row; never stored
        row[r] = has_rows ? rows[rows_off + p] : p;
    }
    __global const float* xr[FW_MR];
    for (int k = 0; k < koff; ++k) {
        int any = 0;
#pragma unroll
        for (int r = 0; r < FW_MR; ++r) {
            int j = nbr[nbr_off + (long)row[r] * koff + k];
            int ok = j >= 0 && j < n_src;
            xr[r] = ok ? x + x_off + (long)j * cin : zrow;
            any |= ok;
        }
        if (!any) continue;
        __global const float* wk = wp + ((long)pj * koff * cin + (long)k * cin) * 16;
        for (int c = 0; c < cin; ++c) {
            float8 w0 = vload8(0, wk + c * 16), w1 = vload8(1, wk + c * 16);
#pragma unroll
            for (int r = 0; r < FW_MR; ++r) {
                float8 a = (float8)(xr[r][c]);
                a0[r] = fma(a, w0, a0[r]);
                a1[r] = fma(a, w1, a1[r]);
            }
        }
    }
    int o0 = pj * 16;
    float8 b0 = (float8)(0.0f), b1 = (float8)(0.0f);
    if (has_bias) {
        float tb[16];
        for (int o = 0; o < 16; ++o) tb[o] = o0 + o < cout ? bias[bias_off + o0 + o] : 0.0f;
        b0 = vload8(0, tb);
        b1 = vload8(1, tb);
    }
    const bool full = o0 + 16 <= cout;
#pragma unroll
    for (int r = 0; r < FW_MR; ++r) {
        if (i0 + r >= n) continue;
        __global float* yr = y + y_off + (long)row[r] * cout + o0;
        if (full) {
            vstore8(a0[r] + b0, 0, yr);
            vstore8(a1[r] + b1, 1, yr);
        } else {
            float t[16];
            vstore8(a0[r] + b0, 0, t);
            vstore8(a1[r] + b1, 1, t);
            for (int o = 0; o < 16 && o0 + o < cout; ++o) yr[o] = t[o];
        }
    }
}



// Direct data gradient through the transpose CSR: one work-item holds DX_MR source rows j x 16
// input channels; for every offset k it walks the destination lists of (j, k) in layers
// t = 0, 1, ... (ascending destination order; rows with a shorter list read zrow, Cout zeros)
// and accumulates dy[i] . W[:, k, c]. Offsets with empty lists for all DX_MR rows are
// skipped. wq: the weight packed as (ceil(Cin/16), K*Cout, 16), wq[p, k*cout + o, q] =
// w[o, k, 16 p + q] (sparse_conv_pack_wt). Grid: (ceil(Cin/16), ceil(n_src / DX_MR)), local (1, 16).
#define DX_MR 6
__kernel void sparse_conv_dx_direct(__global const float* dy, int dy_off, int cout,
                               __global const int* off, int off_off, __global const int* ridx,
                               int r_off, int koff, __global const float* wq,
                               __global float* dx, int dx_off, int cin, int n_src,
                               __global const float* zrow) {
    int pj = get_global_id(0), j0 = get_global_id(1) * DX_MR;
    if (pj * 16 >= cin || j0 >= n_src) return;
    float8 a0[DX_MR], a1[DX_MR];
#pragma unroll
    for (int r = 0; r < DX_MR; ++r) a0[r] = a1[r] = (float8)(0.0f);
    __global const float* dr[DX_MR];
    int p0[DX_MR], len[DX_MR];
    for (int k = 0; k < koff; ++k) {
        int maxlen = 0;
#pragma unroll
        for (int r = 0; r < DX_MR; ++r) {
            int jj = min(j0 + r, n_src - 1);  // rows past n_src repeat the last; never stored
            int key = jj * koff + k;
            p0[r] = off[off_off + key];
            len[r] = off[off_off + key + 1] - p0[r];
            maxlen = max(maxlen, len[r]);
        }
        __global const float* wk = wq + ((long)pj * koff * cout + (long)k * cout) * 16;
        for (int t = 0; t < maxlen; ++t) {
#pragma unroll
            for (int r = 0; r < DX_MR; ++r)
                dr[r] = t < len[r] ? dy + dy_off + (long)ridx[r_off + p0[r] + t] * cout : zrow;
            for (int o = 0; o < cout; ++o) {
                float8 w0 = vload8(0, wk + o * 16), w1 = vload8(1, wk + o * 16);
#pragma unroll
                for (int r = 0; r < DX_MR; ++r) {
                    float8 a = (float8)(dr[r][o]);
                    a0[r] = fma(a, w0, a0[r]);
                    a1[r] = fma(a, w1, a1[r]);
                }
            }
        }
    }
    int c0 = pj * 16;
    const bool full = c0 + 16 <= cin;
#pragma unroll
    for (int r = 0; r < DX_MR; ++r) {
        if (j0 + r >= n_src) continue;
        __global float* xr = dx + dx_off + (long)(j0 + r) * cin + c0;
        if (full) {
            vstore8(a0[r], 0, xr);
            vstore8(a1[r], 1, xr);
        } else {
            float t[16];
            vstore8(a0[r], 0, t);
            vstore8(a1[r], 1, t);
            for (int c = 0; c < 16 && c0 + c < cin; ++c) xr[c] = t[c];
        }
    }
}


// wp[kk, o] = w[o, kk] for o < cout, 0 for cout <= o < cpad: (KC, cpad). One work-item per
// destination row kk. Grid: kc.
__kernel void sparse_conv_pad_w(__global const float* w, int w_off, int cout, int kc, int cpad,
                           __global float* wp) {
    int kk = RPF_GID0;
    if (kk >= kc) return;
    __global float* d = wp + (long)kk * cpad;
    for (int o = 0; o < cpad; ++o) d[o] = o < cout ? w[w_off + (long)o * kc + kk] : 0.0f;
}

// wp[p, kk, q] = w[16 p + q, kk] (0 beyond cout): the direct forward's panels, (P, KC, 16).
// One work-item per panel row (p, kk). Grid: P * kc.
__kernel void sparse_conv_pack_w(__global const float* w, int w_off, int cout, int kc,
                            __global float* wp) {
    int g = RPF_GID0;
    int np = (cout + 15) / 16;
    if (g >= np * kc) return;
    int p = g / kc, kk = g - p * kc;
    __global float* d = wp + (long)g * 16;
    for (int q = 0; q < 16; ++q) {
        int o = p * 16 + q;
        d[q] = o < cout ? w[w_off + (long)o * kc + kk] : 0.0f;
    }
}

// wq[p, k*cout + o, q] = w[o, k, 16 p + q] (0 beyond cin): dX's panels. One work-item per
// panel row (p, k*cout + o). Grid: P * koff * cout.
__kernel void sparse_conv_pack_wt(__global const float* w, int w_off, int cout, int koff, int cin,
                             __global float* wq) {
    int g = RPF_GID0;
    int np = (cin + 15) / 16, rows = koff * cout;
    if (g >= np * rows) return;
    int p = g / rows, ko = g - p * rows;
    int k = ko / cout, o = ko - k * cout;
    __global const float* src = w + w_off + ((long)o * koff + k) * cin;
    __global float* d = wq + (long)g * 16;
    for (int q = 0; q < 16; ++q) {
        int c = p * 16 + q;
        d[q] = c < cin ? src[c] : 0.0f;
    }
}

// key[i] = bit k set iff nbr[i, k] is in [0, n_src) (koff <= 63): the presence mask that
// sparse_conv_row_order sorts rows by. Grid: n.
__kernel void sparse_conv_row_mask(__global const int* nbr, int nbr_off, int n, int koff, int n_src,
                              __global long* key) {
    int i = RPF_GID0;
    if (i >= n) return;
    long m = 0;
    for (int k = 0; k < koff; ++k) {
        int j = nbr[nbr_off + (long)i * koff + k];
        if (j >= 0 && j < n_src) m |= (long)1 << k;
    }
    key[i] = m;
}

// Direct forward for few rows (small N, large weights: PTv3's deep stages), reading w in its
// own (Cout, K*Cin) layout, no packing: one work-item computes NT_MR rows x NT_NR outputs as
// dot products over (k, c), c in float8 chunks (NT_MR * NT_NR float8 partial sums, summed
// across lanes at the end); offsets absent for all its rows are skipped (with NT_MR 1: exactly
// the absent offsets of its row). Consecutive
// work-items (dimension 0) take consecutive row blocks of the same outputs, so each weight
// row is streamed from memory about once. Rows as sparse_conv_fwd_direct (rows[] when has_rows).
// Needs cin % 8 == 0. Grid: (ceil(n / NT_MR), ceil(cout / NT_NR)).
#define NT_MR 1
#define NT_NR 8
__kernel void sparse_conv_fwd_nt(__global const float* x, int x_off, int n_src, int cin,
                            __global const int* nbr, int nbr_off, int koff,
                            __global const float* w, int w_off,
                            __global const float* bias, int bias_off, int has_bias,
                            __global float* y, int y_off, int cout, int n,
                            __global const float* zrow, __global const int* rows, int rows_off,
                            int has_rows) {
    int i0 = get_global_id(0) * NT_MR, o0 = get_global_id(1) * NT_NR;
    if (i0 >= n || o0 >= cout) return;
    const long kc = (long)koff * cin;
    int row[NT_MR];
#pragma unroll
    for (int r = 0; r < NT_MR; ++r) {
        int p = min(i0 + r, n - 1);  // positions past n repeat the last row; never stored
        row[r] = has_rows ? rows[rows_off + p] : p;
    }
    __global const float* wr[NT_NR];
#pragma unroll
    for (int q = 0; q < NT_NR; ++q) wr[q] = w + w_off + (long)min(o0 + q, cout - 1) * kc;
    float8 acc[NT_MR][NT_NR];
#pragma unroll
    for (int r = 0; r < NT_MR; ++r)
#pragma unroll
        for (int q = 0; q < NT_NR; ++q) acc[r][q] = (float8)(0.0f);
    __global const float* xr[NT_MR];
    for (int k = 0; k < koff; ++k) {
        int any = 0;
#pragma unroll
        for (int r = 0; r < NT_MR; ++r) {
            int j = nbr[nbr_off + (long)row[r] * koff + k];
            int ok = j >= 0 && j < n_src;
            xr[r] = ok ? x + x_off + (long)j * cin : zrow;
            any |= ok;
        }
        if (!any) continue;
        const long wk = (long)k * cin;
        for (int c = 0; c < cin; c += 8) {
            float8 wv[NT_NR], xv[NT_MR];
#pragma unroll
            for (int q = 0; q < NT_NR; ++q) wv[q] = vload8(0, wr[q] + wk + c);
#pragma unroll
            for (int r = 0; r < NT_MR; ++r) xv[r] = vload8(0, xr[r] + c);
#pragma unroll
            for (int r = 0; r < NT_MR; ++r)
#pragma unroll
                for (int q = 0; q < NT_NR; ++q) acc[r][q] = fma(xv[r], wv[q], acc[r][q]);
        }
    }
#pragma unroll
    for (int r = 0; r < NT_MR; ++r) {
        if (i0 + r >= n) continue;
        __global float* yr = y + y_off + (long)row[r] * cout;
#pragma unroll
        for (int q = 0; q < NT_NR; ++q) {
            if (o0 + q >= cout) continue;
            float8 a = acc[r][q];
            float4 h4 = a.lo + a.hi;
            float2 h2 = h4.lo + h4.hi;
            float v = h2.x + h2.y;
            yr[o0 + q] = has_bias ? v + bias[bias_off + o0 + q] : v;
        }
    }
}
