// Registration helpers (model/infer/registration.hpp): the overlap score against a brute-force
// count, and point-to-plane ICP recovering the ground truth of a generated depth-scan pair
// (noise, outliers) from a start that is off by rotations and translations of several degrees
// and per cent of the object. And the task a model file says it was trained for, as `rpf
// register` (register_pair) treats it.
#include <doctest/doctest.h>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>

#include "datasets/pairs.hpp"
#include "host/error.hpp"
#include "model/flow/config.hpp"
#include "model/infer/pipeline.hpp"
#include "model/infer/registration.hpp"
#include "model/io/bundle.hpp"
#include "tests/model_support.hpp"
#include "tests/ref_support.hpp"

using namespace rpf;

namespace {

// A bumpy closed blob with no symmetry: a subdivided octahedron pushed out radially.
data::PartMesh blob() {
    data::PartMesh m;
    const int n = 40;
    for (int i = 0; i <= n; ++i)
        for (int j = 0; j < 2 * n; ++j) {
            const double th = M_PI * i / n, ph = M_PI * j / n;
            const double r = 1 + 0.25 * std::sin(3 * th) * std::cos(2 * ph + 0.4) +
                             0.15 * std::cos(5 * ph) * std::sin(th) + 0.2 * std::sin(th + ph);
            m.vertices.insert(m.vertices.end(), {float(1.4 * r * std::sin(th) * std::cos(ph)),
                                                 float(r * std::sin(th) * std::sin(ph)),
                                                 float(0.8 * r * std::cos(th))});
        }
    auto id = [&](int i, int j) { return i * 2 * n + (j % (2 * n)); };
    for (int i = 0; i < n; ++i)
        for (int j = 0; j < 2 * n; ++j)
            m.faces.insert(m.faces.end(), {id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j),
                                           id(i + 1, j + 1), id(i, j + 1)});
    return data::normalize_to_unit_diagonal(m);
}

data::RigidPose gt_of(const data::ScanPair& p) {
    data::RigidPose g;
    g.R = p.R;
    g.t = p.t;
    return g;
}

// pose o perturbation: rotate by `deg` about a fixed axis around the source centroid, shift by dt
data::RigidPose perturbed(const data::RigidPose& g, const std::vector<float>& src, double deg,
                          double dt) {
    Eigen::Matrix3d R;
    for (int i = 0; i < 9; ++i) R(i / 3, i % 3) = g.R[size_t(i)];
    Eigen::Vector3d t(g.t[0], g.t[1], g.t[2]), c = Eigen::Vector3d::Zero();
    for (size_t i = 0; i < src.size(); i += 3) c += Eigen::Vector3d(src[i], src[i + 1], src[i + 2]);
    c /= double(src.size() / 3);
    const Eigen::Matrix3d D =
        Eigen::AngleAxisd(deg * M_PI / 180, Eigen::Vector3d(0.3, -0.8, 0.5).normalized())
            .toRotationMatrix();
    const Eigen::Vector3d ct = R * c + t;  // the centroid's true place
    const Eigen::Matrix3d R2 = D * R;
    const Eigen::Vector3d t2 = ct - R2 * c + dt * Eigen::Vector3d(0.6, 0.0, -0.8);
    data::RigidPose p;
    for (int i = 0; i < 9; ++i) p.R[size_t(i)] = R2(i / 3, i % 3);
    for (int i = 0; i < 3; ++i) p.t[size_t(i)] = t2[i];
    return p;
}

double rot_err_deg(const data::RigidPose& a, const data::RigidPose& b) {
    Eigen::Matrix3d A, B;
    for (int i = 0; i < 9; ++i) {
        A(i / 3, i % 3) = a.R[size_t(i)];
        B(i / 3, i % 3) = b.R[size_t(i)];
    }
    return std::acos(std::clamp(((A * B.transpose()).trace() - 1) / 2, -1.0, 1.0)) * 180 / M_PI;
}

double centroid_err(const data::RigidPose& a, const data::RigidPose& b,
                    const std::vector<float>& src) {
    Eigen::Vector3d c = Eigen::Vector3d::Zero();
    for (size_t i = 0; i < src.size(); i += 3) c += Eigen::Vector3d(src[i], src[i + 1], src[i + 2]);
    c /= double(src.size() / 3);
    Eigen::Vector3d pa = Eigen::Vector3d(a.t[0], a.t[1], a.t[2]),
                    pb = Eigen::Vector3d(b.t[0], b.t[1], b.t[2]);
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) {
            pa[i] += a.R[size_t(3 * i + j)] * c[j];
            pb[i] += b.R[size_t(3 * i + j)] * c[j];
        }
    return (pa - pb).norm();
}

}  // namespace

TEST_CASE("registration: overlap score counts the source points near the target") {
    data::Rng rng(3);
    std::vector<float> src, tgt;
    for (int i = 0; i < 300; ++i)
        for (int d = 0; d < 3; ++d) src.push_back(float(rng.uniform(-1, 1)));
    for (int i = 0; i < 200; ++i)
        for (int d = 0; d < 3; ++d) tgt.push_back(float(rng.uniform(-1, 1)));
    data::RigidPose pose;
    pose.t = {0.1, 0.0, -0.2};
    for (double tau : {0.05, 0.2}) {
        size_t n = 0;
        for (size_t i = 0; i < 300; ++i) {
            bool near = false;
            for (size_t j = 0; j < 200 && !near; ++j) {
                const double dx = src[3 * i] + pose.t[0] - tgt[3 * j],
                             dy = src[3 * i + 1] + pose.t[1] - tgt[3 * j + 1],
                             dz = src[3 * i + 2] + pose.t[2] - tgt[3 * j + 2];
                near = dx * dx + dy * dy + dz * dz <= tau * tau;
            }
            n += near;
        }
        CHECK(overlap_score(src, tgt, pose, tau) == doctest::Approx(double(n) / 300));
    }
    CHECK_THROWS_AS(overlap_score({}, tgt, pose, 0.1), Error);
    CHECK_THROWS_AS(overlap_score(src, tgt, pose, 0), Error);
}

TEST_CASE("registration: point-to-plane ICP recovers the ground truth of a noisy scan pair") {
    const data::PartMesh m = blob();
    data::ScanOptions o;
    o.points = 2048;
    o.overlap = {0.7, 0.7};
    o.visibility_samples = 4000;
    data::Rng rng(5);
    const data::ScanPair pr = data::make_scan_pair(m, o, rng);
    const auto& src = pr.source.camera_frame.vertices;
    const auto& tgt = pr.target.camera_frame.vertices;
    const data::RigidPose gt = gt_of(pr);
    const double at_gt = overlap_score(src, tgt, gt, default_overlap_tau(tgt));
    // it ranks a wrong hypothesis below the truth (it is a coarse score: within a few degrees of
    // the truth the scan points still lie near some target point)
    CHECK(at_gt >
          overlap_score(src, tgt, perturbed(gt, src, 40.0, 0.1), default_overlap_tau(tgt)) + 0.15);
    for (auto [deg, dt] : {std::pair{5.0, 0.02}, std::pair{12.0, 0.05}}) {
        const data::RigidPose start = perturbed(gt, src, deg, dt);
        CHECK(rot_err_deg(start, gt) == doctest::Approx(deg).epsilon(1e-6));
        const RefineResult r = refine_icp(src, tgt, pr.target.camera_frame.normals, start);
        CHECK(rot_err_deg(r.pose, gt) < 1.0);
        CHECK(centroid_err(r.pose, gt, src) < 0.005);  // half a per cent of the diagonal
        CHECK(r.fitness > 0.3);
        // the score of the refined pose is near its value at the truth
        CHECK(overlap_score(src, tgt, r.pose, default_overlap_tau(tgt)) ==
              doctest::Approx(at_gt).epsilon(0.1));
    }
    // normals estimated when not given: the same answer to within a fraction of a degree
    const RefineResult r2 = refine_icp(src, tgt, {}, perturbed(gt, src, 5.0, 0.02));
    CHECK(rot_err_deg(r2.pose, gt) < 1.0);
    CHECK_THROWS_AS(refine_icp(src, tgt, {1, 2, 3}, gt), Error);
}

TEST_CASE("rpf register: a model trained for assembly is refused, an unknown task warns") {
    test::TempDir tmp("rpf-task");
    Device& dev = test::device();
    const data::PartMesh target = blob();
    data::PartMesh source = blob();
    for (size_t i = 0; i < source.vertices.size(); i += 3) source.vertices[i] += 0.3f;
    AssembleOptions o;
    o.steps = 2;
    o.num_points = 64;
    auto model_with_task = [&](const std::string& task) {
        auto m = create_model(dev, flow_preset("tiny"), 16, /*anchor_free=*/true, 4);
        m->task = task;
        const std::string path =
            tmp.path + "/model-" + (task.empty() ? "none" : task) + ".safetensors";
        save_model(path, *m, nullptr, "{}");
        return load_inference_model(dev, path);
    };
    InferenceModel assembly = model_with_task("assembly");
    CHECK(assembly.task == "assembly");
    CHECK_THROWS_WITH_AS(
        register_pair(assembly, source, target, o),
        doctest::Contains("model-assembly.safetensors was trained for multi-part assembly"), Error);
    InferenceModel registration = model_with_task("registration");
    CHECK(registration.task == "registration");
    AssemblyResult r = register_pair(registration, source, target, o);
    CHECK(r.hypotheses.size() == 1);
    CHECK(r.warnings.empty());
    InferenceModel untold = model_with_task("");  // older files and official checkpoints
    CHECK(untold.task.empty());
    CHECK(register_pair(untold, source, target, o).warnings.empty());
    InferenceModel odd = model_with_task("segmentation");
    AssemblyResult w = register_pair(odd, source, target, o);
    REQUIRE(!w.warnings.empty());
    CHECK(w.warnings.back().find("unknown task 'segmentation'") != std::string::npos);
}
