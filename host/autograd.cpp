// Tape, parameter store and AdamW driver (see autograd.hpp).
#include "host/autograd.hpp"

#include <cmath>

#include "host/derived_cache.hpp"
#include "host/ops/elementwise.hpp"

namespace rpf::ag {

Var constant(const Tensor& t) {
    auto v = std::make_shared<VarData>();
    v->value = t;
    return v;
}

Var leaf(const Tensor& t, const std::string& name) {
    auto v = std::make_shared<VarData>();
    v->value = t;
    v->requires_grad = true;
    v->name = name;
    return v;
}

void accumulate(VarData& v, const Tensor& g) {
    RPF_CHECK(g.numel() == v.value.numel(), "autograd: gradient ", g.describe(), " for ",
              v.name.empty() ? std::string("tensor") : v.name, " ", v.value.describe(),
              " has the wrong size");
    if (!v.grad.defined()) {
        v.grad = Tensor::empty(v.value.device(), v.value.shape());
        v.grad.copy_from(g.contiguous().view(v.value.shape()));
    } else {
        ops::axpy_(v.grad, 1.0f, g);
    }
}

bool Tape::needs(std::initializer_list<const Var*> inputs) const {
    if (!enabled) return false;
    for (const Var* v : inputs)
        if (v && *v && (*v)->requires_grad) return true;
    return false;
}

void Tape::record(const Var& out, std::function<void(const Tensor&)> backward) {
    out->requires_grad = true;
    nodes_.push_back({out, std::move(backward)});
}

void Tape::backward(const Var& loss) {
    RPF_CHECK(loss && loss->value.numel() == 1, "backward: the loss must have one element, got ",
              loss ? loss->value.describe() : std::string("null"));
    Tensor seed = Tensor::full(loss->value.device(), loss->value.shape(), 1.0f);
    accumulate(*loss, seed);
    for (auto it = nodes_.rbegin(); it != nodes_.rend(); ++it) {
        Var& out = it->out;
        if (!out->grad.defined()) continue;  // no path to the loss
        it->fn(out->grad);
        if (!out->is_param) out->grad = Tensor();  // free intermediate gradients early
    }
    nodes_.clear();
}

Var ParamStore::add(const std::string& name, const Tensor& init) {
    RPF_CHECK(!has(name), "ParamStore: duplicate parameter '", name, "'");
    Var v = leaf(init, name);
    v->is_param = true;
    if (init.defined() && init.numel() > 0) derived_cache::mark(init.buffer());  // packed GEMM B
    index_[name] = params_.size();
    params_.push_back(v);
    return v;
}

Var ParamStore::get(const std::string& name) const {
    auto it = index_.find(name);
    RPF_CHECK(it != index_.end(), "ParamStore: no parameter named '", name, "'");
    return params_[it->second];
}

void ParamStore::zero_grad() {
    for (auto& p : params_)
        if (p->grad.defined()) p->grad.zero_();
}

int64_t ParamStore::num_parameters() const {
    int64_t n = 0;
    for (auto& p : params_) n += p->value.numel();
    return n;
}

AdamW::AdamW(ParamStore& params, ops::AdamWConfig cfg) : params_(params), cfg_(cfg) {
    // Gradients are allocated up front, so the first step already holds the same buffers as
    // every later one and the pool serves all later steps without new allocations.
    for (auto& p : params_.all())
        if (!p->grad.defined()) p->grad = Tensor::zeros(p->value.device(), p->value.shape());
    for (auto& p : params_.all()) {
        m_.push_back(Tensor::zeros(p->value.device(), p->value.shape()));
        v_.push_back(Tensor::zeros(p->value.device(), p->value.shape()));
    }
}

double AdamW::step(float lr, double max_grad_norm) {
    std::vector<Tensor*> grads;
    for (auto& p : params_.all())
        if (p->grad.defined()) grads.push_back(&p->grad);
    double norm = 0.0;
    if (max_grad_norm > 0) {
        norm = ops::clip_grad_norm(grads, max_grad_norm);
    } else {
        for (Tensor* g : grads) norm += ops::sum_of_squares(*g);
        norm = std::sqrt(norm);
    }
    ++step_;
    const auto& ps = params_.all();
    for (size_t i = 0; i < ps.size(); ++i) {
        if (!ps[i]->grad.defined()) continue;
        ops::adamw_step(ps[i]->value, ps[i]->grad, m_[i], v_[i], cfg_, lr, step_);
    }
    return norm;
}

}  // namespace rpf::ag
