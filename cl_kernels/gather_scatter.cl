// Row gather by int32 index (float4 rows where the width allows), deterministic scatter-add through a CSR of sources per
// destination (no float atomics), and segment reductions (sum, mean, max with argmax) over
// segments given by int32 offsets, optionally through a permutation of the rows, with their
// backward passes (gather form: one work-item per input position, binary search for its
// segment). One work-item per (row, channel) throughout.

// out[r, :] = src[idx[r], :] (a zero row when idx[r] is outside [0, n_src)), rows of c floats.
// Work-item (q, r) copies the 4 floats [4q, 4q + 4) of row r when vec4 (c % 4 == 0 and aligned
// offsets), else one float: no division per element. 2-D range (c / 4 or c, m).
__kernel void gather_rows(__global const float* src, int s_off, __global const int* idx,
                          int i_off, __global float* out, int o_off, int m, int c, int n_src,
                          int vec4) {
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

// Segment s covers positions [off[s], off[s+1]) (clamped to [0, n_pos)); position p reads row
// perm[p] of x when has_perm, else row p; rows outside [0, n_rows) are skipped.
// mode 0 sum, 1 mean, 2 max (argmax = source row, first in segment order on ties; an empty
// segment gives 0 and argmax -1). Sum/mean: out = beta * out + result.
__kernel void segment_reduce(__global const float* x, int x_off, int n_rows,
                             __global const int* perm, int p_off, int has_perm, int n_pos,
                             __global const int* offsets, int of_off, int nseg, int c, int mode,
                             __global float* out, int o_off, __global int* argmax, int a_off,
                             float beta) {
    int i = RPF_GID0;
    if (i >= nseg * c) return;
    int s = i / c, j = i % c;
    int p0 = clamp(offsets[of_off + s], 0, n_pos), p1 = clamp(offsets[of_off + s + 1], 0, n_pos);
    if (mode == 2) {
        float best = 0.0f;
        int arg = -1;
        for (int p = p0; p < p1; ++p) {
            int row = has_perm ? perm[p_off + p] : p;
            if (row < 0 || row >= n_rows) continue;
            float v = x[x_off + (long)row * c + j];
            if (arg < 0 || v > best) best = v, arg = row;
        }
        out[o_off + i] = arg < 0 ? 0.0f : best;
        argmax[a_off + i] = arg;
        return;
    }
    float acc = 0.0f;
    for (int p = p0; p < p1; ++p) {
        int row = has_perm ? perm[p_off + p] : p;
        if (row < 0 || row >= n_rows) continue;
        acc += x[x_off + (long)row * c + j];
    }
    if (mode == 1 && p1 > p0) acc /= (float)(p1 - p0);
    out[o_off + i] = beta != 0.0f ? beta * out[o_off + i] + acc : acc;
}

// Backward in gather form, one work-item per (position, channel): finds the segment s that
// holds position p (largest s with off[s] <= p, then p < off[s+1]) and writes
//   dx[row, j] = dy[s, j] (sum), dy[s, j] / len (mean), argmax[s, j] == row ? dy[s, j] : 0
// with row = perm[p] or p. Requires each row to appear at most once; dx is zeroed before.
__kernel void segment_reduce_bwd(__global const float* dy, int dy_off,
                                 __global const int* offsets, int of_off, int nseg,
                                 __global const int* perm, int p_off, int has_perm, int n_pos,
                                 __global const int* argmax, int a_off, int mode,
                                 __global float* dx, int dx_off, int n_rows, int c) {
    int i = RPF_GID0;
    if (i >= n_pos * c) return;
    int p = i / c, j = i % c;
    if (p < offsets[of_off] || p >= offsets[of_off + nseg]) return;
    int lo = 0, hi = nseg - 1;  // invariant: off[lo] <= p
    while (lo < hi) {
        int mid = (lo + hi + 1) >> 1;
        if (offsets[of_off + mid] <= p) lo = mid;
        else hi = mid - 1;
    }
    int s = lo;
    int len = offsets[of_off + s + 1] - offsets[of_off + s];
    if (p >= offsets[of_off + s + 1]) return;
    int row = has_perm ? perm[p_off + p] : p;
    if (row < 0 || row >= n_rows) return;
    float g = dy[dy_off + s * c + j];
    float v = g;
    if (mode == 1) v = g / (float)len;
    if (mode == 2) v = argmax[a_off + s * c + j] == row ? g : 0.0f;
    dx[dx_off + (long)row * c + j] = v;
}
