// Tests of model/metrics and model/hungarian: Hungarian vs brute force, k-d tree vs brute force,
// Chamfer by hand, ICP on a known motion, and the object metrics on crafted assemblies with
// analytic answers (7-degree rotation error, swapped identical parts, rigidity of a scaled box),
// including each official-quirk flag changing the result in its documented way.
#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <numeric>
#include <random>

#include "host/error.hpp"
#include "model/eval/hungarian.hpp"
#include "model/eval/metrics.hpp"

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

// Points in an anisotropic box: no symmetry ICP could slip along.
Points3d blob(std::mt19937_64& rng, int n, double sx = 1.0, double sy = 0.5, double sz = 0.25) {
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    Points3d p(n, 3);
    for (int i = 0; i < n; ++i) p.row(i) << sx * u(rng), sy * u(rng), sz * u(rng);
    return p;
}

// Column-vector motion x' = R x + t on row points.
Points3d apply(const Points3d& p, const Eigen::Matrix3d& R, const Eigen::Vector3d& t) {
    return (p * R.transpose()).rowwise() + t.transpose();
}

// Rotation by R about the point c.
Points3d rotate_about(const Points3d& p, const Eigen::Matrix3d& R, const Eigen::Vector3d& c) {
    return apply(p, R, c - R * c);
}

Points3d stack(const std::vector<Points3d>& parts) {
    int n = 0;
    for (const auto& p : parts) n += int(p.rows());
    Points3d out(n, 3);
    int r = 0;
    for (const auto& p : parts) {
        out.middleRows(r, p.rows()) = p;
        r += int(p.rows());
    }
    return out;
}

double brute_chamfer(const Points3d& x, const Points3d& y) {
    auto one = [](const Points3d& a, const Points3d& b) {
        double s = 0;
        for (int i = 0; i < a.rows(); ++i)
            s += (b.rowwise() - a.row(i)).rowwise().squaredNorm().minCoeff();
        return s / double(a.rows());
    };
    return one(x, y) + one(y, x);
}

// An object from GT parts and predicted parts; cond = each GT part centred and rotated by
// cond_rot[p] (the loader's INPUT frame), so the Kabsch pose of part p is exact whenever the
// predicted part is a rigid copy of its GT part.
rpf::ObjectEvalInput make_object(const std::vector<Points3d>& gt_parts,
                                 const std::vector<Points3d>& pred_parts,
                                 const std::vector<Eigen::Matrix3d>& cond_rot, int anchor,
                                 double scale = 1.0) {
    rpf::ObjectEvalInput in;
    std::vector<Points3d> cond;
    for (size_t p = 0; p < gt_parts.size(); ++p) {
        const Eigen::RowVector3d mu = gt_parts[p].colwise().mean();
        cond.push_back((gt_parts[p].rowwise() - mu) * cond_rot[p]);  // R^T (x - mu)
        in.points_per_part.push_back(int(gt_parts[p].rows()));
        in.anchor_parts.push_back(int(p) == anchor ? 1 : 0);
    }
    in.cond = stack(cond);
    in.gt = stack(gt_parts);
    in.pred = stack(pred_parts);
    in.scale = scale;
    return in;
}

}  // namespace

// ---- Hungarian ------------------------------------------------------------------------------

TEST_CASE("linear_sum_assignment matches brute force over all permutations (n <= 7)") {
    std::mt19937_64 rng(2024);
    std::uniform_real_distribution<double> u(-5.0, 10.0);
    std::uniform_int_distribution<int> small(0, 2);
    for (int n = 1; n <= 7; ++n)
        for (int trial = 0; trial < 12; ++trial) {
            Eigen::MatrixXd c(n, n);
            const bool ties = trial % 3 == 0;  // integer costs with many ties
            for (int i = 0; i < n; ++i)
                for (int j = 0; j < n; ++j) c(i, j) = ties ? double(small(rng)) : u(rng);
            std::vector<int> perm(n);
            std::iota(perm.begin(), perm.end(), 0);
            double best = std::numeric_limits<double>::infinity();
            do {
                double s = 0;
                for (int i = 0; i < n; ++i) s += c(i, perm[i]);
                best = std::min(best, s);
            } while (std::next_permutation(perm.begin(), perm.end()));
            const rpf::Assignment a = rpf::linear_sum_assignment(c);
            std::vector<int> cols = a.col_for_row;
            std::sort(cols.begin(), cols.end());
            for (int j = 0; j < n; ++j) REQUIRE(cols[j] == j);  // a permutation
            double s = 0;
            for (int i = 0; i < n; ++i) s += c(i, a.col_for_row[i]);
            CHECK(s == doctest::Approx(best).epsilon(1e-12));
            CHECK(a.cost == doctest::Approx(best).epsilon(1e-12));
        }
}

TEST_CASE("linear_sum_assignment: rectangular, ties resolved like scipy, bad input") {
    // Rectangular both ways, against brute force over injective maps.
    std::mt19937_64 rng(8);
    std::uniform_real_distribution<double> u(0.0, 1.0);
    for (auto [r, c] : {std::pair<int, int>{3, 5}, {5, 3}, {2, 6}}) {
        Eigen::MatrixXd m(r, c);
        for (int i = 0; i < r; ++i)
            for (int j = 0; j < c; ++j) m(i, j) = u(rng);
        const Eigen::MatrixXd w = r <= c ? m : Eigen::MatrixXd(m.transpose());
        std::vector<int> cols(w.cols());
        std::iota(cols.begin(), cols.end(), 0);
        double best = 1e300;
        do {
            double s = 0;
            for (int i = 0; i < w.rows(); ++i) s += w(i, cols[i]);
            best = std::min(best, s);
        } while (std::next_permutation(cols.begin(), cols.end()));
        const rpf::Assignment a = rpf::linear_sum_assignment(m);
        CHECK(a.cost == doctest::Approx(best).epsilon(1e-12));
        int matched = 0;
        for (int j : a.col_for_row) matched += j >= 0;
        CHECK(matched == std::min(r, c));
    }
    // scipy.optimize.linear_sum_assignment(np.zeros((4, 4))) returns the identity.
    const rpf::Assignment z = rpf::linear_sum_assignment(Eigen::MatrixXd::Zero(4, 4));
    CHECK(z.col_for_row == std::vector<int>{0, 1, 2, 3});
    // Binary costs with many optimal matchings: the one scipy 1.17.1 linear_sum_assignment picks
    // (golden values from running it), which is what feeds the official RE/TE.
    const int golden[6][2][5][5] = {
        {{{0, 0, 0, 1, 1}, {1, 1, 1, 1, 0}, {0, 1, 1, 0, 0}, {0, 1, 1, 0, 1}, {0, 1, 0, 1, 0}},
         {{1, 4, 3, 0, 2}}},
        {{{0, 1, 0, 0, 1}, {0, 1, 0, 1, 1}, {1, 0, 1, 1, 0}, {1, 0, 1, 1, 0}, {0, 0, 1, 1, 0}},
         {{3, 2, 1, 4, 0}}},
        {{{1, 0, 1, 0, 1}, {0, 0, 1, 0, 0}, {0, 1, 1, 0, 1}, {0, 0, 1, 0, 1}, {1, 0, 1, 0, 0}},
         {{1, 4, 3, 0, 2}}},
        {{{0, 0, 0, 0, 1}, {0, 0, 1, 0, 1}, {0, 1, 1, 1, 1}, {0, 0, 0, 1, 0}, {1, 0, 1, 1, 1}},
         {{2, 3, 0, 4, 1}}},
        {{{0, 0, 1, 0, 1}, {1, 0, 1, 0, 1}, {1, 1, 1, 1, 1}, {0, 0, 1, 1, 0}, {0, 1, 0, 1, 0}},
         {{3, 1, 2, 4, 0}}},
        {{{0, 0, 0, 1, 1}, {1, 1, 0, 1, 0}, {1, 0, 1, 0, 0}, {0, 0, 1, 0, 1}, {0, 0, 1, 0, 0}},
         {{0, 2, 1, 3, 4}}},
    };
    for (const auto& g : golden) {
        Eigen::MatrixXd m(5, 5);
        for (int i = 0; i < 5; ++i)
            for (int j = 0; j < 5; ++j) m(i, j) = g[0][i][j];
        const std::vector<int> want(g[1][0], g[1][0] + 5);
        CHECK(rpf::linear_sum_assignment(m).col_for_row == want);
    }
    Eigen::MatrixXd bad = Eigen::MatrixXd::Zero(2, 2);
    bad(0, 1) = std::numeric_limits<double>::infinity();
    CHECK_THROWS_AS(rpf::linear_sum_assignment(bad), rpf::Error);
}

// ---- Nearest neighbours, Chamfer, ICP ---------------------------------------------------------

TEST_CASE("KdTree3 nearest neighbour equals brute force, duplicates included") {
    std::mt19937_64 rng(17);
    Points3d pts = blob(rng, 700);
    pts.middleRows(600, 50) = pts.middleRows(0, 50);  // exact duplicates
    const rpf::KdTree3 tree(pts);
    const Points3d queries = blob(rng, 300, 1.3, 0.8, 0.5);
    for (int q = 0; q < queries.rows() + 20; ++q) {
        const Eigen::Vector3d x =
            q < queries.rows() ? Eigen::Vector3d(queries.row(q)) : Eigen::Vector3d(pts.row(q));
        int bi = -1;
        double bd = 1e300;
        for (int j = 0; j < pts.rows(); ++j) {
            const double dj = (Eigen::Vector3d(pts.row(j)) - x).squaredNorm();
            if (dj < bd) bd = dj, bi = j;  // strict: ties keep the lower index
        }
        const auto [i, d] = tree.nearest(x);
        CHECK(d == bd);
        CHECK(i == bi);
    }
}

TEST_CASE("chamfer_distance: squared, per-direction mean, summed (computed by hand)") {
    Points3d x(2, 3), y(3, 3);
    x << 0, 0, 0, 1, 0, 0;
    y << 0, 0, 0, 0, 2, 0, 1, 0, 1;
    // X -> Y: 0 and min(1, 5, 1) = 1, mean 1/2. Y -> X: 0, min(4, 5) = 4, min(2, 1) = 1, mean 5/3.
    CHECK(rpf::chamfer_distance(x, y) == doctest::Approx(0.5 + 5.0 / 3.0).epsilon(1e-15));
    CHECK(rpf::chamfer_distance(y, x) == doctest::Approx(0.5 + 5.0 / 3.0).epsilon(1e-15));
    std::mt19937_64 rng(4);
    const Points3d a = blob(rng, 400), b = blob(rng, 333);
    CHECK(rpf::chamfer_distance(a, b) == doctest::Approx(brute_chamfer(a, b)).epsilon(1e-12));
}

TEST_CASE("ICP recovers a known small rigid motion (pytorch3d convention Y = X R + T)") {
    std::mt19937_64 rng(21);
    const Points3d Y = blob(rng, 500);
    const Eigen::Matrix3d Rc = axis_angle(Eigen::Vector3d(1, 2, 0.5), 6.0);
    const Eigen::Vector3d tc(0.04, -0.03, 0.02);
    const Points3d X = apply(Y, Rc.transpose(), -Rc.transpose() * tc);  // Y = Rc X + tc
    const rpf::IcpResult r = rpf::iterative_closest_point(X, Y);
    CHECK(r.converged);
    CHECK(r.iterations < 100);
    CHECK(r.rmse < 1e-9);
    CHECK((r.R - Rc.transpose()).cwiseAbs().maxCoeff() < 1e-9);  // row form: R = Rc^T
    CHECK((r.T.transpose() - tc).cwiseAbs().maxCoeff() < 1e-9);
    CHECK(rpf::rotation_angle_deg(r.R) == doctest::Approx(6.0).epsilon(1e-9));

    // Honours max_iterations and stops on a relative rmse change below the threshold.
    rpf::IcpOptions one;
    one.max_iterations = 1;
    const rpf::IcpResult r1 = rpf::iterative_closest_point(X, Y, one);
    CHECK(r1.iterations == 1);
    CHECK_FALSE(r1.converged);
    CHECK(r1.rmse > r.rmse);
}

// ---- Object metrics -----------------------------------------------------------------------------

TEST_CASE("RE of a part rotated by exactly 7 degrees; Q3 and Q4 change RE/TE as documented") {
    std::mt19937_64 rng(31);
    const Points3d anchor = blob(rng, 500, 1.0, 0.8, 0.3);
    const Points3d part =
        (blob(rng, 400, 0.6, 0.3, 0.15).rowwise() + Eigen::RowVector3d(2.0, 0.5, -0.3)).eval();
    const Eigen::Vector3d mu = part.colwise().mean().transpose();
    const Eigen::Matrix3d R7 = axis_angle(Eigen::Vector3d(0.3, 1.0, 0.2), 7.0);
    const Points3d part_pred = rotate_about(part, R7, mu);  // rotated about its own centroid
    const double scale = 3.0;
    const rpf::ObjectEvalInput in =
        make_object({anchor, part}, {anchor, part_pred},
                    {Eigen::Matrix3d::Identity(), random_rotation(rng)}, 0, scale);
    rpf::MetricsConfig cfg;
    const rpf::ObjectMetrics m = rpf::evaluate_object(in, cfg);
    CHECK(m.num_parts == 2);
    CHECK(m.num_evaluated_parts == 1);
    CHECK(m.part_rotation_error_deg[0] == 0.0);  // the anchor is not evaluated
    CHECK(m.part_rotation_error_deg[1] == doctest::Approx(7.0).epsilon(1e-9));
    CHECK(m.rotation_error_deg == doctest::Approx(7.0).epsilon(1e-9));
    CHECK(m.translation_error < 1e-9);                          // the centroid did not move
    CHECK(m.rotation_recall == std::vector<double>{0.0, 1.0});  // 7 > 5, 7 <= 10
    CHECK(m.translation_recall == std::vector<double>{1.0, 1.0});
    CHECK(m.matched_part == std::vector<int>{0, 1});

    // Q3: the sum over the one non-anchor part is divided by both parts.
    rpf::MetricsConfig q3;
    q3.quirks.divide_by_all_parts = true;
    CHECK(rpf::evaluate_object(in, q3).rotation_error_deg == doctest::Approx(3.5).epsilon(1e-9));
    // Q4: TE about the world origin. Rotating about mu in row form is y = x R7^T + (mu - mu R7^T),
    // so |T_e| * scale = |mu - R7 mu| * scale.
    rpf::MetricsConfig q4;
    q4.quirks.origin_translation = true;
    const double te_origin = (mu - R7 * mu).norm() * scale;
    CHECK(te_origin > 0.1);
    CHECK(rpf::evaluate_object(in, q4).translation_error ==
          doctest::Approx(te_origin).epsilon(1e-8));
    // A pure translation d of the part: TE = |d| * scale either way, RE = 0.
    const Eigen::Vector3d d(0.003, -0.001, 0.002);
    const rpf::ObjectEvalInput shifted =
        make_object({anchor, part}, {anchor, apply(part, Eigen::Matrix3d::Identity(), d)},
                    {Eigen::Matrix3d::Identity(), random_rotation(rng)}, 0, scale);
    const rpf::ObjectMetrics ms = rpf::evaluate_object(shifted, cfg);
    CHECK(ms.translation_error == doctest::Approx(d.norm() * scale).epsilon(1e-8));
    CHECK(ms.rotation_error_deg < 1e-6);
    CHECK(ms.translation_recall == std::vector<double>{0.0, 1.0});  // 0.0112: > 0.01, <= 0.05
}

TEST_CASE("part accuracy: swapped identical parts score 100% with Hungarian; Q5 on RE") {
    std::mt19937_64 rng(41);
    const Points3d anchor = blob(rng, 300, 1.0, 1.0, 0.2);
    const Points3d shape = blob(rng, 200, 0.3, 0.2, 0.1);
    const Points3d at1 = (shape.rowwise() + Eigen::RowVector3d(2, 0, 0)).eval();
    const Points3d at2 = (shape.rowwise() + Eigen::RowVector3d(-2, 0, 0)).eval();
    // Parts 1 and 2 are the same shape; the prediction puts each one where the other belongs.
    // Part 1's condition is unrotated, part 2's is rotated by 7 degrees.
    const Eigen::Matrix3d R7 = axis_angle(Eigen::Vector3d(0.2, 0.1, 1.0), 7.0);
    const rpf::ObjectEvalInput in =
        make_object({anchor, at1, at2}, {anchor, at2, at1},
                    {Eigen::Matrix3d::Identity(), Eigen::Matrix3d::Identity(), R7}, 0);
    rpf::MetricsConfig cfg;
    const rpf::ObjectMetrics m = rpf::evaluate_object(in, cfg);
    CHECK(m.part_accuracy == 1.0);
    CHECK(m.matched_part == std::vector<int>{0, 2, 1});
    CHECK(m.part_chamfer[1] < 1e-20);
    CHECK(m.object_chamfer < 1e-20);
    // Index matching would fail both swapped parts: their CDs are far above the threshold.
    CHECK(rpf::chamfer_distance(at1, at2) > 1.0);
    // Ours: GT part 1 is compared with part 2's own predicted placement, a perfect fit.
    CHECK(m.rotation_error_deg < 1e-6);
    CHECK(m.translation_error < 1e-9);
    // Q5: part 2's pose applied to part 1's condition points leaves the 7-degree difference of
    // the two conditions (and its inverse for GT part 2).
    rpf::MetricsConfig q5;
    q5.quirks.cond_of_gt_part = true;
    const rpf::ObjectMetrics m5 = rpf::evaluate_object(in, q5);
    CHECK(m5.part_rotation_error_deg[1] == doctest::Approx(7.0).epsilon(1e-8));
    CHECK(m5.part_rotation_error_deg[2] == doctest::Approx(7.0).epsilon(1e-8));
    CHECK(m5.part_accuracy == 1.0);  // PA does not use poses
}

TEST_CASE("part accuracy threshold is in file units; CD scales with scale^2") {
    std::mt19937_64 rng(43);
    const Points3d a = blob(rng, 300),
                   b = (blob(rng, 300).rowwise() + Eigen::RowVector3d(3, 0, 0)).eval();
    const Eigen::Vector3d d(0.04, 0, 0);  // part 1 shifted by 0.04 (normalised units)
    const Points3d b_pred = apply(b, Eigen::Matrix3d::Identity(), d);
    const std::vector<Eigen::Matrix3d> I2(2, Eigen::Matrix3d::Identity());
    rpf::MetricsConfig cfg;
    cfg.anchor_free = false;
    const double cd1 = rpf::chamfer_distance(b, b_pred);
    REQUIRE(cd1 < 0.01);
    REQUIRE(cd1 * 9.0 > 0.01);
    const rpf::ObjectMetrics m1 =
        rpf::evaluate_object(make_object({a, b}, {a, b_pred}, I2, 0), cfg);
    const rpf::ObjectMetrics m3 =
        rpf::evaluate_object(make_object({a, b}, {a, b_pred}, I2, 0, 3.0), cfg);
    CHECK(m1.part_accuracy == 1.0);
    CHECK(m3.part_accuracy == 0.5);  // the anchor still counts
    CHECK(m3.part_chamfer[1] == doctest::Approx(9.0 * cd1).epsilon(1e-12));
    CHECK(m3.object_chamfer ==
          doctest::Approx(9.0 * rpf::chamfer_distance(stack({a, b}), stack({a, b_pred})))
              .epsilon(1e-12));
    CHECK(m3.translation_error == doctest::Approx(3.0 * d.norm()).epsilon(1e-8));
}

TEST_CASE("anchor pre-alignment: corrected, Q2 (transposed) and anchor-fixed mode") {
    // The whole prediction is the GT rotated by theta about the origin. Aligning the anchor undoes
    // it exactly; Q2 applies the ICP rotation transposed, i.e. rotates by theta once more.
    std::mt19937_64 rng(51);
    const Points3d p0 = blob(rng, 400, 1.0, 0.6, 0.3);
    const Points3d p1 =
        (blob(rng, 250, 0.4, 0.3, 0.2).rowwise() + Eigen::RowVector3d(1.5, 0.2, 0)).eval();
    const Eigen::Matrix3d Rt = axis_angle(Eigen::Vector3d(0.1, 0.2, 1.0), 4.0);
    const Eigen::Vector3d zero = Eigen::Vector3d::Zero();
    const std::vector<Eigen::Matrix3d> I2(2, Eigen::Matrix3d::Identity());
    const rpf::ObjectEvalInput in =
        make_object({p0, p1}, {apply(p0, Rt, zero), apply(p1, Rt, zero)}, I2, 0);
    const Points3d gt = stack({p0, p1});

    rpf::MetricsConfig cfg;
    const rpf::ObjectMetrics m = rpf::evaluate_object(in, cfg);
    CHECK(m.object_chamfer < 1e-18);
    CHECK(m.part_accuracy == 1.0);

    rpf::MetricsConfig q2;
    q2.quirks.transposed_alignment = true;
    const double twice = rpf::chamfer_distance(gt, apply(gt, Rt * Rt, zero));
    CHECK(twice > 1e-3);
    CHECK(rpf::evaluate_object(in, q2).object_chamfer == doctest::Approx(twice).epsilon(1e-6));

    rpf::MetricsConfig fixed;
    fixed.anchor_free = false;
    const double once = rpf::chamfer_distance(gt, apply(gt, Rt, zero));
    CHECK(rpf::evaluate_object(in, fixed).object_chamfer == doctest::Approx(once).epsilon(1e-12));
    // RE/TE never use the alignment: the non-anchor part keeps its 4-degree error.
    CHECK(m.rotation_error_deg == doctest::Approx(4.0).epsilon(1e-8));
}

TEST_CASE("anchor pre-alignment Q1: official ICP uses points [0, n_anchor), not the anchor") {
    // Anchor = part 1. The predicted anchor is rotated by theta; part 0 is exact. Ours aligns the
    // anchor (so part 0 ends up rotated by -theta); Q1 aligns part 0's first n_anchor points onto
    // themselves (identity), leaving the anchor rotated.
    std::mt19937_64 rng(53);
    const Points3d p0 = blob(rng, 450, 1.0, 0.6, 0.3);
    const Points3d p1 =
        (blob(rng, 300, 0.5, 0.4, 0.2).rowwise() + Eigen::RowVector3d(0, 1.5, 0)).eval();
    const Eigen::Matrix3d Rt = axis_angle(Eigen::Vector3d(1.0, 0.3, 0.2), 5.0);
    const Eigen::Vector3d zero = Eigen::Vector3d::Zero();
    const std::vector<Eigen::Matrix3d> I2(2, Eigen::Matrix3d::Identity());
    const rpf::ObjectEvalInput in = make_object({p0, p1}, {p0, apply(p1, Rt, zero)}, I2, 1);
    const Points3d gt = stack({p0, p1});

    rpf::MetricsConfig cfg;
    const double ours = rpf::chamfer_distance(gt, stack({apply(p0, Rt.transpose(), zero), p1}));
    CHECK(rpf::evaluate_object(in, cfg).object_chamfer == doctest::Approx(ours).epsilon(1e-6));
    rpf::MetricsConfig q1;
    q1.quirks.anchor_slice = true;
    const double official = rpf::chamfer_distance(gt, stack({p0, apply(p1, Rt, zero)}));
    CHECK(official != doctest::Approx(ours).epsilon(1e-3));
    CHECK(rpf::evaluate_object(in, q1).object_chamfer == doctest::Approx(official).epsilon(1e-9));
}

TEST_CASE("matching tie-break (T1): binary ties resolved by Chamfer unless official") {
    // Both parts fail (every CD >= 0.01), so the 0/1 cost is all ones and any matching is
    // optimal. Each predicted part lies near the other GT part: ours matches the swap, the pure
    // binary cost (scipy's tie rule) the identity. Part accuracy is 0 either way.
    std::mt19937_64 rng(61);
    const Points3d a = blob(rng, 200, 0.2, 0.2, 0.2);
    const Points3d b =
        (blob(rng, 200, 0.2, 0.2, 0.2).rowwise() + Eigen::RowVector3d(10, 0, 0)).eval();
    const Points3d a_pred = (a.rowwise() + Eigen::RowVector3d(9, 0, 0)).eval();   // near b
    const Points3d b_pred = (b.rowwise() + Eigen::RowVector3d(-9, 0, 0)).eval();  // near a
    const std::vector<Eigen::Matrix3d> I2(2, Eigen::Matrix3d::Identity());
    const rpf::ObjectEvalInput in = make_object({a, b}, {a_pred, b_pred}, I2, 0);
    rpf::MetricsConfig cfg;
    cfg.anchor_free = false;
    const rpf::ObjectMetrics m = rpf::evaluate_object(in, cfg);
    CHECK(m.part_accuracy == 0.0);
    CHECK(m.matched_part == std::vector<int>{1, 0});
    rpf::MetricsConfig t1 = cfg;
    t1.quirks.binary_tie_break = true;
    const rpf::ObjectMetrics mo = rpf::evaluate_object(in, t1);
    CHECK(mo.part_accuracy == 0.0);
    CHECK(mo.matched_part == std::vector<int>{0, 1});
    // `official` turns every quirk on at once.
    rpf::MetricsConfig all;
    all.official = true;
    const rpf::OfficialQuirks e = all.effective();
    CHECK((e.anchor_slice && e.transposed_alignment && e.divide_by_all_parts &&
           e.origin_translation && e.cond_of_gt_part && e.binary_tie_break));
}

TEST_CASE("rigidity metrics: RMSE, relative RMSE and overlap ratio of a scaled box") {
    // Each part is a box's 8 corners (+-1.5, +-1, +-0.5) * h, all at distance |c| = h sqrt(3.5)
    // from its centre. Predicted part 0 = GT part 0 scaled by (1 + eps) about its centre and then
    // moved rigidly: the Kabsch optimum is the rigid motion (H is symmetric positive definite),
    // leaving residual eps |c| at every corner. Part 1 is predicted exactly.
    Points3d box(8, 3);
    int k = 0;
    for (double x : {-1.5, 1.5})
        for (double y : {-1.0, 1.0})
            for (double z : {-0.5, 0.5}) box.row(k++) << x, y, z;
    const double h = 0.1, eps = 0.02, scale = 2.0;
    const Eigen::RowVector3d c0(-1, 0, 0), c1(1, 0, 0);
    const Points3d g0 = (box * h).rowwise() + c0, g1 = (box * h).rowwise() + c1;
    std::mt19937_64 rng(71);
    const Eigen::Matrix3d W = random_rotation(rng);
    const Points3d p0 =
        apply(((box * h * (1 + eps)).rowwise() + c0).eval(), W, Eigen::Vector3d(0.1, 0.2, 0.3));
    const std::vector<Eigen::Matrix3d> I2(2, Eigen::Matrix3d::Identity());
    rpf::MetricsConfig cfg;
    cfg.overlap_thresholds = {0.001, 0.005, 0.01};
    const rpf::ObjectMetrics m =
        rpf::evaluate_object(make_object({g0, g1}, {p0, g1}, I2, 1, scale), cfg);
    const double r0 = eps * h * std::sqrt(3.5) * scale;  // 0.00748 file units
    CHECK(m.part_rigidity_rmse[0] == doctest::Approx(r0).epsilon(1e-9));
    CHECK(m.part_rigidity_rmse[1] < 1e-12);
    CHECK(m.rigidity_rmse == doctest::Approx(r0 / 2).epsilon(1e-9));
    // D = 2 mean |x - centroid|; the centroid is the origin, every corner is at |c_p + h b|.
    double dist = 0;
    for (int i = 0; i < 8; ++i) dist += (c0 + h * box.row(i)).norm() + (c1 + h * box.row(i)).norm();
    const double D = 2.0 * dist / 16.0 * scale;
    CHECK(m.object_scale == doctest::Approx(D).epsilon(1e-12));
    CHECK(m.rigidity_relative_rmse == doctest::Approx(r0 / 2 / D).epsilon(1e-9));
    // Part 0 passes none of the thresholds below r0 and all above; part 1 passes all.
    CHECK(m.overlap_ratio[0] == doctest::Approx(0.5));
    CHECK(m.overlap_ratio[1] == doctest::Approx(0.5));
    CHECK(m.overlap_ratio[2] == doctest::Approx(1.0));
}

TEST_CASE("evaluate_batch on float host arrays equals evaluate_object; bad input is named") {
    std::mt19937_64 rng(81);
    const Points3d a = blob(rng, 120),
                   b = (blob(rng, 80).rowwise() + Eigen::RowVector3d(2, 0, 0)).eval();
    const Eigen::Matrix3d R5 = axis_angle(Eigen::Vector3d(0, 0, 1), 5.0);
    const std::vector<Eigen::Matrix3d> rots = {Eigen::Matrix3d::Identity(), random_rotation(rng)};
    const int N = 200, P = 64;
    rpf::ObjectEvalInput in =
        make_object({a, b}, {a, rotate_about(b, R5, b.colwise().mean().transpose())}, rots, 0, 1.5);
    // Round to float first so both paths see the same numbers.
    in.cond = in.cond.cast<float>().cast<double>();
    in.gt = in.gt.cast<float>().cast<double>();
    in.pred = in.pred.cast<float>().cast<double>();
    std::vector<float> cond(2 * N * 3), gt(2 * N * 3), pred(2 * N * 3);
    for (int o = 0; o < 2; ++o)
        for (int i = 0; i < N; ++i)
            for (int d = 0; d < 3; ++d) {
                cond[(o * N + i) * 3 + d] = float(in.cond(i, d));
                gt[(o * N + i) * 3 + d] = float(in.gt(i, d));
                pred[(o * N + i) * 3 + d] = float(in.pred(i, d));
            }
    std::vector<int32_t> ppp(2 * P, 0);
    std::vector<uint8_t> anchors(2 * P, 0);
    for (int o = 0; o < 2; ++o) ppp[o * P] = 120, ppp[o * P + 1] = 80, anchors[o * P] = 1;
    const std::vector<float> scales = {1.5f, 1.5f};
    rpf::MetricsConfig cfg;
    const auto all = rpf::evaluate_batch(cond.data(), gt.data(), pred.data(), 2, N, ppp.data(),
                                         anchors.data(), scales.data(), P, cfg);
    const rpf::ObjectMetrics one = rpf::evaluate_object(in, cfg);
    REQUIRE(all.size() == 2);
    for (const auto& m : all) {
        CHECK(m.rotation_error_deg == doctest::Approx(one.rotation_error_deg).epsilon(1e-9));
        CHECK(m.rotation_error_deg == doctest::Approx(5.0).epsilon(1e-5));
        CHECK(m.part_accuracy == one.part_accuracy);
        CHECK(m.object_chamfer == doctest::Approx(one.object_chamfer).epsilon(1e-9));
        CHECK(m.num_parts == 2);
    }
    ppp[P + 1] = 79;
    CHECK_THROWS_WITH_AS(rpf::evaluate_batch(cond.data(), gt.data(), pred.data(), 2, N, ppp.data(),
                                             anchors.data(), scales.data(), P, cfg),
                         doctest::Contains("object 1"), rpf::Error);
    in.pred(3, 1) = std::nan("");
    CHECK_THROWS_AS(rpf::evaluate_object(in, cfg), rpf::Error);
}

TEST_CASE("mean_metrics and best_of_n: each metric independently, in its own direction") {
    auto gen = [](double pa, double cd, double re, double te, double r5, double rmse, double orr) {
        rpf::ObjectMetrics m;
        m.part_accuracy = pa;
        m.object_chamfer = cd;
        m.rotation_error_deg = re;
        m.translation_error = te;
        m.rotation_recall = {r5};
        m.translation_recall = {1.0 - r5};
        m.rigidity_rmse = rmse;
        m.rigidity_relative_rmse = rmse / 10;
        m.overlap_ratio = {orr};
        m.object_scale = 10;
        return m;
    };
    const std::vector<rpf::ObjectMetrics> g = {gen(0.5, 0.02, 3.0, 0.2, 1, 0.05, 0.7),
                                               gen(1.0, 0.03, 9.0, 0.1, 0, 0.01, 0.6),
                                               gen(0.0, 0.01, 6.0, 0.3, 0, 0.09, 0.9)};
    const rpf::ObjectMetrics best = rpf::best_of_n(g);
    CHECK(best.part_accuracy == 1.0);
    CHECK(best.object_chamfer == 0.01);
    CHECK(best.rotation_error_deg == 3.0);
    CHECK(best.translation_error == 0.1);
    CHECK(best.rotation_recall[0] == 1.0);
    CHECK(best.translation_recall[0] == 1.0);
    CHECK(best.rigidity_rmse == 0.01);
    CHECK(best.overlap_ratio[0] == 0.9);
    const rpf::ObjectMetrics avg = rpf::mean_metrics(g);
    CHECK(avg.part_accuracy == doctest::Approx(0.5));
    CHECK(avg.rotation_error_deg == doctest::Approx(6.0));
    CHECK(avg.rotation_recall[0] == doctest::Approx(1.0 / 3.0));
    CHECK(avg.overlap_ratio[0] == doctest::Approx(2.2 / 3.0));
    CHECK_THROWS_AS(rpf::mean_metrics({}), rpf::Error);

    rpf::MetricsConfig cfg;
    cfg.rotation_recall_deg = {5};
    cfg.translation_recall = {0.01};
    cfg.overlap_thresholds = {0.002};
    const auto f = rpf::metric_fields(best, cfg);
    auto find = [&](const std::string& k) {
        for (const auto& [name, v] : f)
            if (name == k) return v;
        FAIL("missing field " << k);
        return 0.0;
    };
    CHECK(find("recall_5deg") == 1.0);
    CHECK(find("recall_te_0.01") == 1.0);
    CHECK(find("overlap_ratio_0.002") == 0.9);
    CHECK(find("part_accuracy") == 1.0);
}
