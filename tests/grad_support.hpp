// Gradient-test helpers for autograd wrappers, shared by the suites that check ag:: ops through a
// Tape: a scalar loss sum(g * y) whose backward seeds dy = g, and the comparison of a device
// gradient with central finite differences of the double-precision forward.
#pragma once
#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <string>
#include <vector>

#include "host/autograd_ops.hpp"
#include "tests/ref_support.hpp"

namespace rpf::test {

// loss = sum(y * g) as a (1, 1) Var (view + matmul), so Tape::backward seeds dy = g.
inline ag::Var weighted_sum(ag::Tape& tape, const ag::Var& y, const std::vector<float>& g) {
    int64_t n = y->value.numel();
    ag::Var yv = ag::view(tape, y, {1, n});
    return ag::matmul(tape, yv, ag::constant(Tensor::from_host(y->value.device(), {n, 1}, g)));
}

// Device gradient `got` of sum(g * f(x)) against central differences of the double f at up to
// 60 coordinates drawn from `sample_seed`.
inline void check_grad(const std::function<std::vector<double>(const std::vector<double>&)>& f,
                       const std::vector<double>& x, const std::vector<double>& g,
                       const std::vector<float>& got, const char* what, Tol tol = {2e-4, 2e-4},
                       uint64_t sample_seed = 17) {
    REQUIRE(got.size() == x.size());
    auto idx = sample_indices(x.size(), 60, sample_seed);
    std::vector<double> fd =
        finite_diff([&](const std::vector<double>& v) { return dot(f(v), g); }, x, idx);
    std::vector<float> sel;
    for (size_t i : idx) sel.push_back(got[i]);
    RPF_CHECK_CLOSE(sel, fd, tol, what);
}

// The gradient already in p->grad against central differences of `loss` (a float32 forward of
// the whole model on the device) at the k entries of p with the largest |gradient|: the step is
// 1e-2 relative, so the tolerance must allow float32 noise over the model.
inline void check_param_grad(const ag::Var& p, const std::function<double()>& loss, int k, Tol tol,
                             const std::string& what) {
    std::vector<float> x = p->value.to_host(), gr = p->grad.to_host();
    std::vector<size_t> idx(gr.size());
    for (size_t i = 0; i < idx.size(); ++i) idx[i] = i;
    k = std::min<int>(k, static_cast<int>(idx.size()));
    std::partial_sort(idx.begin(), idx.begin() + k, idx.end(),
                      [&](size_t a, size_t b) { return std::fabs(gr[a]) > std::fabs(gr[b]); });
    std::vector<double> fd;
    std::vector<float> got;
    for (int j = 0; j < k; ++j) {
        const size_t i = idx[j];
        const float x0 = x[i], h = 1e-2f * std::max(1.0f, std::fabs(x0));
        x[i] = x0 + h;
        p->value.write_host(x);
        const double lp = loss();
        x[i] = x0 - h;
        p->value.write_host(x);
        const double lm = loss();
        x[i] = x0;
        p->value.write_host(x);
        fd.push_back((lp - lm) / (2.0 * double(h)));
        got.push_back(gr[i]);
    }
    RPF_CHECK_CLOSE(got, fd, tol, what);
}

}  // namespace rpf::test
