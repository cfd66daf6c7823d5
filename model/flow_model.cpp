// PointCloudDiT forward on the autograd tape (see flow_model.hpp for the contract).
#include "model/flow_model.hpp"

#include <cmath>
#include <random>

#include "host/autograd_ops.hpp"

namespace rpf {

std::vector<float> nerf_encode_host(const std::vector<float>& p, int64_t rows, int dims) {
    const int width = dims * (1 + 2 * FlowModel::kMultires);
    std::vector<float> out(static_cast<size_t>(rows) * width);
    for (int64_t r = 0; r < rows; ++r) {
        float* o = out.data() + r * width;
        const float* x = p.data() + r * dims;
        for (int d = 0; d < dims; ++d) o[d] = x[d];
        for (int k = 0; k < FlowModel::kMultires; ++k) {
            float f = static_cast<float>(1 << k);
            for (int d = 0; d < dims; ++d) {
                o[dims + (2 * k) * dims + d] = std::sin(x[d] * f);
                o[dims + (2 * k + 1) * dims + d] = std::cos(x[d] * f);
            }
        }
    }
    return out;
}

std::vector<float> timestep_sinusoid_host(const std::vector<float>& t, int channels) {
    const int half = channels / 2;
    std::vector<float> out(t.size() * channels);
    for (size_t b = 0; b < t.size(); ++b)
        for (int k = 0; k < half; ++k) {
            float w = std::exp(-std::log(10000.0f) * static_cast<float>(k) / static_cast<float>(half));
            float a = t[b] * w;
            out[b * channels + k] = std::cos(a);
            out[b * channels + half + k] = std::sin(a);
        }
    return out;
}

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
            int anchor = b < static_cast<int64_t>(L.anchor_parts.size()) &&
                                 p < L.anchor_parts[b].size() ? L.anchor_parts[b][p] : 0;
            for (int64_t i = 0; i < c; ++i) {
                onehot.push_back(anchor ? 0.0f : 1.0f);
                onehot.push_back(anchor ? 1.0f : 0.0f);
            }
        }
        RPF_CHECK(n == L.points, "flow layout: object ", b, " has ", n, " points in its parts, the batch has ",
                  L.points, " per object");
        obj_cu.push_back(static_cast<int32_t>(total));
    }
    in.part_segments = ops::attention_segments(dev, part_cu);
    in.object_segments = ops::attention_segments(dev, obj_cu);
    in.anchor_onehot = Tensor::from_host(dev, {total, 2}, onehot);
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
            add_linear(dev, ps, rng, b + "_prenorm.timestep_embedder.linear_1", kTimeChannels, C, true);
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
                                   const ag::Var& temb, const ops::AttnSegments& seg,
                                   int64_t B, int64_t N) const {
    const int64_t C = cfg_.embed_dim;
    ag::Var mod = adaln_mod(tape, pre + "_prenorm", temb);
    ag::Var x = ag::adaln(tape, ag::view(tape, h, {B, N, C}), mod);
    ag::Var qkv = ag::linear(tape, ag::view(tape, x, {B * N, C}), p(pre + "_qkv_proj.weight"), nullptr);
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

    // Input embedding: concat[feat, γ(coord), γ(x_t), γ(normal), γ(scale)] -> emb_proj.
    auto enc = [&](const Tensor& t, int dims) {
        std::vector<float> h = t.to_host();
        return ag::constant(Tensor::from_host(dev_, {t.size(0), dims * 21}, nerf_encode_host(h, t.size(0), dims)));
    };
    std::vector<float> sc = in.scales.to_host(), sc_pts(static_cast<size_t>(T));
    for (int64_t b = 0; b < B; ++b)
        for (int64_t i = 0; i < N; ++i) sc_pts[b * N + i] = sc[b];
    ag::Var scale_emb = ag::constant(Tensor::from_host(dev_, {T, 21}, nerf_encode_host(sc_pts, T, 1)));
    ag::Var x = ag::concat_cols(tape, {in.features, enc(in.cond_coords, 3), enc(in.x_t, 3),
                                       enc(in.cond_normals, 3), scale_emb});
    ag::Var h = ag::linear(tape, x, p("encoding_manager.emb_proj.weight"), p("encoding_manager.emb_proj.bias"));
    // anchor_part_emb[is_anchor] as one-hot (T, 2) @ E (2, C)
    ag::Var anchor = ag::matmul(tape, ag::constant(in.anchor_onehot), p("anchor_part_emb.weight"));
    h = ag::add(tape, h, anchor);

    ag::Var temb = ag::constant(Tensor::from_host(
        dev_, {B, kTimeChannels}, timestep_sinusoid_host(in.timesteps.to_host(), kTimeChannels)));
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
