// Exponential moving average of the weights (see ema.hpp).
#include "model/train/ema.hpp"

#include <cmath>
#include <utility>

#include "host/ops/elementwise.hpp"

namespace rpf {

ParamEma::ParamEma(ag::ParamStore& params, double decay) : params_(params), decay_(decay) {
    RPF_CHECK(std::isfinite(decay) && decay > 0 && decay < 1, "--ema must be in (0, 1), got ",
              decay, " (e.g. 0.999; leave it out for no average)");
    const auto& all = params_.all();
    for (size_t i = 0; i < all.size(); ++i) {
        if (!all[i]->requires_grad) continue;
        index_.push_back(i);
        avg_.push_back(all[i]->value.clone());
    }
}

void ParamEma::update() {
    ++updates_;
    const double c = (1 - decay_) / (1 - std::pow(decay_, double(updates_)));
    const auto& all = params_.all();
    for (size_t k = 0; k < index_.size(); ++k) {
        const Tensor& p = all[index_[k]]->value;
        ops::axpy_(avg_[k], static_cast<float>(c), ops::sub(p, avg_[k]));
    }
}

void ParamEma::swap() {
    const auto& all = params_.all();
    for (size_t k = 0; k < index_.size(); ++k) std::swap(all[index_[k]]->value, avg_[k]);
}

std::map<std::string, StTensor> ParamEma::tensors() const {
    std::map<std::string, StTensor> out;
    const auto& all = params_.all();
    for (size_t k = 0; k < index_.size(); ++k)
        out[kEmaPrefix + all[index_[k]]->name] = st_from_f32(avg_[k].shape(), avg_[k].to_host());
    return out;
}

void ParamEma::load(const SafeTensors& st, int64_t updates) {
    const auto& all = params_.all();
    for (size_t k = 0; k < index_.size(); ++k) {
        const std::string name = kEmaPrefix + all[index_[k]]->name;
        RPF_CHECK(st.contains(name), st.source, ": the run averages its weights (--ema) but '",
                  name, "' is missing");
        const StTensor& t = st.get(name);
        RPF_CHECK(t.shape == avg_[k].shape(), st.source, ": '", name, "' has shape ",
                  shape_str(t.shape), ", the model expects ", shape_str(avg_[k].shape()));
        avg_[k].write_host(st_to_f32(t, st.source + ": " + name));
    }
    updates_ = updates;
}

std::vector<std::string> ema_tensor_names(const SafeTensors& st) {
    std::vector<std::string> out;
    for (const auto& name : st.names())
        if (name.rfind(kEmaPrefix, 0) == 0) out.push_back(name);
    return out;
}

}  // namespace rpf
