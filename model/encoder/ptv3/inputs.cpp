// Encoder inputs from batch tensors (see inputs.hpp).
#include "model/encoder/ptv3/inputs.hpp"

#include <cmath>

namespace rpf {

EncoderInputs encoder_inputs_from_host(Device& dev, int64_t B, int64_t N,
                                       const std::vector<float>& coords,
                                       const std::vector<float>& normals,
                                       const std::vector<std::vector<int64_t>>& parts,
                                       const std::string& src) {
    RPF_CHECK(B > 0 && N > 0, src, ": empty batch (B = ", B, ", N = ", N, ")");
    const int64_t T = B * N;
    RPF_CHECK(static_cast<int64_t>(coords.size()) == T * 3, src, ": pointclouds holds ",
              coords.size(), " values, expected B*N*3 = ", T * 3);
    RPF_CHECK(static_cast<int64_t>(normals.size()) == T * 3, src, ": pointclouds_normals holds ",
              normals.size(), " values, expected B*N*3 = ", T * 3);
    RPF_CHECK(static_cast<int64_t>(parts.size()) == B, src, ": ", parts.size(),
              " objects described by points_per_part, the batch has ", B);
    for (size_t i = 0; i < coords.size(); ++i) {
        RPF_CHECK(std::isfinite(coords[i]), src, ": pointclouds holds NaN or Inf (point ", i / 3,
                  ")");
        RPF_CHECK(std::isfinite(normals[i]), src, ": pointclouds_normals holds NaN or Inf (point ",
                  i / 3, ")");
    }
    std::vector<int32_t> part_cu{0}, obj_cu{0};
    int64_t total = 0;
    for (int64_t b = 0; b < B; ++b) {
        int64_t n = 0;
        for (size_t p = 0; p < parts[b].size(); ++p) {
            int64_t c = parts[b][p];
            RPF_CHECK(c > 0, src, ": object ", b, " part ", p, " has ", c, " points");
            n += c;
            total += c;
            part_cu.push_back(static_cast<int32_t>(total));
        }
        RPF_CHECK(n == N, src, ": object ", b, " has ", n, " points in its parts, the batch has ",
                  N, " per object");
        obj_cu.push_back(static_cast<int32_t>(total));
    }
    RPF_CHECK(T < (int64_t(1) << 31), src, ": ", T, " points exceed the int32 index range");
    EncoderInputs in;
    in.coords = Tensor::from_host(dev, {T, 3}, coords);
    in.normals = Tensor::from_host(dev, {T, 3}, normals);
    in.part_segments = ops::attention_segments(dev, part_cu);
    in.object_segments = ops::attention_segments(dev, obj_cu);
    in.batch = B;
    in.points = N;
    return in;
}

EncoderInputs encoder_inputs_from_batch(Device& dev, const SafeTensors& b) {
    const std::string& src = b.source;
    const StTensor& pc = b.get("pointclouds");
    RPF_CHECK(pc.shape.size() == 3 && pc.shape[2] == 3, src,
              ": pointclouds must be (B, N, 3), got ", shape_str(pc.shape));
    const int64_t B = pc.shape[0], N = pc.shape[1];
    const StTensor& nm = b.get("pointclouds_normals");
    RPF_CHECK(nm.shape == pc.shape, src, ": pointclouds_normals has shape ", shape_str(nm.shape),
              ", pointclouds ", shape_str(pc.shape));
    const StTensor& pp = b.get("points_per_part");
    RPF_CHECK(pp.shape.size() == 2 && pp.shape[0] == B, src,
              ": points_per_part must be (B, P) with B = ", B, ", got ", shape_str(pp.shape));
    std::vector<int64_t> ppp = b.get_i64("points_per_part");
    const int64_t P = pp.shape[1];
    std::vector<std::vector<int64_t>> parts(B);
    for (int64_t i = 0; i < B; ++i)
        for (int64_t q = 0; q < P; ++q) {
            int64_t c = ppp[i * P + q];
            RPF_CHECK(c >= 0, src, ": points_per_part[", i, "][", q, "] = ", c, " is negative");
            if (c > 0) parts[i].push_back(c);
        }
    return encoder_inputs_from_host(dev, B, N, b.get_f32("pointclouds"),
                                    b.get_f32("pointclouds_normals"), parts, src);
}

}  // namespace rpf
