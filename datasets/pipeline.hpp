// The official per-object pipeline (reference-model §9, §13.4): area-proportional surface
// sampling (sample_surface_even semantics), anchor choice, centring, up-axis swap, scale
// normalisation, global and per-part random rotations, per-part shuffling; the resulting
// Sample with its inverse transforms, and helpers that map poses back to the user's files.
#pragma once
#include <array>
#include <string>
#include <vector>

#include "datasets/common.hpp"
#include "datasets/dataset.hpp"

namespace rpf::data {

// How τ of the overlap labels relates to the normalized frame (see datasets/README.md).
enum class OverlapTau {
    Official,  // τ as the official code uses it: mesh τ in FILE units applied to normalized points
    Normalized,  // unit-consistent: mesh τ divided by the sample's scale (point-cloud τ = 0.05
                 // kept)
};

struct PipelineOptions {
    int num_points = kNumPoints;  // N, per object
    int min_points_per_part = kMinPointsPerPart;
    bool train = false;  // random scale factor + global rotation
    double random_scale_min = 0.75, random_scale_max = 1.25;
    bool anchor_free = true;       // false: anchor-fixed (anchor not centred)
    int anchor_part = -1;          // -1: the part with the most points (official)
    double extent = 0;             // > 0: replaces max|coord| of the centred object (step 5)
    bool center_parts = true;      // per-part centring (off only for debugging)
    bool rotate_parts = true;      // random rotation of non-anchor parts
    bool shuffle = true;           // per-part point permutation
    bool even_sampling = true;     // sample_surface_even; false: plain uniform
    bool apply_up_axis = true;     // z-up datasets get the [x, z, y] swap
    bool compute_overlap = false;  // fill Sample::overlap
    OverlapTau overlap_tau = OverlapTau::Official;
    // `rpf assemble`: eval mode, parts only centred (not rotated), no up-axis swap.
    static PipelineOptions for_assembly(int num_points = kNumPoints);
};

// One object after the pipeline. Row-vector convention: y = x R^T + t.
// Frames: FILE (the part files' coordinates = assembled pose), NORM (the assembled object
// centred, axis-swapped, divided by scale, globally rotated: pointclouds_gt), INPUT (each part
// centred at its own NORM centroid and rotated: pointclouds).
//   NORM  = ((FILE - center) S / scale) G^T        S = axis swap (identity for y-up), G =
//   init_rotation NORM  = INPUT R_i^T + t_i                       (rotations / translations: the GT
//   poses)
struct Sample {
    std::string dataset, key;
    int index = 0;                         // index in its dataset
    int num_parts = 0, num_points = 0;     // P, N
    bool is_mesh = false;                  // surface-sampled (true) or drawn from vertices (false)
    bool has_normals = true;               // false: a point-only part without normals (zeros)
    std::vector<float> pointclouds;        // (N, 3) INPUT frame
    std::vector<float> pointclouds_gt;     // (N, 3) NORM frame
    std::vector<float> normals;            // (N, 3) INPUT frame
    std::vector<float> normals_gt;         // (N, 3) NORM frame
    std::vector<int32_t> points_per_part;  // (P,)
    std::vector<float> rotations;          // (P, 3, 3) row-major R_i
    std::vector<float> translations;       // (P, 3) t_i
    int anchor_part = 0;
    std::vector<uint8_t> anchor_parts;    // (P,)
    std::vector<uint8_t> anchor_indices;  // (N,)
    std::vector<uint8_t> overlap;         // (N,) overlap labels if compute_overlap, else empty
    float scale = 1;                      // `scales`: max|coord| x random factor (train)
    float random_scale = 1;               // the random factor alone (1 at eval)
    float overlap_threshold = 0.05f;      // official τ (file units for meshes; see OverlapTau)
    double total_area = 0;                // summed mesh area in file units (0 for point clouds)
    std::array<double, 3> center{};       // centroid of the sampled points, FILE frame
    bool up_swapped = false;              // S = [x, z, y] swap applied (a reflection)
    std::array<double, 9> init_rotation{1, 0, 0, 0, 1, 0, 0, 0, 1};  // G, row-major
};

// Runs the pipeline on a validated object. Every random draw comes from `seed`. Overlap
// labels (opt.compute_overlap) come from datasets/overlap (FLANN), so make_sample lives in the
// rpf_datasets library; sample_object is the same pipeline in rpf_data (no FLANN, HDF5 or
// OpenMesh), which inference links, and takes the labeller as an argument (nullptr: none, and
// compute_overlap is then an error).
using OverlapLabeller = std::vector<uint8_t> (*)(const float* points,
                                                 const std::vector<int32_t>& points_per_part,
                                                 float tau);
Sample sample_object(const ObjectData& obj, const PipelineOptions& opt, UpAxis up, uint64_t seed,
                     OverlapLabeller labeller = nullptr);
Sample make_sample(const ObjectData& obj, const PipelineOptions& opt, UpAxis up, uint64_t seed);

// Sampled points before any transform (FILE frame), exposed for tests and tools.
struct SampledPoints {
    std::vector<float> points, normals;  // (N, 3)
    std::vector<int32_t> points_per_part;
    std::vector<int32_t> face_index;  // (N,) face of each point (-1 for point-only)
    bool is_mesh = false, has_normals = true;
    double total_area = 0;
};
SampledPoints sample_points(const ObjectData& obj, const PipelineOptions& opt, Rng& rng);

// Mapping back to the files. A pose (R, t) acting on INPUT points of part i (as predicted by
// the model, NORM = INPUT R^T + t) becomes the rigid motion of that part's FILE points into
// the assembled object in FILE units: p' = p R_file^T + t_file.
struct RigidPose {
    std::array<double, 9> R{1, 0, 0, 0, 1, 0, 0, 0, 1};
    std::array<double, 3> t{0, 0, 0};
};
RigidPose pose_in_file_frame(const Sample& s, int part, const RigidPose& pred);
// NORM -> FILE for points (n, 3).
void norm_to_file(const Sample& s, const float* norm, size_t n, float* out);
// INPUT point of part i -> FILE (undoes the per-part transform, then the global one).
void input_to_file(const Sample& s, int part, const float* in, size_t n, float* out);

}  // namespace rpf::data
