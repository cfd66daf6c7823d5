// Implementation of the shared test support (see ref_support.hpp).
#include "tests/ref_support.hpp"

#include "host/error.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <memory>
#include <numeric>
#include <random>
#include <sstream>

namespace rpf::test {

Device& device() {
    static std::unique_ptr<Device> dev = std::make_unique<Device>(-1);
    return *dev;
}

std::vector<float> randn(size_t n, uint64_t seed, float scale) {
    std::mt19937_64 rng(seed);
    std::normal_distribution<float> d(0.0f, 1.0f);
    std::vector<float> v(n);
    for (auto& x : v) x = d(rng) * scale;
    return v;
}

std::vector<float> randu(size_t n, uint64_t seed, float lo, float hi) {
    std::mt19937_64 rng(seed);
    std::uniform_real_distribution<float> d(lo, hi);
    std::vector<float> v(n);
    for (auto& x : v) x = d(rng);
    return v;
}

std::vector<double> to_double(const std::vector<float>& v) { return {v.begin(), v.end()}; }
std::vector<float> to_float(const std::vector<double>& v) {
    std::vector<float> out(v.size());
    for (size_t i = 0; i < v.size(); ++i) out[i] = static_cast<float>(v[i]);
    return out;
}

CompareResult compare(const std::vector<float>& got, const std::vector<double>& ref, Tol tol) {
    CompareResult r;
    if (got.size() != ref.size()) {
        r.ok = false;
        r.message = "size mismatch: got " + std::to_string(got.size()) + ", reference " +
                    std::to_string(ref.size());
        return r;
    }
    double worst = -1;
    size_t worst_i = 0;
    for (size_t i = 0; i < got.size(); ++i) {
        double g = got[i], e = ref[i];
        double err = std::fabs(g - e);
        bool finite = std::isfinite(g) && std::isfinite(e);
        double lim = tol.atol + tol.rtol * std::fabs(e);
        bool ok = finite && err <= lim;
        if (finite) {
            r.max_abs_err = std::max(r.max_abs_err, err);
            if (std::fabs(e) > tol.atol)
                r.max_rel_err = std::max(r.max_rel_err, err / std::fabs(e));
        }
        double score = finite ? err / lim : 1e300;
        if (score > worst) worst = score, worst_i = i;
        if (!ok) {
            if (r.bad == 0) r.first_bad = i;
            r.bad++;
        }
    }
    r.ok = r.bad == 0;
    std::ostringstream os;
    os.precision(9);
    os << r.bad << "/" << got.size() << " outside atol=" << tol.atol << " rtol=" << tol.rtol
       << "; max abs err " << r.max_abs_err << "; worst at [" << worst_i << "]: got "
       << (got.empty() ? 0.0 : got[worst_i]) << ", ref " << (ref.empty() ? 0.0 : ref[worst_i]);
    r.message = os.str();
    return r;
}

static constexpr int64_t kGuard = 1024;
static constexpr uint32_t kPattern = 0x7fa5a5a5u;  // a NaN payload no kernel writes

Guarded::Guarded(Device& dev, const Shape& shape, DType dtype) : n_(shape_numel(shape)) {
    whole_ = Tensor::empty(dev, {n_ + 2 * kGuard}, dtype);
    size_t es = dtype_size(dtype);
    std::vector<uint32_t> fill((n_ + 2 * kGuard) * es / 4, kPattern);
    dev.write(whole_.buffer(), 0, fill.size() * 4, fill.data());
    view_ = whole_.narrow(0, kGuard, n_).view(shape);
}

bool Guarded::guards_intact() const {
    size_t es = dtype_size(whole_.dtype());
    std::vector<uint32_t> all((n_ + 2 * kGuard) * es / 4);
    whole_.device().read(whole_.buffer(), 0, all.size() * 4, all.data());
    size_t g = kGuard * es / 4, body = n_ * es / 4;
    for (size_t i = 0; i < g; ++i)
        if (all[i] != kPattern || all[g + body + i] != kPattern) return false;
    return true;
}

std::vector<double> finite_diff(const std::function<double(const std::vector<double>&)>& f,
                                std::vector<double> x, const std::vector<size_t>& idx, double eps) {
    std::vector<size_t> ids = idx;
    if (ids.empty()) {
        ids.resize(x.size());
        std::iota(ids.begin(), ids.end(), 0);
    }
    std::vector<double> g(ids.size());
    for (size_t k = 0; k < ids.size(); ++k) {
        size_t i = ids[k];
        double x0 = x[i];
        double h = eps * std::max(1.0, std::fabs(x0));
        x[i] = x0 + h;
        double fp = f(x);
        x[i] = x0 - h;
        double fm = f(x);
        x[i] = x0;
        g[k] = (fp - fm) / (2 * h);
    }
    return g;
}

Tensor at_offset(Device& dev, const Shape& shape, const std::vector<float>& v) {
    std::vector<float> buf(v.size() + 8, 1e30f);
    std::copy(v.begin(), v.end(), buf.begin() + 5);
    return Tensor::from_host(dev, {static_cast<int64_t>(buf.size())}, buf)
        .narrow(0, 5, static_cast<int64_t>(v.size()))
        .view(shape);
}

double dot(const std::vector<double>& a, const std::vector<double>& b) {
    double s = 0;
    for (size_t i = 0; i < a.size(); ++i) s += a[i] * b[i];
    return s;
}

std::vector<size_t> sample_indices(size_t n, size_t max_n, uint64_t seed) {
    std::vector<size_t> all(n);
    std::iota(all.begin(), all.end(), 0);
    if (n <= max_n) return all;
    std::mt19937_64 rng(seed);
    std::shuffle(all.begin(), all.end(), rng);
    all.resize(max_n);
    std::sort(all.begin(), all.end());
    return all;
}

std::string error_of(const std::function<void()>& f) {
    try {
        f();
    } catch (const Error& e) {
        return e.what();
    }
    return "";
}

}  // namespace rpf::test
