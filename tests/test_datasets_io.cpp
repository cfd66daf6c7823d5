// Readers and writers: PLY (ascii, binary LE/BE, point-only, polygons, truncation), HDF5 in
// the official layout (hand-written with the raw C API: "0","1","10","2" part names, int64
// faces, double vertices, fixed-length keys), dataset discovery, and the real demo samples.
#include <doctest/doctest.h>
#include <hdf5.h>

#include <cstring>
#include <set>
#include <sstream>

#include "datasets/dataset.hpp"
#include "datasets/hdf5_io.hpp"
#include "datasets/mesh_io.hpp"
#include "tests/test_datasets_support.hpp"

using namespace rpf::data;
using namespace rpf::test_data;

namespace {
std::string le_float(float f) {
    std::string s(4, '\0');
    std::memcpy(s.data(), &f, 4);
    return s;
}
std::string le_int(int32_t v) {
    std::string s(4, '\0');
    std::memcpy(s.data(), &v, 4);
    return s;
}
std::string be(std::string s) { return std::string(s.rbegin(), s.rend()); }
}  // namespace

TEST_CASE("PLY ascii: vertices, normals, extra properties, quad fan-triangulated") {
    TempDir t;
    const std::string ply =
        "ply\r\nformat ascii 1.0\r\ncomment hi\r\nelement vertex 4\r\nproperty double x\r\n"
        "property float y\r\nproperty float z\r\nproperty uchar red\r\nproperty float nx\r\n"
        "property float ny\r\nproperty float nz\r\nelement face 1\r\n"
        "property list uchar int vertex_indices\r\nproperty int flags\r\nend_header\r\n"
        "0 0 0 255 0 0 1\n1 0 0 1 0 0 1\n1 2.5 0 3 0 0 1\n0 2.5 -1e-3 4 0 0 1\n4 0 1 2 3 7\n";
    write_bytes(t / "a.ply", ply);
    PartMesh m = read_part_file(t / "a.ply");
    CHECK(m.name == "a");
    REQUIRE(m.num_vertices() == 4);
    CHECK(m.vertices[7] == doctest::Approx(2.5));
    CHECK(m.vertices[11] == doctest::Approx(-1e-3));
    REQUIRE(m.normals.size() == 12);
    CHECK(m.normals[2] == 1.f);
    REQUIRE(m.num_faces() == 2);
    CHECK(m.faces == std::vector<int32_t>{0, 1, 2, 0, 2, 3});
}

TEST_CASE("PLY binary little and big endian, point-only, and encode_ply round trip") {
    TempDir t;
    for (bool big : {false, true}) {
        std::string body;
        const float v[3][3] = {{1.5f, -2.f, 3.f}, {4.f, 5.f, 6.25f}, {7.f, 8.f, -9.f}};
        for (auto& r : v)
            for (float x : r) body += big ? be(le_float(x)) : le_float(x);
        body += char(3);
        for (int i : {2, 1, 0}) body += big ? be(le_int(i)) : le_int(i);
        std::string hdr =
            std::string("ply\nformat ") + (big ? "binary_big_endian" : "binary_little_endian") +
            " 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
            "element face 1\nproperty list uchar int vertex_indices\nend_header\n";
        write_bytes(t / "b.ply", hdr + body);
        PartMesh m = read_ply(t / "b.ply");
        REQUIRE(m.num_vertices() == 3);
        for (int i = 0; i < 3; ++i)
            for (int k = 0; k < 3; ++k) CHECK(m.vertices[3 * i + k] == v[i][k]);
        CHECK(m.faces == std::vector<int32_t>{2, 1, 0});
        CHECK(m.normals.empty());
    }
    PartMesh p;
    p.vertices = {0, 1, 2, 3, 4, 5};
    p.normals = {0, 0, 1, 0, 1, 0};
    write_ply(t / "c.ply", p);
    PartMesh q = read_ply(t / "c.ply");
    CHECK(q.vertices == p.vertices);
    CHECK(q.normals == p.normals);
    CHECK(!q.has_faces());
    for (const auto& e : fs::directory_iterator(t.path))  // no temporary file left behind
        CHECK(e.path().filename().string().find(".tmp.") == std::string::npos);
}

TEST_CASE("PLY errors name the file and the problem") {
    TempDir t;
    const std::string hdr =
        "ply\nformat binary_little_endian 1.0\nelement vertex 10\nproperty float x\n"
        "property float y\nproperty float z\nend_header\n";
    write_bytes(t / "trunc.ply", hdr + std::string(50, '\0'));  // 10 vertices need 120 bytes
    try {
        read_ply(t / "trunc.ply");
        FAIL("no error");
    } catch (const DataError& e) {
        CHECK(std::string(e.what()).find("trunc.ply") != std::string::npos);
        CHECK(std::string(e.what()).find("truncated") != std::string::npos);
    }
    write_bytes(t / "nohdr.ply", "ply\nformat ascii 1.0\nelement vertex 1\n");
    CHECK_THROWS_WITH_AS(read_ply(t / "nohdr.ply"), doctest::Contains("end_header"), DataError);
    write_bytes(t / "junk.ply", "PK\x03\x04 not a ply at all");
    CHECK_THROWS_WITH_AS(read_ply(t / "junk.ply"), doctest::Contains("does not start with 'ply'"),
                         DataError);
    write_bytes(t / "bad.ply",
                "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
                "property float z\nend_header\n1 2 zz\n");
    CHECK_THROWS_WITH_AS(read_ply(t / "bad.ply"), doctest::Contains("malformed"), DataError);
    CHECK_THROWS_WITH_AS(read_part_file(t / "missing.ply"), doctest::Contains("missing.ply"),
                         DataError);
    CHECK_THROWS_WITH_AS(read_part_file(t / "x.xyz"), doctest::Contains("unsupported"), DataError);
}

TEST_CASE("OBJ, OFF and STL through OpenMesh give the same triangles") {
    TempDir t;
    write_bytes(t / "q.obj",
                "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 3 4\nf 2 1 5\n");
    write_bytes(t / "q.off",
                "OFF\n5 3 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n0 0 1\n3 0 1 2\n3 0 2 3\n3 1 0 4\n");
    for (const char* f : {"q.obj", "q.off"}) {
        PartMesh m = read_part_file(t / f);
        INFO(f);
        CHECK(m.num_vertices() == 5);
        CHECK(m.num_faces() == 3);
        CHECK(mesh_area(m) == doctest::Approx(1.5));
    }
    write_bytes(t / "s.stl",
                "solid s\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 2 0 0\n"
                "vertex 0 2 0\nendloop\nendfacet\nendsolid s\n");
    PartMesh s = read_part_file(t / "s.stl");
    CHECK(s.num_faces() == 1);
    CHECK(mesh_area(s) == doctest::Approx(2.0));
    write_bytes(t / "broken.off", "OFF\n5 3 0\n0 0\n");
    CHECK_THROWS_WITH_AS(read_part_file(t / "broken.off"), doctest::Contains("truncated file"),
                         DataError);
}

// Writes an HDF5 file the way the Objaverse converter does (raw C API, independent of our writer).
static void write_official_style_h5(const std::string& path, int nparts_obj0) {
    hid_t f = H5Fcreate(path.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
    hid_t lcpl = H5Pcreate(H5P_LINK_CREATE);
    H5Pset_create_intermediate_group(lcpl, 1);
    for (int obj = 0; obj < 2; ++obj) {
        const int np = obj == 0 ? nparts_obj0 : 2;
        for (int p = 0; p < np; ++p) {
            const std::string g = "toy/obj" + std::to_string(obj) + "/frag/" + std::to_string(p);
            hid_t grp = H5Gcreate2(f, g.c_str(), lcpl, H5P_DEFAULT, H5P_DEFAULT);
            double v[9] = {double(p), 0, 0, double(p) + 1, 0, 0, double(p), 1, 0.5};
            int64_t fc[3] = {0, 1, 2};
            hsize_t d[2] = {3, 3}, df[2] = {1, 3};
            hid_t s = H5Screate_simple(2, d, nullptr), sf = H5Screate_simple(2, df, nullptr);
            hid_t dv = H5Dcreate2(grp, "vertices", H5T_IEEE_F64LE, s, H5P_DEFAULT, H5P_DEFAULT,
                                  H5P_DEFAULT);
            H5Dwrite(dv, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, v);
            hid_t dfc =
                H5Dcreate2(grp, "faces", H5T_STD_I64LE, sf, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
            H5Dwrite(dfc, H5T_NATIVE_INT64, H5S_ALL, H5S_ALL, H5P_DEFAULT, fc);
            H5Dclose(dv);
            H5Dclose(dfc);
            H5Sclose(s);
            H5Sclose(sf);
            H5Gclose(grp);
        }
    }
    // fixed-length (not variable), null-padded strings as numpy 'S13' writes them: the first two
    // keys fill all 13 bytes (no terminator); one key listed but missing
    const char keys[3][13] = {{'t', 'o', 'y', '/', 'o', 'b', 'j', '0', '/', 'f', 'r', 'a', 'g'},
                              {'t', 'o', 'y', '/', 'o', 'b', 'j', '1', '/', 'f', 'r', 'a', 'g'},
                              {'t', 'o', 'y', '/', 'g', 'h', 'o', 's', 't', '/', 'f', 'r'}};
    hid_t st = H5Tcopy(H5T_C_S1);
    H5Tset_size(st, 13);
    H5Tset_strpad(st, H5T_STR_NULLPAD);
    hsize_t n = 3;
    hid_t s = H5Screate_simple(1, &n, nullptr);
    hid_t ds = H5Dcreate2(f, "data_split/toy/train", st, s, lcpl, H5P_DEFAULT, H5P_DEFAULT);
    H5Dwrite(ds, st, H5S_ALL, H5S_ALL, H5P_DEFAULT, keys);
    H5Dclose(ds);
    H5Sclose(s);
    H5Tclose(st);
    H5Pclose(lcpl);
    H5Fclose(f);
}

TEST_CASE("HDF5 official layout: sorted part names, int64 faces, double vertices, missing keys") {
    TempDir t;
    write_official_style_h5(t / "toy.v2.hdf5", 11);
    CHECK(hdf5_dataset_name(t / "toy.v2.hdf5") == "toy");
    CHECK_THROWS_WITH_AS(Dataset::open(t / "toy.v2.hdf5", {"train", OnBad::Fail}),
                         doctest::Contains("toy/ghost/fr'"), DataError);
    std::vector<std::string> warnings;
    set_warning_sink([&](const std::string& w) { warnings.push_back(w); });
    auto ds = Dataset::open(t / "toy.v2.hdf5", {"train", OnBad::Skip});
    set_warning_sink(nullptr);
    REQUIRE(ds->size() == 2);
    CHECK(ds->name() == "toy");
    CHECK(ds->format() == Format::Hdf5);
    REQUIRE(warnings.size() == 1);
    CHECK(warnings[0].find("missing") != std::string::npos);
    CHECK(ds->num_parts(0) == 11);
    ObjectData o = ds->load(0);
    REQUIRE(o.parts.size() == 11);
    // lexicographic order as Python sorted(): 0 1 10 2 3 ...
    CHECK(o.parts[1].name == "1");
    CHECK(o.parts[2].name == "10");
    CHECK(o.parts[3].name == "2");
    CHECK(o.parts[2].vertices[0] == 10.f);
    CHECK(o.parts[2].vertices[8] == 0.5f);
    CHECK(o.parts[2].faces == std::vector<int32_t>{0, 1, 2});
    CHECK(o.is_mesh());
    CHECK(ds->object_is_mesh(0));
    // no val split in the file: an empty split, not an error
    auto val = Dataset::open(t / "toy.v2.hdf5", {"val", OnBad::Fail});
    CHECK(!val->split_found());
    CHECK(val->size() == 0);
}

TEST_CASE("HDF5 writer round trip and truncated / corrupt files") {
    TempDir t;
    ObjectData obj;
    obj.parts.push_back(box_mesh({0, 0, 0}, {1, 1, 1}));
    obj.parts.push_back(box_mesh({1, 0, 0}, {2, 1, 1}));
    obj.parts[1].normals.assign(24, 0.5f);
    {
        Hdf5Writer w(t / "gen.hdf5", "gen");
        w.add_object("gen/a/0", obj);
        w.add_object("gen/b/0", obj);
        w.finish({"gen/a/0"}, {"gen/b/0"});
    }
    auto tr = Dataset::open(t / "gen.hdf5", {"train"});
    auto va = Dataset::open(t / "gen.hdf5", {"val"});
    REQUIRE(tr->size() == 1);
    REQUIRE(va->size() == 1);
    CHECK(va->key(0) == "gen/b/0");
    ObjectData back = tr->load(0);
    REQUIRE(back.parts.size() == 2);
    CHECK(back.parts[0].name == "part_000");
    CHECK(back.parts[1].vertices == obj.parts[1].vertices);
    CHECK(back.parts[1].faces == obj.parts[1].faces);
    CHECK(back.parts[1].normals == obj.parts[1].normals);
    CHECK(back.parts[0].normals.empty());
    // truncated copy
    const std::string bytes = read_file_bytes(t / "gen.hdf5");
    write_bytes(t / "cut.hdf5", bytes.substr(0, bytes.size() / 2));
    bool threw = false;
    try {
        auto d = Dataset::open(t / "cut.hdf5", {"train"});
        for (size_t i = 0; i < d->size(); ++i) d->load(i);
    } catch (const DataError& e) {
        threw = true;
        CHECK(std::string(e.what()).find("cut.hdf5") != std::string::npos);
    }
    CHECK(threw);
    write_bytes(t / "junk.hdf5", "this is not hdf5");
    CHECK_THROWS_WITH_AS(Dataset::open(t / "junk.hdf5", {"train"}),
                         doctest::Contains("not an HDF5 file"), DataError);
    // an aborted writer leaves no file behind
    {
        Hdf5Writer w(t / "aborted.hdf5", "aborted");
        w.add_object("aborted/x/0", obj);
    }
    CHECK(!fs::exists(t / "aborted.hdf5"));
    for (const auto& e : fs::directory_iterator(t.path))
        CHECK(e.path().string().find(".tmp.") == std::string::npos);
}

TEST_CASE("demo data: PLY folders discovered, every part readable, values match the raw bytes") {
    const DemoSet& set = demo_set();
    const std::string root = set.root;
    auto all = open_data_root(root, {}, {"val", OnBad::Fail});
    std::set<std::string> names, want;
    for (auto& d : all) names.insert(d->name());
    for (auto& d : set.datasets) want.insert(d.name);
    CHECK(names == want);
    size_t objects = 0;
    for (auto& d : all) {
        CHECK(d->format() == Format::PlyFolder);
        CHECK(d->up_axis() == UpAxis::Y);
        CHECK(d->size() == set.get(d->name()).objects);
        for (size_t i = 0; i < d->size(); ++i) {
            ObjectData o = d->load(i);
            ++objects;
            CHECK(o.parts.size() >= 2);
            CHECK(o.is_mesh() == (d->name() != set.points));
            CHECK(d->object_is_mesh(i) == o.is_mesh());
            if (d->name() == set.points) {
                for (auto& p : o.parts) CHECK(p.normals.size() == p.vertices.size());
            }
        }
    }
    CHECK(objects == set.objects());
    // raw check: first vertex of an ASCII point-cloud part parsed independently
    const std::string f = root + "/" + set.ascii_part;
    std::ifstream in(f);
    REQUIRE(in.good());
    std::string line;
    while (std::getline(in, line) && line != "end_header") {
    }
    std::getline(in, line);
    std::istringstream ls(line);
    double x, y, z, nx, ny, nz;
    ls >> x >> y >> z >> nx >> ny >> nz;
    PartMesh m = read_ply(f);
    CHECK(m.vertices[0] == float(x));
    CHECK(m.vertices[2] == float(z));
    CHECK(m.normals[0] == float(nx));
    CHECK(m.num_vertices() == read_ply_header(f).vertices);
    // raw check: binary ikea part, first vertex float right after the header
    const std::string g = root + "/" + set.binary_part;
    const std::string bytes = read_file_bytes(g);
    const size_t off = bytes.find("end_header\n") + 11;
    float v0[3];
    std::memcpy(v0, bytes.data() + off, 12);
    PartMesh mi = read_ply(g);
    CHECK(mi.vertices[0] == v0[0]);
    CHECK(mi.vertices[1] == v0[1]);
    CHECK(mi.vertices[2] == v0[2]);
    CHECK(mi.num_faces() == read_ply_header(g).faces);
    // selection by name, and an unknown name
    CHECK(open_data_root(root, {"ikea"}, {"val"}).size() == 1);
    CHECK_THROWS_WITH_AS(open_data_root(root, {"nope"}, {"val"}), doctest::Contains("nope"),
                         DataError);
}

TEST_CASE("corrupted PLY bytes never crash: a clean result or a DataError") {
    PartMesh m = box_mesh({0, 0, 0}, {1, 2, 3});
    m.normals.assign(m.vertices.size(), 0.5f);
    const std::string good = encode_ply(m);
    const std::string ascii =
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
        "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
        "0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n";
    rpf::data::Rng rng(12345);
    int ok = 0, errors = 0;
    for (const std::string* src : {&good, &ascii})
        for (int trial = 0; trial < 300; ++trial) {
            std::string b = *src;
            const int flips = 1 + int(rng.below(4));
            for (int f = 0; f < flips; ++f) b[rng.below(b.size())] = char(rng.below(256));
            if (rng.below(4) == 0) b.resize(rng.below(b.size()));
            try {
                (void)parse_ply(b, "fuzz.ply");
                ++ok;
            } catch (const DataError& e) {
                ++errors;
                CHECK(std::string(e.what()).find("fuzz.ply") != std::string::npos);
            }
        }
    CHECK(ok + errors == 600);
    CHECK(errors > 0);
    // a header claiming 10^12 vertices is rejected before any allocation
    const std::string huge =
        "ply\nformat binary_little_endian 1.0\nelement vertex 1000000000000\n"
        "property float x\nproperty float y\nproperty float z\nend_header\n" +
        std::string(64, '\0');
    CHECK_THROWS_WITH_AS(parse_ply(huge, "huge.ply"), doctest::Contains("truncated"), DataError);
}
