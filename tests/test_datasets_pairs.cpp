// Depth-scan registration pairs (datasets/pairs.hpp) against analytic expectations: exact
// point-mesh distance against brute force, the visible share of a cube (1/6 face-on, 1/2 along
// a diagonal) and of a sphere ((1 - r/D) / 2), the overlap of two sphere views against the
// spherical-cap geometry, depth noise and outlier shares measured on generated scans, PCA
// normals, the ground-truth pose between the camera frames, the split by mesh, seeds, and the
// range checks of every option.
#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <map>

#include "datasets/mesh_io.hpp"
#include "datasets/normals.hpp"
#include "datasets/pairs.hpp"
#include "tests/test_datasets_support.hpp"

using namespace rpf::data;
namespace td = rpf::test_data;

namespace {

// Icosphere of radius r (subdivided `level` times), outward triangles.
PartMesh icosphere(double r, int level) {
    const double t = (1 + std::sqrt(5.0)) / 2;
    std::vector<std::array<double, 3>> v = {{-1, t, 0}, {1, t, 0}, {-1, -t, 0}, {1, -t, 0},
                                            {0, -1, t}, {0, 1, t}, {0, -1, -t}, {0, 1, -t},
                                            {t, 0, -1}, {t, 0, 1}, {-t, 0, -1}, {-t, 0, 1}};
    std::vector<std::array<int, 3>> f = {
        {0, 11, 5},  {0, 5, 1},  {0, 1, 7},  {0, 7, 10}, {0, 10, 11}, {1, 5, 9}, {5, 11, 4},
        {11, 10, 2}, {10, 7, 6}, {7, 1, 8},  {3, 9, 4},  {3, 4, 2},   {3, 2, 6}, {3, 6, 8},
        {3, 8, 9},   {4, 9, 5},  {2, 4, 11}, {6, 2, 10}, {8, 6, 7},   {9, 8, 1}};
    auto unit = [](std::array<double, 3> a) {
        const double n = std::sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]);
        return std::array<double, 3>{a[0] / n, a[1] / n, a[2] / n};
    };
    for (auto& p : v) p = unit(p);
    for (int l = 0; l < level; ++l) {
        std::map<std::pair<int, int>, int> mid;
        auto m = [&](int a, int b) {
            auto key = std::minmax(a, b);
            auto it = mid.find(key);
            if (it != mid.end()) return it->second;
            v.push_back(unit({v[size_t(a)][0] + v[size_t(b)][0], v[size_t(a)][1] + v[size_t(b)][1],
                              v[size_t(a)][2] + v[size_t(b)][2]}));
            return mid[key] = int(v.size()) - 1;
        };
        std::vector<std::array<int, 3>> g;
        for (auto [a, b, c] : f) {
            const int ab = m(a, b), bc = m(b, c), ca = m(c, a);
            g.insert(g.end(), {{a, ab, ca}, {b, bc, ab}, {c, ca, bc}, {ab, bc, ca}});
        }
        f = g;
    }
    PartMesh out;
    for (auto& p : v)
        for (double x : p) out.vertices.push_back(float(r * x));
    for (auto& tri : f)
        for (int i : tri) out.faces.push_back(i);
    return out;
}

// Share of points of the exact sphere of radius r that both cameras (centres ca, cb) see:
// a point p is visible from c iff (c - p).p > 0, i.e. p.c > r^2. Fine deterministic grid in
// (z, phi), which is area-uniform on a sphere.
double sphere_overlap(double r, const std::array<double, 3>& ca, const std::array<double, 3>& cb) {
    const int nz = 600, nphi = 1200;
    double na = 0, nb = 0, both = 0;
    for (int i = 0; i < nz; ++i)
        for (int j = 0; j < nphi; ++j) {
            const double z = -1 + (i + 0.5) * 2.0 / nz, phi = (j + 0.5) * 2 * M_PI / nphi,
                         s = std::sqrt(1 - z * z);
            const double p[3] = {r * s * std::cos(phi), r * s * std::sin(phi), r * z};
            const bool a = p[0] * ca[0] + p[1] * ca[1] + p[2] * ca[2] > r * r;
            const bool b = p[0] * cb[0] + p[1] * cb[1] + p[2] * cb[2] > r * r;
            na += a;
            nb += b;
            both += a && b;
        }
    return both / std::min(na, nb);
}

double coverage_from(const PartMesh& m, double radius, const double eye[3], int samples,
                     uint64_t seed) {
    const double origin[3] = {0, 0, 0};
    const Camera cam = Camera::look_at(eye, origin, 0.3, radius, 256);
    Rng rng(seed);
    const SurfaceSamples s = sample_surface(m, samples, rng);
    const auto vis = visible_samples(m, cam, render_depth(m, cam), s);
    double n = 0;
    for (auto b : vis) n += b;
    return n / double(vis.size());
}

ScanOptions quiet_options() {
    ScanOptions o;
    o.points = 1024;
    o.visibility_samples = 4000;
    return o;
}

}  // namespace

TEST_CASE("pairs: point-triangle and point-mesh distances are exact") {
    Rng rng(5);
    // a triangle, many query points: against the minimum over a fine barycentric grid
    const double a[3] = {0, 0, 0}, b[3] = {1, 0.2, 0}, c[3] = {0.3, 0.9, 0.4};
    for (int k = 0; k < 50; ++k) {
        const double p[3] = {rng.uniform(-1, 2), rng.uniform(-1, 2), rng.uniform(-1, 1)};
        double best = 1e9;
        const int n = 300;
        for (int i = 0; i <= n; ++i)
            for (int j = 0; i + j <= n; ++j) {
                const double u = double(i) / n, v = double(j) / n;
                double q[3];
                for (int d = 0; d < 3; ++d) q[d] = a[d] + u * (b[d] - a[d]) + v * (c[d] - a[d]);
                best = std::min(
                    best, std::sqrt((p[0] - q[0]) * (p[0] - q[0]) + (p[1] - q[1]) * (p[1] - q[1]) +
                                    (p[2] - q[2]) * (p[2] - q[2])));
            }
        const double d = point_triangle_distance(p, a, b, c);
        CHECK(d <= best + 1e-12);
        CHECK(d >= best - 4e-3);  // the grid's spacing bounds its error
    }
    // a mesh: the k-d tree answer equals the minimum over all faces
    PartMesh m = icosphere(0.5, 2);
    for (size_t i = 0; i < m.vertices.size(); i += 3)
        m.vertices[i] *= 1.7f;  // an ellipsoid, uneven faces
    const MeshDistance dist(m);
    for (int k = 0; k < 200; ++k) {
        const double p[3] = {rng.uniform(-1.2, 1.2), rng.uniform(-0.8, 0.8),
                             rng.uniform(-0.8, 0.8)};
        double brute = 1e9;
        for (size_t f = 0; f < m.num_faces(); ++f) {
            double v[3][3];
            for (int j = 0; j < 3; ++j)
                for (int d = 0; d < 3; ++d)
                    v[j][d] = m.vertices[3 * size_t(m.faces[3 * f + size_t(j)]) + size_t(d)];
            brute = std::min(brute, point_triangle_distance(p, v[0], v[1], v[2]));
        }
        CHECK(dist(p) == doctest::Approx(brute).epsilon(1e-12));
    }
}

TEST_CASE("pairs: visible share of a cube and of a sphere equals the analytic value") {
    const PartMesh cube = td::box_mesh({-0.5, -0.5, -0.5}, {0.5, 0.5, 0.5});
    const double face_on[3] = {0, 0, 3}, diagonal[3] = {2, 2, 2};
    CHECK(coverage_from(cube, 0.87, face_on, 40000, 1) == doctest::Approx(1.0 / 6).epsilon(0.04));
    CHECK(coverage_from(cube, 0.87, diagonal, 40000, 2) == doctest::Approx(0.5).epsilon(0.02));
    const PartMesh sphere = icosphere(0.5, 4);
    for (double D : {1.0, 1.5, 3.0}) {
        const double eye[3] = {0.6 * D, -0.8 * D, 0};
        CHECK(coverage_from(sphere, 0.5, eye, 40000, 3) ==
              doctest::Approx((1 - 0.5 / D) / 2).epsilon(0.03));
    }
}

TEST_CASE("pairs: overlap of two sphere views follows the spherical caps") {
    const PartMesh sphere = icosphere(0.5, 4);
    Rng rng(8);
    const SurfaceSamples s = sample_surface(sphere, 40000, rng);
    const double origin[3] = {0, 0, 0};
    const std::array<double, 3> ca = {0, 0, 1.5};
    const Camera cam_a = Camera::look_at(ca.data(), origin, 0, 0.5, 256);
    const auto va = visible_samples(sphere, cam_a, render_depth(sphere, cam_a), s);
    for (double angle : {0.3, 0.9, 1.6, 2.4}) {
        const std::array<double, 3> cb = {2.0 * std::sin(angle), 0, 2.0 * std::cos(angle)};
        const Camera cam_b = Camera::look_at(cb.data(), origin, 1.0, 0.5, 256);
        const auto vb = visible_samples(sphere, cam_b, render_depth(sphere, cam_b), s);
        CHECK(view_overlap(va, vb) == doctest::Approx(sphere_overlap(0.5, ca, cb)).epsilon(0.02));
    }
}

TEST_CASE(
    "pairs: a generated pair meets its overlap and coverage, and its ground truth maps source onto "
    "target") {
    const PartMesh sphere = normalize_to_unit_diagonal(icosphere(1.0, 4));
    ScanOptions o = quiet_options();
    o.overlap = {0.55, 0.55};
    Rng rng(11);
    const ScanPair pr = make_scan_pair(sphere, o, rng);
    CHECK(pr.overlap_target == doctest::Approx(0.55));
    CHECK(std::abs(pr.overlap - 0.55) <= o.overlap_tolerance);
    // independent check: the exact cap geometry of the two cameras
    const double r = 1.0 / (2 * std::sqrt(3.0));  // unit diagonal
    CHECK(sphere_overlap(r, pr.target.camera.c, pr.source.camera.c) ==
          doctest::Approx(0.55).epsilon(0.08));
    for (const Scan* sc : {&pr.target, &pr.source}) {
        CHECK(sc->coverage >= o.coverage.lo);
        CHECK(sc->coverage <= o.coverage.hi);
        const double D =
            std::sqrt(sc->camera.c[0] * sc->camera.c[0] + sc->camera.c[1] * sc->camera.c[1] +
                      sc->camera.c[2] * sc->camera.c[2]);
        CHECK(D >= o.distance.lo);
        CHECK(D <= o.distance.hi);
        CHECK(sc->coverage == doctest::Approx((1 - r / D) / 2).epsilon(0.05));
        REQUIRE(sc->camera_frame.num_vertices() == size_t(o.points));
        REQUIRE(sc->object_frame.normals.size() == sc->object_frame.vertices.size());
    }
    // camera frame -> object frame, and the ground truth source camera -> target camera
    double worst_obj = 0, worst_gt = 0;
    for (size_t i = 0; i < pr.source.camera_frame.num_vertices(); ++i) {
        const double y[3] = {pr.source.camera_frame.vertices[3 * i],
                             pr.source.camera_frame.vertices[3 * i + 1],
                             pr.source.camera_frame.vertices[3 * i + 2]};
        double x[3], want[3];
        pr.source.camera.to_object(y, x);
        pr.target.camera.to_camera(x, want);
        for (int d = 0; d < 3; ++d) {
            worst_obj = std::max(
                worst_obj, std::abs(x[d] - pr.source.object_frame.vertices[3 * i + size_t(d)]));
            const double got = y[0] * pr.R[3 * size_t(d)] + y[1] * pr.R[3 * size_t(d) + 1] +
                               y[2] * pr.R[3 * size_t(d) + 2] + pr.t[size_t(d)];
            worst_gt = std::max(worst_gt, std::abs(got - want[d]));
        }
    }
    CHECK(worst_obj < 1e-5);
    CHECK(worst_gt < 1e-5);
    // R is a rotation
    double det = pr.R[0] * (pr.R[4] * pr.R[8] - pr.R[5] * pr.R[7]) -
                 pr.R[1] * (pr.R[3] * pr.R[8] - pr.R[5] * pr.R[6]) +
                 pr.R[2] * (pr.R[3] * pr.R[7] - pr.R[4] * pr.R[6]);
    CHECK(det == doctest::Approx(1.0).epsilon(1e-9));
    const ObjectData obj = pr.object();
    REQUIRE(obj.parts.size() == 2);
    CHECK(obj.parts[0].name == "part_000");
    CHECK(!obj.is_mesh());
    validate_object(obj);
}

TEST_CASE("pairs: depth noise and outlier shares measured on scans equal the requested ones") {
    // a cube seen face-on: every inlier lies on the front face plane z = s/2 up to its noise,
    // which runs along its camera ray, so its distance to that plane is |e| cos(theta)
    const double s = 1.0 / std::sqrt(3.0);
    const PartMesh cube = td::box_mesh({-s / 2, -s / 2, -s / 2}, {s / 2, s / 2, s / 2});
    const MeshDistance dist(cube);
    ScanOptions o = quiet_options();
    o.points = 8000;
    o.noise = 0.01;
    o.image = 512;
    const double eye[3] = {0, 0, 1.5}, origin[3] = {0, 0, 0};
    const Camera cam = Camera::look_at(eye, origin, 0.4, 0.5, o.image);
    Rng rng(21);
    for (double share : {0.0, 0.25}) {
        const Scan sc = make_scan(cube, dist, cam, o, share, rng);
        const auto& v = sc.object_frame.vertices;
        const size_t n = sc.object_frame.num_vertices();
        REQUIRE(n == size_t(o.points));
        double sum_d = 0, sum_d2 = 0, sum_expect = 0, far = 0, far_expect = 0, mesh_d2 = 0;
        size_t n_in = 0, n_out = 0;
        for (size_t i = 0; i < n; ++i) {
            const double p[3] = {v[3 * i], v[3 * i + 1], v[3 * i + 2]};
            const double md = dist(p);
            far += md > 0.02;
            if (sc.outlier[i]) {
                ++n_out;
                CHECK(md > o.outlier_distance);
                far_expect += 1;
                continue;
            }
            ++n_in;
            const double ray[3] = {p[0] - eye[0], p[1] - eye[1], p[2] - eye[2]};
            const double cos_t =
                std::abs(ray[2]) / std::sqrt(ray[0] * ray[0] + ray[1] * ray[1] + ray[2] * ray[2]);
            const double d = p[2] - s / 2;
            sum_d += d;
            sum_d2 += d * d;
            mesh_d2 += md * md;
            const double sd = o.noise * cos_t;
            sum_expect += sd * sd;
            far_expect += std::erfc(0.02 / (sd * std::sqrt(2.0)));  // P(|N(0, sd^2)| > 0.02)
        }
        CHECK(n_out == size_t(std::lround(share * o.points)));
        CHECK(sc.outlier_share == doctest::Approx(double(n_out) / double(n)));
        const double var_ratio = sum_d2 / sum_expect;
        CHECK(var_ratio == doctest::Approx(1.0).epsilon(0.06));  // 3.4 sigma of the estimate
        CHECK(std::abs(sum_d / double(n_in)) < 4 * o.noise / std::sqrt(double(n_in)));  // unbiased
        CHECK(mesh_d2 / sum_expect ==
              doctest::Approx(1.0).epsilon(0.07));  // the exact distance agrees
        const double pf = far_expect / double(n);
        CHECK(std::abs(far / double(n) - pf) <= 4 * std::sqrt(pf * (1 - pf) / double(n)) + 0.002);
    }
}

TEST_CASE("pairs: grid neighbour search equals brute force") {
    Rng rng(9);
    for (int trial = 0; trial < 3; ++trial) {
        std::vector<float> xyz;
        const int n = trial == 0 ? 5 : 700;
        for (int i = 0; i < n; ++i)  // clustered on a shell plus a few far points
            for (int d = 0; d < 3; ++d)
                xyz.push_back(
                    float(i % 50 == 0 ? rng.uniform(-5, 5) : rng.normal() * (d == 2 ? 0.1 : 1.0)));
        const PointGrid grid(xyz, trial == 2 ? 0.05 : 0);
        std::vector<size_t> idx;
        std::vector<double> d2;
        for (int k = 0; k < 40; ++k) {
            const double q[3] = {rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-1, 1)};
            std::vector<std::pair<double, size_t>> all;
            for (size_t i = 0; i < size_t(n); ++i) {
                const double dx = xyz[3 * i] - q[0], dy = xyz[3 * i + 1] - q[1],
                             dz = xyz[3 * i + 2] - q[2];
                all.push_back({dx * dx + dy * dy + dz * dz, i});
            }
            std::sort(all.begin(), all.end());
            grid.knn(q, 16, idx, d2);
            REQUIRE(idx.size() == std::min<size_t>(16, size_t(n)));
            for (size_t j = 0; j < idx.size(); ++j) {
                CHECK(idx[j] == all[j].second);
                CHECK(d2[j] == all[j].first);
            }
            for (double radius : {0.05, 0.3, 2.0}) {
                double got_d2 = -1;
                const int64_t got = grid.nearest(q, radius, &got_d2);
                if (all[0].first <= radius * radius) {
                    CHECK(got == int64_t(all[0].second));
                    CHECK(got_d2 == all[0].first);
                } else {
                    CHECK(got == -1);
                }
            }
        }
    }
}

TEST_CASE("pairs: PCA normals are the plane normal, turned toward the viewpoint") {
    Rng rng(4);
    std::vector<float> xyz;
    for (int i = 0; i < 400; ++i) {
        const double x = rng.uniform(-1, 1), y = rng.uniform(-1, 1);
        xyz.insert(xyz.end(),
                   {float(x), float(y), float(0.3 * x - 0.2 * y + 2)});  // plane n ~ (-0.3, 0.2, 1)
    }
    const double origin[3] = {0, 0, 0};
    const auto n = estimate_normals(xyz, 16, origin);
    const double len = std::sqrt(0.09 + 0.04 + 1);
    for (size_t i = 0; i < 400; ++i) {
        const double c = (-0.3 * n[3 * i] + 0.2 * n[3 * i + 1] + n[3 * i + 2]) / len;
        CHECK(c == doctest::Approx(-1.0).epsilon(1e-5));  // the plane faces away from the origin
    }
    CHECK_THROWS_AS(estimate_normals({0, 0, 0, 1, 1, 1}, 16, origin), rpf::Error);
}

TEST_CASE("pairs: the split is by mesh, seeded") {
    const auto v = choose_val_meshes(40, 0.2, 7);
    size_t k = 0;
    for (auto b : v) k += b;
    CHECK(k == 8);
    CHECK(choose_val_meshes(40, 0.2, 7) == v);
    CHECK(choose_val_meshes(40, 0.2, 8) != v);
    const auto one = choose_val_meshes(3, 0.01, 1);  // at least one
    CHECK(std::count(one.begin(), one.end(), 1) == 1);
    const auto all = choose_val_meshes(3, 1.0, 1);  // at least one left for training
    CHECK(std::count(all.begin(), all.end(), 1) == 2);
    const auto none = choose_val_meshes(5, 0.0, 1);
    CHECK(std::count(none.begin(), none.end(), 1) == 0);
    CHECK_THROWS_AS(choose_val_meshes(5, 1.5, 1), rpf::Error);
}

TEST_CASE("pairs: every draw comes from the seed") {
    const PartMesh m = normalize_to_unit_diagonal(icosphere(1.0, 3));
    ScanOptions o = quiet_options();
    o.points = 256;
    Rng a(3), b(3), c(4);
    const ScanPair pa = make_scan_pair(m, o, a), pb = make_scan_pair(m, o, b),
                   pc = make_scan_pair(m, o, c);
    CHECK(pa.source.camera_frame.vertices == pb.source.camera_frame.vertices);
    CHECK(pa.target.camera_frame.normals == pb.target.camera_frame.normals);
    CHECK(pa.R == pb.R);
    CHECK(pa.source.camera_frame.vertices != pc.source.camera_frame.vertices);
}

TEST_CASE("pairs: options out of range, unusable meshes and the scan folder") {
    auto bad = [](auto mutate, const char* name) {
        ScanOptions o;
        mutate(o);
        CHECK_THROWS_WITH_AS(o.validate(), doctest::Contains(name), rpf::Error);
    };
    bad([](ScanOptions& o) { o.points = 10; }, "--points");
    bad([](ScanOptions& o) { o.noise = -0.01; }, "--noise");
    bad([](ScanOptions& o) { o.outliers = {0.1, 0.95}; }, "--outliers");
    bad([](ScanOptions& o) { o.outlier_distance = 0; }, "--outlier-distance");
    bad([](ScanOptions& o) { o.distance = {0.3, 2}; }, "--distance");
    bad([](ScanOptions& o) { o.coverage = {0, 0}; }, "--coverage");
    bad([](ScanOptions& o) { o.overlap = {0.5, 1.5}; }, "--overlap");
    bad([](ScanOptions& o) { o.image = 16; }, "--image");
    bad([](ScanOptions& o) { o.normal_k = 2; }, "--normal-k");
    CHECK(parse_range("0.1,0.4", "--x").hi == doctest::Approx(0.4));
    CHECK(parse_range("0.3", "--x").lo == doctest::Approx(0.3));
    CHECK_THROWS_WITH_AS(parse_range("0.5,0.2", "--overlap"), doctest::Contains("MIN > MAX"),
                         rpf::Error);
    CHECK_THROWS_WITH_AS(parse_range("a,0.2", "--overlap"), doctest::Contains("--overlap"),
                         rpf::Error);
    CHECK_THROWS_AS(parse_range("0.1,", "--overlap"), rpf::Error);
    // no faces; a flat square (two-sided: a view sees all of it, never 20-55 %)
    PartMesh cloud;
    cloud.vertices = {0, 0, 0, 1, 0, 0, 0, 1, 0};
    CHECK_THROWS_AS(normalize_to_unit_diagonal(cloud, "c.ply"), DataError);
    PartMesh square;
    square.vertices = {-1, -1, 0, 1, -1, 0, 1, 1, 0, -1, 1, 0};
    square.faces = {0, 1, 2, 0, 2, 3};
    ScanOptions o = quiet_options();
    o.max_attempts = 3;
    Rng rng(1);
    CHECK_THROWS_WITH_AS(make_scan_pair(normalize_to_unit_diagonal(square), o, rng, "square.off"),
                         doctest::Contains("square.off"), DataError);
    // the scan folder: PLYs in the camera frames, index.json, nothing left without finish()
    td::TempDir t;
    const PartMesh m = normalize_to_unit_diagonal(icosphere(1.0, 3));
    o.points = 128;
    o.max_attempts = 60;
    const ScanPair pr = make_scan_pair(m, o, rng);
    {
        ScanFolderWriter w(t / "unfinished", false);
        w.add("pairs/ball/pair_0", "val", "ball", pr);
    }
    CHECK(!std::filesystem::exists(t / "unfinished"));
    ScanFolderWriter w(t / "scans", false);
    w.add("pairs/ball/pair_0", "val", "ball", pr);
    w.finish();
    const PartMesh src = read_ply(t / "scans/ball/pair_0/source.ply");
    CHECK(src.vertices == pr.source.camera_frame.vertices);
    CHECK(src.normals == pr.source.camera_frame.normals);
    const std::string idx = read_file_bytes(t / "scans/index.json");
    CHECK(idx.find("\"split\":\"val\"") != std::string::npos);
    CHECK(idx.find("ball/pair_0/target.ply") != std::string::npos);
    CHECK_THROWS_AS(ScanFolderWriter(t / "scans", false), DataError);
}
