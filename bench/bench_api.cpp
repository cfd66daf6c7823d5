// `rpf-bench api`: what the library boundary costs. Line "capi": an rpf_assemble call (C API,
// librpf.so) against the in-process C++ pipeline call it wraps (model/infer/pipeline.hpp,
// assemble_parts) on the same parts, options and seed, each on its own model and device
// (both OpenCL contexts on the same device), alternated call by call so that both see the same
// load. Line "python" (when /usr/bin/python3 with numpy is there): rpfcl's Model.assemble against
// the bare ctypes call of rpf_assemble with prepared arguments, in one Python process. Each line
// gives the medians, the difference and the spread (median absolute deviation) of the baseline:
// an overhead inside the spread is noise.
#include <cmath>
#include <cstdio>
#include <fstream>
#include <random>
#include <string>

#include "bench/bench_util.hpp"
#include "bench/registry.hpp"
#include "host/device.hpp"
#include "model/infer/pipeline.hpp"
#include "rpf/rpf.hpp"

namespace {
using namespace rpf;

double mad(const std::vector<double>& v) {
    const double m = bench::median(v);
    std::vector<double> d;
    for (double x : v) d.push_back(std::fabs(x - m));
    return bench::median(d);
}

double load_average() {
    std::ifstream f("/proc/loadavg");
    double l = -1;
    f >> l;
    return f ? l : -1;
}

int bench_api(int argc, char** argv) {
    int repeats = 15, steps = 2, points_per_part = 400;
    for (int i = 1; i < argc; ++i) {
        std::string a = argv[i];
        auto val = [&]() -> int {
            if (i + 1 >= argc) throw Error("rpf-bench api: " + a + " needs a value");
            return std::stoi(argv[++i]);
        };
        if (a == "--repeats") repeats = val();
        else if (a == "--steps") steps = val();
        else if (a == "--points") points_per_part = val();
        else {
            std::printf("rpf-bench api [--repeats R] [--steps S] [--points per part]\n");
            return a == "--help" ? 0 : 2;
        }
    }
    const std::string ckpt =
        std::string(RPF_SOURCE_DIR) + "/model/weights/" + kDefaultAssemblyModel;
    // two parts of a noisy sphere split at y = 0
    std::mt19937_64 g(1);
    std::normal_distribution<float> nd;
    std::vector<float> pts;
    for (int i = 0; i < 2 * points_per_part; ++i) {
        float v[3] = {nd(g), nd(g), nd(g)};
        const float n = std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
        v[1] = std::fabs(v[1]) * (i < points_per_part ? -1.f : 1.f);
        for (float c : v) pts.push_back(c / n + (i < points_per_part ? 0.f : 0.5f));
    }
    std::vector<int64_t> sizes = {points_per_part, points_per_part};

    Device dev;
    InferenceModel im = load_inference_model(dev, ckpt);
    AssembleOptions o;
    o.steps = steps;
    o.seed = 3;
    data::ObjectData obj = parts_from_arrays(pts.data(), nullptr, sizes.data(), 2);

    api::Context ctx;
    api::Model cm(ctx, ckpt);
    api::AssembleParams p;
    p.n_steps = steps;
    p.seed = 3;

    // warm both (kernel builds, buffer pools)
    assemble_parts(im, obj, o);
    cm.assemble(pts, sizes, p);
    std::vector<double> cpp, capi;
    double check = 0;
    for (int r = 0; r < repeats; ++r) {
        double t0 = bench::now_s();
        // the C++ caller builds its parts from the same arrays, as the C API does
        AssemblyResult a =
            assemble_parts(im, parts_from_arrays(pts.data(), nullptr, sizes.data(), 2), o);
        double t1 = bench::now_s();
        api::Result b = cm.assemble(pts, sizes, p);
        double t2 = bench::now_s();
        cpp.push_back(1e3 * (t1 - t0));
        capi.push_back(1e3 * (t2 - t1));
        check = std::max(check, std::fabs(a.hypotheses[0].score - b.score(0)));
    }
    std::printf(
        "{\"bench\":\"api\",\"case\":\"capi\",\"device\":\"%s\",\"points\":%d,\"steps\":%d,"
        "\"repeats\":%d,\"cpp_ms\":%.3f,\"capi_ms\":%.3f,\"overhead_ms\":%.3f,"
        "\"cpp_mad_ms\":%.3f,\"same_result\":%s,\"load1\":%.2f}\n",
        dev.description().c_str(), 2 * points_per_part, steps, repeats, bench::median(cpp),
        bench::median(capi), bench::median(capi) - bench::median(cpp), mad(cpp),
        check == 0 ? "true" : "false", load_average());
    std::fflush(stdout);

    // Python over C, in one Python process
    const std::string py = std::string(RPF_SOURCE_DIR) + "/bench/bench_api.py";
    const std::string cmd =
        "RPF_LIBRARY=" + std::string(RPF_LIBRARY_FILE) + " PYTHONPATH=" + RPF_SOURCE_DIR +
        "/host/capi/python /usr/bin/python3 " + py + " " + ckpt + " " + std::to_string(repeats) +
        " " + std::to_string(steps) + " " + std::to_string(points_per_part) + " 2>&1";
    if (std::system("/usr/bin/python3 -c 'import numpy' 2>/dev/null") == 0) {
        std::fflush(stdout);
        return std::system(cmd.c_str()) == 0 ? 0 : 1;
    }
    std::printf(
        "{\"bench\":\"api\",\"case\":\"python\",\"skipped\":\"no /usr/bin/python3 with numpy\"}\n");
    return 0;
}

}  // namespace

RPF_BENCH("api", "C API call vs in-process C++ call; Python (rpfcl) vs C call", bench_api);
