// Poses for `rpf assemble`: per generation, per-part Kabsch (condition -> sampled points),
// mapped back to the user's file frame (x_assembled = R x_file + t, file units), scored without
// ground truth by the point-weighted RMS of the rigid-fit residuals (file units; lower = more
// rigid = better), and ranked best first.
#pragma once
#include <vector>

#include "datasets/batch.hpp"

namespace rpf {

struct AssemblyHypothesis {
    double score = 0;                    // file units, lower is better
    double overlap = -1;                 // registration: share of source points on the target
                                         // (higher is better); -1 for assembly
    int generation = 0;                  // index into the sampled generations
    std::vector<data::RigidPose> poses;  // (P,) file -> assembled, column vectors
};

// sample: the pipeline output for the parts (eval/assembly mode); batch: collate({sample});
// generations: sampled points (N, 3) each, NORM frame.
std::vector<AssemblyHypothesis> rank_assembly_hypotheses(
    const data::Sample& sample, const data::Batch& batch,
    const std::vector<std::vector<float>>& generations);

}  // namespace rpf
