// Counter-based random numbers (cl_kernels/random.cl): Philox4x32-10, uniform and normal
// (Box-Muller). A draw is keyed by (seed, offset): value i comes from counter block
// offset + i / 4, so results depend on neither the device nor the work-group size, and a draw
// of n values advances the offset by philox_blocks(n). RngStream does that bookkeeping.
#pragma once
#include <array>
#include <cstdint>

#include "host/tensor.hpp"

namespace rpf::ops {

inline uint64_t philox_blocks(int64_t n) { return static_cast<uint64_t>((n + 3) / 4); }

// out (any shape, contiguous) filled with lo + (hi - lo) * U[0, 1).
void rand_uniform_(Tensor& out, uint64_t seed, uint64_t offset, float lo = 0.0f, float hi = 1.0f);
// out filled with mean + std * N(0, 1).
void rand_normal_(Tensor& out, uint64_t seed, uint64_t offset, float mean = 0.0f,
                  float stdev = 1.0f);
// out filled with 1 where U[0, 1) < p, else 0 (same uniforms as rand_uniform_).
void rand_bernoulli_(Tensor& out, float p, uint64_t seed, uint64_t offset);
Tensor rand_uniform(Device& dev, const Shape& shape, uint64_t seed, uint64_t offset,
                    float lo = 0.0f, float hi = 1.0f);
Tensor rand_normal(Device& dev, const Shape& shape, uint64_t seed, uint64_t offset,
                   float mean = 0.0f, float stdev = 1.0f);

// The raw Philox4x32-10 block function on the device (for known-answer tests).
std::array<uint32_t, 4> philox4x32_10_device(Device& dev, const std::array<uint32_t, 4>& ctr,
                                             const std::array<uint32_t, 2>& key);

// A seeded stream: each draw uses the current offset and then advances it.
class RngStream {
public:
    explicit RngStream(uint64_t seed, uint64_t offset = 0) : seed_(seed), offset_(offset) {}
    Tensor uniform(Device& dev, const Shape& shape, float lo = 0.0f, float hi = 1.0f);
    Tensor normal(Device& dev, const Shape& shape, float mean = 0.0f, float stdev = 1.0f);
    uint64_t seed() const { return seed_; }
    uint64_t offset() const { return offset_; }

private:
    uint64_t seed_, offset_;
};

}  // namespace rpf::ops
