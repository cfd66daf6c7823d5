// Host Philox4x32-10, written from the published algorithm (Salmon, Moraes, Dror, Shaw, "Parallel
// random numbers: as easy as 1, 2, 3", SC 2011), and the uniform/normal mappings of
// host/ops/random.hpp in double precision. Tests only.
#pragma once
#include <array>
#include <cstdint>
#include <vector>

namespace rpf::ref {

std::array<uint32_t, 4> philox4x32_10(std::array<uint32_t, 4> ctr, std::array<uint32_t, 2> key);
// Values i of the draw keyed (seed, offset), as the device defines them.
std::vector<double> philox_uniform(int64_t n, uint64_t seed, uint64_t offset);
std::vector<double> philox_normal(int64_t n, uint64_t seed, uint64_t offset);

}  // namespace rpf::ref
