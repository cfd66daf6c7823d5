// Debug batch layout -> flow inputs, and the whole-model forward (see debug_batch.hpp).
#include "model/io/debug_batch.hpp"

#include <cmath>

#include "host/error.hpp"
#include "model/encoder/ptv3/encoder.hpp"
#include "model/encoder/ptv3/inputs.hpp"

namespace rpf {

namespace {

// A (rows, cols) float tensor of the batch, checked for size and finiteness.
Tensor batch_tensor(Device& dev, const SafeTensors& b, const char* name, int64_t rows,
                    int64_t cols) {
    auto v = b.get_f32(name);
    RPF_CHECK(static_cast<int64_t>(v.size()) == rows * cols, b.source, ": ", name, " must have ",
              rows * cols, " values, has ", v.size());
    for (float x : v) RPF_CHECK(std::isfinite(x), b.source, ": ", name, " holds NaN or Inf");
    return Tensor::from_host(dev, {rows, cols}, v);
}

}  // namespace

FlowInputs flow_inputs_from_batch(Device& dev, const SafeTensors& b) {
    const std::string& src = b.source;
    const StTensor& xt = b.get("x_t");
    RPF_CHECK(xt.shape.size() == 3 && xt.shape[2] == 3, src, ": x_t must be (B, N, 3), got ",
              shape_str(xt.shape));
    const int64_t B = xt.shape[0], N = xt.shape[1], T = B * N;
    const StTensor& pppt = b.get("points_per_part");
    RPF_CHECK(pppt.shape.size() == 2 && pppt.shape[0] == B, src,
              ": points_per_part must be (B, P)");
    auto ppp = b.get_i64("points_per_part");
    auto anchor = b.get_bool("anchor_indices");
    RPF_CHECK(static_cast<int64_t>(anchor.size()) == T, src, ": anchor_indices must be (B, N)");
    const int64_t P = pppt.shape[1];
    FlowLayout L;
    L.batch = B, L.points = N;
    for (int64_t i = 0; i < B; ++i) {
        std::vector<int64_t> counts;
        std::vector<int> anc;
        int64_t start = 0;
        for (int64_t p = 0; p < P; ++p) {
            const int64_t c = ppp[i * P + p];
            if (c == 0) continue;
            RPF_CHECK(c > 0 && start + c <= N, src, ": object ", i,
                      " points_per_part exceeds N=", N);
            counts.push_back(c);
            anc.push_back(anchor[i * N + start] ? 1 : 0);
            start += c;
        }
        RPF_CHECK(counts.size() >= 2, src, ": object ", i, " has fewer than 2 parts");
        L.points_per_part.push_back(counts);
        L.anchor_parts.push_back(anc);
    }
    FlowInputs in;
    make_flow_layout_tensors(dev, L, in);
    in.cond_coords = batch_tensor(dev, b, "pointclouds", T, 3);
    in.cond_normals = batch_tensor(dev, b, "pointclouds_normals", T, 3);
    in.x_t = batch_tensor(dev, b, "x_t", T, 3);
    in.timesteps = batch_tensor(dev, b, "timesteps", B, 1).view({B});
    in.scales = batch_tensor(dev, b, "scales", B, 1).view({B});
    return in;
}

ModelForward model_forward(ModelBundle& m, const SafeTensors& b) {
    Device& dev = m.rf->device();
    PointEncoder& enc = m.rf->mutable_encoder();
    enc.set_training(false);
    enc.set_deterministic(true);
    FlowInputs in = flow_inputs_from_batch(dev, b);
    EncoderInputs ein = encoder_inputs_from_batch(dev, b);
    RPF_CHECK(ein.batch == in.batch && ein.points == in.points, b.source, ": pointclouds is (",
              ein.batch, ", ", ein.points, ", 3), x_t (", in.batch, ", ", in.points, ", 3)");
    ag::Tape tape;
    tape.enabled = false;
    ModelForward r;
    r.batch = in.batch, r.points = in.points;
    try {
        r.features = enc.encode(tape, ein);
    } catch (const Error& e) {
        throw Error(b.source + ": " + e.what());
    }
    in.features = r.features;
    r.velocity = m.rf->flow().forward(tape, in);
    return r;
}

}  // namespace rpf
