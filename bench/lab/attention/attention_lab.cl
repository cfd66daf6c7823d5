// Kernel lab: variable-length multi-head attention (forward and backward) in OpenCL C.
// Variants: *_vec (CPU: VW queries/keys as explicit SIMD lanes, keys in blocks of KB, no
// barriers, no local memory) and *_wi (one work-item per query or key, portable/GPU style).
// Compile-time: HEAD_DIM (16, 64), VW (8, 16), KB, KS, DS. Scores run in the log2 domain.

#ifndef HEAD_DIM
#define HEAD_DIM 64
#endif
#ifndef VW
#define VW 16
#endif
#ifndef KB
#define KB 16
#endif
#ifndef KS
#define KS 4
#endif
#ifndef DS
#define DS 4
#endif
#ifndef NQB
#define NQB 4
#endif
#ifndef KC
#define KC 64
#endif
#ifndef WG
#define WG 64
#endif
#ifndef TK
#define TK 32
#endif

#ifndef EXP2
#define EXP2 exp2
#endif
#define D HEAD_DIM
#define LOG2E 1.4426950408889634f
#define LN2 0.69314718055994531f

#if VW == 16
typedef float16 vf;
typedef int16 vi;
#define VLOAD vload16
#define VSTORE vstore16
#elif VW == 8
typedef float8 vf;
typedef int8 vi;
#define VLOAD vload8
#define VSTORE vstore8
#elif VW == 4
typedef float4 vf;
typedef int4 vi;
#define VLOAD vload4
#define VSTORE vstore4
#endif

// 2^x for x <= 0 (arguments of the softmax), relative error ~2e-7, NaN propagates; results
// below 2^-126 are clamped to 2^-126 (never reached with a finite row maximum in practice).
inline vf exp2_fast(vf x) {
    x = select(x, (vf)(-126.0f), isless(x, (vf)(-126.0f)));
    const vf n = rint(x);
    const vf f = x - n;  // [-0.5, 0.5]
    vf p = fma((vf)(1.535336188319500e-4f), f, (vf)(1.339887440266574e-3f));
    p = fma(p, f, (vf)(9.618437357674640e-3f));
    p = fma(p, f, (vf)(5.550332471162809e-2f));
    p = fma(p, f, (vf)(2.402264791363012e-1f));
    p = fma(p, f, (vf)(6.931472028550421e-1f));
    p = fma(p, f, (vf)(1.0f));
#if VW == 16
    return p * as_float16((convert_int16(n) + 127) << 23);
#elif VW == 8
    return p * as_float8((convert_int8(n) + 127) << 23);
#else
    return p * as_float4((convert_int4(n) + 127) << 23);
#endif
}

// 2^x for x <= 0 by the 1.5*2^23 rounding trick; x < -126 gives 2^-126. NaN is NOT kept.
inline vf exp2_fast2(vf x) {
    x = fmax(x, (vf)(-126.0f));
    const vf t = x + (vf)(12582912.0f);
    const vf n = t - (vf)(12582912.0f);
    const vf f = x - n;
    vf p = fma((vf)(1.535336188319500e-4f), f, (vf)(1.339887440266574e-3f));
    p = fma(p, f, (vf)(9.618437357674640e-3f));
    p = fma(p, f, (vf)(5.550332471162809e-2f));
    p = fma(p, f, (vf)(2.402264791363012e-1f));
    p = fma(p, f, (vf)(6.931472028550421e-1f));
    p = fma(p, f, (vf)(1.0f));
#if VW == 16
    return p * as_float16((as_int16(t) - (int16)(0x4B400000 - 127)) << 23);
#else
    return p * as_float8((as_int8(t) - (int8)(0x4B400000 - 127)) << 23);
#endif
}

// ---- register-blocked building blocks (x: private vectors over lanes; y: rows in global) ----

// s[j] = sum_d x[d] * y[j*ys + d], j < KB (full block)
inline void dot_full(const vf* x, global const float* y, int ys, vf* s) {
    for (int j0 = 0; j0 < KB; j0 += KS) {
        vf a[KS];
#pragma unroll
        for (int j = 0; j < KS; ++j) a[j] = (vf)(0.0f);
#pragma unroll 4
        for (int d = 0; d < D; ++d) {
            vf xd = x[d];
#pragma unroll
            for (int j = 0; j < KS; ++j) a[j] = fma(xd, (vf)(y[(j0 + j) * ys + d]), a[j]);
        }
#pragma unroll
        for (int j = 0; j < KS; ++j) s[j0 + j] = a[j];
    }
}

// s[j] for j < n (tail block, n < KB)
inline void dot_tail(const vf* x, global const float* y, int ys, vf* s, int n) {
    for (int j = 0; j < n; ++j) {
        vf a = (vf)(0.0f);
        for (int d = 0; d < D; ++d) a = fma(x[d], (vf)(y[j * ys + d]), a);
        s[j] = a;
    }
}

// acc[d] += sum_j p[j] * y[j*ys + d], j < KB
inline void acc_full_s(vf* acc, const vf* p, global const float* y, int ys, vf alpha) {
#ifdef SKIPACC
    return;
#endif
    for (int d0 = 0; d0 < D; d0 += DS) {
        vf a[DS];
#pragma unroll
        for (int i = 0; i < DS; ++i) a[i] = acc[d0 + i] * alpha;
#pragma unroll 4
        for (int j = 0; j < KB; ++j) {
            vf pj = p[j];
#pragma unroll
            for (int i = 0; i < DS; ++i) a[i] = fma(pj, (vf)(y[j * ys + d0 + i]), a[i]);
        }
#pragma unroll
        for (int i = 0; i < DS; ++i) acc[d0 + i] = a[i];
    }
}

inline void acc_full(vf* acc, const vf* p, global const float* y, int ys) {
    acc_full_s(acc, p, y, ys, (vf)(1.0f));
}

inline void acc_tail(vf* acc, const vf* p, global const float* y, int ys, int n) {
    for (int j = 0; j < n; ++j)
        for (int d = 0; d < D; ++d) acc[d] = fma(p[j], (vf)(y[j * ys + d]), acc[d]);
}

// private-memory copies of the building blocks (chunk staged in private memory)
inline void dot_full_p(const vf* x, const float* y, int ys, vf* s) {
    for (int j0 = 0; j0 < KB; j0 += KS) {
        vf a[KS];
#pragma unroll
        for (int j = 0; j < KS; ++j) a[j] = (vf)(0.0f);
#pragma unroll 4
        for (int d = 0; d < D; ++d) {
            vf xd = x[d];
#pragma unroll
            for (int j = 0; j < KS; ++j) a[j] = fma(xd, (vf)(y[(j0 + j) * ys + d]), a[j]);
        }
#pragma unroll
        for (int j = 0; j < KS; ++j) s[j0 + j] = a[j];
    }
}

// s[j] for j < n (tail block, n < KB)
inline void dot_tail_p(const vf* x, const float* y, int ys, vf* s, int n) {
    for (int j = 0; j < n; ++j) {
        vf a = (vf)(0.0f);
        for (int d = 0; d < D; ++d) a = fma(x[d], (vf)(y[j * ys + d]), a);
        s[j] = a;
    }
}

// acc[d] += sum_j p[j] * y[j*ys + d], j < KB
inline void acc_full_s_p(vf* acc, const vf* p, const float* y, int ys, vf alpha) {
#ifdef SKIPACC
    return;
#endif
    for (int d0 = 0; d0 < D; d0 += DS) {
        vf a[DS];
#pragma unroll
        for (int i = 0; i < DS; ++i) a[i] = acc[d0 + i] * alpha;
#pragma unroll 4
        for (int j = 0; j < KB; ++j) {
            vf pj = p[j];
#pragma unroll
            for (int i = 0; i < DS; ++i) a[i] = fma(pj, (vf)(y[j * ys + d0 + i]), a[i]);
        }
#pragma unroll
        for (int i = 0; i < DS; ++i) acc[d0 + i] = a[i];
    }
}

inline void acc_full_p(vf* acc, const vf* p, const float* y, int ys) {
    acc_full_s_p(acc, p, y, ys, (vf)(1.0f));
}

inline void acc_tail_p(vf* acc, const vf* p, const float* y, int ys, int n) {
    for (int j = 0; j < n; ++j)
        for (int d = 0; d < D; ++d) acc[d] = fma(p[j], (vf)(y[j * ys + d]), acc[d]);
}

// Loads rows r0 .. r0+VW-1 (clamped to r0+n-1) of a (rows, D) view, transposed into lanes.
inline void load_lanes(global const float* base, int rs, int r0, int n, float c, vf* x) {
    float tmp[VW];
    for (int d = 0; d < D; ++d) {
        for (int l = 0; l < VW; ++l) tmp[l] = base[(size_t)(r0 + min(l, n - 1)) * rs + d] * c;
        x[d] = VLOAD(0, tmp);
    }
}

inline void store_lanes(global float* base, int rs, int r0, int n, vf c, const vf* x) {
    float tmp[VW];
    for (int d = 0; d < D; ++d) {
        VSTORE(x[d] * c, 0, tmp);
        for (int l = 0; l < n; ++l) base[(size_t)(r0 + l) * rs + d] = tmp[l];
    }
}

// One online-softmax step over n scores s (log2 domain); turns s into probabilities.
inline void softmax_step(vf* s, int n, vf* m, vf* l, vf* acc) {
#ifdef SKIPSM
    return;
#endif
    vf mx = *m;
    for (int j = 0; j < n; ++j) mx = fmax(mx, s[j]);
    if (any(isgreater(mx, *m))) {
        vf alpha = EXP2(*m - mx);
        *l *= alpha;
        for (int d = 0; d < D; ++d) acc[d] *= alpha;
        *m = mx;
    }
    vf sum = (vf)(0.0f);
    for (int j = 0; j < n; ++j) {
        s[j] = EXP2(s[j] - mx);
        sum += s[j];
    }
    *l += sum;
}

// Online-softmax step that leaves the rescale of acc to the caller: returns alpha.
inline vf softmax_step2(vf* s, int n, vf* m, vf* l) {
    vf mx = *m;
    for (int j = 0; j < n; ++j) mx = fmax(mx, s[j]);
    const vf alpha = EXP2(*m - mx);
    *m = mx;
    vf sum = (vf)(0.0f);
    for (int j = 0; j < n; ++j) {
        s[j] = EXP2(s[j] - mx);
        sum += s[j];
    }
    *l = fma(*l, alpha, sum);
    return alpha;
}

// Copies rows r0..r0+n-1 (D floats each, row stride rs) into a contiguous private buffer.
inline void stage_rows(global const float* src, int rs, int r0, int n, float* dst) {
    for (int r = 0; r < n; ++r)
        for (int d = 0; d < D; d += 4)
            vstore4(vload4(0, src + (size_t)(r0 + r) * rs + d), 0, dst + r * D + d);
}

// ---- forward, CPU variant ----
// q/k/v: element (t, h, d) at X[X_off + t*X_rs + h*D + d]; o likewise; lse (T, H) natural log.
// A work-item owns NQB blocks of VW queries and walks the keys in chunks of KC rows, so that a
// chunk is reused from L1 by all its blocks. Grid: (ceil(max_seqlen/(VW*NQB)), S, H), local 1.
kernel void attn_fwd_vec(global const float* q, int q_off, int q_rs,
                         global const float* k, int k_off, int k_rs, int k_hs,
                         global const float* v, int v_off, int v_rs, int v_hs,
                         global const int* cu, global float* o, int o_off, int o_rs,
                         global float* lse, int H, float scale) {
    const int blk = get_global_id(0), seg = get_global_id(1), h = get_global_id(2);
    const int beg = cu[seg], end = cu[seg + 1];
    const int q0 = beg + blk * VW * NQB;
    if (q0 >= end) return;
    const int nb = min(NQB, (end - q0 + VW - 1) / VW);
    vf qv[NQB][D], acc[NQB][D], m[NQB], l[NQB], s[KB];
    for (int b = 0; b < nb; ++b) {
        load_lanes(q + q_off + h * D, q_rs, q0 + b * VW, min(VW, end - q0 - b * VW),
                   scale * LOG2E, qv[b]);
        for (int d = 0; d < D; ++d) acc[b][d] = (vf)(0.0f);
        m[b] = (vf)(-INFINITY);
        l[b] = (vf)(0.0f);
    }
    global const float* kb = k + k_off + (size_t)h * k_hs;
    global const float* vb = v + v_off + (size_t)h * v_hs;
    for (int c0 = beg; c0 < end; c0 += KC) {
        const int c1 = min(c0 + KC, end);
        for (int b = 0; b < nb; ++b) {
            int j = c0;
            for (; j + KB <= c1; j += KB) {
                dot_full(qv[b], kb + (size_t)j * k_rs, k_rs, s);
#ifdef FOLD
                const vf alpha = softmax_step2(s, KB, &m[b], &l[b]);
                acc_full_s(acc[b], s, vb + (size_t)j * v_rs, v_rs, alpha);
#else
                softmax_step(s, KB, &m[b], &l[b], acc[b]);
                acc_full(acc[b], s, vb + (size_t)j * v_rs, v_rs);
#endif
            }
            if (j < c1) {
                const int n = c1 - j;
                dot_tail(qv[b], kb + (size_t)j * k_rs, k_rs, s, n);
                softmax_step(s, n, &m[b], &l[b], acc[b]);
                acc_tail(acc[b], s, vb + (size_t)j * v_rs, v_rs, n);
            }
        }
    }
    for (int b = 0; b < nb; ++b) {
        const int r0 = q0 + b * VW, nq = min(VW, end - r0);
        store_lanes(o + o_off + h * D, o_rs, r0, nq, 1.0f / l[b], acc[b]);
        float tmp[VW];
        VSTORE((m[b] + log2(l[b])) * LN2, 0, tmp);
        for (int i = 0; i < nq; ++i) lse[(size_t)(r0 + i) * H + h] = tmp[i];
    }
}

kernel void attn_fwd_vecp(global const float* q, int q_off, int q_rs,
                         global const float* k, int k_off, int k_rs, int k_hs,
                         global const float* v, int v_off, int v_rs, int v_hs,
                         global const int* cu, global float* o, int o_off, int o_rs,
                         global float* lse, int H, float scale) {
    const int blk = get_global_id(0), seg = get_global_id(1), h = get_global_id(2);
    const int beg = cu[seg], end = cu[seg + 1];
    const int q0 = beg + blk * VW * NQB;
    if (q0 >= end) return;
    const int nb = min(NQB, (end - q0 + VW - 1) / VW);
    vf qv[NQB][D], acc[NQB][D], m[NQB], l[NQB], s[KB];
    for (int b = 0; b < nb; ++b) {
        load_lanes(q + q_off + h * D, q_rs, q0 + b * VW, min(VW, end - q0 - b * VW),
                   scale * LOG2E, qv[b]);
        for (int d = 0; d < D; ++d) acc[b][d] = (vf)(0.0f);
        m[b] = (vf)(-INFINITY);
        l[b] = (vf)(0.0f);
    }
    global const float* kb = k + k_off + (size_t)h * k_hs;
    global const float* vb = v + v_off + (size_t)h * v_hs;
    float kp[KC * D], vp[KC * D];
    for (int c0 = beg; c0 < end; c0 += KC) {
        const int c1 = min(c0 + KC, end);
        stage_rows(kb, k_rs, c0, c1 - c0, kp);
        stage_rows(vb, v_rs, c0, c1 - c0, vp);
        for (int b = 0; b < nb; ++b) {
            int j = c0;
            for (; j + KB <= c1; j += KB) {
                dot_full_p(qv[b], kp + (j - c0) * D, D, s);
#ifdef FOLD
                const vf alpha = softmax_step2(s, KB, &m[b], &l[b]);
                acc_full_s_p(acc[b], s, vp + (j - c0) * D, D, alpha);
#else
                softmax_step(s, KB, &m[b], &l[b], acc[b]);
                acc_full_p(acc[b], s, vp + (j - c0) * D, D);
#endif
            }
            if (j < c1) {
                const int n = c1 - j;
                dot_tail_p(qv[b], kp + (j - c0) * D, D, s, n);
                softmax_step(s, n, &m[b], &l[b], acc[b]);
                acc_tail_p(acc[b], s, vp + (j - c0) * D, D, n);
            }
        }
    }
    for (int b = 0; b < nb; ++b) {
        const int r0 = q0 + b * VW, nq = min(VW, end - r0);
        store_lanes(o + o_off + h * D, o_rs, r0, nq, 1.0f / l[b], acc[b]);
        float tmp[VW];
        VSTORE((m[b] + log2(l[b])) * LN2, 0, tmp);
        for (int i = 0; i < nq; ++i) lse[(size_t)(r0 + i) * H + h] = tmp[i];
    }
}

// Copies k and v (T, H, D views) into a head-major scratch (2, H, T, D).
kernel void attn_repack_kv(global const float* k, int k_off, int k_rs,
                           global const float* v, int v_off, int v_rs, int T, int H,
                           global float* out) {
    const int t = get_global_id(0), h = get_global_id(1);
    if (t >= T) return;
    global const float* a = k + k_off + (size_t)t * k_rs + h * D;
    global const float* b = v + v_off + (size_t)t * v_rs + h * D;
    global float* ka = out + ((size_t)h * T + t) * D;
    global float* va = out + ((size_t)(H + h) * T + t) * D;
    for (int d = 0; d < D; ++d) {
        ka[d] = a[d];
        va[d] = b[d];
    }
}

// ---- backward: Dd[t, h] = sum_d dO * O ----
kernel void attn_bwd_dot(global const float* dout, int do_off, int do_rs,
                         global const float* o, int o_off, int o_rs, int T, int H,
                         global float* dd) {
    const int t = get_global_id(0), h = get_global_id(1);
    if (t >= T) return;
    global const float* a = dout + do_off + (size_t)t * do_rs + h * D;
    global const float* b = o + o_off + (size_t)t * o_rs + h * D;
    float sum = 0.0f;
    for (int d = 0; d < D; ++d) sum = fma(a[d], b[d], sum);
    dd[(size_t)t * H + h] = sum;
}

// ---- backward dQ, CPU variant: NQB blocks of VW queries as lanes, pass over key chunks ----
kernel void attn_bwd_dq_vec(global const float* q, int q_off, int q_rs,
                            global const float* k, int k_off, int k_rs,
                            global const float* v, int v_off, int v_rs,
                            global const float* dout, int do_off, int do_rs,
                            global const float* lse, global const float* dd,
                            global const int* cu, global float* dq, int dq_off, int dq_rs,
                            int H, float scale) {
    const int blk = get_global_id(0), seg = get_global_id(1), h = get_global_id(2);
    const int beg = cu[seg], end = cu[seg + 1];
    const int q0 = beg + blk * VW * NQB;
    if (q0 >= end) return;
    const int nb = min(NQB, (end - q0 + VW - 1) / VW);
    vf qv[NQB][D], dov[NQB][D], acc[NQB][D], L2[NQB], Dv[NQB], s[KB], dp[KB];
    for (int b = 0; b < nb; ++b) {
        const int r0 = q0 + b * VW, nq = min(VW, end - r0);
        load_lanes(q + q_off + h * D, q_rs, r0, nq, scale * LOG2E, qv[b]);
        load_lanes(dout + do_off + h * D, do_rs, r0, nq, 1.0f, dov[b]);
        for (int d = 0; d < D; ++d) acc[b][d] = (vf)(0.0f);
        float tl[VW], td[VW];
        for (int i = 0; i < VW; ++i) {
            const size_t r = (size_t)(r0 + min(i, nq - 1)) * H + h;
            tl[i] = lse[r] * LOG2E;
            td[i] = dd[r];
        }
        L2[b] = VLOAD(0, tl);
        Dv[b] = VLOAD(0, td);
    }
    global const float* kb = k + k_off + h * D;
    global const float* vb = v + v_off + h * D;
    for (int c0 = beg; c0 < end; c0 += KC) {
        const int c1 = min(c0 + KC, end);
        for (int b = 0; b < nb; ++b) {
            int j = c0;
            for (; j + KB <= c1; j += KB) {
                dot_full(qv[b], kb + (size_t)j * k_rs, k_rs, s);
                dot_full(dov[b], vb + (size_t)j * v_rs, v_rs, dp);
                for (int i = 0; i < KB; ++i) s[i] = EXP2(s[i] - L2[b]) * (dp[i] - Dv[b]);
                acc_full(acc[b], s, kb + (size_t)j * k_rs, k_rs);
            }
            if (j < c1) {
                const int n = c1 - j;
                dot_tail(qv[b], kb + (size_t)j * k_rs, k_rs, s, n);
                dot_tail(dov[b], vb + (size_t)j * v_rs, v_rs, dp, n);
                for (int i = 0; i < n; ++i) s[i] = EXP2(s[i] - L2[b]) * (dp[i] - Dv[b]);
                acc_tail(acc[b], s, kb + (size_t)j * k_rs, k_rs, n);
            }
        }
    }
    for (int b = 0; b < nb; ++b) {
        const int r0 = q0 + b * VW;
        store_lanes(dq + dq_off + h * D, dq_rs, r0, min(VW, end - r0), (vf)(scale), acc[b]);
    }
}

kernel void attn_bwd_dq_vecp(global const float* q, int q_off, int q_rs,
                            global const float* k, int k_off, int k_rs,
                            global const float* v, int v_off, int v_rs,
                            global const float* dout, int do_off, int do_rs,
                            global const float* lse, global const float* dd,
                            global const int* cu, global float* dq, int dq_off, int dq_rs,
                            int H, float scale) {
    const int blk = get_global_id(0), seg = get_global_id(1), h = get_global_id(2);
    const int beg = cu[seg], end = cu[seg + 1];
    const int q0 = beg + blk * VW * NQB;
    if (q0 >= end) return;
    const int nb = min(NQB, (end - q0 + VW - 1) / VW);
    vf qv[NQB][D], dov[NQB][D], acc[NQB][D], L2[NQB], Dv[NQB], s[KB], dp[KB];
    for (int b = 0; b < nb; ++b) {
        const int r0 = q0 + b * VW, nq = min(VW, end - r0);
        load_lanes(q + q_off + h * D, q_rs, r0, nq, scale * LOG2E, qv[b]);
        load_lanes(dout + do_off + h * D, do_rs, r0, nq, 1.0f, dov[b]);
        for (int d = 0; d < D; ++d) acc[b][d] = (vf)(0.0f);
        float tl[VW], td[VW];
        for (int i = 0; i < VW; ++i) {
            const size_t r = (size_t)(r0 + min(i, nq - 1)) * H + h;
            tl[i] = lse[r] * LOG2E;
            td[i] = dd[r];
        }
        L2[b] = VLOAD(0, tl);
        Dv[b] = VLOAD(0, td);
    }
    global const float* kb = k + k_off + h * D;
    global const float* vb = v + v_off + h * D;
    float kp[KC * D], vp[KC * D];
    for (int c0 = beg; c0 < end; c0 += KC) {
        const int c1 = min(c0 + KC, end);
        stage_rows(kb, k_rs, c0, c1 - c0, kp);
        stage_rows(vb, v_rs, c0, c1 - c0, vp);
        for (int b = 0; b < nb; ++b) {
            int j = c0;
            for (; j + KB <= c1; j += KB) {
                dot_full_p(qv[b], kp + (j - c0) * D, D, s);
                dot_full_p(dov[b], vp + (j - c0) * D, D, dp);
                for (int i = 0; i < KB; ++i) s[i] = EXP2(s[i] - L2[b]) * (dp[i] - Dv[b]);
                acc_full_p(acc[b], s, kp + (j - c0) * D, D);
            }
            if (j < c1) {
                const int n = c1 - j;
                dot_tail_p(qv[b], kp + (j - c0) * D, D, s, n);
                dot_tail_p(dov[b], vp + (j - c0) * D, D, dp, n);
                for (int i = 0; i < n; ++i) s[i] = EXP2(s[i] - L2[b]) * (dp[i] - Dv[b]);
                acc_tail_p(acc[b], s, kp + (j - c0) * D, D, n);
            }
        }
    }
    for (int b = 0; b < nb; ++b) {
        const int r0 = q0 + b * VW;
        store_lanes(dq + dq_off + h * D, dq_rs, r0, min(VW, end - r0), (vf)(scale), acc[b]);
    }
}

// ---- backward dK, dV, CPU variant: NKB blocks of VW keys as lanes, pass over query chunks ----
kernel void attn_bwd_dkv_vec(global const float* q, int q_off, int q_rs,
                             global const float* k, int k_off, int k_rs,
                             global const float* v, int v_off, int v_rs,
                             global const float* dout, int do_off, int do_rs,
                             global const float* lse, global const float* dd,
                             global const int* cu, global float* dk, int dk_off, int dk_rs,
                             global float* dv, int dv_off, int dv_rs, int H, float scale) {
    const int blk = get_global_id(0), seg = get_global_id(1), h = get_global_id(2);
    const int beg = cu[seg], end = cu[seg + 1];
    const int k0 = beg + blk * VW * NKB;
    if (k0 >= end) return;
    const int nb = min(NKB, (end - k0 + VW - 1) / VW);
    vf kv[NKB][D], vv[NKB][D], dka[NKB][D], dva[NKB][D], s[KB], dp[KB];
    for (int b = 0; b < nb; ++b) {
        const int r0 = k0 + b * VW, nk = min(VW, end - r0);
        load_lanes(k + k_off + h * D, k_rs, r0, nk, scale * LOG2E, kv[b]);
        load_lanes(v + v_off + h * D, v_rs, r0, nk, 1.0f, vv[b]);
        for (int d = 0; d < D; ++d) dka[b][d] = dva[b][d] = (vf)(0.0f);
    }
    global const float* qb = q + q_off + h * D;
    global const float* ob = dout + do_off + h * D;
    float l2[KB], di[KB];
    for (int c0 = beg; c0 < end; c0 += KC) {
        const int c1 = min(c0 + KC, end);
        for (int b = 0; b < nb; ++b) {
            int i = c0;
            for (; i < c1; i += KB) {
                const int n = min(KB, c1 - i);
                for (int r = 0; r < n; ++r) {
                    const size_t x = (size_t)(i + r) * H + h;
                    l2[r] = lse[x] * LOG2E;
                    di[r] = dd[x];
                }
                if (n == KB) {
                    dot_full(kv[b], qb + (size_t)i * q_rs, q_rs, s);
                    dot_full(vv[b], ob + (size_t)i * do_rs, do_rs, dp);
                    for (int r = 0; r < KB; ++r) {
                        s[r] = EXP2(s[r] - l2[r]);
                        dp[r] = s[r] * (dp[r] - di[r]);
                    }
                    acc_full(dva[b], s, ob + (size_t)i * do_rs, do_rs);
                    acc_full(dka[b], dp, qb + (size_t)i * q_rs, q_rs);
                } else {
                    dot_tail(kv[b], qb + (size_t)i * q_rs, q_rs, s, n);
                    dot_tail(vv[b], ob + (size_t)i * do_rs, do_rs, dp, n);
                    for (int r = 0; r < n; ++r) {
                        s[r] = EXP2(s[r] - l2[r]);
                        dp[r] = s[r] * (dp[r] - di[r]);
                    }
                    acc_tail(dva[b], s, ob + (size_t)i * do_rs, do_rs, n);
                    acc_tail(dka[b], dp, qb + (size_t)i * q_rs, q_rs, n);
                }
            }
        }
    }
    for (int b = 0; b < nb; ++b) {
        const int r0 = k0 + b * VW, nk = min(VW, end - r0);
        store_lanes(dk + dk_off + h * D, dk_rs, r0, nk, (vf)(scale), dka[b]);
        store_lanes(dv + dv_off + h * D, dv_rs, r0, nk, (vf)(1.0f), dva[b]);
    }
}

kernel void attn_bwd_dkv_vecp(global const float* q, int q_off, int q_rs,
                             global const float* k, int k_off, int k_rs,
                             global const float* v, int v_off, int v_rs,
                             global const float* dout, int do_off, int do_rs,
                             global const float* lse, global const float* dd,
                             global const int* cu, global float* dk, int dk_off, int dk_rs,
                             global float* dv, int dv_off, int dv_rs, int H, float scale) {
    const int blk = get_global_id(0), seg = get_global_id(1), h = get_global_id(2);
    const int beg = cu[seg], end = cu[seg + 1];
    const int k0 = beg + blk * VW * NKB;
    if (k0 >= end) return;
    const int nb = min(NKB, (end - k0 + VW - 1) / VW);
    vf kv[NKB][D], vv[NKB][D], dka[NKB][D], dva[NKB][D], s[KB], dp[KB];
    for (int b = 0; b < nb; ++b) {
        const int r0 = k0 + b * VW, nk = min(VW, end - r0);
        load_lanes(k + k_off + h * D, k_rs, r0, nk, scale * LOG2E, kv[b]);
        load_lanes(v + v_off + h * D, v_rs, r0, nk, 1.0f, vv[b]);
        for (int d = 0; d < D; ++d) dka[b][d] = dva[b][d] = (vf)(0.0f);
    }
    global const float* qb = q + q_off + h * D;
    global const float* ob = dout + do_off + h * D;
    float l2[KB], di[KB];
    float qp[KC * D], op[KC * D];
    for (int c0 = beg; c0 < end; c0 += KC) {
        const int c1 = min(c0 + KC, end);
        stage_rows(qb, q_rs, c0, c1 - c0, qp);
        stage_rows(ob, do_rs, c0, c1 - c0, op);
        for (int b = 0; b < nb; ++b) {
            int i = c0;
            for (; i < c1; i += KB) {
                const int n = min(KB, c1 - i);
                for (int r = 0; r < n; ++r) {
                    const size_t x = (size_t)(i + r) * H + h;
                    l2[r] = lse[x] * LOG2E;
                    di[r] = dd[x];
                }
                if (n == KB) {
                    dot_full_p(kv[b], qp + (i - c0) * D, D, s);
                    dot_full_p(vv[b], op + (i - c0) * D, D, dp);
                    for (int r = 0; r < KB; ++r) {
                        s[r] = EXP2(s[r] - l2[r]);
                        dp[r] = s[r] * (dp[r] - di[r]);
                    }
                    acc_full_p(dva[b], s, op + (i - c0) * D, D);
                    acc_full_p(dka[b], dp, qp + (i - c0) * D, D);
                } else {
                    dot_tail_p(kv[b], qp + (i - c0) * D, D, s, n);
                    dot_tail_p(vv[b], op + (i - c0) * D, D, dp, n);
                    for (int r = 0; r < n; ++r) {
                        s[r] = EXP2(s[r] - l2[r]);
                        dp[r] = s[r] * (dp[r] - di[r]);
                    }
                    acc_tail_p(dva[b], s, op + (i - c0) * D, D, n);
                    acc_tail_p(dka[b], dp, qp + (i - c0) * D, D, n);
                }
            }
        }
    }
    for (int b = 0; b < nb; ++b) {
        const int r0 = k0 + b * VW, nk = min(VW, end - r0);
        store_lanes(dk + dk_off + h * D, dk_rs, r0, nk, (vf)(scale), dka[b]);
        store_lanes(dv + dv_off + h * D, dv_rs, r0, nk, (vf)(1.0f), dva[b]);
    }
}

// ---- portable / GPU variants: one work-item per query (fwd, dq) or key (dkv) ----
// Grid: (ceil(max_seqlen/WG)*WG, S, H), local (WG,1,1). K/V tiles of TK rows in local memory.
kernel void attn_fwd_wi(global const float* q, int q_off, int q_rs,
                        global const float* k, int k_off, int k_rs,
                        global const float* v, int v_off, int v_rs,
                        global const int* cu, global float* o, int o_off, int o_rs,
                        global float* lse, int H, float scale) {
    local float ks[TK][D + 1], vs[TK][D + 1];
    const int lid = get_local_id(0), seg = get_global_id(1), h = get_global_id(2);
    const int beg = cu[seg], end = cu[seg + 1];
    const int g0 = beg + get_group_id(0) * WG;
    if (g0 >= end) return;  // uniform over the work-group
    const int t = g0 + lid;
    const int tr = min(t, end - 1);
    const float c = scale * LOG2E;
    float qv[D], acc[D];
    for (int d = 0; d < D; ++d) {
        qv[d] = q[q_off + (size_t)tr * q_rs + h * D + d] * c;
        acc[d] = 0.0f;
    }
    float m = -INFINITY, l = 0.0f;
    for (int j0 = beg; j0 < end; j0 += TK) {
        const int n = min(TK, end - j0);
        barrier(CLK_LOCAL_MEM_FENCE);
        for (int x = lid; x < n * D; x += WG) {
            const int r = x / D, d = x % D;
            ks[r][d] = k[k_off + (size_t)(j0 + r) * k_rs + h * D + d];
            vs[r][d] = v[v_off + (size_t)(j0 + r) * v_rs + h * D + d];
        }
        barrier(CLK_LOCAL_MEM_FENCE);
        for (int j = 0; j < n; ++j) {
            float sj = 0.0f;
            for (int d = 0; d < D; ++d) sj = fma(qv[d], ks[j][d], sj);
            if (sj > m) {
                const float alpha = exp2(m - sj);
                l *= alpha;
                for (int d = 0; d < D; ++d) acc[d] *= alpha;
                m = sj;
            }
            const float p = exp2(sj - m);
            l += p;
            for (int d = 0; d < D; ++d) acc[d] = fma(p, vs[j][d], acc[d]);
        }
    }
    if (t < end) {
        const float inv = 1.0f / l;
        for (int d = 0; d < D; ++d) o[o_off + (size_t)t * o_rs + h * D + d] = acc[d] * inv;
        lse[(size_t)t * H + h] = (m + log2(l)) * LN2;
    }
}

kernel void attn_bwd_dq_wi(global const float* q, int q_off, int q_rs,
                           global const float* k, int k_off, int k_rs,
                           global const float* v, int v_off, int v_rs,
                           global const float* dout, int do_off, int do_rs,
                           global const float* lse, global const float* dd,
                           global const int* cu, global float* dq, int dq_off, int dq_rs,
                           int H, float scale) {
    local float ks[TK][D + 1], vs[TK][D + 1];
    const int lid = get_local_id(0), seg = get_global_id(1), h = get_global_id(2);
    const int beg = cu[seg], end = cu[seg + 1];
    const int g0 = beg + get_group_id(0) * WG;
    if (g0 >= end) return;
    const int t = g0 + lid;
    const int tr = min(t, end - 1);
    const float c = scale * LOG2E;
    float qv[D], dov[D], acc[D];
    for (int d = 0; d < D; ++d) {
        qv[d] = q[q_off + (size_t)tr * q_rs + h * D + d] * c;
        dov[d] = dout[do_off + (size_t)tr * do_rs + h * D + d];
        acc[d] = 0.0f;
    }
    const float L2 = lse[(size_t)tr * H + h] * LOG2E, Di = dd[(size_t)tr * H + h];
    for (int j0 = beg; j0 < end; j0 += TK) {
        const int n = min(TK, end - j0);
        barrier(CLK_LOCAL_MEM_FENCE);
        for (int x = lid; x < n * D; x += WG) {
            const int r = x / D, d = x % D;
            ks[r][d] = k[k_off + (size_t)(j0 + r) * k_rs + h * D + d];
            vs[r][d] = v[v_off + (size_t)(j0 + r) * v_rs + h * D + d];
        }
        barrier(CLK_LOCAL_MEM_FENCE);
        for (int j = 0; j < n; ++j) {
            float sj = 0.0f, pj = 0.0f;
            for (int d = 0; d < D; ++d) {
                sj = fma(qv[d], ks[j][d], sj);
                pj = fma(dov[d], vs[j][d], pj);
            }
            const float ds = exp2(sj - L2) * (pj - Di);
            for (int d = 0; d < D; ++d) acc[d] = fma(ds, ks[j][d], acc[d]);
        }
    }
    if (t < end)
        for (int d = 0; d < D; ++d) dq[dq_off + (size_t)t * dq_rs + h * D + d] = acc[d] * scale;
}

kernel void attn_bwd_dkv_wi(global const float* q, int q_off, int q_rs,
                            global const float* k, int k_off, int k_rs,
                            global const float* v, int v_off, int v_rs,
                            global const float* dout, int do_off, int do_rs,
                            global const float* lse, global const float* dd,
                            global const int* cu, global float* dk, int dk_off, int dk_rs,
                            global float* dv, int dv_off, int dv_rs, int H, float scale) {
    local float qs[TK][D + 1], os[TK][D + 1], ls[TK], ds_[TK];
    const int lid = get_local_id(0), seg = get_global_id(1), h = get_global_id(2);
    const int beg = cu[seg], end = cu[seg + 1];
    const int g0 = beg + get_group_id(0) * WG;
    if (g0 >= end) return;
    const int t = g0 + lid;
    const int tr = min(t, end - 1);
    const float c = scale * LOG2E;
    float kv[D], vv[D], dka[D], dva[D];
    for (int d = 0; d < D; ++d) {
        kv[d] = k[k_off + (size_t)tr * k_rs + h * D + d] * c;
        vv[d] = v[v_off + (size_t)tr * v_rs + h * D + d];
        dka[d] = dva[d] = 0.0f;
    }
    for (int i0 = beg; i0 < end; i0 += TK) {
        const int n = min(TK, end - i0);
        barrier(CLK_LOCAL_MEM_FENCE);
        for (int x = lid; x < n * D; x += WG) {
            const int r = x / D, d = x % D;
            qs[r][d] = q[q_off + (size_t)(i0 + r) * q_rs + h * D + d];
            os[r][d] = dout[do_off + (size_t)(i0 + r) * do_rs + h * D + d];
        }
        for (int x = lid; x < n; x += WG) {
            ls[x] = lse[(size_t)(i0 + x) * H + h] * LOG2E;
            ds_[x] = dd[(size_t)(i0 + x) * H + h];
        }
        barrier(CLK_LOCAL_MEM_FENCE);
        for (int i = 0; i < n; ++i) {
            float si = 0.0f, pi = 0.0f;
            for (int d = 0; d < D; ++d) {
                si = fma(kv[d], qs[i][d], si);
                pi = fma(vv[d], os[i][d], pi);
            }
            const float p = exp2(si - ls[i]);
            const float dsi = p * (pi - ds_[i]);
            for (int d = 0; d < D; ++d) {
                dva[d] = fma(p, os[i][d], dva[d]);
                dka[d] = fma(dsi, qs[i][d], dka[d]);
            }
        }
    }
    if (t < end) {
        for (int d = 0; d < D; ++d) {
            dk[dk_off + (size_t)t * dk_rs + h * D + d] = dka[d] * scale;
            dv[dv_off + (size_t)t * dv_rs + h * D + d] = dva[d];
        }
    }
}
