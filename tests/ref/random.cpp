// Host Philox4x32-10 and the uniform / Box-Muller normal mappings (see tests/ref/random.hpp).
// 32x32->64 products in uint64_t; the key is bumped by the Weyl constants after each round.
#include "tests/ref/random.hpp"

#include <cmath>

namespace rpf::ref {

std::array<uint32_t, 4> philox4x32_10(std::array<uint32_t, 4> c, std::array<uint32_t, 2> k) {
    const uint32_t m0 = 0xD2511F53u, m1 = 0xCD9E8D57u, w0 = 0x9E3779B9u, w1 = 0xBB67AE85u;
    for (int r = 0; r < 10; ++r) {
        uint64_t p0 = uint64_t(m0) * c[0], p1 = uint64_t(m1) * c[2];
        uint32_t hi0 = uint32_t(p0 >> 32), lo0 = uint32_t(p0);
        uint32_t hi1 = uint32_t(p1 >> 32), lo1 = uint32_t(p1);
        c = {hi1 ^ c[1] ^ k[0], lo1, hi0 ^ c[3] ^ k[1], lo0};
        k[0] += w0;
        k[1] += w1;
    }
    return c;
}

namespace {
std::array<uint32_t, 4> block(uint64_t q, uint64_t seed) {
    return philox4x32_10({uint32_t(q), uint32_t(q >> 32), 0u, 0u},
                         {uint32_t(seed), uint32_t(seed >> 32)});
}
}  // namespace

std::vector<double> philox_uniform(int64_t n, uint64_t seed, uint64_t offset) {
    std::vector<double> out(n);
    for (int64_t i = 0; i < n; ++i)
        out[i] = double(block(offset + uint64_t(i / 4), seed)[i % 4] >> 8) * std::ldexp(1.0, -24);
    return out;
}

std::vector<double> philox_normal(int64_t n, uint64_t seed, uint64_t offset) {
    std::vector<double> out(n);
    const double two_pi = 6.283185307179586476925;
    for (int64_t b = 0; b * 4 < n; ++b) {
        auto w = block(offset + uint64_t(b), seed);
        for (int p = 0; p < 2; ++p) {
            double u1 = double((w[2 * p] >> 8) + 1u) * std::ldexp(1.0, -24);
            double u2 = double(w[2 * p + 1] >> 8) * std::ldexp(1.0, -24);
            double r = std::sqrt(-2.0 * std::log(u1));
            if (4 * b + 2 * p < n) out[4 * b + 2 * p] = r * std::cos(two_pi * u2);
            if (4 * b + 2 * p + 1 < n) out[4 * b + 2 * p + 1] = r * std::sin(two_pi * u2);
        }
    }
    return out;
}

}  // namespace rpf::ref
