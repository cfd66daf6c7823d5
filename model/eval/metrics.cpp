// Metrics of reference-model §12 (corrected by default, official quirks behind flags), with an
// exact double-precision k-d tree for Chamfer distances and pytorch3d-semantics ICP.
#include "model/eval/metrics.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <sstream>

#include "host/error.hpp"
#include "model/eval/hungarian.hpp"

namespace rpf {

// ---- KdTree3 --------------------------------------------------------------------------------

namespace {
constexpr int kLeafSize = 12;
}

KdTree3::KdTree3(const Points3d& points) : points_(points) {
    RPF_CHECK(points_.rows() > 0, "KdTree3: empty point set");
    RPF_CHECK(points_.allFinite(), "KdTree3: non-finite coordinate");
    order_.resize(points_.rows());
    std::iota(order_.begin(), order_.end(), 0);
    nodes_.reserve(2 * (points_.rows() / kLeafSize + 1));
    build(0, int(points_.rows()));
}

int KdTree3::build(int begin, int end) {
    const int id = int(nodes_.size());
    nodes_.push_back({begin, end, -1, -1, 0, 0.0});
    if (end - begin <= kLeafSize) return id;
    Eigen::Vector3d lo = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity());
    Eigen::Vector3d hi = -lo;
    for (int k = begin; k < end; ++k) {
        lo = lo.cwiseMin(points_.row(order_[k]).transpose());
        hi = hi.cwiseMax(points_.row(order_[k]).transpose());
    }
    int axis = 0;
    (hi - lo).maxCoeff(&axis);
    if (hi[axis] == lo[axis]) return id;  // all points coincide: keep one leaf
    const int mid = begin + (end - begin) / 2;
    std::nth_element(order_.begin() + begin, order_.begin() + mid, order_.begin() + end,
                     [&](int a, int b) { return points_(a, axis) < points_(b, axis); });
    const double split = points_(order_[mid], axis);
    const int left = build(begin, mid);
    const int right = build(mid, end);
    Node& n = nodes_[id];
    n.left = left;
    n.right = right;
    n.axis = axis;
    n.split = split;
    return id;
}

void KdTree3::search(int node, const Eigen::Vector3d& q, int& best, double& best_d2) const {
    const Node& n = nodes_[node];
    if (n.left < 0) {
        for (int k = n.begin; k < n.end; ++k) {
            const int i = order_[k];
            const double d2 = (points_.row(i).transpose() - q).squaredNorm();
            if (d2 < best_d2 || (d2 == best_d2 && i < best)) {
                best_d2 = d2;
                best = i;
            }
        }
        return;
    }
    // Left holds coordinates <= split, right >= split (nth_element), so the plane bounds both.
    const double diff = q[n.axis] - n.split;
    const int near = diff <= 0 ? n.left : n.right;
    const int far = diff <= 0 ? n.right : n.left;
    search(near, q, best, best_d2);
    if (diff * diff <= best_d2) search(far, q, best, best_d2);
}

std::pair<int, double> KdTree3::nearest(const Eigen::Vector3d& q) const {
    int best = -1;
    double best_d2 = std::numeric_limits<double>::infinity();
    search(0, q, best, best_d2);
    return {best, best_d2};
}

// ---- Chamfer ----------------------------------------------------------------------------------

namespace {

double mean_nn_sq(const Points3d& from, const KdTree3& to) {
    double s = 0;
    for (Eigen::Index i = 0; i < from.rows(); ++i) s += to.nearest(from.row(i).transpose()).second;
    return s / double(from.rows());
}

}  // namespace

double chamfer_distance(const KdTree3& x, const KdTree3& y) {
    return mean_nn_sq(x.points(), y) + mean_nn_sq(y.points(), x);
}

double chamfer_distance(const Points3d& x, const Points3d& y) {
    return chamfer_distance(KdTree3(x), KdTree3(y));
}

// ---- ICP --------------------------------------------------------------------------------------

IcpResult iterative_closest_point(const Points3d& X, const Points3d& Y, const IcpOptions& opt) {
    RPF_CHECK(X.rows() > 0 && Y.rows() > 0, "iterative_closest_point: empty point set (", X.rows(),
              " and ", Y.rows(), " points)");
    RPF_CHECK(opt.max_iterations >= 1, "iterative_closest_point: max_iterations must be >= 1");
    RPF_CHECK(X.allFinite(), "iterative_closest_point: non-finite coordinate in X");
    const KdTree3 tree(Y);
    IcpResult res;
    Points3d Xt = X, nn(X.rows(), 3);
    double prev_rmse = -1;
    for (int it = 0; it < opt.max_iterations; ++it) {
        for (Eigen::Index i = 0; i < Xt.rows(); ++i)
            nn.row(i) = Y.row(tree.nearest(Xt.row(i).transpose()).first);
        // corresponding_points_alignment(X, nn) without scale or reflection: nn ~= X R + T.
        // Its R = U E V^T of cov(X, nn) is the transpose of our column-vector Kabsch rotation.
        const PartPose fit = kabsch(X, nn);
        res.R = fit.R.transpose();
        res.T = fit.t.transpose();
        Xt = (X * res.R).rowwise() + res.T;
        res.rmse = std::sqrt((Xt - nn).rowwise().squaredNorm().mean());
        res.iterations = it + 1;
        if (res.rmse == 0) {
            res.converged = true;
            break;
        }
        if (prev_rmse >= 0 && (prev_rmse - res.rmse) / prev_rmse <= opt.relative_rmse_thr) {
            res.converged = true;
            break;
        }
        prev_rmse = res.rmse;
    }
    return res;
}

double rotation_angle_deg(const Eigen::Matrix3d& R) {
    const double c = std::clamp(0.5 * (R.trace() - 1.0), -1.0, 1.0);
    return std::acos(c) * 180.0 / M_PI;
}

// ---- Configuration --------------------------------------------------------------------------

OfficialQuirks MetricsConfig::effective() const {
    if (!official) return quirks;
    OfficialQuirks q;
    q.anchor_slice = q.transposed_alignment = q.divide_by_all_parts = true;
    q.origin_translation = q.cond_of_gt_part = q.binary_tie_break = true;
    return q;
}

// ---- One object -------------------------------------------------------------------------------

namespace {

struct PartSlices {
    std::vector<int> offset;  // (P,) first point of each part
    std::vector<int> valid;   // indices of parts with points, in order
};

PartSlices slice_parts(const std::vector<int>& ppp, int n_points) {
    PartSlices s;
    s.offset.resize(ppp.size());
    int off = 0;
    for (size_t p = 0; p < ppp.size(); ++p) {
        RPF_CHECK(ppp[p] >= 0, "evaluate_object: part ", p, " has a negative point count");
        s.offset[p] = off;
        off += ppp[p];
        if (ppp[p] > 0) s.valid.push_back(int(p));
    }
    RPF_CHECK(off == n_points, "evaluate_object: points_per_part sums to ", off,
              " but N = ", n_points);
    RPF_CHECK(!s.valid.empty(), "evaluate_object: no part has points");
    return s;
}

Points3d rows_of(const Points3d& pts, int begin, int count) { return pts.middleRows(begin, count); }

}  // namespace

ObjectMetrics evaluate_object(const ObjectEvalInput& in, const MetricsConfig& cfg) {
    const OfficialQuirks q = cfg.effective();
    const int N = int(in.gt.rows());
    const int P = int(in.points_per_part.size());
    RPF_CHECK(N > 0, "evaluate_object: no points");
    RPF_CHECK(in.cond.rows() == N && in.pred.rows() == N, "evaluate_object: cond/gt/pred have ",
              in.cond.rows(), "/", N, "/", in.pred.rows(), " points");
    RPF_CHECK(int(in.anchor_parts.size()) == P, "evaluate_object: anchor_parts has ",
              in.anchor_parts.size(), " entries for ", P, " parts");
    RPF_CHECK(in.poses.empty() || int(in.poses.size()) == P, "evaluate_object: poses has ",
              in.poses.size(), " entries for ", P, " parts");
    RPF_CHECK(std::isfinite(in.scale) && in.scale > 0, "evaluate_object: scale must be > 0");
    RPF_CHECK(in.cond.allFinite() && in.gt.allFinite() && in.pred.allFinite(),
              "evaluate_object: non-finite coordinate in cond, gt or pred");
    const PartSlices sl = slice_parts(in.points_per_part, N);
    const int n_valid = int(sl.valid.size());
    const double s = in.scale;
    auto part = [&](const Points3d& pts, int p) {
        return rows_of(pts, sl.offset[p], in.points_per_part[p]);
    };
    auto is_anchor = [&](int p) { return in.anchor_parts[p] != 0; };

    ObjectMetrics m;
    m.num_parts = n_valid;
    m.matched_part.assign(P, -1);
    m.part_chamfer.assign(P, 0.0);
    m.part_rotation_error_deg.assign(P, 0.0);
    m.part_translation_error.assign(P, 0.0);
    m.part_rigidity_rmse.assign(P, 0.0);

    // Poses cond -> pred (unaligned prediction, as the official test_step).
    std::vector<PartPose> poses = in.poses;
    if (poses.empty()) {
        poses.resize(P);
        for (int p : sl.valid) poses[p] = kabsch(part(in.cond, p), part(in.pred, p));
    }

    // Rescaled frames (file units).
    const Points3d gt_s = in.gt * s;
    Points3d pred_s = in.pred * s;

    // Anchor pre-alignment (anchor-free mode), feeding object CD and PA only.
    if (cfg.anchor_free) {
        std::vector<int> anchors;
        for (int p : sl.valid)
            if (is_anchor(p)) anchors.push_back(p);
        if (!anchors.empty()) {
            int n_anchor = 0;
            for (int p : anchors) n_anchor += in.points_per_part[p];
            Points3d xa(n_anchor, 3), ya(n_anchor, 3);
            if (q.anchor_slice) {
                xa = pred_s.topRows(n_anchor);
                ya = gt_s.topRows(n_anchor);
            } else {
                int r = 0;
                for (int p : anchors) {
                    const int n = in.points_per_part[p];
                    xa.middleRows(r, n) = pred_s.middleRows(sl.offset[p], n);
                    ya.middleRows(r, n) = gt_s.middleRows(sl.offset[p], n);
                    r += n;
                }
            }
            const IcpResult icp = iterative_closest_point(xa, ya, cfg.icp);
            const Eigen::Matrix3d Ra = q.transposed_alignment ? icp.R.transpose() : icp.R;
            pred_s = (pred_s * Ra).rowwise() + icp.T;
        }
    }

    m.object_chamfer = chamfer_distance(gt_s, pred_s);

    // Part accuracy: pairwise CD, binary cost (tie-broken by CD unless official), Hungarian.
    std::vector<KdTree3> gt_trees, pred_trees;
    gt_trees.reserve(n_valid);
    pred_trees.reserve(n_valid);
    for (int p : sl.valid) {
        gt_trees.emplace_back(part(gt_s, p));
        pred_trees.emplace_back(part(pred_s, p));
    }
    Eigen::MatrixXd cd(n_valid, n_valid);
    for (int i = 0; i < n_valid; ++i)
        for (int j = 0; j < n_valid; ++j) cd(i, j) = chamfer_distance(gt_trees[i], pred_trees[j]);
    const double thr = cfg.part_accuracy_threshold;
    Eigen::MatrixXd cost = (cd.array() >= thr).cast<double>().matrix();
    if (!q.binary_tie_break) cost.array() += cd.array() / (2.0 * n_valid * (1.0 + cd.maxCoeff()));
    const Assignment as = linear_sum_assignment(cost);
    int n_ok = 0;
    for (int i = 0; i < n_valid; ++i) {
        const int j = as.col_for_row[i];
        m.matched_part[sl.valid[i]] = sl.valid[j];
        m.part_chamfer[sl.valid[i]] = cd(i, j);
        if (cd(i, j) < thr) ++n_ok;
    }
    m.part_accuracy = double(n_ok) / n_valid;

    // RE / TE from the ICP residual GT_p -> predicted placement, in the normalised frame.
    double re_sum = 0, te_sum = 0;
    int n_eval = 0;
    for (int p : sl.valid) {
        if (is_anchor(p)) continue;
        const int j = m.matched_part[p];
        const Points3d src = q.cond_of_gt_part ? part(in.cond, p) : part(in.cond, j);
        const Points3d placed = (src * poses[j].R.transpose()).rowwise() + poses[j].t.transpose();
        const Points3d gt_p = part(in.gt, p);
        const IcpResult e = iterative_closest_point(gt_p, placed, cfg.icp);
        const double re = rotation_angle_deg(e.R);
        double te;
        if (q.origin_translation) {
            te = e.T.norm() * s;
        } else {
            const Eigen::RowVector3d mu = gt_p.colwise().mean();
            te = (mu * e.R + e.T - mu).norm() * s;
        }
        m.part_rotation_error_deg[p] = re;
        m.part_translation_error[p] = te;
        re_sum += re;
        te_sum += te;
        ++n_eval;
    }
    m.num_evaluated_parts = n_eval;
    const int denom = q.divide_by_all_parts ? n_valid : n_eval;
    m.rotation_error_deg = denom > 0 ? re_sum / denom : 0.0;
    m.translation_error = denom > 0 ? te_sum / denom : 0.0;
    for (double v : cfg.rotation_recall_deg)
        m.rotation_recall.push_back(m.rotation_error_deg <= v ? 1.0 : 0.0);
    for (double v : cfg.translation_recall)
        m.translation_recall.push_back(m.translation_error <= v ? 1.0 : 0.0);

    // Part rigidity (paper appendix), file units, index correspondence pred_p -> GT_p.
    const Eigen::RowVector3d centroid = gt_s.colwise().mean();
    m.object_scale = 2.0 * (gt_s.rowwise() - centroid).rowwise().norm().mean();
    m.overlap_ratio.assign(cfg.overlap_thresholds.size(), 0.0);
    double rmse_sum = 0;
    for (int p : sl.valid) {
        const Points3d pp = part(pred_s, p), gp = part(gt_s, p);
        const PartPose fit = kabsch(pp, gp);
        const Eigen::VectorXd r =
            (((pp * fit.R.transpose()).rowwise() + fit.t.transpose()) - gp).rowwise().norm();
        m.part_rigidity_rmse[p] = fit.rmse;
        rmse_sum += fit.rmse;
        for (size_t k = 0; k < cfg.overlap_thresholds.size(); ++k)
            m.overlap_ratio[k] +=
                (r.array() < cfg.overlap_thresholds[k]).cast<double>().mean() / n_valid;
    }
    m.rigidity_rmse = rmse_sum / n_valid;
    m.rigidity_relative_rmse = m.object_scale > 0 ? m.rigidity_rmse / m.object_scale : 0.0;
    return m;
}

std::vector<ObjectMetrics> evaluate_batch(const float* cond, const float* gt, const float* pred,
                                          int batch, int num_points, const int32_t* points_per_part,
                                          const uint8_t* anchor_parts, const float* scales,
                                          int max_parts, const MetricsConfig& cfg,
                                          const BatchPoses* poses) {
    RPF_CHECK(batch >= 0 && num_points > 0 && max_parts > 0, "evaluate_batch: bad shape");
    RPF_CHECK(!poses || (poses->batch == batch && poses->max_parts == max_parts),
              "evaluate_batch: poses are (", poses ? poses->batch : 0, ", ",
              poses ? poses->max_parts : 0, ") for a (", batch, ", ", max_parts, ") batch");
    using MapF = Eigen::Map<const Eigen::Matrix<float, Eigen::Dynamic, 3, Eigen::RowMajor>>;
    std::vector<ObjectMetrics> out;
    out.reserve(batch);
    for (int b = 0; b < batch; ++b) {
        const size_t base = size_t(b) * num_points * 3;
        ObjectEvalInput in;
        in.cond = MapF(cond + base, num_points, 3).cast<double>();
        in.gt = MapF(gt + base, num_points, 3).cast<double>();
        in.pred = MapF(pred + base, num_points, 3).cast<double>();
        in.points_per_part.assign(points_per_part + size_t(b) * max_parts,
                                  points_per_part + size_t(b + 1) * max_parts);
        in.anchor_parts.assign(anchor_parts + size_t(b) * max_parts,
                               anchor_parts + size_t(b + 1) * max_parts);
        in.scale = scales[b];
        if (poses)
            in.poses.assign(poses->poses.begin() + size_t(b) * max_parts,
                            poses->poses.begin() + size_t(b + 1) * max_parts);
        try {
            out.push_back(evaluate_object(in, cfg));
        } catch (const Error& e) {
            throw Error("evaluate_batch: object " + std::to_string(b) + ": " + e.what());
        }
    }
    return out;
}

// ---- Aggregation ----------------------------------------------------------------------------

namespace {

// Every scalar metric with its direction (true = higher is better).
template <typename M, typename F>
void for_each_metric(M& m, F&& f) {
    f(m.part_accuracy, true);
    f(m.object_chamfer, false);
    f(m.rotation_error_deg, false);
    f(m.translation_error, false);
    for (auto& v : m.rotation_recall) f(v, true);
    for (auto& v : m.translation_recall) f(v, true);
    f(m.rigidity_rmse, false);
    f(m.rigidity_relative_rmse, false);
    for (auto& v : m.overlap_ratio) f(v, true);
    f(m.object_scale, false);
}

ObjectMetrics scalar_skeleton(const std::vector<ObjectMetrics>& items, const char* what) {
    RPF_CHECK(!items.empty(), what, ": no metrics to aggregate");
    ObjectMetrics out;
    out.rotation_recall.assign(items[0].rotation_recall.size(), 0.0);
    out.translation_recall.assign(items[0].translation_recall.size(), 0.0);
    out.overlap_ratio.assign(items[0].overlap_ratio.size(), 0.0);
    for (const ObjectMetrics& m : items)
        RPF_CHECK(m.rotation_recall.size() == out.rotation_recall.size() &&
                      m.translation_recall.size() == out.translation_recall.size() &&
                      m.overlap_ratio.size() == out.overlap_ratio.size(),
                  what, ": metrics computed with different threshold lists");
    return out;
}

}  // namespace

ObjectMetrics mean_metrics(const std::vector<ObjectMetrics>& items) {
    ObjectMetrics out = scalar_skeleton(items, "mean_metrics");
    for (const ObjectMetrics& m : items) {
        std::vector<double> vals;
        for_each_metric(m, [&](const double& v, bool) { vals.push_back(v); });
        size_t k = 0;
        for_each_metric(out, [&](double& v, bool) { v += vals[k++] / double(items.size()); });
        out.num_parts += m.num_parts;
        out.num_evaluated_parts += m.num_evaluated_parts;
    }
    return out;
}

ObjectMetrics best_of_n(const std::vector<ObjectMetrics>& generations) {
    ObjectMetrics out = scalar_skeleton(generations, "best_of_n");
    bool first = true;
    for (const ObjectMetrics& m : generations) {
        std::vector<double> vals;
        for_each_metric(m, [&](const double& v, bool) { vals.push_back(v); });
        size_t k = 0;
        for_each_metric(out, [&](double& v, bool higher) {
            const double x = vals[k++];
            v = first ? x : (higher ? std::max(v, x) : std::min(v, x));
        });
        first = false;
    }
    out.num_parts = generations[0].num_parts;
    out.num_evaluated_parts = generations[0].num_evaluated_parts;
    return out;
}

std::vector<std::pair<std::string, double>> metric_fields(const ObjectMetrics& m,
                                                          const MetricsConfig& cfg) {
    auto num = [](double v) {
        std::ostringstream os;
        os << v;
        return os.str();
    };
    RPF_CHECK(m.rotation_recall.size() == cfg.rotation_recall_deg.size() &&
                  m.translation_recall.size() == cfg.translation_recall.size() &&
                  m.overlap_ratio.size() == cfg.overlap_thresholds.size(),
              "metric_fields: metrics and config have different threshold lists");
    std::vector<std::pair<std::string, double>> f = {
        {"part_accuracy", m.part_accuracy},
        {"object_chamfer", m.object_chamfer},
        {"rotation_error_deg", m.rotation_error_deg},
        {"translation_error", m.translation_error},
    };
    for (size_t k = 0; k < m.rotation_recall.size(); ++k)
        f.push_back({"recall_" + num(cfg.rotation_recall_deg[k]) + "deg", m.rotation_recall[k]});
    for (size_t k = 0; k < m.translation_recall.size(); ++k)
        f.push_back({"recall_te_" + num(cfg.translation_recall[k]), m.translation_recall[k]});
    f.push_back({"rigidity_rmse", m.rigidity_rmse});
    f.push_back({"rigidity_relative_rmse", m.rigidity_relative_rmse});
    for (size_t k = 0; k < m.overlap_ratio.size(); ++k)
        f.push_back({"overlap_ratio_" + num(cfg.overlap_thresholds[k]), m.overlap_ratio[k]});
    f.push_back({"object_scale", m.object_scale});
    return f;
}

}  // namespace rpf
