// A small reverse-mode autograd: Vars (a tensor, its gradient, a name), a Tape of backward
// closures recorded by the ops in host/autograd_ops.hpp, backward in reverse order, and a
// ParamStore of named parameters with zero_grad and AdamW.
// Accumulation contract: every backward closure ADDS into its inputs' grads (+=), so a Var
// used twice receives the sum; intermediate grads are freed as soon as their closure has run.
#pragma once
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "host/ops/optim.hpp"
#include "host/tensor.hpp"

namespace rpf::ag {

struct VarData {
    Tensor value;
    Tensor grad;  // undefined until a gradient arrives
    bool requires_grad = false;
    bool is_param = false;  // parameters keep their grad across tape clears
    std::string name;
};
using Var = std::shared_ptr<VarData>;

Var constant(const Tensor& t);                            // no gradient
Var leaf(const Tensor& t, const std::string& name = "");  // requires a gradient

// grad += g (allocating the grad on first use).
void accumulate(VarData& v, const Tensor& g);

class Tape {
public:
    // True when any input needs a gradient and recording is on.
    bool needs(std::initializer_list<const Var*> inputs) const;
    // Records `backward`, which reads `out->grad` and accumulates into its inputs.
    void record(const Var& out, std::function<void(const Tensor& dout)> backward);
    // Seeds d(loss)/d(loss) = 1 (loss must have one element) and runs every closure in reverse.
    void backward(const Var& loss);
    void clear() { nodes_.clear(); }
    size_t size() const { return nodes_.size(); }
    bool enabled = true;  // set false for inference (no_grad)

private:
    struct Node {
        Var out;
        std::function<void(const Tensor&)> fn;
    };
    std::vector<Node> nodes_;
};

// Named parameters in registration order; names are the official state_dict keys.
class ParamStore {
public:
    Var add(const std::string& name, const Tensor& init);
    Var get(const std::string& name) const;  // throws naming the missing parameter
    bool has(const std::string& name) const { return index_.count(name) != 0; }
    const std::vector<Var>& all() const { return params_; }
    void zero_grad();
    int64_t num_parameters() const;

private:
    std::vector<Var> params_;
    std::map<std::string, size_t> index_;
};

// AdamW over a ParamStore, with moment buffers per parameter, and global-norm clipping.
class AdamW {
public:
    AdamW(ParamStore& params, ops::AdamWConfig cfg);
    // Clips (if max_grad_norm > 0), then steps every parameter that has a grad; returns the
    // gradient norm before clipping.
    double step(float lr, double max_grad_norm);
    int64_t step_count() const { return step_; }
    void set_step_count(int64_t s) { step_ = s; }
    // Moments by parameter name ("exp_avg", "exp_avg_sq"), for checkpoints.
    Tensor& moment1(size_t i) { return m_[i]; }
    Tensor& moment2(size_t i) { return v_[i]; }
    const ops::AdamWConfig& config() const { return cfg_; }

private:
    ParamStore& params_;
    ops::AdamWConfig cfg_;
    std::vector<Tensor> m_, v_;
    int64_t step_ = 0;
};

}  // namespace rpf::ag
