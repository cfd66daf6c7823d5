// PointCloudDiT forward on the autograd tape (see flow_model.hpp for the contract).
#include "model/flow/flow_model.hpp"

#include <cmath>
#include <random>

#include "host/autograd_ops.hpp"
#include "host/ops/embed.hpp"
#include "host/ops/gather_scatter.hpp"

namespace rpf {

void make_flow_layout_tensors(Device& dev, const FlowLayout& L, FlowInputs& in) {
    RPF_CHECK(static_cast<int64_t>(L.points_per_part.size()) == L.batch,
              "flow layout: ", L.points_per_part.size(), " objects described for batch ", L.batch);
    std::vector<int32_t> part_cu = {0}, obj_cu = {0};
    std::vector<float> onehot;
    onehot.reserve(static_cast<size_t>(L.batch * L.points * 2));
    int64_t total = 0;
    for (int64_t b = 0; b < L.batch; ++b) {
        int64_t n = 0;
        for (size_t p = 0; p < L.points_per_part[b].size(); ++p) {
            int64_t c = L.points_per_part[b][p];
            RPF_CHECK(c > 0, "flow layout: object ", b, " part ", p, " has no points");
            n += c;
            total += c;
            part_cu.push_back(static_cast<int32_t>(total));
            int anchor =
                b < static_cast<int64_t>(L.anchor_parts.size()) && p < L.anchor_parts[b].size()
                    ? L.anchor_parts[b][p]
                    : 0;
            for (int64_t i = 0; i < c; ++i) {
                onehot.push_back(anchor ? 0.0f : 1.0f);
                onehot.push_back(anchor ? 1.0f : 0.0f);
            }
        }
        RPF_CHECK(n == L.points, "flow layout: object ", b, " has ", n,
                  " points in its parts, the batch has ", L.points, " per object");
        obj_cu.push_back(static_cast<int32_t>(total));
    }
    in.part_segments = ops::attention_segments(dev, part_cu);
    in.object_segments = ops::attention_segments(dev, obj_cu);
    in.anchor_onehot = Tensor::from_host(dev, {total, 2}, onehot);
    std::vector<int32_t> obj(static_cast<size_t>(total));
    for (int64_t i = 0; i < total; ++i) obj[i] = static_cast<int32_t>(i / L.points);
    in.point_object = Tensor::from_host_i32(dev, {total}, obj);
    in.batch = L.batch;
    in.points = L.points;
}

namespace {
// nn.Linear default init: weight and bias ~ U(-1/sqrt(fan_in), 1/sqrt(fan_in)).
void add_linear(Device& dev, ag::ParamStore& ps, std::mt19937_64& rng, const std::string& name,
                int64_t in, int64_t out, bool bias) {
    float bound = 1.0f / std::sqrt(static_cast<float>(in));
    std::uniform_real_distribution<float> u(-bound, bound);
    std::vector<float> w(static_cast<size_t>(in * out));
    for (auto& x : w) x = u(rng);
    ps.add(name + ".weight", Tensor::from_host(dev, {out, in}, w));
    if (bias) {
        std::vector<float> b(static_cast<size_t>(out));
        for (auto& x : b) x = u(rng);
        ps.add(name + ".bias", Tensor::from_host(dev, {out}, b));
    }
}
}  // namespace

FlowModel::FlowModel(Device& dev, const FlowConfig& cfg, ag::ParamStore& ps, uint64_t seed)
    : dev_(dev), cfg_(cfg), params_(ps) {
    RPF_CHECK(cfg.embed_dim % cfg.num_heads == 0, "flow model: embed_dim ", cfg.embed_dim,
              " is not divisible by num_heads ", cfg.num_heads);
    std::mt19937_64 rng(seed);
    const int64_t C = cfg.embed_dim, H = cfg.num_heads, D = cfg.head_dim();
    {
        std::normal_distribution<float> nd(0.0f, 1.0f);  // nn.Embedding init
        std::vector<float> e(static_cast<size_t>(2 * C));
        for (auto& x : e) x = nd(rng);
        ps.add("anchor_part_emb.weight", Tensor::from_host(dev, {2, C}, e));
    }
    add_linear(dev, ps, rng, "encoding_manager.emb_proj", embed_input_dim(cfg.in_dim), C, true);
    for (int l = 0; l < cfg.num_layers; ++l) {
        std::string pre = "transformer_layers." + std::to_string(l) + ".";
        for (const char* br : {"self", "global"}) {
            std::string b = pre + br;
            add_linear(dev, ps, rng, b + "_prenorm.timestep_embedder.linear_1", kTimeChannels, C,
                       true);
            add_linear(dev, ps, rng, b + "_prenorm.timestep_embedder.linear_2", C, C, true);
            add_linear(dev, ps, rng, b + "_prenorm.linear", C, 2 * C, true);
            add_linear(dev, ps, rng, b + "_qkv_proj", C, 3 * C, false);
            add_linear(dev, ps, rng, b + "_out_proj", C, C, true);
            ps.add(b + "_q_norm.gamma", Tensor::full(dev, {H, D}, 1.0f));
            ps.add(b + "_k_norm.gamma", Tensor::full(dev, {H, D}, 1.0f));
        }
        ps.add(pre + "ff_norm.weight", Tensor::full(dev, {C}, 1.0f));
        ps.add(pre + "ff_norm.bias", Tensor::zeros(dev, {C}));
        add_linear(dev, ps, rng, pre + "ff.net.0.proj", C, 8 * C, true);
        add_linear(dev, ps, rng, pre + "ff.net.2", 4 * C, C, true);
    }
    add_linear(dev, ps, rng, "final_mlp.0", C, C, true);
    add_linear(dev, ps, rng, "final_mlp.2", C, C / 2, true);
    add_linear(dev, ps, rng, "final_mlp.4", C / 2, cfg.out_dim, false);
}

ag::Var FlowModel::adaln_mod(ag::Tape& tape, const std::string& pre, const ag::Var& temb) const {
    // AdaptiveLayerNorm: linear(SiLU(TimestepEmbedding(Timesteps(t))))
    ag::Var e = ag::linear(tape, temb, p(pre + ".timestep_embedder.linear_1.weight"),
                           p(pre + ".timestep_embedder.linear_1.bias"));
    e = ag::activation(tape, ops::Act::kSilu, e);
    e = ag::linear(tape, e, p(pre + ".timestep_embedder.linear_2.weight"),
                   p(pre + ".timestep_embedder.linear_2.bias"));
    e = ag::activation(tape, ops::Act::kSilu, e);
    return ag::linear(tape, e, p(pre + ".linear.weight"), p(pre + ".linear.bias"));  // (B, 2C)
}

ag::Var FlowModel::attention_block(ag::Tape& tape, const std::string& pre, const ag::Var& h,
                                   const ag::Var& temb, const ops::AttnSegments& seg, int64_t B,
                                   int64_t N) const {
    const int64_t C = cfg_.embed_dim;
    ag::Var mod = adaln_mod(tape, pre + "_prenorm", temb);
    ag::Var x = ag::adaln(tape, ag::view(tape, h, {B, N, C}), mod);
    ag::Var qkv =
        ag::linear(tape, ag::view(tape, x, {B * N, C}), p(pre + "_qkv_proj.weight"), nullptr);
    qkv = ag::qk_norm_packed(tape, qkv, p(pre + "_q_norm.gamma"), p(pre + "_k_norm.gamma"),
                             cfg_.num_heads);
    ag::Var o = ag::attention(tape, qkv, seg, cfg_.num_heads);
    o = ag::linear(tape, o, p(pre + "_out_proj.weight"), p(pre + "_out_proj.bias"));
    return ag::add(tape, h, o);
}

ag::Var FlowModel::forward(ag::Tape& tape, const FlowInputs& in) const {
    const int64_t B = in.batch, N = in.points, T = B * N, C = cfg_.embed_dim;
    check_shape("flow forward", "features", in.features->value, {T, cfg_.in_dim});
    check_shape("flow forward", "x_t", in.x_t, {T, 3});
    check_shape("flow forward", "pointclouds", in.cond_coords, {T, 3});
    check_shape("flow forward", "pointclouds_normals", in.cond_normals, {T, 3});
    check_shape("flow forward", "timesteps", in.timesteps, {B});
    check_shape("flow forward", "scales", in.scales, {B});
    check_shape("flow forward", "anchor one-hot", in.anchor_onehot, {T, 2});

    // Input embedding: concat[feat, γ(coord), γ(x_t), γ(normal), γ(scale)] -> emb_proj. The
    // encodings are computed on the device straight into column blocks of one (T, 210) tensor
    // (no host round trip); γ(scale) is encoded per object and gathered to its points.
    const int64_t w3 = ops::nerf_width(3, kMultires), w1 = ops::nerf_width(1, kMultires);
    Tensor encs = Tensor::empty(dev_, {T, 3 * w3 + w1});
    const Tensor* srcs[3] = {&in.cond_coords, &in.x_t, &in.cond_normals};
    for (int s = 0; s < 3; ++s) {
        Tensor block = encs.narrow(1, s * w3, w3);
        ops::nerf_encoding_fwd_into(*srcs[s], kMultires, true, block);
    }
    Tensor point_object = in.point_object;
    if (!point_object.defined()) {
        std::vector<int32_t> obj(static_cast<size_t>(T));
        for (int64_t i = 0; i < T; ++i) obj[i] = static_cast<int32_t>(i / N);
        point_object = Tensor::from_host_i32(dev_, {T}, obj);
    }
    Tensor scale_obj = ops::nerf_encoding_fwd(in.scales.contiguous().view({B, 1}), kMultires, true);
    encs.narrow(1, 3 * w3, w1).copy_from(ops::gather_rows(scale_obj, point_object));
    ag::Var x = ag::concat_cols(tape, {in.features, ag::constant(encs)});
    ag::Var h = ag::linear(tape, x, p("encoding_manager.emb_proj.weight"),
                           p("encoding_manager.emb_proj.bias"));
    // anchor_part_emb[is_anchor] as one-hot (T, 2) @ E (2, C)
    ag::Var anchor = ag::matmul(tape, ag::constant(in.anchor_onehot), p("anchor_part_emb.weight"));
    h = ag::add(tape, h, anchor);

    ops::TimestepEmbedConfig tcfg;  // diffusers Timesteps(256, flip_sin_to_cos, shift 0)
    tcfg.dim = kTimeChannels;
    ag::Var temb = ag::constant(ops::timestep_embedding_fwd(in.timesteps.contiguous(), tcfg));
    for (int l = 0; l < cfg_.num_layers; ++l) {
        std::string pre = "transformer_layers." + std::to_string(l) + ".";
        h = attention_block(tape, pre + "self", h, temb, in.part_segments, B, N);
        h = attention_block(tape, pre + "global", h, temb, in.object_segments, B, N);
        ag::Var z = ag::layer_norm(tape, h, p(pre + "ff_norm.weight"), p(pre + "ff_norm.bias"));
        z = ag::linear(tape, z, p(pre + "ff.net.0.proj.weight"), p(pre + "ff.net.0.proj.bias"));
        z = ag::geglu(tape, z);
        z = ag::linear(tape, z, p(pre + "ff.net.2.weight"), p(pre + "ff.net.2.bias"));
        h = ag::add(tape, h, z);
    }
    ag::Var o = ag::linear(tape, h, p("final_mlp.0.weight"), p("final_mlp.0.bias"));
    o = ag::activation(tape, ops::Act::kSilu, o);
    o = ag::linear(tape, o, p("final_mlp.2.weight"), p("final_mlp.2.bias"));
    o = ag::activation(tape, ops::Act::kSilu, o);
    (void)C;
    return ag::linear(tape, o, p("final_mlp.4.weight"), nullptr);
}

}  // namespace rpf
