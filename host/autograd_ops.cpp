// Differentiable element-wise ops (see autograd_ops.hpp).
#include "host/autograd_ops.hpp"

#include <cmath>

#include "host/ops/loss.hpp"
#include "host/ops/optim.hpp"

namespace rpf::ag {

namespace {
Var result(const Tensor& t) { return constant(t); }
// accumulate() for a gradient the caller has just allocated and holds the only reference to:
// when v has no gradient yet, g becomes it (no copy); otherwise it is added.
void accumulate_owned(VarData& v, const Tensor& g) {
    if (!v.grad.defined() && g.is_contiguous() && g.numel() == v.value.numel()) {
        v.grad = g.view(v.value.shape());
        return;
    }
    accumulate(v, g);
}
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
            accumulate_owned(*x, ops::activation_bwd(act, x->value, g));
        });
    return out;
}

Var geglu(Tape& tape, const Var& x) {
    Var out = result(ops::geglu_fwd(x->value));
    if (tape.needs({&x}))
        tape.record(out,
                    [x](const Tensor& g) { accumulate_owned(*x, ops::geglu_bwd(x->value, g)); });
    return out;
}

Var view(Tape& tape, const Var& x, const Shape& shape) {
    Var out = result(x->value.contiguous().view(shape));
    if (tape.needs({&x}))
        tape.record(
            out, [x](const Tensor& g) { accumulate(*x, g.contiguous().view(x->value.shape())); });
    return out;
}

}  // namespace rpf::ag

namespace rpf::ag {

Var linear(Tape& tape, const Var& x, const Var& w, const Var& b) {
    Tensor bias = b ? b->value : Tensor();
    Var out = constant(ops::linear_fwd(x->value, w->value, bias));
    if (tape.needs({&x, &w, &b}))
        tape.record(out, [x, w, b](const Tensor& g) {
            Tensor* dw = nullptr;
            Tensor* db = nullptr;
            if (w->requires_grad) {
                if (!w->grad.defined())
                    w->grad = Tensor::zeros(w->value.device(), w->value.shape());
                dw = &w->grad;
            }
            if (b && b->requires_grad) {
                if (!b->grad.defined())
                    b->grad = Tensor::zeros(b->value.device(), b->value.shape());
                db = &b->grad;
            }
            Tensor dx = ops::linear_bwd(x->value, w->value, g, dw, db, x->requires_grad, 1.0f);
            if (x->requires_grad) accumulate_owned(*x, dx);
        });
    return out;
}

Var layer_norm(Tape& tape, const Var& x, const Var& gamma, const Var& beta, float eps) {
    Tensor gm = gamma ? gamma->value : Tensor(), bt = beta ? beta->value : Tensor();
    auto r = ops::layer_norm_fwd(x->value, gm, bt, eps);
    Var out = constant(r.y);
    if (tape.needs({&x, &gamma, &beta}))
        tape.record(out, [x, gamma, beta, r](const Tensor& g) {
            Tensor* dg = nullptr;
            Tensor* db = nullptr;
            if (gamma && gamma->requires_grad) {
                if (!gamma->grad.defined())
                    gamma->grad = Tensor::zeros(gamma->value.device(), gamma->value.shape());
                dg = &gamma->grad;
            }
            if (beta && beta->requires_grad) {
                if (!beta->grad.defined())
                    beta->grad = Tensor::zeros(beta->value.device(), beta->value.shape());
                db = &beta->grad;
            }
            Tensor dx = ops::layer_norm_bwd(x->value, g, r.mean, r.rstd,
                                            gamma ? gamma->value : Tensor(), dg, db, 1.0f);
            if (x->requires_grad) accumulate_owned(*x, dx);
        });
    return out;
}

Var adaln(Tape& tape, const Var& h, const Var& mod, float eps) {
    RPF_CHECK(h->value.ndim() == 3, "adaln: h must be (B, N, C), got ", h->value.describe());
    int64_t C = h->value.size(2);
    check_shape("adaln", "mod", mod->value, {h->value.size(0), 2 * C});
    auto ln = ops::layer_norm_fwd(h->value, Tensor(), Tensor(), eps);
    Tensor scale = mod->value.narrow(1, 0, C), shift = mod->value.narrow(1, C, C);
    Var out = constant(ops::adaln_modulate_fwd(ln.y, scale, shift));
    if (tape.needs({&h, &mod}))
        tape.record(out, [h, mod, ln, C](const Tensor& g) {
            Device& dev = g.device();
            Tensor dxhat = Tensor::empty(dev, h->value.shape());
            Tensor dmod = Tensor::empty(dev, mod->value.shape());
            Tensor ds = dmod.narrow(1, 0, C), dsh = dmod.narrow(1, C, C);
            ops::adaln_modulate_bwd_into(ln.y, mod->value.narrow(1, 0, C), g, dxhat, ds, dsh, 0.0f);
            if (mod->requires_grad) accumulate_owned(*mod, dmod);
            if (h->requires_grad)
                accumulate_owned(*h, ops::layer_norm_bwd(h->value, dxhat, ln.mean, ln.rstd,
                                                         Tensor(), nullptr, nullptr, 0.0f));
        });
    return out;
}

Var concat_cols(Tape& tape, const std::vector<Var>& parts) {
    RPF_CHECK(!parts.empty(), "concat_cols: no inputs");
    int64_t rows = parts[0]->value.size(0), cols = 0;
    for (const Var& p : parts) {
        RPF_CHECK(p->value.ndim() == 2 && p->value.size(0) == rows, "concat_cols: input ",
                  p->value.describe(), " does not have ", rows, " rows");
        cols += p->value.size(1);
    }
    Tensor out_t = Tensor::empty(parts[0]->value.device(), {rows, cols});
    int64_t off = 0;
    std::vector<int64_t> offs;
    for (const Var& p : parts) {
        offs.push_back(off);
        out_t.narrow(1, off, p->value.size(1)).copy_from(p->value);
        off += p->value.size(1);
    }
    Var out = constant(out_t);
    bool any = false;
    for (const Var& p : parts) any = any || tape.needs({&p});
    if (any)
        tape.record(out, [parts, offs](const Tensor& g) {
            for (size_t i = 0; i < parts.size(); ++i)
                if (parts[i]->requires_grad)
                    accumulate(*parts[i],
                               g.narrow(1, offs[i], parts[i]->value.size(1)).contiguous());
        });
    return out;
}

Var slice_cols(Tape& tape, const Var& x, int64_t start, int64_t len) {
    Var out = constant(x->value.narrow(1, start, len).contiguous());
    if (tape.needs({&x}))
        tape.record(out, [x, start, len](const Tensor& g) {
            Tensor full = Tensor::zeros(x->value.device(), x->value.shape());
            full.narrow(1, start, len).copy_from(g);
            accumulate(*x, full);
        });
    return out;
}

Var qk_norm_packed(Tape& tape, const Var& qkv, const Var& gq, const Var& gk, int heads) {
    const Tensor& X = qkv->value;
    RPF_CHECK(X.ndim() == 2 && X.size(1) % 3 == 0, "qk_norm_packed: qkv must be (T, 3*H*D), got ",
              X.describe());
    int64_t C = X.size(1) / 3;
    RPF_CHECK(C % heads == 0, "qk_norm_packed: width ", C, " not divisible by ", heads, " heads");
    Tensor out_t = Tensor::empty(X.device(), X.shape());
    Tensor oq = out_t.narrow(1, 0, C), ok = out_t.narrow(1, C, C);
    ops::qk_norm_fwd_into(X.narrow(1, 0, C), gq->value, oq);
    ops::qk_norm_fwd_into(X.narrow(1, C, C), gk->value, ok);
    out_t.narrow(1, 2 * C, C).copy_from(X.narrow(1, 2 * C, C));
    Var out = constant(out_t);
    if (tape.needs({&qkv, &gq, &gk}))
        tape.record(out, [qkv, gq, gk, C](const Tensor& g) {
            const Tensor& X = qkv->value;
            Device& dev = X.device();
            Tensor dX = Tensor::empty(dev, X.shape());
            Tensor dq = dX.narrow(1, 0, C), dk = dX.narrow(1, C, C);
            Tensor* dgq = nullptr;
            Tensor* dgk = nullptr;
            if (gq->requires_grad) {
                if (!gq->grad.defined()) gq->grad = Tensor::zeros(dev, gq->value.shape());
                dgq = &gq->grad;
            }
            if (gk->requires_grad) {
                if (!gk->grad.defined()) gk->grad = Tensor::zeros(dev, gk->value.shape());
                dgk = &gk->grad;
            }
            ops::qk_norm_bwd_into(X.narrow(1, 0, C), gq->value, g.narrow(1, 0, C), dq, dgq, 1.0f);
            ops::qk_norm_bwd_into(X.narrow(1, C, C), gk->value, g.narrow(1, C, C), dk, dgk, 1.0f);
            dX.narrow(1, 2 * C, C).copy_from(g.narrow(1, 2 * C, C));
            if (qkv->requires_grad) accumulate_owned(*qkv, dX);
        });
    return out;
}

Var mse_loss(Tape& tape, const Var& pred, const Tensor& target) {
    check_shape("mse_loss", "target", target, pred->value.shape());
    Var out = constant(ops::mse_loss_fwd(pred->value, target));
    if (tape.needs({&pred}))
        tape.record(out, [pred, target](const Tensor& g) {
            accumulate(*pred, ops::mse_loss_bwd(pred->value, target, g));
        });
    return out;
}

}  // namespace rpf::ag

namespace rpf::ag {

Var matmul(Tape& tape, const Var& a, const Var& b) {
    Var out = constant(ops::matmul(a->value, b->value));
    if (tape.needs({&a, &b}))
        tape.record(out, [a, b](const Tensor& g) {
            if (a->requires_grad) accumulate(*a, ops::matmul(g, b->value, false, true));
            if (b->requires_grad) accumulate(*b, ops::matmul(a->value, g, true, false));
        });
    return out;
}

}  // namespace rpf::ag

namespace rpf::ag {

Var attention(Tape& tape, const Var& qkv, const ops::AttnSegments& seg, int heads) {
    const Tensor& X = qkv->value;
    RPF_CHECK(X.ndim() == 2 && X.size(1) % 3 == 0, "attention: qkv must be (T, 3*H*D), got ",
              X.describe());
    const int64_t C = X.size(1) / 3;
    const float scale = 1.0f / std::sqrt(static_cast<float>(C / heads));
    auto r = ops::attention_fwd(X.narrow(1, 0, C), X.narrow(1, C, C), X.narrow(1, 2 * C, C), seg,
                                heads, scale);
    Var out = constant(r.o);
    if (tape.needs({&qkv}))
        tape.record(out, [qkv, seg, heads, scale, r, C](const Tensor& g) {
            const Tensor& X = qkv->value;
            // straight into qkv's gradient: added to it when there is one, else it becomes it
            const bool add = qkv->grad.defined() && qkv->grad.is_contiguous();
            Tensor dX = add ? qkv->grad.view(X.shape()) : Tensor::empty(X.device(), X.shape());
            Tensor dq = dX.narrow(1, 0, C), dk = dX.narrow(1, C, C), dv = dX.narrow(1, 2 * C, C);
            ops::attention_bwd_into(X.narrow(1, 0, C), X.narrow(1, C, C), X.narrow(1, 2 * C, C),
                                    r.o, r.lse, g, seg, heads, scale, dq, dk, dv,
                                    add ? 1.0f : 0.0f);
            if (!add) accumulate_owned(*qkv, dX);
        });
    return out;
}

}  // namespace rpf::ag
