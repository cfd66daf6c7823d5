// OpenCL C sources of cl_kernels/, embedded into the binary at build time by
// cmake/embed_cl.cmake. RPF_CL_SOURCE_DIR=<folder> makes cl_source() read the folder instead,
// so kernel edits need no rebuild while developing.
#pragma once
#include <string>
#include <vector>

namespace rpf {

struct EmbeddedSource {
    const char* name;  // file name inside cl_kernels/, e.g. "matmul.cl"
    const char* text;
};

const std::vector<EmbeddedSource>& embedded_cl_sources();

// Source text of cl_kernels/<name>; throws rpf::Error if there is no such file.
std::string cl_source(const std::string& name);

}  // namespace rpf
