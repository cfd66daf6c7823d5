// OpenCL errors: ClError carries the status, the failing call and its location; ClBuildError
// the family, the device and the full build log; RPF_CL_CHECK(call) throws ClError when a call
// fails. Both derive from rpf::Error (host/error.hpp), which needs no OpenCL headers.
#pragma once
#include <string>

#include <CL/cl.h>

#include "host/error.hpp"

namespace rpf {

const char* cl_status_name(cl_int status);  // "CL_INVALID_VALUE"

struct ClError : Error {
    ClError(cl_int status, const std::string& call, const char* file, int line);
    cl_int status;
};

// A kernel family that failed to compile: what() names the family and the device and holds the
// full build log.
struct ClBuildError : Error {
    ClBuildError(const std::string& family, const std::string& device, const std::string& log);
    std::string family, log;
};

}  // namespace rpf

#define RPF_CL_CHECK(call)                                                \
    do {                                                                  \
        cl_int rpf_status_ = (call);                                      \
        if (rpf_status_ != CL_SUCCESS)                                    \
            throw ::rpf::ClError(rpf_status_, #call, __FILE__, __LINE__); \
    } while (0)
