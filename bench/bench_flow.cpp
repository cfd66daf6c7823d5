// `rpf-bench flow`: forward pass, training step (forward + backward + clip + AdamW) and a K=20
// Euler sampling of one object for the flow model (MLP encoder excluded: features are given,
// as in the PyTorch reference), at the official and small presets on 5,000 and 1,000 points,
// batch 1, 4 parts (34/28/22/16 %). With --baseline, the same cases of the PyTorch reference
// (scripts/dit_reference.py --bench, Debian's python3-torch, 2 threads) run in the same
// invocation and each line carries baseline_ms and ratio (= baseline_ms / ms, > 1: we are faster).
// The baseline of each case runs just before our run of that case (one PyTorch process per
// case), so that both see about the same load on a shared machine; load1 is the 1-minute load
// average at the start of each of our lines.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <random>
#include <string>

#include "bench/bench_util.hpp"
#include "bench/registry.hpp"
#include "host/autograd_ops.hpp"
#include "model/flow/flow_model.hpp"

namespace {
using namespace rpf;
using Clock = std::chrono::steady_clock;

double ms_since(Clock::time_point t0) {
    return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

std::map<std::string, double> run_torch_baseline(const std::string& presets,
                                                 const std::string& points,
                                                 const std::string& cases) {
    std::map<std::string, double> out;
    std::string cmd =
        std::string("env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE /usr/bin/python3 ") +
        RPF_SOURCE_DIR + "/scripts/dit_reference.py --bench --presets " + presets + " --points " +
        points + " --cases " + cases + " --threads 2 2>/dev/null";
    for (const auto& j : bench::json_lines_of(cmd)) {
        try {
            out[j.at("case").get<std::string>()] = j.at("ms").get<double>();
        } catch (...) {
        }
    }
    return out;
}

const char* kUsage =
    "rpf-bench flow [--presets official,small] [--points 5000,1000] "
    "[--cases forward,train,sample] [--repeats R | --reps R] [--baseline]";

int bench_flow(int argc, char** argv) {
    std::string presets = "official,small", points = "5000,1000", cases = "forward,train,sample";
    bool baseline = false;
    int repeats = 1, sample_steps = 20;
    for (int i = 1; i < argc; ++i) {
        std::string a = argv[i];
        auto val = [&]() -> std::string {
            if (i + 1 >= argc) throw Error("rpf-bench flow: " + a + " needs a value");
            return argv[++i];
        };
        if (a == "--help" || a == "-h") {
            std::printf("%s\n", kUsage);
            return 0;
        }
        if (a == "--presets") presets = val();
        else if (a == "--points") points = val();
        else if (a == "--cases") cases = val();
        else if (a == "--repeats" || a == "--reps") repeats = std::max(1, std::stoi(val()));
        else if (a == "--baseline") baseline = true;
        else throw Error("rpf-bench flow: unknown option " + a + " (usage: " + kUsage + ")");
    }
    Device dev;
    for (const auto& preset : split_list(presets)) {
        FlowConfig cfg = flow_preset(preset);
        for (const auto& np : split_list(points)) {
            const int64_t N = std::stoll(np);
            ag::ParamStore ps;
            FlowModel model(dev, cfg, ps, 7);
            ag::AdamW opt(ps, ops::AdamWConfig{});
            std::vector<int64_t> counts;
            for (double f : {0.34, 0.28, 0.22})
                counts.push_back(static_cast<int64_t>(std::llround(N * f)));
            counts.push_back(N - counts[0] - counts[1] - counts[2]);
            FlowLayout L;
            L.batch = 1, L.points = N;
            L.points_per_part = {counts};
            L.anchor_parts = {{1, 0, 0, 0}};
            FlowInputs in;
            make_flow_layout_tensors(dev, L, in);
            std::mt19937_64 rng(3);
            std::normal_distribution<float> nd;
            auto rnd = [&](int64_t n) {
                std::vector<float> v(n);
                for (auto& x : v) x = nd(rng);
                return v;
            };
            in.features =
                ag::constant(Tensor::from_host(dev, {N, cfg.in_dim}, rnd(N * cfg.in_dim)));
            in.cond_coords = Tensor::from_host(dev, {N, 3}, rnd(N * 3));
            in.cond_normals = Tensor::from_host(dev, {N, 3}, rnd(N * 3));
            in.x_t = Tensor::from_host(dev, {N, 3}, rnd(N * 3));
            in.timesteps = Tensor::full(dev, {1}, 0.5f);
            in.scales = Tensor::full(dev, {1}, 1.0f);
            Tensor target = Tensor::from_host(dev, {N, 3}, rnd(N * 3));
            auto forward = [&] {
                ag::Tape tape;
                tape.enabled = false;
                model.forward(tape, in)->value.to_host();
            };
            auto train = [&] {
                ag::Tape tape;
                ps.zero_grad();
                ag::Var l = ag::mse_loss(tape, model.forward(tape, in), target);
                tape.backward(l);
                opt.step(1e-4f, 0.5);
                dev.finish();
            };
            auto sample = [&] {
                ag::Tape tape;
                tape.enabled = false;
                FlowInputs s = in;
                std::vector<float> x = rnd(N * 3);
                const float dt = 1.0f / sample_steps;
                for (int k = 0; k < sample_steps; ++k) {
                    s.x_t = Tensor::from_host(dev, {N, 3}, x);
                    s.timesteps = Tensor::full(dev, {1}, 1.0f - k * dt);
                    auto v = model.forward(tape, s)->value.to_host();
                    for (size_t i = 0; i < x.size(); ++i) x[i] -= dt * v[i];
                }
            };
            for (const auto& c : split_list(cases)) {
                std::map<std::string, double> base;
                if (baseline) base = run_torch_baseline(preset, np, c);
                std::string key = c == "sample" ? "sample" + std::to_string(sample_steps) : c;
                auto fn = c == "forward" ? std::function<void()>(forward)
                          : c == "train" ? std::function<void()>(train)
                                         : std::function<void()>(sample);
                const double load1 = rpf::bench::load_average();
                auto t0 = Clock::now();
                fn();  // first call: kernel builds/cache loads and fresh memory
                double first = ms_since(t0);
                auto pool0 = dev.pool().stats();
                std::vector<double> runs;
                for (int r = 0; r < repeats; ++r) {
                    auto t1 = Clock::now();
                    fn();
                    runs.push_back(ms_since(t1));
                }
                std::sort(runs.begin(), runs.end());
                double ms = runs[runs.size() / 2];
                auto pool1 = dev.pool().stats();
                nlohmann::json j = {
                    {"bench", "flow"},
                    {"case", key + "_" + preset + "_" + np},
                    {"preset", preset},
                    {"points", N},
                    {"ms", ms},
                    {"first_call_ms", first},
                    {"device", dev.info().name},
                    {"load1", load1},
                    {"repeats", repeats},
                    {"buffers_created_in_timed_runs", pool1.creates - pool0.creates}};
                std::string bk = key + "_" + preset + "_" + np;
                if (base.count(bk)) {
                    j["baseline"] = "pytorch-cpu-2threads";
                    j["baseline_ms"] = base[bk];
                    j["ratio"] = base[bk] / ms;
                }
                std::printf("%s\n", j.dump().c_str());
                std::fflush(stdout);
            }
        }
    }
    return 0;
}
}  // namespace

RPF_BENCH("flow",
          "flow model forward / training step / K=20 Euler sampling (optionally vs PyTorch)",
          bench_flow);
