// Differentiable ops on Vars: each runs the device forward, and when an input needs a gradient
// records a closure that runs the device backward ops and accumulates (+=) into the inputs.
// Families beyond element-wise (linear, norms, attention, ...) live beside their kernels in
// host/ops and are wrapped here as they land.
#pragma once
#include "host/autograd.hpp"
#include "host/ops/elementwise.hpp"

namespace rpf::ag {

Var add(Tape& tape, const Var& a, const Var& b);  // broadcasting
Var sub(Tape& tape, const Var& a, const Var& b);
Var mul(Tape& tape, const Var& a, const Var& b);
Var scale(Tape& tape, const Var& x, float alpha, float beta = 0);
Var activation(Tape& tape, ops::Act act, const Var& x);
Var geglu(Tape& tape, const Var& x);
Var view(Tape& tape, const Var& x, const Shape& shape);

}  // namespace rpf::ag
