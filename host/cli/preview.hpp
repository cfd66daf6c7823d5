// preview.png of `rpf assemble` and `rpf register`: a small software point renderer. Two panels
// side by side, the parts as given (left) and the best hypothesis assembled (right), one colour
// per part, each panel framed on its own points; orthographic view from above the front-right,
// z-buffered round splats shaded by depth. Written through a temporary file and a rename.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "datasets/common.hpp"

namespace rpf::cli {

struct PreviewImage {
    int width = 0, height = 0;
    std::vector<uint8_t> rgb;  // (height, width, 3)
};

// parts_before / parts_after: per part, points (n, 3) in one world frame per panel.
PreviewImage render_preview(const std::vector<std::vector<float>>& parts_before,
                            const std::vector<std::vector<float>>& parts_after,
                            int panel_size = 480);
std::string encode_png(const PreviewImage& img);
// Points to draw for a part: its vertices (point sets), or `count` points sampled uniformly on
// its surface (meshes; seeded, so the picture is reproducible).
std::vector<float> preview_points(const data::PartMesh& part, size_t count, uint64_t seed);
// x' = T x for row-major 4x4 T.
std::vector<float> transform_points(const std::vector<float>& pts, const double T[16]);
// Renders and writes path atomically.
void write_preview(const std::string& path, const std::vector<std::vector<float>>& before,
                   const std::vector<std::vector<float>>& after);

}  // namespace rpf::cli
