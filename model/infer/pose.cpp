// Per-part Kabsch (double, Eigen SVD, official reflection fix), batch pose fitting over
// points_per_part slices, the hypothesis rigidity score, and FILE -> assembled-frame composition.
#include "model/infer/pose.hpp"

#include <cmath>
#include <string>

#include "host/error.hpp"

namespace rpf {

PartPose kabsch(const Eigen::Ref<const Points3d>& src, const Eigen::Ref<const Points3d>& tgt) {
    RPF_CHECK(src.rows() == tgt.rows(), "kabsch: source has ", src.rows(),
              " points but target has ", tgt.rows());
    RPF_CHECK(src.rows() > 0, "kabsch: empty point set");
    RPF_CHECK(src.allFinite() && tgt.allFinite(), "kabsch: non-finite coordinate in the input");
    const Eigen::RowVector3d mu_s = src.colwise().mean();
    const Eigen::RowVector3d mu_t = tgt.colwise().mean();
    const Eigen::Matrix3d H = (src.rowwise() - mu_s).transpose() * (tgt.rowwise() - mu_t);
    Eigen::JacobiSVD<Eigen::Matrix3d> svd(H, Eigen::ComputeFullU | Eigen::ComputeFullV);
    const Eigen::Matrix3d U = svd.matrixU();
    Eigen::Matrix3d V = svd.matrixV();
    PartPose pose;
    pose.R = V * U.transpose();
    if (pose.R.determinant() < 0) {
        V.col(2) *= -1;  // the last row of V^T
        pose.R = V * U.transpose();
    }
    pose.t = mu_t.transpose() - pose.R * mu_s.transpose();
    const Points3d fitted = (src * pose.R.transpose()).rowwise() + pose.t.transpose();
    pose.rmse = std::sqrt((fitted - tgt).rowwise().squaredNorm().mean());
    pose.num_points = int(src.rows());
    return pose;
}

namespace {

template <typename T>
BatchPoses fit_part_poses_impl(const T* src, const T* tgt, int batch, int num_points,
                               const int32_t* points_per_part, int max_parts) {
    RPF_CHECK(batch >= 0 && num_points > 0 && max_parts > 0, "fit_part_poses: bad shape (B=", batch,
              ", N=", num_points, ", P=", max_parts, ")");
    BatchPoses out;
    out.batch = batch;
    out.max_parts = max_parts;
    out.poses.resize(size_t(batch) * max_parts);
    for (int b = 0; b < batch; ++b) {
        const int32_t* ppp = points_per_part + size_t(b) * max_parts;
        long total = 0;
        for (int p = 0; p < max_parts; ++p) {
            RPF_CHECK(ppp[p] >= 0, "fit_part_poses: object ", b, " part ", p,
                      " has a negative point count (", ppp[p], ")");
            total += ppp[p];
        }
        RPF_CHECK(total == num_points, "fit_part_poses: object ", b, ": points_per_part sums to ",
                  total, " but N = ", num_points);
        long offset = 0;
        for (int p = 0; p < max_parts; ++p) {
            const int n = ppp[p];
            if (n == 0) continue;
            const size_t base = (size_t(b) * num_points + offset) * 3;
            const Points3d s =
                Eigen::Map<const Eigen::Matrix<T, Eigen::Dynamic, 3, Eigen::RowMajor>>(src + base,
                                                                                       n, 3)
                    .template cast<double>();
            const Points3d g =
                Eigen::Map<const Eigen::Matrix<T, Eigen::Dynamic, 3, Eigen::RowMajor>>(tgt + base,
                                                                                       n, 3)
                    .template cast<double>();
            try {
                out.at(b, p) = kabsch(s, g);
            } catch (const Error& e) {
                throw Error("fit_part_poses: object " + std::to_string(b) + " part " +
                            std::to_string(p) + ": " + e.what());
            }
            offset += n;
        }
    }
    return out;
}

}  // namespace

BatchPoses fit_part_poses(const float* src, const float* tgt, int batch, int num_points,
                          const int32_t* points_per_part, int max_parts) {
    return fit_part_poses_impl(src, tgt, batch, num_points, points_per_part, max_parts);
}

BatchPoses fit_part_poses(const double* src, const double* tgt, int batch, int num_points,
                          const int32_t* points_per_part, int max_parts) {
    return fit_part_poses_impl(src, tgt, batch, num_points, points_per_part, max_parts);
}

double object_fit_rmse(const BatchPoses& poses, int b) {
    RPF_CHECK(b >= 0 && b < poses.batch, "object_fit_rmse: object ", b, " out of range [0, ",
              poses.batch, ")");
    double sq = 0;
    long n = 0;
    for (int p = 0; p < poses.max_parts; ++p) {
        const PartPose& pp = poses.at(b, p);
        if (!pp.valid()) continue;
        sq += double(pp.num_points) * pp.rmse * pp.rmse;
        n += pp.num_points;
    }
    RPF_CHECK(n > 0, "object_fit_rmse: object ", b, " has no valid part");
    return std::sqrt(sq / double(n));
}

PreTransform loader_pre_transform(const Eigen::Matrix3d& R_gt, const Eigen::Vector3d& t_gt,
                                  const Eigen::Matrix3d& M, const Eigen::Vector3d& center,
                                  double scale) {
    RPF_CHECK(std::isfinite(scale) && scale > 0, "loader_pre_transform: scale must be > 0, got ",
              scale);
    PreTransform pre;
    pre.A = R_gt.transpose() * M;
    pre.b = -R_gt.transpose() * (M * center / scale + t_gt);
    pre.scale = scale;
    return pre;
}

OutputFrame loader_output_frame(const Eigen::Matrix3d& M, const Eigen::Vector3d& center) {
    OutputFrame out;
    out.Q = M.transpose();
    out.c = center;
    return out;
}

Eigen::Matrix4d file_to_assembled(const PreTransform& pre, const PartPose& pose,
                                  const OutputFrame& out) {
    RPF_CHECK(std::isfinite(pre.scale) && pre.scale > 0,
              "file_to_assembled: pre-transform scale must be > 0, got ", pre.scale);
    const Eigen::Matrix3d L = out.Q * pose.R * pre.A;
    const double ortho = (L.transpose() * L - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
    RPF_CHECK(L.allFinite() && ortho <= 1e-5 && L.determinant() > 0,
              "file_to_assembled: the composed linear part is not a rotation (orthogonality error ",
              ortho, ", det ", L.determinant(),
              "); an up-axis swap in the pre-transform must be undone by the output frame");
    Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
    T.topLeftCorner<3, 3>() = L;
    T.topRightCorner<3, 1>() = out.Q * (pre.scale * (pose.R * pre.b + pose.t)) + out.c;
    return T;
}

}  // namespace rpf
