// The official sampling and transform pipeline (see pipeline.hpp for frames and fields).
#include "datasets/pipeline.hpp"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <stdexcept>

namespace rpf::data {

PipelineOptions PipelineOptions::for_assembly(int num_points) {
    PipelineOptions o;
    o.num_points = num_points;
    o.train = false;
    o.rotate_parts = false;
    o.apply_up_axis = false;
    return o;
}

namespace {

struct FaceTable {
    std::vector<double> cdf;  // cumulative face areas
    double area = 0;
};

FaceTable face_table(const PartMesh& m) {
    FaceTable t;
    t.cdf.resize(m.num_faces());
    double acc = 0;
    for (size_t f = 0; f < m.num_faces(); ++f) {
        const float* a = &m.vertices[3 * m.faces[3 * f]];
        const float* b = &m.vertices[3 * m.faces[3 * f + 1]];
        const float* c = &m.vertices[3 * m.faces[3 * f + 2]];
        double u[3], w[3];
        for (int k = 0; k < 3; ++k) {
            u[k] = double(b[k]) - a[k];
            w[k] = double(c[k]) - a[k];
        }
        const double cx = u[1] * w[2] - u[2] * w[1], cy = u[2] * w[0] - u[0] * w[2],
                     cz = u[0] * w[1] - u[1] * w[0];
        acc += 0.5 * std::sqrt(cx * cx + cy * cy + cz * cz);
        t.cdf[f] = acc;
    }
    t.area = acc;
    return t;
}

// trimesh.sample.sample_surface: area-weighted face, uniform point on the triangle.
void sample_surface(const PartMesh& m, const FaceTable& ft, size_t count, Rng& rng,
                    std::vector<double>& pts, std::vector<int32_t>& fidx) {
    for (size_t s = 0; s < count; ++s) {
        const double r = rng.uniform() * ft.area;
        size_t f = size_t(std::upper_bound(ft.cdf.begin(), ft.cdf.end(), r) - ft.cdf.begin());
        if (f >= ft.cdf.size()) f = ft.cdf.size() - 1;
        double r1 = rng.uniform(), r2 = rng.uniform();
        if (r1 + r2 > 1) {
            r1 = 1 - r1;
            r2 = 1 - r2;
        }
        const float* a = &m.vertices[3 * m.faces[3 * f]];
        const float* b = &m.vertices[3 * m.faces[3 * f + 1]];
        const float* c = &m.vertices[3 * m.faces[3 * f + 2]];
        for (int k = 0; k < 3; ++k)
            pts.push_back(a[k] + r1 * (double(b[k]) - a[k]) + r2 * (double(c[k]) - a[k]));
        fidx.push_back(int32_t(f));
    }
}

// trimesh.points.remove_close: for every pair closer than `radius`, drop the endpoint that
// appears in more close pairs (the first one on ties). Uniform grid, cell >= radius.
std::vector<uint8_t> remove_close_mask(const std::vector<double>& pts, double radius) {
    const size_t n = pts.size() / 3;
    std::vector<uint8_t> keep(n, 1);
    if (n < 2 || !(radius > 0)) return keep;
    double lo[3] = {1e300, 1e300, 1e300}, hi[3] = {-1e300, -1e300, -1e300};
    for (size_t i = 0; i < n; ++i)
        for (int k = 0; k < 3; ++k) {
            lo[k] = std::min(lo[k], pts[3 * i + k]);
            hi[k] = std::max(hi[k], pts[3 * i + k]);
        }
    double h = radius;
    int64_t dims[3];
    for (;;) {
        int64_t cells = 1;
        for (int k = 0; k < 3; ++k) {
            dims[k] = int64_t((hi[k] - lo[k]) / h) + 1;
            cells *= dims[k];
        }
        if (cells <= int64_t(64 * n) + 64) break;
        h *= 1.5;
    }
    const size_t ncell = size_t(dims[0] * dims[1] * dims[2]);
    std::vector<int64_t> cell(n);
    std::vector<int32_t> coord(3 * n);
    std::vector<uint32_t> start(ncell + 1, 0), items(n);
    for (size_t i = 0; i < n; ++i) {
        int64_t c[3];
        for (int k = 0; k < 3; ++k) {
            c[k] = std::min<int64_t>(dims[k] - 1, int64_t((pts[3 * i + k] - lo[k]) / h));
            coord[3 * i + k] = int32_t(c[k]);
        }
        cell[i] = (c[2] * dims[1] + c[1]) * dims[0] + c[0];
        start[size_t(cell[i]) + 1]++;
    }
    for (size_t c = 0; c < ncell; ++c) start[c + 1] += start[c];
    std::vector<uint32_t> fill(start.begin(), start.end() - 1);
    for (size_t i = 0; i < n; ++i) items[fill[size_t(cell[i])]++] = uint32_t(i);
    const double r2 = radius * radius;
    std::vector<std::pair<uint32_t, uint32_t>> pairs;
    std::vector<uint32_t> degree(n, 0);
    // Visit points in cell order (cache friendly); for each (z, y) row the three x-cells are
    // contiguous in `items`, so 9 ranges cover the 27 neighbouring cells.
    for (size_t si = 0; si < n; ++si) {
        const uint32_t i = items[si];
        const int64_t cx = coord[3 * i], cy = coord[3 * i + 1], cz = coord[3 * i + 2];
        const int64_t x0 = std::max<int64_t>(0, cx - 1), x1 = std::min(dims[0] - 1, cx + 1);
        const double px = pts[3 * i], py = pts[3 * i + 1], pz = pts[3 * i + 2];
        for (int64_t z = std::max<int64_t>(0, cz - 1); z <= std::min(dims[2] - 1, cz + 1); ++z)
            for (int64_t y = std::max<int64_t>(0, cy - 1); y <= std::min(dims[1] - 1, cy + 1);
                 ++y) {
                const size_t row = size_t((z * dims[1] + y) * dims[0]);
                for (uint32_t s = start[row + size_t(x0)]; s < start[row + size_t(x1) + 1]; ++s) {
                    const uint32_t j = items[s];
                    if (j <= i) continue;
                    const double dx = px - pts[3 * j], dy = py - pts[3 * j + 1],
                                 dz = pz - pts[3 * j + 2];
                    if (dx * dx + dy * dy + dz * dz <= r2) {
                        pairs.emplace_back(i, j);
                        degree[i]++;
                        degree[j]++;
                    }
                }
            }
    }
    for (const auto& [i, j] : pairs) keep[degree[j] > degree[i] ? j : i] = 0;
    return keep;
}

void face_normal(const PartMesh& m, int32_t f, float out[3]) {
    const float* a = &m.vertices[3 * m.faces[3 * f]];
    const float* b = &m.vertices[3 * m.faces[3 * f + 1]];
    const float* c = &m.vertices[3 * m.faces[3 * f + 2]];
    double u[3], w[3];
    for (int k = 0; k < 3; ++k) {
        u[k] = double(b[k]) - a[k];
        w[k] = double(c[k]) - a[k];
    }
    double n[3] = {u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0]};
    const double len = std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
    for (int k = 0; k < 3; ++k) out[k] = len > 0 ? float(n[k] / len) : 0.f;
}

}  // namespace

SampledPoints sample_points(const ObjectData& obj, const PipelineOptions& opt, Rng& rng) {
    const int P = int(obj.parts.size());
    const int N = opt.num_points;
    if (P < 1) throw DataError(obj.source, obj.key, "object has no parts");
    SampledPoints out;
    out.is_mesh = obj.is_mesh();
    out.points_per_part.assign(size_t(P), 0);
    if (out.is_mesh) {
        if (N < opt.min_points_per_part * P)
            throw DataError(obj.source, obj.key,
                            "num_points " + std::to_string(N) + " < " +
                                std::to_string(opt.min_points_per_part) + " x " +
                                std::to_string(P) + " parts");
        std::vector<FaceTable> tables;
        double total = 0;
        for (const auto& p : obj.parts) {
            tables.push_back(face_table(p));
            if (!(tables.back().area > 0))
                throw DataError(obj.source, obj.key, "part '" + p.name + "' has zero surface area");
            total += tables.back().area;
        }
        out.total_area = total;
        const int free_pts = N - opt.min_points_per_part * P;
        int assigned = 0, largest = 0;
        for (int i = 0; i < P; ++i) {
            out.points_per_part[i] =
                opt.min_points_per_part + int(std::floor(free_pts * tables[i].area / total));
            assigned += out.points_per_part[i];
            if (tables[i].area > tables[largest].area) largest = i;
        }
        out.points_per_part[largest] += N - assigned;
        out.points.reserve(3 * size_t(N));
        out.normals.reserve(3 * size_t(N));
        std::vector<double> cand;
        std::vector<int32_t> cand_face;
        for (int i = 0; i < P; ++i) {
            const PartMesh& m = obj.parts[i];
            const size_t count = size_t(out.points_per_part[i]);
            cand.clear();
            cand_face.clear();
            if (opt.even_sampling) {
                // sample_surface_even: 3x candidates, radius sqrt(area / (3 count)), cull, take
                // the first `count`; top up with plain samples if short (as the official code).
                const double radius = std::sqrt(tables[i].area / (3.0 * double(count)));
                sample_surface(m, tables[i], 3 * count, rng, cand, cand_face);
                const auto keep = remove_close_mask(cand, radius);
                std::vector<double> kept;
                std::vector<int32_t> kept_face;
                for (size_t s = 0; s < keep.size() && kept_face.size() < count; ++s)
                    if (keep[s]) {
                        kept.insert(kept.end(), &cand[3 * s], &cand[3 * s] + 3);
                        kept_face.push_back(cand_face[s]);
                    }
                if (kept_face.size() < count)
                    sample_surface(m, tables[i], count - kept_face.size(), rng, kept, kept_face);
                cand.swap(kept);
                cand_face.swap(kept_face);
            } else {
                sample_surface(m, tables[i], count, rng, cand, cand_face);
            }
            for (size_t s = 0; s < count; ++s) {
                for (int k = 0; k < 3; ++k) out.points.push_back(float(cand[3 * s + k]));
                float n[3];
                face_normal(m, cand_face[s], n);
                out.normals.insert(out.normals.end(), n, n + 3);
                out.face_index.push_back(cand_face[s]);
            }
        }
    } else {
        // Point clouds: N // P vertices per part with replacement, normals from the file.
        // Official bug: when P does not divide N this gives fewer than N points; we give the
        // remainder one point each to the first N mod P parts (the anchor stays part 0 on ties).
        for (int i = 0; i < P; ++i) out.points_per_part[i] = N / P + (i < N % P ? 1 : 0);
        for (int i = 0; i < P; ++i) {
            const PartMesh& m = obj.parts[i];
            const bool nrm = !m.normals.empty();
            out.has_normals = out.has_normals && nrm;
            for (int s = 0; s < out.points_per_part[i]; ++s) {
                const size_t v = size_t(rng.below(m.num_vertices()));
                out.points.insert(out.points.end(), &m.vertices[3 * v], &m.vertices[3 * v] + 3);
                if (nrm)
                    out.normals.insert(out.normals.end(), &m.normals[3 * v], &m.normals[3 * v] + 3);
                else out.normals.insert(out.normals.end(), {0.f, 0.f, 0.f});
                out.face_index.push_back(-1);
            }
        }
    }
    return out;
}

static void matvec_row(const double* x, const double R[9], double* y) {  // y = x R^T
    for (int r = 0; r < 3; ++r) y[r] = R[3 * r] * x[0] + R[3 * r + 1] * x[1] + R[3 * r + 2] * x[2];
}

Sample sample_object(const ObjectData& obj, const PipelineOptions& opt, UpAxis up, uint64_t seed,
                     OverlapLabeller labeller) {
    Rng rng(seed);
    SampledPoints sp = sample_points(obj, opt, rng);
    const int P = int(obj.parts.size());
    const int N = int(sp.points.size() / 3);
    Sample s;
    s.dataset = obj.dataset;
    s.key = obj.key;
    s.num_parts = P;
    s.num_points = N;
    s.is_mesh = sp.is_mesh;
    s.has_normals = sp.has_normals;
    s.total_area = sp.total_area;
    s.points_per_part = sp.points_per_part;
    // τ as the official code: mesh datasets sqrt(2 A / N + 1e-4) in file units, else 0.05.
    s.overlap_threshold = sp.is_mesh ? float(std::sqrt(2.0 * sp.total_area / N + 1e-4)) : 0.05f;

    // 2. anchor: most points (first on ties)
    s.anchor_part = int(std::max_element(sp.points_per_part.begin(), sp.points_per_part.end()) -
                        sp.points_per_part.begin());
    if (opt.anchor_part >= 0) {
        if (opt.anchor_part >= P)
            throw DataError(obj.source, obj.key,
                            "anchor part " + std::to_string(opt.anchor_part) + " does not exist (" +
                                std::to_string(P) + " parts)");
        s.anchor_part = opt.anchor_part;
    }
    // 3. centre
    std::vector<double> g(sp.points.begin(), sp.points.end());
    std::vector<double> gn(sp.normals.begin(), sp.normals.end());
    double c[3] = {0, 0, 0};
    for (int i = 0; i < N; ++i)
        for (int k = 0; k < 3; ++k) c[k] += g[3 * i + k];
    for (int k = 0; k < 3; ++k) {
        c[k] /= N;
        s.center[k] = c[k];
    }
    for (int i = 0; i < N; ++i)
        for (int k = 0; k < 3; ++k) g[3 * i + k] -= c[k];
    // 4. up axis: z-up data is swapped to [x, z, y] (a reflection, applied to the data)
    s.up_swapped = opt.apply_up_axis && up == UpAxis::Z;
    if (s.up_swapped)
        for (int i = 0; i < N; ++i) {
            std::swap(g[3 * i + 1], g[3 * i + 2]);
            std::swap(gn[3 * i + 1], gn[3 * i + 2]);
        }
    // 5. scale
    double m = 0;
    for (double v : g) m = std::max(m, std::fabs(v));
    if (opt.extent > 0) m = opt.extent;
    if (!(m > 0)) throw DataError(obj.source, obj.key, "all sampled points coincide (zero extent)");
    s.random_scale =
        opt.train ? float(rng.uniform(opt.random_scale_min, opt.random_scale_max)) : 1.f;
    const double scale = m * s.random_scale;
    s.scale = float(scale);
    for (double& v : g) v /= scale;
    // 6. global rotation (train only)
    if (opt.train) {
        double G[9];
        rng.rotation(G);
        std::copy(G, G + 9, s.init_rotation.begin());
        double y[3];
        for (int i = 0; i < N; ++i) {
            matvec_row(&g[3 * i], G, y);
            std::copy(y, y + 3, &g[3 * i]);
            matvec_row(&gn[3 * i], G, y);
            std::copy(y, y + 3, &gn[3 * i]);
        }
    }
    // 7. per-part transforms
    s.rotations.assign(9 * size_t(P), 0.f);
    s.translations.assign(3 * size_t(P), 0.f);
    s.anchor_parts.assign(size_t(P), 0);
    s.anchor_parts[size_t(s.anchor_part)] = 1;
    s.anchor_indices.assign(size_t(N), 0);
    s.pointclouds.resize(3 * size_t(N));
    s.normals.resize(3 * size_t(N));
    s.pointclouds_gt.resize(3 * size_t(N));
    s.normals_gt.resize(3 * size_t(N));
    int off = 0;
    for (int p = 0; p < P; ++p) {
        const int n = sp.points_per_part[p];
        const bool is_anchor = (p == s.anchor_part);
        double mu[3] = {0, 0, 0};
        const bool centre = opt.center_parts && !(is_anchor && !opt.anchor_free);
        if (centre && n > 0) {
            for (int i = off; i < off + n; ++i)
                for (int k = 0; k < 3; ++k) mu[k] += g[3 * i + k];
            for (int k = 0; k < 3; ++k) mu[k] /= n;
        }
        double Q[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};  // applied rotation: INPUT = (NORM - mu) Q^T
        if (opt.rotate_parts && !is_anchor) rng.rotation(Q);
        // GT pose: NORM = INPUT R^T + t with R = Q^T, t = mu
        for (int r = 0; r < 3; ++r)
            for (int k = 0; k < 3; ++k) s.rotations[9 * p + 3 * r + k] = float(Q[3 * k + r]);
        for (int k = 0; k < 3; ++k) s.translations[3 * p + k] = float(mu[k]);
        // 8. shuffle (same permutation for input and GT)
        std::vector<int> perm(static_cast<size_t>(n));
        std::iota(perm.begin(), perm.end(), off);
        if (opt.shuffle) rng.shuffle(perm);
        for (int j = 0; j < n; ++j) {
            const int src = perm[size_t(j)], dst = off + j;
            double d[3], x[3], nx[3];
            for (int k = 0; k < 3; ++k) d[k] = g[3 * src + k] - mu[k];
            matvec_row(d, Q, x);
            matvec_row(&gn[3 * src], Q, nx);
            for (int k = 0; k < 3; ++k) {
                s.pointclouds[3 * dst + k] = float(x[k]);
                s.normals[3 * dst + k] = float(nx[k]);
                s.pointclouds_gt[3 * dst + k] = float(g[3 * src + k]);
                s.normals_gt[3 * dst + k] = float(gn[3 * src + k]);
            }
            s.anchor_indices[size_t(dst)] = is_anchor ? 1 : 0;
        }
        off += n;
    }
    if (opt.compute_overlap) {
        if (!labeller)
            throw DataError(obj.source, obj.key,
                            "compute_overlap needs the overlap labeller (data::make_sample)");
        const float tau = (opt.overlap_tau == OverlapTau::Normalized && s.is_mesh)
                              ? float(s.overlap_threshold / scale)
                              : s.overlap_threshold;
        s.overlap = labeller(s.pointclouds_gt.data(), s.points_per_part, tau);
    }
    return s;
}

// ---- mapping back ----------------------------------------------------------------------------

namespace {
using M3 = std::array<double, 9>;
M3 mul(const M3& a, const M3& b) {
    M3 c{};
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j)
            for (int k = 0; k < 3; ++k) c[3 * i + j] += a[3 * i + k] * b[3 * k + j];
    return c;
}
M3 tr(const M3& a) {
    M3 t{};
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) t[3 * i + j] = a[3 * j + i];
    return t;
}
M3 swap_matrix(bool swapped) {
    return swapped ? M3{1, 0, 0, 0, 0, 1, 0, 1, 0} : M3{1, 0, 0, 0, 1, 0, 0, 0, 1};
}
// x (row) * M
std::array<double, 3> rowmul(const std::array<double, 3>& x, const M3& M) {
    std::array<double, 3> y{};
    for (int j = 0; j < 3; ++j) y[j] = x[0] * M[j] + x[1] * M[3 + j] + x[2] * M[6 + j];
    return y;
}
}  // namespace

void norm_to_file(const Sample& s, const float* norm, size_t n, float* out) {
    // FILE = (NORM G) S scale + center
    const M3 GS = mul(s.init_rotation, swap_matrix(s.up_swapped));
    for (size_t i = 0; i < n; ++i) {
        const auto y = rowmul({norm[3 * i], norm[3 * i + 1], norm[3 * i + 2]}, GS);
        for (int k = 0; k < 3; ++k) out[3 * i + k] = float(y[k] * s.scale + s.center[k]);
    }
}

void input_to_file(const Sample& s, int part, const float* in, size_t n, float* out) {
    std::vector<float> norm(3 * n);
    const float* R = &s.rotations[9 * size_t(part)];
    const float* t = &s.translations[3 * size_t(part)];
    for (size_t i = 0; i < n; ++i)
        for (int r = 0; r < 3; ++r)
            norm[3 * i + r] = R[3 * r] * in[3 * i] + R[3 * r + 1] * in[3 * i + 1] +
                              R[3 * r + 2] * in[3 * i + 2] + t[r];
    norm_to_file(s, norm.data(), n, out);
}

RigidPose pose_in_file_frame(const Sample& s, int part, const RigidPose& pred) {
    // FILE -> NORM:  n = p A + b, A = S G^T / scale, b = -c A
    // NORM -> INPUT: x = (n - t_i) R_i        INPUT -> NORM (pred): y = x Rp^T + tp
    // NORM -> FILE:  p' = y G S scale + c
    const M3 S = swap_matrix(s.up_swapped);
    const M3& G = s.init_rotation;
    M3 Ri, Rp = pred.R;
    for (int k = 0; k < 9; ++k) Ri[k] = s.rotations[9 * size_t(part) + k];
    // linear part (row form p' = p M): M = S G^T Ri Rp^T G S  (scale cancels)
    const M3 GS = mul(G, S);
    const M3 M = mul(mul(mul(tr(GS), Ri), tr(Rp)), GS);
    RigidPose out;
    out.R = tr(M);
    // translation: p' = p M + [ (b - t_i) Ri Rp^T G S sc + tp G S sc + c ]
    std::array<double, 3> c{s.center[0], s.center[1], s.center[2]};
    const M3 A = tr(GS);  // S G^T, then / scale
    auto b = rowmul(c, A);
    for (int k = 0; k < 3; ++k) b[k] = -b[k] / s.scale - s.translations[3 * size_t(part) + k];
    const auto u = rowmul(rowmul(rowmul(b, Ri), tr(Rp)), GS);
    const auto v = rowmul(pred.t, GS);
    for (int k = 0; k < 3; ++k) out.t[k] = (u[k] + v[k]) * s.scale + c[k];
    return out;
}

}  // namespace rpf::data
