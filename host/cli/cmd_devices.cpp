// `rpf devices`: lists OpenCL platforms and devices with memory and compute units, marking the
// one rpf would pick by default (RPF_DEVICE, else first GPU, else first CPU). With --warm it
// fills the program caches of one device ahead of time: every program this device has built
// before (the manifest beside the program cache) is rebuilt in parallel, then a forward and
// backward of the DiT and of the PTv3 encoder of the official and the small preset, at each
// preset's point count (5000, 1000), run on their own threads (and devices), so that the
// programs and the driver's kernel compiles (one per work-group size: device.cpp's launch)
// of a first `rpf sample`, `train` or `assemble` come from the caches. Progress bar; summary.
#include <CLI/CLI.hpp>
#include <atomic>
#include <cstdio>
#include <exception>
#include <random>
#include <thread>

#include "host/autograd_ops.hpp"
#include "host/cli/command.hpp"
#include "host/device.hpp"
#include "host/progress.hpp"
#include "model/encoder/ptv3/config.hpp"
#include "model/encoder/ptv3/encoder.hpp"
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

// One forward and backward of a preset's DiT (one layer: the others build no new program) on
// one object of the preset's point count in two parts.
void warm_flow(int device_index, const char* preset) {
    Device dev(device_index);
    FlowConfig cfg = flow_preset(preset);
    cfg.num_layers = 1;
    ag::ParamStore ps;
    FlowModel model(dev, cfg, ps, 1);
    const int64_t N = cfg.num_points;
    FlowLayout L;
    L.batch = 1;
    L.points = N;
    L.points_per_part = {{N * 5 / 8, N - N * 5 / 8}};
    L.anchor_parts = {{1, 0}};
    FlowInputs in;
    make_flow_layout_tensors(dev, L, in);
    in.batch = 1;
    in.points = N;
    auto pts = cube_points(N, 1);
    in.cond_coords = Tensor::from_host(dev, {N, 3}, pts);
    in.cond_normals = Tensor::from_host(dev, {N, 3}, cube_points(N, 2));
    in.x_t = Tensor::from_host(dev, {N, 3}, cube_points(N, 3));
    in.timesteps = Tensor::from_host(dev, {1}, {0.5f});
    in.scales = Tensor::from_host(dev, {1}, {1.0f});
    std::vector<float> feat(static_cast<size_t>(N * cfg.in_dim), 0.1f);
    in.features = ag::leaf(Tensor::from_host(dev, {N, cfg.in_dim}, feat), "features");
    ag::Tape tape;
    ag::Var v = model.forward(tape, in);
    tape.backward(ag::mse_loss(tape, v, in.x_t));
    dev.finish();
}

// One eval-mode forward and backward of a preset's PTv3 encoder on one object of the flow
// preset's point count.
void warm_ptv3(int device_index, const char* preset) {
    Device dev(device_index);
    ag::ParamStore ps;
    Ptv3Encoder enc(dev, ps, ptv3_preset(preset), "", 1);
    enc.set_training(false);
    const int64_t N = flow_preset(preset).num_points;
    EncoderInputs in;
    in.coords = Tensor::from_host(dev, {N, 3}, cube_points(N, 4));
    in.normals = Tensor::from_host(dev, {N, 3}, cube_points(N, 5));
    in.object_segments = ops::attention_segments(dev, {0, static_cast<int32_t>(N)});
    in.part_segments = in.object_segments;
    in.batch = 1;
    in.points = N;
    ag::Tape tape;
    ag::Var f = enc.encode(tape, in);
    tape.backward(ag::mse_loss(tape, f, Tensor::zeros(dev, f->value.shape())));
    dev.finish();
}

int warm(int device_index, int threads) {
    Device dev(device_index);
    const auto known = dev.known_programs();
    const int steps = static_cast<int>(known.size()) + 4;
    ProgressBar bar("warm " + dev.info().name, steps, "programs");
    dev.prebuild(known, threads, [&](int done, int) { bar.update(done, "programs built before"); });
    const int before_compiled = dev.programs_compiled();
    // The model passes: their own devices (contexts) on two threads, errors reported after.
    std::atomic<int> done{static_cast<int>(known.size())};
    std::string errors[2];
    auto run = [&](int i, void (*fn)(int, const char*)) {
        for (const char* preset : {"official", "small"}) {
            try {
                fn(device_index < 0 ? dev.info().index : device_index, preset);
            } catch (const std::exception& e) {
                if (errors[i].empty()) errors[i] = std::string(preset) + ": " + e.what();
            }
            ++done;
        }
    };
    std::thread a(run, 0, warm_flow), b(run, 1, warm_ptv3);
    while (done < steps) {
        bar.update(done, "DiT and PTv3 forward + backward (official, small)");
        std::this_thread::sleep_for(std::chrono::milliseconds(200));
    }
    a.join();
    b.join();
    for (const auto& e : errors)
        if (!e.empty()) throw Error("rpf devices --warm: " + e);
    const auto after = Device(dev.info().index).known_programs();
    bar.finish(detail::concat_message(known.size(), " known programs (", before_compiled,
                                      " compiled from source), ", after.size(),
                                      " programs in the manifest now"));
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
    try {
        app.parse(argc, argv);
    } catch (const CLI::ParseError& e) {
        return app.exit(e);
    }
    if (do_warm) return warm(device_index, threads);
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
