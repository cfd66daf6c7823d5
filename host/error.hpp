// Error types of rpf-cl. Library code throws these (never exit()); the CLI prints what() on one
// line and exits non-zero. ClError carries the OpenCL status, the failing call and its location.
#pragma once
#include <stdexcept>
#include <string>

#include <CL/cl.h>

namespace rpf {

struct Error : std::runtime_error {
    using std::runtime_error::runtime_error;
};

const char* cl_status_name(cl_int status);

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

// Out of device memory (CL_MEM_OBJECT_ALLOCATION_FAILURE / CL_OUT_OF_RESOURCES on alloc).
struct OutOfMemory : Error {
    using Error::Error;
};

}  // namespace rpf

#define RPF_CL_CHECK(call)                                                \
    do {                                                                  \
        cl_int rpf_status_ = (call);                                      \
        if (rpf_status_ != CL_SUCCESS)                                    \
            throw ::rpf::ClError(rpf_status_, #call, __FILE__, __LINE__); \
    } while (0)

// Throws rpf::Error with a message built from stream-able parts when `cond` is false.
#define RPF_CHECK(cond, ...)                                                         \
    do {                                                                             \
        if (!(cond)) throw ::rpf::Error(::rpf::detail::concat_message(__VA_ARGS__)); \
    } while (0)

#include <sstream>
namespace rpf::detail {
template <typename... Args>
std::string concat_message(const Args&... args) {
    std::ostringstream os;
    (os << ... << args);
    return os.str();
}
}  // namespace rpf::detail
