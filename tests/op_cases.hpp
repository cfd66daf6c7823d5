// One case table per op family, shared by the tests and by rpf-bench, in ggml's manner
// (test-backend-ops): the shapes an op is benchmarked at are shapes it is tested at, and each
// case carries its tolerance with the reason. bench/bench_{gemm,attention}.cpp take their
// default cases from here; tests/test_core_{matmul,attention}.cpp run every case against the
// double reference ("benchmarked shapes" test cases). A test runs a case with fewer rows
// (GEMM: test_m rows of x; attention: test_len tokens per segment) than the bench where the
// full size would cost the 2-core CI seconds in the double reference; every other dimension
// (K, N; segment count, heads, head dim) is the bench's. Header-only, no test framework.
#pragma once
#include <cstdint>
#include <vector>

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

}  // namespace rpf::cases
