// collate (batch.hpp): samples of one point count -> the padded host Batch.
#include "datasets/batch.hpp"

#include "host/error.hpp"

namespace rpf::data {

Batch collate(std::vector<Sample> samples, bool keep_samples, int max_parts) {
    Batch b;
    b.B = int(samples.size());
    b.max_parts = max_parts;
    if (samples.empty()) return b;
    b.N = samples[0].num_points;
    const size_t B = size_t(b.B), N = size_t(b.N), M = size_t(max_parts);
    const bool ov = !samples[0].overlap.empty();
    b.pointclouds.reserve(B * N * 3);
    b.pointclouds_gt.reserve(B * N * 3);
    b.normals.reserve(B * N * 3);
    b.normals_gt.reserve(B * N * 3);
    b.points_per_part.assign(B * M, 0);
    b.rotations.assign(B * M * 9, 0.f);
    b.translations.assign(B * M * 3, 0.f);
    b.anchor_parts.assign(B * M, 0);
    for (size_t i = 0; i < B; ++i) {
        const Sample& s = samples[i];
        if (size_t(s.num_points) != N) throw Error("collate: samples have different point counts");
        if (s.num_parts > max_parts) throw Error("collate: too many parts");
        b.pointclouds.insert(b.pointclouds.end(), s.pointclouds.begin(), s.pointclouds.end());
        b.pointclouds_gt.insert(b.pointclouds_gt.end(), s.pointclouds_gt.begin(),
                                s.pointclouds_gt.end());
        b.normals.insert(b.normals.end(), s.normals.begin(), s.normals.end());
        b.normals_gt.insert(b.normals_gt.end(), s.normals_gt.begin(), s.normals_gt.end());
        std::copy(s.points_per_part.begin(), s.points_per_part.end(),
                  b.points_per_part.begin() + i * M);
        std::copy(s.rotations.begin(), s.rotations.end(), b.rotations.begin() + i * M * 9);
        std::copy(s.translations.begin(), s.translations.end(), b.translations.begin() + i * M * 3);
        std::copy(s.anchor_parts.begin(), s.anchor_parts.end(), b.anchor_parts.begin() + i * M);
        b.anchor_indices.insert(b.anchor_indices.end(), s.anchor_indices.begin(),
                                s.anchor_indices.end());
        if (ov) b.overlap.insert(b.overlap.end(), s.overlap.begin(), s.overlap.end());
        b.scales.push_back(s.scale);
        b.overlap_threshold.push_back(s.overlap_threshold);
        for (double g : s.init_rotation) b.init_rotation.push_back(float(g));
        b.num_parts.push_back(s.num_parts);
        b.index.push_back(s.index);
        b.name.push_back(s.key);
        b.dataset_name.push_back(s.dataset);
    }
    if (keep_samples) b.samples = std::move(samples);
    return b;
}

}  // namespace rpf::data
