// FLANN-based overlap labels (see overlap.hpp): one k-d tree per part; each point asks only the
// parts whose bounding box, grown by tau, contains it, for their nearest point (k = 1), and stops
// at the first hit. The cost is bounded by N x (P - 1) queries whatever tau is, and is far lower
// when parts touch only along their boundaries.
#include "datasets/overlap.hpp"
#include "datasets/pipeline.hpp"

#include <flann/flann.hpp>

#include <algorithm>
#include <array>
#include <memory>

namespace rpf::data {

std::vector<uint8_t> overlap_labels(const float* points, const std::vector<int32_t>& ppp,
                                    float tau) {
    size_t N = 0;
    for (int32_t n : ppp) N += size_t(n);
    std::vector<uint8_t> label(N, 0);
    const size_t P = ppp.size();
    if (N == 0 || P < 2 || !(tau >= 0)) return label;
    std::vector<size_t> start(P + 1, 0);
    for (size_t p = 0; p < P; ++p) start[p + 1] = start[p] + size_t(ppp[p]);
    using Tree = flann::Index<flann::L2_Simple<float>>;
    std::vector<std::unique_ptr<Tree>> trees(P);
    std::vector<std::array<float, 6>> box(P);  // lo xyz, hi xyz, grown by tau
    for (size_t p = 0; p < P; ++p) {
        if (ppp[p] == 0) continue;
        std::array<float, 6> b{1e30f, 1e30f, 1e30f, -1e30f, -1e30f, -1e30f};
        for (size_t i = start[p]; i < start[p + 1]; ++i)
            for (int k = 0; k < 3; ++k) {
                b[k] = std::min(b[k], points[3 * i + k]);
                b[3 + k] = std::max(b[3 + k], points[3 * i + k]);
            }
        for (int k = 0; k < 3; ++k) {
            b[k] -= tau;
            b[3 + k] += tau;
        }
        box[p] = b;
        flann::Matrix<float> pd(const_cast<float*>(points) + 3 * start[p], size_t(ppp[p]), 3);
        trees[p] = std::make_unique<Tree>(pd, flann::KDTreeSingleIndexParams(10));
        trees[p]->buildIndex();
    }
    const float r2 = tau * tau;  // FLANN's L2 works on squared distances
    flann::SearchParams sp;
    sp.checks = flann::FLANN_CHECKS_UNLIMITED;
    for (size_t p = 0; p < P; ++p)
        for (size_t i = start[p]; i < start[p + 1]; ++i) {
            const float* x = points + 3 * i;
            bool hit = false;
            for (size_t q = 0; q < P && !hit; ++q) {
                if (q == p || !trees[q]) continue;
                const auto& b = box[q];
                if (x[0] < b[0] || x[1] < b[1] || x[2] < b[2] || x[0] > b[3] || x[1] > b[4] ||
                    x[2] > b[5])
                    continue;
                size_t ni;
                float nd;
                flann::Matrix<size_t> mi(&ni, 1, 1);
                flann::Matrix<float> md(&nd, 1, 1);
                flann::Matrix<float> qm(const_cast<float*>(x), 1, 3);
                trees[q]->knnSearch(qm, mi, md, 1, sp);
                hit = nd <= r2;
            }
            label[i] = hit ? 1 : 0;
        }
    return label;
}

Sample make_sample(const ObjectData& obj, const PipelineOptions& opt, UpAxis up, uint64_t seed) {
    return sample_object(obj, opt, up, seed, &overlap_labels);
}

}  // namespace rpf::data
