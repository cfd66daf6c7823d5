// Comma-separated list options, parsed one way for the commands and the benchmarks (rpf_base:
// no OpenCL). Empty items are dropped: "a,,b," -> {"a", "b"}.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

namespace rpf {

std::vector<std::string> split_list(const std::string& s, char sep = ',');

// "1,2,3" -> {1, 2, 3}. Throws rpf::Error "<what>: '<item>' is not an integer" for an item
// that is not a whole base-10 integer within int64 (what names the option: "--milestones").
std::vector<int64_t> parse_int_list(const std::string& s, const std::string& what);

}  // namespace rpf
