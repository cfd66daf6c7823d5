// v2: v1 (6x16 per work-item) with K split over launches (host loop), accumulate into C.
#define MR 6
__kernel void gemm(__global const float* A, int lda, __global const float* Bp, int ps,
                   __global float* C, int ldc, int M, int N, int K, int k0, int k1, int acc) {
    int pj = get_global_id(0);
    int i0 = get_global_id(1) * MR;
    if (pj * 16 >= N || i0 >= M) return;
    __global const float* bp = Bp + (size_t)pj * ps + (size_t)k0 * 16;
    __global const float* a[MR];
    float8 c0[MR], c1[MR];
#pragma unroll
    for (int r = 0; r < MR; ++r) {
        int ii = min(i0 + r, M - 1);
        a[r] = A + (size_t)ii * lda + k0;
        c0[r] = (float8)0.f;
        c1[r] = (float8)0.f;
    }
    int kn = k1 - k0;
    for (int k = 0; k < kn; ++k) {
        float8 b0 = vload8(0, bp + k * 16);
        float8 b1 = vload8(1, bp + k * 16);
#pragma unroll
        for (int r = 0; r < MR; ++r) {
            float8 av = (float8)(a[r][k]);
            c0[r] = fma(av, b0, c0[r]);
            c1[r] = fma(av, b1, c1[r]);
        }
    }
    int j0 = pj * 16;
#pragma unroll
    for (int r = 0; r < MR; ++r) {
        if (i0 + r < M) {
            __global float* cr = C + (size_t)(i0 + r) * ldc + j0;
            if (j0 + 16 <= N) {
                if (acc) {
                    c0[r] += vload8(0, cr);
                    c1[r] += vload8(1, cr);
                }
                vstore8(c0[r], 0, cr);
                vstore8(c1[r], 1, cr);
            } else {
                float t[16];
                vstore8(c0[r], 0, t);
                vstore8(c1[r], 1, t);
                for (int j = 0; j < N - j0; ++j) cr[j] = acc ? cr[j] + t[j] : t[j];
            }
        }
    }
}
