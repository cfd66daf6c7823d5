// Closed-mesh checks, capped plane cuts (ear clipping with hole bridging), cylinders, random
// fracture (see generators.hpp; registration pairs live in pairs.hpp).
#include "datasets/generators.hpp"

#include <algorithm>
#include <cmath>
#include <map>
#include <numeric>
#include <unordered_map>

#include "datasets/pipeline.hpp"

namespace rpf::data {

namespace {
using V3 = std::array<double, 3>;
V3 vget(const std::vector<double>& v, int i) { return {v[3 * i], v[3 * i + 1], v[3 * i + 2]}; }
V3 sub(V3 a, V3 b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
V3 cross(V3 a, V3 b) {
    return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}
double dot(V3 a, V3 b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
uint64_t ekey(int a, int b) { return (uint64_t(uint32_t(a)) << 32) | uint32_t(b); }
}  // namespace

PartMesh weld_vertices(const PartMesh& m) {
    std::map<std::array<float, 3>, int> index;
    std::vector<int> remap(m.num_vertices(), -1);
    PartMesh out;
    out.name = m.name;
    std::vector<char> used(m.num_vertices(), 0);
    for (int32_t f : m.faces) used[size_t(f)] = 1;
    for (size_t i = 0; i < m.num_vertices(); ++i) {
        if (!used[i]) continue;
        std::array<float, 3> p{m.vertices[3 * i], m.vertices[3 * i + 1], m.vertices[3 * i + 2]};
        auto [it, fresh] = index.emplace(p, int(out.num_vertices()));
        if (fresh) out.vertices.insert(out.vertices.end(), p.begin(), p.end());
        remap[i] = it->second;
    }
    for (int32_t f : m.faces) out.faces.push_back(remap[size_t(f)]);
    return out;
}

std::string closed_mesh_problem(const PartMesh& m) {
    if (m.faces.empty()) return "it has no faces (a point cloud cannot be cut into closed parts)";
    const size_t F = m.num_faces();
    std::unordered_map<uint64_t, int> directed;
    directed.reserve(3 * F);
    for (size_t f = 0; f < F; ++f) {
        const int32_t* t = &m.faces[3 * f];
        if (t[0] == t[1] || t[1] == t[2] || t[0] == t[2])
            return "face " + std::to_string(f) + " repeats a vertex (degenerate face)";
        for (int k = 0; k < 3; ++k) directed[ekey(t[k], t[(k + 1) % 3])]++;
    }
    size_t boundary = 0;
    for (const auto& [key, count] : directed) {
        const int a = int(key >> 32), b = int(key & 0xffffffffu);
        auto rev = directed.find(ekey(b, a));
        const int rc = rev == directed.end() ? 0 : rev->second;
        if (count + rc > 2)
            return "it is non-manifold: edge (" + std::to_string(a) + ", " + std::to_string(b) +
                   ") is shared by " + std::to_string(count + rc) + " faces";
        if (count > 1)
            return "its faces are not consistently oriented (edge (" + std::to_string(a) + ", " +
                   std::to_string(b) + ") is used twice in the same direction)";
        if (rc == 0) ++boundary;
    }
    if (boundary)
        return "it is not watertight: " + std::to_string(boundary) + " boundary edges (holes)";
    // vertex manifoldness: the link of every vertex is one cycle
    std::vector<std::vector<std::pair<int, int>>> link(m.num_vertices());
    for (size_t f = 0; f < F; ++f) {
        const int32_t* t = &m.faces[3 * f];
        for (int k = 0; k < 3; ++k) link[size_t(t[k])].emplace_back(t[(k + 1) % 3], t[(k + 2) % 3]);
    }
    for (size_t v = 0; v < link.size(); ++v) {
        const auto& L = link[v];
        if (L.empty()) continue;
        std::unordered_map<int, int> next;
        for (auto [a, b] : L) next[a] = b;
        int cur = L[0].first;
        size_t steps = 0;
        do {
            cur = next[cur];
            ++steps;
        } while (cur != L[0].first && steps <= L.size());
        if (steps != L.size())
            return "it is non-manifold at vertex " + std::to_string(v) +
                   " (two surface sheets meet at a point)";
    }
    return "";
}

double mesh_volume(const PartMesh& m) {
    double v = 0;
    for (size_t f = 0; f < m.num_faces(); ++f) {
        V3 a, b, c;
        for (int k = 0; k < 3; ++k) {
            a[k] = m.vertices[3 * m.faces[3 * f] + k];
            b[k] = m.vertices[3 * m.faces[3 * f + 1] + k];
            c[k] = m.vertices[3 * m.faces[3 * f + 2] + k];
        }
        v += dot(a, cross(b, c)) / 6.0;
    }
    return v;
}

double mesh_area(const PartMesh& m) {
    double s = 0;
    for (size_t f = 0; f < m.num_faces(); ++f) {
        V3 a, b, c;
        for (int k = 0; k < 3; ++k) {
            a[k] = m.vertices[3 * m.faces[3 * f] + k];
            b[k] = m.vertices[3 * m.faces[3 * f + 1] + k];
            c[k] = m.vertices[3 * m.faces[3 * f + 2] + k];
        }
        const V3 n = cross(sub(b, a), sub(c, a));
        s += 0.5 * std::sqrt(dot(n, n));
    }
    return s;
}

// ---- cap triangulation ------------------------------------------------------------------------
namespace {

struct P2 {
    double x, y;
    int id;  // global vertex id
};

double cross2(const P2& a, const P2& b, const P2& c) {
    return (b.x - a.x) * (c.y - a.y) - (b.y - a.y) * (c.x - a.x);
}
double signed_area(const std::vector<P2>& p) {
    double s = 0;
    for (size_t i = 0; i < p.size(); ++i) {
        const P2 &a = p[i], &b = p[(i + 1) % p.size()];
        s += a.x * b.y - b.x * a.y;
    }
    return 0.5 * s;
}
bool point_in_polygon(const std::vector<P2>& poly, double x, double y) {
    bool in = false;
    for (size_t i = 0, j = poly.size() - 1; i < poly.size(); j = i++) {
        const P2 &a = poly[i], &b = poly[j];
        if ((a.y > y) != (b.y > y) && x < (b.x - a.x) * (y - a.y) / (b.y - a.y) + a.x) in = !in;
    }
    return in;
}
bool in_triangle(const P2& p, const P2& a, const P2& b, const P2& c, double eps) {
    return cross2(a, b, p) >= -eps && cross2(b, c, p) >= -eps && cross2(c, a, p) >= -eps;
}

// Merges a (clockwise) hole into a (counter-clockwise) outer polygon through a bridge.
void bridge_hole(std::vector<P2>& outer, const std::vector<P2>& hole) {
    size_t mi = 0;
    for (size_t i = 1; i < hole.size(); ++i)
        if (hole[i].x > hole[mi].x) mi = i;
    const P2 M = hole[mi];
    double best_x = 1e300;
    size_t best_edge = SIZE_MAX;
    for (size_t i = 0; i < outer.size(); ++i) {
        const P2 &a = outer[i], &b = outer[(i + 1) % outer.size()];
        if ((a.y > M.y) == (b.y > M.y)) continue;
        const double t = (M.y - a.y) / (b.y - a.y);
        const double x = a.x + t * (b.x - a.x);
        if (x >= M.x && x < best_x) {
            best_x = x;
            best_edge = i;
        }
    }
    size_t pi;
    if (best_edge == SIZE_MAX) {  // numerically lost: nearest outer vertex to the right or anywhere
        pi = 0;
        double bd = 1e300;
        for (size_t i = 0; i < outer.size(); ++i) {
            const double d = std::hypot(outer[i].x - M.x, outer[i].y - M.y);
            if (d < bd) {
                bd = d;
                pi = i;
            }
        }
    } else {
        const size_t a = best_edge, b = (best_edge + 1) % outer.size();
        pi = outer[a].x > outer[b].x ? a : b;
        const P2 I{best_x, M.y, -1};
        const P2 P = outer[pi];
        // a reflex vertex inside triangle (M, I, P) blocks the view: take the one with min angle
        double best_angle = 1e300;
        for (size_t i = 0; i < outer.size(); ++i) {
            if (i == pi) continue;
            const P2 &pr = outer[(i + outer.size() - 1) % outer.size()], &cu = outer[i],
                     &nx = outer[(i + 1) % outer.size()];
            if (cross2(pr, cu, nx) > 0) continue;  // convex
            const bool inside =
                (P.y > M.y) ? in_triangle(cu, M, I, P, 0) : in_triangle(cu, M, P, I, 0);
            if (!inside) continue;
            const double ang = std::atan2(std::fabs(cu.y - M.y), cu.x - M.x);
            if (ang < best_angle) {
                best_angle = ang;
                pi = i;
            }
        }
    }
    std::vector<P2> merged;
    merged.reserve(outer.size() + hole.size() + 2);
    merged.insert(merged.end(), outer.begin(), outer.begin() + long(pi) + 1);
    for (size_t k = 0; k <= hole.size(); ++k) merged.push_back(hole[(mi + k) % hole.size()]);
    merged.push_back(outer[pi]);
    merged.insert(merged.end(), outer.begin() + long(pi) + 1, outer.end());
    outer.swap(merged);
}

// Ear clipping of a counter-clockwise polygon (possibly with bridge duplicates).
void ear_clip(std::vector<P2> poly, double eps, std::vector<std::array<int, 3>>& tris) {
    while (poly.size() > 3) {
        const size_t n = poly.size();
        size_t chosen = SIZE_MAX;
        for (int pass = 0; pass < 2 && chosen == SIZE_MAX; ++pass) {
            for (size_t i = 0; i < n; ++i) {
                const P2 &a = poly[(i + n - 1) % n], &b = poly[i], &c = poly[(i + 1) % n];
                const double cr = cross2(a, b, c);
                if (pass == 0 ? cr <= eps : cr < -eps) continue;
                bool blocked = false;
                for (size_t j = 0; j < n && !blocked; ++j) {
                    const P2& p = poly[j];
                    if (p.id == a.id || p.id == b.id || p.id == c.id) continue;
                    if (cr > eps && in_triangle(p, a, b, c, -eps)) blocked = true;
                }
                if (!blocked) {
                    chosen = i;
                    break;
                }
            }
        }
        if (chosen == SIZE_MAX) chosen = 0;  // numerical fallback: keeps the cap closed
        const size_t i = chosen;
        tris.push_back({poly[(i + n - 1) % n].id, poly[i].id, poly[(i + 1) % n].id});
        poly.erase(poly.begin() + long(i));
    }
    if (poly.size() == 3) tris.push_back({poly[0].id, poly[1].id, poly[2].id});
}

// Triangulates the planar cap bounded by directed edges (u -> v) whose loops are oriented
// counter-clockwise around `normal`. Returns triangles with normal `normal`.
std::vector<std::array<int, 3>> triangulate_cap(const std::vector<std::pair<int, int>>& edges,
                                                const std::vector<double>& pos, V3 normal,
                                                double scale, bool* ok) {
    *ok = true;
    std::unordered_map<int, int> next;
    for (auto [u, v] : edges) {
        if (next.count(u)) {
            *ok = false;
            return {};
        }
        next[u] = v;
    }
    // basis with e1 x e2 = normal
    V3 e1 = std::fabs(normal[0]) < 0.9 ? V3{1, 0, 0} : V3{0, 1, 0};
    e1 = sub(e1, {normal[0] * dot(e1, normal), normal[1] * dot(e1, normal),
                  normal[2] * dot(e1, normal)});
    const double l = std::sqrt(dot(e1, e1));
    e1 = {e1[0] / l, e1[1] / l, e1[2] / l};
    const V3 e2 = cross(normal, e1);
    std::vector<std::vector<P2>> loops;
    std::unordered_map<int, char> visited;
    for (auto [u0, v0] : edges) {
        (void)v0;
        if (visited[u0]) continue;
        std::vector<P2> loop;
        int u = u0;
        while (!visited[u]) {
            visited[u] = 1;
            const V3 p = vget(pos, u);
            loop.push_back({dot(p, e1), dot(p, e2), u});
            auto it = next.find(u);
            if (it == next.end()) {
                *ok = false;
                return {};
            }
            u = it->second;
        }
        if (u != u0 || loop.size() < 3) {
            *ok = false;
            return {};
        }
        loops.push_back(std::move(loop));
    }
    std::vector<size_t> outers, holes;
    for (size_t i = 0; i < loops.size(); ++i)
        (signed_area(loops[i]) > 0 ? outers : holes).push_back(i);
    std::vector<std::vector<size_t>> holes_of(loops.size());
    for (size_t h : holes) {
        size_t best = SIZE_MAX;
        double best_area = 1e300;
        for (size_t o : outers) {
            const double a = signed_area(loops[o]);
            if (a < best_area && point_in_polygon(loops[o], loops[h][0].x, loops[h][0].y)) {
                best = o;
                best_area = a;
            }
        }
        if (best == SIZE_MAX) {
            *ok = false;
            return {};
        }
        holes_of[best].push_back(h);
    }
    std::vector<std::array<int, 3>> tris;
    const double eps = 1e-14 * scale * scale;
    for (size_t o : outers) {
        std::vector<P2> poly = loops[o];
        auto hs = holes_of[o];
        std::sort(hs.begin(), hs.end(), [&](size_t a, size_t b) {
            auto mx = [&](size_t k) {
                double m = -1e300;
                for (auto& p : loops[k]) m = std::max(m, p.x);
                return m;
            };
            return mx(a) > mx(b);
        });
        for (size_t h : hs) bridge_hole(poly, loops[h]);
        ear_clip(poly, eps, tris);
    }
    return tris;
}

}  // namespace

std::pair<PartMesh, PartMesh> cut_closed_mesh(const PartMesh& m, const Plane& pl) {
    const size_t nv = m.num_vertices();
    std::vector<double> pos(m.vertices.begin(), m.vertices.end());
    std::vector<double> s(nv);
    double lo[3] = {1e300, 1e300, 1e300}, hi[3] = {-1e300, -1e300, -1e300};
    for (size_t i = 0; i < nv; ++i)
        for (int k = 0; k < 3; ++k) {
            lo[k] = std::min(lo[k], pos[3 * i + k]);
            hi[k] = std::max(hi[k], pos[3 * i + k]);
        }
    const double scale = std::max({hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2], 1e-30});
    for (size_t i = 0; i < nv; ++i) {
        s[i] = dot(vget(pos, int(i)), pl.n) - pl.d;
        if (std::fabs(s[i]) < 1e-9 * scale)
            throw DataError("", "", "cut plane passes through a vertex");
    }
    std::unordered_map<uint64_t, int> cut_vertex;
    auto edge_point = [&](int a, int b) {
        const uint64_t k = a < b ? ekey(a, b) : ekey(b, a);
        auto it = cut_vertex.find(k);
        if (it != cut_vertex.end()) return it->second;
        const double t = s[size_t(a)] / (s[size_t(a)] - s[size_t(b)]);
        const int id = int(pos.size() / 3);
        for (int q = 0; q < 3; ++q)
            pos.push_back(pos[3 * a + q] + t * (pos[3 * b + q] - pos[3 * a + q]));
        cut_vertex.emplace(k, id);
        return id;
    };
    std::vector<std::array<int, 3>> side_faces[2];  // 0: positive, 1: negative
    std::vector<std::pair<int, int>> boundary[2];   // boundary edges along the cut
    for (size_t f = 0; f < m.num_faces(); ++f) {
        int t[3] = {m.faces[3 * f], m.faces[3 * f + 1], m.faces[3 * f + 2]};
        int pos_count = 0;
        for (int k = 0; k < 3; ++k) pos_count += s[size_t(t[k])] > 0;
        if (pos_count == 3 || pos_count == 0) {
            side_faces[pos_count == 3 ? 0 : 1].push_back({t[0], t[1], t[2]});
            continue;
        }
        // rotate so that t[0] is the lone vertex
        const bool lone_positive = pos_count == 1;
        while ((s[size_t(t[0])] > 0) != lone_positive) std::rotate(t, t + 1, t + 3);
        const int a = t[0], b = t[1], c = t[2];
        const int pab = edge_point(a, b), pac = edge_point(a, c);
        const int lone = lone_positive ? 0 : 1, other = 1 - lone;
        side_faces[lone].push_back({a, pab, pac});
        side_faces[other].push_back({pab, b, c});
        side_faces[other].push_back({pab, c, pac});
        boundary[lone].emplace_back(pab, pac);
        boundary[other].emplace_back(pac, pab);
    }
    std::pair<PartMesh, PartMesh> out;
    for (int side = 0; side < 2; ++side) {
        PartMesh& pm = side == 0 ? out.first : out.second;
        pm.name = m.name;
        if (side_faces[side].empty()) continue;
        // cap: the reversed boundary edges, outward normal -n for the positive side, +n otherwise
        std::vector<std::pair<int, int>> cap_edges;
        for (auto [u, v] : boundary[side]) cap_edges.emplace_back(v, u);
        const V3 normal = side == 0 ? V3{-pl.n[0], -pl.n[1], -pl.n[2]} : pl.n;
        bool ok = true;
        auto cap = triangulate_cap(cap_edges, pos, normal, scale, &ok);
        if (!ok) throw DataError("", "", "cut produced an open cap boundary (input not closed?)");
        auto faces = side_faces[side];
        faces.insert(faces.end(), cap.begin(), cap.end());
        std::unordered_map<int, int> remap;
        for (auto& t : faces)
            for (int& v : t) {
                auto [it, fresh] = remap.emplace(v, int(remap.size()));
                if (fresh)
                    for (int q = 0; q < 3; ++q)
                        pm.vertices.push_back(float(pos[3 * size_t(v) + q]));
                v = it->second;
            }
        for (auto& t : faces) pm.faces.insert(pm.faces.end(), t.begin(), t.end());
    }
    return out;
}

PartMesh make_cylinder(double h, double dia, int S) {
    PartMesh m;
    m.name = "cylinder";
    const double r = dia / 2;
    for (int ring = 0; ring < 2; ++ring)
        for (int i = 0; i < S; ++i) {
            const double th = 2 * M_PI * i / S;
            m.vertices.insert(m.vertices.end(),
                              {float(r * std::cos(th)), float(ring * h), float(r * std::sin(th))});
        }
    auto b = [&](int i) { return i % S; };
    auto t = [&](int i) { return S + i % S; };
    for (int i = 0; i < S; ++i) {
        const int j = i + 1;
        m.faces.insert(m.faces.end(), {b(i), t(i), t(j), b(i), t(j), b(j)});
    }
    for (int k = 1; k + 1 < S; ++k) {
        m.faces.insert(m.faces.end(), {t(0), t(k + 1), t(k)});
        m.faces.insert(m.faces.end(), {b(0), b(k), b(k + 1)});
    }
    return m;
}

static PartMesh renamed(PartMesh m, int i) {
    char nm[32];
    std::snprintf(nm, sizeof(nm), "part_%03d", i);
    m.name = nm;
    return m;
}

ObjectData make_cut_cylinder(double h, double dia, CylinderCut cut, Rng& rng) {
    const PartMesh cyl = make_cylinder(h, dia);
    for (int attempt = 0; attempt < 100; ++attempt) {
        Plane pl;
        if (cut == CylinderCut::Horizontal) {
            pl.n = {0, 1, 0};
            pl.d = rng.uniform(0.2, 0.8) * h;
        } else if (cut == CylinderCut::Axial) {
            const double phi = rng.uniform(0, 2 * M_PI);
            pl.n = {std::cos(phi), 0, std::sin(phi)};
            pl.d = 0;
        } else {
            double d[3];
            rng.direction(d);
            pl.n = {d[0], d[1], d[2]};
            const V3 p{rng.uniform(-0.25, 0.25) * dia / 2, h / 2 + rng.uniform(-0.25, 0.25) * h,
                       rng.uniform(-0.25, 0.25) * dia / 2};
            pl.d = dot(pl.n, p);
        }
        try {
            auto [a, b] = cut_closed_mesh(cyl, pl);
            if (a.faces.empty() || b.faces.empty()) continue;
            ObjectData o;
            o.parts.push_back(renamed(a, 0));
            o.parts.push_back(renamed(b, 1));
            return o;
        } catch (const DataError&) {
            continue;  // plane through a vertex: draw another
        }
    }
    throw DataError("", "", "could not cut the cylinder");
}

ObjectData fracture_mesh(const PartMesh& mesh, int k, Rng& rng, const std::string& source) {
    if (k < 2 || k > kMaxParts) throw Error("fracture: parts must be in [2, 64]");
    PartMesh m = weld_vertices(mesh);
    const std::string problem = closed_mesh_problem(m);
    if (!problem.empty()) throw DataError(source, "", "cannot fracture this mesh: " + problem);
    double vol = mesh_volume(m);
    if (vol < 0) {
        for (size_t f = 0; f < m.num_faces(); ++f)
            std::swap(m.faces[3 * f + 1], m.faces[3 * f + 2]);
        vol = -vol;
    }
    if (!(vol > 0)) throw DataError(source, "", "cannot fracture this mesh: it encloses no volume");
    std::vector<PartMesh> parts{m};
    std::vector<double> vols{vol};
    while (int(parts.size()) < k) {
        const size_t pi = size_t(std::max_element(vols.begin(), vols.end()) - vols.begin());
        const PartMesh& part = parts[pi];
        double c[3] = {0, 0, 0}, lo[3] = {1e300, 1e300, 1e300}, hi[3] = {-1e300, -1e300, -1e300};
        for (size_t i = 0; i < part.num_vertices(); ++i)
            for (int q = 0; q < 3; ++q) {
                const double v = part.vertices[3 * i + q];
                c[q] += v;
                lo[q] = std::min(lo[q], v);
                hi[q] = std::max(hi[q], v);
            }
        bool done = false;
        for (int attempt = 0; attempt < 200 && !done; ++attempt) {
            double d[3];
            rng.direction(d);
            Plane pl;
            pl.n = {d[0], d[1], d[2]};
            V3 p;
            for (int q = 0; q < 3; ++q)
                p[q] = c[q] / part.num_vertices() + 0.15 * (hi[q] - lo[q]) * rng.normal();
            pl.d = dot(pl.n, p);
            try {
                auto [a, b] = cut_closed_mesh(part, pl);
                if (a.faces.empty() || b.faces.empty()) continue;
                const double va = mesh_volume(a), vb = mesh_volume(b);
                if (va < 0.05 * vols[pi] || vb < 0.05 * vols[pi]) continue;
                if (!closed_mesh_problem(a).empty() || !closed_mesh_problem(b).empty()) continue;
                parts[pi] = std::move(a);
                vols[pi] = va;
                parts.push_back(std::move(b));
                vols.push_back(vb);
                done = true;
            } catch (const DataError&) {
                continue;
            }
        }
        if (!done) throw DataError(source, "", "fracture: could not split a part after 200 planes");
    }
    ObjectData o;
    o.source = source;
    for (size_t i = 0; i < parts.size(); ++i) o.parts.push_back(renamed(parts[i], int(i)));
    return o;
}

}  // namespace rpf::data
