// Counter-based random numbers: Philox4x32-10 (Salmon et al., SC 2011). Value i of a draw keyed
// (seed, offset) is word i % 4 of Philox(counter = (offset + i / 4) as a 64-bit number in words
// 0-1, words 2-3 zero; key = seed split in two 32-bit words), so results depend on neither the
// device nor the work-group size. Uniform: (x >> 8) * 2^-24 in [0, 1). Normal: Box-Muller on
// word pairs (0, 1) and (2, 3), u1 = ((x >> 8) + 1) * 2^-24 in (0, 1].

#define RPF_PHILOX_M0 0xD2511F53u
#define RPF_PHILOX_M1 0xCD9E8D57u
#define RPF_PHILOX_W0 0x9E3779B9u
#define RPF_PHILOX_W1 0xBB67AE85u

inline uint4 rpf_philox4x32_10(uint4 c, uint2 k) {
    for (int r = 0; r < 10; ++r) {
        uint hi0 = mul_hi(RPF_PHILOX_M0, c.x), lo0 = RPF_PHILOX_M0 * c.x;
        uint hi1 = mul_hi(RPF_PHILOX_M1, c.z), lo1 = RPF_PHILOX_M1 * c.z;
        c = (uint4)(hi1 ^ c.y ^ k.x, lo1, hi0 ^ c.w ^ k.y, lo0);
        k.x += RPF_PHILOX_W0;
        k.y += RPF_PHILOX_W1;
    }
    return c;
}

// Block `b` of the draw starting at 64-bit block offset (off_lo, off_hi).
inline uint4 rpf_philox_block(uint b, uint off_lo, uint off_hi, uint seed_lo, uint seed_hi) {
    uint lo = off_lo + b;
    uint hi = off_hi + (lo < off_lo ? 1u : 0u);
    return rpf_philox4x32_10((uint4)(lo, hi, 0u, 0u), (uint2)(seed_lo, seed_hi));
}

// Raw words, for known-answer tests: one work-item per counter (n counters).
__kernel void philox_raw(__global const uint* ctr, __global const uint* key, __global uint* out,
                         int n) {
    int i = RPF_GID0;
    if (i >= n) return;
    uint4 c = (uint4)(ctr[4 * i], ctr[4 * i + 1], ctr[4 * i + 2], ctr[4 * i + 3]);
    uint4 r = rpf_philox4x32_10(c, (uint2)(key[2 * i], key[2 * i + 1]));
    out[4 * i] = r.x;
    out[4 * i + 1] = r.y;
    out[4 * i + 2] = r.z;
    out[4 * i + 3] = r.w;
}

// One work-item per block of four values: out[i] = lo + (hi - lo) * u_i, i < n.
__kernel void philox_uniform(__global float* out, int o_off, int n, uint seed_lo, uint seed_hi,
                             uint off_lo, uint off_hi, float lo, float hi) {
    int b = RPF_GID0;
    if (b >= (n + 3) / 4) return;
    uint4 w = rpf_philox_block((uint)b, off_lo, off_hi, seed_lo, seed_hi);
    uint ws[4] = {w.x, w.y, w.z, w.w};
    for (int j = 0; j < 4; ++j) {
        int i = 4 * b + j;
        if (i < n) {
            float u = (float)(ws[j] >> 8) * 5.9604644775390625e-8f;  // 2^-24
            out[o_off + i] = lo == 0.0f && hi == 1.0f ? u : lo + (hi - lo) * u;
        }
    }
}

// One work-item per block of four values: out[i] = mean + std * z_i.
__kernel void philox_normal(__global float* out, int o_off, int n, uint seed_lo, uint seed_hi,
                            uint off_lo, uint off_hi, float mean, float stdev) {
    int b = RPF_GID0;
    if (b >= (n + 3) / 4) return;
    uint4 w = rpf_philox_block((uint)b, off_lo, off_hi, seed_lo, seed_hi);
    float z[4];
    uint ws[4] = {w.x, w.y, w.z, w.w};
    for (int p = 0; p < 2; ++p) {
        float u1 = (float)((ws[2 * p] >> 8) + 1u) * 5.9604644775390625e-8f;  // (0, 1]
        float u2 = (float)(ws[2 * p + 1] >> 8) * 5.9604644775390625e-8f;     // [0, 1)
        float r = sqrt(-2.0f * log(u1));
        float t = 6.283185307179586f * u2;
        z[2 * p] = r * cos(t);
        z[2 * p + 1] = r * sin(t);
    }
    for (int j = 0; j < 4; ++j) {
        int i = 4 * b + j;
        if (i < n) out[o_off + i] = mean + stdev * z[j];
    }
}

// Bernoulli draws for masks (e.g. DropPath): out[i] = u_i < p ? 1 : 0, u_i the uniform above.
__kernel void philox_bernoulli(__global float* out, int o_off, int n, uint seed_lo,
                               uint seed_hi, uint off_lo, uint off_hi, float p, float unused) {
    int b = RPF_GID0;
    if (b >= (n + 3) / 4) return;
    uint4 w = rpf_philox_block((uint)b, off_lo, off_hi, seed_lo, seed_hi);
    uint ws[4] = {w.x, w.y, w.z, w.w};
    for (int j = 0; j < 4; ++j) {
        int i = 4 * b + j;
        if (i < n) out[o_off + i] = (float)(ws[j] >> 8) * 5.9604644775390625e-8f < p ? 1.0f : 0.0f;
    }
}
