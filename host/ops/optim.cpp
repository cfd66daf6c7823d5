// Host wrappers of cl_kernels/optim.cl.
#include "host/ops/optim.hpp"

#include <cmath>

#include "host/derived_cache.hpp"
#include "host/ops/detail.hpp"

namespace rpf::ops {

void adamw_step(Tensor& p, const Tensor& g, Tensor& m, Tensor& v, const AdamWConfig& cfg, float lr,
                int64_t step) {
    for (const Tensor* t : {static_cast<const Tensor*>(&p), &g, static_cast<const Tensor*>(&m),
                            static_cast<const Tensor*>(&v)}) {
        check_dtype("adamw_step", "tensor", *t, DType::F32);
        RPF_CHECK(t->is_contiguous() && t->numel() == p.numel(), "adamw_step: param ", p.describe(),
                  ", grad ", g.describe(), ", moments ", m.describe(), "/", v.describe(),
                  " must be contiguous and equal in size");
    }
    RPF_CHECK(step >= 1, "adamw_step: step must be >= 1, got ", step);
    if (p.numel() == 0) return;
    Device& dev = p.device();
    cl_kernel k = dev.kernel("optim", "adamw_step");
    float bc1 = static_cast<float>(
        1.0 - std::pow(static_cast<double>(cfg.beta1), static_cast<double>(step)));
    float bc2 = static_cast<float>(
        1.0 - std::pow(static_cast<double>(cfg.beta2), static_cast<double>(step)));
    cl_int n = as_int(p.numel());
    set_kernel_args(k, p.buffer(), as_int(p.offset()), g.buffer(), as_int(g.offset()), m.buffer(),
                    as_int(m.offset()), v.buffer(), as_int(v.offset()), n, lr, cfg.beta1, cfg.beta2,
                    cfg.eps, cfg.weight_decay, bc1, bc2);
    dev.launch1d(k, vec8_items(n));
    derived_cache::written(p.buffer());  // the packed copies of this weight are stale now
}

double sum_of_squares(const Tensor& x) {
    check_dtype("sum_of_squares", "x", x, DType::F32);
    if (x.numel() == 0) return 0.0;
    Tensor xc = x.contiguous();
    Device& dev = x.device();
    const cl_int chunk = 4096;
    cl_int n = as_int(x.numel());
    cl_int parts = (n + chunk - 1) / chunk;
    Tensor partial = Tensor::empty(dev, {parts});
    cl_kernel k = dev.kernel("optim", "sum_of_squares_partial");
    set_kernel_args(k, xc.buffer(), as_int(xc.offset()), n, chunk, partial.buffer(),
                    as_int(partial.offset()));
    dev.launch1d(k, parts);
    double s = 0.0;
    for (float f : partial.to_host()) s += f;
    return s;
}

double clip_grad_norm(std::vector<Tensor*>& grads, double max_norm) {
    double total = 0.0;
    for (Tensor* g : grads)
        if (g && g->defined()) total += sum_of_squares(*g);
    double norm = std::sqrt(total);
    double coef = max_norm / (norm + 1e-6);
    if (coef < 1.0) {
        for (Tensor* g : grads) {
            if (!g || !g->defined() || g->numel() == 0) continue;
            RPF_CHECK(g->is_contiguous(), "clip_grad_norm: gradient ", g->describe(),
                      " must be contiguous");
            Device& dev = g->device();
            cl_kernel k = dev.kernel("optim", "clip_grad_norm_scale");
            cl_int n = as_int(g->numel());
            set_kernel_args(k, g->buffer(), as_int(g->offset()), n, static_cast<float>(coef));
            dev.launch1d(k, n);
        }
    }
    return norm;
}

}  // namespace rpf::ops
