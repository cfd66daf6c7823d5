// GEMM family: C = alpha * op(A) * B + beta * C + bias, batched through strides.
// CPU variant (gemm_cpu): B packed into column panels of NR = NV * VW floats (gemm_pack_b; the
// host keeps a weight's panels until the weight is written, host/derived_cache.hpp); one work-item holds an MR x NR block of C in registers (explicit floatVW
// vectors, fully unrolled), no barriers and no local memory; K is split over launches by the
// host (first/last flags) to keep the A and B slices in cache. GPU variant (gemm_gpu):
// local-memory tiles, reads A and B through their strides. Plus gemm_colsum for bias grads.
// Build options: -DVW=8|16 -DMR=.. -DNV=.. -DA_MODE=0|1|2|3 (0: a_ks == 1, rows of A read in
// place; 1: a_rs == 1, A stored transposed, read in place; 2: general strides, in place;
// 3: A packed by gemm_pack_a into row tiles [tile][k][MR], what the host uses unless a_ks == 1).

#ifndef VW
#define VW 8
#endif
#ifndef MR
#define MR 6
#endif
#ifndef NV
#define NV 2
#endif
// Programs built with A_MODE hold the CPU kernels (gemm_pack_b, gemm_cpu); the program
// without it holds gemm_gpu and gemm_colsum (fewer kernels per build, faster cold starts).
#ifdef A_MODE
#define GEMM_CPU_PROGRAM 1
#else
#define GEMM_CPU_PROGRAM 0
#endif
#define NR (NV * VW)

#if VW == 16
typedef float16 floatv;
#define VLOAD vload16
#define VSTORE vstore16
#else
typedef float8 floatv;
#define VLOAD vload8
#define VSTORE vstore8
#endif

#if GEMM_CPU_PROGRAM
// Packs B (K, N) read through (b_ks, b_ns) strides into panels: Bp[z][p][k][c] with
// n = p * NR + c, zero beyond N. Panel stride ps, batch stride bp_bs (floats).
// Grid: (K, panels, batch).
__kernel void gemm_pack_b(__global const float* B, long b_off, int b_ks, int b_ns, long b_bs,
                          int K, int N, __global float* Bp, int ps, long bp_bs) {
    int k = get_global_id(0), p = get_global_id(1), z = get_global_id(2);
    if (k >= K) return;
    __global const float* src = B + b_off + z * b_bs + (size_t)k * b_ks;
    __global float* dst = Bp + z * bp_bs + (size_t)p * ps + (size_t)k * NR;
    int n0 = p * NR;
    if (b_ns == 1 && n0 + NR <= N) {
#pragma unroll
        for (int v = 0; v < NV; ++v) VSTORE(VLOAD(0, src + n0 + v * VW), v, dst);
    } else {
        for (int c = 0; c < NR; ++c) {
            int n = n0 + c;
            dst[c] = n < N ? src[(size_t)n * b_ns] : 0.0f;
        }
    }
}


// Packs A (M, K) read through (a_rs, a_ks) strides into row tiles: Ap[z][t][k][r] with
// m = t * MR + r, zero beyond M. Tile stride ts, batch stride ap_bs (floats). One work-item
// packs 16 k of one tile, so that a work-group (16 tiles) reads a 16 x 16*MR block of a
// transposed A row by row. Grid: (tiles, ceil(K / 16), batch).
__kernel void gemm_pack_a(__global const float* A, long a_off, int a_rs, int a_ks, long a_bs,
                          int M, int K, __global float* Ap, int ts, long ap_bs) {
    int t = get_global_id(0), kb = get_global_id(1) * 16, z = get_global_id(2);
    if (t * MR >= M || kb >= K) return;
    __global const float* src = A + a_off + z * a_bs;
    __global float* dst = Ap + z * ap_bs + (size_t)t * ts;
    int kn = min(16, K - kb);
    if (a_rs == 1 && (t + 1) * MR <= M) {
        // A stored transposed (dy^T in dW = dy^T x): the MR rows of a full tile are MR
        // consecutive floats at every k, copied as vectors. Element by element (the loop
        // below), PoCL turned the copy into per-element gathers across work-items: the pack
        // took a quarter of the dW product's time.
        __global const float* s = src + (size_t)kb * a_ks + t * MR;
        __global float* d = dst + (size_t)kb * MR;
        for (int kk = 0; kk < kn; ++kk, s += a_ks, d += MR) {
#if MR == 12
            vstore8(vload8(0, s), 0, d);
            vstore4(vload4(0, s + 8), 0, d + 8);
#elif MR == 6
            vstore4(vload4(0, s), 0, d);
            vstore2(vload2(0, s + 4), 0, d + 4);
#else
            for (int r = 0; r < MR; ++r) d[r] = s[r];
#endif
        }
        return;
    }
    for (int kk = 0; kk < kn; ++kk) {
        int k = kb + kk;
#pragma unroll
        for (int r = 0; r < MR; ++r) {
            int m = t * MR + r;
            dst[(size_t)k * MR + r] = m < M ? src[(size_t)m * a_rs + (size_t)k * a_ks] : 0.0f;
        }
    }
}
#endif  // GEMM_CPU_PROGRAM

// Epilogue of one row vector: x = alpha*acc (+ beta*C_old on the first K chunk, + C_old on
// later chunks), then on the last chunk the bias.
inline floatv gemm_epi_v(floatv acc, __global float* cp, __global const float* bp, float alpha,
                         float beta, int first, int last) {
    floatv x = alpha * acc;
    if (!first) x += VLOAD(0, cp);
    else if (beta != 0.0f) x += beta * VLOAD(0, cp);
    if (last && bp) x += VLOAD(0, bp);
    return x;
}
inline float gemm_epi_s(float acc, __global float* cp, __global const float* bp, float alpha,
                        float beta, int first, int last) {
    float x = alpha * acc;
    if (!first) x += *cp;
    else if (beta != 0.0f) x += beta * *cp;
    if (last && bp) x += *bp;
    return x;
}

#if GEMM_CPU_PROGRAM
// Grid: (panels of this launch, ceil(M / MR), batch), local (16, 1, 1). Covers panels from p0
// on and k in [k0, k1) (the host splits N and K so that a launch's B slice stays in cache).
// A element (m, k) of batch z: A[a_off + z*a_bs + m*a_rs + k*a_ks] (A_MODE 0-2); with A_MODE
// 3, A is gemm_pack_a's output and a_rs its tile stride. C element (m, n):
// C[c_off + z*c_bs + m*ldc + n].
__kernel void gemm_cpu(__global const float* A, long a_off, int a_rs, int a_ks, long a_bs,
                       __global const float* Bp, int ps, long bp_bs,
                       __global float* C, long c_off, int ldc, long c_bs,
                       __global const float* bias, long bias_off, int has_bias,
                       int M, int N, int p0, int k0, int k1, float alpha, float beta,
                       int first, int last) {
    int pj = get_global_id(0) + p0;
    int i0 = get_global_id(1) * MR;
    int z = get_global_id(2);
    if (pj * NR >= N || i0 >= M) return;
#if A_MODE == 1
#define A_RS 1
#define A_KS a_ks
#elif A_MODE == 2
#define A_RS a_rs
#define A_KS a_ks
#else
#define A_RS a_rs
#define A_KS 1
#endif
    __global const float* bpn = Bp + z * bp_bs + (size_t)pj * ps + (size_t)k0 * NR;
    floatv c[MR][NV];
#if A_MODE == 3
    __global const float* ap = A + a_off + z * a_bs + (size_t)(i0 / MR) * a_rs + (size_t)k0 * MR;
#else
    __global const float* a[MR];
#endif
#pragma unroll
    for (int r = 0; r < MR; ++r) {
#if A_MODE != 3
        int ii = min(i0 + r, M - 1);  // rows past M repeat the last row; never stored
        a[r] = A + a_off + z * a_bs + (size_t)ii * A_RS + (size_t)k0 * A_KS;
#endif
#pragma unroll
        for (int v = 0; v < NV; ++v) c[r][v] = (floatv)0.0f;
    }
    int kn = k1 - k0;
    for (int k = 0; k < kn; ++k) {
        floatv b[NV];
#pragma unroll
        for (int v = 0; v < NV; ++v) b[v] = VLOAD(v, bpn + k * NR);
#pragma unroll
        for (int r = 0; r < MR; ++r) {
#if A_MODE == 3
            floatv av = (floatv)(ap[k * MR + r]);
#else
            floatv av = (floatv)(a[r][(size_t)k * A_KS]);
#endif
#pragma unroll
            for (int v = 0; v < NV; ++v) c[r][v] = fma(av, b[v], c[r][v]);
        }
    }
    int j0 = pj * NR;
    __global const float* bb = has_bias ? bias + bias_off + j0 : 0;
    bool full_n = j0 + NR <= N;
#pragma unroll
    for (int r = 0; r < MR; ++r) {
        if (i0 + r < M) {
            __global float* cr = C + c_off + z * c_bs + (size_t)(i0 + r) * ldc + j0;
            if (full_n) {
#pragma unroll
                for (int v = 0; v < NV; ++v)
                    VSTORE(gemm_epi_v(c[r][v], cr + v * VW, bb ? bb + v * VW : 0, alpha, beta,
                                      first, last),
                           0, cr + v * VW);
            } else {
                float t[NR];
#pragma unroll
                for (int v = 0; v < NV; ++v) VSTORE(c[r][v], v, t);
                for (int j = 0; j < N - j0; ++j)
                    cr[j] = gemm_epi_s(t[j], cr + j, bb ? bb + j : 0, alpha, beta, first, last);
            }
        }
    }
#undef A_RS
#undef A_KS
}
#else  // !GEMM_CPU_PROGRAM

// GPU variant: 64x64 C tile per 16x16 work-group, 4x4 per work-item, K in steps of 16 through
// local memory. B element (k, n): B[b_off + z*b_bs + k*b_ks + n*b_ns]. Grid: (N/4, M/4, batch)
// rounded up to (16, 16, 1).
#define GT 64
#define GK 16
__kernel __attribute__((reqd_work_group_size(16, 16, 1)))
void gemm_gpu(__global const float* A, long a_off, int a_rs, int a_ks, long a_bs,
              __global const float* B, long b_off, int b_ks, int b_ns, long b_bs,
              __global float* C, long c_off, int ldc, long c_bs,
              __global const float* bias, long bias_off, int has_bias,
              int M, int N, int K, float alpha, float beta) {
    __local float As[GK][GT + 1];
    __local float Bs[GK][GT + 1];
    int tx = get_local_id(0), ty = get_local_id(1), z = get_global_id(2);
    int m0 = get_group_id(1) * GT, n0 = get_group_id(0) * GT;
    int tid = ty * 16 + tx;
    float acc[4][4];
    for (int i = 0; i < 4; ++i)
        for (int j = 0; j < 4; ++j) acc[i][j] = 0.0f;
    __global const float* Az = A + a_off + z * a_bs;
    __global const float* Bz = B + b_off + z * b_bs;
    for (int kt = 0; kt < K; kt += GK) {
        // 1024 elements per tile, 4 per work-item
        // Neighbouring work-items read neighbouring addresses: along k when that stride is 1.
        for (int e = 0; e < 4; ++e) {
            int idx = tid + e * 256;
            int kk = a_ks == 1 ? idx % GK : idx / GT, mm = a_ks == 1 ? idx / GK : idx % GT;
            int gm = m0 + mm, gk = kt + kk;
            As[kk][mm] = (gm < M && gk < K) ? Az[(size_t)gm * a_rs + (size_t)gk * a_ks] : 0.0f;
            kk = b_ks == 1 ? idx % GK : idx / GT;
            int nn = b_ks == 1 ? idx / GK : idx % GT;
            int gn = n0 + nn;
            gk = kt + kk;
            Bs[kk][nn] = (gn < N && gk < K) ? Bz[(size_t)gk * b_ks + (size_t)gn * b_ns] : 0.0f;
        }
        barrier(CLK_LOCAL_MEM_FENCE);
        for (int kk = 0; kk < GK; ++kk) {
            float av[4], bv[4];
            for (int i = 0; i < 4; ++i) av[i] = As[kk][ty + 16 * i];
            for (int j = 0; j < 4; ++j) bv[j] = Bs[kk][tx + 16 * j];
            for (int i = 0; i < 4; ++i)
                for (int j = 0; j < 4; ++j) acc[i][j] = fma(av[i], bv[j], acc[i][j]);
        }
        barrier(CLK_LOCAL_MEM_FENCE);
    }
    for (int i = 0; i < 4; ++i) {
        int m = m0 + ty + 16 * i;
        if (m >= M) continue;
        for (int j = 0; j < 4; ++j) {
            int n = n0 + tx + 16 * j;
            if (n >= N) continue;
            __global float* cp = C + c_off + z * c_bs + (size_t)m * ldc + n;
            *cp = gemm_epi_s(acc[i][j], cp, has_bias ? bias + bias_off + n : 0, alpha, beta, 1,
                             1);
        }
    }
}

// out[n] = beta * out[n] + sum_m X[x_off + m*ldx + n]  (bias gradient). Grid: (N).
// Eight columns per work-item as float8 (common.clh), rows in four interleaved partial sums.
__kernel void gemm_colsum(__global const float* X, long x_off, int ldx, int M, int N,
                          __global float* out, long out_off, float beta) {
    int n = RPF_VEC8_BASE;
    if (n >= N) return;
    __global const float* p = X + x_off + n;
    __global float* o = out + out_off + n;
    int cnt = RPF_VEC8_COUNT(n, N);
    float8 s0 = 0.0f, s1 = 0.0f, s2 = 0.0f, s3 = 0.0f;
    int m = 0;
    for (; m + 4 <= M; m += 4) {
        s0 += rpf_load8(p + (size_t)m * ldx, cnt);
        s1 += rpf_load8(p + (size_t)(m + 1) * ldx, cnt);
        s2 += rpf_load8(p + (size_t)(m + 2) * ldx, cnt);
        s3 += rpf_load8(p + (size_t)(m + 3) * ldx, cnt);
    }
    for (; m < M; ++m) s0 += rpf_load8(p + (size_t)m * ldx, cnt);
    float8 s = (s0 + s1) + (s2 + s3);
    rpf_store8(beta == 0.0f ? s : beta * rpf_load8(o, cnt) + s, o, cnt);
}
#endif  // GEMM_CPU_PROGRAM
