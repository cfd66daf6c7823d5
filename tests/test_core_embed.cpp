// Positional encodings against the double references and against the documented layout facts
// (diffusers Timesteps(256, flip_sin_to_cos=True, shift 0): cos half first; NeRF gamma without
// pi, 63 columns for 3-d input), written into column blocks of a wider guarded tensor;
// gradients: reference by finite differences, device vs reference.
#include <doctest/doctest.h>

#include <cmath>

#include "host/ops/embed.hpp"
#include "tests/ref/embed.hpp"
#include "tests/ref_support.hpp"

using namespace rpf;
using test::at_offset;
using test::dot;
using test::Tol;
using Vec = std::vector<double>;

namespace {

const int kRows[] = {1, 7, 93, 513, 5000};

}  // namespace

TEST_CASE("timestep embedding: diffusers layout, reference, gradient") {
    Device& dev = test::device();
    {  // documented facts: e(t) = [cos(t w_k)]_k ++ [sin(t w_k)]_k, w_k = 10000^(-k/128)
        std::vector<float> t = {0.01f, 0.5f, 1.0f};
        auto e = ops::timestep_embedding_fwd(Tensor::from_host(dev, {3}, t)).to_host();
        REQUIRE(e.size() == 3 * 256);
        for (int b = 0; b < 3; ++b)
            for (int k : {0, 1, 64, 127}) {
                double w = std::pow(10000.0, -k / 128.0);
                CHECK(std::fabs(e[b * 256 + k] - std::cos(t[b] * w)) < 1e-6);
                CHECK(std::fabs(e[b * 256 + 128 + k] - std::sin(t[b] * w)) < 1e-6);
            }
    }
    struct Cfg {
        int dim;
        bool flip;
        float shift, scale;
        double atol;
    };
    for (auto cfg : {Cfg{256, true, 0.0f, 1.0f, 1e-6}, Cfg{7, false, 1.0f, 1.0f, 1e-6},
                     Cfg{64, true, 1.0f, 1000.0f, 1e-3}}) {
        ops::TimestepEmbedConfig c;
        c.dim = cfg.dim, c.flip_sin_to_cos = cfg.flip, c.downscale_freq_shift = cfg.shift;
        c.scale = cfg.scale;
        for (int b : kRows) {
            CAPTURE(b);
            CAPTURE(cfg.dim);
            auto t = test::randu(b, 1000 + b, 0.01f, 1.0f);
            Vec td = test::to_double(t);
            Tensor tt = at_offset(dev, {b}, t);
            int w = cfg.dim + 9;  // write into columns [4, 4 + dim) of a wider tensor
            test::Guarded wide(dev, {b, w});
            wide.tensor().zero_();
            Tensor blk = wide.tensor().narrow(1, 4, cfg.dim);
            ops::timestep_embedding_fwd_into(tt, c, blk);
            Vec ref = ref::timestep_embedding(td, cfg.dim, cfg.flip, cfg.shift, 10000.0, cfg.scale);
            Vec want(size_t(b) * w, 0.0);
            for (int i = 0; i < b; ++i)
                for (int j = 0; j < cfg.dim; ++j)
                    want[size_t(i) * w + 4 + j] = ref[size_t(i) * cfg.dim + j];
            RPF_CHECK_CLOSE(wide.tensor().to_host(), want, (Tol{cfg.atol, 1e-5}), "embedding");
            CHECK(wide.guards_intact());

            auto dy = test::randn(size_t(b) * w, 1001 + b);
            Tensor dyt = at_offset(dev, {b, w}, dy).narrow(1, 4, cfg.dim);
            test::Guarded dt(dev, {b});
            ops::timestep_embedding_bwd_into(tt, dyt, c, dt.tensor());
            Vec dyb(size_t(b) * cfg.dim);
            for (int i = 0; i < b; ++i)
                for (int j = 0; j < cfg.dim; ++j)
                    dyb[size_t(i) * cfg.dim + j] = dy[size_t(i) * w + 4 + j];
            Vec rdt = ref::timestep_embedding_bwd(td, dyb, cfg.dim, cfg.flip, cfg.shift, 10000.0,
                                                  cfg.scale);
            RPF_CHECK_CLOSE(dt.tensor().to_host(), rdt, (Tol{cfg.atol * 10 * cfg.scale, 1e-4}),
                            "dt");
            CHECK(dt.guards_intact());
        }
        // reference gradient by finite differences
        Vec t = test::to_double(test::randu(4, 7, 0.01f, 1.0f));
        Vec wv = test::to_double(test::randn(4 * cfg.dim, 8));
        Vec dt =
            ref::timestep_embedding_bwd(t, wv, cfg.dim, cfg.flip, cfg.shift, 10000.0, cfg.scale);
        auto fd = test::finite_diff(
            [&](const Vec& v) {
                return dot(wv, ref::timestep_embedding(v, cfg.dim, cfg.flip, cfg.shift, 10000.0,
                                                       cfg.scale));
            },
            t, {}, 1e-7);
        RPF_CHECK_CLOSE(test::to_float(dt), fd, (Tol{1e-6 * cfg.scale, 1e-5}), "ref dt");
    }
}

TEST_CASE("NeRF encoding: documented layout, reference, gradient") {
    Device& dev = test::device();
    CHECK(ops::nerf_width(3) == 63);
    CHECK(ops::nerf_width(1) == 21);
    {  // x, y, z, sin(x), sin(y), sin(z), cos(x), cos(y), cos(z), sin(2x), ...; no pi
        std::vector<float> p = {0.3f, -0.7f, 0.11f};
        auto e = ops::nerf_encoding_fwd(Tensor::from_host(dev, {1, 3}, p)).to_host();
        REQUIRE(e.size() == 63);
        for (int i = 0; i < 3; ++i) {
            CHECK(e[i] == p[i]);
            CHECK(std::fabs(e[3 + i] - std::sin(double(p[i]))) < 1e-6);
            CHECK(std::fabs(e[6 + i] - std::cos(double(p[i]))) < 1e-6);
            CHECK(std::fabs(e[9 + i] - std::sin(2.0 * p[i])) < 1e-6);
            CHECK(std::fabs(e[60 + i] - std::cos(512.0 * p[i])) < 1e-5);
        }
    }
    for (int d : {3, 1}) {
        for (bool inc : {true, false}) {
            for (int r : kRows) {
                CAPTURE(r);
                CAPTURE(d);
                CAPTURE(inc);
                int w = int(ops::nerf_width(d, 10, inc)), wide_w = w + 11;
                auto x = test::randn(size_t(r) * d, 1100 + r, 1.5f);
                Vec xd = test::to_double(x);
                Tensor xt = at_offset(dev, {r, d}, x);
                test::Guarded wide(dev, {r, wide_w});
                wide.tensor().zero_();
                Tensor blk = wide.tensor().narrow(1, 7, w);
                ops::nerf_encoding_fwd_into(xt, 10, inc, blk);
                Vec ref = ref::nerf_encoding(xd, r, d, 10, inc);
                Vec want(size_t(r) * wide_w, 0.0);
                for (int i = 0; i < r; ++i)
                    for (int j = 0; j < w; ++j)
                        want[size_t(i) * wide_w + 7 + j] = ref[size_t(i) * w + j];
                RPF_CHECK_CLOSE(wide.tensor().to_host(), want, (Tol{2e-6, 1e-5}), "encoding");
                CHECK(wide.guards_intact());

                auto dy = test::randn(size_t(r) * wide_w, 1101 + r);
                Tensor dyt = at_offset(dev, {r, wide_w}, dy).narrow(1, 7, w);
                test::Guarded dx(dev, {r, d});
                ops::nerf_encoding_bwd_into(xt, dyt, 10, inc, dx.tensor());
                Vec dyb(size_t(r) * w);
                for (int i = 0; i < r; ++i)
                    for (int j = 0; j < w; ++j)
                        dyb[size_t(i) * w + j] = dy[size_t(i) * wide_w + 7 + j];
                RPF_CHECK_CLOSE(dx.tensor().to_host(),
                                ref::nerf_encoding_bwd(xd, dyb, r, d, 10, inc), (Tol{5e-4, 1e-5}),
                                "dx");
                CHECK(dx.guards_intact());
            }
        }
    }
    {  // reference gradient by finite differences
        int r = 4, d = 3;
        Vec x = test::to_double(test::randn(r * d, 9));
        Vec wv = test::to_double(test::randn(r * 63, 10));
        Vec dx = ref::nerf_encoding_bwd(x, wv, r, d, 10, true);
        auto fd = test::finite_diff(
            [&](const Vec& v) { return dot(wv, ref::nerf_encoding(v, r, d, 10, true)); }, x, {},
            1e-8);
        RPF_CHECK_CLOSE(test::to_float(dx), fd, (Tol{1e-4, 1e-5}), "ref dx");
    }
    CHECK_THROWS_WITH_AS(ops::nerf_encoding_fwd(Tensor::zeros(dev, {4})),
                         doctest::Contains("nerf_encoding_fwd"), Error);
}
