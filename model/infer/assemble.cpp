// Hypothesis ranking for `rpf assemble` (see assemble.hpp).
#include "model/infer/assemble.hpp"

#include <algorithm>

#include "host/error.hpp"
#include "model/infer/pose.hpp"

namespace rpf {

std::vector<AssemblyHypothesis> rank_assembly_hypotheses(
    const data::Sample& s, const data::Batch& b, const std::vector<std::vector<float>>& gens) {
    RPF_CHECK(b.B == 1, "assemble: one object per batch expected, got ", b.B);
    std::vector<AssemblyHypothesis> hyps;
    for (size_t k = 0; k < gens.size(); ++k) {
        RPF_CHECK(gens[k].size() == static_cast<size_t>(b.N) * 3, "assemble: generation ", k,
                  " has ", gens[k].size() / 3, " points, the object has ", b.N);
        BatchPoses bp = fit_part_poses(b.pointclouds.data(), gens[k].data(), 1, b.N,
                                       b.points_per_part.data(), b.max_parts);
        AssemblyHypothesis h;
        h.generation = static_cast<int>(k);
        h.score = object_fit_rmse(bp, 0) * s.scale;
        for (int p = 0; p < s.num_parts; ++p) {
            data::RigidPose pred;
            const PartPose& pp = bp.at(0, p);
            for (int i = 0; i < 3; ++i) {
                for (int j = 0; j < 3; ++j) pred.R[i * 3 + j] = pp.R(i, j);
                pred.t[i] = pp.t(i);
            }
            h.poses.push_back(data::pose_in_file_frame(s, p, pred));
        }
        hyps.push_back(std::move(h));
    }
    std::stable_sort(
        hyps.begin(), hyps.end(),
        [](const AssemblyHypothesis& a, const AssemblyHypothesis& c) { return a.score < c.score; });
    return hyps;
}

}  // namespace rpf
