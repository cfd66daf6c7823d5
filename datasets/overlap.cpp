// FLANN-based overlap labels (see overlap.hpp).
#include "datasets/overlap.hpp"

#include <flann/flann.hpp>

#include <memory>

namespace rpf::data {

std::vector<uint8_t> overlap_labels(const float* points, const std::vector<int32_t>& ppp, float tau) {
    size_t N = 0;
    for (int32_t n : ppp) N += size_t(n);
    std::vector<uint8_t> label(N, 0);
    if (N == 0 || ppp.size() < 2 || !(tau >= 0)) return label;
    std::vector<int32_t> part_of(N), part_start(ppp.size() + 1, 0);
    for (size_t p = 0, o = 0; p < ppp.size(); ++p) {
        for (int32_t j = 0; j < ppp[p]; ++j) part_of[o++] = int32_t(p);
        part_start[p + 1] = part_start[p] + ppp[p];
    }
    flann::Matrix<float> data(const_cast<float*>(points), N, 3);
    flann::Index<flann::L2_Simple<float>> index(data, flann::KDTreeSingleIndexParams(10));
    index.buildIndex();
    const float r2 = tau * tau;  // FLANN's L2 works on squared distances
    constexpr int kMaxNeighbours = 64;
    flann::SearchParams sp;
    sp.checks = flann::FLANN_CHECKS_UNLIMITED;
    sp.max_neighbors = kMaxNeighbours;
    sp.sorted = false;
    std::vector<std::vector<size_t>> idx;
    std::vector<std::vector<float>> dist;
    flann::Matrix<float> queries(const_cast<float*>(points), N, 3);
    index.radiusSearch(queries, idx, dist, r2, sp);
    std::vector<std::unique_ptr<flann::Index<flann::L2_Simple<float>>>> part_index(ppp.size());
    for (size_t i = 0; i < N; ++i) {
        bool hit = false;
        for (size_t j : idx[i])
            if (part_of[j] != part_of[i]) { hit = true; break; }
        if (!hit && idx[i].size() >= size_t(kMaxNeighbours)) {
            // Saturated: the 64 nearest were all own-part points; ask each other part directly.
            for (size_t p = 0; p < ppp.size() && !hit; ++p) {
                if (int32_t(p) == part_of[i] || ppp[p] == 0) continue;
                if (!part_index[p]) {
                    flann::Matrix<float> pd(const_cast<float*>(points) + 3 * size_t(part_start[p]),
                                            size_t(ppp[p]), 3);
                    part_index[p] = std::make_unique<flann::Index<flann::L2_Simple<float>>>(
                        pd, flann::KDTreeSingleIndexParams(10));
                    part_index[p]->buildIndex();
                }
                size_t ni;
                float nd;
                flann::Matrix<size_t> mi(&ni, 1, 1);
                flann::Matrix<float> md(&nd, 1, 1);
                flann::Matrix<float> q(const_cast<float*>(points) + 3 * i, 1, 3);
                flann::SearchParams ks;
                ks.checks = flann::FLANN_CHECKS_UNLIMITED;
                part_index[p]->knnSearch(q, mi, md, 1, ks);
                hit = nd <= r2;
            }
        }
        label[i] = hit ? 1 : 0;
    }
    return label;
}

}  // namespace rpf::data
