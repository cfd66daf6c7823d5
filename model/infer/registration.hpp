// Pairwise registration helpers that need no ground truth: how well a pose lays the source on the
// target (a score that ranks hypotheses) and a point-to-plane ICP that refines the flow model's
// pose on the full scans (the last stage of the classical pipeline too). Column convention of the
// CLI: x_target = R x_source + t. Lengths are in the caller's units. No k-d tree library: the
// neighbour search is data::PointGrid (librpf links no FLANN).
#pragma once
#include <vector>

#include "datasets/pipeline.hpp"  // data::RigidPose

namespace rpf {

// Share of the source points that have a target point within tau after the pose, in [0, 1].
// Throws rpf::Error for an empty part, tau <= 0 or a non-finite value.
double overlap_score(const std::vector<float>& source, const std::vector<float>& target,
                     const data::RigidPose& pose, double tau);

// tau that suits a scan pair: 2 % of the target's bounding-box diagonal (the noise of the
// training scans is 1 % of the object's diagonal).
double default_overlap_tau(const std::vector<float>& target);

struct RefineOptions {
    double max_distance = 0;  // correspondence distance at the finest scale; <= 0: 2 % of
                              // the target's bounding-box diagonal
    std::vector<double> scales{4, 2, 1};  // coarse to fine multiples of max_distance
    int iterations = 30;                  // per scale
    bool robust = true;                   // Tukey weights with k = the scale's distance (outliers)
    double tolerance = 1e-6;  // stop a scale when the update is below this (radians, and
                              // this fraction of the distance)
};

struct RefineResult {
    data::RigidPose pose;
    double fitness = 0;  // share of source points with a target point within max_distance
    double rmse = 0;     // RMS point-to-point distance of those matches
    int iterations = 0;  // over all scales
};

// Point-to-plane ICP from `init`: nearest target point within the scale's distance, residual
// n.(R p + t - q), Gauss-Newton on the 6 pose parameters (left-multiplied small rotation),
// robust weights. target_normals: (N, 3), or empty to estimate them (PCA, 16 neighbours).
// Throws rpf::Error for an empty part or normals of the wrong size.
RefineResult refine_icp(const std::vector<float>& source, const std::vector<float>& target,
                        const std::vector<float>& target_normals, const data::RigidPose& init,
                        const RefineOptions& opt = {});

}  // namespace rpf
