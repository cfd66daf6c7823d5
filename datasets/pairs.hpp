// Registration pairs that look like real depth scans (issue 15): two views of one mesh, each a
// z-buffer render from its own camera (a visible-surface cut, not a random share of points),
// with depth noise along the camera rays, outliers (flying pixels and clutter) and normals
// estimated from the scan itself; the overlap of the two views is steered by the angle between
// the cameras. Each scan exists in its own camera frame (unposed, the input of `rpf register`)
// and in the object frame (the assembled pose of the official layouts).
//
// Units: the mesh is first centred on its bounding-box centre and scaled so that its
// bounding-box diagonal is 1. Every length option (noise, outlier distance, camera distance) is
// in these units, i.e. a fraction of the object's diagonal, and so are the stored coordinates.
// Camera frame: OpenCV axes (x right, y down, z forward), the sensor at the origin;
// x_cam = R (x_obj - c), row-major R whose rows are the camera axes in the object frame.
#pragma once
#include <array>
#include <memory>
#include <string>
#include <vector>

#include "datasets/common.hpp"
#include "datasets/normals.hpp"  // estimate_normals

namespace rpf::data {

// Centres the mesh on its bounding-box centre and scales it to a unit bounding-box diagonal.
// Throws DataError naming `source` for a mesh without faces or with a zero diagonal.
PartMesh normalize_to_unit_diagonal(const PartMesh& mesh, const std::string& source = "");

// Exact Euclidean distance from a point to a triangle mesh: a k-d tree over the triangle
// centroids gives a first triangle and so an upper bound u; every triangle whose centroid lies
// within u + (largest centroid-to-vertex distance) is then checked exactly.
class MeshDistance {
public:
    explicit MeshDistance(const PartMesh& mesh);
    ~MeshDistance();
    MeshDistance(const MeshDistance&) = delete;
    MeshDistance& operator=(const MeshDistance&) = delete;
    double operator()(const double p[3]) const;

private:
    struct Impl;
    std::unique_ptr<Impl> impl_;
};

// Distance from a point to one triangle (a, b, c), exact (Ericson's closest-point regions).
double point_triangle_distance(const double p[3], const double a[3], const double b[3],
                               const double c[3]);

struct Camera {
    std::array<double, 9> R{1, 0, 0, 0, 1, 0, 0, 0, 1};  // rows: camera x, y, z axes (object frame)
    std::array<double, 3> c{0, 0, 0};                    // centre (object frame)
    double focal = 1;                                    // pixels
    int size = 256;  // square image, principal point at the centre
    // A camera at `eye` looking at `target`, rolled by `roll` radians about its view axis, whose
    // field of view just holds a sphere of radius `radius` around `target`.
    static Camera look_at(const double eye[3], const double target[3], double roll, double radius,
                          int size);
    void to_camera(const double x[3], double y[3]) const;  // object -> camera frame
    void to_object(const double y[3], double x[3]) const;  // camera -> object frame
};

// Two-sided z-buffer of a triangle mesh (no back-face culling, so open surfaces show both
// sides): per pixel the camera-z depth at the pixel centre (+inf if empty) and the face seen.
struct DepthImage {
    int size = 0;
    std::vector<float> depth;   // size*size, row-major (v, u)
    std::vector<int32_t> face;  // -1 if empty
};
DepthImage render_depth(const PartMesh& mesh, const Camera& cam);

// Surface points used to measure what a camera sees: area-uniform samples with their faces.
struct SurfaceSamples {
    std::vector<double> points;  // (K, 3)
    std::vector<int32_t> face;   // (K,)
};
SurfaceSamples sample_surface(const PartMesh& mesh, int count, Rng& rng);

// 1 per sample that the camera sees: the z-buffer shows the sample's own face at its pixel, or a
// face whose plane passes through the sample within a quarter of that face's depth change
// across one pixel (absorbs the creases of tessellated smooth surfaces). The share of ones
// estimates the visible share of the surface area.
std::vector<uint8_t> visible_samples(const PartMesh& mesh, const Camera& cam, const DepthImage& img,
                                     const SurfaceSamples& s);

// Inclusive range of a per-scan or per-pair draw.
struct Range {
    double lo = 0, hi = 0;
};
// "a" or "a,b" -> Range; throws rpf::Error naming `what` if malformed or a > b.
Range parse_range(const std::string& text, const std::string& what);

struct ScanOptions {
    int points = 2048;                // points per scan (inliers + outliers)
    double noise = 0.01;              // std of the depth error along each camera ray (diagonals)
    Range outliers{0.05, 0.40};       // share of outlier points per scan, drawn U(lo, hi)
    double outlier_distance = 0.02;   // every outlier lies farther than this from the surface
    Range distance{1.5, 3.0};         // camera-to-centre distance (diagonals), drawn U(lo, hi)
    Range coverage{0.20, 0.55};       // accepted visible share of the surface per view
    Range overlap{0.30, 0.90};        // target overlap per pair, drawn U(lo, hi)
    double overlap_tolerance = 0.03;  // accepted |overlap - target|
    int image = 256;                  // depth image side (pixels)
    int normal_k = 16;                // neighbours of the normal estimate
    int visibility_samples = 8000;    // surface samples that measure coverage and overlap
    int max_attempts = 60;            // view draws before a mesh is given up
    // Throws rpf::Error naming the option when a value is out of its range.
    void validate() const;
};

struct Scan {
    Camera camera;
    PartMesh camera_frame;         // points + estimated normals, camera frame
    PartMesh object_frame;         // the same points in the object frame (assembled pose)
    std::vector<uint8_t> outlier;  // 1 for each outlier point
    double coverage = 0;           // visible share of the surface area
    double outlier_share = 0;      // outliers / points
};

struct ScanPair {
    Scan target, source;  // part_000 (anchor) and part_001
    double overlap = 0;   // |V_t and V_s| / min(|V_t|, |V_s|), by surface area
    double overlap_target = 0;
    // Ground truth of `rpf register`: the rigid motion of the source's camera-frame points onto
    // the target's camera frame, row vectors: y = x R^T + t.
    std::array<double, 9> R{};
    std::array<double, 3> t{};
    ObjectData object() const;  // the two scans in the object frame, official layout
};

// Visible-surface overlap of two views, measured on the same surface samples.
double view_overlap(const std::vector<uint8_t>& a, const std::vector<uint8_t>& b);

// One scan of `mesh` (unit diagonal) from `cam`, with `outlier_share` of its points outliers.
Scan make_scan(const PartMesh& mesh, const MeshDistance& dist, const Camera& cam,
               const ScanOptions& opt, double outlier_share, Rng& rng);

// Two scans of a unit-diagonal mesh with an overlap near a target drawn from opt.overlap and
// coverages within opt.coverage. Throws DataError naming `source` if no such views are found in
// opt.max_attempts draws (e.g. a flat or tiny mesh).
ScanPair make_scan_pair(const PartMesh& mesh, const ScanOptions& opt, Rng& rng,
                        const std::string& source = "");

// The split BY MESH of `rpf data gen pairs`: which of n meshes give validation pairs.
// round(fraction * n) of them, at least 1 and at most n - 1 when fraction > 0 and n > 1, chosen
// by a shuffle seeded from `seed`; throws rpf::Error if fraction is outside [0, 1].
std::vector<uint8_t> choose_val_meshes(size_t n, double fraction, uint64_t seed);

// The unposed scans as `rpf register` and the classical baseline read them:
// <dir>/<object>/<frag>/target.ply and source.ply (points and estimated normals, each in its own
// camera frame) and pair.json (ground truth and measured properties); <dir>/index.json lists
// every pair: {"units", "convention", "pairs": [{"key", "split", "mesh", "target", "source",
// "R", "t", "overlap", "overlap_target", "coverage": [t, s], "outlier_share": [t, s],
// "camera_distance": [t, s]}]} (paths relative to <dir>). Built in a temporary folder that
// finish() renames to <dir>; without finish() nothing is left.
class ScanFolderWriter {
public:
    ScanFolderWriter(std::string dir, bool overwrite);
    ~ScanFolderWriter();
    void add(const std::string& key, const std::string& split, const std::string& mesh,
             const ScanPair& pair);
    void finish();

private:
    std::string final_, tmp_;
    bool overwrite_, finished_ = false;
    std::vector<std::string> entries_;  // JSON text per pair
};

}  // namespace rpf::data
