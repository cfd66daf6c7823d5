// OpenCL errors: ClError carries the status, the failing call and its location; ClBuildError
// the family, the device and the full build log; RPF_CL_CHECK(call) throws ClError when a call
// fails. Both derive from rpf::Error (host/error.hpp), which needs no OpenCL headers. as_int:
// the one checked conversion of a size, offset or stride to a kernel's 32-bit cl_int.
#pragma once
#include <climits>
#include <cstdint>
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

// v (a size, an offset, a stride, a count) as a kernel's int argument; throws rpf::Error
// "<op>: <what> = v does not fit the kernels' 32-bit index" beyond the int range (the kernels
// index with int). The one-argument form is for the many launch arguments whose op has already
// checked its sizes: it still refuses to truncate.
inline cl_int as_int(const char* op, const char* what, int64_t v) {
    RPF_CHECK(v >= INT_MIN && v <= INT_MAX, op, ": ", what, " = ", v,
              " does not fit the kernels' 32-bit index");
    return static_cast<cl_int>(v);
}
inline cl_int as_int(int64_t v) { return as_int("kernel launch", "an argument", v); }

}  // namespace rpf

#define RPF_CL_CHECK(call)                                                \
    do {                                                                  \
        cl_int rpf_status_ = (call);                                      \
        if (rpf_status_ != CL_SUCCESS)                                    \
            throw ::rpf::ClError(rpf_status_, #call, __FILE__, __LINE__); \
    } while (0)
