// The PTv3 encoder (RPF's PointTransformerV3Objcentric, ptv3-encoder.md) on rpf-cl's autograd:
// serialization per stage, stem, blocks (xCPE, serialized patch attention, MLP, DropPath),
// serialized pooling and unpooling with BatchNorm, the decoder and its quirk (§6.3). Parameters
// live in an ag::ParamStore under the official state_dict names behind a prefix; BatchNorm
// running statistics are buffers kept here and saved/loaded with the weights.
#pragma once
#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "host/autograd.hpp"
#include "host/safetensors.hpp"
#include "model/encoder/encoder.hpp"
#include "model/encoder/ptv3/config.hpp"

namespace rpf {

// Intermediate geometry and features of the last forward pass (host copies), for tests and
// debugging. Filled only when a trace is attached with Ptv3Encoder::set_trace.
struct Ptv3Trace {
    struct Stage {
        int64_t points = 0;
        int depth = 0;
        std::vector<int> rows;            // curve order of each code row (CurveOrder values)
        std::vector<int64_t> code;        // (R, N) row-major
        std::vector<int32_t> order;       // (R, N)
        std::vector<int32_t> nbr;         // (N, 27)
        std::vector<int32_t> nbr_stem;    // (N, 125), stage 0 only
        std::vector<int32_t> pad, unpad;  // encoder patch layout
        std::vector<int32_t> cu_seqlens;
        std::vector<int32_t> cluster;  // (N_{s-1}) stage s >= 1: pooling_inverse
        std::vector<int32_t> idx_ptr;  // (N_s + 1)
        std::vector<float> feat;       // (N_s, C_s) encoder stage output
    };
    std::vector<Stage> stages;
};

class Ptv3Encoder : public PointEncoder {
public:
    // Registers every parameter as prefix + official name (PyTorch default initialisation
    // drawn from `seed`); BatchNorm buffers start at mean 0, var 1, count 0. Typical prefixes:
    // "" (a bare encoder file), "encoder." (pretraining), "feature_extractor.encoder." (flow).
    Ptv3Encoder(Device& dev, ag::ParamStore& params, const Ptv3Config& cfg,
                const std::string& prefix, uint64_t seed);

    // (T, out_dim) decoder features in the input point order. Object and part segments come
    // from `in`; points of one object must be contiguous. Throws rpf::Error on bad input.
    ag::Var encode(ag::Tape& tape, const EncoderInputs& in) const override;
    int out_dim() const override { return cfg_.out_channels(); }
    std::string kind() const override { return "ptv3"; }
    // {"kind":"ptv3","prefix":..,"config":{..}}
    std::string config_json() const override;

    void set_training(bool on) override { training_ = on; }
    bool training() const override { return training_; }
    // No order shuffle (rows in the listed order at every stage) and no DropPath.
    void set_deterministic(bool on) override { deterministic_ = on; }
    bool deterministic() const override { return deterministic_; }
    // Seeds the order shuffles and DropPath masks; also restarts the per-forward counter.
    void set_seed(uint64_t seed) override {
        seed_ = seed;
        calls_ = 0;
    }
    void set_trace(Ptv3Trace* t) const { trace_ = t; }

    const Ptv3Config& config() const { return cfg_; }
    const std::string& prefix() const { return prefix_; }
    // Official names (without prefix) of the parameters and of the buffers, in state_dict order.
    const std::vector<std::string>& parameter_names() const { return param_names_; }
    std::vector<std::string> buffer_names() const;
    // Every state_dict entry (parameters and buffers) with its shape, in state_dict order.
    const std::vector<std::pair<std::string, Shape>>& state_dict_shapes() const { return entries_; }
    int64_t num_parameters() const;

    // Buffers by full name (prefix + official name): running_mean/var F32, num_batches_tracked
    // I64 of shape [].
    std::map<std::string, StTensor> buffers() const override;
    // Restores buffers stored under prefix_ (names as buffers() writes them); returns the names
    // consumed. Missing buffers are an error naming the tensor.
    std::vector<std::string> load_buffers(const SafeTensors& st) override;

    // Loads parameters and buffers from a file holding the official names behind "", "encoder.",
    // "feature_extractor.encoder." or this encoder's prefix (detected from the stem weight).
    // Names and shapes must match; tensors under the detected prefix that the encoder does not
    // have are an error; tensors outside it (e.g. an overlap head) are ignored.
    void load_weights(const SafeTensors& st);
    // The state as an encoder file: official names without prefix, __metadata__ config.
    std::map<std::string, StTensor> state_dict() const;
    void save_weights(const std::string& path) const;

private:
    struct Bn {
        Tensor running_mean, running_var;  // (C)
        int64_t num_batches_tracked = 0;
    };
    struct Geometry;  // per-stage serialization, layouts, neighbour tables (encoder.cpp)

    ag::Var p(const std::string& name) const { return params_.get(prefix_ + name); }
    ag::Var linear(ag::Tape& t, const ag::Var& x, const std::string& name) const;
    ag::Var bn(ag::Tape& t, const ag::Var& x, const std::string& name) const;
    ag::Var block(ag::Tape& t, const ag::Var& x, const ag::Var& x_sp, const Geometry& g,
                  const std::string& name, int channels, int heads, int row, bool decoder,
                  float drop_rate, uint64_t dp_seed, uint64_t stream) const;

    void add_linear(const std::string& name, int in, int out, bool bias);
    void add_conv(const std::string& name, int in, int out, int kernel, bool bias);
    void add_layer_norm(const std::string& name, int channels);
    void add_batch_norm(const std::string& name, int channels);

    Device& dev_;
    ag::ParamStore& params_;
    Ptv3Config cfg_;
    std::string prefix_;
    std::vector<std::string> param_names_;
    std::vector<std::string> bn_names_;  // BatchNorm module names (official, no prefix)
    std::vector<std::pair<std::string, Shape>> entries_;
    mutable std::map<std::string, Bn> bn_;
    uint64_t init_seed_ = 0;
    bool training_ = true, deterministic_ = false;
    uint64_t seed_ = 0;
    mutable uint64_t calls_ = 0;
    mutable Ptv3Trace* trace_ = nullptr;
};

// The config of an encoder file: __metadata__ "config" (Ptv3Config JSON) or, in a flow
// checkpoint, "encoder" ({"kind":"ptv3","config":..}). Throws naming the file when absent.
Ptv3Config ptv3_config_from_file(const SafeTensors& st);

}  // namespace rpf
