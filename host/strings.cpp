// Comma-separated list parsing (see strings.hpp).
#include "host/strings.hpp"

#include <cerrno>
#include <cstdlib>

#include "host/error.hpp"

namespace rpf {

std::vector<std::string> split_list(const std::string& s, char sep) {
    std::vector<std::string> out;
    size_t p = 0;
    while (p <= s.size()) {
        size_t q = s.find(sep, p);
        if (q == std::string::npos) q = s.size();
        if (q > p) out.push_back(s.substr(p, q - p));
        p = q + 1;
    }
    return out;
}

std::vector<int64_t> parse_int_list(const std::string& s, const std::string& what) {
    std::vector<int64_t> out;
    for (const std::string& item : split_list(s)) {
        errno = 0;
        char* end = nullptr;
        const long long v = std::strtoll(item.c_str(), &end, 10);
        RPF_CHECK(end != item.c_str() && *end == '\0' && errno != ERANGE, what, ": '", item,
                  "' is not an integer");
        out.push_back(v);
    }
    return out;
}

}  // namespace rpf
