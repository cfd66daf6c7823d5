// Host wrappers of cl_kernels/random.cl (Philox4x32-10 uniform and normal draws).
// 64-bit seeds and offsets are passed to the kernels as pairs of 32-bit words.
#include "host/ops/random.hpp"

#include "host/derived_cache.hpp"
#include "host/ops/detail.hpp"

namespace rpf::ops {

namespace {
cl_uint lo32(uint64_t v) { return static_cast<cl_uint>(v & 0xffffffffu); }
cl_uint hi32(uint64_t v) { return static_cast<cl_uint>(v >> 32); }
void check_out(const char* op, const Tensor& t) {
    check_dtype(op, "out", t, DType::F32);
    RPF_CHECK(t.is_contiguous(), op, ": out must be contiguous, got ", t.describe());
}
void draw(const char* op, const char* kname, Tensor& out, uint64_t seed, uint64_t offset, float a,
          float b) {
    check_out(op, out);
    if (out.numel() == 0) return;
    Device& dev = out.device();
    cl_kernel k = dev.kernel("random", kname);
    cl_int n = as_int(out.numel());
    set_kernel_args(k, out.buffer(), as_int(out.offset()), n, lo32(seed), hi32(seed), lo32(offset),
                    hi32(offset), a, b);
    dev.launch1d(k, philox_blocks(n));
    derived_cache::written(out.buffer());  // out may be a weight being (re)initialized
}
}  // namespace

void rand_uniform_(Tensor& out, uint64_t seed, uint64_t offset, float lo, float hi) {
    draw("rand_uniform", "philox_uniform", out, seed, offset, lo, hi);
}

void rand_normal_(Tensor& out, uint64_t seed, uint64_t offset, float mean, float stdev) {
    draw("rand_normal", "philox_normal", out, seed, offset, mean, stdev);
}

void rand_bernoulli_(Tensor& out, float p, uint64_t seed, uint64_t offset) {
    RPF_CHECK(p >= 0.0f && p <= 1.0f, "rand_bernoulli: p must be in [0, 1], got ", p);
    draw("rand_bernoulli", "philox_bernoulli", out, seed, offset, p, 0.0f);
}

Tensor rand_uniform(Device& dev, const Shape& shape, uint64_t seed, uint64_t offset, float lo,
                    float hi) {
    Tensor t = Tensor::empty(dev, shape);
    rand_uniform_(t, seed, offset, lo, hi);
    return t;
}

Tensor rand_normal(Device& dev, const Shape& shape, uint64_t seed, uint64_t offset, float mean,
                   float stdev) {
    Tensor t = Tensor::empty(dev, shape);
    rand_normal_(t, seed, offset, mean, stdev);
    return t;
}

std::array<uint32_t, 4> philox4x32_10_device(Device& dev, const std::array<uint32_t, 4>& ctr,
                                             const std::array<uint32_t, 2>& key) {
    Tensor c = Tensor::empty(dev, {4}, DType::I32), k = Tensor::empty(dev, {2}, DType::I32);
    Tensor o = Tensor::empty(dev, {4}, DType::I32);
    dev.write(c.buffer(), 0, 16, ctr.data());
    dev.write(k.buffer(), 0, 8, key.data());
    cl_kernel kr = dev.kernel("random", "philox_raw");
    set_kernel_args(kr, c.buffer(), k.buffer(), o.buffer(), static_cast<cl_int>(1));
    dev.launch1d(kr, 1);
    std::array<uint32_t, 4> out{};
    dev.read(o.buffer(), 0, 16, out.data());
    return out;
}

Tensor RngStream::uniform(Device& dev, const Shape& shape, float lo, float hi) {
    Tensor t = rand_uniform(dev, shape, seed_, offset_, lo, hi);
    offset_ += philox_blocks(t.numel());
    return t;
}

Tensor RngStream::normal(Device& dev, const Shape& shape, float mean, float stdev) {
    Tensor t = rand_normal(dev, shape, seed_, offset_, mean, stdev);
    offset_ += philox_blocks(t.numel());
    return t;
}

}  // namespace rpf::ops
