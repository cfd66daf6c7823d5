// The flow pipeline around the DiT: ODE integrators against the exact solution of linear
// fields (orders 1, 2, 4 and the sub-step times), anchor resets, the timestep distributions,
// assembly poses mapped back to the files (a perfect prediction gives identity transforms and
// ranks first), and resumable training (2 steps + resume to 4 = 4 steps straight).
#include <doctest/doctest.h>

#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <functional>

#include "datasets/generators.hpp"
#include "datasets/tools.hpp"
#include "host/file_io.hpp"
#include "host/safetensors.hpp"
#include "model/infer/assemble.hpp"
#include "model/train/trainer.hpp"
#include "tests/model_support.hpp"
#include "tests/ref_support.hpp"

using namespace rpf;

TEST_CASE("integrators converge with orders 1, 2 and 4 on dx/dt = t x") {
    // From t = 1 to 0: x(0) = x(1) exp(-(1 - 0^2)/2) = x(1) e^{-1/2}.
    VelocityFn v = [](const std::vector<float>& x, float t) {
        std::vector<float> out(x.size());
        for (size_t i = 0; i < x.size(); ++i) out[i] = t * x[i];
        return out;
    };
    const double exact = std::exp(-0.5);
    struct Case {
        Integrator in;
        double order;
    };
    for (auto c :
         {Case{Integrator::kEuler, 1}, Case{Integrator::kRk2, 2}, Case{Integrator::kRk4, 4}}) {
        auto err = [&](int steps) {
            return std::fabs(integrate_flow(v, {1.0f}, steps, c.in)[0] - exact);
        };
        int s1 = c.order == 4 ? 2 : 32;
        double e1 = err(s1), e2 = err(2 * s1);
        double observed = std::log2(e1 / e2);
        INFO("integrator order " << c.order << ": errors " << e1 << ", " << e2);
        // At least the nominal order (a wrong sub-step time drops RK4 to 2 or 3); Euler and Heun
        // are also at most their order (RK4's coarse-step ratio on this field is near 5).
        CHECK(observed > c.order - 0.3);
        if (c.order < 4) CHECK(observed < c.order + 0.3);
    }
    CHECK(std::fabs(integrate_flow(v, {1.0f}, 50, Integrator::kEuler)[0] - exact) < 1e-2);
}

TEST_CASE("anchor reset holds the anchor at its condition points at every step") {
    VelocityFn v = [](const std::vector<float>& x, float) {
        return std::vector<float>(x.size(), 1.0f);
    };
    int calls = 0;
    auto reset = [&](std::vector<float>& x) {
        ++calls;
        x[0] = 0.25f;
    };
    auto out = integrate_flow(v, {5.0f, 5.0f}, 10, Integrator::kRk4, reset);
    CHECK(out[0] == 0.25f);
    CHECK(out[1] == doctest::Approx(4.0f));  // x - 1 * 1
    CHECK(calls == 1 + 10 * 4);
}

TEST_CASE(
    "timestep sampling: u_shaped, logit_normal and uniform follow their CDFs, clamped at t_min") {
    Device& dev = test::device();
    const int64_t n = 200000;
    // Fraction of draws in [lo, hi) against the CDF F of the scheme before the clamp.
    auto check_scheme = [&](FlowObjective o, const std::function<double(double)>& F) {
        ops::RngStream rng(5);
        std::vector<float> t = sample_timesteps(dev, rng, o, n);
        CHECK(rng.offset() == ops::philox_blocks(n));  // one draw per object
        int64_t outside = 0, at_min = 0;
        std::vector<int64_t> bins(10, 0);
        for (float v : t) {
            outside += v < float(o.t_min) || v > 1.0f;
            at_min += v == float(o.t_min);
            if (v > float(o.t_min)) bins[std::min<size_t>(9, size_t(v * 10))]++;
        }
        CHECK(outside == 0);
        // each frequency within 5 binomial standard deviations of its probability
        auto near = [&](int64_t count, double p) {
            return std::fabs(count / double(n) - p) < 5 * std::sqrt(p * (1 - p) / double(n));
        };
        CHECK(near(at_min, F(o.t_min)));
        for (int b = 1; b < 10; ++b) {  // bin 0 holds the clamp
            INFO("bin " << b << ": " << bins[b]);
            CHECK(near(bins[b], F((b + 1) / 10.0) - F(b / 10.0)));
        }
    };
    FlowObjective o;
    CHECK(o.t_sampling == TimeSampling::kUShaped);  // official default
    // u_shaped, a = 4: F(t) = (sinh(a(2t-1)) + sinh a) / (2 sinh a)
    check_scheme(o, [](double t) {
        return (std::sinh(4 * (2 * t - 1)) + std::sinh(4.0)) / (2 * std::sinh(4.0));
    });
    o.t_sampling = TimeSampling::kUniform;
    check_scheme(o, [](double t) { return t; });
    o.t_sampling = TimeSampling::kLogitNormal;
    o.logit_mean = 0.3, o.logit_std = 0.8;
    check_scheme(o, [](double t) {
        return 0.5 * std::erfc(-(std::log(t / (1 - t)) - 0.3) / (0.8 * std::sqrt(2.0)));
    });
    // bad values are named
    o.logit_std = 0;
    CHECK_THROWS_WITH_AS(check_objective(o), doctest::Contains("--t-logit-std"), Error);
    o.logit_std = 1, o.t_min = 1.0;
    CHECK_THROWS_WITH_AS(check_objective(o), doctest::Contains("--t-min"), Error);
    CHECK_THROWS_WITH_AS(parse_time_sampling("mode"),
                         doctest::Contains("u_shaped, logit_normal or uniform"), Error);
}

TEST_CASE("assembly: a perfect prediction maps every part file onto itself and ranks first") {
    data::Rng rng(3);
    data::ObjectData obj = data::make_cut_cylinder(0.7, 0.4, data::CylinderCut::Random, rng);
    // Move the parts' files somewhere arbitrary: the assembled frame is then that of the files.
    data::PipelineOptions po = data::PipelineOptions::for_assembly(400);
    data::Sample s = data::make_sample(obj, po, data::UpAxis::Y, 11);
    data::Batch b = data::collate({s}, true);
    std::vector<float> noisy = b.pointclouds_gt;
    std::mt19937_64 r(1);
    std::normal_distribution<float> nd(0.0f, 0.05f);
    for (auto& x : noisy) x += nd(r);
    auto hyps = rank_assembly_hypotheses(s, b, {noisy, b.pointclouds_gt});
    REQUIRE(hyps.size() == 2);
    CHECK(hyps[0].generation == 1);
    CHECK(hyps[0].score < 1e-5);
    CHECK(hyps[1].score > 1e-3);
    for (const auto& p : hyps[0].poses) {
        for (int i = 0; i < 3; ++i) {
            for (int j = 0; j < 3; ++j)
                CHECK(p.R[i * 3 + j] == doctest::Approx(i == j ? 1.0 : 0.0).epsilon(1e-4).scale(1));
            CHECK(std::fabs(p.t[i]) < 1e-4);
        }
    }
}

TEST_CASE("training resumes from its checkpoint exactly where it stopped") {
    test::TempDir tmp("rpf-train-test");
    const std::string root = tmp.path;
    test::write_cylinder_set(root + "/data", 8, 2, 1, 0.2);
    Device& dev = test::device();
    TrainOptions o = test::tiny_train_options(root + "/data");
    o.encoder_hidden = 16;
    o.val_limit = 2;
    o.ckpt_every = 2;
    o.seed = 9;
    o.lr = 1e-3f;
    o.milestones = {3};
    o.steps = 4;
    o.out_dir = root + "/straight";
    TrainSummary a = train_flow(dev, o);
    CHECK(a.steps_done == 4);
    CHECK(a.steps_this_call == 4);
    CHECK(a.samples_per_step == o.batch_size);
    o.out_dir = root + "/resumed";
    o.steps = 2;
    train_flow(dev, o);
    o.steps = 4;
    TrainSummary b = train_flow(dev, o);
    CHECK(b.steps_done == 4);
    CHECK(b.steps_this_call == 2);  // the rates of rpf train's summary count this call's steps
    SafeTensors sa = read_safetensors(root + "/straight/last.safetensors");
    SafeTensors sb = read_safetensors(root + "/resumed/last.safetensors");
    REQUIRE(sa.names() == sb.names());
    double worst = 0;
    for (const auto& name : sa.names()) {
        auto x = sa.get_f32(name), y = sb.get_f32(name);
        for (size_t i = 0; i < x.size(); ++i)
            worst = std::max(worst, double(std::fabs(x[i] - y[i])));
    }
    CHECK(worst < 1e-6);
    CHECK(path_exists(root + "/resumed/log.jsonl"));
}
