// Variable-length multi-head attention, forward and backward (flash-attn varlen semantics:
// segments given by int32 offsets cu[S+1], no mask, softmax(scale * q k^T) v per segment/head).
// Row t, head h, dim d of q/k/v/o/dO/dq/dk/dv is X[X_off + t*X_rs + h*HEAD_DIM + d], so q, k,
// v can be column blocks of a packed (T, 3*H*D) qkv tensor. lse (T, H): natural-log logsumexp
// of the scaled scores; dd (T, H): rowsum(dO * O). Scores are computed in the log2 domain.
// *_cpu kernels: VW queries (or keys) are the lanes of float16 vectors, keys walked in chunks
// of KC rows and blocks of KB, no barriers, no local memory (one work-item per group of
// NQB*VW queries). *_gpu kernels: one work-item per query (or key), K/V tiles in local memory.
// The backward has no atomics: dQ by a pass over key blocks, dK/dV by a pass over query blocks,
// or (attention_bwd_fused_cpu, large head dims on CPUs) dQ/dK/dV in one pass over key groups
// with per-group dQ partials summed by attention_bwd_dq_sum (5 matmul units instead of 7).
// Any head dim: one program per HEAD_DIM; the host passes every tunable below as -D options
// (host/ops/attention.cpp, attn_params), so the defaults here only serve standalone builds.

#ifndef HEAD_DIM
#error "attention.cl needs -DHEAD_DIM (any head dim >= 1; one program per head dim)"
#endif
#define D HEAD_DIM
#define D4 ((D + 3) / 4)  // gpu: float4 columns of a tile row (zero-padded past D)
#define ATT_LOG2E 1.4426950408889634f
#define ATT_LN2 0.69314718055994531f

// ---- tunables (host -D overrides) ----
#ifndef VW
#define VW 16  // lanes per vector (queries or keys per block)
#endif
#ifndef KB
#define KB 16  // keys (queries) per inner block
#endif
#ifndef KS
#define KS 4  // keys per register sub-block of the score loop
#endif
#ifndef DS
#define DS 4  // head dims per register sub-block of the accumulate loop
#endif
#ifndef QV
#define QV 1  // lane blocks sharing each broadcast row element (1, or 2 on 32-register ISAs)
#endif
#ifndef KS2
#define KS2 8  // keys per register sub-block of the paired (QV 2) score loop
#endif
#ifndef DS2
#define DS2 8  // head dims per register sub-block of the paired accumulate loop
#endif
#ifndef NQB
#define NQB 8  // query blocks per work-item (fwd, dq)
#endif
#ifndef NKB
#define NKB 4  // key blocks per work-item (dk/dv)
#endif
#ifndef KC
#define KC 32  // rows per chunk shared by a work-item's blocks
#endif
#ifndef WG
#define WG 64  // gpu: work-group size (queries per group)
#endif
#ifndef TK
#define TK 32  // gpu: rows per local-memory tile
#endif

#if (KB % KS) != 0 || (KC % KB) != 0
#error "attention.cl: KS must divide KB, KB must divide KC"
#endif
#if (KB % KS2) != 0 || (QV != 1 && QV != 2)
#error "attention.cl: KS2 must divide KB, QV must be 1 or 2"
#endif
#define DFULL (D - D % DS)  // head dims covered by full DS sub-blocks; the rest one at a time
#define DFULL2 (D - D % DS2)

#if VW == 16
typedef float16 vf;
#define VLOAD vload16
#define VSTORE vstore16
#elif VW == 8
typedef float8 vf;
#define VLOAD vload8
#define VSTORE vstore8
#else
#error "VW must be 8 or 16"
#endif

// ================================================================ CPU building blocks
// x: private vectors over lanes (one per head dim); y: KB rows in global memory, row stride ys.

// s[j] = sum_d x[d] * y[j*ys + d] for j < KB
inline void att_dot_full(const vf* x, global const float* y, int ys, vf* s) {
    for (int j0 = 0; j0 < KB; j0 += KS) {
        vf a[KS];
#pragma unroll
        for (int j = 0; j < KS; ++j) a[j] = (vf)(0.0f);
#pragma unroll 4
        for (int d = 0; d < D; ++d) {
            const vf xd = x[d];
#pragma unroll
            for (int j = 0; j < KS; ++j) a[j] = fma(xd, (vf)(y[(j0 + j) * ys + d]), a[j]);
        }
#pragma unroll
        for (int j = 0; j < KS; ++j) s[j0 + j] = a[j];
    }
}

// the same for j < n < KB
inline void att_dot_tail(const vf* x, global const float* y, int ys, vf* s, int n) {
    for (int j = 0; j < n; ++j) {
        vf a = (vf)(0.0f);
        for (int d = 0; d < D; ++d) a = fma(x[d], (vf)(y[j * ys + d]), a);
        s[j] = a;
    }
}

// acc[d] += sum_j p[j] * y[j*ys + d] for j < KB
inline void att_acc_full(vf* acc, const vf* p, global const float* y, int ys) {
    for (int d0 = 0; d0 < DFULL; d0 += DS) {
        vf a[DS];
#pragma unroll
        for (int i = 0; i < DS; ++i) a[i] = acc[d0 + i];
#pragma unroll 4
        for (int j = 0; j < KB; ++j) {
            const vf pj = p[j];
#pragma unroll
            for (int i = 0; i < DS; ++i) a[i] = fma(pj, (vf)(y[j * ys + d0 + i]), a[i]);
        }
#pragma unroll
        for (int i = 0; i < DS; ++i) acc[d0 + i] = a[i];
    }
#if DFULL < D
    for (int d = DFULL; d < D; ++d) {
        vf a = acc[d];
#pragma unroll 4
        for (int j = 0; j < KB; ++j) a = fma(p[j], (vf)(y[j * ys + d]), a);
        acc[d] = a;
    }
#endif
}

// Two lane blocks at once (QV 2): every broadcast element of y feeds two FMAs, so a score or
// accumulate step loads (2 + KS2) or (2 + DS2) values per 2*KS2 or 2*DS2 FMAs instead of
// (1 + KS) per KS. Needs 2 * KS2 + 3 vector registers (AVX-512: 19 of 32).
// s0[j] = x0 . y_j, s1[j] = x1 . y_j for j < KB
inline void att_dot_full2(const vf* x0, const vf* x1, global const float* y, int ys, vf* s0,
                          vf* s1) {
    for (int j0 = 0; j0 < KB; j0 += KS2) {
        vf a0[KS2], a1[KS2];
#pragma unroll
        for (int j = 0; j < KS2; ++j) a0[j] = a1[j] = (vf)(0.0f);
#pragma unroll 2
        for (int d = 0; d < D; ++d) {
            const vf xd0 = x0[d], xd1 = x1[d];
#pragma unroll
            for (int j = 0; j < KS2; ++j) {
                const vf yb = (vf)(y[(j0 + j) * ys + d]);
                a0[j] = fma(xd0, yb, a0[j]);
                a1[j] = fma(xd1, yb, a1[j]);
            }
        }
#pragma unroll
        for (int j = 0; j < KS2; ++j) {
            s0[j0 + j] = a0[j];
            s1[j0 + j] = a1[j];
        }
    }
}

// acc0[d] += sum_j p0[j] y_j[d], acc1[d] += sum_j p1[j] y_j[d] for j < KB
inline void att_acc_full2(vf* acc0, vf* acc1, const vf* p0, const vf* p1, global const float* y,
                          int ys) {
    for (int d0 = 0; d0 < DFULL2; d0 += DS2) {
        vf a0[DS2], a1[DS2];
#pragma unroll
        for (int i = 0; i < DS2; ++i) {
            a0[i] = acc0[d0 + i];
            a1[i] = acc1[d0 + i];
        }
#pragma unroll 2
        for (int j = 0; j < KB; ++j) {
            const vf pj0 = p0[j], pj1 = p1[j];
#pragma unroll
            for (int i = 0; i < DS2; ++i) {
                const vf yb = (vf)(y[j * ys + d0 + i]);
                a0[i] = fma(pj0, yb, a0[i]);
                a1[i] = fma(pj1, yb, a1[i]);
            }
        }
#pragma unroll
        for (int i = 0; i < DS2; ++i) {
            acc0[d0 + i] = a0[i];
            acc1[d0 + i] = a1[i];
        }
    }
#if DFULL2 < D
    for (int d = DFULL2; d < D; ++d) {
        vf a0 = acc0[d], a1 = acc1[d];
#pragma unroll 4
        for (int j = 0; j < KB; ++j) {
            const vf yb = (vf)(y[j * ys + d]);
            a0 = fma(p0[j], yb, a0);
            a1 = fma(p1[j], yb, a1);
        }
        acc0[d] = a0;
        acc1[d] = a1;
    }
#endif
}

inline void att_acc_tail(vf* acc, const vf* p, global const float* y, int ys, int n) {
    for (int j = 0; j < n; ++j)
        for (int d = 0; d < D; ++d) acc[d] = fma(p[j], (vf)(y[j * ys + d]), acc[d]);
}

// Rows r0 .. r0+VW-1 of a (rows, D) view, times c, transposed into lanes; lanes past n repeat
// row r0+n-1 (their results are never stored).
inline void att_load_lanes(global const float* base, int rs, int r0, int n, float c, vf* x) {
    float tmp[VW];
    for (int d = 0; d < D; ++d) {
        for (int l = 0; l < VW; ++l) tmp[l] = base[(size_t)(r0 + min(l, n - 1)) * rs + d] * c;
        x[d] = VLOAD(0, tmp);
    }
}

// base row r0+l, dim d  =  x[d][l] * c (+ beta * old when beta != 0), for lanes l < n.
inline void att_store_lanes(global float* base, int rs, int r0, int n, vf c, const vf* x,
                            float beta) {
    float tmp[VW];
    for (int d = 0; d < D; ++d) {
        VSTORE(x[d] * c, 0, tmp);
        for (int l = 0; l < n; ++l) {
            global float* p = base + (size_t)(r0 + l) * rs + d;
            *p = beta != 0.0f ? fma(beta, *p, tmp[l]) : tmp[l];
        }
    }
}

// One online-softmax step over n log2-domain scores s, turned into probabilities in place.
// The running max m only moves up; acc and l are rescaled only when some lane's max grew.
inline void att_softmax_step(vf* s, int n, vf* m, vf* l, vf* acc) {
    vf mx = *m;
    for (int j = 0; j < n; ++j) mx = fmax(mx, s[j]);
    if (any(isgreater(mx, *m))) {
        const vf alpha = exp2(*m - mx);
        *l *= alpha;
        for (int d = 0; d < D; ++d) acc[d] *= alpha;
        *m = mx;
    }
    vf sum = (vf)(0.0f);
    for (int j = 0; j < n; ++j) {
        s[j] = exp2(s[j] - mx);
        sum += s[j];
    }
    *l += sum;
}

// ================================================================ CPU kernels

// Grid (ceil(max_seqlen / (NQB*VW)), S, H), local (1, 1, 1).
kernel void attention_fwd_cpu(global const float* q, int q_off, int q_rs,
                              global const float* k, int k_off, int k_rs,
                              global const float* v, int v_off, int v_rs,
                              global const int* cu, global float* o, int o_off, int o_rs,
                              global float* lse, int lse_off, int H, float scale) {
    const int blk = get_global_id(0), seg = get_global_id(1), h = get_global_id(2);
    const int beg = cu[seg], end = cu[seg + 1];
    const int q0 = beg + blk * VW * NQB;
    if (q0 >= end) return;
    const int nb = min(NQB, (end - q0 + VW - 1) / VW);
    vf qv[NQB][D], acc[NQB][D], m[NQB], l[NQB], s[KB];
    for (int b = 0; b < nb; ++b) {
        att_load_lanes(q + q_off + h * D, q_rs, q0 + b * VW, min(VW, end - q0 - b * VW),
                       scale * ATT_LOG2E, qv[b]);
        for (int d = 0; d < D; ++d) acc[b][d] = (vf)(0.0f);
        m[b] = (vf)(-INFINITY);
        l[b] = (vf)(0.0f);
    }
    global const float* kb = k + k_off + h * D;
    global const float* vb = v + v_off + h * D;
    for (int c0 = beg; c0 < end; c0 += KC) {
        const int c1 = min(c0 + KC, end);
        int b = 0;
#if QV == 2
        for (; b + 1 < nb; b += 2) {  // pairs of query blocks over the full key blocks
            vf s1[KB];
            for (int j = c0; j + KB <= c1; j += KB) {
                att_dot_full2(qv[b], qv[b + 1], kb + (size_t)j * k_rs, k_rs, s, s1);
                att_softmax_step(s, KB, &m[b], &l[b], acc[b]);
                att_softmax_step(s1, KB, &m[b + 1], &l[b + 1], acc[b + 1]);
                att_acc_full2(acc[b], acc[b + 1], s, s1, vb + (size_t)j * v_rs, v_rs);
            }
            const int j = c1 - (c1 - c0) % KB;
            if (j < c1) {
                const int n = c1 - j;
                for (int i = b; i < b + 2; ++i) {
                    att_dot_tail(qv[i], kb + (size_t)j * k_rs, k_rs, s, n);
                    att_softmax_step(s, n, &m[i], &l[i], acc[i]);
                    att_acc_tail(acc[i], s, vb + (size_t)j * v_rs, v_rs, n);
                }
            }
        }
#endif
        for (; b < nb; ++b) {
            int j = c0;
            for (; j + KB <= c1; j += KB) {
                att_dot_full(qv[b], kb + (size_t)j * k_rs, k_rs, s);
                att_softmax_step(s, KB, &m[b], &l[b], acc[b]);
                att_acc_full(acc[b], s, vb + (size_t)j * v_rs, v_rs);
            }
            if (j < c1) {
                const int n = c1 - j;
                att_dot_tail(qv[b], kb + (size_t)j * k_rs, k_rs, s, n);
                att_softmax_step(s, n, &m[b], &l[b], acc[b]);
                att_acc_tail(acc[b], s, vb + (size_t)j * v_rs, v_rs, n);
            }
        }
    }
    for (int b = 0; b < nb; ++b) {
        const int r0 = q0 + b * VW, nq = min(VW, end - r0);
        att_store_lanes(o + o_off + h * D, o_rs, r0, nq, 1.0f / l[b], acc[b], 0.0f);
        float tmp[VW];
        VSTORE((m[b] + log2(l[b])) * ATT_LN2, 0, tmp);
        for (int i = 0; i < nq; ++i) lse[lse_off + (size_t)(r0 + i) * H + h] = tmp[i];
    }
}

// dd[t, h] = sum_d dO[t, h, d] * O[t, h, d]; grid (T, H). Any device.
kernel void attention_bwd_dot(global const float* dout, int do_off, int do_rs,
                              global const float* o, int o_off, int o_rs, int T, int H,
                              global float* dd) {
    const int t = get_global_id(0), h = get_global_id(1);
    if (t >= T || h >= H) return;
    global const float* a = dout + do_off + (size_t)t * do_rs + h * D;
    global const float* b = o + o_off + (size_t)t * o_rs + h * D;
    float sum = 0.0f;
    for (int d = 0; d < D; ++d) sum = fma(a[d], b[d], sum);
    dd[(size_t)t * H + h] = sum;
}

// dQ: queries as lanes, pass over key chunks. Grid as attention_fwd_cpu.
kernel void attention_bwd_dq_cpu(global const float* q, int q_off, int q_rs,
                                 global const float* k, int k_off, int k_rs,
                                 global const float* v, int v_off, int v_rs,
                                 global const float* dout, int do_off, int do_rs,
                                 global const float* lse, int lse_off, global const float* dd,
                                 global const int* cu, global float* dq, int dq_off, int dq_rs,
                                 int H, float scale, float beta) {
    const int blk = get_global_id(0), seg = get_global_id(1), h = get_global_id(2);
    const int beg = cu[seg], end = cu[seg + 1];
    const int q0 = beg + blk * VW * NQB;
    if (q0 >= end) return;
    const int nb = min(NQB, (end - q0 + VW - 1) / VW);
    vf qv[NQB][D], dov[NQB][D], acc[NQB][D], L2[NQB], Dv[NQB], s[KB], dp[KB];
    for (int b = 0; b < nb; ++b) {
        const int r0 = q0 + b * VW, nq = min(VW, end - r0);
        att_load_lanes(q + q_off + h * D, q_rs, r0, nq, scale * ATT_LOG2E, qv[b]);
        att_load_lanes(dout + do_off + h * D, do_rs, r0, nq, 1.0f, dov[b]);
        for (int d = 0; d < D; ++d) acc[b][d] = (vf)(0.0f);
        float tl[VW], td[VW];
        for (int i = 0; i < VW; ++i) {
            const size_t r = (size_t)(r0 + min(i, nq - 1)) * H + h;
            tl[i] = lse[lse_off + r] * ATT_LOG2E;
            td[i] = dd[r];
        }
        L2[b] = VLOAD(0, tl);
        Dv[b] = VLOAD(0, td);
    }
    global const float* kb = k + k_off + h * D;
    global const float* vb = v + v_off + h * D;
    for (int c0 = beg; c0 < end; c0 += KC) {
        const int c1 = min(c0 + KC, end);
        int b = 0;
#if QV == 2
        for (; b + 1 < nb; b += 2) {  // pairs of query blocks over the full key blocks
            vf s1[KB], dp1[KB];
            for (int j = c0; j + KB <= c1; j += KB) {
                att_dot_full2(qv[b], qv[b + 1], kb + (size_t)j * k_rs, k_rs, s, s1);
                att_dot_full2(dov[b], dov[b + 1], vb + (size_t)j * v_rs, v_rs, dp, dp1);
                for (int i = 0; i < KB; ++i) {
                    s[i] = exp2(s[i] - L2[b]) * (dp[i] - Dv[b]);
                    s1[i] = exp2(s1[i] - L2[b + 1]) * (dp1[i] - Dv[b + 1]);
                }
                att_acc_full2(acc[b], acc[b + 1], s, s1, kb + (size_t)j * k_rs, k_rs);
            }
            const int j = c1 - (c1 - c0) % KB;
            if (j < c1) {
                const int n = c1 - j;
                for (int q2 = b; q2 < b + 2; ++q2) {
                    att_dot_tail(qv[q2], kb + (size_t)j * k_rs, k_rs, s, n);
                    att_dot_tail(dov[q2], vb + (size_t)j * v_rs, v_rs, dp, n);
                    for (int i = 0; i < n; ++i) s[i] = exp2(s[i] - L2[q2]) * (dp[i] - Dv[q2]);
                    att_acc_tail(acc[q2], s, kb + (size_t)j * k_rs, k_rs, n);
                }
            }
        }
#endif
        for (; b < nb; ++b) {
            int j = c0;
            for (; j + KB <= c1; j += KB) {
                att_dot_full(qv[b], kb + (size_t)j * k_rs, k_rs, s);
                att_dot_full(dov[b], vb + (size_t)j * v_rs, v_rs, dp);
                for (int i = 0; i < KB; ++i) s[i] = exp2(s[i] - L2[b]) * (dp[i] - Dv[b]);
                att_acc_full(acc[b], s, kb + (size_t)j * k_rs, k_rs);
            }
            if (j < c1) {
                const int n = c1 - j;
                att_dot_tail(qv[b], kb + (size_t)j * k_rs, k_rs, s, n);
                att_dot_tail(dov[b], vb + (size_t)j * v_rs, v_rs, dp, n);
                for (int i = 0; i < n; ++i) s[i] = exp2(s[i] - L2[b]) * (dp[i] - Dv[b]);
                att_acc_tail(acc[b], s, kb + (size_t)j * k_rs, k_rs, n);
            }
        }
    }
    for (int b = 0; b < nb; ++b) {
        const int r0 = q0 + b * VW;
        att_store_lanes(dq + dq_off + h * D, dq_rs, r0, min(VW, end - r0), (vf)(scale), acc[b],
                        beta);
    }
}

// dK, dV: keys as lanes, pass over query chunks. Grid (ceil(max_seqlen/(NKB*VW)), S, H).
kernel void attention_bwd_dkv_cpu(global const float* q, int q_off, int q_rs,
                                  global const float* k, int k_off, int k_rs,
                                  global const float* v, int v_off, int v_rs,
                                  global const float* dout, int do_off, int do_rs,
                                  global const float* lse, int lse_off, global const float* dd,
                                  global const int* cu, global float* dk, int dk_off, int dk_rs,
                                  global float* dv, int dv_off, int dv_rs, int H, float scale,
                                  float beta) {
    const int blk = get_global_id(0), seg = get_global_id(1), h = get_global_id(2);
    const int beg = cu[seg], end = cu[seg + 1];
    const int k0 = beg + blk * VW * NKB;
    if (k0 >= end) return;
    const int nb = min(NKB, (end - k0 + VW - 1) / VW);
    vf kv[NKB][D], vv[NKB][D], dka[NKB][D], dva[NKB][D], s[KB], dp[KB];
    for (int b = 0; b < nb; ++b) {
        const int r0 = k0 + b * VW, nk = min(VW, end - r0);
        att_load_lanes(k + k_off + h * D, k_rs, r0, nk, scale * ATT_LOG2E, kv[b]);
        att_load_lanes(v + v_off + h * D, v_rs, r0, nk, 1.0f, vv[b]);
        for (int d = 0; d < D; ++d) dka[b][d] = dva[b][d] = (vf)(0.0f);
    }
    global const float* qb = q + q_off + h * D;
    global const float* ob = dout + do_off + h * D;
    float l2[KB], di[KB];
    for (int c0 = beg; c0 < end; c0 += KC) {
        const int c1 = min(c0 + KC, end);
        int b = 0;
#if QV == 2
        for (; b + 1 < nb; b += 2) {  // pairs of key blocks over the full query blocks
            vf s1[KB], dp1[KB];
            for (int i = c0; i < c1; i += KB) {
                const int n = min(KB, c1 - i);
                for (int r = 0; r < n; ++r) {
                    const size_t x = (size_t)(i + r) * H + h;
                    l2[r] = lse[lse_off + x] * ATT_LOG2E;
                    di[r] = dd[x];
                }
                if (n < KB) {
                    for (int k2 = b; k2 < b + 2; ++k2) {
                        att_dot_tail(kv[k2], qb + (size_t)i * q_rs, q_rs, s, n);
                        att_dot_tail(vv[k2], ob + (size_t)i * do_rs, do_rs, dp, n);
                        for (int r = 0; r < n; ++r) {
                            s[r] = exp2(s[r] - l2[r]);
                            dp[r] = s[r] * (dp[r] - di[r]);
                        }
                        att_acc_tail(dva[k2], s, ob + (size_t)i * do_rs, do_rs, n);
                        att_acc_tail(dka[k2], dp, qb + (size_t)i * q_rs, q_rs, n);
                    }
                    continue;
                }
                att_dot_full2(kv[b], kv[b + 1], qb + (size_t)i * q_rs, q_rs, s, s1);
                att_dot_full2(vv[b], vv[b + 1], ob + (size_t)i * do_rs, do_rs, dp, dp1);
                for (int r = 0; r < KB; ++r) {
                    s[r] = exp2(s[r] - l2[r]);
                    dp[r] = s[r] * (dp[r] - di[r]);
                    s1[r] = exp2(s1[r] - l2[r]);
                    dp1[r] = s1[r] * (dp1[r] - di[r]);
                }
                att_acc_full2(dva[b], dva[b + 1], s, s1, ob + (size_t)i * do_rs, do_rs);
                att_acc_full2(dka[b], dka[b + 1], dp, dp1, qb + (size_t)i * q_rs, q_rs);
            }
        }
#endif
        for (; b < nb; ++b) {
            for (int i = c0; i < c1; i += KB) {
                const int n = min(KB, c1 - i);
                for (int r = 0; r < n; ++r) {
                    const size_t x = (size_t)(i + r) * H + h;
                    l2[r] = lse[lse_off + x] * ATT_LOG2E;
                    di[r] = dd[x];
                }
                if (n == KB) {
                    att_dot_full(kv[b], qb + (size_t)i * q_rs, q_rs, s);
                    att_dot_full(vv[b], ob + (size_t)i * do_rs, do_rs, dp);
                    for (int r = 0; r < KB; ++r) {
                        s[r] = exp2(s[r] - l2[r]);
                        dp[r] = s[r] * (dp[r] - di[r]);
                    }
                    att_acc_full(dva[b], s, ob + (size_t)i * do_rs, do_rs);
                    att_acc_full(dka[b], dp, qb + (size_t)i * q_rs, q_rs);
                } else {
                    att_dot_tail(kv[b], qb + (size_t)i * q_rs, q_rs, s, n);
                    att_dot_tail(vv[b], ob + (size_t)i * do_rs, do_rs, dp, n);
                    for (int r = 0; r < n; ++r) {
                        s[r] = exp2(s[r] - l2[r]);
                        dp[r] = s[r] * (dp[r] - di[r]);
                    }
                    att_acc_tail(dva[b], s, ob + (size_t)i * do_rs, do_rs, n);
                    att_acc_tail(dka[b], dp, qb + (size_t)i * q_rs, q_rs, n);
                }
            }
        }
    }
    for (int b = 0; b < nb; ++b) {
        const int r0 = k0 + b * VW, nk = min(VW, end - r0);
        att_store_lanes(dk + dk_off + h * D, dk_rs, r0, nk, (vf)(scale), dka[b], beta);
        att_store_lanes(dv + dv_off + h * D, dv_rs, r0, nk, (vf)(1.0f), dva[b], beta);
    }
}

// ================================================================ CPU fused backward
// One pass for dQ, dK and dV: keys as lanes (as attention_bwd_dkv_cpu), each score block's
// dS = P * (dP - D) transposed into query lanes and multiplied into a dQ partial. Work-item
// (g, seg, h) takes the key group g of G: key blocks of NKF*VW keys [g*per, min(nkb, g*per +
// per)), nkb = ceil(len / (NKF*VW)), per = ceil(nkb / G). Its dQ partial (unscaled) goes to
// dqp[((g*H + h)*D + d)*T + t] (row d of a (D, T) slice, queries contiguous) for every query
// t of the segment (zeros when the group has no keys); attention_bwd_dq_sum adds the G
// partials into dq. dK, dV are complete per work-item and stored directly.
#ifndef NKF
#define NKF 2  // key blocks per fused pass over the queries
#endif

#if KB == VW
// y[j] lane r = x[r] lane j (r < KB query rows, j < VW key lanes): dS^T for the dQ product.
inline void att_transpose(const vf* x, vf* y) {
    float t[KB][VW];
#pragma unroll
    for (int r = 0; r < KB; ++r) VSTORE(x[r], 0, t[r]);
#pragma unroll
    for (int j = 0; j < VW; ++j) {
        float c[KB];
#pragma unroll
        for (int r = 0; r < KB; ++r) c[r] = t[r][j];
        y[j] = VLOAD(0, c);
    }
}

// Grid (G, S, H), local (1, 1, 1).
kernel void attention_bwd_fused_cpu(global const float* q, int q_off, int q_rs,
                                    global const float* k, int k_off, int k_rs,
                                    global const float* v, int v_off, int v_rs,
                                    global const float* dout, int do_off, int do_rs,
                                    global const float* lse, int lse_off,
                                    global const float* dd, global const int* cu,
                                    global float* dk, int dk_off, int dk_rs, global float* dv,
                                    int dv_off, int dv_rs, global float* dqp, int T, int H,
                                    int G, float scale, float beta) {
    const int g = get_global_id(0), seg = get_global_id(1), h = get_global_id(2);
    const int beg = cu[seg], end = cu[seg + 1], len = end - beg;
    if (len <= 0) return;
    const int nkb = (len + NKF * VW - 1) / (NKF * VW), per = (nkb + G - 1) / G;
    const int kb0 = g * per, kb1 = min(nkb, kb0 + per);
    global float* dqg = dqp + (size_t)(g * H + h) * D * T;
    if (kb0 >= kb1) {  // no keys in this group: its partial is zero
        for (int d = 0; d < D; ++d)
            for (int t = beg; t < end; ++t) dqg[(size_t)d * T + t] = 0.0f;
        return;
    }
    global const float* qb = q + q_off + h * D;
    global const float* kb = k + k_off + h * D;
    global const float* ob = dout + do_off + h * D;
    vf kv[NKF][D], vv[NKF][D], dka[NKF][D], dva[NKF][D], dqv[D], s[KB], dp[KB], dpt[VW];
    float l2[KB], di[KB];
    for (int kbi = kb0; kbi < kb1; ++kbi) {
        const int k0 = beg + kbi * NKF * VW;
        const int nb = min(NKF, (end - k0 + VW - 1) / VW);
        for (int b = 0; b < nb; ++b) {
            const int r0 = k0 + b * VW, nk = min(VW, end - r0);
            att_load_lanes(kb, k_rs, r0, nk, scale * ATT_LOG2E, kv[b]);
            att_load_lanes(v + v_off + h * D, v_rs, r0, nk, 1.0f, vv[b]);
            for (int d = 0; d < D; ++d) dka[b][d] = dva[b][d] = (vf)(0.0f);
        }
        const bool first = kbi == kb0;
        for (int i0 = beg; i0 < end; i0 += KB) {
            const int n = min(KB, end - i0);
            for (int r = 0; r < n; ++r) {
                const size_t x = (size_t)(i0 + r) * H + h;
                l2[r] = lse[lse_off + x] * ATT_LOG2E;
                di[r] = dd[x];
            }
            for (int d = 0; d < D; ++d) dqv[d] = (vf)(0.0f);
            global const float* qi = qb + (size_t)i0 * q_rs;
            global const float* oi = ob + (size_t)i0 * do_rs;
            int b = 0;
#if QV == 2
            if (n == KB) {
                for (; b + 1 < nb; b += 2) {  // pairs of key blocks
                    vf s1[KB], dp1[KB];
                    att_dot_full2(kv[b], kv[b + 1], qi, q_rs, s, s1);
                    att_dot_full2(vv[b], vv[b + 1], oi, do_rs, dp, dp1);
                    for (int r = 0; r < KB; ++r) {
                        s[r] = exp2(s[r] - l2[r]);
                        dp[r] = s[r] * (dp[r] - di[r]);
                        s1[r] = exp2(s1[r] - l2[r]);
                        dp1[r] = s1[r] * (dp1[r] - di[r]);
                    }
                    att_acc_full2(dva[b], dva[b + 1], s, s1, oi, do_rs);
                    att_acc_full2(dka[b], dka[b + 1], dp, dp1, qi, q_rs);
                    for (int i = 0; i < 2; ++i) {
                        const int r0 = k0 + (b + i) * VW, nk = min(VW, end - r0);
                        att_transpose(i ? dp1 : dp, dpt);
                        if (nk == VW)
                            att_acc_full(dqv, dpt, kb + (size_t)r0 * k_rs, k_rs);
                        else
                            att_acc_tail(dqv, dpt, kb + (size_t)r0 * k_rs, k_rs, nk);
                    }
                }
            }
#endif
            for (; b < nb; ++b) {
                const int r0 = k0 + b * VW, nk = min(VW, end - r0);
                if (n == KB) {
                    att_dot_full(kv[b], qi, q_rs, s);
                    att_dot_full(vv[b], oi, do_rs, dp);
                    for (int r = 0; r < KB; ++r) {
                        s[r] = exp2(s[r] - l2[r]);
                        dp[r] = s[r] * (dp[r] - di[r]);
                    }
                    att_acc_full(dva[b], s, oi, do_rs);
                    att_acc_full(dka[b], dp, qi, q_rs);
                } else {
                    att_dot_tail(kv[b], qi, q_rs, s, n);
                    att_dot_tail(vv[b], oi, do_rs, dp, n);
                    for (int r = 0; r < n; ++r) {
                        s[r] = exp2(s[r] - l2[r]);
                        dp[r] = s[r] * (dp[r] - di[r]);
                    }
                    att_acc_tail(dva[b], s, oi, do_rs, n);
                    att_acc_tail(dka[b], dp, qi, q_rs, n);
                    for (int r = n; r < KB; ++r) dp[r] = (vf)(0.0f);
                }
                att_transpose(dp, dpt);
                if (nk == VW)
                    att_acc_full(dqv, dpt, kb + (size_t)r0 * k_rs, k_rs);
                else
                    att_acc_tail(dqv, dpt, kb + (size_t)r0 * k_rs, k_rs, nk);
            }
            if (n == KB) {
                for (int d = 0; d < D; ++d) {
                    global float* p = dqg + (size_t)d * T + i0;
                    VSTORE(first ? dqv[d] : dqv[d] + VLOAD(0, p), 0, p);
                }
            } else {
                float tmp[VW];
                for (int d = 0; d < D; ++d) {
                    VSTORE(dqv[d], 0, tmp);
                    global float* p = dqg + (size_t)d * T + i0;
                    for (int r = 0; r < n; ++r) p[r] = first ? tmp[r] : p[r] + tmp[r];
                }
            }
        }
        for (int b = 0; b < nb; ++b) {
            const int r0 = k0 + b * VW, nk = min(VW, end - r0);
            att_store_lanes(dk + dk_off + h * D, dk_rs, r0, nk, (vf)(scale), dka[b], beta);
            att_store_lanes(dv + dv_off + h * D, dv_rs, r0, nk, (vf)(1.0f), dva[b], beta);
        }
    }
}
#endif

// dq[t, c] = beta * dq[t, c] + scale * sum_g dqp[(g*H*D + c)*T + t], c = h*D + d; grid (T, H*D).
// Any device.
kernel void attention_bwd_dq_sum(global const float* dqp, int T, int W, int G,
                                 global float* dq, int dq_off, int dq_rs, float scale,
                                 float beta) {
    const int t = get_global_id(0), c = get_global_id(1);
    if (t >= T || c >= W) return;
    float sum = 0.0f;
    for (int g = 0; g < G; ++g) sum += dqp[((size_t)g * W + c) * T + t];
    global float* p = dq + dq_off + (size_t)t * dq_rs + c;
    *p = beta != 0.0f ? fma(beta, *p, sum * scale) : sum * scale;
}

// ================================================================ GPU kernels
// One work-item per query (fwd, dq) or key (dkv); work-group of WG rows of one segment and
// head; tiles of TK rows of the other side staged in local memory as float4 columns, zero past
// D (the host picks TK so that the tiles fit the local memory for large head dims).
// Grid (ceil(max_seqlen/WG)*WG, S, H), local (WG, 1, 1).

// Rows r0 .. r0+n-1 of two (rows, D) views into local float4 tiles. Every work-item later
// reads the same tile row (a broadcast), so the tiles need no padding against bank conflicts.
// Columns 4c .. 4c+3 of a row of D floats, zero past D (never reads past the row).
inline float4 att_load4(global const float* row, int c) {
#if (D % 4) == 0
    return vload4(c, row);
#else
    const int d = 4 * c;
    return (float4)(row[d], d + 1 < D ? row[d + 1] : 0.0f, d + 2 < D ? row[d + 2] : 0.0f,
                    d + 3 < D ? row[d + 3] : 0.0f);
#endif
}

inline void att_stage_tile(local float4 (*a)[D4], local float4 (*b)[D4],
                           global const float* x, int x_rs, global const float* y, int y_rs,
                           int r0, int n, int lid) {
    for (int i = lid; i < n * D4; i += WG) {
        const int r = i / D4, c = i % D4;
        a[r][c] = att_load4(x + (size_t)(r0 + r) * x_rs, c);
        b[r][c] = att_load4(y + (size_t)(r0 + r) * y_rs, c);
    }
}

// sum_d x[d] * t[d] for a private x and a local float4 tile row t
inline float att_dot_row(const float* x, local const float4* t) {
    float s = 0.0f;
#pragma unroll
    for (int c = 0; c < D4; ++c) {
        const float4 w = t[c];
        s = fma(x[4 * c], w.x, s);
        s = fma(x[4 * c + 1], w.y, s);
        s = fma(x[4 * c + 2], w.z, s);
        s = fma(x[4 * c + 3], w.w, s);
    }
    return s;
}

// acc[d] += p * t[d]
inline void att_axpy_row(float* acc, float p, local const float4* t) {
#pragma unroll
    for (int c = 0; c < D4; ++c) {
        const float4 w = t[c];
        acc[4 * c] = fma(p, w.x, acc[4 * c]);
        acc[4 * c + 1] = fma(p, w.y, acc[4 * c + 1]);
        acc[4 * c + 2] = fma(p, w.z, acc[4 * c + 2]);
        acc[4 * c + 3] = fma(p, w.w, acc[4 * c + 3]);
    }
}

kernel void attention_fwd_gpu(global const float* q, int q_off, int q_rs,
                              global const float* k, int k_off, int k_rs,
                              global const float* v, int v_off, int v_rs,
                              global const int* cu, global float* o, int o_off, int o_rs,
                              global float* lse, int lse_off, int H, float scale) {
    local float4 ks[TK][D4], vs[TK][D4];
    const int lid = get_local_id(0), seg = get_global_id(1), h = get_global_id(2);
    const int beg = cu[seg], end = cu[seg + 1];
    const int g0 = beg + (int)get_group_id(0) * WG;
    if (g0 >= end) return;  // uniform over the work-group
    const int t = g0 + lid, tr = min(t, end - 1);
    const float c = scale * ATT_LOG2E;
    float qv[4 * D4], acc[4 * D4];  // zero past D
    for (int d = 0; d < 4 * D4; ++d) {
        qv[d] = d < D ? q[q_off + (size_t)tr * q_rs + h * D + d] * c : 0.0f;
        acc[d] = 0.0f;
    }
    float m = -INFINITY, l = 0.0f;
    for (int j0 = beg; j0 < end; j0 += TK) {
        const int n = min(TK, end - j0);
        barrier(CLK_LOCAL_MEM_FENCE);
        att_stage_tile(ks, vs, k + k_off + h * D, k_rs, v + v_off + h * D, v_rs, j0, n, lid);
        barrier(CLK_LOCAL_MEM_FENCE);
        for (int j = 0; j < n; ++j) {
            const float sj = att_dot_row(qv, ks[j]);
            if (sj > m) {
                const float alpha = exp2(m - sj);
                l *= alpha;
                for (int d = 0; d < D; ++d) acc[d] *= alpha;
                m = sj;
            }
            const float p = exp2(sj - m);  // NaN scores propagate through p
            l += p;
            att_axpy_row(acc, p, vs[j]);
        }
    }
    if (t < end) {
        const float inv = 1.0f / l;
        for (int d = 0; d < D; ++d) o[o_off + (size_t)t * o_rs + h * D + d] = acc[d] * inv;
        lse[lse_off + (size_t)t * H + h] = (m + log2(l)) * ATT_LN2;
    }
}

kernel void attention_bwd_dq_gpu(global const float* q, int q_off, int q_rs,
                                 global const float* k, int k_off, int k_rs,
                                 global const float* v, int v_off, int v_rs,
                                 global const float* dout, int do_off, int do_rs,
                                 global const float* lse, int lse_off, global const float* dd,
                                 global const int* cu, global float* dq, int dq_off, int dq_rs,
                                 int H, float scale, float beta) {
    local float4 ks[TK][D4], vs[TK][D4];
    const int lid = get_local_id(0), seg = get_global_id(1), h = get_global_id(2);
    const int beg = cu[seg], end = cu[seg + 1];
    const int g0 = beg + (int)get_group_id(0) * WG;
    if (g0 >= end) return;
    const int t = g0 + lid, tr = min(t, end - 1);
    const float c = scale * ATT_LOG2E;
    float qv[4 * D4], dov[4 * D4], acc[4 * D4];  // zero past D
    for (int d = 0; d < 4 * D4; ++d) {
        qv[d] = d < D ? q[q_off + (size_t)tr * q_rs + h * D + d] * c : 0.0f;
        dov[d] = d < D ? dout[do_off + (size_t)tr * do_rs + h * D + d] : 0.0f;
        acc[d] = 0.0f;
    }
    const float L2 = lse[lse_off + (size_t)tr * H + h] * ATT_LOG2E;
    const float Di = dd[(size_t)tr * H + h];
    for (int j0 = beg; j0 < end; j0 += TK) {
        const int n = min(TK, end - j0);
        barrier(CLK_LOCAL_MEM_FENCE);
        att_stage_tile(ks, vs, k + k_off + h * D, k_rs, v + v_off + h * D, v_rs, j0, n, lid);
        barrier(CLK_LOCAL_MEM_FENCE);
        for (int j = 0; j < n; ++j) {
            const float sj = att_dot_row(qv, ks[j]), pj = att_dot_row(dov, vs[j]);
            const float ds = exp2(sj - L2) * (pj - Di);
            att_axpy_row(acc, ds, ks[j]);
        }
    }
    if (t < end) {
        for (int d = 0; d < D; ++d) {
            global float* p = dq + dq_off + (size_t)t * dq_rs + h * D + d;
            *p = beta != 0.0f ? fma(beta, *p, acc[d] * scale) : acc[d] * scale;
        }
    }
}

kernel void attention_bwd_dkv_gpu(global const float* q, int q_off, int q_rs,
                                  global const float* k, int k_off, int k_rs,
                                  global const float* v, int v_off, int v_rs,
                                  global const float* dout, int do_off, int do_rs,
                                  global const float* lse, int lse_off, global const float* dd,
                                  global const int* cu, global float* dk, int dk_off, int dk_rs,
                                  global float* dv, int dv_off, int dv_rs, int H, float scale,
                                  float beta) {
    local float4 qs[TK][D4], os[TK][D4];
    local float ls[TK], ds[TK];
    const int lid = get_local_id(0), seg = get_global_id(1), h = get_global_id(2);
    const int beg = cu[seg], end = cu[seg + 1];
    const int g0 = beg + (int)get_group_id(0) * WG;
    if (g0 >= end) return;
    const int t = g0 + lid, tr = min(t, end - 1);
    const float c = scale * ATT_LOG2E;
    float kv[4 * D4], vv[4 * D4], dka[4 * D4], dva[4 * D4];  // zero past D
    for (int d = 0; d < 4 * D4; ++d) {
        kv[d] = d < D ? k[k_off + (size_t)tr * k_rs + h * D + d] * c : 0.0f;
        vv[d] = d < D ? v[v_off + (size_t)tr * v_rs + h * D + d] : 0.0f;
        dka[d] = dva[d] = 0.0f;
    }
    for (int i0 = beg; i0 < end; i0 += TK) {
        const int n = min(TK, end - i0);
        barrier(CLK_LOCAL_MEM_FENCE);
        att_stage_tile(qs, os, q + q_off + h * D, q_rs, dout + do_off + h * D, do_rs, i0, n,
                       lid);
        for (int x = lid; x < n; x += WG) {
            ls[x] = lse[lse_off + (size_t)(i0 + x) * H + h] * ATT_LOG2E;
            ds[x] = dd[(size_t)(i0 + x) * H + h];
        }
        barrier(CLK_LOCAL_MEM_FENCE);
        for (int i = 0; i < n; ++i) {
            const float si = att_dot_row(kv, qs[i]), pi = att_dot_row(vv, os[i]);
            const float p = exp2(si - ls[i]);
            const float dsi = p * (pi - ds[i]);
            att_axpy_row(dva, p, os[i]);
            att_axpy_row(dka, dsi, qs[i]);
        }
    }
    if (t < end) {
        for (int d = 0; d < D; ++d) {
            global float* pk = dk + dk_off + (size_t)t * dk_rs + h * D + d;
            global float* pv = dv + dv_off + (size_t)t * dv_rs + h * D + d;
            *pk = beta != 0.0f ? fma(beta, *pk, dka[d] * scale) : dka[d] * scale;
            *pv = beta != 0.0f ? fma(beta, *pv, dva[d]) : dva[d];
        }
    }
}
