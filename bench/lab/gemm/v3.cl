// v3: generic MR x (8*NV) register block per work-item, K split over launches (host loop).
#ifndef MR
#define MR 6
#endif
#ifndef NV
#define NV 2
#endif
#ifndef KU
#define KU 1
#endif
__kernel void gemm(__global const float* A, int lda, __global const float* Bp, int ps,
                   __global float* C, int ldc, int M, int N, int K, int k0, int k1, int acc) {
    int pj = get_global_id(0);
    int i0 = get_global_id(1) * MR;
    if (pj * NR >= N || i0 >= M) return;
    __global const float* bp = Bp + (size_t)pj * ps + (size_t)k0 * NR;
    __global const float* a[MR];
    float8 c[MR][NV];
#pragma unroll
    for (int r = 0; r < MR; ++r) {
        int ii = min(i0 + r, M - 1);
        a[r] = A + (size_t)ii * lda + k0;
#pragma unroll
        for (int v = 0; v < NV; ++v) c[r][v] = (float8)0.f;
    }
    int kn = k1 - k0;
    int k = 0;
    for (; k + KU <= kn; k += KU) {
#pragma unroll
        for (int u = 0; u < KU; ++u) {
            float8 b[NV];
#pragma unroll
            for (int v = 0; v < NV; ++v) b[v] = vload8(v, bp + (k + u) * NR);
#pragma unroll
            for (int r = 0; r < MR; ++r) {
                float8 av = (float8)(a[r][k + u]);
#pragma unroll
                for (int v = 0; v < NV; ++v) c[r][v] = fma(av, b[v], c[r][v]);
            }
        }
    }
    for (; k < kn; ++k) {
        float8 b[NV];
#pragma unroll
        for (int v = 0; v < NV; ++v) b[v] = vload8(v, bp + k * NR);
#pragma unroll
        for (int r = 0; r < MR; ++r) {
            float8 av = (float8)(a[r][k]);
#pragma unroll
            for (int v = 0; v < NV; ++v) c[r][v] = fma(av, b[v], c[r][v]);
        }
    }
    int j0 = pj * NR;
#pragma unroll
    for (int r = 0; r < MR; ++r) {
        if (i0 + r < M) {
            __global float* cr = C + (size_t)(i0 + r) * ldc + j0;
            if (j0 + NR <= N) {
#pragma unroll
                for (int v = 0; v < NV; ++v) {
                    float8 x = c[r][v];
                    if (acc) x += vload8(v, cr);
                    vstore8(x, v, cr);
                }
            } else {
                float t[NR];
#pragma unroll
                for (int v = 0; v < NV; ++v) vstore8(c[r][v], v, t);
                for (int j = 0; j < N - j0; ++j) cr[j] = acc ? cr[j] + t[j] : t[j];
            }
        }
    }
}
