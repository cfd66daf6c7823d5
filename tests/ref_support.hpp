// Test support shared by every suite: the device under test, seeded random data, comparison
// with a double-precision reference (|dev - ref| <= atol + rtol*|ref|; NaN/Inf never pass),
// guard bands around device outputs, and central finite differences for gradient checks.
#pragma once
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "host/device.hpp"
#include "host/tensor.hpp"

namespace rpf::test {

Device& device();  // one device per test process (RPF_DEVICE honoured)

std::vector<float> randn(size_t n, uint64_t seed, float scale = 1.0f);
std::vector<float> randu(size_t n, uint64_t seed, float lo = -1.0f, float hi = 1.0f);
std::vector<double> to_double(const std::vector<float>& v);
std::vector<float> to_float(const std::vector<double>& v);

struct Tol {
    double atol = 1e-5, rtol = 1e-4;
};

struct CompareResult {
    bool ok = true;
    size_t bad = 0, first_bad = 0;
    double max_abs_err = 0, max_rel_err = 0;
    std::string message;  // describes the worst element when !ok
};
CompareResult compare(const std::vector<float>& got, const std::vector<double>& ref, Tol tol);

// The message of the rpf::Error that f throws, "" when it throws none.
std::string error_of(const std::function<void()>& f);

// CHECKs compare() and prints the worst element on failure.
#define RPF_CHECK_CLOSE(got, ref, tol, what)                       \
    do {                                                           \
        auto rpf_cmp_ = ::rpf::test::compare((got), (ref), (tol)); \
        INFO(what << ": " << rpf_cmp_.message);                    \
        CHECK(rpf_cmp_.ok);                                        \
    } while (0)

// A device output with 1024 guard floats on each side filled with a sentinel pattern.
class Guarded {
public:
    Guarded(Device& dev, const Shape& shape, DType dtype = DType::F32);
    Tensor& tensor() { return view_; }
    bool guards_intact() const;  // false if any guard word changed

private:
    Tensor whole_, view_;
    int64_t n_;
};

// Central differences of f at x for the coordinates in `idx` (all when empty), step
// h = eps * max(1, |x_i|).
std::vector<double> finite_diff(const std::function<double(const std::vector<double>&)>& f,
                                std::vector<double> x, const std::vector<size_t>& idx = {},
                                double eps = 1e-6);
// A device tensor holding v at element offset 5 of a larger buffer (sentinels 1e30 around it),
// so kernels are exercised with non-zero offsets.
Tensor at_offset(Device& dev, const Shape& shape, const std::vector<float>& v);
double dot(const std::vector<double>& a, const std::vector<double>& b);

// Up to `max_n` distinct indices in [0, n), drawn from `seed`.
std::vector<size_t> sample_indices(size_t n, size_t max_n, uint64_t seed);

}  // namespace rpf::test
