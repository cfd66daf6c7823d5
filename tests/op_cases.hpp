// One case table per op family, shared by the tests and by rpf-bench, in ggml's manner
// (test-backend-ops): the shapes an op is benchmarked at are shapes it is tested at, and each
// case carries its tolerance with the reason.
// bench/bench_{gemm,attention,sparse_conv,serialize}.cpp take their default cases from here;
// tests/test_core_{matmul,attention,sparse_conv,serialize}.cpp run every case against the double
// reference ("benchmarked shapes" test cases). A test runs a case with fewer rows (GEMM: test_m
// rows of x; attention: test_len tokens per segment; sparse conv: test_n points) than the bench
// where the full size would cost the 2-core CI seconds in the double reference; every other
// dimension (K, N; segment count, heads, head dim; channels, kernel size, neighbour-table kind) is
// the bench's. Header-only, no test framework.
#pragma once
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <map>
#include <random>
#include <vector>

#include "host/error.hpp"

namespace rpf::cases {

struct Tolerance {
    double atol, rtol;
    const char* why;
};

// y (M, N) = x (M, K) @ w (N, K)^T: ops::linear_fwd, and its backward dx = dy @ w,
// dw = dy^T @ x (ops::linear_bwd), inputs uniform in [-1, 1] (tests and bench alike).
struct Gemm {
    const char* name;
    int64_t m, k, n;  // the bench's shape
    int64_t test_m;   // rows the test runs (K and N as benchmarked)
    const char* what;
    // For a sum of `terms` products of uniform [-1, 1] values (|x w| <= 1; K for y, N for dx,
    // M for dw): the blocked/chunked fp32 accumulation errs by ~terms * 2^-24 * |partial sums|
    // at worst; atol 1e-5 + 2e-7 terms bounds it with a margin (the raw-gemm sweeps use the
    // same bound).
    static Tolerance tol(int64_t terms) {
        return {1e-5 + 2e-7 * double(terms), 1e-4,
                "fp32 accumulation over `terms` products: error grows with their count"};
    }
};

inline const std::vector<Gemm>& gemm() {
    static const std::vector<Gemm> c = {
        {"dit-qkv", 5000, 512, 1536, 29, "the DiT's fused q/k/v projection (width 512)"},
        {"dit-ff-up", 5000, 512, 4096, 29, "the DiT's GEGLU up-projection (2 x 4 x 512)"},
        {"dit-ff-down", 5000, 2048, 512, 29, "the DiT's feed-forward down-projection"},
        {"dit-proj", 5000, 512, 512, 29, "the DiT's attention output projection"},
        {"dit-qkv-4obj", 20000, 512, 1536, 13, "q/k/v of a batch of 4 objects x 5000 points"},
        {"square", 2048, 2048, 2048, 13, "a square product: the peak-throughput probe"},
    };
    return c;
}

// Varlen multi-head attention (ops::attention_fwd/bwd) over segments of `lens` tokens, q and
// k drawn N(0, 1.5^2) (QK-normed DiT inputs), v N(0, 1).
struct Attention {
    const char* name;
    std::vector<int32_t> lens;  // the bench's segments
    int heads, head_dim;
    int32_t test_len;  // tokens per segment in the test (segment count, heads, dim as benchmarked)
    const char* what;
    Tolerance tol_out() const {
        return {2e-5, 2e-4, "fp32 online softmax over up to a few thousand keys (as the sweeps)"};
    }
    Tolerance tol_grad() const {
        return {1e-4, 1e-3,
                "backward sums T x D products twice (dP, then dS K / dS^T Q) in fp32; the "
                "one-pass CPU backward adds its key-group partials in another order"};
    }
};

inline const std::vector<Attention>& attention() {
    static const std::vector<Attention> c = {
        {"global", {5000}, 8, 64, 300, "the official DiT's global attention (1 object)"},
        {"global-h2", {2000}, 2, 64, 300, "the small preset's global attention, shorter"},
        {"global-h8", {2000}, 8, 64, 300, "the official preset's global attention, shorter"},
        {"part", std::vector<int32_t>(10, 500), 8, 64, 60, "part-wise attention, 10 parts"},
        {"ptv3-h2", std::vector<int32_t>(5, 1024), 2, 16, 130, "PTv3 patches of 1024, 2 heads"},
        {"ptv3-h32", std::vector<int32_t>(5, 1024), 32, 16, 130,
         "PTv3's deepest stage: 32 heads of 16"},
    };
    return c;
}

// Segment lengths just under and over every block of the CPU attention kernels: 16-lane blocks
// (15, 17), pairs of blocks and key chunks of 32 (31, 33), 64-key fused passes at head dim 128
// (63, 65), 128 queries per work-item and 128-key fused passes at head dims <= 64 (127, 129),
// two of those (255, 257); with a 1-token and an empty segment. Run forward and backward by
// every variant against the reference (tests/test_core_attention.cpp).
struct AttentionTails {
    std::vector<int32_t> lens;
    int heads, head_dim;
};

inline const std::vector<AttentionTails>& attention_tails() {
    static const std::vector<AttentionTails> c = {
        {{15, 17, 31, 33, 1, 127, 129, 0, 255, 257}, 2, 16},
        {{15, 17, 31, 33, 1, 127, 129, 0, 255, 257}, 2, 64},
        {{15, 17, 63, 65, 129}, 1, 128},
        {{31, 33, 127, 129}, 1, 24},
    };
    return c;
}

// Submanifold sparse conv (ops::sparse_conv_fwd / sparse_conv_bwd, y = bias + sum over the K
// offsets of W[:, k, :] x[nbr[i, k]]) over rule-R1 neighbour tables of voxelised sphere surfaces
// (sphere_table): objects of `points_per_object` points on spheres of `radius` voxels, as the
// PTv3 stages of 5,000-point objects see them; `unique`: one point per voxel (the pooled
// stages), else duplicate voxels as sampled (stage 0; the tables are then asymmetric). Inputs
// from sparse_conv_data (tests and bench alike): x, dy, bias uniform in [-1, 1], w uniform in
// [-1, 1] / sqrt(K Cin). A test runs test_n points in objects of test_points_per_object on
// spheres of the same surface density (radius_for), so a point has the benchmarked neighbour
// count; channels, kernel size and table kind are the bench's.
struct SparseConv {
    const char* name;
    int64_t n, cin, cout;        // the bench's points and channels
    int ks;                      // kernel side: K = ks^3 offsets
    int points_per_object;       // the bench's objects ...
    double radius;               // ... on spheres of this radius (voxels)
    bool unique;                 // one point per voxel
    int64_t test_n;              // points the test runs ...
    int test_points_per_object;  // ... in objects of this many points
    const char* what;
    int koff() const { return ks * ks * ks; }
    // The sphere radius of an object of `points` points at this case's surface density.
    double radius_for(int points) const {
        return points == points_per_object
                   ? radius
                   : radius * std::sqrt(double(points) / double(points_per_object));
    }
    // y and dx are sums of at most K Cin (dx: K Cout) products whose sizes |x w| <= 1/sqrt(K Cin)
    // keep the sums near 1; dw and db sum over the N points, products up to 1 (as a GEMM's K).
    // Measured at the test sizes (max abs error over the four cases): y 5e-7, dx 1.3e-6,
    // dw 8.5e-6, db 1.3e-5 (|db| ~ 4): every bound below holds with a margin of more than 10x.
    Tolerance tol_y() const {
        return {2e-5, 1e-4, "fp32 sums of K Cin products of size <= 1/sqrt(K Cin) (sums near 1)"};
    }
    Tolerance tol_dx() const {
        return {2e-5, 1e-4, "fp32 sums of K Cout products dy w, each <= 1/sqrt(K Cin)"};
    }
    Tolerance tol_dw_db(int64_t points) const {
        return {1e-5 + 2e-7 * double(points), 1e-4,
                "fp32 sums over the points of products up to 1: error grows with their count "
                "(the GEMM bound, Gemm::tol)"};
    }
};

inline const std::vector<SparseConv>& sparse_conv() {
    static const std::vector<SparseConv> c = {
        {"stage0", 5000, 32, 32, 3, 5000, 20.0, false, 500, 500,
         "PTv3 stage 0 (32 channels) on one 5,000-point object"},
        {"stage0-b8", 40000, 32, 32, 3, 5000, 20.0, false, 800, 400,
         "stage 0 on a batch of 8 objects"},
        {"stem", 5000, 6, 32, 5, 5000, 20.0, false, 500, 500,
         "the stem: 6 input features, 5x5x5 offsets"},
        {"deep", 1500, 256, 256, 3, 1500, 12.0, true, 150, 150,
         "a pooled deep stage: 256 channels, one point per voxel"},
    };
    return c;
}

// Rule-R1 table (centre = self; every other offset = the lowest index in that neighbour voxel
// of the same object, -1 when empty) for `n` points on spheres of `radius` voxels, `per_obj`
// points per object (the last object may be smaller); with `unique`, points are redrawn until
// each holds a voxel of its own. *dup_fraction: the fraction of points that share their voxel
// with a lower index. Offset k = ks^2 a + ks b + c for (a - r, b - r, c - r), r = ks / 2.
inline std::vector<int32_t> sphere_table(int64_t n, int per_obj, double radius, int ks, bool unique,
                                         uint64_t seed, double* dup_fraction) {
    int64_t dups = 0;
    std::mt19937_64 rng(seed);
    std::normal_distribution<double> nd(0.0, 1.0);
    const int koff = ks * ks * ks, r = ks / 2;
    std::vector<int32_t> nbr(static_cast<size_t>(n) * koff, -1);
    for (int64_t o0 = 0; o0 < n; o0 += per_obj) {
        const int64_t m = std::min<int64_t>(per_obj, n - o0);
        std::vector<std::array<int, 3>> g(m);
        std::map<std::array<int, 3>, int32_t> first;
        for (int64_t i = 0; i < m; ++i) {
            for (int tries = 0;; ++tries) {
                double v[3] = {nd(rng), nd(rng), nd(rng)};
                double len = std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]) + 1e-12;
                for (int a = 0; a < 3; ++a)
                    g[i][a] = static_cast<int>(std::floor(radius * (1.0 + v[a] / len)));
                bool fresh = first.emplace(g[i], static_cast<int32_t>(o0 + i)).second;
                RPF_CHECK(tries < 100000, "sphere_table: a sphere of radius ", radius,
                          " has too few voxels for ", m, " unique points");
                if (fresh || !unique) {
                    dups += !fresh;
                    break;
                }
            }
        }
        for (int64_t i = 0; i < m; ++i)
            for (int a = 0; a < ks; ++a)
                for (int b = 0; b < ks; ++b)
                    for (int c = 0; c < ks; ++c) {
                        int k = ks * ks * a + ks * b + c;
                        int32_t j = -1;
                        if (a == r && b == r && c == r) {
                            j = static_cast<int32_t>(o0 + i);
                        } else {
                            auto it =
                                first.find({g[i][0] + a - r, g[i][1] + b - r, g[i][2] + c - r});
                            if (it != first.end()) j = it->second;
                        }
                        nbr[static_cast<size_t>(o0 + i) * koff + k] = j;
                    }
    }
    if (dup_fraction)
        *dup_fraction = static_cast<double>(dups) / static_cast<double>(std::max<int64_t>(n, 1));
    return nbr;
}

// One sparse-conv problem of case `c` at `n` points in objects of `per_obj` (the bench:
// c.n, c.points_per_object; the test: c.test_n, c.test_points_per_object): the table
// (sphere_table, seed table_seed) and x (n, Cin), w (Cout, K, Cin), b (Cout), dy (n, Cout)
// drawn from rng in that order.
struct SparseConvData {
    std::vector<int32_t> nbr;  // (n, K), -1 = absent
    std::vector<float> x, w, b, dy;
    double duplicate_fraction = 0;
    int64_t pairs = 0;  // present entries of nbr
};
inline SparseConvData sparse_conv_data(const SparseConv& c, int64_t n, int per_obj,
                                       std::mt19937& rng, uint64_t table_seed = 17) {
    SparseConvData d;
    d.nbr = sphere_table(n, per_obj, c.radius_for(per_obj), c.ks, c.unique, table_seed,
                         &d.duplicate_fraction);
    for (int32_t v : d.nbr) d.pairs += v >= 0;
    const int64_t kc = int64_t(c.koff()) * c.cin;
    std::uniform_real_distribution<float> u(-1.0f, 1.0f);
    d.x.resize(n * c.cin);
    d.w.resize(c.cout * kc);
    d.b.resize(c.cout);
    d.dy.resize(n * c.cout);
    for (auto& v : d.x) v = u(rng);
    for (auto& v : d.w) v = u(rng) / std::sqrt((float)kc);
    for (auto& v : d.b) v = u(rng);
    for (auto& v : d.dy) v = u(rng);
    return d;
}

// ---- Serialization (PTv3 stage 0: grid coordinates, four curve codes, stable radix sort) ----
// Integer results: exact (no tolerance). Points on a unit sphere per object, as the bench times.
struct Serialize {
    const char* name;
    int objects;
    int64_t per_object;  // points per object
    float grid;
};

inline const std::vector<Serialize>& serialize() {
    static const std::vector<Serialize> v = {
        {"b1", 1, 5000, 0.02f},   // one object at the official point count
        {"b8", 8, 5000, 0.02f},   // a training batch of the small presets
        {"b40", 40, 5000, 0.02f}  // the official per-GPU batch: 200,000 points, object bits 6
    };
    return v;
}

// n points on the unit sphere (normalised Gaussian draws); the bench's and the tests' cloud.
inline std::vector<float> sphere_points(int64_t n, uint64_t seed) {
    std::mt19937_64 rng(seed);
    std::normal_distribution<float> nd(0.0f, 1.0f);
    std::vector<float> p(3 * size_t(n));
    for (int64_t i = 0; i < n; ++i) {
        float x = nd(rng), y = nd(rng), z = nd(rng), r = std::sqrt(x * x + y * y + z * z) + 1e-9f;
        p[3 * i] = x / r, p[3 * i + 1] = y / r, p[3 * i + 2] = z / r;
    }
    return p;
}

}  // namespace rpf::cases
