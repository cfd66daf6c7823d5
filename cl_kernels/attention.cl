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

#if VW == 16
typedef float16 vf;
typedef int16 vi;
#define VLOAD vload16
#define VSTORE vstore16
#define AS_VF as_float16
#define AS_VI as_int16
#elif VW == 8
typedef float8 vf;
typedef int8 vi;
#define VLOAD vload8
#define VSTORE vstore8
#define AS_VF as_float8
#define AS_VI as_int8
#else
#error "VW must be 8 or 16"
#endif

// ================================================================ CPU building blocks
// One code path for both pairings: every micro-kernel takes QV lane blocks (x0, x1; x1 unused
// when QV is 1) and n valid rows of KB (rows past n read row n-1 again; the callers zero their
// probabilities), always inlined so that QV is a constant in the hot loops.
#define ATT_INL inline __attribute__((always_inline))
#if QV == 2
#define KSQ KS2  // rows per register sub-block of the score loop
#define DSQ DS2  // head dims per register sub-block of the accumulate loop
#else
#define KSQ KS
#define DSQ DS
#endif
#define DFULLQ (D - D % DSQ)  // head dims in full DSQ sub-blocks; the rest one at a time
#define ATT_SHIFT_MIN 8.0f    // fwd: the running max moves only when a score exceeds it by 2^8

// 2^x for x <= ~8 (scores minus their running max or logsumexp, log2 domain): degree-5 fit of
// 2^f on [-1/2, 1/2] (relative error 1.6e-7), f = x - rint(x) by the 1.5 * 2^23 rounding
// trick (t = x + 1.5 * 2^23 holds rint(x) in its low mantissa bits), times 2^rint(x) built in
// the exponent bits, which an integer max clamps to 0 below 2^-126 (underflow to 0 as exp2
// does; integer ops leave the FP port to the FMAs). NaN propagates (NaN * 2^n, NaN * 0).
// 12 vector ops against ~28 in PoCL's exp2().
ATT_INL vf att_exp2(vf x) {
    const vf t = x + (vf)(12582912.0f);
    const vf f = x - (t - (vf)(12582912.0f));
    vf p = fma(f, (vf)(1.327646663e-3f), (vf)(9.675540961e-3f));
    p = fma(p, f, (vf)(5.550713465e-2f));
    p = fma(p, f, (vf)(2.402212024e-1f));
    p = fma(p, f, (vf)(6.931469440e-1f));
    p = fma(p, f, (vf)(1.000000119e+0f));
    // as_int(t) = 0x4B400000 + rint(x) for |x| < 2^22; smaller t (x < -2^22) gives < 0
    const vi e = max(AS_VI(t) - (vi)(0x4B400000 - 127), (vi)(0));
    return p * AS_VF(e << 23);
}

// s_q[j] += x_q . y_j for the QV lane blocks q and rows j < KB (row j at y + min(j, n-1)*ys):
// a KSQ-row x QV-block register tile, every broadcast row element shared by the QV blocks.
ATT_INL void att_dot(const vf* x0, const vf* x1, global const float* y, int ys, int n, vf* s0,
                     vf* s1) {
#pragma unroll
    for (int j0 = 0; j0 < KB; j0 += KSQ) {
        vf a0[KSQ], a1[KSQ];
        global const float* r[KSQ];
#pragma unroll
        for (int j = 0; j < KSQ; ++j) {
            a0[j] = s0[j0 + j];
            if (QV == 2) a1[j] = s1[j0 + j];
            r[j] = y + (size_t)min(j0 + j, n - 1) * ys;
        }
#pragma unroll 2
        for (int d = 0; d < D; ++d) {
            const vf xd0 = x0[d];
            const vf xd1 = QV == 2 ? x1[d] : xd0;
#pragma unroll
            for (int j = 0; j < KSQ; ++j) {
                const vf yb = (vf)(r[j][d]);
                a0[j] = fma(xd0, yb, a0[j]);
                if (QV == 2) a1[j] = fma(xd1, yb, a1[j]);
            }
        }
#pragma unroll
        for (int j = 0; j < KSQ; ++j) {
            s0[j0 + j] = a0[j];
            if (QV == 2) s1[j0 + j] = a1[j];
        }
    }
}

// acc_q[d] += sum_{j < KB} p_q[j] * y_j[d] (rows as in att_dot; p_q[j] = 0 for j >= n):
// a DSQ-dim x QV-block register tile over the KB rows.
ATT_INL void att_acc(vf* acc0, vf* acc1, const vf* p0, const vf* p1, global const float* y,
                     int ys, int n) {
    global const float* r[KB];
#pragma unroll
    for (int j = 0; j < KB; ++j) r[j] = y + (size_t)min(j, n - 1) * ys;
    for (int d0 = 0; d0 < DFULLQ; d0 += DSQ) {
        vf a0[DSQ], a1[DSQ];
#pragma unroll
        for (int i = 0; i < DSQ; ++i) {
            a0[i] = acc0[d0 + i];
            if (QV == 2) a1[i] = acc1[d0 + i];
        }
#pragma unroll 2
        for (int j = 0; j < KB; ++j) {
            const vf pj0 = p0[j];
            const vf pj1 = QV == 2 ? p1[j] : pj0;
#pragma unroll
            for (int i = 0; i < DSQ; ++i) {
                const vf yb = (vf)(r[j][d0 + i]);
                a0[i] = fma(pj0, yb, a0[i]);
                if (QV == 2) a1[i] = fma(pj1, yb, a1[i]);
            }
        }
#pragma unroll
        for (int i = 0; i < DSQ; ++i) {
            acc0[d0 + i] = a0[i];
            if (QV == 2) acc1[d0 + i] = a1[i];
        }
    }
#if DFULLQ < D
    for (int d = DFULLQ; d < D; ++d) {
        vf a0 = acc0[d], a1 = QV == 2 ? acc1[d] : a0;
#pragma unroll 4
        for (int j = 0; j < KB; ++j) {
            const vf yb = (vf)(r[j][d]);
            a0 = fma(p0[j], yb, a0);
            if (QV == 2) a1 = fma(p1[j], yb, a1);
        }
        acc0[d] = a0;
        if (QV == 2) acc1[d] = a1;
    }
#endif
}

// Rows r0 .. r0+VW-1 of a (rows, D) view, times c, transposed into lanes; lanes past n repeat
// row r0+n-1 (their results are never stored); n <= 0 gives zeros (a pad block).
inline void att_load_lanes(global const float* base, int rs, int r0, int n, float c, vf* x) {
    if (n <= 0) {
        for (int d = 0; d < D; ++d) x[d] = (vf)(0.0f);
        return;
    }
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

// One online-softmax step over the KB log2-domain scores s, given relative to the running
// reference m (the score loop starts from -m), turned into probabilities in place (0 past n).
// first: m is set to the block's max. Later blocks move m (and rescale acc, l) only when some
// lane's score exceeds it by more than 2^ATT_SHIFT_MIN, so probabilities stay below 2^8.
// Rows past n repeat row n-1, so they never raise the max.
ATT_INL void att_softmax(vf* s, int n, bool first, vf* m, vf* l, vf* acc) {
    vf mx = s[0];  // a compare and select: one vmaxps (fmax's NaN rule costs three ops)
#pragma unroll
    for (int j = 1; j < KB; ++j) mx = select(mx, s[j], s[j] > mx);
    if (first) {
        *m = mx;
#pragma unroll
        for (int j = 0; j < KB; ++j) s[j] -= mx;
    } else if (any(mx > (vf)(ATT_SHIFT_MIN))) {
        const vf dm = fmax(mx, (vf)(0.0f));  // lanes below their reference keep it
        const vf alpha = exp2(-dm);
        *l *= alpha;
        for (int d = 0; d < D; ++d) acc[d] *= alpha;
        *m += dm;
#pragma unroll
        for (int j = 0; j < KB; ++j) s[j] -= dm;
    }
    vf sum = (vf)(0.0f);
#pragma unroll
    for (int j = 0; j < KB; ++j) {
        const vf p = j < n ? att_exp2(s[j]) : (vf)(0.0f);
        s[j] = p;
        sum += p;
    }
    *l += sum;
}

// QV query blocks b, b+1 against keys j0 .. j0+n-1: scores, softmax, P V.
ATT_INL void att_fwd_block(vf (*qv)[D], vf (*acc)[D], vf* m, vf* l, int b,
                           global const float* kr, int k_rs, global const float* vr, int v_rs,
                           int n, bool first) {
    vf s[QV][KB];
    const int b1 = QV == 2 ? b + 1 : b;
#pragma unroll
    for (int q = 0; q < QV; ++q) {
        const vf init = first ? (vf)(0.0f) : -m[b + q];
#pragma unroll
        for (int j = 0; j < KB; ++j) s[q][j] = init;
    }
    att_dot(qv[b], qv[b1], kr, k_rs, n, s[0], s[QV - 1]);
#pragma unroll
    for (int q = 0; q < QV; ++q) att_softmax(s[q], n, first, &m[b + q], &l[b + q], acc[b + q]);
    att_acc(acc[b], acc[b1], s[0], s[QV - 1], vr, v_rs, n);
}

// ================================================================ CPU kernels
// Work-item arrays hold the NQB (NKB, NKF) blocks rounded up to whole groups of QV; a pad
// block (past the segment) is zero and never stored.
#define NQBP (QV * ((NQB + QV - 1) / QV))
#define NKBP (QV * ((NKB + QV - 1) / QV))
#define NKFP (QV * ((NKF + QV - 1) / QV))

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
    const int nbp = QV * ((nb + QV - 1) / QV);
    vf qv[NQBP][D], acc[NQBP][D], m[NQBP], l[NQBP];
    for (int b = 0; b < nbp; ++b) {
        att_load_lanes(q + q_off + h * D, q_rs, q0 + b * VW, min(VW, end - q0 - b * VW),
                       scale * ATT_LOG2E, qv[b]);
        for (int d = 0; d < D; ++d) acc[b][d] = (vf)(0.0f);
        m[b] = l[b] = (vf)(0.0f);
    }
    global const float* kb = k + k_off + h * D;
    global const float* vb = v + v_off + h * D;
    for (int c0 = beg; c0 < end; c0 += KC) {
        const int c1 = min(c0 + KC, end);
        for (int b = 0; b < nbp; b += QV) {
            for (int j = c0; j < c1; j += KB) {
                global const float* kr = kb + (size_t)j * k_rs;
                global const float* vr = vb + (size_t)j * v_rs;
                att_fwd_block(qv, acc, m, l, b, kr, k_rs, vr, v_rs, min(KB, c1 - j), j == beg);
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

// dQ for QV query blocks b, b+1 against keys j0 .. j0+n-1: the score loops start from -lse
// and -D_i, so P = exp2(s) and dS = P (dP - D_i) need no subtraction.
ATT_INL void att_dq_block(vf (*qv)[D], vf (*dov)[D], vf (*acc)[D], const vf* L2, const vf* Dv,
                          int b, global const float* kr, int k_rs, global const float* vr,
                          int v_rs, int n) {
    vf s[QV][KB], dp[QV][KB];
    const int b1 = QV == 2 ? b + 1 : b;
#pragma unroll
    for (int q = 0; q < QV; ++q) {
#pragma unroll
        for (int j = 0; j < KB; ++j) {
            s[q][j] = -L2[b + q];
            dp[q][j] = -Dv[b + q];
        }
    }
    att_dot(qv[b], qv[b1], kr, k_rs, n, s[0], s[QV - 1]);
    att_dot(dov[b], dov[b1], vr, v_rs, n, dp[0], dp[QV - 1]);
#pragma unroll
    for (int q = 0; q < QV; ++q) {
#pragma unroll
        for (int j = 0; j < KB; ++j) s[q][j] = j < n ? att_exp2(s[q][j]) * dp[q][j] : (vf)(0.0f);
    }
    att_acc(acc[b], acc[b1], s[0], s[QV - 1], kr, k_rs, n);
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
    const int nbp = QV * ((nb + QV - 1) / QV);
    vf qv[NQBP][D], dov[NQBP][D], acc[NQBP][D], L2[NQBP], Dv[NQBP];
    for (int b = 0; b < nbp; ++b) {
        const int r0 = q0 + b * VW, nq = min(VW, end - r0);
        att_load_lanes(q + q_off + h * D, q_rs, r0, nq, scale * ATT_LOG2E, qv[b]);
        att_load_lanes(dout + do_off + h * D, do_rs, r0, nq, 1.0f, dov[b]);
        for (int d = 0; d < D; ++d) acc[b][d] = (vf)(0.0f);
        float tl[VW], td[VW];
        for (int i = 0; i < VW; ++i) {
            const size_t r = (size_t)(r0 + min(i, nq - 1)) * H + h;
            tl[i] = nq > 0 ? lse[lse_off + r] * ATT_LOG2E : 0.0f;
            td[i] = nq > 0 ? dd[r] : 0.0f;
        }
        L2[b] = VLOAD(0, tl);
        Dv[b] = VLOAD(0, td);
    }
    global const float* kb = k + k_off + h * D;
    global const float* vb = v + v_off + h * D;
    for (int c0 = beg; c0 < end; c0 += KC) {
        const int c1 = min(c0 + KC, end);
        for (int b = 0; b < nbp; b += QV) {
            for (int j = c0; j < c1; j += KB) {
                global const float* kr = kb + (size_t)j * k_rs;
                global const float* vr = vb + (size_t)j * v_rs;
                att_dq_block(qv, dov, acc, L2, Dv, b, kr, k_rs, vr, v_rs, min(KB, c1 - j));
            }
        }
    }
    for (int b = 0; b < nb; ++b) {
        const int r0 = q0 + b * VW;
        att_store_lanes(dq + dq_off + h * D, dq_rs, r0, min(VW, end - r0), (vf)(scale), acc[b],
                        beta);
    }
}

// dK, dV for QV key blocks b, b+1 against the n query rows at qr / orow (l2, di: their
// log2-domain lse and D_i): P^T = exp2(s), dS^T = P^T (dP^T - D_i), zero for rows past n;
// dV += P^T dO, dK += dS^T Q. Leaves dS^T in ds (for the fused backward's dQ).
ATT_INL void att_dkv_block(vf (*kv)[D], vf (*vv)[D], vf (*dka)[D], vf (*dva)[D], int b,
                           const float* l2, const float* di, global const float* qr, int q_rs,
                           global const float* orow, int do_rs, int n, vf (*ds)[KB]) {
    vf p[QV][KB];
    const int b1 = QV == 2 ? b + 1 : b;
#pragma unroll
    for (int q = 0; q < QV; ++q) {
#pragma unroll
        for (int r = 0; r < KB; ++r) {
            p[q][r] = (vf)(-l2[r]);
            ds[q][r] = (vf)(-di[r]);
        }
    }
    att_dot(kv[b], kv[b1], qr, q_rs, n, p[0], p[QV - 1]);
    att_dot(vv[b], vv[b1], orow, do_rs, n, ds[0], ds[QV - 1]);
#pragma unroll
    for (int q = 0; q < QV; ++q) {
#pragma unroll
        for (int r = 0; r < KB; ++r) {
            p[q][r] = r < n ? att_exp2(p[q][r]) : (vf)(0.0f);
            ds[q][r] *= p[q][r];
        }
    }
    att_acc(dva[b], dva[b1], p[0], p[QV - 1], orow, do_rs, n);
    att_acc(dka[b], dka[b1], ds[0], ds[QV - 1], qr, q_rs, n);
}

// lse (log2 domain) and D_i of query rows i0 .. i0+KB-1 (rows past n repeat row n-1)
inline void att_load_rows(global const float* lse, int lse_off, global const float* dd, int i0,
                          int n, int H, int h, float* l2, float* di) {
    for (int r = 0; r < KB; ++r) {
        const size_t x = (size_t)(i0 + min(r, n - 1)) * H + h;
        l2[r] = lse[lse_off + x] * ATT_LOG2E;
        di[r] = dd[x];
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
    const int nbp = QV * ((nb + QV - 1) / QV);
    vf kv[NKBP][D], vv[NKBP][D], dka[NKBP][D], dva[NKBP][D], ds[QV][KB];
    for (int b = 0; b < nbp; ++b) {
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
        for (int b = 0; b < nbp; b += QV) {
            for (int i = c0; i < c1; i += KB) {
                const int n = min(KB, c1 - i);
                att_load_rows(lse, lse_off, dd, i, n, H, h, l2, di);
                att_dkv_block(kv, vv, dka, dva, b, l2, di, qb + (size_t)i * q_rs, q_rs,
                              ob + (size_t)i * do_rs, do_rs, n, ds);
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
ATT_INL void att_transpose(const vf* x, vf* y) {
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

// dqv[d] += sum_{j < nk} dpt[j] * K row r0 + j: the QV = 1 form of att_acc over KB = VW rows.
ATT_INL void att_acc1(vf* acc, const vf* p, global const float* y, int ys, int n) {
    global const float* r[KB];
#pragma unroll
    for (int j = 0; j < KB; ++j) r[j] = y + (size_t)min(j, n - 1) * ys;
    for (int d0 = 0; d0 < D - D % DS; d0 += DS) {
        vf a[DS];
#pragma unroll
        for (int i = 0; i < DS; ++i) a[i] = acc[d0 + i];
#pragma unroll 2
        for (int j = 0; j < KB; ++j) {
#pragma unroll
            for (int i = 0; i < DS; ++i) a[i] = fma(p[j], (vf)(r[j][d0 + i]), a[i]);
        }
#pragma unroll
        for (int i = 0; i < DS; ++i) acc[d0 + i] = a[i];
    }
    for (int d = D - D % DS; d < D; ++d) {
        vf a = acc[d];
        for (int j = 0; j < KB; ++j) a = fma(p[j], (vf)(r[j][d]), a);
        acc[d] = a;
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
    vf kv[NKFP][D], vv[NKFP][D], dka[NKFP][D], dva[NKFP][D], dqv[D], ds[QV][KB], dpt[VW];
    float l2[KB], di[KB];
    for (int kbi = kb0; kbi < kb1; ++kbi) {
        const int k0 = beg + kbi * NKF * VW;
        const int nb = min(NKF, (end - k0 + VW - 1) / VW);
        const int nbp = QV * ((nb + QV - 1) / QV);
        for (int b = 0; b < nbp; ++b) {
            const int r0 = k0 + b * VW, nk = min(VW, end - r0);
            att_load_lanes(kb, k_rs, r0, nk, scale * ATT_LOG2E, kv[b]);
            att_load_lanes(v + v_off + h * D, v_rs, r0, nk, 1.0f, vv[b]);
            for (int d = 0; d < D; ++d) dka[b][d] = dva[b][d] = (vf)(0.0f);
        }
        const bool first = kbi == kb0;
        for (int i0 = beg; i0 < end; i0 += KB) {
            const int n = min(KB, end - i0);
            att_load_rows(lse, lse_off, dd, i0, n, H, h, l2, di);
            for (int d = 0; d < D; ++d) dqv[d] = (vf)(0.0f);
            global const float* qi = qb + (size_t)i0 * q_rs;
            global const float* oi = ob + (size_t)i0 * do_rs;
            for (int b = 0; b < nbp; b += QV) {
                att_dkv_block(kv, vv, dka, dva, b, l2, di, qi, q_rs, oi, do_rs, n, ds);
                for (int i = 0; i < QV && b + i < nb; ++i) {
                    const int r0 = k0 + (b + i) * VW, nk = min(VW, end - r0);
                    att_transpose(ds[i], dpt);
                    for (int j = nk; j < VW; ++j) dpt[j] = (vf)(0.0f);
                    att_acc1(dqv, dpt, kb + (size_t)r0 * k_rs, k_rs, nk);
                }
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
