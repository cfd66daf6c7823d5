// The official sampling/transform pipeline against analytic expectations: area-proportional
// counts, points on the surface with face normals, even spacing, GT = input R^T + t, centring,
// scale, up-axis swap, anchor variants, the inverse maps back to the files, seeds; FLANN overlap
// labels against an O(N^2) double-precision reference.
#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <numeric>

#include "datasets/dataset.hpp"
#include "datasets/mesh_io.hpp"
#include "datasets/overlap.hpp"
#include "datasets/pipeline.hpp"
#include "tests/test_datasets_support.hpp"

using namespace rpf::data;
using namespace rpf::test_data;

namespace {

ObjectData two_boxes() {
    ObjectData o;
    o.key = "boxes";
    o.parts.push_back(box_mesh({0, 0, 0}, {1, 1, 1}, "a"));        // area 6
    o.parts.push_back(box_mesh({1, 0, 0}, {3, 1, 1}, "b"));        // area 10
    o.parts.push_back(box_mesh({0, 1, 0}, {0.5, 1.5, 0.5}, "c"));  // area 1.5
    return o;
}

double det3(const float* R) {
    return R[0] * (R[4] * R[8] - R[5] * R[7]) - R[1] * (R[3] * R[8] - R[5] * R[6]) +
           R[2] * (R[3] * R[7] - R[4] * R[6]);
}

std::vector<uint8_t> brute_overlap(const std::vector<float>& pts, const std::vector<int32_t>& ppp,
                                   double tau) {
    std::vector<int> part;
    for (size_t p = 0; p < ppp.size(); ++p) part.insert(part.end(), size_t(ppp[p]), int(p));
    const size_t N = part.size();
    std::vector<uint8_t> lab(N, 0);
    for (size_t i = 0; i < N; ++i)
        for (size_t j = 0; j < N && !lab[i]; ++j) {
            if (part[i] == part[j]) continue;
            double d2 = 0;
            for (int k = 0; k < 3; ++k) d2 += std::pow(double(pts[3 * i + k]) - pts[3 * j + k], 2);
            if (d2 <= tau * tau) lab[i] = 1;
        }
    return lab;
}

// Checks every contract invariant of a Sample; returns max |gt| for further checks.
void check_sample_contract(const Sample& s, const PipelineOptions& opt) {
    const int N = s.num_points, P = s.num_parts;
    REQUIRE(N == opt.num_points);
    REQUIRE(int(s.pointclouds.size()) == 3 * N);
    CHECK(std::accumulate(s.points_per_part.begin(), s.points_per_part.end(), 0) == N);
    CHECK(s.anchor_part ==
          int(std::max_element(s.points_per_part.begin(), s.points_per_part.end()) -
              s.points_per_part.begin()));
    double gc[3] = {0, 0, 0};
    double max_err = 0, max_nerr = 0;
    int off = 0;
    for (int p = 0; p < P; ++p) {
        const float* R = &s.rotations[9 * p];
        const float* t = &s.translations[3 * p];
        CHECK(det3(R) == doctest::Approx(1.0).epsilon(1e-5));
        const bool anchor = p == s.anchor_part;
        CHECK(bool(s.anchor_parts[p]) == anchor);
        if (anchor)
            for (int k = 0; k < 9; ++k) CHECK(R[k] == float(k % 4 == 0));
        double ic[3] = {0, 0, 0};
        for (int i = off; i < off + s.points_per_part[p]; ++i) {
            CHECK(bool(s.anchor_indices[i]) == anchor);
            for (int r = 0; r < 3; ++r) {
                double y = t[r], yn = 0;
                for (int k = 0; k < 3; ++k) {
                    y += double(R[3 * r + k]) * s.pointclouds[3 * i + k];
                    yn += double(R[3 * r + k]) * s.normals[3 * i + k];
                }
                max_err = std::max(max_err, std::fabs(y - s.pointclouds_gt[3 * i + r]));
                const double nlen = std::sqrt(double(s.normals[3 * i]) * s.normals[3 * i] +
                                              double(s.normals[3 * i + 1]) * s.normals[3 * i + 1] +
                                              double(s.normals[3 * i + 2]) * s.normals[3 * i + 2]);
                max_nerr = std::max(max_nerr,
                                    std::fabs(yn - s.normals_gt[3 * i + r]) / std::max(1.0, nlen));
                ic[r] += s.pointclouds[3 * i + r];
                gc[r] += s.pointclouds_gt[3 * i + r];
            }
        }
        if (opt.anchor_free || !anchor)
            for (int r = 0; r < 3; ++r) CHECK(std::fabs(ic[r] / s.points_per_part[p]) < 1e-5);
        if (!opt.anchor_free && anchor)
            for (int r = 0; r < 3; ++r) CHECK(t[r] == 0.f);
        off += s.points_per_part[p];
    }
    CHECK(max_err < 2e-6);
    CHECK(max_nerr < 2e-6);
    for (int r = 0; r < 3; ++r) CHECK(std::fabs(gc[r] / N) < 1e-6);
}

}  // namespace

TEST_CASE("mesh sampling: official counts, points on the faces, face normals") {
    ObjectData o = two_boxes();
    const double area[3] = {6, 10, 1.5}, total = 17.5;
    for (int N : {5000, 1001}) {
        PipelineOptions opt;
        opt.num_points = N;
        Rng rng(7);
        SampledPoints sp = sample_points(o, opt, rng);
        int expect[3], sum = 0;
        for (int i = 0; i < 3; ++i) {
            expect[i] = 20 + int(std::floor((N - 60) * area[i] / total));
            sum += expect[i];
        }
        expect[1] += N - sum;  // remainder to the largest part
        for (int i = 0; i < 3; ++i) CHECK(sp.points_per_part[i] == expect[i]);
        CHECK(sp.total_area == doctest::Approx(total));
        // each point lies on its box's surface and its normal is the outward face normal
        size_t o2 = 0;
        for (int p = 0; p < 3; ++p) {
            const auto& m = o.parts[p];
            float lo[3], hi[3];
            for (int k = 0; k < 3; ++k) {
                lo[k] = m.vertices[k];
                hi[k] = m.vertices[21 + k];
            }
            int bad = 0;
            for (int j = 0; j < sp.points_per_part[p]; ++j, ++o2) {
                const float* x = &sp.points[3 * o2];
                const float* n = &sp.normals[3 * o2];
                int on_face = -1;
                for (int k = 0; k < 3; ++k) {
                    if (x[k] < lo[k] - 1e-6 || x[k] > hi[k] + 1e-6) ++bad;
                    if (std::fabs(n[k]) > 0.999) on_face = k;
                }
                if (on_face < 0) {
                    ++bad;
                    continue;
                }
                const float target = n[on_face] > 0 ? hi[on_face] : lo[on_face];
                if (std::fabs(x[on_face] - target) > 1e-5) ++bad;
            }
            CHECK(bad == 0);
        }
    }
}

TEST_CASE("sample_surface_even spreads points more evenly than plain uniform sampling") {
    ObjectData o = two_boxes();
    auto mean_nn = [&](bool even) {
        PipelineOptions opt;
        opt.num_points = 1200;
        opt.even_sampling = even;
        Rng rng(3);
        SampledPoints sp = sample_points(o, opt, rng);
        const int n = sp.points_per_part[1];  // the big box
        const size_t off = size_t(sp.points_per_part[0]);
        double sum = 0, minimum = 1e9;
        for (int i = 0; i < n; ++i) {
            double best = 1e9;
            for (int j = 0; j < n; ++j) {
                if (i == j) continue;
                double d = 0;
                for (int k = 0; k < 3; ++k)
                    d += std::pow(sp.points[3 * (off + i) + k] - sp.points[3 * (off + j) + k], 2);
                best = std::min(best, d);
            }
            sum += std::sqrt(best);
            minimum = std::min(minimum, std::sqrt(best));
        }
        return sum / n;
    };
    const double even = mean_nn(true), uni = mean_nn(false);
    CHECK(even > 1.15 * uni);
}

TEST_CASE("transform pipeline: contract invariants in eval/train, anchor-free/fixed, y/z up") {
    ObjectData o = two_boxes();
    for (bool train : {false, true})
        for (bool anchor_free : {true, false})
            for (UpAxis up : {UpAxis::Y, UpAxis::Z}) {
                PipelineOptions opt;
                opt.num_points = 2000;
                opt.train = train;
                opt.anchor_free = anchor_free;
                CAPTURE(train);
                CAPTURE(anchor_free);
                Sample s = make_sample(o, opt, up, 42);
                check_sample_contract(s, opt);
                CHECK(s.anchor_part == 1);
                CHECK(s.up_swapped == (up == UpAxis::Z));
                CHECK(s.overlap_threshold == doctest::Approx(std::sqrt(2 * 17.5 / 2000 + 1e-4)));
                double m = 0;
                for (float v : s.pointclouds_gt) m = std::max(m, double(std::fabs(v)));
                if (!train) {
                    CHECK(m == doctest::Approx(1.0).epsilon(1e-6));
                    CHECK(s.random_scale == 1.f);
                    for (int k = 0; k < 9; ++k) CHECK(s.init_rotation[k] == double(k % 4 == 0));
                } else {
                    CHECK(s.random_scale >= 0.75f);
                    CHECK(s.random_scale <= 1.25f);
                }
                // NORM -> FILE recovers the sampled points exactly (same seed, same first draws)
                Rng rng(42);
                SampledPoints sp = sample_points(o, opt, rng);
                std::vector<float> back(s.pointclouds_gt.size());
                norm_to_file(s, s.pointclouds_gt.data(), size_t(s.num_points), back.data());
                // nearest neighbour within the same part (sorting is fragile for points on faces)
                double err = 0;
                for (int p = 0, off = 0; p < s.num_parts; off += s.points_per_part[p], ++p)
                    for (int i = off; i < off + s.points_per_part[p]; ++i) {
                        double best = 1e9;
                        for (int j = off; j < off + s.points_per_part[p]; ++j) {
                            double d = 0;
                            for (int k = 0; k < 3; ++k)
                                d = std::max(
                                    d, double(std::fabs(back[3 * i + k] - sp.points[3 * j + k])));
                            best = std::min(best, d);
                        }
                        err = std::max(err, best);
                    }
                CHECK(err < 1e-5);
                // INPUT -> FILE per part gives the same points
                std::vector<float> back2(back.size());
                for (int p = 0, off = 0; p < s.num_parts; off += s.points_per_part[p], ++p)
                    input_to_file(s, p, &s.pointclouds[3 * off], size_t(s.points_per_part[p]),
                                  &back2[3 * off]);
                double err2 = 0;
                for (size_t i = 0; i < back.size(); ++i)
                    err2 = std::max(err2, double(std::fabs(back[i] - back2[i])));
                CHECK(err2 < 1e-5);
            }
}

TEST_CASE("z-up data is swapped to [x, z, y] (a reflection) at eval") {
    ObjectData o = two_boxes();
    PipelineOptions opt;
    opt.num_points = 500;
    opt.shuffle = false;
    opt.rotate_parts = false;
    opt.center_parts = false;
    Sample s = make_sample(o, opt, UpAxis::Z, 5);
    Rng rng(5);
    SampledPoints sp = sample_points(o, opt, rng);
    for (int i = 0; i < 500; i += 37) {
        CHECK(s.pointclouds_gt[3 * i + 0] * s.scale + s.center[0] ==
              doctest::Approx(sp.points[3 * i + 0]).epsilon(1e-5));
        CHECK(s.pointclouds_gt[3 * i + 1] * s.scale + s.center[2] ==
              doctest::Approx(sp.points[3 * i + 2]).epsilon(1e-5));
        CHECK(s.pointclouds_gt[3 * i + 2] * s.scale + s.center[1] ==
              doctest::Approx(sp.points[3 * i + 1]).epsilon(1e-5));
        CHECK(s.normals_gt[3 * i + 1] == sp.normals[3 * i + 2]);
    }
}

TEST_CASE("poses map back to the files: exact GT gives identity, any pose matches point-wise") {
    ObjectData o = two_boxes();
    PipelineOptions opt;
    opt.num_points = 600;
    opt.train = true;
    Sample s = make_sample(o, opt, UpAxis::Z, 11);
    Rng rng(99);
    for (int p = 0; p < s.num_parts; ++p) {
        RigidPose gt;
        for (int k = 0; k < 9; ++k) gt.R[k] = s.rotations[9 * p + k];
        for (int k = 0; k < 3; ++k) gt.t[k] = s.translations[3 * p + k];
        RigidPose f = pose_in_file_frame(s, p, gt);
        for (int k = 0; k < 9; ++k)
            CHECK(f.R[k] == doctest::Approx(double(k % 4 == 0)).epsilon(1e-5));
        for (int k = 0; k < 3; ++k) CHECK(std::fabs(f.t[k]) < 1e-5);
        // an arbitrary predicted pose
        RigidPose pred;
        double R[9];
        rng.rotation(R);
        std::copy(R, R + 9, pred.R.begin());
        pred.t = {0.3, -0.2, 0.1};
        RigidPose fp = pose_in_file_frame(s, p, pred);
        int off = 0;
        for (int q = 0; q < p; ++q) off += s.points_per_part[q];
        const int n = s.points_per_part[p];
        std::vector<float> file_pts(3 * size_t(n)), moved(3 * size_t(n)), expect(3 * size_t(n));
        input_to_file(s, p, &s.pointclouds[3 * off], size_t(n), file_pts.data());
        for (int i = 0; i < n; ++i)
            for (int r = 0; r < 3; ++r) {
                double y = pred.t[r], z = fp.t[r];
                for (int k = 0; k < 3; ++k) {
                    y += pred.R[3 * r + k] * s.pointclouds[3 * (off + i) + k];
                    z += fp.R[3 * r + k] * file_pts[3 * i + k];
                }
                moved[3 * i + r] = float(y);
                expect[3 * i + r] = float(z);
            }
        std::vector<float> moved_file(moved.size());
        norm_to_file(s, moved.data(), size_t(n), moved_file.data());
        double err = 0;
        for (size_t i = 0; i < moved.size(); ++i)
            err = std::max(err, double(std::fabs(moved_file[i] - expect[i])));
        CHECK(err < 1e-4);
    }
}

TEST_CASE("seeds: same seed identical, other seed different") {
    ObjectData o = two_boxes();
    PipelineOptions opt;
    opt.num_points = 800;
    opt.train = true;
    Sample a = make_sample(o, opt, UpAxis::Y, 1), b = make_sample(o, opt, UpAxis::Y, 1),
           c = make_sample(o, opt, UpAxis::Y, 2);
    CHECK(a.pointclouds == b.pointclouds);
    CHECK(a.pointclouds_gt == b.pointclouds_gt);
    CHECK(a.rotations == b.rotations);
    CHECK(a.pointclouds != c.pointclouds);
    CHECK(a.rotations != c.rotations);
}

TEST_CASE("point-only parts: N // P with replacement, remainder to the first parts, file normals") {
    ObjectData o;
    o.key = "pts";
    Rng rng(1);
    for (int p = 0; p < 3; ++p) {
        PartMesh m;
        m.name = std::to_string(p);
        for (int i = 0; i < 50 + 10 * p; ++i) {
            m.vertices.insert(m.vertices.end(),
                              {float(p + rng.uniform()), float(rng.uniform()), float(i)});
            m.normals.insert(m.normals.end(), {0.f, float(p), float(i)});
        }
        o.parts.push_back(m);
    }
    PipelineOptions opt;
    Rng r2(3);
    SampledPoints sp = sample_points(o, opt, r2);
    CHECK(!sp.is_mesh);
    CHECK(sp.points_per_part == std::vector<int32_t>{1667, 1667, 1666});
    size_t off = 0;
    int bad = 0;
    for (int p = 0; p < 3; ++p)
        for (int j = 0; j < sp.points_per_part[p]; ++j, ++off) {
            const int v = int(sp.points[3 * off + 2]);  // z encodes the vertex index
            const auto& m = o.parts[p];
            if (v < 0 || size_t(v) >= m.num_vertices() || m.vertices[3 * v] != sp.points[3 * off] ||
                sp.normals[3 * off + 1] != float(p) || sp.normals[3 * off + 2] != float(v))
                ++bad;
        }
    CHECK(bad == 0);
    Sample s = make_sample(o, opt, UpAxis::Y, 3);
    CHECK(s.anchor_part == 0);
    CHECK(s.overlap_threshold == 0.05f);
    check_sample_contract(s, opt);
}

TEST_CASE("demo objects (meshes and point clouds) through the whole pipeline, train and eval") {
    auto all = open_data_root(demo_root(), {}, {"val", OnBad::Fail});
    for (auto& d : all)
        for (size_t i = 0; i < d->size(); ++i) {
            ObjectData obj = d->load(i);
            for (bool train : {false, true}) {
                PipelineOptions opt;
                opt.train = train;
                CAPTURE(obj.key);
                Sample s = make_sample(obj, opt, d->up_axis(), 1234 + i);
                check_sample_contract(s, opt);
                for (float v : s.normals_gt) CHECK(std::isfinite(v));
                // normals are unit length (face normals / file normals)
                double worst = 0;
                for (int j = 0; j < s.num_points; ++j) {
                    const float* n = &s.normals_gt[3 * j];
                    worst = std::max(
                        worst,
                        std::fabs(std::sqrt(double(n[0]) * n[0] + n[1] * n[1] + n[2] * n[2]) - 1));
                }
                CHECK(worst < 1e-3);
            }
        }
}

TEST_CASE("overlap labels: FLANN radius search equals the O(N^2) reference") {
    SUBCASE("demo object, official and normalized tau") {
        auto d = open_data_root(demo_root(), {"partnet"}, {"val"})[0];
        ObjectData obj = d->load(0);
        for (OverlapTau mode : {OverlapTau::Official, OverlapTau::Normalized}) {
            PipelineOptions opt;
            opt.num_points = 1500;
            opt.compute_overlap = true;
            opt.overlap_tau = mode;
            Sample s = make_sample(obj, opt, UpAxis::Y, 8);
            const double tau =
                mode == OverlapTau::Official ? s.overlap_threshold : s.overlap_threshold / s.scale;
            auto ref = brute_overlap(s.pointclouds_gt, s.points_per_part, tau);
            REQUIRE(s.overlap.size() == ref.size());
            size_t diff = 0, pos = 0;
            for (size_t i = 0; i < ref.size(); ++i) {
                diff += s.overlap[i] != ref[i];
                pos += ref[i];
            }
            CHECK(diff == 0);
            CHECK(pos > 0);
            CHECK(pos < ref.size());
        }
    }
    SUBCASE("a dense own part and tau from tiny to larger than the parts") {
        Rng rng(5);
        std::vector<float> pts;
        for (int i = 0; i < 400; ++i)
            for (int k = 0; k < 3; ++k) pts.push_back(float(rng.uniform(-0.01, 0.01)));
        for (int i = 0; i < 30; ++i) {
            pts.push_back(float(0.3 + 0.02 * i));
            pts.push_back(0.f);
            pts.push_back(0.f);
        }
        const std::vector<int32_t> ppp = {400, 30};
        for (double tau : {0.05, 0.31, 0.5}) {
            auto got = overlap_labels(pts.data(), ppp, float(tau));
            auto ref = brute_overlap(pts, ppp, tau);
            CHECK(got == ref);
        }
    }
}

TEST_CASE("assemble input: part files of any type/placement/units, centred only, poses map back") {
    TempDir t;
    // three parts in millimetres, scattered and rotated as a user might give them
    PartMesh a = box_mesh({0, 0, 0}, {100, 50, 20}), b = box_mesh({300, 0, 0}, {340, 40, 40});
    write_ply(t / "a.ply", a);
    std::string obj;
    for (size_t i = 0; i < b.num_vertices(); ++i)
        obj += "v " + std::to_string(b.vertices[3 * i]) + " " +
               std::to_string(b.vertices[3 * i + 1]) + " " + std::to_string(b.vertices[3 * i + 2]) +
               "\n";
    for (size_t f = 0; f < b.num_faces(); ++f)
        obj += "f " + std::to_string(b.faces[3 * f] + 1) + " " +
               std::to_string(b.faces[3 * f + 1] + 1) + " " +
               std::to_string(b.faces[3 * f + 2] + 1) + "\n";
    write_bytes(t / "b.obj", obj);
    write_bytes(
        t / "c.stl",
        "solid c\nfacet normal 0 0 1\nouter loop\nvertex -50 -50 5\nvertex -10 -50 5\n"
        "vertex -50 -10 5\nendloop\nendfacet\nfacet normal 0 0 -1\nouter loop\n"
        "vertex -50 -50 5\nvertex -50 -10 5\nvertex -10 -50 5\nendloop\nendfacet\nendsolid c\n");
    ObjectData o = load_part_files({t / "a.ply", t / "b.obj", t / "c.stl"});
    REQUIRE(o.parts.size() == 3);
    ObjectData from_folder = load_part_files({t.path});  // the folder, sorted
    REQUIRE(from_folder.parts.size() == 3);
    CHECK(from_folder.parts[1].name == "b.obj");
    CHECK(from_folder.parts[1].vertices == o.parts[1].vertices);
    const PipelineOptions opt = PipelineOptions::for_assembly(900);
    Sample s = make_sample(o, opt, UpAxis::Z, 17);
    CHECK(!s.up_swapped);
    check_sample_contract(s, opt);
    for (int p = 0; p < 3; ++p) {
        for (int k = 0; k < 9; ++k)
            CHECK(s.rotations[9 * p + k] == float(k % 4 == 0));  // not rotated
        RigidPose gt;
        for (int k = 0; k < 3; ++k) gt.t[k] = s.translations[3 * p + k];
        RigidPose f = pose_in_file_frame(s, p, gt);  // predicting the given placement = identity
        for (int k = 0; k < 3; ++k) CHECK(std::fabs(f.t[k]) < 1e-3);  // mm
    }
    // input points map back to the parts' own file coordinates
    std::vector<float> back(3 * size_t(s.points_per_part[0]));
    input_to_file(s, 0, s.pointclouds.data(), size_t(s.points_per_part[0]), back.data());
    for (size_t i = 0; i < back.size(); i += 3) {
        CHECK(back[i] >= -1e-3f);
        CHECK(back[i] <= 100.001f);
        CHECK(back[i + 2] <= 20.001f);
    }
    // bad inputs name the file
    PartMesh nan = a;
    nan.vertices[5] = NAN;
    write_ply(t / "nan.ply", nan);
    CHECK_THROWS_WITH_AS(load_part_files({t / "a.ply", t / "nan.ply"}),
                         doctest::Contains("nan.ply"), DataError);
    CHECK_THROWS_WITH_AS(load_part_files({t / "a.ply"}), doctest::Contains("at least 2"),
                         DataError);
    CHECK_THROWS_WITH_AS(load_part_files({t / "a.ply", t / "nope.obj"}),
                         doctest::Contains("nope.obj"), DataError);
}
