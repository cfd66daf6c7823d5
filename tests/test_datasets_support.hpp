// Helpers shared by the test_datasets_* suites: temporary folders, the real official-layout
// samples (tests/data/rpf-mini, or $RPF_DEMO_DATA), small analytic meshes, raw file writing.
#pragma once
#include <doctest/doctest.h>

#include <unistd.h>

#include <array>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "datasets/common.hpp"
#include "host/env.hpp"
#include "tests/temp_dir.hpp"

namespace rpf::test_data {

namespace fs = std::filesystem;

using rpf::test::TempDir;  // tests/temp_dir.hpp

inline void write_bytes(const std::string& path, const std::string& bytes) {
    fs::create_directories(fs::path(path).parent_path());
    std::ofstream out(path, std::ios::binary);
    out.write(bytes.data(), std::streamsize(bytes.size()));
}

// Real official-layout samples with what the tests know about them. By default the committed
// fixtures tests/data/rpf-mini (2 PartNet objects, 1 IKEA object, 2 synthetic point-cloud pairs;
// see its README), so that a clone alone passes; with RPF_DEMO_DATA=DIR the official demo folder
// (9 PartNet, 2 IKEA, 2 ModelNet pairs in val.txt), which the ctest datasets_demo passes when
// ../shared/data/rpf-demo exists at configure time.
struct DemoSet {
    struct Dataset {
        std::string name;
        size_t objects;
        int parts_min, parts_max;
        bool meshes;
    };
    std::string root;
    std::vector<Dataset> datasets;  // by name, as summarize() lists them
    std::string points;             // the dataset of point clouds with normals (no faces)
    std::string ascii_part;         // an ASCII x y z nx ny nz part, relative to root
    std::string binary_part;        // a binary little-endian mesh part, relative to root
    size_t objects() const {
        size_t n = 0;
        for (const auto& d : datasets) n += d.objects;
        return n;
    }
    const Dataset& get(const std::string& name) const {
        for (const auto& d : datasets)
            if (d.name == name) return d;
        FAIL("no dataset " << name << " in the demo set " << root);
        return datasets.front();
    }
};

inline const DemoSet& demo_set() {
    static const DemoSet set = [] {
        if (const auto e = env::text(env::Knob::kDemoData)) {
            REQUIRE_MESSAGE(fs::is_directory(*e), "RPF_DEMO_DATA=" << *e << " is not a folder");
            return DemoSet{fs::canonical(*e).string(),
                           {{"ikea", 2, 4, 8, true},
                            {"modelnet", 2, 2, 2, false},
                            {"partnet", 9, 2, 11, true}},
                           "modelnet",
                           "modelnet/modelnet/plant/11812/fracture_0/part_000.ply",
                           "ikea/ikea/Table_falholmen/original/part_000.ply"};
        }
        return DemoSet{
            std::string(RPF_TEST_DATA_DIR) + "/rpf-mini",
            {{"ikea", 1, 4, 4, true}, {"partnet", 2, 8, 11, true}, {"scans", 2, 2, 2, false}},
            "scans",
            "scans/scans/sphere/0/fracture_0/part_000.ply",
            "ikea/ikea/Table_falholmen/original/part_000.ply"};
    }();
    return set;
}
inline std::string demo_root() { return demo_set().root; }

// Axis-aligned closed box [lo, hi], 12 outward-facing triangles.
inline data::PartMesh box_mesh(std::array<double, 3> lo, std::array<double, 3> hi,
                               const std::string& name = "box") {
    data::PartMesh m;
    m.name = name;
    for (int i = 0; i < 8; ++i) {
        m.vertices.push_back(float((i & 1) ? hi[0] : lo[0]));
        m.vertices.push_back(float((i & 2) ? hi[1] : lo[1]));
        m.vertices.push_back(float((i & 4) ? hi[2] : lo[2]));
    }
    const int f[12][3] = {{0, 2, 1}, {1, 2, 3}, {4, 5, 6}, {5, 7, 6}, {0, 1, 4}, {1, 5, 4},
                          {2, 6, 3}, {3, 6, 7}, {0, 4, 2}, {2, 4, 6}, {1, 3, 5}, {3, 7, 5}};
    for (auto& t : f) m.faces.insert(m.faces.end(), {t[0], t[1], t[2]});
    return m;
}

// Signed volume of a closed triangle mesh (divergence theorem); positive for outward faces.
inline double mesh_volume(const data::PartMesh& m) {
    double v = 0;
    for (size_t f = 0; f < m.num_faces(); ++f) {
        const float* a = &m.vertices[3 * m.faces[3 * f]];
        const float* b = &m.vertices[3 * m.faces[3 * f + 1]];
        const float* c = &m.vertices[3 * m.faces[3 * f + 2]];
        v += (double(a[0]) * (double(b[1]) * c[2] - double(b[2]) * c[1]) -
              double(a[1]) * (double(b[0]) * c[2] - double(b[2]) * c[0]) +
              double(a[2]) * (double(b[0]) * c[1] - double(b[1]) * c[0])) /
             6.0;
    }
    return v;
}

inline double mesh_area(const data::PartMesh& m) {
    double s = 0;
    for (size_t f = 0; f < m.num_faces(); ++f) {
        const float* a = &m.vertices[3 * m.faces[3 * f]];
        const float* b = &m.vertices[3 * m.faces[3 * f + 1]];
        const float* c = &m.vertices[3 * m.faces[3 * f + 2]];
        double u[3], w[3];
        for (int k = 0; k < 3; ++k) {
            u[k] = double(b[k]) - a[k];
            w[k] = double(c[k]) - a[k];
        }
        const double x = u[1] * w[2] - u[2] * w[1], y = u[2] * w[0] - u[0] * w[2],
                     z = u[0] * w[1] - u[1] * w[0];
        s += 0.5 * std::sqrt(x * x + y * y + z * z);
    }
    return s;
}

}  // namespace rpf::test_data
