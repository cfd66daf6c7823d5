// Evaluation metrics of reference-model §12 in double precision on the host: exact 3-D nearest
// neighbours (k-d tree), pytorch3d-semantics Chamfer distance and ICP, part accuracy with
// Hungarian matching, rotation/translation errors from the ICP residual, object Chamfer, recalls,
// the paper's part-rigidity metrics (appendix: RMSE, relative RMSE, overlap ratio), and the
// aggregation over K generations (average and best-of-n).
#pragma once
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Dense>

#include "model/infer/pose.hpp"

namespace rpf {

// ---- Nearest neighbours ----------------------------------------------------------------------

// Static k-d tree over (M, 3) points answering exact nearest-neighbour queries in double.
// Ties between equally distant points go to the lower index.
class KdTree3 {
public:
    explicit KdTree3(const Points3d& points);  // (M, 3), M >= 1, copied
    // {index, squared distance} of the point nearest to q.
    std::pair<int, double> nearest(const Eigen::Vector3d& q) const;
    int size() const { return int(points_.rows()); }
    const Points3d& points() const { return points_; }

private:
    struct Node {
        int begin, end;   // range in order_
        int left, right;  // children (-1: leaf)
        int axis;
        double split;
    };
    int build(int begin, int end);
    void search(int node, const Eigen::Vector3d& q, int& best, double& best_d2) const;
    Points3d points_;
    std::vector<int> order_;
    std::vector<Node> nodes_;
};

// pytorch3d chamfer_distance with its defaults (point_reduction="mean", squared L2, the two
// directions summed, single_directional=False):
//   CD(X, Y) = mean_{x in X} min_{y in Y} |x - y|^2 + mean_{y in Y} min_{x in X} |x - y|^2.
double chamfer_distance(const Points3d& x, const Points3d& y);  // (n, 3), (m, 3)
double chamfer_distance(const KdTree3& x, const KdTree3& y);    // same, trees built once

// ---- ICP with pytorch3d semantics --------------------------------------------------------------

// pytorch3d.ops.iterative_closest_point(X, Y) with identity init, estimate_scale=False,
// allow_reflection=False. Each iteration: nearest neighbours in Y of the current X_t; the
// closed-form rigid alignment (corresponding_points_alignment) of the ORIGINAL X onto them;
// X_t = X R + T; rmse = sqrt(mean |X_t - nn|^2); stop when (rmse_prev - rmse) / rmse_prev <=
// relative_rmse_thr (never on the first iteration), or after max_iterations. Our one addition:
// an exact fit (rmse == 0) stops at once instead of dividing 0 by 0 for the remaining iterations
// (the transform would not change).
struct IcpOptions {
    int max_iterations = 100;
    double relative_rmse_thr = 1e-6;
};
struct IcpResult {
    // Row-vector solution as pytorch3d returns it: Y ~= X R + T. (The column-vector rotation is
    // R^T; the geodesic angle is the same for both.)
    Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
    Eigen::RowVector3d T = Eigen::RowVector3d::Zero();
    double rmse = 0;
    int iterations = 0;
    bool converged = false;
};
IcpResult iterative_closest_point(const Points3d& X,  // (n, 3) moved
                                  const Points3d& Y,  // (m, 3) fixed
                                  const IcpOptions& opt = IcpOptions());

// Geodesic angle of a rotation, degrees(arccos(clamp((tr R - 1) / 2, -1, 1))).
double rotation_angle_deg(const Eigen::Matrix3d& R);

// ---- Metric configuration ---------------------------------------------------------------------

// The official evaluator's quirks (reference-model §12.7). Each flag, when set, reproduces the
// official behaviour; the default (all false) is the corrected metric.
struct OfficialQuirks {
    // Q1: anchor pre-alignment runs ICP on points [0, n_anchor) of pred and GT, which is the
    //     anchor's slice only when the anchor is part 0. Default: the anchor parts' own points.
    bool anchor_slice = false;
    // Q2: the pre-alignment applies the ICP result as X R^T + T. Default: X R + T (pytorch3d).
    bool transposed_alignment = false;
    // Q3: per-object RE/TE = sum over non-anchor parts / number of ALL parts (the anchor's
    //     implicit 0 dilutes the mean). Default: / number of non-anchor parts.
    bool divide_by_all_parts = false;
    // Q4: TE = |T_e| * scale, the ICP translation about the world origin (mixes in the rotation
    //     residual). Default: displacement of the GT part's centroid mu_p,
    //     |mu_p R_e + T_e - mu_p| * scale.
    bool origin_translation = false;
    // Q5: when GT part p is matched to predicted part j != p, RE/TE compare GT_p with
    //     cond_p R_j^T + t_j (part j's pose on part p's points). Default: cond_j R_j^T + t_j,
    //     the placement the model predicted for part j.
    bool cond_of_gt_part = false;
    // T1 (not in §12.7): ties of the binary Hungarian cost. Official: scipy on the pure 0/1 cost,
    //     so among equally good matchings an arbitrary one feeds RE/TE. Default: cost
    //     [CD >= thr] + CD / (n (1 + max CD)) / 2, whose second term (< 1/2 in total) only breaks
    //     ties, by Chamfer distance: part accuracy is unchanged, RE/TE use the closest partner.
    bool binary_tie_break = false;
};

struct MetricsConfig {
    bool official = false;  // reproduce every quirk above (overrides `quirks`)
    OfficialQuirks quirks;  // reproduce selected quirks only
    // Anchor-free mode (default since v1.1): ICP-align the predicted anchor onto the GT anchor and
    // apply that transform to the whole prediction before object CD and part accuracy (§12.2).
    // RE/TE never use it. Anchor-fixed mode: false.
    bool anchor_free = true;
    double part_accuracy_threshold = 0.01;                  // CD, file units squared
    std::vector<double> rotation_recall_deg = {5.0, 10.0};  // mean RE <= value
    std::vector<double> translation_recall = {0.01, 0.05};  // mean TE <= value, file units
    std::vector<double> overlap_thresholds = {0.001, 0.002, 0.005, 0.01, 0.02};  // file units
    IcpOptions icp;

    OfficialQuirks effective() const;  // all true if `official`, else `quirks`
};

// ---- One object ----------------------------------------------------------------------------

// Frames as in §2: cond = `pointclouds` (INPUT), gt = `pointclouds_gt` and pred = the sample
// (both NORM, normalised); metrics are reported in file units (multiplied by `scale`).
struct ObjectEvalInput {
    Points3d cond, gt, pred;            // (N, 3) each
    std::vector<int> points_per_part;   // (P,), 0 = padding; sums to N
    std::vector<uint8_t> anchor_parts;  // (P,)
    double scale = 1;                   // `scales`
    std::vector<PartPose> poses;        // (P,) Kabsch cond -> pred; empty: fitted here
};

struct ObjectMetrics {
    // Headline metrics (§12), file units.
    double part_accuracy = 0;                // fraction of parts matched with CD < threshold
    double object_chamfer = 0;               // CD over all N points (after anchor alignment)
    double rotation_error_deg = 0;           // mean over non-anchor parts (see Q3)
    double translation_error = 0;            // mean over non-anchor parts (see Q3, Q4)
    std::vector<double> rotation_recall;     // (cfg.rotation_recall_deg,) 0 or 1 per object
    std::vector<double> translation_recall;  // (cfg.translation_recall,)
    // Part rigidity (paper appendix): Kabsch-align each predicted part onto its GT part (index
    // correspondence), residuals r_i; RMSE = sqrt(mean r^2); relative RMSE = RMSE / D with
    // D = 2 mean |gt_i - centroid(gt)| of the object; OR(tau) = fraction of r_i < tau.
    // Object values are means over all valid parts, anchor included.
    double rigidity_rmse = 0;
    double rigidity_relative_rmse = 0;
    std::vector<double> overlap_ratio;  // (cfg.overlap_thresholds,)
    double object_scale = 0;            // D, file units
    // Per part (P,), in part order; padding parts hold -1 / 0.
    std::vector<int> matched_part;                // GT part p -> predicted part (Hungarian)
    std::vector<double> part_chamfer;             // CD(GT p, pred matched_part[p])
    std::vector<double> part_rotation_error_deg;  // 0 for the anchor (not evaluated)
    std::vector<double> part_translation_error;
    std::vector<double> part_rigidity_rmse;
    int num_parts = 0, num_evaluated_parts = 0;  // valid parts; non-anchor valid parts
};

// The steps, in the official order (eval/evaluator.py, eval/metrics.py), with the quirk flags
// that change each one:
//   1. per-part poses cond -> pred by Kabsch (unless given), on the unaligned prediction;
//   2. gt and pred multiplied by scale (file units);
//   3. anchor-free mode: ICP(pred anchor -> gt anchor), applied to the whole prediction [Q1, Q2];
//   4. object CD; CD of every GT x predicted part pair; Hungarian on the binary cost [T1]; PA
//      (anchor included);
//   5. per non-anchor GT part p with match j: ICP(GT_p -> placed_j) in the normalised frame,
//      RE from its rotation, TE from its translation times scale [Q4, Q5]; means [Q3]; recalls;
//   6. rigidity (paper appendix; the official evaluator has no such step).
// Not reproduced: the official float32 arithmetic (we compute in double), Q6 (its best-of-n over a
// batch) and Q7 (a naming matter: thresholds are in file units, named by value).
// Throws rpf::Error on inconsistent shapes, counts, or a non-finite coordinate.
ObjectMetrics evaluate_object(const ObjectEvalInput& in, const MetricsConfig& cfg);

// The whole batch from host arrays in the loader's layout (B, N, 3), (B, P), (B,); `poses` may be
// null (fitted here from cond -> pred).
std::vector<ObjectMetrics> evaluate_batch(const float* cond, const float* gt, const float* pred,
                                          int batch, int num_points,
                                          const int32_t* points_per_part,  // (B, P)
                                          const uint8_t* anchor_parts,     // (B, P)
                                          const float* scales,             // (B,)
                                          int max_parts, const MetricsConfig& cfg,
                                          const BatchPoses* poses = nullptr);

// ---- Aggregation ------------------------------------------------------------------------------

// Mean of every scalar metric (and recall / overlap entry) over generations or objects; per-part
// vectors are dropped and the part counts summed. Throws on an empty list or mismatched threshold
// lists. For K generations per object: avg = mean_metrics(gens) per object, then mean_metrics over
// objects; best-of-n = best_of_n(gens) per object, then mean_metrics over objects.
ObjectMetrics mean_metrics(const std::vector<ObjectMetrics>& items);
// Best of n generations of ONE object, each metric independently (§11.3): max for part accuracy,
// recalls and overlap ratios, min for everything else. Per-part vectors are dropped.
ObjectMetrics best_of_n(const std::vector<ObjectMetrics>& generations);

// Scalar metrics as (name, value) pairs for reports and JSON: part_accuracy, object_chamfer,
// rotation_error_deg, translation_error, recall_<v>deg, recall_te_<v>, rigidity_rmse,
// rigidity_relative_rmse, overlap_ratio_<v>, object_scale (thresholds named by value, Q7).
std::vector<std::pair<std::string, double>> metric_fields(const ObjectMetrics& m,
                                                          const MetricsConfig& cfg);

}  // namespace rpf
