// Plain-loop double references for tests/ref/embed.hpp.
// Frequencies in double: exp(-ln(max_period) k / (dim/2 - shift)) and 2^k via ldexp.
#include "tests/ref/embed.hpp"

#include <cmath>

namespace rpf::ref {

namespace {
double freq(int k, int half, double shift, double max_period) {
    return std::exp(-std::log(max_period) * k / (half - shift));
}
}  // namespace

Vec timestep_embedding(const Vec& t, int dim, bool flip, double shift, double max_period,
                       double scale) {
    int half = dim / 2;
    Vec out(t.size() * dim, 0.0);
    for (size_t b = 0; b < t.size(); ++b)
        for (int k = 0; k < half; ++k) {
            double a = scale * t[b] * freq(k, half, shift, max_period);
            double s = std::sin(a), c = std::cos(a);
            out[b * dim + k] = flip ? c : s;
            out[b * dim + half + k] = flip ? s : c;
        }
    return out;
}

Vec timestep_embedding_bwd(const Vec& t, const Vec& dy, int dim, bool flip, double shift,
                           double max_period, double scale) {
    int half = dim / 2;
    Vec dt(t.size(), 0.0);
    for (size_t b = 0; b < t.size(); ++b)
        for (int k = 0; k < half; ++k) {
            double f = scale * freq(k, half, shift, max_period), a = f * t[b];
            double ds = dy[b * dim + (flip ? half + k : k)];
            double dc = dy[b * dim + (flip ? k : half + k)];
            dt[b] += f * (std::cos(a) * ds - std::sin(a) * dc);
        }
    return dt;
}

Vec nerf_encoding(const Vec& x, int r, int d, int n_freq, bool inc) {
    int w = d * ((inc ? 1 : 0) + 2 * n_freq);
    Vec out(size_t(r) * w);
    for (int i = 0; i < r; ++i) {
        double* o = &out[size_t(i) * w];
        const double* p = &x[size_t(i) * d];
        int col = 0;
        if (inc)
            for (int e = 0; e < d; ++e) o[col++] = p[e];
        for (int k = 0; k < n_freq; ++k) {
            double f = std::ldexp(1.0, k);
            for (int e = 0; e < d; ++e) o[col++] = std::sin(f * p[e]);
            for (int e = 0; e < d; ++e) o[col++] = std::cos(f * p[e]);
        }
    }
    return out;
}

Vec nerf_encoding_bwd(const Vec& x, const Vec& dy, int r, int d, int n_freq, bool inc) {
    int w = d * ((inc ? 1 : 0) + 2 * n_freq), i0 = inc ? 1 : 0;
    Vec dx(size_t(r) * d, 0.0);
    for (int i = 0; i < r; ++i)
        for (int e = 0; e < d; ++e) {
            const double* g = &dy[size_t(i) * w];
            double p = x[size_t(i) * d + e], acc = inc ? g[e] : 0.0;
            for (int k = 0; k < n_freq; ++k) {
                double f = std::ldexp(1.0, k);
                acc += f * (std::cos(f * p) * g[(i0 + 2 * k) * d + e] -
                            std::sin(f * p) * g[(i0 + 2 * k + 1) * d + e]);
            }
            dx[size_t(i) * d + e] = acc;
        }
    return dx;
}

}  // namespace rpf::ref
