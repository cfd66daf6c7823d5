// Rectified Point Flow as the official modeling.py runs it: training objective (t = 0 data,
// t = 1 noise, x_t = (1-t) x0 + t eps, target eps - x0, U-shaped t with a = 4 clamped at 0.01,
// MSE over all points, anchor-fixed and anchor-free modes) and the ODE sampler (Euler, RK2,
// RK4 from t = 1 to 0, anchor reset in anchor-fixed mode, K generations sharing one encoding).
// RK2 is Heun's method (v at t and at t - dt after an Euler predictor), as the official
// sampler.py; RK4 evaluates at t, t - dt/2, t - dt/2, t - dt (clamped at 0).
// Every draw (timesteps, training noise, the sampler's starting noise) comes from our Philox
// generator (host/ops/random.hpp) keyed by (seed, offset), so a seed gives the same numbers with
// every standard library and every device.
#pragma once
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "datasets/batch.hpp"
#include "host/ops/random.hpp"
#include "model/encoder/encoder.hpp"
#include "model/flow/flow_model.hpp"

namespace rpf {

enum class Integrator { kEuler, kRk2, kRk4 };
Integrator parse_integrator(const std::string& s);  // "euler", "rk2", "rk4"

// The official timestep_sampling choices we offer: u_shaped (the default), logit_normal
// (t = sigmoid(N(mean, std))) and uniform. Every scheme is then clamped to [t_min, 1], as the
// official _sample_timesteps.
enum class TimeSampling { kUShaped, kLogitNormal, kUniform };
TimeSampling parse_time_sampling(const std::string& s);  // "u_shaped", "logit_normal", "uniform"
std::string time_sampling_name(TimeSampling t);

struct FlowObjective {
    bool anchor_free = true;  // official default since v1.1
    TimeSampling t_sampling = TimeSampling::kUShaped;
    double u_shape_a = 4.0;                    // u_shaped: a
    double logit_mean = 0.0, logit_std = 1.0;  // logit_normal
    double t_min = 0.01;                       // clamp (PR #17)
};
// Refuses values outside their ranges (a > 0, std > 0, t_min in [0, 1)), naming the option.
void check_objective(const FlowObjective& o);

// u_shaped from u ~ U(-1, 1): t = (asinh(u sinh a) / a + 1) / 2, clamped to [t_min, 1].
double t_u_shaped(double u, double a, double t_min);
// One timestep per object (B values) by the objective's scheme, drawn from `rng` (U(-1, 1)
// for u_shaped, U(0, 1) for uniform, N(mean, std) for logit_normal, B values each).
std::vector<float> sample_timesteps(Device& dev, ops::RngStream& rng, const FlowObjective& o,
                                    int64_t B);

struct SamplerConfig {
    Integrator integrator = Integrator::kEuler;
    int steps = 50;       // official config value (README says 20)
    int generations = 1;  // K
    uint64_t seed = 0;    // generation k starts from N(0, I) of RngStream(seed), drawn in turn
    // Optional initial noise x_1 per generation ((T, 3) each, K of them); empty: drawn from seed.
    std::vector<std::vector<float>> noise;
    // Optional hook after every flow-model call (done, total calls); it may throw to stop.
    std::function<void(int64_t done, int64_t total)> on_velocity;
};
// Flow-model calls per generation: steps x (1 Euler, 2 RK2, 4 RK4).
int64_t velocity_calls(const SamplerConfig& sc);

// Integrates dx/dt = v(x, t) from t = 1 to t = 0 in `steps` steps (x <- x - dt v for Euler);
// `reset` (may be empty) is applied after every step and sub-step (anchor reset).
using VelocityFn = std::function<std::vector<float>(const std::vector<float>& x, float t)>;
std::vector<float> integrate_flow(const VelocityFn& v, std::vector<float> x, int steps,
                                  Integrator integrator,
                                  const std::function<void(std::vector<float>&)>& reset = {});

// Device tensors of one batch, shared by training and sampling.
struct DeviceBatch {
    FlowInputs flow;  // features left empty (filled by the encoder)
    EncoderInputs enc;
    Tensor x0;                              // (T, 3) pointclouds_gt
    std::vector<float> host_x0, host_cond;  // (T, 3)
    std::vector<uint8_t> anchor_points;     // (T,)
};
DeviceBatch upload_batch(Device& dev, const data::Batch& b);

class RectifiedFlow {
public:
    RectifiedFlow(Device& dev, std::unique_ptr<PointEncoder> encoder, const FlowConfig& cfg,
                  ag::ParamStore& params, uint64_t seed);

    // One forward+backward; gradients accumulate into the parameters. Returns the loss.
    // Draws the B timesteps, then the (T, 3) noise, from `rng`.
    double loss_and_backward(const DeviceBatch& db, const FlowObjective& obj, ops::RngStream& rng);
    // Loss only (no gradients), e.g. validation loss with fixed draws.
    double loss(const DeviceBatch& db, const FlowObjective& obj, ops::RngStream& rng);

    // K generations of the assembled points, each (T, 3) host floats, in NORM frame.
    std::vector<std::vector<float>> sample(const DeviceBatch& db, const FlowObjective& obj,
                                           const SamplerConfig& sc);
    // The same with the features given (encode_eval of the same batch).
    std::vector<std::vector<float>> sample(const DeviceBatch& db, const FlowObjective& obj,
                                           const SamplerConfig& sc, const ag::Var& feats);
    // The encoder features of a batch in eval mode, as sample() computes them once for all K.
    ag::Var encode_eval(const DeviceBatch& db);
    // One flow-model call on host arrays: v(x_t, t), x_t (T, 3), t (B,) -> (T, 3).
    std::vector<float> velocity_host(const DeviceBatch& db, const ag::Var& feats,
                                     const std::vector<float>& x_t,
                                     const std::vector<float>& t) const;

    const FlowModel& flow() const { return flow_; }
    const PointEncoder& encoder() const { return *encoder_; }
    PointEncoder& mutable_encoder() { return *encoder_; }
    Device& device() const { return dev_; }
    // A frozen encoder runs in eval mode (BatchNorm running statistics, no DropPath) in training
    // too; the trainer also takes its parameters off the tape (TrainOptions::freeze_encoder).
    void set_encoder_frozen(bool on) { encoder_frozen_ = on; }
    bool encoder_frozen() const { return encoder_frozen_; }

private:
    ag::Var velocity(ag::Tape& tape, const DeviceBatch& db, const ag::Var& feats,
                     const std::vector<float>& x_t, const std::vector<float>& t) const;
    double objective(const DeviceBatch& db, const FlowObjective& obj, ops::RngStream& rng,
                     bool backward);

    Device& dev_;
    std::unique_ptr<PointEncoder> encoder_;
    FlowModel flow_;
    bool encoder_frozen_ = false;
};

}  // namespace rpf
