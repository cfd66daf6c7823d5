// Pose recovery after sampling (reference-model §11.2, §11.4): per-part Kabsch in double precision
// with the official reflection fix, the fit RMSE of each part (a rigidity measure that needs no
// ground truth, used to rank hypotheses), and the composition of the loader's pre-transform with a
// predicted pose into a 4x4 "file coordinates -> assembled frame" matrix for poses.json.
#pragma once
#include <cstdint>
#include <vector>

#include <Eigen/Dense>

namespace rpf {

// (M, 3) point block, row-major so that it maps raw (M, 3) host arrays directly.
using Points3d = Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>;

// One rigid fit. Row-vector convention of the official code: tgt ~= src R^T + t, which is the
// column-vector map x' = R x + t.
struct PartPose {
    Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
    Eigen::Vector3d t = Eigen::Vector3d::Zero();
    double rmse = 0;     // sqrt(mean_i |R src_i + t - tgt_i|^2), in the units of the inputs
    int num_points = 0;  // 0 marks a padding part (identity pose)
    bool valid() const { return num_points > 0; }
};

// Kabsch exactly as procrustes.py::solve_procrustes, in double:
//   mu_s, mu_t = means;  H = sum (src - mu_s)^T (tgt - mu_t);  H = U S V^T;  R = V U^T;
//   if det(R) < 0: negate the last row of V^T and recompute R = V U^T;  t = mu_t - R mu_s.
// src and tgt are (M, 3) with index correspondence, M >= 1. Throws rpf::Error on a size
// mismatch, M == 0 or a non-finite coordinate.
PartPose kabsch(const Eigen::Ref<const Points3d>& src,   // (M, 3)
                const Eigen::Ref<const Points3d>& tgt);  // (M, 3)

// Per-part poses of a batch (fit_transformations): src = `pointclouds` (the condition, INPUT
// frame), tgt = the sampled point cloud. Parts are consecutive slices of each object's N points in
// part order; points_per_part is (B, max_parts) with 0 for padding and must sum to N per object.
// The result is (B, max_parts) row-major: poses[b * max_parts + p]. Anchor parts are solved too.
// Throws rpf::Error naming the object and part on bad counts or non-finite points.
struct BatchPoses {
    int batch = 0, max_parts = 0;
    std::vector<PartPose> poses;  // (B, max_parts)
    const PartPose& at(int b, int p) const { return poses[size_t(b) * max_parts + p]; }
    PartPose& at(int b, int p) { return poses[size_t(b) * max_parts + p]; }
};
BatchPoses fit_part_poses(const float* src,  // (B, N, 3)
                          const float* tgt,  // (B, N, 3)
                          int batch, int num_points,
                          const int32_t* points_per_part,  // (B, max_parts)
                          int max_parts = 64);
BatchPoses fit_part_poses(const double* src, const double* tgt, int batch, int num_points,
                          const int32_t* points_per_part, int max_parts = 64);

// Ground-truth-free rigidity score of one object's hypothesis: the point-weighted RMS of the
// per-part Kabsch residuals, sqrt(sum_p n_p rmse_p^2 / sum_p n_p) over valid parts (lower = more
// rigid = better). Multiply by the sample's scale to express it in file units.
double object_fit_rmse(const BatchPoses& poses, int b);

// ---- Mapping predicted poses back to the user's files (§11.4) -------------------------------
//
// Column vectors throughout (x' = R x + t). Frames:
//   FILE   the part's own file coordinates (user units);
//   NORM   the normalised assembled frame the model predicts in (pointclouds_gt, x_pred);
//   INPUT  the part as fed to the model (pointclouds: centred, maybe rotated, divided by scale).
// The loader's per-part pre-transform is a similarity FILE -> INPUT:
//   x_in = A x_f / scale + b          (A orthogonal, may include the up-axis swap; b in NORM units)
// The predicted pose maps INPUT -> NORM:  x_norm = R x_in + t.
// The output frame maps NORM back to user units, common to all parts:
//   x_out = Q (scale * x_norm) + c    (Q orthogonal; default Q = I, c = 0)
// Composition, FILE -> OUT:
//   x_out = (Q R A) x_f + Q (scale (R b + t)) + c
// which is rigid in user units (no scale left) as long as det(Q R A) = +1: when A contains the
// reflecting up-axis swap S, Q must undo it (loader_output_frame below does).
struct PreTransform {
    Eigen::Matrix3d A = Eigen::Matrix3d::Identity();
    Eigen::Vector3d b = Eigen::Vector3d::Zero();
    double scale = 1;
};
struct OutputFrame {
    Eigen::Matrix3d Q = Eigen::Matrix3d::Identity();
    Eigen::Vector3d c = Eigen::Vector3d::Zero();
};

// The loader of datasets/pipeline.hpp, rewritten in column form:
//   NORM  = M (FILE - center) / scale      with M = G S (init_rotation G, axis swap S)
//   NORM  = R_gt INPUT + t_gt              (the sample's GT `rotations` / `translations`)
// hence INPUT = R_gt^T M FILE / scale - R_gt^T (M center / scale + t_gt), i.e.
//   A = R_gt^T M,  b = -R_gt^T (M center / scale + t_gt).
// For `rpf assemble` the "GT" pose is only the loader's own centring/rotation, never a label.
PreTransform loader_pre_transform(const Eigen::Matrix3d& R_gt, const Eigen::Vector3d& t_gt,
                                  const Eigen::Matrix3d& M, const Eigen::Vector3d& center,
                                  double scale);
// The output frame that undoes the global part of the loader: Q = M^T, c = center. With it, a
// perfect prediction (R = R_gt, t = t_gt) yields the identity for every part: the assembled frame
// is the frame of the files as they were loaded.
OutputFrame loader_output_frame(const Eigen::Matrix3d& M, const Eigen::Vector3d& center);

// The 4x4 FILE -> OUT matrix [[QRA, Q scale (R b + t) + c], [0 0 0 1]] for one part.
// Throws rpf::Error if its linear part is not a proper rotation (|QRA^T QRA - I| > 1e-5 or
// det < 0), which means the frames were composed wrongly (e.g. an unmatched up-axis swap).
Eigen::Matrix4d file_to_assembled(const PreTransform& pre, const PartPose& pose,
                                  const OutputFrame& out = OutputFrame());

}  // namespace rpf
