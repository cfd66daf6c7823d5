// Overlap labels for encoder pretraining (reference-model §10): point i is positive when a
// point of ANOTHER part lies within tau (Euclidean, inclusive) in the assembled frame.
// FLANN radius search on one k-d tree, with a per-part nearest-neighbour fallback when the
// radius query saturates, so the cost stays bounded whatever tau is.
#pragma once
#include <cstdint>
#include <vector>

namespace rpf::data {

// points: (N, 3) in part order; points_per_part: (P,). Returns (N,) 0/1 labels.
std::vector<uint8_t> overlap_labels(const float* points, const std::vector<int32_t>& points_per_part,
                                    float tau);

}  // namespace rpf::data
