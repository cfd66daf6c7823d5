// PTv3 serialization (cl_kernels/serialize.cl, spec ptv3-encoder.md §2, §3.1, §4.2, §6.5): grid
// coordinates with the batch-global minimum, Z-order / Hilbert codes with the object index in
// the high bits, a stable LSD radix sort of (i64 key, i32 index) pairs on the device, patch
// padding/unpadding closed forms, the neighbour table of the sparse convs (rule R1) and the
// serialized pooling bookkeeping (no sort after stage 0).
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "host/ops/attention.hpp"
#include "host/tensor.hpp"

namespace rpf::ops {

enum class CurveOrder { kZ = 0, kZTrans = 1, kHilbert = 2, kHilbertTrans = 3 };
// "z", "z-trans", "hilbert", "hilbert-trans"; throws rpf::Error naming the bad name.
CurveOrder curve_order_from_name(const std::string& name);
const char* curve_order_name(CurveOrder o);
// The official order list: z, z-trans, hilbert, hilbert-trans.
std::vector<CurveOrder> default_curve_orders();

// Largest supported depth (bits per axis): 16.
constexpr int kMaxSerializeDepth = 16;

struct GridCoords {
    Tensor grid;               // (N, 3) i32
    int depth = 0;             // bit_length(max g) over all points and axes
    float min[3] = {0, 0, 0};  // the batch-global per-axis minimum that was subtracted
    int max_g = 0;             // max g over all points and axes
};
// g = trunc((p - min_batch) / grid_size), fp32 subtraction and correctly rounded fp32 division
// (not a multiply by 1/grid_size), min over ALL points (a two-stage device reduction). Throws
// rpf::Error when N == 0, grid_size is not a positive finite number, a coordinate is not finite,
// or depth > 16 (the extent of the points and the grid size are named).
GridCoords grid_coords(const Tensor& coord /* (N,3) f32 */, float grid_size);

// code = (i64) object << (3*depth) | curve(grid, depth); "-trans" encodes (g_y, g_x, g_z).
// Z-order: x is the most significant bit of each triplet. Hilbert: Skilling's transpose,
// interleave (X0 most significant), Gray decode (prefix XOR). depth in [0, 16] (else throws);
// grid values must lie in [0, 2^depth) (higher bits are ignored); object values must be >= 0
// with 3*depth + bit_length(max object) <= 63 -- not read back here; serialize() checks it.
Tensor encode_curve(const Tensor& grid /* (N,3) i32 */, const Tensor& object /* (N) i32 */,
                    int depth, CurveOrder o);  // (N) i64
// All rows at once: out[k] = encode_curve(grid, object, depth, rows[k]).
Tensor encode_curves(const Tensor& grid, const Tensor& object, int depth,
                     const std::vector<CurveOrder>& rows);  // (R, N) i64

// Stable LSD radix sort of (key, original index) pairs over the low `significant_bits` bits
// (ceil(bits/8) passes of 8-bit digits; each pass: per-chunk private histograms, a scan, a
// stable per-chunk scatter). Deterministic: ties keep ascending original index. Keys must lie
// in [0, 2^significant_bits); a key outside throws rpf::Error (checked on the device, one
// read-back). significant_bits in [0, 63]; 0 means all keys are 0 (identity order).
struct SortResult {
    Tensor keys;     // sorted keys, same shape as the input keys, i64
    Tensor order;    // i32: order[j] = original index of the element at sorted position j
    Tensor inverse;  // i32: inverse[order[j]] = j
};
SortResult radix_sort_stable(const Tensor& keys /* (N) i64 */, int significant_bits);
// Every row of keys (R, N) sorted independently (one batched launch per pass); results (R, N).
SortResult radix_sort_rows(const Tensor& keys /* (R, N) i64 */, int significant_bits);
// inverse[order[j]] = j per row; order (N) or (R, N) i32, each row a permutation of [0, N).
Tensor inverse_permutation(const Tensor& order);

// One stage's serialization: rows = the orders in the (possibly shuffled) row order.
struct Serialization {
    Tensor code;         // (R, N) i64 code of every point in its original order
    Tensor order;        // (R, N) i32  order[k][j] = original index at sorted position j
    Tensor inverse;      // (R, N) i32  inverse[k][order[k][j]] = j
    Tensor sorted_code;  // (R, N) i64  code[k][order[k][j]] (ascending per row)
    std::vector<CurveOrder> rows;
    int depth = 0;
    int64_t num_objects = 0;
    std::vector<int64_t> object_counts;  // points per object at this stage (host)
    int64_t points() const { return order.defined() ? order.size(1) : 0; }
    // The row holding `o`, or -1.
    int row_of(CurveOrder o) const;
};
// orders: the listed orders (official: z, z-trans, hilbert, hilbert-trans); perm: row k holds
// orders[perm[k]] (perm = identity for --no-shuffle; a seeded shuffle otherwise, drawn by the
// caller). object: (N) i32 object index, non-decreasing from 0 (points of an object are
// contiguous; an object index may be skipped, giving a count of 0). Throws rpf::Error when
// perm is not a permutation of [0, orders.size()), the object index is negative, decreasing or
// its size does not match, or the packed code would not fit in 63 bits.
Serialization serialize(const GridCoords& g, const Tensor& object,
                        const std::vector<CurveOrder>& orders, const std::vector<int>& perm);

// Patch layout of §3.1 (independent of the row): pad (N') i32 sorted positions; unpad (N) i32;
// cu (patches+1) as AttnSegments (host/ops/attention.hpp). Objects with n <= K form one
// unpadded patch; objects with n > K are padded to a multiple of K, the K - r tail slots of the
// last patch holding the K - r sorted positions just before that patch.
struct PatchLayout {
    Tensor pad;
    Tensor unpad;
    AttnSegments cu;
    int64_t padded = 0;  // N'
};
PatchLayout patch_layout(Device& dev, const std::vector<int64_t>& object_counts, int patch_size);
// Per block with row k: order_pad = order[k][pad] (N') and inv_pad = unpad[inverse[k]] (N).
// out[i] = outer[inner[i]], both 1-D i32 (a row view such as order.select(0, k) is fine);
// an inner index outside [0, outer.size(0)) gives -1.
Tensor compose_index(const Tensor& outer, const Tensor& inner);

// Neighbour table (§4.2, rule R1 of §5): (N, kernel^3) i32, -1 absent, centre entry = self,
// offset index k = kernel^2*a + kernel*b + c over (x, y, z) offsets (a-r, b-r, c-r), r = kernel/2;
// found by lower_bound in the sorted z-order codes of the "z" row (stable sort => the first
// point of a voxel in ascending original index); neighbours only within the same object;
// coordinates outside [0, 2^depth) are skipped. kernel is 3 or 5. Throws if s has no "z" row.
// grid and object are those s was built from (a point whose object s does not hold gets only
// its centre entry). Cost: one work-item per point, a few lower_bounds over the object.
Tensor neighbour_table(const Serialization& s, const Tensor& grid /* (N,3) i32 */,
                       const Tensor& object /* (N) i32 */, int kernel);
// The kernel-3 table cut out of a kernel-5 one (equal to neighbour_table(..., 3); stage 0 needs
// both): (N, 125) -> (N, 27).
Tensor neighbour_table_inner3(const Tensor& nbr5);

// Serialized pooling (§6.5), shift s = 1 (3 code bits) or 0 when fine.depth == 0:
// - clusters from row 0 of `fine` (whatever order kind row 0 holds): fine points with equal
//   code >> 3s, numbered in row 0's sorted order (= torch.unique(code[0] >> 3s, sorted) ids);
// - indices = fine.order[0] (points grouped by cluster, within a cluster in row-0 order),
//   idx_ptr = run starts in row 0, head = first point of each run in row 0. (The official
//   argsort(cluster) leaves the order within a cluster unspecified, the team's Python reference
//   takes a stable argsort; cluster, idx_ptr, grid, object and all coarse codes/orders are the
//   same either way -- only the head's identity within its cluster and the first-in-segment
//   tie rule of a segment max see the difference.)
// - coarse rows before shuffling: row j is fine row j shifted (code[j][head] >> 3s), sorted
//   (no sort needed: runs of the fine sorted rows, compacted); then, as the official
//   `code = code[perm]`, coarse row k = unshuffled coarse row coarse_perm[k], i.e.
//   coarse.rows[k] = fine.rows[coarse_perm[k]] (identity: same row kinds as `fine`).
// `orders` is the stage's order list: it must hold the same order kinds as fine.rows (checked).
struct Pooling {
    Tensor cluster;        // (N_fine) i32 cluster id of every fine point (pooling_inverse)
    Tensor idx_ptr;        // (M+1) i32 CSR offsets over `indices`
    Tensor indices;        // (N_fine) i32 = fine.order[0] (fine points grouped by cluster)
    Tensor head;           // (M) i32 fine index of each cluster's head point (indices[idx_ptr[m]])
    Tensor grid;           // (M,3) i32 = fine grid[head] >> s
    Tensor object;         // (M) i32 = fine object[head]
    int64_t clusters = 0;  // M
    Serialization coarse;  // depth = fine.depth - s
};
Pooling serialized_pool(const Serialization& fine, const Tensor& grid, const Tensor& object,
                        const std::vector<CurveOrder>& orders, const std::vector<int>& coarse_perm);

}  // namespace rpf::ops
