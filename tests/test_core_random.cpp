// Philox4x32-10 random numbers: Random123 known-answer vectors on host and device, device draws
// bitwise equal to the host implementation (uniform) or within float rounding (normal), counter
// addressing (a sub-draw at an offset equals a slice), independence from the work-group size,
// 64-bit counter carry, stream bookkeeping, and distribution moments.
#include <doctest/doctest.h>

#include <cmath>

#include "host/ops/random.hpp"
#include "tests/ref/random.hpp"
#include "tests/ref_support.hpp"

using namespace rpf;
using test::Tol;

TEST_CASE("philox4x32-10 matches the Random123 known-answer vectors") {
    struct Kat {
        std::array<uint32_t, 4> ctr;
        std::array<uint32_t, 2> key;
        std::array<uint32_t, 4> out;
    };
    const Kat kats[] = {
        {{0, 0, 0, 0}, {0, 0}, {0x6627e8d5, 0xe169c58d, 0xbc57ac4c, 0x9b00dbd8}},
        {{0xffffffff, 0xffffffff, 0xffffffff, 0xffffffff},
         {0xffffffff, 0xffffffff},
         {0x408f276d, 0x41c83b0e, 0xa20bc7c6, 0x6d5451fd}},
        {{0x243f6a88, 0x85a308d3, 0x13198a2e, 0x03707344},
         {0xa4093822, 0x299f31d0},
         {0xd16cfe09, 0x94fdcceb, 0x5001e420, 0x24126ea1}},
    };
    for (const auto& k : kats) {
        CHECK(ref::philox4x32_10(k.ctr, k.key) == k.out);
        CHECK(ops::philox4x32_10_device(test::device(), k.ctr, k.key) == k.out);
    }
}

TEST_CASE("device uniform and normal draws equal the host Philox mapping") {
    Device& dev = test::device();
    struct Key {
        uint64_t seed, offset;
    };
    for (auto key : {Key{0, 0}, Key{12345, 7}, Key{0xdeadbeefcafef00dull, 0xfffffffeull},
                     Key{1ull << 40, (1ull << 33) + 5}}) {
        for (int n : {1, 7, 93, 513, 5000}) {
            CAPTURE(n);
            CAPTURE(key.seed);
            test::Guarded u(dev, {n});
            ops::rand_uniform_(u.tensor(), key.seed, key.offset);
            auto ru = ref::philox_uniform(n, key.seed, key.offset);
            RPF_CHECK_CLOSE(u.tensor().to_host(), ru, (Tol{0, 0}), "uniform (bitwise)");
            CHECK(u.guards_intact());
            test::Guarded z(dev, {n});
            ops::rand_normal_(z.tensor(), key.seed, key.offset);
            RPF_CHECK_CLOSE(z.tensor().to_host(), ref::philox_normal(n, key.seed, key.offset),
                            (Tol{1e-5, 1e-5}), "normal");
            CHECK(z.guards_intact());
        }
    }
    // Bernoulli masks from the same uniforms
    for (float p : {0.0f, 0.3f, 0.7f, 1.0f}) {
        CAPTURE(p);
        test::Guarded m(dev, {513});
        ops::rand_bernoulli_(m.tensor(), p, 99, 11);
        auto r = ref::philox_uniform(513, 99, 11);
        std::vector<double> want(513);
        for (int i = 0; i < 513; ++i) want[i] = r[i] < p ? 1.0 : 0.0;
        RPF_CHECK_CLOSE(m.tensor().to_host(), want, (Tol{0, 0}), "bernoulli");
        CHECK(m.guards_intact());
    }
    // scaled forms
    auto u = ops::rand_uniform(dev, {999}, 5, 3, -2.0f, 3.0f).to_host();
    auto ru = ref::philox_uniform(999, 5, 3);
    std::vector<double> want(999);
    for (int i = 0; i < 999; ++i) want[i] = -2.0 + 5.0 * ru[i];
    RPF_CHECK_CLOSE(u, want, (Tol{1e-6, 1e-6}), "uniform in [-2, 3)");
    auto z = ops::rand_normal(dev, {999}, 5, 3, 1.5f, 0.25f).to_host();
    auto rz = ref::philox_normal(999, 5, 3);
    for (int i = 0; i < 999; ++i) want[i] = 1.5 + 0.25 * rz[i];
    RPF_CHECK_CLOSE(z, want, (Tol{1e-5, 1e-5}), "normal(1.5, 0.25)");
}

TEST_CASE("counter addressing, work-group independence and stream bookkeeping") {
    Device& dev = test::device();
    auto all = ops::rand_normal(dev, {1000}, 77, 0).to_host();
    auto part = ops::rand_normal(dev, {100}, 77, 25).to_host();  // values 100..199
    CHECK(std::vector<float>(all.begin() + 100, all.begin() + 200) == part);

    // the same draw launched with different local sizes (global rounded up; kernel guards)
    const int n = 1001;
    std::vector<std::vector<float>> outs;
    for (size_t local : {size_t(1), size_t(3), size_t(16), size_t(64)}) {
        Tensor t = Tensor::empty(dev, {n});
        cl_kernel k = dev.kernel("random", "philox_uniform");
        set_kernel_args(k, t.buffer(), cl_int(0), cl_int(n), cl_uint(9), cl_uint(0), cl_uint(4),
                        cl_uint(0), 0.0f, 1.0f);
        dev.launch1d(k, ops::philox_blocks(n), local);
        outs.push_back(t.to_host());
    }
    for (const auto& o : outs) CHECK(o == outs[0]);

    ops::RngStream s(42);
    auto a = s.uniform(dev, {8}).to_host();
    auto b = s.uniform(dev, {4, 3}).to_host();
    CHECK(s.offset() == 2 + 3);
    auto ab = ops::rand_uniform(dev, {20}, 42, 0).to_host();
    CHECK(std::vector<float>(ab.begin(), ab.begin() + 8) == a);
    CHECK(std::vector<float>(ab.begin() + 8, ab.end()) == b);
    CHECK(ops::rand_uniform(dev, {20}, 43, 0).to_host() != ab);
}

TEST_CASE("distribution moments of 2^20 uniform and normal draws") {
    Device& dev = test::device();
    const int n = 1 << 20;
    auto u = ops::rand_uniform(dev, {n}, 2024, 0).to_host();
    double m = 0, v = 0;
    float lo = 1, hi = 0;
    for (float x : u) m += x, lo = std::min(lo, x), hi = std::max(hi, x);
    m /= n;
    for (float x : u) v += (x - m) * (x - m);
    v /= n;
    CHECK(lo >= 0.0f);
    CHECK(hi < 1.0f);
    CHECK(std::fabs(m - 0.5) < 5 * std::sqrt(1.0 / 12 / n));
    CHECK(std::fabs(v - 1.0 / 12) < 5 * std::sqrt(1.0 / 180 / n));  // Var of (U-1/2)^2 = 1/180

    auto z = ops::rand_normal(dev, {n}, 2025, 0).to_host();
    double s1 = 0, s2 = 0, s3 = 0, s4 = 0;
    for (float x : z) s1 += x;
    s1 /= n;
    for (float x : z) {
        double d = x - s1;
        s2 += d * d, s3 += d * d * d, s4 += d * d * d * d;
    }
    s2 /= n, s3 /= n, s4 /= n;
    double skew = s3 / std::pow(s2, 1.5), kurt = s4 / (s2 * s2) - 3;
    CHECK(std::fabs(s1) < 5 / std::sqrt(double(n)));
    CHECK(std::fabs(s2 - 1) < 5 * std::sqrt(2.0 / n));
    CHECK(std::fabs(skew) < 5 * std::sqrt(6.0 / n));
    CHECK(std::fabs(kurt) < 5 * std::sqrt(24.0 / n));
    // fraction beyond 2 sigma: 4.55 %
    double tail = 0;
    for (float x : z) tail += std::fabs(x) > 2.0f;
    tail /= n;
    CHECK(std::fabs(tail - 0.0455003) < 5 * std::sqrt(0.0455 * 0.9545 / n));

    Tensor mask = Tensor::empty(dev, {n});
    ops::rand_bernoulli_(mask, 0.7f, 2026, 0);
    double keep = 0;
    for (float x : mask.to_host()) keep += x;
    CHECK(std::fabs(keep / n - 0.7) < 5 * std::sqrt(0.21 / n));
}
