// Helpers shared by the test_datasets_* suites: temporary folders, the real demo data
// (../shared/data/rpf-demo or $RPF_DEMO_DATA), small analytic meshes, raw file writing.
#pragma once
#include <doctest/doctest.h>

#include <unistd.h>

#include <array>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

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

// The real official samples. Missing data is a test failure (never a silent skip).
inline std::string demo_root() {
    if (const auto e = env::text(env::Knob::kDemoData)) return *e;
    for (const char* rel : {"/../shared/data/rpf-demo", "/shared/data/rpf-demo"}) {
        const std::string p = std::string(RPF_SOURCE_DIR) + rel;
        if (fs::is_directory(p)) return fs::canonical(p).string();
    }
    FAIL("demo data not found: set RPF_DEMO_DATA or provide ../shared/data/rpf-demo");
    return "";
}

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
              double(a[2]) * (double(b[0]) * c[1] - double(b[1]) * c[0])) / 6.0;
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
        for (int k = 0; k < 3; ++k) { u[k] = double(b[k]) - a[k]; w[k] = double(c[k]) - a[k]; }
        const double x = u[1] * w[2] - u[2] * w[1], y = u[2] * w[0] - u[0] * w[2], z = u[0] * w[1] - u[1] * w[0];
        s += 0.5 * std::sqrt(x * x + y * y + z * z);
    }
    return s;
}

}  // namespace rpf::test_data
