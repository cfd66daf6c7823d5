// Depth-scan registration pairs (see pairs.hpp): unit-diagonal normalisation, exact point-mesh
// distance, a two-sided z-buffer, visibility of surface samples, PCA normals, scans with depth
// noise and outliers, and the pair search that steers the overlap by the angle between cameras.
#include "datasets/pairs.hpp"

#include <flann/flann.hpp>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <limits>
#include <numeric>
#include <sstream>
#include <stdexcept>

#include "datasets/mesh_io.hpp"
#include "datasets/normals.hpp"
#include "host/file_io.hpp"

namespace rpf::data {

namespace {

using V3 = std::array<double, 3>;

V3 sub(const double a[3], const double b[3]) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
double dot3(const double a[3], const double b[3]) {
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}
V3 cross3(const double a[3], const double b[3]) {
    return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}
double norm3(const double a[3]) { return std::sqrt(dot3(a, a)); }
V3 normalized(V3 a) {
    const double n = norm3(a.data());
    return {a[0] / n, a[1] / n, a[2] / n};
}
V3 vertex(const PartMesh& m, int32_t i) {
    return {double(m.vertices[3 * size_t(i)]), double(m.vertices[3 * size_t(i) + 1]),
            double(m.vertices[3 * size_t(i) + 2])};
}
// Face f's corners.
void corners(const PartMesh& m, size_t f, V3& a, V3& b, V3& c) {
    a = vertex(m, m.faces[3 * f]);
    b = vertex(m, m.faces[3 * f + 1]);
    c = vertex(m, m.faces[3 * f + 2]);
}
// Unnormalised normal of face f and its plane offset n.a.
V3 face_normal(const PartMesh& m, size_t f, double& offset) {
    V3 a, b, c;
    corners(m, f, a, b, c);
    const V3 ab = sub(b.data(), a.data()), ac = sub(c.data(), a.data());
    V3 n = cross3(ab.data(), ac.data());
    offset = dot3(n.data(), a.data());
    return n;
}

// Object-frame direction of the ray through the centre of pixel (u, v) (camera z component 1).
V3 pixel_ray(const Camera& cam, int u, int v) {
    const double h = 0.5 * cam.size;
    const double dc[3] = {(u + 0.5 - h) / cam.focal, (v + 0.5 - h) / cam.focal, 1.0};
    const auto& R = cam.R;
    return {R[0] * dc[0] + R[3] * dc[1] + R[6] * dc[2], R[1] * dc[0] + R[4] * dc[1] + R[7] * dc[2],
            R[2] * dc[0] + R[5] * dc[1] + R[8] * dc[2]};
}

// Ray parameter s of the hit of c + s d with face f's plane (s = camera z, as d has z = 1);
// NaN if the ray is parallel to the plane.
double plane_hit(const PartMesh& m, size_t f, const Camera& cam, const V3& d) {
    double off;
    const V3 n = face_normal(m, f, off);
    const double nd = dot3(n.data(), d.data());
    if (std::abs(nd) <= 1e-12 * norm3(n.data()) * norm3(d.data()))
        return std::numeric_limits<double>::quiet_NaN();
    return (off - dot3(n.data(), cam.c.data())) / nd;
}

void check(bool ok, const std::string& msg) {
    if (!ok) throw Error(msg);
}

}  // namespace

// ------------------------------------------------------------------ normalisation, distance
PartMesh normalize_to_unit_diagonal(const PartMesh& mesh, const std::string& source) {
    if (!mesh.has_faces())
        throw DataError(source, "", "pairs: needs a triangle mesh (this file has no faces)");
    const double diag = bbox_diagonal(mesh.vertices);
    if (!(diag > 0) || !std::isfinite(diag))
        throw DataError(source, "", "pairs: the mesh has a zero or invalid extent");
    double lo[3], hi[3];
    bbox(mesh.vertices, lo, hi);
    PartMesh out = mesh;
    out.normals.clear();
    for (size_t i = 0; i < out.vertices.size(); i += 3)
        for (int q = 0; q < 3; ++q)
            out.vertices[i + size_t(q)] =
                float((double(mesh.vertices[i + size_t(q)]) - 0.5 * (lo[q] + hi[q])) / diag);
    return out;
}

double point_triangle_distance(const double p[3], const double a[3], const double b[3],
                               const double c[3]) {
    // Closest point by Voronoi regions (Ericson, Real-Time Collision Detection, 5.1.5).
    const V3 ab = sub(b, a), ac = sub(c, a), ap = sub(p, a);
    auto dist_to = [&](const V3& q) {
        const V3 d = sub(p, q.data());
        return norm3(d.data());
    };
    const double d1 = dot3(ab.data(), ap.data()), d2 = dot3(ac.data(), ap.data());
    if (d1 <= 0 && d2 <= 0) return dist_to({a[0], a[1], a[2]});
    const V3 bp = sub(p, b);
    const double d3 = dot3(ab.data(), bp.data()), d4 = dot3(ac.data(), bp.data());
    if (d3 >= 0 && d4 <= d3) return dist_to({b[0], b[1], b[2]});
    const double vc = d1 * d4 - d3 * d2;
    if (vc <= 0 && d1 >= 0 && d3 <= 0) {
        const double v = d1 / (d1 - d3);
        return dist_to({a[0] + v * ab[0], a[1] + v * ab[1], a[2] + v * ab[2]});
    }
    const V3 cp = sub(p, c);
    const double d5 = dot3(ab.data(), cp.data()), d6 = dot3(ac.data(), cp.data());
    if (d6 >= 0 && d5 <= d6) return dist_to({c[0], c[1], c[2]});
    const double vb = d5 * d2 - d1 * d6;
    if (vb <= 0 && d2 >= 0 && d6 <= 0) {
        const double w = d2 / (d2 - d6);
        return dist_to({a[0] + w * ac[0], a[1] + w * ac[1], a[2] + w * ac[2]});
    }
    const double va = d3 * d6 - d5 * d4;
    if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) {
        const double w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return dist_to(
            {b[0] + w * (c[0] - b[0]), b[1] + w * (c[1] - b[1]), b[2] + w * (c[2] - b[2])});
    }
    const double den = va + vb + vc;
    if (!(std::abs(den) > 0))
        return std::min({dist_to({a[0], a[1], a[2]}), dist_to({b[0], b[1], b[2]}),
                         dist_to({c[0], c[1], c[2]})});
    const double v = vb / den, w = vc / den;
    return dist_to(
        {a[0] + ab[0] * v + ac[0] * w, a[1] + ab[1] * v + ac[1] * w, a[2] + ab[2] * v + ac[2] * w});
}

struct MeshDistance::Impl {
    using Tree = flann::Index<flann::L2_Simple<float>>;
    std::vector<double> tri;      // (F, 9)
    std::vector<float> centroid;  // (F, 3)
    double rmax = 0;              // largest centroid-to-corner distance
    std::unique_ptr<Tree> tree;
    double exact(size_t f, const double p[3]) const {
        return point_triangle_distance(p, &tri[9 * f], &tri[9 * f + 3], &tri[9 * f + 6]);
    }
};

MeshDistance::MeshDistance(const PartMesh& mesh) : impl_(std::make_unique<Impl>()) {
    if (!mesh.has_faces()) throw Error("MeshDistance: the mesh has no faces");
    const size_t F = mesh.num_faces();
    impl_->tri.resize(9 * F);
    impl_->centroid.resize(3 * F);
    for (size_t f = 0; f < F; ++f) {
        V3 c[3];
        corners(mesh, f, c[0], c[1], c[2]);
        for (int k = 0; k < 3; ++k)
            for (int q = 0; q < 3; ++q)
                impl_->tri[9 * f + 3 * size_t(k) + size_t(q)] = c[k][size_t(q)];
        V3 g;
        for (int q = 0; q < 3; ++q) {
            g[size_t(q)] = (c[0][size_t(q)] + c[1][size_t(q)] + c[2][size_t(q)]) / 3;
            impl_->centroid[3 * f + size_t(q)] = float(g[size_t(q)]);
        }
        for (int k = 0; k < 3; ++k) {
            const V3 d = sub(c[k].data(), g.data());
            impl_->rmax = std::max(impl_->rmax, norm3(d.data()));
        }
    }
    impl_->rmax += 1e-6;  // the centroids are stored as floats
    flann::Matrix<float> pts(impl_->centroid.data(), F, 3);
    impl_->tree = std::make_unique<Impl::Tree>(pts, flann::KDTreeSingleIndexParams(10));
    impl_->tree->buildIndex();
}

MeshDistance::~MeshDistance() = default;

double MeshDistance::operator()(const double p[3]) const {
    float q[3] = {float(p[0]), float(p[1]), float(p[2])};
    flann::Matrix<float> qm(q, 1, 3);
    std::vector<std::vector<size_t>> idx;
    std::vector<std::vector<float>> d2;
    impl_->tree->knnSearch(qm, idx, d2, 1, flann::SearchParams(flann::FLANN_CHECKS_UNLIMITED));
    double best = impl_->exact(idx[0][0], p);
    const double r = best + impl_->rmax + 1e-6;
    impl_->tree->radiusSearch(qm, idx, d2, float(r * r),
                              flann::SearchParams(flann::FLANN_CHECKS_UNLIMITED));
    for (size_t f : idx[0]) best = std::min(best, impl_->exact(f, p));
    return best;
}

// ------------------------------------------------------------------ camera, z-buffer
Camera Camera::look_at(const double eye[3], const double target[3], double roll, double radius,
                       int size) {
    Camera cam;
    cam.size = size;
    cam.c = {eye[0], eye[1], eye[2]};
    const V3 z = normalized(sub(target, eye));
    // any axis perpendicular to z, then rolled
    const V3 ref = std::abs(z[0]) < 0.9 ? V3{1, 0, 0} : V3{0, 1, 0};
    const V3 x0 = normalized(cross3(ref.data(), z.data()));
    const V3 y0 = cross3(z.data(), x0.data());
    const double cr = std::cos(roll), sr = std::sin(roll);
    V3 x, y;
    for (int q = 0; q < 3; ++q) {
        x[size_t(q)] = cr * x0[size_t(q)] + sr * y0[size_t(q)];
        y[size_t(q)] = -sr * x0[size_t(q)] + cr * y0[size_t(q)];
    }
    cam.R = {x[0], x[1], x[2], y[0], y[1], y[2], z[0], z[1], z[2]};  // y = z cross x: right-handed
    const V3 d = sub(target, eye);
    const double D = norm3(d.data());
    const double half = std::asin(std::min(radius / D, 0.99)) * 1.05;
    cam.focal = 0.5 * size / std::tan(half);
    return cam;
}

void Camera::to_camera(const double x[3], double y[3]) const {
    const V3 d = sub(x, c.data());
    for (int r = 0; r < 3; ++r)
        y[r] = R[3 * size_t(r)] * d[0] + R[3 * size_t(r) + 1] * d[1] + R[3 * size_t(r) + 2] * d[2];
}

void Camera::to_object(const double y[3], double x[3]) const {
    for (int q = 0; q < 3; ++q)
        x[q] =
            R[size_t(q)] * y[0] + R[3 + size_t(q)] * y[1] + R[6 + size_t(q)] * y[2] + c[size_t(q)];
}

DepthImage render_depth(const PartMesh& mesh, const Camera& cam) {
    DepthImage img;
    img.size = cam.size;
    const size_t S = size_t(cam.size);
    img.depth.assign(S * S, std::numeric_limits<float>::infinity());
    img.face.assign(S * S, -1);
    const size_t nv = mesh.num_vertices();
    std::vector<double> su(nv), sv(nv), sz(nv);  // screen coordinates and camera z
    const double h = 0.5 * cam.size;
    for (size_t i = 0; i < nv; ++i) {
        const double x[3] = {mesh.vertices[3 * i], mesh.vertices[3 * i + 1],
                             mesh.vertices[3 * i + 2]};
        double y[3];
        cam.to_camera(x, y);
        sz[i] = y[2];
        su[i] = y[2] > 0 ? cam.focal * y[0] / y[2] + h : 0;
        sv[i] = y[2] > 0 ? cam.focal * y[1] / y[2] + h : 0;
    }
    for (size_t f = 0; f < mesh.num_faces(); ++f) {
        const int32_t i0 = mesh.faces[3 * f], i1 = mesh.faces[3 * f + 1],
                      i2 = mesh.faces[3 * f + 2];
        if (sz[size_t(i0)] <= 1e-9 || sz[size_t(i1)] <= 1e-9 || sz[size_t(i2)] <= 1e-9)
            continue;  // behind the camera
        const double u0 = su[size_t(i0)], v0 = sv[size_t(i0)], u1 = su[size_t(i1)],
                     v1 = sv[size_t(i1)];
        const double u2 = su[size_t(i2)], v2 = sv[size_t(i2)];
        const double area = (u1 - u0) * (v2 - v0) - (u2 - u0) * (v1 - v0);
        if (!(std::abs(area) > 1e-14)) continue;
        const int umin = std::max(0, int(std::ceil(std::min({u0, u1, u2}) - 0.5)));
        const int umax = std::min(cam.size - 1, int(std::floor(std::max({u0, u1, u2}) - 0.5)));
        const int vmin = std::max(0, int(std::ceil(std::min({v0, v1, v2}) - 0.5)));
        const int vmax = std::min(cam.size - 1, int(std::floor(std::max({v0, v1, v2}) - 0.5)));
        const double iz0 = 1 / sz[size_t(i0)], iz1 = 1 / sz[size_t(i1)], iz2 = 1 / sz[size_t(i2)];
        for (int v = vmin; v <= vmax; ++v)
            for (int u = umin; u <= umax; ++u) {
                const double pu = u + 0.5, pv = v + 0.5;
                // barycentric weights (edge functions), same sign as `area` inside
                const double w0 = ((u1 - pu) * (v2 - pv) - (u2 - pu) * (v1 - pv)) / area;
                const double w1 = ((u2 - pu) * (v0 - pv) - (u0 - pu) * (v2 - pv)) / area;
                const double w2 = 1 - w0 - w1;
                if (w0 < 0 || w1 < 0 || w2 < 0) continue;
                const double z = 1 / (w0 * iz0 + w1 * iz1 + w2 * iz2);  // perspective-correct depth
                const size_t k = size_t(v) * S + size_t(u);
                if (z < img.depth[k]) {
                    img.depth[k] = float(z);
                    img.face[k] = int32_t(f);
                }
            }
    }
    return img;
}

SurfaceSamples sample_surface(const PartMesh& mesh, int count, Rng& rng) {
    std::vector<double> cdf(mesh.num_faces());
    double total = 0;
    for (size_t f = 0; f < mesh.num_faces(); ++f) {
        double off;
        const V3 n = face_normal(mesh, f, off);
        total += 0.5 * norm3(n.data());
        cdf[f] = total;
    }
    if (!(total > 0)) throw Error("sample_surface: the mesh has zero area");
    SurfaceSamples s;
    s.points.resize(3 * size_t(count));
    s.face.resize(size_t(count));
    for (int i = 0; i < count; ++i) {
        const double r = rng.uniform() * total;
        size_t f = size_t(std::upper_bound(cdf.begin(), cdf.end(), r) - cdf.begin());
        f = std::min(f, cdf.size() - 1);
        while (f > 0 && cdf[f] == cdf[f - 1]) --f;  // never a zero-area face
        V3 a, b, c;
        corners(mesh, f, a, b, c);
        double r1 = std::sqrt(rng.uniform()), r2 = rng.uniform();
        for (int q = 0; q < 3; ++q)
            s.points[3 * size_t(i) + size_t(q)] =
                (1 - r1) * a[size_t(q)] + r1 * (1 - r2) * b[size_t(q)] + r1 * r2 * c[size_t(q)];
        s.face[size_t(i)] = int32_t(f);
    }
    return s;
}

std::vector<uint8_t> visible_samples(const PartMesh& mesh, const Camera& cam, const DepthImage& img,
                                     const SurfaceSamples& s) {
    const size_t K = s.face.size();
    std::vector<uint8_t> vis(K, 0);
    const double h = 0.5 * cam.size;
    for (size_t i = 0; i < K; ++i) {
        double y[3];
        cam.to_camera(&s.points[3 * i], y);
        if (y[2] <= 0) continue;
        const double u = cam.focal * y[0] / y[2] + h, v = cam.focal * y[1] / y[2] + h;
        if (!(u >= 0 && v >= 0 && u < cam.size && v < cam.size)) continue;
        const int iu = int(u), iv = int(v);
        const size_t k = size_t(iv) * size_t(cam.size) + size_t(iu);
        if (img.face[k] < 0) continue;
        if (img.face[k] == s.face[i]) {  // the sample's own face is what the pixel shows
            vis[i] = 1;
            continue;
        }
        // Else the face shown there must pass through the sample: the depth of that face's plane
        // along the sample's own ray, within a quarter of the depth change across one pixel of
        // that face (footprint * (1 + tan theta)), which absorbs the creases of a tessellated
        // smooth surface even at grazing angles.
        double off;
        const V3 n = face_normal(mesh, size_t(img.face[k]), off);
        const V3 d = sub(&s.points[3 * i], cam.c.data());
        const double nd = dot3(n.data(), d.data()), nn = norm3(n.data()), dn = norm3(d.data());
        if (!(std::abs(nd) > 1e-12 * nn * dn)) continue;
        const double t = (off - dot3(n.data(), cam.c.data())) / nd;  // 1 at the sample itself
        const double cos_t = std::abs(nd) / (nn * dn);
        const double tan_t = std::min(20.0, std::sqrt(std::max(0.0, 1 - cos_t * cos_t)) / cos_t);
        const double footprint = y[2] / cam.focal;
        if (std::abs(t - 1) * y[2] <= 0.25 * footprint * (1 + tan_t) + 1e-9) vis[i] = 1;
    }
    return vis;
}

// ------------------------------------------------------------------ options
Range parse_range(const std::string& text, const std::string& what) {
    Range r;
    std::string a = text, b;
    const size_t comma = text.find(',');
    if (comma != std::string::npos) {
        a = text.substr(0, comma);
        b = text.substr(comma + 1);
    }
    auto num = [&](const std::string& s) {
        size_t used = 0;
        double v = 0;
        try {
            v = std::stod(s, &used);
        } catch (const std::exception&) {
            used = 0;
        }
        if (used == 0 || used != s.size() || !std::isfinite(v))
            throw Error(what + ": '" + text + "' is not a number or a range 'MIN,MAX'");
        return v;
    };
    r.lo = num(a);
    r.hi = b.empty() && comma == std::string::npos ? r.lo : num(b);
    if (r.lo > r.hi) throw Error(what + ": MIN > MAX in '" + text + "'");
    return r;
}

void ScanOptions::validate() const {
    auto in = [](const Range& r, double lo, double hi) {
        return r.lo >= lo && r.hi <= hi && r.lo <= r.hi;
    };
    auto show = [](const Range& r) {
        std::ostringstream s;
        s << r.lo << "," << r.hi;
        return s.str();
    };
    check(points >= 64 && points <= 1000000,
          "--points must be in [64, 1000000] (got " + std::to_string(points) + ")");
    check(noise >= 0 && noise <= 0.1,
          "--noise must be in [0, 0.1] diagonals (got " + std::to_string(noise) + ")");
    check(in(outliers, 0, 0.9), "--outliers must lie in [0, 0.9] (got " + show(outliers) + ")");
    check(outlier_distance > 0 && outlier_distance <= 0.25,
          "--outlier-distance must be in (0, 0.25] diagonals (got " +
              std::to_string(outlier_distance) + ")");
    check(in(distance, 0.75, 20),
          "--distance must lie in [0.75, 20] diagonals, outside the object (got " + show(distance) +
              ")");
    check(in(coverage, 0, 1) && coverage.hi > 0,
          "--coverage must lie in [0, 1] with MAX > 0 (got " + show(coverage) + ")");
    check(in(overlap, 0, 1) && overlap.hi > 0,
          "--overlap must lie in [0, 1] with MAX > 0 (got " + show(overlap) + ")");
    check(overlap_tolerance > 0 && overlap_tolerance <= 0.5,
          "overlap tolerance must be in (0, 0.5]");
    check(image >= 64 && image <= 4096,
          "--image must be in [64, 4096] pixels (got " + std::to_string(image) + ")");
    check(normal_k >= 3 && normal_k <= 100,
          "--normal-k must be in [3, 100] (got " + std::to_string(normal_k) + ")");
    check(visibility_samples >= 100, "visibility samples must be at least 100");
    check(max_attempts >= 1, "max attempts must be at least 1");
}

// ------------------------------------------------------------------ scans and pairs
double view_overlap(const std::vector<uint8_t>& a, const std::vector<uint8_t>& b) {
    size_t na = 0, nb = 0, both = 0;
    for (size_t i = 0; i < a.size(); ++i) {
        na += a[i];
        nb += b[i];
        both += a[i] & b[i];
    }
    const size_t m = std::min(na, nb);
    return m ? double(both) / double(m) : 0.0;
}

Scan make_scan(const PartMesh& mesh, const MeshDistance& dist, const Camera& cam,
               const ScanOptions& opt, double outlier_share, Rng& rng) {
    const DepthImage img = render_depth(mesh, cam);
    std::vector<size_t> pix;
    for (size_t k = 0; k < img.face.size(); ++k)
        if (img.face[k] >= 0) pix.push_back(k);
    if (pix.empty()) throw DataError("", "", "pairs: the camera sees nothing");
    const int n_out = int(std::lround(outlier_share * opt.points));
    const int n_in = opt.points - n_out;
    const int S = cam.size;
    // the surface point seen at pixel k (exact ray-plane hit of the face drawn there)
    auto hit = [&](size_t k, V3& p, V3& d) {
        const int u = int(k % size_t(S)), v = int(k / size_t(S));
        d = pixel_ray(cam, u, v);
        double s = plane_hit(mesh, size_t(img.face[k]), cam, d);
        if (std::isnan(s)) s = img.depth[k];
        for (int q = 0; q < 3; ++q) p[size_t(q)] = cam.c[size_t(q)] + s * d[size_t(q)];
        d = normalized(d);
    };
    std::vector<double> pts;
    pts.reserve(3 * size_t(opt.points));
    std::vector<uint8_t> outlier;
    // inliers: distinct pixels where possible (partial Fisher-Yates), else repeats
    for (int i = 0; i < n_in; ++i) {
        size_t k;
        if (size_t(i) < pix.size()) {
            std::swap(pix[size_t(i)], pix[size_t(i) + size_t(rng.below(pix.size() - size_t(i)))]);
            k = pix[size_t(i)];
        } else {
            k = pix[size_t(rng.below(pix.size()))];
        }
        V3 p, d;
        hit(k, p, d);
        const double e = opt.noise * rng.normal();
        for (int q = 0; q < 3; ++q) pts.push_back(p[size_t(q)] + e * d[size_t(q)]);
        outlier.push_back(0);
    }
    // outliers: flying pixels (along a ray, off the surface) and clutter (uniform in the
    // scan's box grown by 10 % of its diagonal), each farther than outlier_distance from the mesh
    std::vector<float> seen;
    seen.reserve(3 * pix.size());
    for (size_t k : pix) {
        V3 p, d;
        hit(k, p, d);
        for (int q = 0; q < 3; ++q) seen.push_back(float(p[size_t(q)]));
    }
    double lo[3], hi[3];
    bbox(seen, lo, hi);
    const double grow = 0.1 * bbox_diagonal(seen);
    int made = 0;
    for (long tries = 0; made < n_out; ++tries) {
        if (tries > 200L * n_out + 1000)
            throw DataError(
                "", "",
                "pairs: could not place outliers farther than --outlier-distance from the surface");
        double x[3];
        if (rng.uniform() < 0.5) {
            V3 p, d;
            hit(pix[size_t(rng.below(pix.size()))], p, d);
            const double off =
                (rng.uniform() < 0.5 ? -1 : 1) * rng.uniform(opt.outlier_distance, 0.3);
            for (int q = 0; q < 3; ++q) x[q] = p[size_t(q)] + off * d[size_t(q)];
        } else {
            for (int q = 0; q < 3; ++q) x[q] = rng.uniform(lo[q] - grow, hi[q] + grow);
        }
        if (dist(x) <= opt.outlier_distance) continue;
        pts.insert(pts.end(), x, x + 3);
        outlier.push_back(1);
        ++made;
    }
    // shuffle inliers and outliers together
    std::vector<size_t> order(outlier.size());
    std::iota(order.begin(), order.end(), size_t(0));
    rng.shuffle(order);
    Scan s;
    s.camera = cam;
    s.outlier.resize(order.size());
    std::vector<float> cam_xyz(3 * order.size()), obj_xyz(3 * order.size());
    for (size_t j = 0; j < order.size(); ++j) {
        const size_t i = order[j];
        s.outlier[j] = outlier[i];
        double y[3];
        cam.to_camera(&pts[3 * i], y);
        for (int q = 0; q < 3; ++q) {
            cam_xyz[3 * j + size_t(q)] = float(y[q]);
            obj_xyz[3 * j + size_t(q)] = float(pts[3 * i + size_t(q)]);
        }
    }
    const double origin[3] = {0, 0, 0};
    std::vector<float> cam_n = estimate_normals(cam_xyz, opt.normal_k, origin);
    std::vector<float> obj_n(cam_n.size());
    for (size_t j = 0; j < order.size(); ++j) {
        const double n[3] = {cam_n[3 * j], cam_n[3 * j + 1], cam_n[3 * j + 2]};
        for (int q = 0; q < 3; ++q)
            obj_n[3 * j + size_t(q)] = float(cam.R[size_t(q)] * n[0] + cam.R[3 + size_t(q)] * n[1] +
                                             cam.R[6 + size_t(q)] * n[2]);
    }
    s.camera_frame.vertices = std::move(cam_xyz);
    s.camera_frame.normals = std::move(cam_n);
    s.object_frame.vertices = std::move(obj_xyz);
    s.object_frame.normals = std::move(obj_n);
    s.outlier_share = double(n_out) / double(opt.points);
    return s;
}

ObjectData ScanPair::object() const {
    ObjectData o;
    o.parts = {target.object_frame, source.object_frame};
    o.parts[0].name = "part_000";
    o.parts[1].name = "part_001";
    return o;
}

ScanPair make_scan_pair(const PartMesh& mesh, const ScanOptions& opt, Rng& rng,
                        const std::string& source) {
    opt.validate();
    if (!mesh.has_faces())
        throw DataError(source, "", "pairs: needs a triangle mesh (this file has no faces)");
    const MeshDistance dist(mesh);
    const SurfaceSamples samples = sample_surface(mesh, opt.visibility_samples, rng);
    double radius = 0;
    for (size_t i = 0; i < mesh.vertices.size(); i += 3)
        radius = std::max(radius, std::sqrt(double(mesh.vertices[i]) * mesh.vertices[i] +
                                            double(mesh.vertices[i + 1]) * mesh.vertices[i + 1] +
                                            double(mesh.vertices[i + 2]) * mesh.vertices[i + 2]));
    const double origin[3] = {0, 0, 0};
    auto camera_at = [&](const V3& dir, double D, double roll) {
        const double eye[3] = {D * dir[0], D * dir[1], D * dir[2]};
        return Camera::look_at(eye, origin, roll, radius, opt.image);
    };
    auto coverage_ok = [&](double c) { return c >= opt.coverage.lo && c <= opt.coverage.hi; };
    auto share = [](const std::vector<uint8_t>& v) {
        return double(std::accumulate(v.begin(), v.end(), size_t(0))) / double(v.size());
    };
    const double target = rng.uniform(opt.overlap.lo, opt.overlap.hi);
    for (int attempt = 0; attempt < opt.max_attempts; ++attempt) {
        V3 da;
        rng.direction(da.data());
        const Camera ca =
            camera_at(da, rng.uniform(opt.distance.lo, opt.distance.hi), rng.uniform(0, 2 * M_PI));
        const std::vector<uint8_t> va = visible_samples(mesh, ca, render_depth(mesh, ca), samples);
        const double cov_a = share(va);
        if (!coverage_ok(cov_a)) continue;
        // a rotation axis perpendicular to the first view, the second camera's distance and roll
        V3 ax;
        do {
            rng.direction(ax.data());
            const double p = dot3(ax.data(), da.data());
            for (int q = 0; q < 3; ++q) ax[size_t(q)] -= p * da[size_t(q)];
        } while (norm3(ax.data()) < 1e-3);
        ax = normalized(ax);
        const V3 axd = cross3(ax.data(), da.data());
        const double Db = rng.uniform(opt.distance.lo, opt.distance.hi),
                     roll_b = rng.uniform(0, 2 * M_PI);
        // bisection on the angle between the views: overlap falls from ~1 at 0 toward 0 at pi
        double lo = 0, hi = M_PI, best_err = 1e9, best_ov = 0, best_cov = 0;
        Camera best_cam;
        for (int it = 0; it < 14; ++it) {
            const double a = 0.5 * (lo + hi);
            V3 db;
            for (int q = 0; q < 3; ++q)
                db[size_t(q)] = std::cos(a) * da[size_t(q)] + std::sin(a) * axd[size_t(q)];
            const Camera cb = camera_at(db, Db, roll_b);
            const std::vector<uint8_t> vb =
                visible_samples(mesh, cb, render_depth(mesh, cb), samples);
            const double ov = view_overlap(va, vb), cov_b = share(vb);
            if (coverage_ok(cov_b) && std::abs(ov - target) < best_err) {
                best_err = std::abs(ov - target);
                best_ov = ov;
                best_cov = cov_b;
                best_cam = cb;
            }
            if (best_err <= 0.5 * opt.overlap_tolerance) break;
            (ov > target ? lo : hi) = a;
        }
        if (best_err > opt.overlap_tolerance) continue;
        ScanPair pr;
        pr.overlap = best_ov;
        pr.overlap_target = target;
        pr.target =
            make_scan(mesh, dist, ca, opt, rng.uniform(opt.outliers.lo, opt.outliers.hi), rng);
        pr.source = make_scan(mesh, dist, best_cam, opt,
                              rng.uniform(opt.outliers.lo, opt.outliers.hi), rng);
        pr.target.coverage = cov_a;
        pr.source.coverage = best_cov;
        // source camera -> target camera: x_t = R_t (R_s^T x_s + c_s - c_t)
        const auto& Rt = ca.R;
        const auto& Rs = best_cam.R;
        for (int i = 0; i < 3; ++i)
            for (int j = 0; j < 3; ++j) {
                double v = 0;
                for (int k = 0; k < 3; ++k)
                    v += Rt[3 * size_t(i) + size_t(k)] * Rs[3 * size_t(j) + size_t(k)];
                pr.R[3 * size_t(i) + size_t(j)] = v;
            }
        const V3 dc = sub(best_cam.c.data(), ca.c.data());
        for (int i = 0; i < 3; ++i)
            pr.t[size_t(i)] = Rt[3 * size_t(i)] * dc[0] + Rt[3 * size_t(i) + 1] * dc[1] +
                              Rt[3 * size_t(i) + 2] * dc[2];
        return pr;
    }
    std::ostringstream msg;
    msg << "pairs: no two views with coverage in [" << opt.coverage.lo << ", " << opt.coverage.hi
        << "] and overlap " << target << " +- " << opt.overlap_tolerance << " in "
        << opt.max_attempts << " attempts";
    throw DataError(source, "", msg.str());
}

std::vector<uint8_t> choose_val_meshes(size_t n, double fraction, uint64_t seed) {
    check(fraction >= 0 && fraction <= 1, "--val-fraction must be in [0, 1]");
    std::vector<uint8_t> val(n, 0);
    if (!(fraction > 0) || n < 2) return val;
    std::vector<size_t> order(n);
    std::iota(order.begin(), order.end(), size_t(0));
    Rng rng(derive_seed(seed, 0x5917, 0));
    rng.shuffle(order);
    const size_t k = std::clamp(size_t(std::lround(fraction * double(n))), size_t(1), n - 1);
    for (size_t i = 0; i < k; ++i) val[order[i]] = 1;
    return val;
}

// ------------------------------------------------------------------ scan folder
namespace fs = std::filesystem;

ScanFolderWriter::ScanFolderWriter(std::string dir, bool overwrite)
    : final_(std::move(dir)), overwrite_(overwrite) {
    if (fs::exists(final_) && !overwrite_)
        throw DataError(final_, "", "already exists (use --overwrite)");
    tmp_ = temp_path_beside(final_);
    fs::create_directories(tmp_);
}

ScanFolderWriter::~ScanFolderWriter() {
    std::error_code ec;
    if (!finished_) fs::remove_all(tmp_, ec);
}

void ScanFolderWriter::add(const std::string& key, const std::string& split,
                           const std::string& mesh, const ScanPair& pr) {
    // key "<name>/<object>/<frag>": the pair's folder is <object>/<frag>
    const size_t slash = key.find('/');
    const std::string rel = slash == std::string::npos ? key : key.substr(slash + 1);
    PartMesh t = pr.target.camera_frame, s = pr.source.camera_frame;
    t.name = "target";
    s.name = "source";
    write_ply((fs::path(tmp_) / rel / "target.ply").string(), t);
    write_ply((fs::path(tmp_) / rel / "source.ply").string(), s);
    auto dist = [](const Camera& c) {
        return std::sqrt(c.c[0] * c.c[0] + c.c[1] * c.c[1] + c.c[2] * c.c[2]);
    };
    nlohmann::ordered_json j;
    j["key"] = key;
    j["split"] = split;
    j["mesh"] = mesh;
    j["target"] = rel + "/target.ply";
    j["source"] = rel + "/source.ply";
    j["R"] = std::vector<double>(pr.R.begin(), pr.R.end());
    j["t"] = std::vector<double>(pr.t.begin(), pr.t.end());
    j["overlap"] = pr.overlap;
    j["overlap_target"] = pr.overlap_target;
    j["coverage"] = {pr.target.coverage, pr.source.coverage};
    j["outlier_share"] = {pr.target.outlier_share, pr.source.outlier_share};
    j["camera_distance"] = {dist(pr.target.camera), dist(pr.source.camera)};
    atomic_write_file((fs::path(tmp_) / rel / "pair.json").string(), j.dump(1) + "\n");
    entries_.push_back(j.dump());
}

void ScanFolderWriter::finish() {
    std::string txt =
        "{\"units\":\"object bounding-box diagonal = 1\",\"convention\":\"source camera-frame "
        "points x map "
        "onto the target camera frame as y = x R^T + t (R row-major); camera frames: OpenCV axes, "
        "the "
        "sensor at the origin\",\"pairs\":[\n";
    for (size_t i = 0; i < entries_.size(); ++i)
        txt += entries_[i] + (i + 1 < entries_.size() ? ",\n" : "\n");
    txt += "]}\n";
    atomic_write_file((fs::path(tmp_) / "index.json").string(), txt);
    if (fs::exists(final_)) {
        if (!overwrite_) throw DataError(final_, "", "already exists (use --overwrite)");
        fs::remove_all(final_);
    }
    if (auto problem = try_rename_into_place(tmp_, final_)) throw DataError(final_, "", *problem);
    finished_ = true;
}

}  // namespace rpf::data
