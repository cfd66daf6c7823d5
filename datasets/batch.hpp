// The batch contract of the official code (reference-model §2): Batch, the host arrays the
// model uploads, and collate. Its own header so that inference includes it without the
// threaded DataLoader.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "datasets/pipeline.hpp"

namespace rpf::data {

// Host-side batch; the model uploads these arrays. All row-major, float32 unless noted.
struct Batch {
    int B = 0, N = 0, max_parts = kMaxParts;
    std::vector<float> pointclouds;               // (B, N, 3) INPUT frame
    std::vector<float> pointclouds_gt;            // (B, N, 3) NORM frame
    std::vector<float> normals;                   // (B, N, 3) pointclouds_normals
    std::vector<float> normals_gt;                // (B, N, 3) pointclouds_normals_gt
    std::vector<int32_t> points_per_part;         // (B, 64), 0 = padding
    std::vector<float> rotations;                 // (B, 64, 3, 3), zeros for padding
    std::vector<float> translations;              // (B, 64, 3), zeros for padding
    std::vector<float> scales;                    // (B,)
    std::vector<uint8_t> anchor_parts;            // (B, 64)
    std::vector<uint8_t> anchor_indices;          // (B, N)
    std::vector<uint8_t> overlap;                 // (B, N) if PipelineOptions::compute_overlap
    std::vector<float> overlap_threshold;         // (B,)
    std::vector<float> init_rotation;             // (B, 3, 3)
    std::vector<int32_t> num_parts;               // (B,)
    std::vector<int32_t> index;                   // (B,) index within its dataset
    std::vector<std::string> name, dataset_name;  // (B,)
    std::vector<Sample> samples;  // per-object Sample (inverse transforms), if keep_samples
};

// Collates samples of equal N into a Batch (padding per-part arrays to max_parts).
Batch collate(std::vector<Sample> samples, bool keep_samples = true, int max_parts = kMaxParts);

}  // namespace rpf::data
