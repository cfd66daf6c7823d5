// Double-precision MSE and BCE-with-logits with gradients; float emulation of the device sum.
// BCE uses max(x, 0) - x y + log1p(exp(-|x|)), which cannot overflow.
#include "tests/ref/loss.hpp"

#include <algorithm>
#include <cmath>

namespace rpf::ref {

double mse_loss(const std::vector<double>& p, const std::vector<double>& t) {
    double s = 0;
    for (size_t i = 0; i < p.size(); ++i) s += (p[i] - t[i]) * (p[i] - t[i]);
    return s / double(p.size());
}

std::vector<double> mse_loss_grad(const std::vector<double>& p, const std::vector<double>& t,
                                  double dloss) {
    std::vector<double> g(p.size());
    for (size_t i = 0; i < p.size(); ++i) g[i] = 2.0 * (p[i] - t[i]) / double(p.size()) * dloss;
    return g;
}

double bce_with_logits(const std::vector<double>& x, const std::vector<double>& y) {
    // -[y log s(x) + (1 - y) log(1 - s(x))] written without overflow
    double s = 0;
    for (size_t i = 0; i < x.size(); ++i)
        s += std::max(x[i], 0.0) - x[i] * y[i] + std::log1p(std::exp(-std::fabs(x[i])));
    return s / double(x.size());
}

std::vector<double> bce_with_logits_grad(const std::vector<double>& x, const std::vector<double>& y,
                                         double dloss) {
    std::vector<double> g(x.size());
    for (size_t i = 0; i < x.size(); ++i)
        g[i] = (1.0 / (1.0 + std::exp(-x[i])) - y[i]) / double(x.size()) * dloss;
    return g;
}

float emulate_device_sum(const std::vector<float>& x, int partials) {
    std::vector<float> p(partials, 0.0f);
    for (int g = 0; g < partials; ++g) {
        volatile float s = 0.0f, comp = 0.0f;  // volatile: keep IEEE float steps as written
        for (size_t i = g; i < x.size(); i += partials) {
            float v = x[i] - comp;
            float t = s + v;
            comp = (t - s) - v;
            s = t;
        }
        p[g] = s;
    }
    for (int s = partials / 2; s > 0; s >>= 1)
        for (int i = 0; i < s; ++i) p[i] += p[i + s];
    return p[0];
}

}  // namespace rpf::ref
