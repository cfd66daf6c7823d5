// Looks up embedded kernel sources, or reads them from RPF_CL_SOURCE_DIR when it is set.
#include "host/cl_sources.hpp"

#include <cstdlib>
#include <fstream>
#include <sstream>

#include "host/env.hpp"
#include "host/error.hpp"

namespace rpf {

std::string cl_source(const std::string& name) {
    if (const auto dir = env::text(env::Knob::kClSourceDir)) {
        std::string path = *dir + "/" + name;
        std::ifstream in(path, std::ios::binary);
        if (!in) throw Error("RPF_CL_SOURCE_DIR: cannot read kernel source " + path);
        std::ostringstream ss;
        ss << in.rdbuf();
        return ss.str();
    }
    for (const auto& s : embedded_cl_sources())
        if (name == s.name) return s.text;
    throw Error("no embedded OpenCL source named '" + name + "'");
}

}  // namespace rpf
