// `rpf overlap` on a user's part files: the predicted overlap probability of every sampled
// point, as coloured PLY files and a JSON summary.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "host/device.hpp"

namespace rpf {

struct PartOverlap {
    std::string file, ply;
    int64_t points = 0;
    double mean_probability = 0, fraction_above_half = 0;
};
struct OverlapFilesOptions {
    int num_points = 0;          // over all parts; 0: the checkpoint's training value
    uint64_t seed = 0;           // surface sampling and the PTv3 order shuffle
    bool deterministic = false;  // PTv3: no order shuffle (OverlapModel::set_deterministic)
};
// Loads the parts as `rpf assemble` does (data::load_part_files, the assembly pipeline), runs
// encoder + head, and writes OUT/<i>_<stem>.ply per part (the sampled points in the file's own
// frame, normals, colour blue (p = 0) to red (p = 1), property overlap_probability) and
// OUT/overlap.json. Every file is written atomically.
std::vector<PartOverlap> predict_overlap_files(Device& dev, const std::string& ckpt,
                                               const std::vector<std::string>& parts,
                                               const std::string& out_dir,
                                               const OverlapFilesOptions& opt);
// Binary little-endian PLY: x y z nx ny nz (float), red green blue (uchar),
// overlap_probability (float). xyz, normals (n, 3); normals may be null.
std::string encode_overlap_ply(const float* xyz, const float* normals, const float* prob, size_t n);
void overlap_colour(float p, uint8_t rgb[3]);  // (255 p, 0, 255 (1 - p)), rounded, clamped

}  // namespace rpf
