// The training recipe around the shared loop (model/train/): the flow draws come from Philox
// (checked against the independent host Philox of tests/ref), the EMA of the weights against its
// closed form, the learning-rate schedules against their formulas, the train state round trip,
// option ranges, a data root without a validation split, and a run with EMA + warm-up + cosine +
// logit-normal t resumed exactly (weights and averages) and sampled from its averages.
#include <doctest/doctest.h>

#include <cmath>
#include <fstream>
#include <functional>
#include <nlohmann/json.hpp>

#include "datasets/batch.hpp"
#include "datasets/pipeline.hpp"
#include "host/file_io.hpp"
#include "host/ops/random.hpp"
#include "host/safetensors.hpp"
#include "model/io/bundle.hpp"
#include "model/train/ema.hpp"
#include "model/train/loop.hpp"
#include "model/train/pretrainer.hpp"
#include "model/train/schedule.hpp"
#include "model/train/train_state.hpp"
#include "model/train/trainer.hpp"
#include "tests/model_support.hpp"
#include "tests/ref/random.hpp"
#include "tests/ref_support.hpp"

using namespace rpf;

namespace {
// A tiny model whose velocity is exactly 0 (the head's last linear has no bias).
std::unique_ptr<ModelBundle> zero_velocity_model(Device& dev) {
    auto m = create_model(dev, flow_preset("tiny"), 16, true, 4);
    Tensor& w = m->params.get("final_mlp.4.weight")->value;
    w.zero_();
    return m;
}

data::Batch two_object_batch() {
    data::Rng rng(7);
    std::vector<data::Sample> s;
    for (int i = 0; i < 2; ++i) {
        data::ObjectData o = data::make_cut_cylinder(0.6, 0.5, data::CylinderCut::Horizontal, rng);
        s.push_back(
            data::make_sample(o, data::PipelineOptions::for_assembly(48), data::UpAxis::Y, 3 + i));
    }
    return data::collate(s, true);
}
}  // namespace

TEST_CASE(
    "flow draws are Philox: the sampler's noise and the training loss match the host Philox") {
    Device& dev = test::device();
    auto m = zero_velocity_model(dev);
    data::Batch b = two_object_batch();
    DeviceBatch db = upload_batch(dev, b);
    const int64_t B = b.B, T = int64_t(b.B) * b.N;

    // Sampling: v = 0, so Euler returns the starting noise; generation k continues the stream.
    SamplerConfig sc;
    sc.steps = 3;
    sc.generations = 2;
    sc.seed = 1234;
    auto gens = m->rf->sample(db, m->objective, sc);
    REQUIRE(gens.size() == 2);
    const auto z = ref::philox_normal(2 * T * 3, 1234, 0);
    double worst = 0;
    for (int k = 0; k < 2; ++k)
        for (int64_t i = 0; i < T * 3; ++i)
            worst = std::max(worst, std::fabs(gens[k][i] - z[k * T * 3 + i]));
    CHECK(worst < 1e-5);

    // Training: with v = 0 the loss is mean((eps - x0)^2) over the non-fixed points; the draws
    // are B uniforms in [-1, 1) (u_shaped t), then T*3 normals, from the step's stream.
    m->objective.anchor_free = false;  // anchor points have x_t = x0 and target 0
    const uint64_t seed = 99;
    const int64_t step = 5;
    ops::RngStream rng = step_stream(seed, step);
    const double loss = m->rf->loss(db, m->objective, rng);
    const uint64_t base = uint64_t(step) << 32;
    const auto eps = ref::philox_normal(T * 3, seed, base + ops::philox_blocks(B));
    double sum = 0;
    for (int64_t i = 0; i < T; ++i) {
        if (db.anchor_points[i]) continue;
        for (int d = 0; d < 3; ++d) {
            const double r = eps[i * 3 + d] - db.host_x0[i * 3 + d];
            sum += r * r;
        }
    }
    CHECK(loss == doctest::Approx(sum / double(T * 3)).epsilon(1e-5));
    CHECK(rng.offset() == base + ops::philox_blocks(B) + ops::philox_blocks(T * 3));
    // The timesteps of that step: the u_shaped map of the host uniforms in [-1, 1)
    ops::RngStream again = step_stream(seed, step);
    const auto t = sample_timesteps(dev, again, FlowObjective{}, B);
    const auto u = ref::philox_uniform(B, seed, base);
    for (int64_t i = 0; i < B; ++i)
        CHECK(t[i] == doctest::Approx(t_u_shaped(-1.0 + 2.0 * u[i], 4.0, 0.01)).epsilon(1e-5));
}

TEST_CASE("EMA of the weights: the bias-corrected average in closed form; swap; range") {
    Device& dev = test::device();
    ag::ParamStore ps;
    ps.add("w", Tensor::from_host(dev, {3}, {0, 0, 0}));
    ps.add("frozen", Tensor::from_host(dev, {1}, {5}))->requires_grad = false;
    const double d = 0.9;
    ParamEma ema(ps, d);
    std::vector<std::vector<double>> seen;
    for (int s = 1; s <= 6; ++s) {
        std::vector<float> v = {float(s), float(s * s), float(-2 * s)};
        ps.get("w")->value.write_host(v);
        seen.push_back({v[0], v[1], v[2]});
        ema.update();
    }
    CHECK(ema.updates() == 6);
    // avg = sum_k d^(s-k) p_k / sum_k d^(s-k), s = 6
    std::vector<double> want(3, 0.0);
    double norm = 0;
    for (int k = 1; k <= 6; ++k) {
        const double wk = std::pow(d, 6 - k);
        norm += wk;
        for (int c = 0; c < 3; ++c) want[c] += wk * seen[k - 1][c];
    }
    auto tensors = ema.tensors();
    CHECK(tensors.count("ema.w") == 1);
    CHECK(tensors.count("ema.frozen") == 0);  // frozen parameters are not averaged
    const auto avg = st_to_f32(tensors.at("ema.w"));
    for (int c = 0; c < 3; ++c) CHECK(avg[c] == doctest::Approx(want[c] / norm).epsilon(1e-5));
    ema.swap();  // the live weights are the averages now
    CHECK(ps.get("w")->value.to_host()[1] == doctest::Approx(want[1] / norm).epsilon(1e-5));
    ema.swap();
    CHECK(ps.get("w")->value.to_host()[1] == doctest::Approx(36.0f));
    for (double bad : {0.0, 1.0, -0.5, 1.5, std::nan("")})
        CHECK_THROWS_WITH_AS(ParamEma(ps, bad), doctest::Contains("--ema must be in (0, 1)"),
                             Error);
}

TEST_CASE("learning-rate schedules: multistep, warm-up, cosine; out-of-range values named") {
    LrScheduleConfig c;
    c.base = 1e-3f;
    c.total_steps = 100;
    CHECK(lr_at(c, 0) == doctest::Approx(1e-3));
    CHECK(lr_at(c, 49) == doctest::Approx(1e-3));
    CHECK(lr_at(c, 50) == doctest::Approx(5e-4));       // 50 % of the steps
    CHECK(lr_at(c, 95) == doctest::Approx(1e-3 / 32));  // all five milestones passed
    c.warmup_steps = 10;
    CHECK(lr_at(c, 0) == doctest::Approx(1e-4));
    CHECK(lr_at(c, 9) == doctest::Approx(1e-3));
    c.kind = LrSchedule::kCosine;
    c.min_lr = 1e-4f;
    CHECK(lr_at(c, 10) == doctest::Approx(1e-3));
    // halfway through the 90 post-warm-up steps: floor + (1 - floor) / 2
    CHECK(lr_at(c, 55) == doctest::Approx(1e-4 + 0.5 * 9e-4));
    CHECK(lr_at(c, 100) == doctest::Approx(1e-4));
    const double at30 = 1e-4 + 9e-4 * 0.5 * (1 + std::cos(M_PI * 20.0 / 90.0));
    CHECK(lr_at(c, 30) == doctest::Approx(at30));
    check_lr_schedule(c);
    auto refused = [](LrScheduleConfig x, const char* what) {
        CHECK_THROWS_WITH_AS(check_lr_schedule(x), doctest::Contains(what), Error);
    };
    LrScheduleConfig x = c;
    x.warmup_steps = 100;
    refused(x, "--warmup-steps");
    x = c, x.base = -1e-3f;
    refused(x, "--lr must be in [0, 1]");
    x = c, x.min_lr = 2e-3f;
    refused(x, "--min-lr");
    x = c, x.gamma = 0;
    refused(x, "--lr-gamma");
    x = c, x.milestones = {10, -3};
    refused(x, "--milestones");
    CHECK_THROWS_WITH_AS(parse_lr_schedule("linear"), doctest::Contains("multistep or cosine"),
                         Error);
}

TEST_CASE("train state: JSON round trip, the keys of older files, bad text named") {
    TrainState s;
    s.step = 1234;
    s.seed = 7;
    s.num_points = 256;
    s.preset = "small";
    s.best_metric = "object_chamfer";
    CHECK(s.improve(0.5));
    CHECK(!s.improve(0.7));  // lower is better
    CHECK(s.improve(0.25));
    s.wall_seconds = 12.5, s.cpu_seconds = 11.0;
    s.ema_updates = 1234, s.ema_decay = 0.999;
    s.recipe = {{"lr", 1e-3}};
    TrainState r = train_state_from_json(to_json(s), "x");
    CHECK(r.step == 1234);
    CHECK(r.seed == 7);
    CHECK(r.num_points == 256);
    CHECK(r.preset == "small");
    CHECK(r.best_val == 0.25);
    CHECK(r.ema_updates == 1234);
    CHECK(r.ema_decay == 0.999);
    CHECK(r.cpu_seconds == 11.0);
    CHECK(r.recipe.at("lr").get<double>() == 1e-3);
    TrainState f1;
    f1.best_metric = "f1";
    CHECK(f1.improve(0.3));
    CHECK(!f1.improve(0.2));  // higher is better
    TrainState old = train_state_from_json(
        R"({"step":10,"rng":"1 2 3","best_val_chamfer":0.01,"num_points":64,"preset":"tiny","seed":3})",
        "old");
    CHECK(old.best_val == 0.01);
    CHECK(old.best_metric == "object_chamfer");
    CHECK(
        std::isnan(train_state_from_json(R"({"step":1,"best_val_chamfer":1e300})", "x").best_val));
    CHECK_THROWS_WITH_AS(train_state_from_json("{nope", "f.safetensors"),
                         doctest::Contains("f.safetensors"), Error);
    CHECK_THROWS_WITH_AS(train_state_from_json(R"({"epoch":1})", "f"),
                         doctest::Contains("no integer 'step'"), Error);
}

TEST_CASE("rpf train: out-of-range recipe options are refused by name before any work") {
    TrainOptions o = test::tiny_train_options("/nonexistent");
    o.out_dir = "/tmp/unused";
    check_train_options(o);
    auto refused = [&](const std::function<void(TrainOptions&)>& set, const char* what) {
        TrainOptions x = o;
        set(x);
        CHECK_THROWS_WITH_AS(check_train_options(x), doctest::Contains(what), Error);
    };
    refused([](TrainOptions& x) { x.ema_decay = 1.0; }, "--ema must be in (0, 1)");
    refused([](TrainOptions& x) { x.ema_decay = -0.1; }, "--ema must be in (0, 1)");
    refused([](TrainOptions& x) { x.batch_size = 0; }, "--batch-size");
    refused([](TrainOptions& x) { x.num_points = 3; }, "--num-points");
    refused([](TrainOptions& x) { x.steps = 0; }, "--steps");
    refused([](TrainOptions& x) { x.lr_schedule = "step"; }, "--lr-schedule");
    refused([](TrainOptions& x) { x.warmup_steps = -1; }, "--warmup-steps");
    refused([](TrainOptions& x) { x.objective.logit_std = -1; }, "--t-logit-std");
    refused([](TrainOptions& x) { x.objective.u_shape_a = 0; }, "--t-ushape-a");
    refused([](TrainOptions& x) { x.clip = -1; }, "--clip");
    refused([](TrainOptions& x) { x.val_steps = 0; }, "--val-steps");
    refused([](TrainOptions& x) { x.task = "pairs"; }, "--task must be assembly or registration");
}

TEST_CASE("a data root without a validation split: rpf train and rpf pretrain skip validation") {
    test::TempDir tmp("rpf-noval");
    const std::string root = tmp.path;
    test::write_cylinder_set(root + "/data", 4, 0, 3);
    Device& dev = test::device();
    TrainOptions o = test::tiny_train_options(root + "/data");
    o.out_dir = root + "/run";
    o.steps = 2;
    o.val_every = 1;
    TrainSummary s = train_flow(dev, o);
    CHECK(s.steps_done == 2);
    CHECK(s.validations == 0);
    std::ifstream log(root + "/run/log.jsonl");
    std::string line;
    int lines = 0;
    while (std::getline(log, line)) {
        CHECK(line.find("val_part_accuracy") == std::string::npos);
        ++lines;
    }
    CHECK(lines == 1);  // the final step's log line

    PretrainOptions p;
    p.data_root = root + "/data";
    p.out_dir = root + "/pre";
    p.encoder.preset = "tiny";
    p.steps = 2;
    p.batch_size = 2;
    p.num_points = 64;
    p.workers = 0;
    p.val_every = 1;
    p.progress = false;
    PretrainSummary ps = pretrain_encoder(dev, p);
    CHECK(ps.steps_done == 2);
    CHECK(ps.last_val.objects == 0);
    CHECK(path_exists(root + "/pre/encoder.safetensors"));
}

TEST_CASE(
    "EMA + warm-up + cosine + logit-normal t: resume is exact, averages in the file, sampled "
    "from") {
    test::TempDir tmp("rpf-recipe");
    const std::string root = tmp.path;
    test::write_cylinder_set(root + "/data", 8, 2, 1, 0.2);
    Device& dev = test::device();
    TrainOptions o = test::tiny_train_options(root + "/data");
    o.encoder_hidden = 16;
    o.ckpt_every = 2;
    o.seed = 11;
    o.lr = 2e-3f;
    o.lr_schedule = "cosine";
    o.warmup_steps = 2;
    o.min_lr = 1e-4f;
    o.ema_decay = 0.5;
    o.objective.t_sampling = TimeSampling::kLogitNormal;
    o.steps = 5;
    o.out_dir = root + "/straight";
    train_flow(dev, o);
    o.out_dir = root + "/resumed";
    o.steps = 3;
    train_flow(dev, o);
    o.steps = 5;
    train_flow(dev, o);
    SafeTensors sa = read_safetensors(root + "/straight/last.safetensors");
    SafeTensors sb = read_safetensors(root + "/resumed/last.safetensors");
    REQUIRE(sa.names() == sb.names());
    double worst = 0, ema_vs_raw = 0;
    size_t ema_tensors = 0;
    for (const auto& name : sa.names()) {
        auto x = sa.get_f32(name), y = sb.get_f32(name);
        for (size_t i = 0; i < x.size(); ++i)
            worst = std::max(worst, double(std::fabs(x[i] - y[i])));
        if (name.rfind("ema.", 0) == 0) {
            ++ema_tensors;
            auto raw = sa.get_f32(name.substr(4));
            for (size_t i = 0; i < raw.size(); ++i)
                ema_vs_raw = std::max(ema_vs_raw, double(std::fabs(raw[i] - x[i])));
        }
    }
    CHECK(worst < 1e-6);
    auto m = load_model(dev, root + "/straight/last.safetensors");
    CHECK(ema_tensors == m->params.all().size());
    CHECK(ema_vs_raw > 1e-5);  // the averages are not the weights
    // Inference loads the averages, resuming the raw weights.
    const auto w_inf = m->params.get("final_mlp.0.weight")->value.to_host();
    const auto w_ema = sa.get_f32("ema.final_mlp.0.weight");
    auto raw = load_model(dev, root + "/straight/last.safetensors", nullptr, false);
    const auto w_raw = raw->params.get("final_mlp.0.weight")->value.to_host();
    const auto w_file = sa.get_f32("final_mlp.0.weight");
    for (size_t i = 0; i < w_inf.size(); ++i) {
        CHECK(w_inf[i] == w_ema[i]);
        CHECK(w_raw[i] == w_file[i]);
    }
    CHECK(sa.metadata.at("task") == "assembly");  // every rpf train checkpoint says its task
    TrainState st = train_state_from_json(sa.metadata.at("train_state"), "straight");
    CHECK(st.ema_updates == 5);
    CHECK(st.recipe.at("lr_schedule") == "cosine");
    CHECK(st.recipe.at("t_sampling") == "logit_normal");
    // Resuming with another --ema is refused.
    o.steps = 6;
    o.ema_decay = 0.9;
    CHECK_THROWS_WITH_AS(train_flow(dev, o), doctest::Contains("resume with the same --ema"),
                         Error);
}
