// Rectified-flow objective and ODE integrators (see rectified_flow.hpp).
#include "model/flow/rectified_flow.hpp"

#include <algorithm>
#include <cmath>

#include "host/autograd_ops.hpp"

namespace rpf {

Integrator parse_integrator(const std::string& s) {
    if (s == "euler") return Integrator::kEuler;
    if (s == "rk2") return Integrator::kRk2;
    if (s == "rk4") return Integrator::kRk4;
    throw Error("--integrator must be euler, rk2 or rk4, got '" + s + "'");
}

TimeSampling parse_time_sampling(const std::string& s) {
    if (s == "u_shaped") return TimeSampling::kUShaped;
    if (s == "logit_normal") return TimeSampling::kLogitNormal;
    if (s == "uniform") return TimeSampling::kUniform;
    throw Error("--t-sampling must be u_shaped, logit_normal or uniform, got '" + s + "'");
}

std::string time_sampling_name(TimeSampling t) {
    switch (t) {
        case TimeSampling::kUShaped: return "u_shaped";
        case TimeSampling::kLogitNormal: return "logit_normal";
        case TimeSampling::kUniform: return "uniform";
    }
    return "?";
}

void check_objective(const FlowObjective& o) {
    RPF_CHECK(std::isfinite(o.u_shape_a) && o.u_shape_a > 0 && o.u_shape_a <= 20,
              "--t-ushape-a must be in (0, 20], got ", o.u_shape_a);
    RPF_CHECK(std::isfinite(o.logit_mean) && std::fabs(o.logit_mean) <= 10,
              "--t-logit-mean must be in [-10, 10], got ", o.logit_mean);
    RPF_CHECK(std::isfinite(o.logit_std) && o.logit_std > 0 && o.logit_std <= 10,
              "--t-logit-std must be in (0, 10], got ", o.logit_std);
    RPF_CHECK(std::isfinite(o.t_min) && o.t_min >= 0 && o.t_min < 1,
              "--t-min must be in [0, 1), got ", o.t_min);
}

double t_u_shaped(double u, double a, double t_min) {
    const double t = (std::asinh(u * std::sinh(a)) / a + 1.0) / 2.0;
    return std::min(1.0, std::max(t_min, t));
}

std::vector<float> sample_timesteps(Device& dev, ops::RngStream& rng, const FlowObjective& o,
                                    int64_t B) {
    std::vector<float> t(static_cast<size_t>(B));
    auto clamp = [&](double v) { return static_cast<float>(std::min(1.0, std::max(o.t_min, v))); };
    if (o.t_sampling == TimeSampling::kUShaped) {
        const std::vector<float> u = rng.uniform(dev, {B}, -1.0f, 1.0f).to_host();
        for (int64_t b = 0; b < B; ++b)
            t[b] = static_cast<float>(t_u_shaped(u[b], o.u_shape_a, o.t_min));
    } else if (o.t_sampling == TimeSampling::kUniform) {
        const std::vector<float> u = rng.uniform(dev, {B}).to_host();
        for (int64_t b = 0; b < B; ++b) t[b] = clamp(u[b]);
    } else {
        const std::vector<float> z =
            rng.normal(dev, {B}, static_cast<float>(o.logit_mean), static_cast<float>(o.logit_std))
                .to_host();
        for (int64_t b = 0; b < B; ++b) t[b] = clamp(1.0 / (1.0 + std::exp(-double(z[b]))));
    }
    return t;
}

std::vector<float> integrate_flow(const VelocityFn& vel, std::vector<float> x, int steps,
                                  Integrator integrator,
                                  const std::function<void(std::vector<float>&)>& reset_fn) {
    RPF_CHECK(steps >= 1, "sampler: steps must be >= 1, got ", steps);
    auto reset = [&](std::vector<float>& v) {
        if (reset_fn) reset_fn(v);
    };
    auto axpy = [](std::vector<float> y, float a, const std::vector<float>& v) {
        for (size_t i = 0; i < y.size(); ++i) y[i] += a * v[i];
        return y;
    };
    const float dt = 1.0f / static_cast<float>(steps);
    reset(x);
    for (int s = 0; s < steps; ++s) {
        float t = 1.0f - static_cast<float>(s) * dt;
        if (integrator == Integrator::kEuler) {
            x = axpy(x, -dt, vel(x, t));
        } else if (integrator == Integrator::kRk2) {
            // Heun, as the official sampler.py (@026b8d0): a full Euler predictor, the
            // velocity there, then the average. (The v1.1-era variant predicts half a step
            // but still averages, which is not a consistent second-order scheme.)
            auto k1 = vel(x, t);
            auto xp = axpy(x, -dt, k1);
            reset(xp);
            auto k2 = vel(xp, std::max(0.0f, t - dt));
            for (size_t i = 0; i < x.size(); ++i) x[i] -= 0.5f * dt * (k1[i] + k2[i]);
        } else {
            auto k1 = vel(x, t);
            auto x2 = axpy(x, -0.5f * dt, k1);
            reset(x2);
            auto k2 = vel(x2, t - 0.5f * dt);
            auto x3 = axpy(x, -0.5f * dt, k2);
            reset(x3);
            auto k3 = vel(x3, t - 0.5f * dt);
            auto x4 = axpy(x, -dt, k3);
            reset(x4);
            auto k4 = vel(x4, std::max(0.0f, t - dt));
            for (size_t i = 0; i < x.size(); ++i)
                x[i] -= dt / 6.0f * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
        }
        reset(x);
    }
    return x;
}

DeviceBatch upload_batch(Device& dev, const data::Batch& b) {
    DeviceBatch db;
    const int64_t B = b.B, N = b.N, T = B * N;
    RPF_CHECK(B > 0 && N > 0, "batch: empty batch");
    FlowLayout L;
    L.batch = B;
    L.points = N;
    db.anchor_points.assign(b.anchor_indices.begin(), b.anchor_indices.end());
    for (int64_t i = 0; i < B; ++i) {
        std::vector<int64_t> ppp;
        std::vector<int> anc;
        for (int p = 0; p < b.max_parts; ++p) {
            int32_t c = b.points_per_part[i * b.max_parts + p];
            if (c == 0) continue;
            ppp.push_back(c);
            anc.push_back(b.anchor_parts[i * b.max_parts + p] ? 1 : 0);
        }
        RPF_CHECK(ppp.size() >= 2, "batch: object ", b.name.empty() ? std::to_string(i) : b.name[i],
                  " has ", ppp.size(), " part(s); at least 2 are needed");
        L.points_per_part.push_back(ppp);
        L.anchor_parts.push_back(anc);
    }
    make_flow_layout_tensors(dev, L, db.flow);
    db.flow.cond_coords = Tensor::from_host(dev, {T, 3}, b.pointclouds);
    db.flow.cond_normals = Tensor::from_host(dev, {T, 3}, b.normals);
    db.flow.scales = Tensor::from_host(dev, {B}, b.scales);
    db.x0 = Tensor::from_host(dev, {T, 3}, b.pointclouds_gt);
    db.host_x0 = b.pointclouds_gt;
    db.host_cond = b.pointclouds;
    db.enc.coords = db.flow.cond_coords;
    db.enc.normals = db.flow.cond_normals;
    db.enc.part_segments = db.flow.part_segments;
    db.enc.object_segments = db.flow.object_segments;
    db.enc.batch = B;
    db.enc.points = N;
    return db;
}

RectifiedFlow::RectifiedFlow(Device& dev, std::unique_ptr<PointEncoder> encoder,
                             const FlowConfig& cfg, ag::ParamStore& params, uint64_t seed)
    : dev_(dev), encoder_(std::move(encoder)), flow_(dev, cfg, params, seed) {
    RPF_CHECK(encoder_->out_dim() == cfg.in_dim, "flow model: encoder gives ", encoder_->out_dim(),
              " features per point but in_dim is ", cfg.in_dim);
}

ag::Var RectifiedFlow::velocity(ag::Tape& tape, const DeviceBatch& db, const ag::Var& feats,
                                const std::vector<float>& x_t, const std::vector<float>& t) const {
    FlowInputs in = db.flow;
    in.features = feats;
    in.x_t = Tensor::from_host(dev_, {in.batch * in.points, 3}, x_t);
    in.timesteps = Tensor::from_host(dev_, {in.batch}, t);
    return flow_.forward(tape, in);
}

double RectifiedFlow::objective(const DeviceBatch& db, const FlowObjective& obj,
                                ops::RngStream& rng, bool backward) {
    const int64_t B = db.flow.batch, N = db.flow.points, T = B * N;
    const std::vector<float> t = sample_timesteps(dev_, rng, obj, B);
    const std::vector<float> eps = rng.normal(dev_, {T, 3}).to_host();
    std::vector<float> x_t(T * 3), target(T * 3);
    for (int64_t i = 0; i < T; ++i) {
        float tb = t[i / N];
        bool fixed = !obj.anchor_free && db.anchor_points[i];
        for (int d = 0; d < 3; ++d) {
            float x0 = db.host_x0[i * 3 + d], e = eps[i * 3 + d];
            x_t[i * 3 + d] = fixed ? x0 : (1.0f - tb) * x0 + tb * e;
            target[i * 3 + d] = fixed ? 0.0f : e - x0;
        }
    }
    ag::Tape tape;
    tape.enabled = backward;
    // train: BN batch statistics, DropPath (PTv3), unless the encoder is frozen
    encoder_->set_training(backward && !encoder_frozen_);
    ag::Var feats = encoder_->encode(tape, db.enc);
    ag::Var v = velocity(tape, db, feats, x_t, t);
    ag::Var l = ag::mse_loss(tape, v, Tensor::from_host(dev_, {T, 3}, target));
    double value = l->value.item();
    if (backward) tape.backward(l);
    return value;
}

double RectifiedFlow::loss_and_backward(const DeviceBatch& db, const FlowObjective& obj,
                                        ops::RngStream& rng) {
    return objective(db, obj, rng, true);
}

double RectifiedFlow::loss(const DeviceBatch& db, const FlowObjective& obj, ops::RngStream& rng) {
    return objective(db, obj, rng, false);
}

int64_t velocity_calls(const SamplerConfig& sc) {
    const int per = sc.integrator == Integrator::kEuler ? 1
                    : sc.integrator == Integrator::kRk2 ? 2
                                                        : 4;
    return int64_t(sc.steps) * per;
}

ag::Var RectifiedFlow::encode_eval(const DeviceBatch& db) {
    ag::Tape tape;
    tape.enabled = false;
    encoder_->set_training(false);
    return encoder_->encode(tape, db.enc);
}

std::vector<float> RectifiedFlow::velocity_host(const DeviceBatch& db, const ag::Var& feats,
                                                const std::vector<float>& x_t,
                                                const std::vector<float>& t) const {
    ag::Tape tape;
    tape.enabled = false;
    return velocity(tape, db, feats, x_t, t)->value.to_host();
}

std::vector<std::vector<float>> RectifiedFlow::sample(const DeviceBatch& db,
                                                      const FlowObjective& obj,
                                                      const SamplerConfig& sc) {
    RPF_CHECK(sc.steps >= 1, "sampler: steps must be >= 1, got ", sc.steps);
    RPF_CHECK(sc.generations >= 1, "sampler: generations must be >= 1, got ", sc.generations);
    return sample(db, obj, sc, encode_eval(db));  // one encoding for all K generations
}

std::vector<std::vector<float>> RectifiedFlow::sample(const DeviceBatch& db,
                                                      const FlowObjective& obj,
                                                      const SamplerConfig& sc,
                                                      const ag::Var& feats) {
    RPF_CHECK(sc.steps >= 1, "sampler: steps must be >= 1, got ", sc.steps);
    RPF_CHECK(sc.generations >= 1, "sampler: generations must be >= 1, got ", sc.generations);
    const int64_t B = db.flow.batch, N = db.flow.points, T = B * N;
    RPF_CHECK(sc.noise.empty() || sc.noise.size() == size_t(sc.generations),
              "sampler: ", sc.noise.size(), " noise arrays given for ", sc.generations,
              " generations");
    for (const auto& e : sc.noise)
        RPF_CHECK(e.size() == size_t(T) * 3, "sampler: a noise array has ", e.size() / 3,
                  " points, the batch has ", T);
    ag::Tape tape;
    tape.enabled = false;
    ops::RngStream rng(sc.seed);
    auto reset_anchor = [&](std::vector<float>& x) {
        if (obj.anchor_free) return;
        for (int64_t i = 0; i < T; ++i)
            if (db.anchor_points[i])
                for (int d = 0; d < 3; ++d) x[i * 3 + d] = db.host_cond[i * 3 + d];
    };
    const int64_t total = velocity_calls(sc) * sc.generations;
    int64_t done = 0;
    auto vel = [&](const std::vector<float>& x, float t) {
        std::vector<float> tt(B, t);
        auto v = velocity(tape, db, feats, x, tt)->value.to_host();
        if (sc.on_velocity) sc.on_velocity(++done, total);
        return v;
    };
    std::vector<std::vector<float>> out;
    for (int k = 0; k < sc.generations; ++k) {
        // generation k: the given noise, else N(0, I) of RngStream(seed), drawn in turn
        std::vector<float> x =
            sc.noise.empty() ? rng.normal(dev_, {T, 3}).to_host() : sc.noise[size_t(k)];
        x = integrate_flow(vel, std::move(x), sc.steps, sc.integrator, reset_anchor);
        out.push_back(std::move(x));
    }
    return out;
}

}  // namespace rpf
