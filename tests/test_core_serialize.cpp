// PTv3 serialization ops against the plain C++ references of tests/ref/serialize_ref.hpp: grid
// coordinates (fp32 true division, batch-global min, depth), the four curve orders at depths
// 0..16, Hilbert properties (bijection, face adjacency, self-similarity), the stable radix sort
// vs std::stable_sort (duplicates, odd sizes, batched rows), serialize() with a row
// permutation, patch layout vs the official loop, the R1 neighbour table vs a voxel map,
// serialized pooling vs the unique/argsort route (two chained stages), bad input, and the
// team's golden file when present.
#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <numeric>
#include <random>
#include <set>

#include <nlohmann/json.hpp>
#include "host/ops/serialize.hpp"

#include "host/safetensors.hpp"
#include "tests/op_cases.hpp"
#include "tests/ref/serialize_ref.hpp"
#include "tests/ref_support.hpp"

using namespace rpf;
using ops::CurveOrder;
using I32 = std::vector<int32_t>;
using I64 = std::vector<int64_t>;

namespace {

// Points of `counts.size()` objects: blobs of random extent (in cells of `gs`), some points
// snapped to exact cell multiples and some repeated voxels (duplicates).
struct Cloud {
    std::vector<float> coord;
    I32 object;
};
Cloud make_cloud(const std::vector<int>& counts, float extent, uint64_t seed) {
    std::mt19937_64 rng(seed);
    std::uniform_real_distribution<float> u(0.0f, 1.0f);
    Cloud c;
    for (size_t i = 0; i < counts.size(); ++i) {
        float cx = u(rng) * extent * 0.3f, cy = u(rng) * extent * 0.3f, cz = u(rng) * extent * 0.3f;
        for (int p = 0; p < counts[i]; ++p) {
            float x = cx + u(rng) * extent * 0.7f, y = cy + u(rng) * extent * 0.7f,
                  z = cz + u(rng) * extent * 0.7f;
            if (p > 0 && rng() % 5 == 0) {  // duplicate the previous point's neighbourhood
                size_t q = c.coord.size() - 3;
                x = c.coord[q] + u(rng) * 1e-4f, y = c.coord[q + 1], z = c.coord[q + 2];
            }
            if (rng() % 7 == 0) x = std::round(x * 50.0f) / 50.0f;  // on a cell boundary
            c.coord.insert(c.coord.end(), {x, y, z});
            c.object.push_back(static_cast<int32_t>(i));
        }
    }
    return c;
}

I32 random_grid(size_t n, int depth, std::mt19937_64& rng) {
    I32 g(3 * n);
    uint32_t lim = 1u << depth;
    for (auto& v : g) v = static_cast<int32_t>(depth == 0 ? 0 : rng() % lim);
    return g;
}

I32 sorted_objects(size_t n, int nobj, std::mt19937_64& rng) {
    I32 o(n);
    for (auto& v : o) v = static_cast<int32_t>(rng() % nobj);
    std::sort(o.begin(), o.end());
    return o;
}

template <class V>
V row(const V& v, int64_t k, int64_t n) {  // row k of a row-major (R, n) array
    return V(v.begin() + k * n, v.begin() + (k + 1) * n);
}

const std::vector<CurveOrder> kOrders = ops::default_curve_orders();

}  // namespace

TEST_CASE("serialize: grid coordinates (batch-global min, fp32 true division, depth)") {
    Device& dev = test::device();
    for (float extent : {0.01f, 0.3f, 1.0f, 2.5f}) {
        CAPTURE(extent);
        Cloud c = make_cloud({300, 1, 517}, extent, 11 + int(extent * 10));
        for (auto& v : c.coord) v -= 0.4f * extent;  // negative coordinates too
        const int64_t n = c.object.size();
        Tensor t = test::at_offset(dev, {n, 3}, c.coord);
        ops::GridCoords g = ops::grid_coords(t, 0.02f);
        ref::RefGrid r = ref::grid_coords(c.coord, 0.02f);
        CHECK(g.grid.to_host_i32() == r.grid);
        CHECK(g.depth == r.depth);
        CHECK(g.max_g == r.max_g);
        CHECK(g.depth == ref::bit_length(uint64_t(r.max_g)));
    }
    {  // division, not multiplication: x = 0.06f - 0 gives 0.06f / 0.02f = 3 (0.06f * 50 != 3)
        std::vector<float> p = {0, 0, 0, 0.06f, 0.14f, 0.7f};
        ops::GridCoords g = ops::grid_coords(Tensor::from_host(dev, {2, 3}, p), 0.02f);
        ref::RefGrid r = ref::grid_coords(p, 0.02f);
        CHECK(g.grid.to_host_i32() == r.grid);
        CHECK(g.depth == r.depth);
    }
    {  // depth 16 is accepted, one more cell is not: the message names extent and grid size
        std::vector<float> p = {0, 0, 0, 65535.5f, 1, 2};
        ops::GridCoords g = ops::grid_coords(Tensor::from_host(dev, {2, 3}, p), 1.0f);
        CHECK(g.depth == 16);
        p[3] = 65536.0f;
        CHECK_THROWS_WITH_AS(ops::grid_coords(Tensor::from_host(dev, {2, 3}, p), 1.0f),
                             doctest::Contains("grid size 1"), Error);
        CHECK_THROWS_WITH_AS(ops::grid_coords(Tensor::from_host(dev, {2, 3}, p), 1.0f),
                             doctest::Contains("span 65536"), Error);
        p[4] = NAN;
        CHECK_THROWS_WITH_AS(ops::grid_coords(Tensor::from_host(dev, {2, 3}, p), 1.0f),
                             doctest::Contains("non-finite"), Error);
    }
    {  // all points in one voxel: depth 0
        std::vector<float> p = {1, 1, 1, 1.001f, 1, 1};
        ops::GridCoords g = ops::grid_coords(Tensor::from_host(dev, {2, 3}, p), 0.02f);
        CHECK(g.depth == 0);
    }
    CHECK_THROWS_WITH_AS(ops::grid_coords(Tensor::empty(dev, {0, 3}), 0.02f),
                         doctest::Contains("N == 0"), Error);
    CHECK_THROWS_AS(ops::grid_coords(Tensor::zeros(dev, {4, 3}), 0.0f), Error);
    CHECK_THROWS_AS(ops::grid_coords(Tensor::zeros(dev, {4, 2}), 0.02f), Error);
}

TEST_CASE("serialize: curve codes of the four orders at depths 0..16") {
    Device& dev = test::device();
    std::mt19937_64 rng(21);
    for (int depth = 0; depth <= 16; ++depth) {
        CAPTURE(depth);
        const size_t n = 777;
        const int nobj = depth == 16 ? 32000 : 5;  // 3*16 + 15 = 63 bits at depth 16
        I32 g = random_grid(n, depth, rng), obj = sorted_objects(n, nobj, rng);
        if (depth > 0) g[0] = g[1] = g[2] = int32_t((1u << depth) - 1);  // the extreme cell
        Tensor tg = Tensor::from_host_i32(dev, {int64_t(n), 3}, g);
        Tensor to = Tensor::from_host_i32(dev, {int64_t(n)}, obj);
        std::vector<CurveOrder> rows = {CurveOrder::kHilbert, CurveOrder::kZ,
                                        CurveOrder::kHilbertTrans, CurveOrder::kZTrans};
        I64 all = ops::encode_curves(tg, to, depth, rows).to_host_i64();
        for (size_t k = 0; k < rows.size(); ++k) {
            CAPTURE(ops::curve_order_name(rows[k]));
            I64 want = ref::encode(g, obj, depth, static_cast<int>(rows[k]));
            CHECK(row(all, k, n) == want);
            CHECK(ops::encode_curve(tg, to, depth, rows[k]).to_host_i64() == want);
        }
    }
    // the Morton layout itself: x is the top bit of each triplet
    CHECK(ref::morton_code(1, 0, 0, 1) == 4);
    CHECK(ref::morton_code(0, 1, 0, 1) == 2);
    CHECK(ref::morton_code(0, 0, 1, 2) == 1);
    CHECK(ref::morton_code(2, 0, 0, 2) == 32);
    for (const char* name : {"z", "z-trans", "hilbert", "hilbert-trans"})
        CHECK(std::string(ops::curve_order_name(ops::curve_order_from_name(name))) == name);
    CHECK_THROWS_WITH_AS(ops::curve_order_from_name("peano"), doctest::Contains("peano"), Error);
}

TEST_CASE("serialize: Hilbert properties (bijection, face adjacency, self-similarity)") {
    Device& dev = test::device();
    {  // depth 3: all 512 cells
        I32 g;
        for (int x = 0; x < 8; ++x)
            for (int y = 0; y < 8; ++y)
                for (int z = 0; z < 8; ++z) g.insert(g.end(), {x, y, z});
        Tensor tg = Tensor::from_host_i32(dev, {512, 3}, g);
        Tensor to = Tensor::zeros(dev, {512}, DType::I32);
        for (CurveOrder o : {CurveOrder::kHilbert, CurveOrder::kHilbertTrans}) {
            I64 h = ops::encode_curve(tg, to, 3, o).to_host_i64();
            std::vector<int> cell_of(512, -1);
            for (int p = 0; p < 512; ++p) {
                REQUIRE(h[p] >= 0);
                REQUIRE(h[p] < 512);
                CHECK(cell_of[h[p]] == -1);
                cell_of[h[p]] = p;
            }
            int adjacent = 0;
            for (int c = 0; c + 1 < 512; ++c) {
                int a = cell_of[c], b = cell_of[c + 1], d = 0;
                for (int ax = 0; ax < 3; ++ax) d += std::abs(g[3 * a + ax] - g[3 * b + ax]);
                adjacent += d == 1;
            }
            CHECK(adjacent == 511);
            CHECK(h[0] == 0);  // the curve starts at the origin
        }
    }
    // self-similarity: H_nb(p) >> 3 == H_{nb-1}(p >> 1), also for Z-order and the objects
    std::mt19937_64 rng(31);
    for (int depth = 1; depth <= 16; ++depth) {
        CAPTURE(depth);
        const size_t n = 500;
        I32 g = random_grid(n, depth, rng), obj = sorted_objects(n, 9, rng), gh(g);
        for (auto& v : gh) v >>= 1;
        Tensor to = Tensor::from_host_i32(dev, {int64_t(n)}, obj);
        I64 fine =
            ops::encode_curves(Tensor::from_host_i32(dev, {int64_t(n), 3}, g), to, depth, kOrders)
                .to_host_i64();
        I64 coarse = ops::encode_curves(Tensor::from_host_i32(dev, {int64_t(n), 3}, gh), to,
                                        depth - 1, kOrders)
                         .to_host_i64();
        for (auto& v : fine) v >>= 3;
        CHECK(fine == coarse);
    }
}

TEST_CASE("serialize: stable radix sort vs std::stable_sort") {
    Device& dev = test::device();
    std::mt19937_64 rng(41);
    struct Case {
        int64_t n;
        int bits;
        int distinct;  // 0: uniform over the bits; else that many distinct keys
    };
    const Case cases[] = {{1, 8, 0},       {7, 3, 0},          {93, 13, 4},    {513, 32, 0},
                          {513, 20, 2},    {5000, 24, 50},     {5000, 63, 0},  {5000, 9, 0},
                          {200000, 32, 0}, {200000, 30, 1000}, {200000, 0, 0}, {4096, 40, 3}};
    for (const Case& c : cases) {
        CAPTURE(c.n);
        CAPTURE(c.bits);
        CAPTURE(c.distinct);
        const uint64_t mask = c.bits == 0 ? 0 : (c.bits >= 64 ? ~0ull : (1ull << c.bits) - 1);
        I64 pool_keys;
        for (int i = 0; i < c.distinct; ++i) pool_keys.push_back(int64_t(rng() & mask));
        I64 keys(c.n);
        for (auto& k : keys) k = c.distinct ? pool_keys[rng() % c.distinct] : int64_t(rng() & mask);
        if (c.bits > 0) keys[0] = int64_t(mask);  // the largest key
        ops::SortResult r = ops::radix_sort_stable(Tensor::from_host_i64(dev, {c.n}, keys), c.bits);
        I32 want = ref::stable_argsort(keys);
        I64 sorted_want(c.n);
        for (int64_t j = 0; j < c.n; ++j) sorted_want[j] = keys[want[j]];
        CHECK(r.order.to_host_i32() == want);
        CHECK(r.keys.to_host_i64() == sorted_want);
        CHECK(r.inverse.to_host_i32() == ref::inverse_of(want));
    }
    {  // batched rows from a strided view (offset into a larger buffer): each row on its own
        const int64_t rows = 3, n = 1234;
        I64 big(rows * n + 10);
        for (auto& k : big) k = int64_t(rng() % 300);
        Tensor whole = Tensor::from_host_i64(dev, {rows * n + 10}, big);
        Tensor keys = whole.narrow(0, 10, rows * n).view({rows, n});
        ops::SortResult r = ops::radix_sort_rows(keys, 9);
        I32 order = r.order.to_host_i32(), inv = r.inverse.to_host_i32();
        for (int64_t k = 0; k < rows; ++k) {
            I64 rk(big.begin() + 10 + k * n, big.begin() + 10 + (k + 1) * n);
            I32 want = ref::stable_argsort(rk);
            CHECK(row(order, k, n) == want);
            CHECK(row(inv, k, n) == ref::inverse_of(want));
        }
    }
    // deterministic: the same result twice
    {
        I64 keys(50000);
        for (auto& k : keys) k = int64_t(rng() % 17);
        Tensor t = Tensor::from_host_i64(dev, {50000}, keys);
        CHECK(ops::radix_sort_stable(t, 5).order.to_host_i32() ==
              ops::radix_sort_stable(t, 5).order.to_host_i32());
    }
    // keys outside [0, 2^bits) are refused
    CHECK_THROWS_WITH_AS(ops::radix_sort_stable(Tensor::from_host_i64(dev, {3}, {1, 256, 3}), 8),
                         doctest::Contains("8 significant bits"), Error);
    CHECK_THROWS_AS(ops::radix_sort_stable(Tensor::from_host_i64(dev, {2}, {1, -1}), 20), Error);
    CHECK_THROWS_AS(ops::radix_sort_stable(Tensor::from_host_i64(dev, {2}, {1, 0}), 0), Error);
    CHECK_THROWS_AS(ops::radix_sort_stable(Tensor::zeros(dev, {4}, DType::I32), 8), Error);
    CHECK_THROWS_AS(ops::radix_sort_stable(Tensor::zeros(dev, {4}, DType::I64), 64), Error);
}

TEST_CASE("serialize: the benchmarked cases (tests/op_cases.hpp), every row vs std::stable_sort") {
    // the clouds rpf-bench serialize times (same seeds), checked exactly: each of the four rows
    // is the stable argsort of its codes, the inverse its inverse, the keys the sorted codes
    Device& dev = test::device();
    const std::vector<ops::CurveOrder> orders = ops::default_curve_orders();
    for (const cases::Serialize& c : cases::serialize()) {
        CAPTURE(c.name);
        const int64_t n = c.per_object * c.objects;
        Tensor coord = Tensor::from_host(dev, {n, 3}, cases::sphere_points(n, 1000 + c.objects));
        I32 obj(static_cast<size_t>(n));
        for (int64_t i = 0; i < n; ++i) obj[i] = static_cast<int32_t>(i / c.per_object);
        Tensor tobj = Tensor::from_host_i32(dev, {n}, obj);
        ops::GridCoords g = ops::grid_coords(coord, c.grid);
        ops::Serialization s = ops::serialize(g, tobj, orders, {0, 1, 2, 3});
        const I64 code = s.code.to_host_i64();
        const I32 order = s.order.to_host_i32(), inverse = s.inverse.to_host_i32();
        REQUIRE(code.size() == size_t(4 * n));
        for (int k = 0; k < 4; ++k) {
            I64 rk(code.begin() + k * n, code.begin() + (k + 1) * n);
            const I32 want = ref::stable_argsort(rk);
            CHECK(row(order, k, n) == want);
            CHECK(row(inverse, k, n) == ref::inverse_of(want));
        }
    }
}

TEST_CASE("serialize: serialize() rows, order, inverse under a row permutation") {
    Device& dev = test::device();
    Cloud c = make_cloud({900, 1, 40, 1500}, 1.3f, 51);
    const int64_t n = c.object.size();
    ops::GridCoords g = ops::grid_coords(Tensor::from_host(dev, {n, 3}, c.coord), 0.02f);
    Tensor obj = Tensor::from_host_i32(dev, {n}, c.object);
    const std::vector<int> perm = {2, 0, 3, 1};
    ops::Serialization s = ops::serialize(g, obj, kOrders, perm);
    CHECK(s.depth == g.depth);
    CHECK(s.num_objects == 4);
    CHECK(s.object_counts == std::vector<int64_t>{900, 1, 40, 1500});
    REQUIRE(s.rows.size() == 4);
    I32 grid = g.grid.to_host_i32();
    I64 code = s.code.to_host_i64(), sorted = s.sorted_code.to_host_i64();
    I32 order = s.order.to_host_i32(), inv = s.inverse.to_host_i32();
    int dup = 0;
    for (int k = 0; k < 4; ++k) {
        CAPTURE(k);
        CHECK(s.rows[k] == kOrders[perm[k]]);
        I64 want = ref::encode(grid, c.object, g.depth, static_cast<int>(kOrders[perm[k]]));
        CHECK(row(code, k, n) == want);
        I32 o = ref::stable_argsort(want);
        CHECK(row(order, k, n) == o);
        CHECK(row(inv, k, n) == ref::inverse_of(o));
        for (int64_t j = 0; j < n; ++j) CHECK(sorted[k * n + j] == want[o[j]]);
        for (int64_t j = 1; j < n; ++j) dup += want[o[j]] == want[o[j - 1]];
    }
    CHECK(dup > 0);  // the cloud has duplicate voxels, so stability mattered
    CHECK(s.row_of(CurveOrder::kZ) == 1);
    {  // per-block index composition: order_pad = order[k][pad], inv_pad = unpad[inverse[k]]
        ops::PatchLayout pl = ops::patch_layout(dev, s.object_counts, 256);
        ref::RefPatches rp = ref::padding_and_inverse(s.object_counts, 256);
        for (int k = 0; k < 4; ++k) {
            I32 op = ops::compose_index(s.order.select(0, k), pl.pad).to_host_i32();
            I32 ip = ops::compose_index(pl.unpad, s.inverse.select(0, k)).to_host_i32();
            I32 ok = row(order, k, n), ik = row(inv, k, n);
            for (size_t t = 0; t < op.size(); ++t) CHECK(op[t] == ok[rp.pad[t]]);
            for (int64_t i = 0; i < n; ++i) {
                CHECK(ip[i] == rp.unpad[ik[i]]);
                CHECK(op[ip[i]] == i);  // every point sits in its own slot
            }
        }
    }
    // bad input
    I32 bad = c.object;
    std::swap(bad[10], bad[950]);
    CHECK_THROWS_WITH_AS(ops::serialize(g, Tensor::from_host_i32(dev, {n}, bad), kOrders, perm),
                         doctest::Contains("contiguous"), Error);
    bad = c.object;
    bad[0] = -1;
    CHECK_THROWS_AS(ops::serialize(g, Tensor::from_host_i32(dev, {n}, bad), kOrders, perm), Error);
    bad = c.object;
    bad[n - 1] = 1 << 30;
    CHECK_THROWS_AS(ops::serialize(g, Tensor::from_host_i32(dev, {n}, bad), kOrders, perm), Error);
    CHECK_THROWS_WITH_AS(ops::serialize(g, obj, kOrders, {0, 1, 1, 2}),
                         doctest::Contains("permutation"), Error);
    CHECK_THROWS_AS(ops::serialize(g, Tensor::zeros(dev, {n - 1}, DType::I32), kOrders, perm),
                    Error);
    ops::GridCoords empty;
    CHECK_THROWS_AS(ops::serialize(empty, obj, kOrders, perm), Error);
}

TEST_CASE("serialize: patch layout vs the official get_padding_and_inverse loop") {
    Device& dev = test::device();
    const std::vector<std::pair<std::vector<int64_t>, int>> cases = {
        {{5000}, 1024},
        {{1024}, 1024},
        {{1025}, 1024},
        {{3, 1024, 1025, 2048, 1}, 1024},
        {{100, 7, 33}, 16},
        {{17, 0, 40}, 16},
        {{5000, 5000, 4999}, 1024},
        {{1}, 1},
        {{9, 10}, 3}};
    for (const auto& [counts, K] : cases) {
        CAPTURE(K);
        CAPTURE(counts.size());
        CAPTURE(counts[0]);
        ops::PatchLayout pl = ops::patch_layout(dev, counts, K);
        ref::RefPatches r = ref::padding_and_inverse(counts, K);
        CHECK(pl.pad.to_host_i32() == r.pad);
        CHECK(pl.unpad.to_host_i32() == r.unpad);
        CHECK(pl.cu.cu.to_host_i32() == r.cu);
        CHECK(pl.padded == int64_t(r.pad.size()));
        CHECK(pl.cu.tokens == pl.padded);
    }
    {  // the §3.3 example: slots 5000..5119 hold sorted positions 3976..4095
        I32 pad = ops::patch_layout(dev, {5000}, 1024).pad.to_host_i32();
        REQUIRE(pad.size() == 5120);
        CHECK(pad[5000] == 3976);
        CHECK(pad[5119] == 4095);
    }
    CHECK_THROWS_AS(ops::patch_layout(dev, {10}, 0), Error);
    CHECK_THROWS_AS(ops::patch_layout(dev, {}, 16), Error);
    CHECK_THROWS_AS(ops::patch_layout(dev, {0, 0}, 16), Error);
    CHECK_THROWS_AS(ops::patch_layout(dev, {5, -1}, 16), Error);
}

TEST_CASE("serialize: compose_index (order_pad and inv_pad)") {
    Device& dev = test::device();
    std::mt19937_64 rng(61);
    I32 outer(300), inner(777);
    for (auto& v : outer) v = int32_t(rng() % 1000);
    for (auto& v : inner) v = int32_t(rng() % 300);
    inner[5] = -3, inner[6] = 300;  // out of range gives -1
    // outer as a row view of a (2, 300) tensor
    I32 two(600, 7);
    std::copy(outer.begin(), outer.end(), two.begin() + 300);
    Tensor t2 = Tensor::from_host_i32(dev, {2, 300}, two);
    I32 got =
        ops::compose_index(t2.select(0, 1), Tensor::from_host_i32(dev, {777}, inner)).to_host_i32();
    for (size_t i = 0; i < inner.size(); ++i)
        CHECK(got[i] == (inner[i] >= 0 && inner[i] < 300 ? outer[inner[i]] : -1));
    CHECK_THROWS_AS(ops::compose_index(Tensor::zeros(dev, {3}), t2.select(0, 0)), Error);
}

TEST_CASE("serialize: neighbour table (rule R1) vs a voxel map, kernels 3 and 5") {
    Device& dev = test::device();
    const float extents[] = {0.6f, 0.6f, 0.15f, 0.05f, 0.025f, 2.0f};  // depths 5, 5, 3, 2, 1, 7
    for (int trial = 0; trial < 6; ++trial) {
        CAPTURE(trial);
        Cloud c = make_cloud({700, 2, 400}, extents[trial], 71 + trial);
        const int64_t n = c.object.size();
        ops::GridCoords g = ops::grid_coords(Tensor::from_host(dev, {n, 3}, c.coord), 0.02f);
        Tensor obj = Tensor::from_host_i32(dev, {n}, c.object);
        std::vector<int> perm = {3, 1, 0, 2};
        if (trial == 1) perm = {0, 1, 2, 3};
        ops::Serialization s = ops::serialize(g, obj, kOrders, perm);
        I32 grid = g.grid.to_host_i32();
        CAPTURE(g.depth);
        int found = 0, dup_hits = 0;
        for (int kernel : {3, 5}) {
            CAPTURE(kernel);
            I32 got = ops::neighbour_table(s, g.grid, obj, kernel).to_host_i32();
            I32 want = ref::neighbour_table(grid, c.object, g.depth, kernel);
            CHECK(got == want);
            if (kernel == 5) {
                Tensor t5 = ops::neighbour_table(s, g.grid, obj, 5);
                CHECK(ops::neighbour_table_inner3(t5).to_host_i32() ==
                      ref::neighbour_table(grid, c.object, g.depth, 3));
            }
            const int k3 = kernel * kernel * kernel;
            for (int64_t p = 0; p < n; ++p) {
                CHECK(got[p * k3 + k3 / 2] == p);
                for (int k = 0; k < k3; ++k) found += got[p * k3 + k] >= 0 && k != k3 / 2;
            }
        }
        // R1 at duplicate voxels: a point whose voxel holds a smaller index is not its own
        // representative for the neighbours that look at its voxel
        for (int64_t p = 1; p < n; ++p)
            for (int64_t q = 0; q < p; ++q)
                if (c.object[q] == c.object[p] && grid[3 * q] == grid[3 * p] &&
                    grid[3 * q + 1] == grid[3 * p + 1] && grid[3 * q + 2] == grid[3 * p + 2]) {
                    ++dup_hits;
                    break;
                }
        CHECK(found > 0);
        CHECK(dup_hits > 0);
    }
    {  // literal brute force on a small cloud with many duplicates: the first point (smallest
       // index) of the same object in voxel g + d, centre = self
        Cloud c = make_cloud({150, 150}, 0.12f, 78);
        const int64_t n = c.object.size();
        ops::GridCoords g = ops::grid_coords(Tensor::from_host(dev, {n, 3}, c.coord), 0.02f);
        Tensor obj = Tensor::from_host_i32(dev, {n}, c.object);
        ops::Serialization s = ops::serialize(g, obj, kOrders, {2, 3, 1, 0});
        I32 grid = g.grid.to_host_i32();
        I32 got = ops::neighbour_table(s, g.grid, obj, 5).to_host_i32();
        int64_t shared = 0;
        for (int64_t p = 0; p < n; ++p)
            for (int k = 0; k < 125; ++k) {
                int d[3] = {k / 25 - 2, (k / 5) % 5 - 2, k % 5 - 2}, want = -1;
                if (k == 62) want = int(p);
                for (int64_t q = 0; q < n && want < 0; ++q) {
                    bool hit = c.object[q] == c.object[p];
                    for (int a = 0; a < 3; ++a)
                        hit = hit && grid[3 * q + a] == grid[3 * p + a] + d[a];
                    if (hit) want = int(q);
                }
                CHECK(got[p * 125 + k] == want);
            }
        // duplicates were present: points whose own voxel's first point is another point
        for (int64_t p = 0; p < n; ++p)
            for (int64_t q = 0; q < p; ++q) {
                bool same = c.object[q] == c.object[p];
                for (int a = 0; a < 3; ++a) same = same && grid[3 * q + a] == grid[3 * p + a];
                if (same) {
                    ++shared;
                    break;
                }
            }
        CHECK(shared > 20);
    }
    {  // a serialization without a "z" row is refused
        Cloud c = make_cloud({50}, 0.3f, 79);
        ops::GridCoords g = ops::grid_coords(Tensor::from_host(dev, {50, 3}, c.coord), 0.02f);
        Tensor obj = Tensor::from_host_i32(dev, {50}, c.object);
        ops::Serialization s = ops::serialize(g, obj, {CurveOrder::kHilbert}, {0});
        CHECK_THROWS_WITH_AS(ops::neighbour_table(s, g.grid, obj, 3), doctest::Contains("\"z\""),
                             Error);
        ops::Serialization s2 = ops::serialize(g, obj, kOrders, {0, 1, 2, 3});
        CHECK_THROWS_AS(ops::neighbour_table(s2, g.grid, obj, 4), Error);
    }
}

TEST_CASE("serialize: serialized pooling vs the unique/argsort route (two stages)") {
    Device& dev = test::device();
    Cloud c = make_cloud({1500, 3, 800, 1200}, 0.9f, 81);
    const int64_t n = c.object.size();
    ops::GridCoords g = ops::grid_coords(Tensor::from_host(dev, {n, 3}, c.coord), 0.02f);
    Tensor obj = Tensor::from_host_i32(dev, {n}, c.object);
    ops::Serialization s = ops::serialize(g, obj, kOrders, {1, 3, 0, 2});
    Tensor grid = g.grid, object = obj;
    const std::vector<std::vector<int>> perms = {{2, 0, 3, 1}, {0, 1, 2, 3}, {3, 2, 1, 0}};
    for (int stage = 0; stage < 3; ++stage) {
        CAPTURE(stage);
        const int64_t nf = s.points(), rows = 4;
        const std::vector<int>& perm = perms[stage];
        ops::Pooling pl = ops::serialized_pool(s, grid, object, kOrders, perm);
        I64 code = s.code.to_host_i64();
        const int shift = s.depth >= 1 ? 1 : 0;
        ref::RefPool r = ref::pool(code, int(rows), nf, shift, perm);
        REQUIRE(pl.clusters == r.m);
        CHECK(r.m < nf);
        CHECK(pl.cluster.to_host_i32() == r.cluster);
        CHECK(pl.idx_ptr.to_host_i32() == r.idx_ptr);
        CHECK(pl.coarse.code.to_host_i64() == r.code);
        CHECK(pl.coarse.order.to_host_i32() == r.order);
        CHECK(pl.coarse.inverse.to_host_i32() == r.inverse);
        CHECK(pl.coarse.depth == s.depth - shift);
        for (int k = 0; k < rows; ++k) CHECK(pl.coarse.rows[k] == s.rows[perm[k]]);
        // indices = order[0]; every segment holds exactly its cluster; head = first of segment
        I32 ind = pl.indices.to_host_i32(), head = pl.head.to_host_i32(), cl = r.cluster;
        CHECK(ind == row(s.order.to_host_i32(), 0, nf));
        for (int64_t m = 0; m < r.m; ++m) {
            CHECK(head[m] == ind[r.idx_ptr[m]]);
            for (int j = r.idx_ptr[m]; j < r.idx_ptr[m + 1]; ++j) CHECK(cl[ind[j]] == m);
        }
        // grid >> 1 and object of the head (equal for every member of the cluster)
        I32 fg = grid.to_host_i32(), fo = object.to_host_i32();
        I32 cg = pl.grid.to_host_i32(), co = pl.object.to_host_i32();
        for (int64_t p = 0; p < nf; ++p)
            for (int a = 0; a < 3; ++a) CHECK(cg[3 * cl[p] + a] == fg[3 * p + a] >> shift);
        for (int64_t p = 0; p < nf; ++p) CHECK(co[cl[p]] == fo[p]);
        // coarse codes equal re-encoding the coarse grid at depth - 1 (self-similarity)
        I64 cc = pl.coarse.code.to_host_i64(), cs = pl.coarse.sorted_code.to_host_i64();
        I32 corder = pl.coarse.order.to_host_i32();
        for (int k = 0; k < rows; ++k) {
            CHECK(row(cc, k, r.m) ==
                  ref::encode(cg, co, pl.coarse.depth, static_cast<int>(pl.coarse.rows[k])));
            for (int64_t j = 0; j < r.m; ++j)
                CHECK(cs[k * r.m + j] == cc[k * r.m + corder[k * r.m + j]]);
        }
        std::vector<int64_t> want_counts(s.num_objects, 0);
        for (int32_t o : co) want_counts[o]++;
        CHECK(pl.coarse.object_counts == want_counts);
        // the coarse stage's neighbour table works off its own "z" row
        I32 nb = ops::neighbour_table(pl.coarse, pl.grid, pl.object, 3).to_host_i32();
        CHECK(nb == ref::neighbour_table(cg, co, pl.coarse.depth, 3));
        s = pl.coarse, grid = pl.grid, object = pl.object;
    }
    CHECK_THROWS_AS(ops::serialized_pool(s, grid, object, kOrders, {0, 0, 1, 2}), Error);
    CHECK_THROWS_AS(ops::serialized_pool(s, grid, object, {CurveOrder::kZ}, {0, 1, 2, 3}), Error);
}

TEST_CASE("serialize: pooling at depth 0 merges duplicates only") {
    Device& dev = test::device();
    std::vector<float> p = {0, 0, 0, 0.001f, 0, 0, 0.002f, 0.001f, 0, 0, 0, 0.003f};
    Tensor obj = Tensor::from_host_i32(dev, {4}, {0, 0, 1, 1});
    ops::GridCoords g = ops::grid_coords(Tensor::from_host(dev, {4, 3}, p), 0.02f);
    REQUIRE(g.depth == 0);
    ops::Serialization s = ops::serialize(g, obj, kOrders, {0, 1, 2, 3});
    ops::Pooling pl = ops::serialized_pool(s, g.grid, obj, kOrders, {0, 1, 2, 3});
    CHECK(pl.clusters == 2);
    CHECK(pl.cluster.to_host_i32() == I32{0, 0, 1, 1});
    CHECK(pl.coarse.depth == 0);
}

TEST_CASE("serialize: golden PTv3 stage walk (tests/data/ptv3_tiny_*, deterministic rows)") {
    Device& dev = test::device();
    const SafeTensors batch = read_safetensors(RPF_TEST_DATA_DIR "/ptv3_tiny_batch.safetensors");
    const SafeTensors out = read_safetensors(RPF_TEST_DATA_DIR "/ptv3_tiny_out.safetensors");
    REQUIRE(out.metadata.count("config"));
    const nlohmann::json cfg = nlohmann::json::parse(out.metadata.at("config"));
    const float grid_size = cfg.at("grid_size").get<float>();
    const std::vector<int> patch = cfg.at("enc_patch_size").get<std::vector<int>>();
    std::vector<CurveOrder> orders;
    for (const auto& name : cfg.at("order")) orders.push_back(ops::curve_order_from_name(name));
    const StTensor& pc = batch.get("pointclouds");
    REQUIRE(pc.shape.size() == 3);
    const int64_t B = pc.shape[0], N = pc.shape[1], n = B * N;
    std::vector<float> coord = batch.get_f32("pointclouds");
    I32 obj(n);
    for (int64_t i = 0; i < n; ++i) obj[i] = static_cast<int32_t>(i / N);
    auto i32 = [&](const std::string& name) {
        I32 v = out.get_i32(name);
        return v;
    };
    auto counts_of = [&](const std::string& name) {
        I64 v = out.get_i64(name);
        return std::vector<int64_t>(v.begin(), v.end());
    };
    std::vector<int> ident(orders.size());
    std::iota(ident.begin(), ident.end(), 0);

    ops::GridCoords g = ops::grid_coords(Tensor::from_host(dev, {n, 3}, coord), grid_size);
    Tensor object = Tensor::from_host_i32(dev, {n}, obj);
    ops::Serialization s = ops::serialize(g, object, orders, ident);
    Tensor grid = g.grid;
    CHECK(grid.to_host_i32() == i32("grid.0"));
    CHECK(s.code.to_host_i64() == out.get_i64("code"));
    CHECK(s.order.to_host_i32() == i32("order"));
    CHECK(s.inverse.to_host_i32() == i32("inverse"));
    CHECK(ops::neighbour_table(s, grid, object, 5).to_host_i32() == i32("nbr0"));
    CHECK(ops::neighbour_table(s, grid, object, 3).to_host_i32() == i32("nbr1_stage0"));
    const int stages = static_cast<int>(patch.size());
    for (int st = 0; st < stages; ++st) {
        CAPTURE(st);
        const std::string sfx = "." + std::to_string(st);
        if (st > 0) {
            ops::Pooling pl = ops::serialized_pool(s, grid, object, orders, ident);
            CHECK(pl.cluster.to_host_i32() == i32("cluster" + sfx));
            CHECK(pl.idx_ptr.to_host_i32() == i32("idx_ptr" + sfx));
            s = pl.coarse, grid = pl.grid, object = pl.object;
            CHECK(grid.to_host_i32() == i32("grid" + sfx));
            CHECK(s.code.to_host_i64() == out.get_i64("code" + sfx));
            CHECK(s.order.to_host_i32() == i32("order" + sfx));
        }
        CHECK(s.depth == out.get_i64("depth" + sfx).at(0));
        CHECK(s.object_counts == counts_of("counts" + sfx));
        ops::PatchLayout pl = ops::patch_layout(dev, s.object_counts, patch[st]);
        CHECK(pl.pad.to_host_i32() == i32("pad" + sfx));
        CHECK(pl.unpad.to_host_i32() == i32("unpad" + sfx));
        CHECK(pl.cu.cu.to_host_i32() == i32("cu_seqlens" + sfx));
    }
}
