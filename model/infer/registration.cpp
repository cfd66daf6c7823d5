// Registration score and point-to-plane ICP (see registration.hpp).
#include "model/infer/registration.hpp"

#include <Eigen/Dense>
#include <cmath>

#include "datasets/normals.hpp"
#include "host/error.hpp"

namespace rpf {

namespace {

void check_part(const std::vector<float>& p, const char* what) {
    RPF_CHECK(p.size() >= 3 && p.size() % 3 == 0, "registration: the ", what, " has no points");
    for (float v : p)
        RPF_CHECK(std::isfinite(v), "registration: the ", what, " has a non-finite coordinate");
}

Eigen::Matrix3d rot(const data::RigidPose& p) {
    Eigen::Matrix3d R;
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) R(i, j) = p.R[size_t(3 * i + j)];
    return R;
}

}  // namespace

double default_overlap_tau(const std::vector<float>& target) {
    check_part(target, "target");
    const double d = data::bbox_diagonal(target);
    return d > 0 ? 0.02 * d : 1e-6;
}

double overlap_score(const std::vector<float>& source, const std::vector<float>& target,
                     const data::RigidPose& pose, double tau) {
    check_part(source, "source");
    check_part(target, "target");
    RPF_CHECK(tau > 0 && std::isfinite(tau), "overlap_score: tau must be positive, got ", tau);
    const data::PointGrid grid(target, std::max(tau, default_overlap_tau(target) * 0.5));
    const Eigen::Matrix3d R = rot(pose);
    const Eigen::Vector3d t(pose.t[0], pose.t[1], pose.t[2]);
    size_t hit = 0;
    const size_t n = source.size() / 3;
    for (size_t i = 0; i < n; ++i) {
        const Eigen::Vector3d p =
            R * Eigen::Vector3d(source[3 * i], source[3 * i + 1], source[3 * i + 2]) + t;
        const double q[3] = {p[0], p[1], p[2]};
        double d2;
        if (grid.nearest(q, tau, &d2) >= 0) ++hit;
    }
    return double(hit) / double(n);
}

RefineResult refine_icp(const std::vector<float>& source, const std::vector<float>& target,
                        const std::vector<float>& target_normals, const data::RigidPose& init,
                        const RefineOptions& opt) {
    check_part(source, "source");
    check_part(target, "target");
    RPF_CHECK(target_normals.empty() || target_normals.size() == target.size(),
              "refine_icp: the target has ", target.size() / 3, " points but ",
              target_normals.size() / 3, " normals");
    RPF_CHECK(!opt.scales.empty() && opt.iterations >= 1,
              "refine_icp: needs at least one scale and one iteration");
    const double origin[3] = {0, 0, 0};
    const std::vector<float> nrm =
        target_normals.empty() ? data::estimate_normals(target, 16, origin) : target_normals;
    const double base = opt.max_distance > 0 ? opt.max_distance : default_overlap_tau(target);
    double top = 0;
    for (double s : opt.scales) top = std::max(top, s);
    const data::PointGrid grid(target, base * std::max(top, 1.0) * 0.5);
    Eigen::Matrix3d R = rot(init);
    Eigen::Vector3d t(init.t[0], init.t[1], init.t[2]);
    const size_t n = source.size() / 3;
    RefineResult res;
    for (double s : opt.scales) {
        const double dist = base * s;
        for (int it = 0; it < opt.iterations; ++it) {
            Eigen::Matrix<double, 6, 6> A = Eigen::Matrix<double, 6, 6>::Zero();
            Eigen::Matrix<double, 6, 1> b = Eigen::Matrix<double, 6, 1>::Zero();
            size_t used = 0;
            for (size_t i = 0; i < n; ++i) {
                const Eigen::Vector3d p =
                    R * Eigen::Vector3d(source[3 * i], source[3 * i + 1], source[3 * i + 2]) + t;
                const double q3[3] = {p[0], p[1], p[2]};
                double d2;
                const int64_t j = grid.nearest(q3, dist, &d2);
                if (j < 0) continue;
                const Eigen::Vector3d q(target[3 * size_t(j)], target[3 * size_t(j) + 1],
                                        target[3 * size_t(j) + 2]);
                const Eigen::Vector3d nn(nrm[3 * size_t(j)], nrm[3 * size_t(j) + 1],
                                         nrm[3 * size_t(j) + 2]);
                const double r = nn.dot(p - q);
                double w = 1;
                if (opt.robust) {
                    const double u = r / dist;
                    w = std::abs(u) < 1 ? (1 - u * u) * (1 - u * u) : 0;
                }
                if (w <= 0) continue;
                Eigen::Matrix<double, 6, 1> J;
                J.head<3>() = p.cross(nn);
                J.tail<3>() = nn;
                A += w * J * J.transpose();
                b -= w * J * r;
                ++used;
            }
            ++res.iterations;
            if (used < 6) break;
            A.diagonal().array() += 1e-12 * A.trace();
            const Eigen::Matrix<double, 6, 1> x = A.ldlt().solve(b);
            if (!x.allFinite()) break;
            const Eigen::Vector3d w = x.head<3>();
            const double ang = w.norm();
            const Eigen::Matrix3d dR = ang > 0 ? Eigen::AngleAxisd(ang, w / ang).toRotationMatrix()
                                               : Eigen::Matrix3d::Identity();
            R = dR * R;
            t = dR * t + x.tail<3>();
            if (ang < opt.tolerance && x.tail<3>().norm() < opt.tolerance * dist) break;
        }
    }
    // re-orthonormalise, then the fit at the finest distance
    Eigen::JacobiSVD<Eigen::Matrix3d> svd(R, Eigen::ComputeFullU | Eigen::ComputeFullV);
    R = svd.matrixU() * svd.matrixV().transpose();
    size_t hit = 0;
    double sq = 0;
    for (size_t i = 0; i < n; ++i) {
        const Eigen::Vector3d p =
            R * Eigen::Vector3d(source[3 * i], source[3 * i + 1], source[3 * i + 2]) + t;
        const double q3[3] = {p[0], p[1], p[2]};
        double d2;
        if (grid.nearest(q3, base, &d2) >= 0) {
            ++hit;
            sq += d2;
        }
    }
    res.fitness = double(hit) / double(n);
    res.rmse = hit ? std::sqrt(sq / double(hit)) : 0;
    for (int i = 0; i < 3; ++i) {
        for (int j = 0; j < 3; ++j) res.pose.R[size_t(3 * i + j)] = R(i, j);
        res.pose.t[size_t(i)] = t[i];
    }
    return res;
}

}  // namespace rpf
