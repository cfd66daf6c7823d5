// Plain C++ references of the PTv3 serialization (host/ops/serialize.hpp), written from the
// official Python code's structure rather than from the device closed forms: Morton codes by a
// bit loop, Hilbert codes by the per-bit Skilling loop over bit arrays (as hilbert.py), sorting
// by std::stable_sort, padding by the loop of get_padding_and_inverse, neighbours through a map
// of voxels, pooling by the unique / argsort route. Tests only.
#pragma once
#include <cstdint>
#include <vector>

namespace rpf::ref {

using I32 = std::vector<int32_t>;
using I64 = std::vector<int64_t>;

// fp32: g = trunc((p - min) / grid_size), min over all points; depth = bit_length(max g).
struct RefGrid {
    I32 grid;  // (n, 3)
    int depth = 0;
    int max_g = 0;
};
RefGrid grid_coords(const std::vector<float>& coord, float grid_size);

int bit_length(uint64_t v);
// kind: 0 z, 1 z-trans, 2 hilbert, 3 hilbert-trans.
uint64_t morton_code(uint32_t x, uint32_t y, uint32_t z, int depth);
uint64_t hilbert_code(uint32_t x, uint32_t y, uint32_t z, int depth);
// (n) codes: object << 3*depth | curve(grid row).
I64 encode(const I32& grid, const I32& object, int depth, int kind);

// Stable argsort of keys (ascending key, ties by index).
I32 stable_argsort(const I64& keys);
I32 inverse_of(const I32& order);

// get_padding_and_inverse (flash path) as the official loop, for counts n_i and patch size K.
struct RefPatches {
    I32 pad, unpad, cu;
};
RefPatches padding_and_inverse(const I64& counts, int K);

// (n, K^3) neighbour table, rule R1: centre = self; other offsets: the smallest point index of
// the same object in voxel g + d (grid values in [0, 2^depth)), else -1.
I32 neighbour_table(const I32& grid, const I32& object, int depth, int kernel);

// Official pooling: code (R, n) unsorted fine codes (row-major), perm the coarse shuffle.
struct RefPool {
    I32 cluster;  // (n) ids from unique(code[0] >> 3s, sorted)
    I32 counts;   // (M)
    I32 idx_ptr;  // (M+1)
    I64 code;     // (R, M) coarse codes after the shuffle: row k = unshuffled row perm[k]
    I32 order;    // (R, M) argsort per row (after the shuffle)
    I32 inverse;  // (R, M)
    int64_t m = 0;
};
RefPool pool(const I64& code, int rows, int64_t n, int shift, const I32& perm);

}  // namespace rpf::ref
