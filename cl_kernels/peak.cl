// Ceilings of the device for rpf-bench peak (bench/bench_peak.cpp): a register-only FMA loop
// over the native float vector width, and an L1-resident GEMM micro-kernel with the register
// block of gemm_cpu (cl_kernels/matmul.cl). No other code uses these kernels.
// Build options: -DVW=1|4|8|16 (lanes), -DMR=.. -DNV=.. (micro-kernel block MR x NV*VW).

#ifndef VW
#define VW 16
#endif
#ifndef MR
#define MR 12
#endif
#ifndef NV
#define NV 2
#endif
#define NR (NV * VW)
#define NCHAIN 16  // independent FMA chains: covers 4-cycle latency x 2 pipes x 2

#if VW == 16
typedef float16 pvf;
#define PVLOAD vload16
#define PVSTORE vstore16
#elif VW == 8
typedef float8 pvf;
#define PVLOAD vload8
#define PVSTORE vstore8
#elif VW == 4
typedef float4 pvf;
#define PVLOAD vload4
#define PVSTORE vstore4
#else
#error "peak.cl: VW must be 4, 8 or 16"
#endif

// x = x * a + b on NCHAIN vectors, iters times (a just under 1 keeps x bounded); the lanes'
// sum is stored so that nothing is dead code. 2 * VW * NCHAIN * iters flop per work-item.
// Grid (items), local (1).
kernel void peak_fma(global float* out, int iters, float a, float b) {
    const int gid = get_global_id(0);
    pvf x[NCHAIN];
#pragma unroll
    for (int c = 0; c < NCHAIN; ++c) x[c] = (pvf)(0.001f * (gid + c));
    for (int i = 0; i < iters; ++i) {
#pragma unroll
        for (int c = 0; c < NCHAIN; ++c) x[c] = fma(x[c], (pvf)(a), (pvf)(b));
    }
    pvf s = x[0];
#pragma unroll
    for (int c = 1; c < NCHAIN; ++c) s += x[c];
    float t[VW];
    PVSTORE(s, 0, t);
    float r = 0.0f;
    for (int l = 0; l < VW; ++l) r += t[l];
    out[gid] = r;
}

// C (MR x NR) += A (kc x MR, packed) * B (kc x NR, packed), reps times over the same panels
// (kc * (MR + NR) floats, sized by the host to stay in L1): the inner loop of gemm_cpu without
// its memory traffic. 2 * MR * NR * kc * reps flop per work-item. Grid (items), local (1).
kernel void peak_gemm(global const float* A, global const float* B, global float* C, int kc,
                      int reps) {
    const int gid = get_global_id(0);
    pvf c[MR][NV];
#pragma unroll
    for (int r = 0; r < MR; ++r)
#pragma unroll
        for (int v = 0; v < NV; ++v) c[r][v] = (pvf)(0.0f);
    for (int rep = 0; rep < reps; ++rep) {
        for (int k = 0; k < kc; ++k) {
            pvf b[NV];
#pragma unroll
            for (int v = 0; v < NV; ++v) b[v] = PVLOAD(v, B + k * NR);
#pragma unroll
            for (int r = 0; r < MR; ++r) {
                const pvf av = (pvf)(A[k * MR + r]);
#pragma unroll
                for (int v = 0; v < NV; ++v) c[r][v] = fma(av, b[v], c[r][v]);
            }
        }
    }
    global float* o = C + (size_t)gid * MR * NR;
#pragma unroll
    for (int r = 0; r < MR; ++r)
#pragma unroll
        for (int v = 0; v < NV; ++v) PVSTORE(c[r][v], r * NV + v, o);
}
