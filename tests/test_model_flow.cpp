// The DiT against the PyTorch reference (scripts/dit_reference.py --golden, float64): the
// velocity (relative error < 1e-4) and the gradient of mean((v - target)^2) with respect to
// every parameter and the input features (relative error < 1e-3), for a tiny preset with
// unequal parts. Also checkpoint config inference and load errors.
#include <doctest/doctest.h>

#include <cmath>

#include "host/autograd_ops.hpp"
#include "host/safetensors.hpp"
#include "model/flow/flow_model.hpp"
#include "model/io/checkpoint.hpp"
#include "tests/grad_support.hpp"
#include "tests/ref_support.hpp"

using namespace rpf;

namespace {
std::string data_path(const std::string& f) { return std::string(RPF_TEST_DATA_DIR) + "/" + f; }

double rel_err(const std::vector<float>& got, const std::vector<float>& ref) {
    REQUIRE(got.size() == ref.size());
    double num = 0, den = 0;
    for (size_t i = 0; i < got.size(); ++i) {
        if (!std::isfinite(got[i])) return INFINITY;
        num += (double(got[i]) - ref[i]) * (double(got[i]) - ref[i]);
        den += double(ref[i]) * ref[i];
    }
    return std::sqrt(num / std::max(den, 1e-30));
}

struct Golden {
    SafeTensors weights, batch, out;
    Golden()
        : weights(read_safetensors(data_path("dit_tiny_weights.safetensors"))),
          batch(read_safetensors(data_path("dit_tiny_batch.safetensors"))),
          out(read_safetensors(data_path("dit_tiny_out.safetensors"))) {}
};

FlowInputs golden_inputs(Device& dev, const SafeTensors& b, int64_t& B, int64_t& N) {
    const StTensor& xt = b.get("x_t");
    B = xt.shape[0];
    N = xt.shape[1];
    const int64_t T = B * N;
    auto ppp = b.get_i64("points_per_part");
    const int64_t P = b.get("points_per_part").shape[1];
    auto anchor = b.get_bool("anchor_indices");
    FlowLayout L;
    L.batch = B;
    L.points = N;
    for (int64_t i = 0; i < B; ++i) {
        std::vector<int64_t> counts;
        std::vector<int> anc;
        int64_t start = 0;
        for (int64_t p = 0; p < P; ++p) {
            int64_t c = ppp[i * P + p];
            if (c == 0) continue;
            counts.push_back(c);
            anc.push_back(anchor[i * N + start] ? 1 : 0);
            start += c;
        }
        L.points_per_part.push_back(counts);
        L.anchor_parts.push_back(anc);
    }
    FlowInputs in;
    make_flow_layout_tensors(dev, L, in);
    in.cond_coords = Tensor::from_host(dev, {T, 3}, b.get_f32("pointclouds"));
    in.cond_normals = Tensor::from_host(dev, {T, 3}, b.get_f32("pointclouds_normals"));
    in.x_t = Tensor::from_host(dev, {T, 3}, b.get_f32("x_t"));
    in.timesteps = Tensor::from_host(dev, {B}, b.get_f32("timesteps"));
    in.scales = Tensor::from_host(dev, {B}, b.get_f32("scales"));
    return in;
}
}  // namespace

TEST_CASE("PointCloudDiT matches the PyTorch reference: velocity and every gradient") {
    Device& dev = test::device();
    Golden g;
    FlowConfig cfg = checkpoint_flow_config(g.weights);
    ag::ParamStore ps;
    FlowModel model(dev, cfg, ps, 1);
    load_parameters(g.weights, ps, /*strict=*/true);
    CHECK(ps.all().size() == g.weights.tensors.size());

    int64_t B = 0, N = 0;
    FlowInputs in = golden_inputs(dev, g.batch, B, N);
    const int64_t T = B * N;
    in.features =
        ag::leaf(Tensor::from_host(dev, {T, cfg.in_dim}, g.batch.get_f32("features")), "features");
    ag::Tape tape;
    ag::Var v = model.forward(tape, in);
    double e = rel_err(v->value.to_host(), g.out.get_f32("velocity"));
    INFO("velocity relative error " << e);
    CHECK(e < 1e-4);

    Tensor target = Tensor::from_host(dev, {T, 3}, g.batch.get_f32("target"));
    ag::Var loss = ag::mse_loss(tape, v, target);
    tape.backward(loss);
    int checked = 0;
    double worst = 0;
    std::string worst_name;
    for (const auto& p : ps.all()) {
        std::string key = "grad." + p->name;
        REQUIRE_MESSAGE(g.out.contains(key), key);
        REQUIRE_MESSAGE(p->grad.defined(), p->name);
        double ge = rel_err(p->grad.to_host(), g.out.get_f32(key));
        if (ge > worst) worst = ge, worst_name = p->name;
        CHECK_MESSAGE(ge < 1e-3, p->name << " gradient relative error " << ge);
        ++checked;
    }
    double fe = rel_err(in.features->grad.to_host(), g.out.get_f32("grad.features"));
    CHECK_MESSAGE(fe < 1e-3, "features gradient relative error " << fe);
    MESSAGE("checked " << checked << " parameter gradients; worst " << worst_name << " " << worst
                       << "; velocity " << e << "; features " << fe);
}

TEST_CASE("flow config from metadata or from the shapes, and clear load errors") {
    Golden g;
    FlowConfig meta = checkpoint_flow_config(g.weights);
    SafeTensors bare = g.weights;
    bare.metadata.clear();
    FlowConfig inferred = checkpoint_flow_config(bare);
    CHECK(inferred.in_dim == meta.in_dim);
    CHECK(inferred.embed_dim == meta.embed_dim);
    CHECK(inferred.num_layers == meta.num_layers);
    CHECK(inferred.num_heads == meta.num_heads);

    Device& dev = test::device();
    ag::ParamStore ps;
    FlowModel model(dev, meta, ps, 1);
    SafeTensors broken = g.weights;
    broken.tensors.erase("transformer_layers.1.global_k_norm.gamma");
    CHECK_THROWS_WITH_AS(load_parameters(broken, ps, true),
                         doctest::Contains("transformer_layers.1.global_k_norm.gamma"), Error);
    SafeTensors wrong = g.weights;
    wrong.tensors["final_mlp.0.bias"] = st_from_f32({3}, {1, 2, 3});
    CHECK_THROWS_WITH_AS(load_parameters(wrong, ps, true), doctest::Contains("final_mlp.0.bias"),
                         Error);
    SafeTensors extra = g.weights;
    extra.tensors["mystery.weight"] = st_from_f32({1}, {1});
    CHECK_THROWS_WITH_AS(load_parameters(extra, ps, true), doctest::Contains("mystery.weight"),
                         Error);
    SafeTensors prefixed = g.weights;
    prefixed.tensors.clear();
    for (auto& [k, t] : g.weights.tensors) prefixed.tensors["flow_model." + k] = t;
    CHECK_NOTHROW(load_parameters(prefixed, ps, true));
}

// Attention takes any head dim: the tiny DiT's width 64 with 2 heads (head dim 32) and with 1
// (head dim 64; the golden test above has 4 heads of 16): forward, backward, and the gradient
// of both attention projections and of the input features against central differences of the
// forward.
TEST_CASE(
    "PointCloudDiT runs and differentiates at head dims 32 and 64 (width 64, 2 and 1 heads)") {
    Device& dev = test::device();
    Golden g;
    for (int heads : {2, 1}) {  // head dims 32 and 64 at width 64
        FlowConfig cfg = checkpoint_flow_config(g.weights);
        cfg.num_layers = 1;
        cfg.num_heads = heads;
        CAPTURE(cfg.head_dim());
        ag::ParamStore ps;
        FlowModel model(dev, cfg, ps, 3);
        int64_t B = 0, N = 0;
        FlowInputs in = golden_inputs(dev, g.batch, B, N);
        const int64_t T = B * N;
        auto feat = test::randn(size_t(T * cfg.in_dim), 5);
        in.features = ag::leaf(Tensor::from_host(dev, {T, cfg.in_dim}, feat), "features");
        Tensor target = Tensor::from_host(dev, {T, 3}, g.batch.get_f32("target"));
        auto loss_of = [&]() {
            ag::Tape tape;
            tape.enabled = false;
            return double(ag::mse_loss(tape, model.forward(tape, in), target)->value.to_host()[0]);
        };
        ag::Tape tape;
        ag::Var loss = ag::mse_loss(tape, model.forward(tape, in), target);
        REQUIRE(std::isfinite(loss->value.to_host()[0]));
        tape.backward(loss);
        // the 3 largest gradient entries of each attention projection, and of the features
        for (const char* name : {"transformer_layers.0.self_qkv_proj.weight",
                                 "transformer_layers.0.global_qkv_proj.weight"})
            test::check_param_grad(ps.get(name), loss_of, 3, {1e-4, 3e-2}, name);
        test::check_param_grad(in.features, loss_of, 3, {1e-4, 3e-2}, "features");
    }
}
