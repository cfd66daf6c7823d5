// Nearest neighbours on a uniform grid and PCA normals of a point set, with no k-d tree library
// (so that librpf, which links only the core of rpf::data, can give a user's scan the normals
// the registration model was trained with). Exact: the grid only orders the search.
#pragma once
#include <cstddef>
#include <cstdint>
#include <unordered_map>
#include <vector>

namespace rpf::data {

// Points hashed into cubic cells; exact k-nearest and nearest-within-radius queries.
class PointGrid {
public:
    // `cell` <= 0 picks a size that holds about 8 points per occupied cell on a surface.
    explicit PointGrid(const std::vector<float>& xyz, double cell = 0);
    size_t size() const { return n_; }
    double cell() const { return cell_; }
    // The k nearest points to q (fewer if the set is smaller), nearest first; ties by index.
    void knn(const double q[3], size_t k, std::vector<size_t>& idx, std::vector<double>& d2) const;
    // The nearest point within `radius` of q, or -1; its squared distance in *d2.
    int64_t nearest(const double q[3], double radius, double* d2) const;

private:
    int64_t key(int64_t i, int64_t j, int64_t k) const;
    void cell_of(const double q[3], int64_t c[3]) const;
    const std::vector<float>& pts_;
    size_t n_;
    double cell_ = 1, lo_[3] = {0, 0, 0};
    int64_t dims_[3] = {1, 1, 1};
    std::unordered_map<int64_t, std::vector<uint32_t>> cells_;
};

// Axis-aligned bounds of a point set (n, 3) and the length of their diagonal (0 when empty).
void bbox(const std::vector<float>& xyz, double lo[3], double hi[3]);
double bbox_diagonal(const std::vector<float>& xyz);

// PCA normals over the k nearest neighbours (the point itself included), each oriented toward
// `viewpoint` (the sensor; the origin of a scan's camera frame). Throws rpf::Error
// for fewer than 3 points or k < 3.
std::vector<float> estimate_normals(const std::vector<float>& xyz, int k,
                                    const double viewpoint[3]);

}  // namespace rpf::data
