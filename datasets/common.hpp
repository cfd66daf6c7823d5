// Core data types of rpf::data: part meshes / point sets as read from files, objects, the error
// type that names file + object + problem, the warning sink, the seeded RNG, and the object
// validation used by every reader (NaN/Inf, empty parts, bad faces, part-count limits).
#pragma once
#include <cstdint>
#include <functional>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

#include "host/error.hpp"

namespace rpf::data {

constexpr int kMaxParts = 64;          // official max_parts (padding width of per-part arrays)
constexpr int kNumPoints = 5000;       // official num_points_to_sample (per object)
constexpr int kMinPointsPerPart = 20;  // official min_points_per_part

// Every data problem: what() is "<file>: <object>: <problem>" (parts that are empty omitted).
// An rpf::Error, so that callers that catch rpf::Error (the commands, the C API, "validation
// skipped") see data problems too.
struct DataError : Error {
    DataError(std::string file, std::string object, std::string problem);
    std::string file, object, problem;
};

// What a reader does with an object that fails validation (--on-bad-object).
enum class OnBad { Fail, Skip };
OnBad parse_on_bad(const std::string& s);  // "fail" | "skip"

// Warnings (skipped objects, degenerate faces, ...). Default sink: one line on stderr.
using WarningSink = std::function<void(const std::string&)>;
void set_warning_sink(WarningSink sink);  // nullptr restores the default
void warn(const std::string& msg);

// One part as stored: vertices in the file's frame (the assembled pose for datasets).
struct PartMesh {
    std::string name;             // "part_000", "0", or the file name
    std::vector<float> vertices;  // (n, 3)
    std::vector<int32_t> faces;   // (m, 3) triangles; empty = point-only part
    std::vector<float> normals;   // (n, 3) per-vertex normals, or empty
    size_t num_vertices() const { return vertices.size() / 3; }
    size_t num_faces() const { return faces.size() / 3; }
    bool has_faces() const { return !faces.empty(); }
};

struct ObjectData {
    std::string dataset;  // dataset name ("partnet")
    std::string key;      // "<name>/<object>/<frag>", or a label for assemble input
    std::string source;   // file the object came from (HDF5 file or folder)
    std::vector<PartMesh> parts;
    // Official rule: the object is sampled as a point cloud if ANY part has no faces.
    bool is_mesh() const;
};

// Throws DataError (naming obj.source and obj.key) when the object cannot be used:
// part count outside [2, max_parts], a part without vertices, NaN/Inf in vertices or normals,
// normals of the wrong length, face indices out of range, or a mesh part whose faces are all
// degenerate (zero area). Returns the number of degenerate (zero-area) faces, which are legal
// (they get zero sampling weight, as in the official code).
size_t validate_object(const ObjectData& obj, int max_parts = kMaxParts);

// Seeded random numbers. All draws in rpf::data come from one of these; derive_seed gives
// independent streams per (seed, epoch, index) so results do not depend on thread count.
uint64_t derive_seed(uint64_t seed, uint64_t a, uint64_t b = 0);

class Rng {
public:
    explicit Rng(uint64_t seed) : eng_(seed) {}
    double uniform() { return double(eng_() >> 11) * (1.0 / 9007199254740992.0); }  // [0, 1)
    double uniform(double lo, double hi) { return lo + (hi - lo) * uniform(); }
    uint64_t below(uint64_t n);  // uniform integer in [0, n)
    double normal();
    // Uniform random rotation (Shoemake quaternion), row-major 3x3, det +1.
    void rotation(double R[9]);
    // Uniform random unit vector.
    void direction(double d[3]);
    template <typename T>
    void shuffle(std::vector<T>& v) {
        for (size_t i = v.size(); i > 1; --i) std::swap(v[i - 1], v[below(i)]);
    }
    std::mt19937_64& engine() { return eng_; }

private:
    std::mt19937_64 eng_;
};

}  // namespace rpf::data
