// Overlap labels for encoder pretraining (reference-model §10): point i is positive when a
// point of ANOTHER part lies within tau (Euclidean, inclusive) in the assembled frame.
// FLANN k-d trees per part: a point asks the parts whose tau-grown bounding box holds it for
// their nearest point, so the cost stays bounded whatever tau is (inclusive test, as cdist <= tau).
#pragma once
#include <cstdint>
#include <vector>

namespace rpf::data {

// points: (N, 3) in part order; points_per_part: (P,). Returns (N,) 0/1 labels.
std::vector<uint8_t> overlap_labels(const float* points,
                                    const std::vector<int32_t>& points_per_part, float tau);

}  // namespace rpf::data
