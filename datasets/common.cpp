// Implementation of the rpf::data core types: DataError, warning sink, seeded RNG, validation.
#include "datasets/common.hpp"

#include <cmath>
#include <cstdio>
#include <mutex>
#include <sstream>

namespace rpf::data {

static std::string join_error(const std::string& file, const std::string& object,
                              const std::string& problem) {
    std::string s;
    if (!file.empty()) s += file + ": ";
    if (!object.empty()) s += "object '" + object + "': ";
    return s + problem;
}

DataError::DataError(std::string f, std::string o, std::string p)
    : Error(join_error(f, o, p)), file(std::move(f)), object(std::move(o)), problem(std::move(p)) {}

OnBad parse_on_bad(const std::string& s) {
    if (s == "fail") return OnBad::Fail;
    if (s == "skip") return OnBad::Skip;
    throw Error("--on-bad-object must be 'skip' or 'fail', got '" + s + "'");
}

static std::mutex g_warn_mutex;
static WarningSink g_sink;

void set_warning_sink(WarningSink sink) {
    std::lock_guard<std::mutex> lock(g_warn_mutex);
    g_sink = std::move(sink);
}

void warn(const std::string& msg) {
    std::lock_guard<std::mutex> lock(g_warn_mutex);
    if (g_sink) g_sink(msg);
    else std::fprintf(stderr, "warning: %s\n", msg.c_str());
}

bool ObjectData::is_mesh() const {
    if (parts.empty()) return false;
    for (const auto& p : parts)
        if (!p.has_faces()) return false;
    return true;
}

size_t validate_object(const ObjectData& obj, int max_parts) {
    auto fail = [&](const std::string& problem) { throw DataError(obj.source, obj.key, problem); };
    const int P = int(obj.parts.size());
    if (P < 2) fail("has " + std::to_string(P) + " part(s); at least 2 are needed");
    if (P > max_parts)
        fail("has " + std::to_string(P) + " parts; at most " + std::to_string(max_parts) +
             " are supported");
    size_t degenerate = 0;
    for (const auto& part : obj.parts) {
        const std::string pn = "part '" + part.name + "'";
        const size_t n = part.num_vertices();
        if (n == 0 || part.vertices.size() % 3) fail(pn + " has no vertices");
        for (float v : part.vertices)
            if (!std::isfinite(v)) fail(pn + " has NaN or Inf vertex coordinates");
        if (!part.normals.empty()) {
            if (part.normals.size() != part.vertices.size())
                fail(pn + " has " + std::to_string(part.normals.size() / 3) + " normals for " +
                     std::to_string(n) + " vertices");
            for (float v : part.normals)
                if (!std::isfinite(v)) fail(pn + " has NaN or Inf normals");
        }
        if (part.faces.size() % 3) fail(pn + " has a face array that is not (m, 3)");
        if (!part.faces.empty()) {
            size_t deg_here = 0;
            for (size_t f = 0; f < part.num_faces(); ++f) {
                const int32_t* idx = &part.faces[3 * f];
                for (int k = 0; k < 3; ++k)
                    if (idx[k] < 0 || size_t(idx[k]) >= n) {
                        std::ostringstream os;
                        os << pn << " face " << f << " has vertex index " << idx[k]
                           << " out of range [0, " << n << ")";
                        fail(os.str());
                    }
                const float* a = &part.vertices[3 * idx[0]];
                const float* b = &part.vertices[3 * idx[1]];
                const float* c = &part.vertices[3 * idx[2]];
                double u[3], w[3];
                for (int k = 0; k < 3; ++k) {
                    u[k] = double(b[k]) - a[k];
                    w[k] = double(c[k]) - a[k];
                }
                double cx = u[1] * w[2] - u[2] * w[1], cy = u[2] * w[0] - u[0] * w[2],
                       cz = u[0] * w[1] - u[1] * w[0];
                if (cx * cx + cy * cy + cz * cz == 0.0) ++deg_here;
            }
            if (deg_here == part.num_faces()) fail(pn + " has only degenerate (zero-area) faces");
            degenerate += deg_here;
        }
    }
    return degenerate;
}

uint64_t derive_seed(uint64_t seed, uint64_t a, uint64_t b) {
    auto mix = [](uint64_t z) {
        z += 0x9e3779b97f4a7c15ULL;
        z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
        z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
        return z ^ (z >> 31);
    };
    return mix(mix(mix(seed) ^ a) ^ (b * 0x2545F4914F6CDD1DULL));
}

uint64_t Rng::below(uint64_t n) {
    if (n <= 1) return 0;
    const uint64_t limit = ~uint64_t(0) - (~uint64_t(0) % n);
    uint64_t x;
    do x = eng_();
    while (x >= limit);
    return x % n;
}

double Rng::normal() {
    // Box-Muller (one value per call; simple and deterministic).
    double u1 = uniform(), u2 = uniform();
    if (u1 < 1e-300) u1 = 1e-300;
    return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * M_PI * u2);
}

void Rng::rotation(double R[9]) {
    const double u1 = uniform(), u2 = uniform(), u3 = uniform();
    const double a = std::sqrt(1 - u1), b = std::sqrt(u1);
    const double w = a * std::sin(2 * M_PI * u2), x = a * std::cos(2 * M_PI * u2),
                 y = b * std::sin(2 * M_PI * u3), z = b * std::cos(2 * M_PI * u3);
    R[0] = 1 - 2 * (y * y + z * z);
    R[1] = 2 * (x * y - z * w);
    R[2] = 2 * (x * z + y * w);
    R[3] = 2 * (x * y + z * w);
    R[4] = 1 - 2 * (x * x + z * z);
    R[5] = 2 * (y * z - x * w);
    R[6] = 2 * (x * z - y * w);
    R[7] = 2 * (y * z + x * w);
    R[8] = 1 - 2 * (x * x + y * y);
}

void Rng::direction(double d[3]) {
    double n2;
    do {
        for (int k = 0; k < 3; ++k) d[k] = normal();
        n2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
    } while (n2 < 1e-12);
    const double inv = 1.0 / std::sqrt(n2);
    for (int k = 0; k < 3; ++k) d[k] *= inv;
}

}  // namespace rpf::data
