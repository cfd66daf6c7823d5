// Uniform-grid neighbour search and PCA normals (see normals.hpp).
#include "datasets/normals.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <limits>

#include "host/error.hpp"

namespace rpf::data {

PointGrid::PointGrid(const std::vector<float>& xyz, double cell) : pts_(xyz), n_(xyz.size() / 3) {
    if (n_ == 0) throw Error("PointGrid: no points");
    double hi[3];
    bbox(xyz, lo_, hi);
    if (!(cell > 0)) {
        // a surface of extent E sampled by n points: about 8 points per cell of side E*sqrt(8/n)
        double ext = 0;
        for (int q = 0; q < 3; ++q) ext = std::max(ext, hi[q] - lo_[q]);
        cell = ext > 0 ? ext * std::sqrt(8.0 / double(n_)) : 1.0;
    }
    cell_ = cell;
    for (int q = 0; q < 3; ++q) dims_[q] = int64_t(std::floor((hi[q] - lo_[q]) / cell_)) + 1;
    for (size_t i = 0; i < n_; ++i) {
        const double p[3] = {xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2]};
        int64_t c[3];
        cell_of(p, c);
        cells_[key(c[0], c[1], c[2])].push_back(uint32_t(i));
    }
}

int64_t PointGrid::key(int64_t i, int64_t j, int64_t k) const {
    return (i * dims_[1] + j) * dims_[2] + k;
}

void PointGrid::cell_of(const double q[3], int64_t c[3]) const {
    for (int d = 0; d < 3; ++d) {
        const double f = std::floor((q[d] - lo_[d]) / cell_);
        c[d] = int64_t(std::clamp(f, -1e15, 1e15));
    }
}

// Visits the cells of Chebyshev ring r around cell c (inside the grid), calling f(point index).
template <typename F>
static void ring(const std::unordered_map<int64_t, std::vector<uint32_t>>& cells,
                 const int64_t dims[3], const int64_t c[3], int64_t r, F&& f) {
    for (int64_t i = c[0] - r; i <= c[0] + r; ++i) {
        if (i < 0 || i >= dims[0]) continue;
        for (int64_t j = c[1] - r; j <= c[1] + r; ++j) {
            if (j < 0 || j >= dims[1]) continue;
            const bool edge = i == c[0] - r || i == c[0] + r || j == c[1] - r || j == c[1] + r;
            for (int64_t k = c[2] - r; k <= c[2] + r; k += (edge || r == 0) ? 1 : 2 * r) {
                if (k < 0 || k >= dims[2]) continue;
                auto it = cells.find((i * dims[1] + j) * dims[2] + k);
                if (it == cells.end()) continue;
                for (uint32_t p : it->second) f(p);
            }
        }
    }
}

void PointGrid::knn(const double q[3], size_t k, std::vector<size_t>& idx,
                    std::vector<double>& d2) const {
    k = std::min(k, n_);
    std::vector<std::pair<double, size_t>> best;  // max-heap of the k best (distance, index)
    best.reserve(k + 1);
    int64_t c[3];
    cell_of(q, c);
    // rings needed to reach every cell: the query may lie outside the grid
    int64_t reach = 0;
    for (int d = 0; d < 3; ++d)
        reach = std::max({reach, std::abs(c[d]), std::abs(c[d] - dims_[d] + 1)});
    auto visit = [&](uint32_t p) {
        const double dx = pts_[3 * size_t(p)] - q[0], dy = pts_[3 * size_t(p) + 1] - q[1],
                     dz = pts_[3 * size_t(p) + 2] - q[2];
        const std::pair<double, size_t> e{dx * dx + dy * dy + dz * dz, size_t(p)};
        if (best.size() < k) {
            best.push_back(e);
            std::push_heap(best.begin(), best.end());
        } else if (e < best.front()) {
            std::pop_heap(best.begin(), best.end());
            best.back() = e;
            std::push_heap(best.begin(), best.end());
        }
    };
    for (int64_t r = 0; r <= reach; ++r) {
        ring(cells_, dims_, c, r, visit);
        // every point of ring r + 1 lies at least r * cell away (the query is inside its cell)
        if (best.size() == k && best.front().first <= (double(r) * cell_) * (double(r) * cell_))
            break;
    }
    std::sort(best.begin(), best.end());
    idx.resize(best.size());
    d2.resize(best.size());
    for (size_t i = 0; i < best.size(); ++i) {
        d2[i] = best[i].first;
        idx[i] = best[i].second;
    }
}

int64_t PointGrid::nearest(const double q[3], double radius, double* d2) const {
    int64_t c[3];
    cell_of(q, c);
    const int64_t rings = int64_t(std::ceil(radius / cell_)) + 1;
    double bd = radius * radius;
    int64_t bi = -1;
    for (int64_t r = 0; r <= rings; ++r) {
        ring(cells_, dims_, c, r, [&](uint32_t p) {
            const double dx = pts_[3 * size_t(p)] - q[0], dy = pts_[3 * size_t(p) + 1] - q[1],
                         dz = pts_[3 * size_t(p) + 2] - q[2];
            const double d = dx * dx + dy * dy + dz * dz;
            if (d < bd || (d == bd && (bi < 0 || int64_t(p) < bi))) {
                bd = d;
                bi = int64_t(p);
            }
        });
        if (bi >= 0 && bd <= (double(r) * cell_) * (double(r) * cell_)) break;
    }
    if (d2) *d2 = bd;
    return bi;
}

void bbox(const std::vector<float>& xyz, double lo[3], double hi[3]) {
    for (int q = 0; q < 3; ++q) lo[q] = hi[q] = xyz.empty() ? 0.0 : double(xyz[size_t(q)]);
    for (size_t i = 0; i + 2 < xyz.size(); i += 3)
        for (int q = 0; q < 3; ++q) {
            lo[q] = std::min(lo[q], double(xyz[i + size_t(q)]));
            hi[q] = std::max(hi[q], double(xyz[i + size_t(q)]));
        }
}

double bbox_diagonal(const std::vector<float>& xyz) {
    double lo[3], hi[3];
    bbox(xyz, lo, hi);
    return std::sqrt((hi[0] - lo[0]) * (hi[0] - lo[0]) + (hi[1] - lo[1]) * (hi[1] - lo[1]) +
                     (hi[2] - lo[2]) * (hi[2] - lo[2]));
}

std::vector<float> estimate_normals(const std::vector<float>& xyz, int k,
                                    const double viewpoint[3]) {
    const size_t n = xyz.size() / 3;
    if (n < 3) throw Error("estimate_normals: needs at least 3 points");
    if (k < 3) throw Error("estimate_normals: k must be at least 3");
    const PointGrid grid(xyz);
    std::vector<float> out(3 * n);
    std::vector<size_t> idx;
    std::vector<double> d2;
    for (size_t i = 0; i < n; ++i) {
        const double q[3] = {xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2]};
        grid.knn(q, size_t(k), idx, d2);
        Eigen::Vector3d mu = Eigen::Vector3d::Zero();
        for (size_t j : idx) mu += Eigen::Vector3d(xyz[3 * j], xyz[3 * j + 1], xyz[3 * j + 2]);
        mu /= double(idx.size());
        Eigen::Matrix3d C = Eigen::Matrix3d::Zero();
        for (size_t j : idx) {
            const Eigen::Vector3d d =
                Eigen::Vector3d(xyz[3 * j], xyz[3 * j + 1], xyz[3 * j + 2]) - mu;
            C += d * d.transpose();
        }
        Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(C);
        Eigen::Vector3d nrm = es.eigenvectors().col(0);
        if (!(nrm.norm() > 0.5)) nrm = Eigen::Vector3d(0, 0, 1);
        const Eigen::Vector3d to_view(viewpoint[0] - q[0], viewpoint[1] - q[1],
                                      viewpoint[2] - q[2]);
        if (nrm.dot(to_view) < 0) nrm = -nrm;
        nrm.normalize();
        for (int d = 0; d < 3; ++d) out[3 * i + size_t(d)] = float(nrm[d]);
    }
    return out;
}

}  // namespace rpf::data
