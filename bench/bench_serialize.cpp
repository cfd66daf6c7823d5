// Serialization benchmark (`rpf-bench serialize`): PTv3 stage-0 serialization on the device --
// grid coordinates, the four curve codes and the stable radix sort of every row (plus the
// object-count read-back) -- for 1, 8 and 40 objects of 5000 points (points on a unit sphere
// per object, grid 0.02, depth 7), against a CPU std::stable_sort of (code, index) std::pairs
// of the same four rows in the same process (single thread). Also the sort alone, the k=5 and
// k=3 neighbour tables (k=3 also cut out of the k=5 one) and one pooling step (no baseline).
// Minimum over rounds; JSON lines.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include "bench/bench_util.hpp"
#include "bench/registry.hpp"
#include "host/ops/serialize.hpp"
#include "tests/op_cases.hpp"

namespace rpf::bench {

namespace {

template <class F>
std::pair<double, double> time_min(int reps, F f) {  // (first, min over reps), ms
    double t0 = now_s();
    f();
    double first = (now_s() - t0) * 1e3, best = 1e30;
    for (int r = 0; r < reps; ++r) {
        pause_ms(50);
        t0 = now_s();
        f();
        best = std::min(best, (now_s() - t0) * 1e3);
    }
    return {first, best};
}

}  // namespace

int bench_serialize(int argc, char** argv) {
    int reps = 5, device_index = -1;
    std::vector<int> batches;
    for (int i = 1; i < argc; ++i) {
        std::string a = argv[i];
        if (a == "--reps" && i + 1 < argc) reps = std::max(1, std::atoi(argv[++i]));
        else if (a == "--device" && i + 1 < argc) device_index = std::atoi(argv[++i]);
        else if (a == "--batch" && i + 1 < argc)
            batches.push_back(std::max(1, std::atoi(argv[++i])));
        else
            RPF_CHECK(false, "serialize bench: unknown option '", a,
                      "' (options: --batch B (objects of 5000 points), --reps N, --device N)");
    }
    // the cases of tests/op_cases.hpp (the test runs the same clouds); --batch B instead runs
    // B objects of 5000 points at grid 0.02
    std::vector<cases::Serialize> runs;
    for (int b : batches) runs.push_back({"batch", b, 5000, 0.02f});
    if (runs.empty()) runs = cases::serialize();
    Device dev(device_index);
    const std::vector<ops::CurveOrder> orders = ops::default_curve_orders();
    const std::vector<int> perm = {0, 1, 2, 3};
    int rc = 0;
    for (const cases::Serialize& c : runs) {
        const int b = c.objects;
        const int64_t per = c.per_object;
        const int64_t n = per * b;
        std::vector<float> pts = cases::sphere_points(n, 1000 + b);
        std::vector<int32_t> obj(n);
        for (int64_t i = 0; i < n; ++i) obj[i] = static_cast<int32_t>(i / per);
        Tensor coord = Tensor::from_host(dev, {n, 3}, pts);
        Tensor tobj = Tensor::from_host_i32(dev, {n}, obj);
        ops::Serialization s;
        ops::GridCoords g;
        auto [first, ms] = time_min(reps, [&] {
            g = ops::grid_coords(coord, c.grid);
            s = ops::serialize(g, tobj, orders, perm);
            dev.finish();
        });
        // baseline: the same four rows as (code, index) pairs through std::stable_sort
        std::vector<int64_t> code = s.code.to_host_i64();
        std::vector<std::pair<int64_t, int32_t>> pairs(n);
        std::vector<int32_t> base_order(4 * n);
        auto [bfirst, bms] = time_min(reps, [&] {
            for (int k = 0; k < 4; ++k) {
                for (int64_t i = 0; i < n; ++i) pairs[i] = {code[k * n + i], int32_t(i)};
                std::stable_sort(pairs.begin(), pairs.end());
                for (int64_t i = 0; i < n; ++i) base_order[k * n + i] = pairs[i].second;
            }
        });
        (void)bfirst;
        const bool ok = s.order.to_host_i32() == base_order;
        if (!ok) rc = 1;
        const int bits = 3 * s.depth + (b > 1 ? 64 - __builtin_clzll(uint64_t(b - 1)) : 0);
        auto line = [&](const char* what, double t, double t_first, double base) {
            std::printf(
                "{\"bench\":\"serialize\",\"case\":\"%s-%lld\",\"points\":%lld,"
                "\"objects\":%d,\"rows\":4,\"depth\":%d,\"key_bits\":%d,"
                "\"device\":\"%s\",\"ms\":%.3f,\"points_per_s\":%.4g,\"first_ms\":%.3f,",
                what, (long long)n, (long long)n, b, s.depth, bits, dev.info().name.c_str(), t,
                n / (t * 1e-3), t_first);
            if (base > 0)
                std::printf(
                    "\"baseline\":\"std::stable_sort of 4 rows of (code, index) pairs, "
                    "1 thread\",\"baseline_ms\":%.3f,\"ratio\":%.3f,",
                    base, base / t);
            else std::printf("\"baseline\":\"none\",");
            std::printf("\"stat\":\"min of %d rounds\",\"ok\":%s}\n", reps, ok ? "true" : "false");
            std::fflush(stdout);
        };
        line("codes+sort", ms, first, bms);
        auto [sfirst, sms] = time_min(reps, [&] {
            ops::SortResult r = ops::radix_sort_rows(s.code, bits);
            dev.finish();
        });
        line("sort", sms, sfirst, bms);
        for (int kernel : {5, 3}) {
            auto [nf, nms] = time_min(reps, [&] {
                Tensor t = ops::neighbour_table(s, g.grid, tobj, kernel);
                dev.finish();
            });
            line(kernel == 5 ? "nbr125" : "nbr27", nms, nf, 0);
        }
        {
            Tensor t5 = ops::neighbour_table(s, g.grid, tobj, 5);
            auto [f3, ms3] = time_min(reps, [&] {
                Tensor t = ops::neighbour_table_inner3(t5);
                dev.finish();
            });
            line("nbr27-from-125", ms3, f3, 0);
        }
        auto [pf, pms] = time_min(reps, [&] {
            ops::Pooling p = ops::serialized_pool(s, g.grid, tobj, orders, perm);
            dev.finish();
        });
        line("pool", pms, pf, 0);
    }
    return rc;
}

RPF_BENCH("serialize", "PTv3 grid + curve codes + stable radix sort vs std::stable_sort",
          bench_serialize);

}  // namespace rpf::bench
