// PTv3 encoder: parameter registration under the official names, the forward pass on the
// autograd tape (ptv3-encoder.md §2-§6), BatchNorm buffers, weight files.
#include "model/encoder/ptv3/encoder.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <nlohmann/json.hpp>
#include <random>
#include <set>

#include "host/autograd_ops.hpp"
#include "host/autograd_sparse.hpp"
#include "host/env.hpp"
#include "host/ops/serialize.hpp"
#include "host/tensor_io.hpp"

namespace rpf {

namespace {
std::string str(int v) { return std::to_string(v); }

// splitmix64: decorrelates (seed, call) pairs into a stream seed.
uint64_t mix(uint64_t x) {
    x += 0x9e3779b97f4a7c15ull;
    x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ull;
    x = (x ^ (x >> 27)) * 0x94d049bb133111ebull;
    return x ^ (x >> 31);
}

// A permutation of [0, n): identity when !shuffle, else Fisher-Yates from rng (portable).
std::vector<int> draw_perm(std::mt19937_64& rng, int n, bool shuffle) {
    std::vector<int> p(n);
    for (int i = 0; i < n; ++i) p[static_cast<size_t>(i)] = i;
    if (shuffle)
        for (int i = n - 1; i > 0; --i) std::swap(p[i], p[static_cast<int>(rng() % (i + 1))]);
    return p;
}

std::vector<float> linspace(double a, double b, int n) {
    std::vector<float> v(n);
    for (int i = 0; i < n; ++i) v[i] = static_cast<float>(n == 1 ? a : a + (b - a) * i / (n - 1));
    return v;
}
}  // namespace

// Everything a stage's blocks need, built once per forward (decoder stage s reuses it).
struct Ptv3Encoder::Geometry {
    int64_t n = 0;
    Tensor grid;    // (N, 3) i32
    Tensor object;  // (N) i32
    ops::Serialization ser;
    ag::NbrTable nbr;  // 3x3x3 neighbours
    struct Layout {
        int patch = 0;
        ops::PatchLayout pl;
        std::vector<Tensor> order_pad, inv_pad;  // per code row: (N') and (N) i32
        // Every object fits one patch: each patch is a whole object, attention within it does
        // not depend on the row order, and the gathers into/out of serialized order are skipped
        // (the stage's points are grouped by object, so pl.cu are the object offsets).
        bool whole_objects = false;
    };
    Layout enc, dec;
    ops::Pooling pool;  // s >= 1: how this stage came from s - 1
};

// ------------------------------------------------------------------ construction

void Ptv3Encoder::add_linear(const std::string& name, int in, int out, bool bias) {
    std::mt19937_64 rng(mix(init_seed_ ^ std::hash<std::string>{}(name)));
    float bound = 1.0f / std::sqrt(static_cast<float>(in));
    std::uniform_real_distribution<float> u(-bound, bound);
    std::vector<float> w(static_cast<size_t>(in) * out);
    for (auto& x : w) x = u(rng);
    params_.add(prefix_ + name + ".weight", Tensor::from_host(dev_, {out, in}, w));
    param_names_.push_back(name + ".weight");
    entries_.push_back({name + ".weight", {out, in}});
    if (bias) {
        std::vector<float> b(out);
        for (auto& x : b) x = u(rng);
        params_.add(prefix_ + name + ".bias", Tensor::from_host(dev_, {out}, b));
        param_names_.push_back(name + ".bias");
        entries_.push_back({name + ".bias", {out}});
    }
}

// spconv SubMConv3d: weight (Cout, k, k, k, Cin) (KRSC), kaiming-uniform(a = sqrt 5), i.e.
// U(+-1/sqrt(fan_in)) with fan_in = k^3 Cin; bias the same bound.
void Ptv3Encoder::add_conv(const std::string& name, int in, int out, int k, bool bias) {
    std::mt19937_64 rng(mix(init_seed_ ^ std::hash<std::string>{}(name)));
    const int64_t koff = static_cast<int64_t>(k) * k * k;
    float bound = 1.0f / std::sqrt(static_cast<float>(koff * in));
    std::uniform_real_distribution<float> u(-bound, bound);
    std::vector<float> w(static_cast<size_t>(koff * in * out));
    for (auto& x : w) x = u(rng);
    Shape ws{out, k, k, k, in};
    params_.add(prefix_ + name + ".weight", Tensor::from_host(dev_, ws, w));
    param_names_.push_back(name + ".weight");
    entries_.push_back({name + ".weight", ws});
    if (bias) {
        std::vector<float> b(out);
        for (auto& x : b) x = u(rng);
        params_.add(prefix_ + name + ".bias", Tensor::from_host(dev_, {out}, b));
        param_names_.push_back(name + ".bias");
        entries_.push_back({name + ".bias", {out}});
    }
}

void Ptv3Encoder::add_layer_norm(const std::string& name, int c) {
    params_.add(prefix_ + name + ".weight", Tensor::full(dev_, {c}, 1.0f));
    params_.add(prefix_ + name + ".bias", Tensor::zeros(dev_, {c}));
    param_names_.push_back(name + ".weight");
    param_names_.push_back(name + ".bias");
    entries_.push_back({name + ".weight", {c}});
    entries_.push_back({name + ".bias", {c}});
}

void Ptv3Encoder::add_batch_norm(const std::string& name, int c) {
    add_layer_norm(name, c);  // affine weight 1, bias 0
    Bn b;
    b.running_mean = Tensor::zeros(dev_, {c});
    b.running_var = Tensor::full(dev_, {c}, 1.0f);
    bn_[name] = b;
    bn_names_.push_back(name);
    entries_.push_back({name + ".running_mean", {c}});
    entries_.push_back({name + ".running_var", {c}});
    entries_.push_back({name + ".num_batches_tracked", {}});
}

Ptv3Encoder::Ptv3Encoder(Device& dev, ag::ParamStore& params, const Ptv3Config& cfg,
                         const std::string& prefix, uint64_t seed)
    : dev_(dev), params_(params), cfg_(cfg), prefix_(prefix), init_seed_(seed), seed_(seed) {
    validate(cfg_, "PTv3 encoder");
    const int S = cfg_.num_stages();
    auto add_block = [&](const std::string& pre, int c) {
        add_conv(pre + "cpe.0", c, c, 3, true);
        add_linear(pre + "cpe.1", c, c, true);
        add_layer_norm(pre + "cpe.2", c);
        add_layer_norm(pre + "norm1.0", c);
        add_linear(pre + "attn.qkv", c, 3 * c, true);
        add_linear(pre + "attn.proj", c, c, true);
        add_layer_norm(pre + "norm2.0", c);
        add_linear(pre + "mlp.0.fc1", c, cfg_.mlp_hidden(c), true);
        add_linear(pre + "mlp.0.fc2", cfg_.mlp_hidden(c), c, true);
    };
    add_conv("embedding.stem.conv", cfg_.in_channels, cfg_.enc_channels[0], 5, false);
    add_batch_norm("embedding.stem.norm", cfg_.enc_channels[0]);
    for (int s = 0; s < S; ++s) {
        std::string pre = "enc.enc" + str(s) + ".";
        if (s > 0) {
            add_linear(pre + "down.proj", cfg_.enc_channels[s - 1], cfg_.enc_channels[s], true);
            add_batch_norm(pre + "down.norm.0", cfg_.enc_channels[s]);
        }
        for (int i = 0; i < cfg_.enc_depths[s]; ++i)
            add_block(pre + "block" + str(i) + ".", cfg_.enc_channels[s]);
    }
    for (int s = S - 2; s >= 0; --s) {
        std::string pre = "dec.dec" + str(s) + ".";
        int in_c = s + 1 < S - 1 ? cfg_.dec_channels[s + 1] : cfg_.enc_channels[S - 1];
        add_linear(pre + "up.proj.0", in_c, cfg_.dec_channels[s], true);
        add_batch_norm(pre + "up.proj.1", cfg_.dec_channels[s]);
        add_linear(pre + "up.proj_skip.0", cfg_.enc_channels[s], cfg_.dec_channels[s], true);
        add_batch_norm(pre + "up.proj_skip.1", cfg_.dec_channels[s]);
        for (int i = 0; i < cfg_.dec_depths[s]; ++i)
            add_block(pre + "block" + str(i) + ".", cfg_.dec_channels[s]);
    }
}

std::string Ptv3Encoder::config_json() const {
    nlohmann::json j = {{"kind", "ptv3"},
                        {"prefix", prefix_},
                        {"config", nlohmann::json::parse(ptv3_config_to_json(cfg_))}};
    return j.dump();
}

std::vector<std::string> Ptv3Encoder::buffer_names() const {
    std::vector<std::string> out;
    for (const auto& n : bn_names_)
        for (const char* f : {".running_mean", ".running_var", ".num_batches_tracked"})
            out.push_back(n + f);
    return out;
}

int64_t Ptv3Encoder::num_parameters() const {
    int64_t n = 0;
    for (const auto& name : param_names_) n += params_.get(prefix_ + name)->value.numel();
    return n;
}

// ------------------------------------------------------------------ forward pieces

ag::Var Ptv3Encoder::linear(ag::Tape& t, const ag::Var& x, const std::string& name) const {
    return ag::linear(t, x, p(name + ".weight"), p(name + ".bias"));
}

ag::Var Ptv3Encoder::bn(ag::Tape& t, const ag::Var& x, const std::string& name) const {
    Bn& b = bn_.at(name);
    RPF_CHECK(!training_ || x->value.size(0) >= 2, "PTv3 encoder: BatchNorm '", name, "' sees ",
              x->value.size(0),
              " point(s) in train mode; batch statistics need at least 2 (all points of the "
              "batch fell into one voxel at this stage: use eval mode or more/larger objects)");
    ag::Var y = ag::batch_norm(t, x, p(name + ".weight"), p(name + ".bias"), b.running_mean,
                               b.running_var, training_, ops::kPtv3BnMomentum, ops::kPtv3BnEps);
    if (training_) ++b.num_batches_tracked;
    return y;
}

namespace {
// RPF_PTV3_PROFILE=1: wall time per op kind inside the blocks (device drained at each mark).
struct OpProfile {
    bool on = env::integer_or(env::Knob::kPtv3Profile, 0) > 0;
    std::map<std::string, double> ms, ms_stage;
    std::string stage;  // current stage tag ("enc3"), for the per-stage split
    std::chrono::steady_clock::time_point t = std::chrono::steady_clock::now();
    void mark(Device& dev, const char* what) {
        if (!on) return;
        dev.finish();
        auto now = std::chrono::steady_clock::now();
        double d = std::chrono::duration<double, std::milli>(now - t).count();
        ms[what] += d;
        ms_stage[stage + "." + what] += d;
        t = now;
    }
};
OpProfile& op_profile() {
    static OpProfile p;
    return p;
}
}  // namespace

// Pre-norm block (§6.1). x_sp feeds the CPE conv (the decoder quirk passes the skip branch).
ag::Var Ptv3Encoder::block(ag::Tape& t, const ag::Var& x, const ag::Var& x_sp, const Geometry& g,
                           const std::string& pre, int c, int heads, int row, bool decoder,
                           float drop_rate, uint64_t dp_seed, uint64_t stream) const {
    const Geometry::Layout& L = decoder ? g.dec : g.enc;
    const bool dp_on = training_ && !deterministic_;
    OpProfile& prof = op_profile();
    prof.mark(dev_, "other");
    ag::Var w = ag::view(t, p(pre + "cpe.0.weight"), {c, 27, c});
    ag::Var h = ag::sparse_conv(t, x_sp, g.nbr, w, p(pre + "cpe.0.bias"));
    prof.mark(dev_, "conv");
    h = linear(t, h, pre + "cpe.1");
    h = ag::layer_norm(t, h, p(pre + "cpe.2.weight"), p(pre + "cpe.2.bias"), 1e-5f);
    ag::Var y = ag::add(t, x, h);

    h = ag::layer_norm(t, y, p(pre + "norm1.0.weight"), p(pre + "norm1.0.bias"), 1e-5f);
    h = linear(t, h, pre + "attn.qkv");  // (N, 3C), original order
    prof.mark(dev_, "linear+norm");
    if (L.whole_objects) {
        h = ag::attention(t, h, L.pl.cu, heads);  // one patch per object, any row order
        prof.mark(dev_, "attention");
    } else {
        h = ag::gather_rows(t, h, L.order_pad[row]);  // (N', 3C), padded serialized order
        prof.mark(dev_, "gather");
        h = ag::attention(t, h, L.pl.cu, heads);  // (N', C)
        prof.mark(dev_, "attention");
        h = ag::gather_rows(t, h, L.inv_pad[row]);  // (N, C), original order
        prof.mark(dev_, "gather");
    }
    h = linear(t, h, pre + "attn.proj");
    y = ag::drop_path_add(t, y, h, drop_rate, dp_on, dp_seed, stream * 2);

    h = ag::layer_norm(t, y, p(pre + "norm2.0.weight"), p(pre + "norm2.0.bias"), 1e-5f);
    prof.mark(dev_, "linear+norm");
    h = linear(t, h, pre + "mlp.0.fc1");
    h = ag::gelu(t, h);
    h = linear(t, h, pre + "mlp.0.fc2");
    prof.mark(dev_, "mlp");
    h = ag::drop_path_add(t, y, h, drop_rate, dp_on, dp_seed, stream * 2 + 1);
    prof.mark(dev_, "other");
    return h;
}

namespace {
void make_layout(Device& dev, const ops::Serialization& ser, int patch, int rows_needed,
                 std::vector<Tensor>& order_pad, std::vector<Tensor>& inv_pad, ops::PatchLayout& pl,
                 bool& whole_objects) {
    pl = ops::patch_layout(dev, ser.object_counts, patch);
    order_pad.assign(ser.rows.size(), Tensor());
    inv_pad.assign(ser.rows.size(), Tensor());
    whole_objects = true;
    for (int64_t n : ser.object_counts) whole_objects = whole_objects && n <= patch;
    if (whole_objects) return;
    const int R = static_cast<int>(ser.rows.size());
    for (int k = 0; k < std::min(rows_needed, R); ++k) {
        order_pad[k] = ops::compose_index(ser.order.select(0, k), pl.pad);
        inv_pad[k] = ops::compose_index(pl.unpad, ser.inverse.select(0, k));
    }
}
}  // namespace

// ------------------------------------------------------------------ forward

ag::Var Ptv3Encoder::encode(ag::Tape& tape, const EncoderInputs& in) const {
    const char* op = "PTv3 encoder";
    check_dtype(op, "coords", in.coords, DType::F32);
    check_dtype(op, "normals", in.normals, DType::F32);
    RPF_CHECK(in.coords.ndim() == 2 && in.coords.size(1) == 3 && in.coords.size(0) > 0, op,
              ": coords must be (T, 3) with T > 0, got ", in.coords.describe());
    const int64_t T = in.coords.size(0);
    check_shape(op, "normals", in.normals, {T, 3});
    RPF_CHECK(in.object_segments.count >= 1 && in.object_segments.tokens == T, op,
              ": object segments cover ", in.object_segments.tokens, " points in ",
              in.object_segments.count, " objects; the batch has ", T, " points");
    std::vector<int32_t> ocu = in.object_segments.cu.to_host_i32();
    std::vector<int32_t> object(T);
    for (int64_t b = 0; b + 1 < static_cast<int64_t>(ocu.size()); ++b) {
        RPF_CHECK(ocu[b + 1] > ocu[b], op, ": object ", b, " has no points");
        for (int32_t i = ocu[b]; i < ocu[b + 1]; ++i) object[i] = static_cast<int32_t>(b);
    }
    if (in.part_segments.cu.defined() && in.part_segments.count > 0) {
        RPF_CHECK(in.part_segments.tokens == T, op, ": part segments cover ",
                  in.part_segments.tokens, " points, the batch has ", T);
        std::vector<int32_t> pcu = in.part_segments.cu.to_host_i32();
        for (size_t q = 0; q + 1 < pcu.size(); ++q)
            RPF_CHECK(pcu[q + 1] > pcu[q], op, ": part ", q,
                      " has no points (empty parts must be "
                      "left out of the part segments)");
    }
    {
        std::vector<float> c = in.coords.to_host(), n = in.normals.to_host();
        for (size_t i = 0; i < c.size(); ++i)
            RPF_CHECK(std::isfinite(c[i]) && std::isfinite(n[i]), op, ": point ", i / 3,
                      " has a NaN or Inf ", std::isfinite(c[i]) ? "normal" : "coordinate");
    }

    const int S = cfg_.num_stages();
    std::mt19937_64 rng(mix(seed_ ^ mix(calls_++)));
    const bool shuffle = !deterministic_;
    std::vector<ops::CurveOrder> orders;
    for (const auto& o : cfg_.order) orders.push_back(ops::curve_order_from_name(o));
    const int R = static_cast<int>(orders.size());
    const uint64_t dp_seed = rng();

    // RPF_PTV3_PROFILE=1: per-section wall times on stderr (device drained at each mark).
    const bool profile = env::integer_or(env::Knob::kPtv3Profile, 0) > 0;
    auto t_last = std::chrono::steady_clock::now();
    std::string prof;
    auto mark = [&](const std::string& what) {
        if (!profile) return;
        dev_.finish();
        auto now = std::chrono::steady_clock::now();
        char buf[96];
        std::snprintf(buf, sizeof(buf), " %s %.1f", what.c_str(),
                      std::chrono::duration<double, std::milli>(now - t_last).count());
        prof += buf;
        t_last = now;
    };

    // ---- geometry of every stage
    std::vector<Geometry> geo(S);
    Tensor object_t = Tensor::from_host_i32(dev_, {T}, object);
    ops::GridCoords gc = ops::grid_coords(in.coords, static_cast<float>(cfg_.grid_size));
    geo[0].n = T;
    geo[0].grid = gc.grid;
    geo[0].object = object_t;
    geo[0].ser = ops::serialize(gc, object_t, orders, draw_perm(rng, R, shuffle));
    ag::NbrTable nbr_stem;
    nbr_stem.nbr = ops::neighbour_table(geo[0].ser, gc.grid, object_t, 5);
    for (int s = 1; s < S; ++s) {
        Geometry& g = geo[s];
        const Geometry& f = geo[s - 1];
        g.pool = ops::serialized_pool(f.ser, f.grid, f.object, orders, draw_perm(rng, R, shuffle));
        g.grid = g.pool.grid;
        g.object = g.pool.object;
        g.ser = g.pool.coarse;
        g.n = g.grid.size(0);
    }
    for (int s = 0; s < S; ++s) {
        Geometry& g = geo[s];
        // stage 0: the 3x3x3 table is the centre of the stem's 5x5x5 one (same rule R1 lookups)
        g.nbr.nbr = s == 0 ? ops::neighbour_table_inner3(nbr_stem.nbr)
                           : ops::neighbour_table(g.ser, g.grid, g.object, 3);
        g.enc.patch = cfg_.enc_patch_size[s];
        make_layout(dev_, g.ser, g.enc.patch, cfg_.enc_depths[s], g.enc.order_pad, g.enc.inv_pad,
                    g.enc.pl, g.enc.whole_objects);
        if (s < S - 1) {
            // Decoder stage s gets back the stage-s Point with the pad/unpad/cu_seqlens its
            // encoder blocks cached (ptv3-encoder.md §2.6, §3.1): the encoder's patch size,
            // whatever dec_patch_size says (it only reaches flash as max_seqlen).
            g.dec.patch = cfg_.enc_patch_size[s];
            make_layout(dev_, g.ser, g.dec.patch, cfg_.dec_depths[s], g.dec.order_pad,
                        g.dec.inv_pad, g.dec.pl, g.dec.whole_objects);
        }
    }
    if (trace_) {
        trace_->stages.assign(S, {});
        for (int s = 0; s < S; ++s) {
            auto& ts = trace_->stages[s];
            const Geometry& g = geo[s];
            ts.points = g.n;
            ts.depth = g.ser.depth;
            for (auto r : g.ser.rows) ts.rows.push_back(static_cast<int>(r));
            ts.code = g.ser.code.to_host_i64();
            ts.order = g.ser.order.to_host_i32();
            ts.nbr = g.nbr.nbr.to_host_i32();
            ts.pad = g.enc.pl.pad.to_host_i32();
            ts.unpad = g.enc.pl.unpad.to_host_i32();
            ts.cu_seqlens = g.enc.pl.cu.cu.to_host_i32();
            if (s == 0) ts.nbr_stem = nbr_stem.nbr.to_host_i32();
            if (s > 0) {
                ts.cluster = g.pool.cluster.to_host_i32();
                ts.idx_ptr = g.pool.idx_ptr.to_host_i32();
            }
        }
    }

    mark("geometry");
    // ---- stem
    const std::vector<float> enc_dp = linspace(0.0, cfg_.drop_path, [&] {
        int n = 0;
        for (int d : cfg_.enc_depths) n += d;
        return n;
    }());
    ag::Var x = ag::concat_cols(tape, {ag::constant(in.coords), ag::constant(in.normals)});
    {
        const int c0 = cfg_.enc_channels[0];
        ag::Var w = ag::view(tape, p("embedding.stem.conv.weight"), {c0, 125, cfg_.in_channels});
        x = ag::sparse_conv(tape, x, nbr_stem, w, nullptr);
        x = bn(tape, x, "embedding.stem.norm");
        x = ag::gelu(tape, x);
    }

    mark("stem");
    // ---- encoder
    std::vector<ag::Var> skips(S);
    int blk = 0;
    for (int s = 0; s < S; ++s) {
        const std::string pre = "enc.enc" + str(s) + ".";
        const Geometry& g = geo[s];
        op_profile().stage = "enc" + str(s);
        op_profile().mark(dev_, "other");
        if (s > 0) {
            x = linear(tape, x, pre + "down.proj");
            x = ag::segment_max(tape, x, g.pool.idx_ptr, g.pool.indices);  // (M, C_s)
            x = bn(tape, x, pre + "down.norm.0");
            x = ag::gelu(tape, x);
        }
        for (int i = 0; i < cfg_.enc_depths[s]; ++i, ++blk)
            x = block(tape, x, x, g, pre + "block" + str(i) + ".", cfg_.enc_channels[s],
                      cfg_.enc_num_head[s], i % R, false, enc_dp[blk], dp_seed, blk);
        skips[s] = x;
        mark("enc" + str(s));
        if (trace_) trace_->stages[s].feat = x->value.to_host();
    }

    // ---- decoder (stages S-2 .. 0); DropPath rates linspace(0, p, sum dec) sliced, reversed
    int ndec = 0;
    for (int d : cfg_.dec_depths) ndec += d;
    const std::vector<float> dec_dp = linspace(0.0, cfg_.drop_path, ndec);
    for (int s = S - 2; s >= 0; --s) {
        const std::string pre = "dec.dec" + str(s) + ".";
        const Geometry& g = geo[s];
        op_profile().stage = "dec" + str(s);
        op_profile().mark(dev_, "other");
        ag::Var up = linear(tape, x, pre + "up.proj.0");
        up = bn(tape, up, pre + "up.proj.1");
        up = ag::gelu(tape, up);
        ag::Var sk = linear(tape, skips[s], pre + "up.proj_skip.0");
        sk = bn(tape, sk, pre + "up.proj_skip.1");
        sk = ag::gelu(tape, sk);
        // up[cluster]; its backward sums over the pooling CSR (indices, idx_ptr).
        const ops::Pooling& pl = geo[s + 1].pool;
        ops::IndexCsr csr{pl.indices, pl.idx_ptr, pl.clusters};
        x = ag::add(tape, sk, ag::gather_rows(tape, up, pl.cluster, csr));
        int first = 0;
        for (int q = 0; q < s; ++q) first += cfg_.dec_depths[q];
        for (int i = 0; i < cfg_.dec_depths[s]; ++i) {
            float rate = dec_dp[first + cfg_.dec_depths[s] - 1 - i];
            // §6.3: the first block's CPE conv sees the skip projection only.
            x = block(tape, x, i == 0 ? sk : x, g, pre + "block" + str(i) + ".",
                      cfg_.dec_channels[s], cfg_.dec_num_head[s], i % R, true, rate, dp_seed,
                      1000 + blk);
            ++blk;
        }
        mark("dec" + str(s));
    }
    if (profile) {
        for (auto& [k, v] : op_profile().ms) {
            char buf[64];
            std::snprintf(buf, sizeof(buf), " | %s %.1f", k.c_str(), v);
            prof += buf;
        }
        for (auto& [k, v] : op_profile().ms_stage) {
            char buf[64];
            std::snprintf(buf, sizeof(buf), "%s %.1f\n", k.c_str(), v);
            prof += k == op_profile().ms_stage.begin()->first ? std::string("\n") + buf : buf;
        }
        for (int s = 0; s < S; ++s) prof += " n" + str(s) + "=" + std::to_string(geo[s].n);
        op_profile().ms.clear();
        op_profile().ms_stage.clear();
        std::fprintf(stderr, "ptv3 encode ms:%s\n", prof.c_str());
    }
    return x;
}

// ------------------------------------------------------------------ buffers and files

std::map<std::string, StTensor> Ptv3Encoder::buffers() const {
    std::map<std::string, StTensor> out;
    for (const auto& n : bn_names_) {
        const Bn& b = bn_.at(n);
        out[prefix_ + n + ".running_mean"] =
            st_from_f32(b.running_mean.shape(), b.running_mean.to_host());
        out[prefix_ + n + ".running_var"] =
            st_from_f32(b.running_var.shape(), b.running_var.to_host());
        out[prefix_ + n + ".num_batches_tracked"] = st_from_i64({}, {b.num_batches_tracked});
    }
    return out;
}

namespace {
// Reads running_mean/var (and num_batches_tracked when present) of one BatchNorm.
void read_bn(const SafeTensors& st, const std::string& full, int64_t c, Tensor& mean, Tensor& var,
             int64_t& count, std::vector<std::string>* used) {
    for (const char* f : {".running_mean", ".running_var"}) {
        std::string name = full + f;
        RPF_CHECK(st.contains(name), st.source, ": missing tensor '", name, "' (expected shape (",
                  c, "))");
        load_checked(st, name, st.get(name), std::string(f) == ".running_mean" ? mean : var,
                     "the encoder");
        if (used) used->push_back(name);
    }
    std::string name = full + ".num_batches_tracked";
    if (st.contains(name)) {
        const StTensor& t = st.get(name);
        RPF_CHECK(t.numel() == 1, st.source, ": tensor '", name, "' must hold one value, has ",
                  t.numel());
        count = st_to_i64(t, st.source + ": " + name)[0];
        if (used) used->push_back(name);
    }
}
}  // namespace

std::vector<std::string> Ptv3Encoder::load_buffers(const SafeTensors& st) {
    std::vector<std::string> used;
    for (const auto& n : bn_names_) {
        Bn& b = bn_.at(n);
        read_bn(st, prefix_ + n, b.running_mean.numel(), b.running_mean, b.running_var,
                b.num_batches_tracked, &used);
    }
    return used;
}

void Ptv3Encoder::load_weights(const SafeTensors& st) {
    const std::string probe = "embedding.stem.conv.weight";
    std::string file_prefix;
    bool found = false;
    for (const std::string& cand : {prefix_, std::string(), std::string("encoder."),
                                    std::string("feature_extractor.encoder.")})
        if (st.contains(cand + probe)) {
            file_prefix = cand;
            found = true;
            break;
        }
    RPF_CHECK(found, st.source, ": no PTv3 encoder weights (no '", probe,
              "' under the prefixes '', "
              "'encoder.', 'feature_extractor.encoder.' or '",
              prefix_, "')");
    std::set<std::string> known;
    for (const auto& name : param_names_) {
        const std::string fname = file_prefix + name;
        known.insert(fname);
        ag::Var v = params_.get(prefix_ + name);
        RPF_CHECK(st.contains(fname), st.source, ": missing tensor '", fname, "' (expected shape ",
                  shape_str(v->value.shape()), ")");
        load_checked(st, fname, st.get(fname), v->value, "the encoder");
    }
    for (const auto& n : bn_names_) {
        Bn& b = bn_.at(n);
        std::vector<std::string> used;
        read_bn(st, file_prefix + n, b.running_mean.numel(), b.running_mean, b.running_var,
                b.num_batches_tracked, &used);
        known.insert(used.begin(), used.end());
        known.insert(file_prefix + n + ".num_batches_tracked");
    }
    for (const auto& name : st.names()) {
        if (known.count(name) || name.compare(0, file_prefix.size(), file_prefix) != 0) continue;
        std::string rest = name.substr(file_prefix.size());
        for (const char* top : {"embedding.", "enc.", "dec."})
            RPF_CHECK(rest.compare(0, std::strlen(top), top) != 0, st.source,
                      ": unexpected tensor '", name, "' (shape ", shape_str(st.get(name).shape),
                      ") that this PTv3 config does not have");
    }
}

std::map<std::string, StTensor> Ptv3Encoder::state_dict() const {
    std::map<std::string, StTensor> out;
    for (const auto& name : param_names_) {
        ag::Var v = params_.get(prefix_ + name);
        out[name] = st_from_f32(v->value.shape(), v->value.to_host());
    }
    for (auto& [name, t] : buffers()) out[name.substr(prefix_.size())] = t;
    return out;
}

void Ptv3Encoder::save_weights(const std::string& path) const {
    write_safetensors(
        path, state_dict(),
        {{"config", ptv3_config_to_json(cfg_)}, {"format", "pt"}, {"encoder", config_json()}});
}

Ptv3Config ptv3_config_from_file(const SafeTensors& st) {
    if (auto it = st.metadata.find("encoder"); it != st.metadata.end()) {
        nlohmann::json j;
        try {
            j = nlohmann::json::parse(it->second);
        } catch (const std::exception& e) {
            throw Error(st.source + ": encoder metadata is not JSON: " + e.what());
        }
        if (j.is_object() && j.value("kind", "") == "ptv3" && j.contains("config"))
            return ptv3_config_from_json(j["config"].dump(), st.source);
    }
    auto it = st.metadata.find("config");
    RPF_CHECK(it != st.metadata.end(), st.source,
              ": no PTv3 config in __metadata__ (neither 'config' nor an 'encoder' entry of kind "
              "ptv3); head counts and patch sizes cannot be read from the weight shapes");
    return ptv3_config_from_json(it->second, st.source);
}

}  // namespace rpf
