// PTv3 serialization kernels: batch min/max reduction and grid coordinates, Z-order / Hilbert
// encoding with the object index in the high bits, a stable LSD radix sort of (u64 key, i32
// index) rows (per-chunk private histograms, digit-major scans, stable per-chunk scatter: one
// work-item owns one contiguous chunk, no barriers or local memory), inverse permutations,
// patch pad/unpad closed forms, index composition, the R1 neighbour table by lower_bound, and
// the serialized-pooling bookkeeping (run heads of sorted rows, compaction).

#define RPF_NDIG 256

// ---------------------------------------------------------------- grid coordinates

// Work-item g reduces points [g*chunk, min(n, (g+1)*chunk)) of coord (n, 3):
// part[g*7 + 0..2] = min, 3..5 = max, 6 = 1 when a coordinate is not finite.
__kernel void grid_minmax_partial(__global const float* coord, int c_off, int n, int chunk,
                             __global float* part) {
    int g = get_global_id(0);
    int p0 = g * chunk, p1 = min(n, p0 + chunk);
    float mn0 = INFINITY, mn1 = INFINITY, mn2 = INFINITY;
    float mx0 = -INFINITY, mx1 = -INFINITY, mx2 = -INFINITY;
    int bad = 0;
    for (int p = p0; p < p1; ++p) {
        float a = coord[c_off + 3 * p], b = coord[c_off + 3 * p + 1], c = coord[c_off + 3 * p + 2];
        bad |= !isfinite(a) | !isfinite(b) | !isfinite(c);
        mn0 = fmin(mn0, a), mn1 = fmin(mn1, b), mn2 = fmin(mn2, c);
        mx0 = fmax(mx0, a), mx1 = fmax(mx1, b), mx2 = fmax(mx2, c);
    }
    __global float* o = part + 7 * g;
    o[0] = mn0, o[1] = mn1, o[2] = mn2, o[3] = mx0, o[4] = mx1, o[5] = mx2;
    o[6] = bad ? 1.0f : 0.0f;
}

// One work-item: out[0..2] = min, out[3..5] = max, out[6] = max over axes of
// (max - min) / grid_size (the largest grid value before trunc), out[7] = non-finite flag.
__kernel void grid_minmax_final(__global const float* part, int nparts, float grid_size,
                           __global float* out) {
    if (get_global_id(0) != 0) return;
    float mn[3] = {INFINITY, INFINITY, INFINITY}, mx[3] = {-INFINITY, -INFINITY, -INFINITY};
    float bad = 0.0f;
    for (int g = 0; g < nparts; ++g) {
        for (int a = 0; a < 3; ++a) {
            mn[a] = fmin(mn[a], part[7 * g + a]);
            mx[a] = fmax(mx[a], part[7 * g + 3 + a]);
        }
        bad = fmax(bad, part[7 * g + 6]);
    }
    float top = 0.0f;
    for (int a = 0; a < 3; ++a) {
        out[a] = mn[a], out[3 + a] = mx[a];
        top = fmax(top, (mx[a] - mn[a]) / grid_size);
    }
    out[6] = top;
    out[7] = bad;
}

// grid[p, a] = (int) trunc((coord[p, a] - mn[a]) / grid_size); callers check the range first.
__kernel void grid_from_coord(__global const float* coord, int c_off, int n,
                              __global const float* mn, float grid_size, __global int* grid) {
    int i = RPF_GID0;
    if (i >= 3 * n) return;
    float v = (coord[c_off + i] - mn[i % 3]) / grid_size;
    grid[i] = (int)trunc(v);
}

// ---------------------------------------------------------------- curve codes

// Spreads the low 21 bits of v so that bit i lands at bit 3i.
inline ulong spread3(ulong v) {
    v &= 0x1fffffUL;
    v = (v | v << 32) & 0x1f00000000ffffUL;
    v = (v | v << 16) & 0x1f0000ff0000ffUL;
    v = (v | v << 8) & 0x100f00f00f00f00fUL;
    v = (v | v << 4) & 0x10c30c30c30c30c3UL;
    v = (v | v << 2) & 0x1249249249249249UL;
    return v;
}

inline ulong morton3(uint x, uint y, uint z) {
    return spread3(x) << 2 | spread3(y) << 1 | spread3(z);
}

// Skilling transpose on X = (x0, x1, x2) over nb bits (levels q = 2^(nb-1) .. 2; per axis i:
// bit q of X_i set -> flip the low bits of X0, else swap the low bits of X0 and X_i), interleave
// with X0 most significant, Gray decode by prefix XOR. Branch-free scalar form.
inline ulong hilbert3(uint x0, uint x1, uint x2, int nb) {
    for (int lvl = nb - 1; lvl >= 1; --lvl) {
        uint p = (1u << lvl) - 1u;
        // axis 0: flip when set (the swap with itself is a no-op)
        x0 ^= p & (0u - ((x0 >> lvl) & 1u));
        uint m1 = 0u - ((x1 >> lvl) & 1u);
        x0 ^= p & m1;
        uint t1 = (x0 ^ x1) & p & ~m1;
        x0 ^= t1, x1 ^= t1;
        uint m2 = 0u - ((x2 >> lvl) & 1u);
        x0 ^= p & m2;
        uint t2 = (x0 ^ x2) & p & ~m2;
        x0 ^= t2, x2 ^= t2;
    }
    ulong h = spread3(x0) << 2 | spread3(x1) << 1 | spread3(x2);
    h ^= h >> 1;
    h ^= h >> 2;
    h ^= h >> 4;
    h ^= h >> 8;
    h ^= h >> 16;
    h ^= h >> 32;
    return h;
}

inline ulong curve_code(int kind, uint x, uint y, uint z, int depth) {
    uint m = depth >= 32 ? 0xffffffffu : ((1u << depth) - 1u);
    x &= m, y &= m, z &= m;
    if (kind == 1 || kind == 3) {  // "-trans": (g_y, g_x, g_z)
        uint t = x;
        x = y, y = t;
    }
    return kind >= 2 ? hilbert3(x, y, z, depth) : morton3(x, y, z);
}

// Work-item (p, r): code[r, p] = object[p] << 3*depth | curve(kinds[r], grid[p]). The row is
// the second dimension, so the order kind is uniform within a work-group.
__kernel void encode_curve_rows(__global const int* grid, int g_off, __global const int* object,
                          int o_off, int n, int depth, __global const int* kinds, int nrows,
                          __global long* code) {
    int p = get_global_id(0), r = get_global_id(1);
    if (p >= n || r >= nrows) return;
    long i = (long)r * n + p;
    uint x = (uint)grid[g_off + 3 * p], y = (uint)grid[g_off + 3 * p + 1],
         z = (uint)grid[g_off + 3 * p + 2];
    ulong c = curve_code(kinds[r], x, y, z, depth);
    ulong ob = (ulong)(uint)object[o_off + p];
    code[i] = (long)((ob << (3 * depth)) | c);
}

// ---------------------------------------------------------------- stable LSD radix sort
// Keys (R, n) row-major; each row is cut into G chunks of `chunk` elements; work-item (g, r).
// counts[(r * 256 + d) * G + g] = number of digit d in chunk g of row r (digit-major, so an
// exclusive scan over (d, g) gives every chunk its first output slot per digit).

__kernel void radix_hist(__global const ulong* keys, int k_off, int n, int G, int chunk,
                         int shift, ulong bad_mask, __global int* counts, __global int* bad) {
    int g = get_global_id(0), r = get_global_id(1);
    if (g >= G) return;
    int hist[RPF_NDIG];
    for (int d = 0; d < RPF_NDIG; ++d) hist[d] = 0;
    __global const ulong* kr = keys + k_off + (long)r * n;
    int p0 = g * chunk, p1 = min(n, p0 + chunk);
    ulong acc = 0;
    for (int p = p0; p < p1; ++p) {
        ulong k = kr[p];
        acc |= k;
        hist[(int)((k >> shift) & 255UL)]++;
    }
    __global int* c = counts + (long)r * RPF_NDIG * G + g;
    for (int d = 0; d < RPF_NDIG; ++d) c[(long)d * G] = hist[d];
    if (bad_mask != 0 && (acc & bad_mask) != 0) bad[0] = 1;
}

// Work-item (d, r): exclusive scan of counts over the G chunks of digit d in place; the digit
// total goes to totals[r * 256 + d].
__kernel void radix_scan_chunks(__global int* counts, int G, __global int* totals, int nrows) {
    int d = get_global_id(0), r = get_global_id(1);
    if (d >= RPF_NDIG || r >= nrows) return;
    __global int* c = counts + ((long)r * RPF_NDIG + d) * G;
    int s = 0;
    for (int g = 0; g < G; ++g) {
        int v = c[g];
        c[g] = s;
        s += v;
    }
    totals[r * RPF_NDIG + d] = s;
}

// Work-item r: exclusive scan of the 256 digit totals of row r in place.
__kernel void radix_scan_digits(__global int* totals, int nrows) {
    int r = get_global_id(0);
    if (r >= nrows) return;
    int s = 0;
    for (int d = 0; d < RPF_NDIG; ++d) {
        int v = totals[r * RPF_NDIG + d];
        totals[r * RPF_NDIG + d] = s;
        s += v;
    }
}

// Work-item (g, r): stable scatter of chunk g of row r. has_idx == 0: the index is the position.
__kernel void radix_scatter(__global const ulong* keys, int k_off, __global const int* idx,
                            int has_idx, int n, int G, int chunk, int shift,
                            __global const int* counts, __global const int* totals,
                            __global ulong* keys_out, __global int* idx_out) {
    int g = get_global_id(0), r = get_global_id(1);
    if (g >= G) return;
    int off[RPF_NDIG];
    __global const int* c = counts + (long)r * RPF_NDIG * G + g;
    for (int d = 0; d < RPF_NDIG; ++d) off[d] = c[(long)d * G] + totals[r * RPF_NDIG + d];
    long base = (long)r * n;
    __global const ulong* kr = keys + k_off + base;
    int p0 = g * chunk, p1 = min(n, p0 + chunk);
    for (int p = p0; p < p1; ++p) {
        ulong k = kr[p];
        int d = (int)((k >> shift) & 255UL);
        int dst = off[d]++;
        keys_out[base + dst] = k;
        idx_out[base + dst] = has_idx ? idx[base + p] : p;
    }
}

// Identity order for a sort with no significant bits: out keys = keys, idx = position.
__kernel void radix_identity(__global const ulong* keys, int k_off, int total, int n,
                             __global ulong* keys_out, __global int* idx_out) {
    int i = RPF_GID0;
    if (i >= total) return;
    keys_out[i] = keys[k_off + i];
    idx_out[i] = i % n;
}

// inverse[r, order[r, j]] = j (order entries outside [0, n) are skipped).
__kernel void inverse_perm(__global const int* order, int o_off, int n, int total,
                           __global int* inverse) {
    int i = RPF_GID0;
    if (i >= total) return;
    int r = i / n, j = i % n;
    int v = order[o_off + i];
    if (v >= 0 && v < n) inverse[(long)r * n + v] = j;
}

// ---------------------------------------------------------------- patch layout
// obj_off (B+1): o_i, pad_off (B+1): o'_i. Binary search: the object of a slot / point.
inline int find_segment(__global const int* off, int nseg, int p) {
    int lo = 0, hi = nseg - 1;  // largest s with off[s] <= p
    while (lo < hi) {
        int mid = (lo + hi + 1) >> 1;
        if (off[mid] <= p) lo = mid;
        else hi = mid - 1;
    }
    return lo;
}

// pad[p] for p in [o'_i, o'_i + n'_i): l = p - o'_i; pad[p] = o_i + (l < n_i ? l : l - K).
__kernel void patch_pad(__global const int* obj_off, __global const int* pad_off, int nobj,
                        int K, int npad, __global int* pad) {
    int p = RPF_GID0;
    if (p >= npad) return;
    int i = find_segment(pad_off, nobj, p);
    while (i + 1 < nobj && pad_off[i + 1] <= p) ++i;  // skip empty objects
    int l = p - pad_off[i], ni = obj_off[i + 1] - obj_off[i];
    pad[p] = obj_off[i] + (l < ni ? l : l - K);
}

// unpad[j] for j in [o_i, o_i + n_i): j - o_i + o'_i.
__kernel void patch_unpad(__global const int* obj_off, __global const int* pad_off, int nobj,
                          int n, __global int* unpad) {
    int j = RPF_GID0;
    if (j >= n) return;
    int i = find_segment(obj_off, nobj, j);
    while (i + 1 < nobj && obj_off[i + 1] <= j) ++i;
    unpad[j] = j - obj_off[i] + pad_off[i];
}

// out[i] = outer[inner[i]], -1 when inner[i] is outside [0, n_outer).
__kernel void compose_index(__global const int* outer, int a_off, int n_outer,
                            __global const int* inner, int b_off, int n, __global int* out) {
    int i = RPF_GID0;
    if (i >= n) return;
    int v = inner[b_off + i];
    out[i] = (v >= 0 && v < n_outer) ? outer[a_off + v] : -1;
}

// ---------------------------------------------------------------- neighbour table
// lower_bound of key in a[lo, hi) (conditional moves, no data-dependent branch).
inline int lower_bound_l(__global const long* a, int lo, int hi, long key) {
    int len = hi - lo;
    while (len > 0) {
        int hf = len >> 1, mid = lo + hf;
        int lt = a[mid] < key;
        lo = lt ? mid + 1 : lo;
        len = lt ? len - hf - 1 : hf;
    }
    return lo;
}

// One work-item per point p. sorted (n): ascending codes of the "z" row, zorder (n) its order;
// obj_off (B+1): object i occupies sorted positions [obj_off[i], obj_off[i+1]).
// nbr[p * K3 + k], k = K^2 a + K b + c, offset (a - r, b - r, c - r); centre = p (rule R1).
// The K^3 box lies in at most 2 x 2 x 2 aligned super-cells of side 2^L >= K; each is one
// contiguous code range. The 16 range bounds are found by searches in lockstep over the
// object's positions (equal lengths: uniform loop), then each row (a, b) of K offsets searches
// its super-cells' ranges in lockstep, so the K probe chains overlap (the search is
// latency-bound). K is a literal at each call, so the lane loops unroll into registers.
inline void neighbours_of_point(__global const int* grid, int g_off, __global const int* object,
                                int o_off, __global const long* a, __global const int* zorder,
                                int z_off, __global const int* obj_off, int nobj, int depth,
                                int p, const int K, __global int* out) {
    const int K3 = K * K * K, r = K / 2, L = K <= 4 ? 2 : 3;
    const int lim = 1 << depth;
    const uint ob = (uint)object[o_off + p];
    if (ob >= (uint)nobj) {  // an object the serialization does not hold: only the centre
        for (int k = 0; k < K3; ++k) out[k] = -1;
        out[K3 / 2] = p;
        return;
    }
    const int lo0 = obj_off[ob], hi0 = obj_off[ob + 1];
    const ulong prefix = (ulong)ob << (3 * depth);
    const int gx = grid[g_off + 3 * p], gy = grid[g_off + 3 * p + 1], gz = grid[g_off + 3 * p + 2];
    const int sx = max(gx - r, 0) >> L, sy = max(gy - r, 0) >> L, sz = max(gz - r, 0) >> L;
    const int nx = (min(gx + r, lim - 1) >> L) - sx, ny = (min(gy + r, lim - 1) >> L) - sy,
              nz = (min(gz + r, lim - 1) >> L) - sz;  // 0 or 1: extra super-cells per axis
    // range bounds of the (nx+1)(ny+1)(nz+1) super-cells that exist, in lanes 0..nb-1:
    // bkey[2t] = first code of cell t, bkey[2t+1] = first code after it; slot[q] = lane of q
    long bkey[16];
    int bpos[16], slot[8];
    int nb = 0;
    for (int q = 0; q < 8; ++q) {
        slot[q] = 0;
        if ((q >> 2) > nx || ((q >> 1) & 1) > ny || (q & 1) > nz) continue;
        ulong cell = morton3((uint)(sx + (q >> 2)), (uint)(sy + ((q >> 1) & 1)),
                             (uint)(sz + (q & 1)));
        slot[q] = nb;
        bkey[nb] = (long)(prefix + (cell << (3 * L)));
        bkey[nb + 1] = (long)(prefix + ((cell + 1UL) << (3 * L)));  // hi0 bounds it
        bpos[nb] = bpos[nb + 1] = lo0;
        nb += 2;
    }
    int len = hi0 - lo0;
    while (len > 1) {  // equal lengths in every lane: one loop count
        int hf = len >> 1;
        for (int i = 0; i < nb; ++i) bpos[i] = a[bpos[i] + hf] < bkey[i] ? bpos[i] + hf : bpos[i];
        len -= hf;
    }
    if (len == 1)
        for (int i = 0; i < nb; ++i) bpos[i] += a[bpos[i]] < bkey[i];
    for (int da = 0; da < K; ++da)
        for (int db = 0; db < K; ++db) {
            const int x = gx + da - r, y = gy + db - r;
            const int row_ok = x >= 0 && y >= 0 && x < lim && y < lim;
            const int qxy = row_ok ? (((x >> L) - sx) << 2 | ((y >> L) - sy) << 1) : 0;
            const int xy_ok = row_ok && (x >> L) - sx <= nx && (y >> L) - sy <= ny &&
                              (x >> L) >= sx && (y >> L) >= sy;
            long key[5];
            int base[5], n[5], end[5];
            for (int dc = 0; dc < K; ++dc) {
                const int z = gz + dc - r;
                const int qz = (z >> L) - sz;
                const int ok = xy_ok && z >= 0 && z < lim && qz >= 0 && qz <= nz;
                const int q = qxy | (ok ? qz : 0);
                key[dc] = (long)(prefix | morton3((uint)x, (uint)y, (uint)z));
                base[dc] = bpos[slot[q]];
                end[dc] = bpos[slot[q] + 1];
                n[dc] = ok ? end[dc] - base[dc] : 0;
                if (!ok) end[dc] = base[dc];  // no match possible
            }
            for (;;) {  // lower_bound in every lane, probes interleaved
                int any = 0;
                for (int dc = 0; dc < K; ++dc) {
                    if (n[dc] > 0) {
                        any = 1;
                        int hf = n[dc] >> 1, mid = base[dc] + hf;
                        int lt = a[mid] < key[dc];
                        base[dc] = lt ? mid + 1 : base[dc];
                        n[dc] = lt ? n[dc] - hf - 1 : hf;
                    }
                }
                if (!any) break;
            }
            for (int dc = 0; dc < K; ++dc) {
                int j = base[dc];
                int res = (j < end[dc] && a[j] == key[dc]) ? zorder[z_off + j] : -1;
                out[(da * K + db) * K + dc] = res;
            }
        }
    out[K3 / 2] = p;  // centre: self (rule R1)
}

__kernel void neighbour_table_k3(__global const int* grid, int g_off, __global const int* object,
                                 int o_off, __global const long* sorted, int s_off,
                                 __global const int* zorder, int z_off,
                                 __global const int* obj_off, int nobj, int n, int depth,
                                 __global int* nbr) {
    int p = RPF_GID0;
    if (p >= n) return;
    neighbours_of_point(grid, g_off, object, o_off, sorted + s_off, zorder, z_off, obj_off, nobj,
                        depth, p, 3, nbr + (long)p * 27);
}

__kernel void neighbour_table_k5(__global const int* grid, int g_off, __global const int* object,
                                 int o_off, __global const long* sorted, int s_off,
                                 __global const int* zorder, int z_off,
                                 __global const int* obj_off, int nobj, int n, int depth,
                                 __global int* nbr) {
    int p = RPF_GID0;
    if (p >= n) return;
    neighbours_of_point(grid, g_off, object, o_off, sorted + s_off, zorder, z_off, obj_off, nobj,
                        depth, p, 5, nbr + (long)p * 125);
}

// The inner 3^3 table of a 5^3 table: out[p, 9a + 3b + c] = nbr5[p, 25(a+1) + 5(b+1) + (c+1)].
__kernel void neighbour_inner3(__global const int* nbr5, int off, int n, __global int* out) {
    int i = RPF_GID0;
    if (i >= 27 * n) return;
    int p = i / 27, k = i % 27;
    int a = k / 9, b = (k / 3) % 3, c = k % 3;
    out[i] = nbr5[off + p * 125 + 25 * (a + 1) + 5 * (b + 1) + (c + 1)];
}

// ---------------------------------------------------------------- serialized pooling
// A run head of sorted row r at position j: j == 0 or (s[j] >> sh) != (s[j-1] >> sh).
inline int is_head(__global const long* s, int j, int sh) {
    return j == 0 || (s[j] >> sh) != (s[j - 1] >> sh);
}

// Work-item (g, r): number of run heads in chunk g of sorted row r -> cnt[r * G + g].
__kernel void pool_count(__global const long* sorted, int n, int G, int chunk, int sh,
                         __global int* cnt) {
    int g = get_global_id(0), r = get_global_id(1);
    if (g >= G) return;
    __global const long* s = sorted + (long)r * n;
    int p0 = g * chunk, p1 = min(n, p0 + chunk), c = 0;
    for (int j = p0; j < p1; ++j) c += is_head(s, j, sh);
    cnt[r * G + g] = c;
}

// Work-item r: exclusive scan of cnt over the G chunks; tot[r] = number of runs of row r.
__kernel void pool_scan(__global int* cnt, int G, int nrows, __global int* tot) {
    int r = get_global_id(0);
    if (r >= nrows) return;
    int s = 0;
    for (int g = 0; g < G; ++g) {
        int v = cnt[r * G + g];
        cnt[r * G + g] = s;
        s += v;
    }
    tot[r] = s;
}

// Work-item (g, r): run_pos[r * m + run] = j for every run head j of chunk g; row 0 also writes
// cluster[order0[j]] = run id of position j.
__kernel void pool_runs(__global const long* sorted, __global const int* order, int n, int G,
                        int chunk, int sh, __global const int* cnt, int m,
                        __global int* run_pos, __global int* cluster) {
    int g = get_global_id(0), r = get_global_id(1);
    if (g >= G) return;
    __global const long* s = sorted + (long)r * n;
    int p0 = g * chunk, p1 = min(n, p0 + chunk);
    int id = cnt[r * G + g] - 1;
    for (int j = p0; j < p1; ++j) {
        if (is_head(s, j, sh)) {
            ++id;
            if (id < m) run_pos[(long)r * m + id] = j;
        }
        if (r == 0) cluster[order[j]] = id;
    }
}

// Work-item (run, kd): output coarse row kd is built from fine row ks = perm[kd]:
//   j = run_pos[ks][run], cl = cluster[order[ks][j]], v = sorted[ks][j] >> sh:
//   c_order[kd][run] = cl, c_sorted[kd][run] = v, c_code[kd][cl] = v, c_inverse[kd][cl] = run.
// Fine row 0 (ks == 0) also gives idx_ptr, head, grid >> shift and object of each cluster.
__kernel void pool_coarse(__global const long* sorted, __global const int* order, int n,
                          __global const int* run_pos, int m, __global const int* cluster,
                          __global const int* perm, int nrows, int sh, int gshift,
                          __global const int* grid, int g_off, __global const int* object,
                          int o_off, __global int* c_order, __global long* c_sorted,
                          __global long* c_code, __global int* c_inverse, __global int* idx_ptr,
                          __global int* head, __global int* c_grid, __global int* c_object) {
    int run = get_global_id(0), kd = get_global_id(1);
    if (run >= m || kd >= nrows) return;
    int ks = perm[kd];
    int j = run_pos[(long)ks * m + run];
    int pt = order[(long)ks * n + j];
    int cl = cluster[pt];
    long v = sorted[(long)ks * n + j] >> sh;
    c_order[(long)kd * m + run] = cl;
    c_sorted[(long)kd * m + run] = v;
    c_code[(long)kd * m + cl] = v;
    c_inverse[(long)kd * m + cl] = run;
    if (ks == 0) {  // run == cluster id in row 0
        idx_ptr[run] = j;
        if (run == 0) idx_ptr[m] = n;
        head[run] = pt;
        for (int a = 0; a < 3; ++a) c_grid[3 * run + a] = grid[g_off + 3 * pt + a] >> gshift;
        c_object[run] = object[o_off + pt];
    }
}
