// `rpf devices`: lists OpenCL platforms and devices with memory and compute units, marking the
// one rpf would pick by default (RPF_DEVICE, else first GPU, else first CPU). With --warm it
// fills the program caches of one device ahead of time: every program this device has built
// before (the manifest beside the program cache) is rebuilt in parallel, then the DiT and the
// PTv3 encoder of the official and the small preset run at each preset's point count (5000,
// 1000) on objects of four parts, at batch 8 and 1 (eval forwards; train-mode forward,
// backward and AdamW step), on two threads with their own devices (contexts), so that the
// programs and the driver's kernel compiles (one per local size and grid class: device.cpp's
// launch) of a first `rpf sample`, `train`, `pretrain`, `assemble` or `register` come from the
// caches. Progress bar; summary with the launch variants that were new to the cache.
#include <CLI/CLI.hpp>
#include <algorithm>
#include <atomic>
#include <cstdio>
#include <cmath>
#include <exception>
#include <mutex>
#include <random>
#include <thread>

#include "host/autograd.hpp"
#include "host/autograd_ops.hpp"
#include "host/cli/command.hpp"
#include "host/device.hpp"
#include "host/progress.hpp"
#include "model/encoder/ptv3/config.hpp"
#include "model/encoder/ptv3/encoder.hpp"
#include "model/encoder/ptv3/inputs.hpp"
#include "model/flow/flow_model.hpp"

namespace {
using namespace rpf;

// Uniform points in a 0.4 cube (grid 0.02: a few points share voxels, as real scans do).
std::vector<float> cube_points(int64_t n, uint64_t seed) {
    std::mt19937_64 rng(seed);
    std::uniform_real_distribution<float> u(-0.2f, 0.2f);
    std::vector<float> v(static_cast<size_t>(n * 3));
    for (auto& x : v) x = u(rng);
    return v;
}

// Points of one object in four parts (34, 28, 22 and 16 % of n), as the bench and real
// assemblies split them.
std::vector<int64_t> four_parts(int64_t n) {
    std::vector<int64_t> c;
    for (double f : {0.34, 0.28, 0.22}) c.push_back(static_cast<int64_t>(std::llround(n * f)));
    c.push_back(n - c[0] - c[1] - c[2]);
    return c;
}

// One warm pass: a model of one preset at its point count on `batch` objects of four parts.
struct WarmPass {
    const char* model;  // "dit" or "ptv3"
    const char* preset;
    int64_t batch;
};

// One optimizer step (clipping and AdamW, as rpf train and pretrain take it).
void warm_step(ag::ParamStore& ps) {
    ag::AdamW opt(ps, ops::AdamWConfig{});
    opt.step(1e-4f, 1.0);
}

// A preset's DiT (one layer: the others build no new program and launch nothing new) forward,
// backward and optimizer step.
void warm_flow(Device& dev, const char* preset, int64_t B) {
    FlowConfig cfg = flow_preset(preset);
    cfg.num_layers = 1;
    ag::ParamStore ps;
    FlowModel model(dev, cfg, ps, 1);
    const int64_t N = cfg.num_points, T = B * N;
    FlowLayout L;
    L.batch = B;
    L.points = N;
    for (int64_t b = 0; b < B; ++b) {
        L.points_per_part.push_back(four_parts(N));
        L.anchor_parts.push_back({1, 0, 0, 0});
    }
    FlowInputs in;
    make_flow_layout_tensors(dev, L, in);
    in.batch = B;
    in.points = N;
    in.cond_coords = Tensor::from_host(dev, {T, 3}, cube_points(T, 1));
    in.cond_normals = Tensor::from_host(dev, {T, 3}, cube_points(T, 2));
    in.x_t = Tensor::from_host(dev, {T, 3}, cube_points(T, 3));
    in.timesteps = Tensor::from_host(dev, {B}, std::vector<float>(B, 0.5f));
    in.scales = Tensor::from_host(dev, {B}, std::vector<float>(B, 1.0f));
    std::vector<float> feat(static_cast<size_t>(T * cfg.in_dim), 0.1f);
    in.features = ag::leaf(Tensor::from_host(dev, {T, cfg.in_dim}, feat), "features");
    {  // sampling: forward only
        ag::Tape tape;
        tape.enabled = false;
        model.forward(tape, in)->value.to_host();
    }
    ag::Tape tape;
    ag::Var v = model.forward(tape, in);
    tape.backward(ag::mse_loss(tape, v, in.x_t));
    warm_step(ps);
    dev.finish();
}

// A preset's PTv3 encoder on `B` objects of the flow preset's point count: an eval-mode forward
// (sampling, assembly, registration) and a train-mode forward, backward and optimizer step.
void warm_ptv3(Device& dev, const char* preset, int64_t B) {
    ag::ParamStore ps;
    Ptv3Encoder enc(dev, ps, ptv3_preset(preset), "", 1);
    const int64_t N = flow_preset(preset).num_points;
    EncoderInputs in = encoder_inputs_from_host(dev, B, N, cube_points(B * N, 4),
                                                cube_points(B * N, 5),
                                                std::vector<std::vector<int64_t>>(B, four_parts(N)));
    {
        enc.set_training(false);
        ag::Tape tape;
        tape.enabled = false;
        enc.encode(tape, in)->value.to_host();
    }
    enc.set_training(true);
    ag::Tape tape;
    ag::Var f = enc.encode(tape, in);
    tape.backward(ag::mse_loss(tape, f, Tensor::zeros(dev, f->value.shape())));
    warm_step(ps);
    dev.finish();
}

void run_pass(Device& dev, const WarmPass& p) {
    if (std::string(p.model) == "dit") warm_flow(dev, p.preset, p.batch);
    else warm_ptv3(dev, p.preset, p.batch);
}

// What a first `rpf sample`, `assemble`, `register` (batch 1), `train` and `pretrain` (their
// default batch 8) meet, for the official and the small preset.
const std::vector<WarmPass>& warm_passes() {
    static const std::vector<WarmPass> passes = {
        {"ptv3", "official", 8}, {"dit", "official", 8}, {"ptv3", "official", 1},
        {"dit", "official", 1},  {"ptv3", "small", 8},   {"dit", "small", 8},
        {"ptv3", "small", 1},    {"dit", "small", 1}};
    return passes;
}

int warm(int device_index, int threads, const std::vector<std::string>& presets) {
    Device dev(device_index);
    const auto known = dev.known_programs();
    std::vector<WarmPass> passes;
    for (const auto& p : warm_passes())
        if (std::find(presets.begin(), presets.end(), p.preset) != presets.end())
            passes.push_back(p);
    const int steps = static_cast<int>(known.size() + passes.size());
    ProgressBar bar("warm " + dev.info().name, steps, "steps");
    dev.prebuild(known, threads, [&](int done, int) { bar.update(done, "programs built before"); });
    const int before_compiled = dev.programs_compiled();
    // The model passes: two threads, each with its own device (context), taking the next pass;
    // errors reported after.
    std::atomic<int> done{static_cast<int>(known.size())}, next{0}, variants{0}, fresh{0};
    std::mutex mu;
    std::string error;
    auto worker = [&] {
        Device d(dev.info().index);
        for (size_t i; (i = next++) < passes.size();) {
            try {
                run_pass(d, passes[i]);
            } catch (const std::exception& e) {
                std::lock_guard<std::mutex> lock(mu);
                if (error.empty())
                    error = std::string(passes[i].model) + " " + passes[i].preset + " batch " +
                            std::to_string(passes[i].batch) + ": " + e.what();
            }
            ++done;
        }
        variants += d.launch_variants();
        fresh += d.new_launch_variants();
    };
    std::thread a(worker), b(worker);
    while (done < steps) {
        bar.update(done, "DiT and PTv3 passes (batch 8, 1)");
        std::this_thread::sleep_for(std::chrono::milliseconds(200));
    }
    a.join();
    b.join();
    bar.update(done, "DiT and PTv3 passes (batch 8, 1)");  // the last step, before the summary
    if (!error.empty()) throw Error("rpf devices --warm: " + error);
    const auto after = Device(dev.info().index).known_programs();
    bar.finish(detail::concat_message(known.size(), " known programs (", before_compiled,
                                      " compiled from source), ", after.size(),
                                      " programs in the manifest now; ", fresh.load(),
                                      " new kernel launch variants of ", variants.load()));
    return 0;
}

int cmd_devices(int argc, char** argv) {
    CLI::App app{"List OpenCL platforms and devices; --warm fills a device's program caches"};
    bool json = false, do_warm = false;
    int device_index = -1, threads = 0;
    app.add_flag("--json", json, "print one JSON object");
    app.add_flag("--warm", do_warm,
                 "build every program this device needs ahead of time (parallel, cached)");
    app.add_option("--device", device_index, "device index for --warm (default: as rpf picks)");
    app.add_option("--threads", threads, "parallel program builds for --warm (default: cores)");
    std::vector<std::string> presets = {"official", "small"};
    app.add_option("--preset", presets, "presets --warm runs (default: official small)")
        ->check(CLI::IsMember({"official", "small"}));
    try {
        app.parse(argc, argv);
    } catch (const CLI::ParseError& e) {
        return app.exit(e);
    }
    if (do_warm) return warm(device_index, threads, presets);
    auto devs = rpf::list_devices();
    if (devs.empty())
        throw rpf::Error("no OpenCL device found (install pocl-opencl-icd or a GPU ICD)");
    int def = rpf::default_device_index();
    if (json) {
        std::printf("{\"default\":%d,\"devices\":[", def);
        for (size_t i = 0; i < devs.size(); ++i) {
            const auto& d = devs[i];
            std::printf(
                "%s{\"index\":%d,\"platform\":\"%s\",\"name\":\"%s\",\"type\":\"%s\","
                "\"global_mem_bytes\":%llu,\"compute_units\":%u}",
                i ? "," : "", d.index, d.platform.c_str(), d.name.c_str(),
                d.is_gpu   ? "gpu"
                : d.is_cpu ? "cpu"
                           : "other",
                static_cast<unsigned long long>(d.global_mem_bytes), d.compute_units);
        }
        std::printf("]}\n");
        return 0;
    }
    std::string last_platform;
    for (const auto& d : devs) {
        if (d.platform != last_platform) {
            std::printf("platform: %s (%s)\n", d.platform.c_str(), d.platform_version.c_str());
            last_platform = d.platform;
        }
        std::printf(
            "  [%d]%s %s  type=%s  compute_units=%u  global_mem=%.2f GiB  max_alloc=%.2f GiB"
            "  local_mem=%llu KiB  driver=%s\n",
            d.index, d.index == def ? "*" : " ", d.name.c_str(),
            d.is_gpu   ? "gpu"
            : d.is_cpu ? "cpu"
                       : "other",
            d.compute_units, d.global_mem_bytes / 1073741824.0, d.max_alloc_bytes / 1073741824.0,
            static_cast<unsigned long long>(d.local_mem_bytes / 1024), d.driver_version.c_str());
    }
    std::printf(
        "(* = default; choose with --device N or RPF_DEVICE=N; rpf devices --warm fills the "
        "program caches ahead of a first run)\n");
    return 0;
}
}  // namespace

RPF_COMMAND("devices", "list OpenCL platforms and devices (--warm: build their programs ahead)",
            cmd_devices);
