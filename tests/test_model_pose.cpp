// Tests of model/pose: Kabsch against known rigid motions (incl. the reflection fix on a case with
// a known optimum), local optimality on noisy data, batch fitting over points_per_part slices, the
// rigidity score, and the FILE -> assembled composition against the loader's frames applied
// point by point.
#include <doctest/doctest.h>

#include <cmath>
#include <random>

#include "datasets/pipeline.hpp"
#include "host/error.hpp"
#include "model/infer/pose.hpp"

using rpf::Points3d;

namespace {

Eigen::Matrix3d axis_angle(Eigen::Vector3d axis, double deg) {
    return Eigen::AngleAxisd(deg * M_PI / 180.0, axis.normalized()).toRotationMatrix();
}

Eigen::Matrix3d random_rotation(std::mt19937_64& rng) {
    std::normal_distribution<double> n(0.0, 1.0);
    Eigen::Quaterniond q(n(rng), n(rng), n(rng), n(rng));
    return q.normalized().toRotationMatrix();
}

Points3d random_points(std::mt19937_64& rng, int n, double sx = 1, double sy = 0.6,
                       double sz = 0.3) {
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    Points3d p(n, 3);
    for (int i = 0; i < n; ++i) p.row(i) << sx * u(rng), sy * u(rng), sz * u(rng);
    return p;
}

// Column-vector motion x' = R x + t applied to row points.
Points3d apply(const Points3d& p, const Eigen::Matrix3d& R, const Eigen::Vector3d& t) {
    return (p * R.transpose()).rowwise() + t.transpose();
}

double residual(const Points3d& src, const Points3d& tgt, const Eigen::Matrix3d& R,
                const Eigen::Vector3d& t) {
    return (apply(src, R, t) - tgt).rowwise().squaredNorm().sum();
}

}  // namespace

TEST_CASE("kabsch recovers random rigid motions to 1e-9") {
    std::mt19937_64 rng(1234);
    for (int trial = 0; trial < 25; ++trial) {
        const Points3d src = random_points(rng, 5 + trial * 7);
        const Eigen::Matrix3d R = random_rotation(rng);
        const Eigen::Vector3d t = Eigen::Vector3d::Random() * 3;
        const rpf::PartPose pose = rpf::kabsch(src, apply(src, R, t));
        CHECK((pose.R - R).cwiseAbs().maxCoeff() < 1e-9);
        CHECK((pose.t - t).cwiseAbs().maxCoeff() < 1e-9);
        CHECK(pose.rmse < 1e-9);
        CHECK(pose.num_points == src.rows());
    }
}

TEST_CASE("kabsch reflection fix: a mirrored box gives the best proper rotation") {
    // Box corners (+-1.5, +-1, +-0.5): principal axes x, y, z with the smallest spread along z.
    // Target = the box mirrored in z, then moved by (R0, t0). The naive V U^T is the mirror
    // (det -1); the best proper rotation keeps z (the least costly axis to get wrong), so the
    // answer is R0 itself with per-point residual 2 |z| = 1, rmse 1.
    Points3d box(8, 3);
    int k = 0;
    for (double x : {-1.5, 1.5})
        for (double y : {-1.0, 1.0})
            for (double z : {-0.5, 0.5}) box.row(k++) << x, y, z;
    std::mt19937_64 rng(7);
    const Eigen::Matrix3d R1 = random_rotation(rng);  // tilt the box off the axes
    const Eigen::Matrix3d R0 = random_rotation(rng);
    const Eigen::Vector3d t0(0.3, -2.0, 1.1);
    const Eigen::Matrix3d mirror = Eigen::Vector3d(1, 1, -1).asDiagonal();
    const Points3d src = box * R1.transpose();
    const Points3d tgt = apply(box * mirror.transpose() * R1.transpose(), R0, t0);
    const rpf::PartPose pose = rpf::kabsch(src, tgt);
    CHECK(pose.R.determinant() == doctest::Approx(1.0).epsilon(1e-12));
    CHECK((pose.R - R0).cwiseAbs().maxCoeff() < 1e-9);
    CHECK((pose.t - t0).cwiseAbs().maxCoeff() < 1e-9);
    CHECK(pose.rmse == doctest::Approx(1.0).epsilon(1e-12));
    // The unconstrained optimum (the improper mirror map) fits exactly; ours must not be it.
    CHECK(residual(src, tgt, R0 * R1 * mirror * R1.transpose(), t0) < 1e-18);
}

TEST_CASE("kabsch on noisy data is a local optimum and its rmse is the residual") {
    std::mt19937_64 rng(99);
    std::normal_distribution<double> noise(0.0, 0.05);
    const Points3d src = random_points(rng, 200);
    Points3d tgt = apply(src, random_rotation(rng), Eigen::Vector3d(1, 2, 3));
    for (int i = 0; i < tgt.rows(); ++i)
        tgt.row(i) += Eigen::RowVector3d(noise(rng), noise(rng), noise(rng));
    const rpf::PartPose pose = rpf::kabsch(src, tgt);
    const double best = residual(src, tgt, pose.R, pose.t);
    CHECK(pose.rmse == doctest::Approx(std::sqrt(best / src.rows())).epsilon(1e-12));
    for (int axis = 0; axis < 3; ++axis)
        for (double d : {-1e-3, 1e-3}) {
            const Eigen::Matrix3d dR = axis_angle(Eigen::Vector3d::Unit(axis), d);
            CHECK(residual(src, tgt, dR * pose.R, pose.t) > best);
            Eigen::Vector3d dt = Eigen::Vector3d::Zero();
            dt[axis] = d;
            CHECK(residual(src, tgt, pose.R, pose.t + dt) > best);
        }
}

TEST_CASE("kabsch rejects bad input") {
    Points3d a = Points3d::Zero(4, 3), b = Points3d::Zero(5, 3);
    CHECK_THROWS_AS(rpf::kabsch(a, b), rpf::Error);
    CHECK_THROWS_AS(rpf::kabsch(Points3d(0, 3), Points3d(0, 3)), rpf::Error);
    Points3d c = Points3d::Zero(5, 3);
    c(2, 1) = std::nan("");
    CHECK_THROWS_AS(rpf::kabsch(c, b), rpf::Error);
}

TEST_CASE("fit_part_poses: per-part slices of a padded float batch") {
    const int B = 2, N = 60, P = 64;
    std::mt19937_64 rng(5);
    std::vector<int32_t> ppp(B * P, 0);
    ppp[0] = 25, ppp[1] = 20, ppp[2] = 15;  // object 0: 3 parts
    ppp[P + 0] = 40, ppp[P + 1] = 20;       // object 1: 2 parts
    std::vector<float> src(B * N * 3), tgt(B * N * 3);
    std::vector<Eigen::Matrix3d> Rs;
    std::vector<Eigen::Vector3d> ts;
    for (int b = 0; b < B; ++b) {
        int off = 0;
        for (int p = 0; p < P && ppp[b * P + p] > 0; ++p) {
            const int n = ppp[b * P + p];
            const Points3d s = random_points(rng, n);
            Rs.push_back(random_rotation(rng));
            ts.push_back(Eigen::Vector3d::Random());
            const Points3d g = apply(s, Rs.back(), ts.back());
            for (int i = 0; i < n; ++i)
                for (int d = 0; d < 3; ++d) {
                    src[(size_t(b) * N + off + i) * 3 + d] = float(s(i, d));
                    tgt[(size_t(b) * N + off + i) * 3 + d] = float(g(i, d));
                }
            off += n;
        }
    }
    const rpf::BatchPoses poses = rpf::fit_part_poses(src.data(), tgt.data(), B, N, ppp.data());
    REQUIRE(poses.batch == B);
    REQUIRE(poses.max_parts == P);
    int k = 0;
    for (int b = 0; b < B; ++b)
        for (int p = 0; p < P; ++p) {
            const rpf::PartPose& pp = poses.at(b, p);
            if (ppp[b * P + p] == 0) {
                CHECK_FALSE(pp.valid());
                CHECK(pp.R.isIdentity());
                continue;
            }
            CHECK(pp.num_points == ppp[b * P + p]);
            CHECK((pp.R - Rs[k]).cwiseAbs().maxCoeff() < 1e-5);  // float inputs
            CHECK((pp.t - ts[k]).cwiseAbs().maxCoeff() < 1e-5);
            CHECK(pp.rmse < 1e-5);
            ++k;
        }
    CHECK(k == 5);
    CHECK(rpf::object_fit_rmse(poses, 0) < 1e-5);

    // Counts that do not sum to N and NaN coordinates are rejected, naming the object.
    std::vector<int32_t> bad = ppp;
    bad[P + 1] = 19;
    CHECK_THROWS_WITH_AS(rpf::fit_part_poses(src.data(), tgt.data(), B, N, bad.data()),
                         doctest::Contains("object 1"), rpf::Error);
    std::vector<float> nan_src = src;
    nan_src[3 * 30] = std::nanf("");
    CHECK_THROWS_WITH_AS(rpf::fit_part_poses(nan_src.data(), tgt.data(), B, N, ppp.data()),
                         doctest::Contains("part 1"), rpf::Error);
}

TEST_CASE("object_fit_rmse is the point-weighted RMS of the part residuals") {
    // Part 0: 8 box corners mirrored in z (rmse 1, see above); part 1: 4 exact points (rmse 0).
    Points3d box(8, 3);
    int k = 0;
    for (double x : {-1.5, 1.5})
        for (double y : {-1.0, 1.0})
            for (double z : {-0.5, 0.5}) box.row(k++) << x, y, z;
    Points3d mirrored = box;
    mirrored.col(2) *= -1;
    std::mt19937_64 rng(3);
    const Points3d other = random_points(rng, 4);
    Points3d src(12, 3), tgt(12, 3);
    src << box, other;
    tgt << mirrored, apply(other, random_rotation(rng), Eigen::Vector3d(1, 0, 0));
    const int32_t ppp[3] = {8, 4, 0};
    const rpf::BatchPoses poses = rpf::fit_part_poses(src.data(), tgt.data(), 1, 12, ppp, 3);
    CHECK(poses.at(0, 0).rmse == doctest::Approx(1.0).epsilon(1e-12));
    CHECK(poses.at(0, 1).rmse < 1e-9);
    CHECK(rpf::object_fit_rmse(poses, 0) == doctest::Approx(std::sqrt(8.0 / 12.0)).epsilon(1e-9));
}

TEST_CASE("file_to_assembled composes the loader frames with a predicted pose") {
    // A synthetic loader (datasets/pipeline.hpp conventions, column form): NORM = M (FILE - c) / s
    // with M = G S (S = [x, z, y] swap, a reflection), and per part NORM = R_gt INPUT + t_gt.
    std::mt19937_64 rng(11);
    Eigen::Matrix3d S;
    S << 1, 0, 0, 0, 0, 1, 0, 1, 0;
    const Eigen::Matrix3d M = random_rotation(rng) * S;
    const Eigen::Vector3d center(10, -4, 2.5);
    const double scale = 7.5;
    const rpf::OutputFrame frame = rpf::loader_output_frame(M, center);

    // A global rigid motion of the whole predicted assembly, in NORM units.
    const Eigen::Matrix3d W = random_rotation(rng);
    const Eigen::Vector3d w(0.1, -0.2, 0.05);
    for (int part = 0; part < 3; ++part) {
        const Points3d file =
            (random_points(rng, 30).rowwise() + Eigen::RowVector3d(3.0 * part, 1, -2)) * 4.0;
        const Points3d norm = ((file.rowwise() - center.transpose()) * M.transpose()) / scale;
        const Eigen::Vector3d t_gt = norm.colwise().mean().transpose();
        const Eigen::Matrix3d R_gt = random_rotation(rng);
        const Points3d input = (norm.rowwise() - t_gt.transpose()) * R_gt;  // R_gt^T (x - t)

        const rpf::PreTransform pre = rpf::loader_pre_transform(R_gt, t_gt, M, center, scale);
        const Points3d via_pre = ((file * pre.A.transpose()) / scale).rowwise() + pre.b.transpose();
        CHECK((via_pre - input).cwiseAbs().maxCoeff() < 1e-12);

        // A perfect prediction maps every file onto itself.
        rpf::PartPose exact;
        exact.R = R_gt;
        exact.t = t_gt;
        const Eigen::Matrix4d I4 = rpf::file_to_assembled(pre, exact, frame);
        CHECK((I4 - Eigen::Matrix4d::Identity()).cwiseAbs().maxCoeff() < 1e-12);

        // A globally moved prediction: the 4x4 must agree with the frames applied point by point,
        // and be the same rigid motion M^T W M (plus a shift) for every part.
        rpf::PartPose moved;
        moved.R = W * R_gt;
        moved.t = W * t_gt + w;
        const Eigen::Matrix4d T = rpf::file_to_assembled(pre, moved, frame);
        const Points3d pred_norm = apply(input, moved.R, moved.t);
        const Points3d expect =
            ((pred_norm * scale) * frame.Q.transpose()).rowwise() + frame.c.transpose();
        const Points3d got = apply(file, T.topLeftCorner<3, 3>(), T.topRightCorner<3, 1>());
        CHECK((got - expect).cwiseAbs().maxCoeff() < 1e-9);
        CHECK((T.topLeftCorner<3, 3>() - M.transpose() * W * M).cwiseAbs().maxCoeff() < 1e-12);
        CHECK(T.topLeftCorner<3, 3>().determinant() == doctest::Approx(1.0).epsilon(1e-12));
        CHECK(T.row(3).isApprox(Eigen::RowVector4d(0, 0, 0, 1)));

        // Without the output frame the swap is left in: a reflection, which is refused.
        CHECK_THROWS_WITH_AS(rpf::file_to_assembled(pre, moved), doctest::Contains("rotation"),
                             rpf::Error);
    }
}

TEST_CASE("file_to_assembled agrees with datasets' pose_in_file_frame on a loader Sample") {
    // Two independent derivations of the same map (datasets/pipeline.cpp works in row form).
    std::mt19937_64 rng(13);
    rpf::data::Sample s;
    s.num_parts = 3;
    s.scale = 2.75f;
    s.center = {0.5, -1.25, 3.0};
    s.up_swapped = true;
    const Eigen::Matrix3d G = random_rotation(rng);
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) s.init_rotation[3 * r + c] = G(r, c);
    Eigen::Matrix3d S;
    S << 1, 0, 0, 0, 0, 1, 0, 1, 0;
    const Eigen::Matrix3d M = G * S;
    const Eigen::Vector3d center(s.center[0], s.center[1], s.center[2]);
    for (int p = 0; p < s.num_parts; ++p) {
        const Eigen::Matrix3d R = random_rotation(rng);
        for (int k = 0; k < 9; ++k) s.rotations.push_back(float(R(k / 3, k % 3)));
        for (int k = 0; k < 3; ++k) s.translations.push_back(float(0.1 * (p + 1) * (k - 1)));
    }
    for (int p = 0; p < s.num_parts; ++p) {
        Eigen::Matrix3d R_gt;
        Eigen::Vector3d t_gt;
        for (int k = 0; k < 9; ++k) R_gt(k / 3, k % 3) = s.rotations[9 * p + k];
        for (int k = 0; k < 3; ++k) t_gt[k] = s.translations[3 * p + k];
        rpf::PartPose pred;
        pred.R = random_rotation(rng);
        pred.t = Eigen::Vector3d(0.2, -0.1, 0.3) * (p + 1);
        rpf::data::RigidPose rp;
        for (int k = 0; k < 9; ++k) rp.R[k] = pred.R(k / 3, k % 3);
        for (int k = 0; k < 3; ++k) rp.t[k] = pred.t[k];
        const rpf::data::RigidPose theirs = rpf::data::pose_in_file_frame(s, p, rp);
        // Both sides read the same float-stored R_gt / t_gt, so they agree to rounding.
        const Eigen::Matrix4d ours =
            rpf::file_to_assembled(rpf::loader_pre_transform(R_gt, t_gt, M, center, s.scale), pred,
                                   rpf::loader_output_frame(M, center));
        for (int k = 0; k < 9; ++k) CHECK(std::abs(ours(k / 3, k % 3) - theirs.R[k]) < 1e-12);
        for (int k = 0; k < 3; ++k) CHECK(std::abs(ours(k, 3) - theirs.t[k]) < 1e-12);
    }
}
