// Differentiable element-wise ops (see autograd_ops.hpp).
#include "host/autograd_ops.hpp"

namespace rpf::ag {

namespace {
Var result(const Tensor& t) { return constant(t); }
void acc_bcast(const Var& v, const Tensor& g) {
    if (!v->requires_grad) return;
    if (g.shape() == v->value.shape()) {
        accumulate(*v, g);
    } else {
        accumulate(*v, ops::sum_to_shape(g, v->value.shape()));
    }
}
}  // namespace

Var add(Tape& tape, const Var& a, const Var& b) {
    Var out = result(ops::add(a->value, b->value));
    if (tape.needs({&a, &b}))
        tape.record(out, [a, b](const Tensor& g) {
            acc_bcast(a, g);
            acc_bcast(b, g);
        });
    return out;
}

Var sub(Tape& tape, const Var& a, const Var& b) {
    Var out = result(ops::sub(a->value, b->value));
    if (tape.needs({&a, &b}))
        tape.record(out, [a, b](const Tensor& g) {
            acc_bcast(a, g);
            if (b->requires_grad) acc_bcast(b, ops::scale(g, -1.0f));
        });
    return out;
}

Var mul(Tape& tape, const Var& a, const Var& b) {
    Var out = result(ops::mul(a->value, b->value));
    if (tape.needs({&a, &b}))
        tape.record(out, [a, b](const Tensor& g) {
            if (a->requires_grad) acc_bcast(a, ops::mul(g, b->value));
            if (b->requires_grad) acc_bcast(b, ops::mul(g, a->value));
        });
    return out;
}

Var scale(Tape& tape, const Var& x, float alpha, float beta) {
    Var out = result(ops::scale(x->value, alpha, beta));
    if (tape.needs({&x}))
        tape.record(out, [x, alpha](const Tensor& g) { accumulate(*x, ops::scale(g, alpha)); });
    return out;
}

Var activation(Tape& tape, ops::Act act, const Var& x) {
    Var out = result(ops::activation_fwd(act, x->value));
    if (tape.needs({&x}))
        tape.record(out, [x, act](const Tensor& g) {
            accumulate(*x, ops::activation_bwd(act, x->value, g));
        });
    return out;
}

Var geglu(Tape& tape, const Var& x) {
    Var out = result(ops::geglu_fwd(x->value));
    if (tape.needs({&x}))
        tape.record(out, [x](const Tensor& g) { accumulate(*x, ops::geglu_bwd(x->value, g)); });
    return out;
}

Var view(Tape& tape, const Var& x, const Shape& shape) {
    Var out = result(x->value.contiguous().view(shape));
    if (tape.needs({&x}))
        tape.record(out, [x](const Tensor& g) { accumulate(*x, g.contiguous().view(x->value.shape())); });
    return out;
}

}  // namespace rpf::ag
