// `rpf-bench data` (see bench_data.hpp): JSON lines, one per case. In-memory cases use
// generated objects (2-part cylinders, 8-part fractured torus) so the bench needs no files.
#include "bench/bench_data.hpp"

#include <time.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <stdexcept>
#include <string>
#include <vector>

#include "bench/registry.hpp"
#include "datasets/generators.hpp"
#include "datasets/loader.hpp"
#include "datasets/pipeline.hpp"
#include "datasets/tools.hpp"

using namespace rpf::data;

namespace rpf::bench {
namespace {

using clk = std::chrono::steady_clock;

double thread_cpu_s() {
    timespec ts;
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
    return double(ts.tv_sec) + 1e-9 * double(ts.tv_nsec);
}

// Runs fn(i) for at least `seconds` of this thread's CPU time; returns CPU ms per call (the
// one-core cost, robust against other processes sharing the cores) and wall ms per call.
template <typename F>
std::pair<double, double> time_per_call(double seconds, F&& fn) {
    fn(0);  // warm-up
    size_t n = 0;
    const double c0 = thread_cpu_s();
    const auto t0 = clk::now();
    double el = 0;
    do {
        fn(++n);
        el = thread_cpu_s() - c0;
    } while (el < seconds);
    const double wall = std::chrono::duration<double>(clk::now() - t0).count();
    return {1e3 * el / double(n), 1e3 * wall / double(n)};
}

PartMesh torus(double R, double r, int nu, int nv) {
    PartMesh m;
    for (int i = 0; i < nu; ++i)
        for (int j = 0; j < nv; ++j) {
            const double u = 2 * M_PI * i / nu, v = 2 * M_PI * j / nv;
            m.vertices.insert(m.vertices.end(),
                              {float((R + r * std::cos(v)) * std::cos(u)),
                               float((R + r * std::cos(v)) * std::sin(u)), float(r * std::sin(v))});
        }
    auto id = [&](int i, int j) { return (i % nu) * nv + (j % nv); };
    for (int i = 0; i < nu; ++i)
        for (int j = 0; j < nv; ++j)
            m.faces.insert(m.faces.end(), {id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j),
                                           id(i + 1, j + 1), id(i, j + 1)});
    return m;
}

void emit_pipeline_case(const std::string& name, const std::vector<ObjectData>& objs, UpAxis up,
                        int points, double seconds, bool overlap) {
    PipelineOptions even, uni;
    even.num_points = uni.num_points = points;
    even.train = uni.train = true;
    even.compute_overlap = uni.compute_overlap = overlap;
    uni.even_sampling = false;
    const auto [ms, wall] = time_per_call(seconds, [&](size_t i) {
        make_sample(objs[i % objs.size()], even, up, derive_seed(1, i));
    });
    const auto [base, base_wall] = time_per_call(
        seconds, [&](size_t i) { make_sample(objs[i % objs.size()], uni, up, derive_seed(1, i)); });
    (void)base_wall;
    std::printf(
        "{\"bench\":\"data\",\"case\":\"%s/%dpts%s\",\"threads\":1,\"ms\":%.4f,\"wall_ms\":%.4f,"
        "\"objects_per_s\":%.1f,\"baseline\":\"uniform_sampling\",\"baseline_ms\":%.4f,\"ratio\":%."
        "3f}\n",
        name.c_str(), points, overlap ? "+overlap" : "", ms, wall, 1e3 / ms, base, base / ms);
    std::fflush(stdout);
}

}  // namespace

int bench_data(int argc, char** argv) {
    std::string data_root;
    int points = 5000, workers = 2;
    double seconds = 1.0;
    for (int i = 1; i < argc; ++i) {
        const std::string a = argv[i];
        auto val = [&]() -> std::string {
            if (i + 1 >= argc) throw std::invalid_argument("data bench: " + a + " needs a value");
            return argv[++i];
        };
        if (a == "--data") data_root = val();
        else if (a == "--points") points = std::atoi(val().c_str());
        else if (a == "--seconds") seconds = std::atof(val().c_str());
        else if (a == "--workers") workers = std::atoi(val().c_str());
        else throw std::invalid_argument("data bench: unknown option '" + a + "'");
    }
    // in-memory objects
    Rng rng(7);
    std::vector<ObjectData> cyl, frac;
    for (int i = 0; i < 16; ++i)
        cyl.push_back(make_cut_cylinder(rng.uniform(0.2, 1.0), rng.uniform(0.2, 1.0),
                                        CylinderCut::Horizontal, rng));
    const PartMesh t = torus(1.0, 0.35, 48, 24);
    for (int i = 0; i < 4; ++i) frac.push_back(fracture_mesh(t, 8, rng));
    emit_pipeline_case("cylinders-2parts", cyl, UpAxis::Y, points, seconds, false);
    emit_pipeline_case("torus-fracture-8parts", frac, UpAxis::Y, points, seconds, false);
    emit_pipeline_case("torus-fracture-8parts", frac, UpAxis::Y, points, seconds, true);
    // real datasets: pipeline only (objects pre-loaded)
    if (!data_root.empty()) {
        auto sets = open_data_root(data_root, {}, {"val", OnBad::Skip});
        for (auto& d : sets) {
            if (!d->size()) continue;
            std::vector<ObjectData> objs;
            for (size_t i = 0; i < d->size(); ++i) objs.push_back(d->load(i));
            emit_pipeline_case(d->name(), objs, d->up_axis(), points, seconds, false);
        }
    }
    // loader (read from disk + pipeline + collate), 0 vs N workers: a temporary PLY dataset of
    // 64 fractured tori (8 parts each)
    char tmpl[] = "/tmp/rpf_bench_data_XXXXXX";
    if (!mkdtemp(tmpl)) throw std::runtime_error("data bench: mkdtemp failed");
    const std::string tmp = tmpl;
    {
        auto w = make_dataset_writer(tmp, "tori", "ply");
        std::vector<std::string> keys;
        for (int i = 0; i < 64; ++i) {
            const std::string key = "tori/t" + std::to_string(i) + "/0";
            w->add_object(key, frac[size_t(i) % frac.size()]);
            keys.push_back(key);
        }
        w->finish({}, keys);
    }
    auto sets = open_data_root(tmp, {}, {"val", OnBad::Fail});
    for (int w : {0, workers}) {
        LoaderOptions lo;
        lo.batch_size = 8;
        lo.num_workers = w;
        lo.keep_samples = false;
        lo.pipeline.num_points = points;
        lo.pipeline.train = true;
        DataLoader loader(sets, lo);
        size_t objects = 0;
        const auto t0 = clk::now();
        double el = 0;
        for (uint64_t epoch = 0; el < seconds; ++epoch) {
            loader.start_epoch(epoch);
            Batch b;
            while (loader.next(b)) objects += size_t(b.B);
            el = std::chrono::duration<double>(clk::now() - t0).count();
        }
        std::printf(
            "{\"bench\":\"data\",\"case\":\"loader/%s/%dpts/"
            "workers=%d\",\"threads\":%d,\"ms\":%.4f,"
            "\"objects_per_s\":%.1f,\"baseline\":\"none\",\"timing\":\"wall\"}\n",
            "tori-8parts-ply", points, w, std::max(1, w), 1e3 * el / double(objects),
            double(objects) / el);
        std::fflush(stdout);
    }
    std::filesystem::remove_all(tmp);
    return 0;
}

}  // namespace rpf::bench

RPF_BENCH("data", "data pipeline objects/s (5000-point samples, one core) and the threaded loader",
          rpf::bench::bench_data);
