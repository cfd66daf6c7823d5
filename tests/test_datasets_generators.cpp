// Generators and tools: closed-mesh checks, capped plane cuts (volumes and areas against
// analytic values, a torus cut whose cap has a hole), cylinders, fracture,
// dataset writers (HDF5 and PLY layouts), export/import round trips and `rpf data info` JSON.
#include <doctest/doctest.h>

#include <cmath>
#include <set>

#include "datasets/dataset.hpp"
#include "datasets/generators.hpp"
#include "datasets/mesh_io.hpp"
#include "datasets/tools.hpp"
#include "tests/test_datasets_support.hpp"

using namespace rpf::data;
namespace td = rpf::test_data;

namespace {

PartMesh torus(double R, double r, int nu, int nv) {
    PartMesh m;
    for (int i = 0; i < nu; ++i)
        for (int j = 0; j < nv; ++j) {
            const double u = 2 * M_PI * i / nu, v = 2 * M_PI * j / nv;
            m.vertices.insert(m.vertices.end(),
                              {float((R + r * std::cos(v)) * std::cos(u)),
                               float((R + r * std::cos(v)) * std::sin(u)), float(r * std::sin(v))});
        }
    auto id = [&](int i, int j) { return (i % nu) * nv + (j % nv); };
    for (int i = 0; i < nu; ++i)
        for (int j = 0; j < nv; ++j)
            m.faces.insert(m.faces.end(), {id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j),
                                           id(i + 1, j + 1), id(i, j + 1)});
    return m;
}

void check_closed_parts(const ObjectData& o, double volume) {
    double sum = 0;
    for (const auto& p : o.parts) {
        CHECK(closed_mesh_problem(p) == "");
        const double v = td::mesh_volume(p);
        CHECK(v > 0);
        sum += v;
    }
    CHECK(sum == doctest::Approx(volume).epsilon(1e-4));
}

}  // namespace

TEST_CASE("cylinder: closed, analytic volume; cuts give two closed parts with exact volumes") {
    const int S = 48;
    const double h = 0.7, dia = 0.4, r = dia / 2;
    PartMesh cyl = make_cylinder(h, dia, S);
    CHECK(closed_mesh_problem(cyl) == "");
    const double poly_area = 0.5 * S * r * r * std::sin(2 * M_PI / S);
    CHECK(td::mesh_volume(cyl) == doctest::Approx(poly_area * h).epsilon(1e-6));
    Rng rng(4);
    for (CylinderCut cut : {CylinderCut::Horizontal, CylinderCut::Axial, CylinderCut::Random})
        for (int rep = 0; rep < 5; ++rep) {
            ObjectData o = make_cut_cylinder(h, dia, cut, rng);
            REQUIRE(o.parts.size() == 2);
            check_closed_parts(o, poly_area * h);
            if (cut == CylinderCut::Horizontal) {
                // cap area = the polygon's area on each side; part 0 is above the cut
                float lo0 = 1e9, hi1 = -1e9;
                for (size_t i = 1; i < o.parts[0].vertices.size(); i += 3)
                    lo0 = std::min(lo0, o.parts[0].vertices[i]);
                for (size_t i = 1; i < o.parts[1].vertices.size(); i += 3)
                    hi1 = std::max(hi1, o.parts[1].vertices[i]);
                CHECK(lo0 == doctest::Approx(hi1));
                CHECK(lo0 >= 0.2 * h - 1e-6);
                CHECK(lo0 <= 0.8 * h + 1e-6);
                const double side = S * dia * std::sin(M_PI / S) * h;  // polygon perimeter x h
                CHECK(td::mesh_area(o.parts[0]) + td::mesh_area(o.parts[1]) ==
                      doctest::Approx(side + 4 * poly_area).epsilon(1e-5));
                CHECK(td::mesh_volume(o.parts[0]) ==
                      doctest::Approx(poly_area * (h - lo0)).epsilon(1e-5));
            }
        }
}

TEST_CASE("a torus cut through its mid-plane: the cap is an annulus (polygon with a hole)") {
    PartMesh t = torus(1.0, 0.3, 40, 24);
    REQUIRE(closed_mesh_problem(t) == "");
    const double vol = td::mesh_volume(t);
    Plane pl;
    pl.n = {0, 0, 1};
    pl.d = 0.0123;
    auto [a, b] = cut_closed_mesh(t, pl);
    CHECK(closed_mesh_problem(a) == "");
    CHECK(closed_mesh_problem(b) == "");
    CHECK(td::mesh_volume(a) + td::mesh_volume(b) == doctest::Approx(vol).epsilon(1e-6));
    // the two caps together add twice the annulus area
    const double extra = td::mesh_area(a) + td::mesh_area(b) - td::mesh_area(t);
    // annulus radii at height d: R +- sqrt(r^2 - d^2) (the polygon approximation is within 1%)
    const double w = std::sqrt(0.09 - 0.0123 * 0.0123);
    CHECK(extra ==
          doctest::Approx(2 * M_PI * (std::pow(1 + w, 2) - std::pow(1 - w, 2))).epsilon(0.02));
    // cap triangles face outwards (-z for the upper part, +z for the lower): no folds, so the
    // signed area equals the unsigned area (slivers of float-rounding size may have either sign)
    for (int side = 0; side < 2; ++side) {
        const PartMesh& m = side == 0 ? a : b;
        int cap = 0, wrong = 0;
        double signed_area = 0, unsigned_area = 0;
        for (size_t f = 0; f < m.num_faces(); ++f) {
            const float* v[3];
            bool on = true;
            for (int k = 0; k < 3; ++k) {
                v[k] = &m.vertices[3 * m.faces[3 * f + k]];
                on = on && std::fabs(v[k][2] - 0.0123) < 1e-6;
            }
            if (!on) continue;
            ++cap;
            const double nz = (double(v[1][0]) - v[0][0]) * (double(v[2][1]) - v[0][1]) -
                              (double(v[1][1]) - v[0][1]) * (double(v[2][0]) - v[0][0]);
            signed_area += (side == 0 ? -nz : nz) / 2;
            unsigned_area += std::fabs(nz) / 2;
            if (side == 0 ? nz > 1e-7 : nz < -1e-7) ++wrong;
        }
        CHECK(cap >= 80);
        CHECK(wrong == 0);
        CHECK(signed_area == doctest::Approx(unsigned_area).epsilon(1e-7));
    }
    // a cut across the ring: two separate loops, one part with two pieces
    pl.n = {1, 0, 0};
    pl.d = 0.0217;
    auto [c, d] = cut_closed_mesh(t, pl);
    CHECK(closed_mesh_problem(c) == "");
    CHECK(closed_mesh_problem(d) == "");
    CHECK(td::mesh_volume(c) + td::mesh_volume(d) == doctest::Approx(vol).epsilon(1e-6));
}

TEST_CASE("fracture: k closed parts with the volume preserved; non-closed input refused") {
    Rng rng(9);
    PartMesh t = torus(1.0, 0.35, 30, 16);
    for (int k : {2, 5, 12}) {
        ObjectData o = fracture_mesh(t, k, rng, "torus.ply");
        CHECK(o.parts.size() == size_t(k));
        check_closed_parts(o, td::mesh_volume(t));
    }
    // inward-oriented input is flipped, STL-style duplicated vertices are welded
    PartMesh box = td::box_mesh({0, 0, 0}, {2, 1, 1});
    PartMesh soup;
    for (size_t f = 0; f < box.num_faces(); ++f)
        for (int k : {0, 2, 1}) {
            const int v = box.faces[3 * f + k];
            soup.vertices.insert(soup.vertices.end(), &box.vertices[3 * v],
                                 &box.vertices[3 * v] + 3);
            soup.faces.push_back(int32_t(soup.faces.size()));
        }
    ObjectData ob = fracture_mesh(soup, 4, rng);
    check_closed_parts(ob, 2.0);
    // refusals, each with its reason
    PartMesh open = box;
    open.faces.resize(open.faces.size() - 3);
    CHECK_THROWS_WITH_AS(fracture_mesh(open, 3, rng, "open.ply"),
                         doctest::Contains("not watertight"), DataError);
    CHECK_THROWS_WITH_AS(fracture_mesh(open, 3, rng, "open.ply"), doctest::Contains("open.ply"),
                         DataError);
    PartMesh two = box;  // a second box sharing the edge (x=2, y=1) -> 4 faces on one edge
    PartMesh other = td::box_mesh({2, 1, 0}, {3, 2, 1});
    for (int32_t f : other.faces) two.faces.push_back(f + 8);
    two.vertices.insert(two.vertices.end(), other.vertices.begin(), other.vertices.end());
    CHECK_THROWS_WITH_AS(fracture_mesh(two, 3, rng), doctest::Contains("non-manifold"), DataError);
    PartMesh pts;
    pts.vertices = {0, 0, 0, 1, 1, 1};
    CHECK_THROWS_WITH_AS(fracture_mesh(pts, 2, rng), doctest::Contains("no faces"), DataError);
    PartMesh flipped = box;  // one face reversed
    std::swap(flipped.faces[1], flipped.faces[2]);
    CHECK_THROWS_WITH_AS(fracture_mesh(flipped, 2, rng), doctest::Contains("oriented"), DataError);
}

TEST_CASE("writers, export/import round trip and the info summary") {
    td::TempDir t;
    Rng rng(1);
    std::vector<ObjectData> objs;
    for (int i = 0; i < 4; ++i)
        objs.push_back(make_cut_cylinder(0.5 + 0.1 * i, 0.5, CylinderCut::Horizontal, rng));
    for (const std::string fmt : {"hdf5", "ply"}) {
        auto w = make_dataset_writer(t / "root", "cyl", fmt);
        std::vector<std::string> tr, va;
        for (int i = 0; i < 4; ++i) {
            const std::string key = "cyl/" + std::to_string(i) + "/horizontal";
            w->add_object(key, objs[size_t(i)]);
            (i < 3 ? tr : va).push_back(key);
        }
        w->finish(tr, va);
        CHECK_THROWS_WITH_AS(make_dataset_writer(t / "root", "cyl", fmt),
                             doctest::Contains("already exists"), DataError);
    }
    // both layouts read back identically
    auto h = Dataset::open(t / "root/cyl.hdf5", {"train"});
    auto p = Dataset::open(t / "root/cyl", {"train"});
    REQUIRE(h->size() == 3);
    REQUIRE(p->size() == 3);
    for (size_t i = 0; i < 3; ++i) {
        ObjectData a = h->load(i), b = p->load(i);
        REQUIRE(a.parts.size() == 2);
        for (size_t k = 0; k < 2; ++k) {
            CHECK(a.parts[k].vertices == objs[i].parts[k].vertices);
            CHECK(b.parts[k].vertices == objs[i].parts[k].vertices);
            CHECK(b.parts[k].faces == objs[i].parts[k].faces);
        }
    }
    // export-ply of the HDF5 equals the PLY written directly; import-ply gives the HDF5 back
    CHECK(export_ply(t / "root/cyl.hdf5", t / "exported", OnBad::Fail) == 4);
    CHECK(import_ply(t / "exported/cyl", t / "imported", OnBad::Fail) == 4);
    auto e = Dataset::open(t / "exported/cyl", {"val"});
    auto im = Dataset::open(t / "imported/cyl.hdf5", {"val"});
    REQUIRE(e->size() == 1);
    REQUIRE(im->size() == 1);
    CHECK(e->load(0).parts[1].faces == objs[3].parts[1].faces);
    CHECK(im->load(0).parts[0].vertices == objs[3].parts[0].vertices);
    // info: exact JSON shape; both the data root (two datasets named cyl) and the demo data
    auto js = summary_json(summarize(t / "root", false));
    REQUIRE(js["datasets"].size() == 4);
    for (const auto& d : js["datasets"]) {
        std::vector<std::string> keys;
        for (auto it = d.begin(); it != d.end(); ++it) keys.push_back(it.key());
        CHECK(keys == std::vector<std::string>{"name", "split", "objects", "parts_min", "parts_max",
                                               "meshes"});
        CHECK(d["name"] == "cyl");
        CHECK(d["objects"] == (d["split"] == "train" ? 3 : 1));
        CHECK(d["parts_min"] == 2);
        CHECK(d["meshes"] == true);
    }
    auto demo = summarize(td::demo_root(), true);
    const auto& want = td::demo_set().datasets;
    REQUIRE(demo.size() == want.size());
    for (size_t i = 0; i < want.size(); ++i) {
        CAPTURE(want[i].name);
        CHECK(demo[i].name == want[i].name);
        CHECK(demo[i].objects == want[i].objects);
        CHECK(demo[i].parts_min == want[i].parts_min);
        CHECK(demo[i].parts_max == want[i].parts_max);
        CHECK(demo[i].meshes == want[i].meshes);
    }
    // problems are reported, not fatal: a missing key, a 1-part object, a corrupt part header
    {
        auto w = make_dataset_writer(t / "root3", "msg", "ply");
        w->add_object("msg/good/0", objs[0]);
        w->add_object("msg/bad/0", objs[1]);
        ObjectData one;
        one.parts = {objs[2].parts[0]};
        w->add_object("msg/one/0", one);
        w->finish({"msg/good/0", "msg/bad/0", "msg/one/0", "msg/ghost/0"}, {});
    }
    td::write_bytes(t / "root3/msg/msg/bad/0/part_001.ply",
                    "ply\nformat binary_little_endian 1.0\nelement vertex");
    auto sum = summarize(t / "root3", false);
    REQUIRE(sum.size() == 2);  // train, and the empty val split
    CHECK(sum[0].split == "train");
    CHECK(sum[1].objects == 0);
    CHECK(sum[0].objects == 1);
    CHECK(sum[0].meshes);
    REQUIRE(sum[0].problems.size() == 3);
    std::string all;
    for (auto& pr : sum[0].problems) all += pr + "\n";
    CHECK(all.find("msg/ghost/0") != std::string::npos);
    CHECK(all.find("msg/one/0") != std::string::npos);
    CHECK(all.find("part_001.ply") != std::string::npos);
    // an aborted writer leaves nothing behind
    {
        auto w = make_dataset_writer(t / "root2", "gone", "ply");
        w->add_object("gone/a/0", objs[0]);
    }
    {
        auto w = make_dataset_writer(t / "root2", "gone", "hdf5");
        w->add_object("gone/a/0", objs[0]);
    }
    CHECK(td::fs::is_empty(t / "root2"));
}
