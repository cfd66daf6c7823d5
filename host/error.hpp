// Error types of rpf-cl that need no OpenCL: every library error is an rpf::Error (the CLI
// prints what() on one line and exits non-zero; the C API turns it into a status and a
// message). Library code throws these, never exit(). The OpenCL errors (ClError, ClBuildError,
// RPF_CL_CHECK) derive from it in host/cl_check.hpp; the data errors in datasets/common.hpp.
#pragma once
#include <sstream>
#include <stdexcept>
#include <string>

namespace rpf {

struct Error : std::runtime_error {
    using std::runtime_error::runtime_error;
};

// Out of device memory (CL_MEM_OBJECT_ALLOCATION_FAILURE / CL_OUT_OF_RESOURCES on alloc, or a
// request beyond the device's limits). Here rather than in cl_check.hpp so that a caller can
// tell it apart without OpenCL headers.
struct OutOfMemory : Error {
    using Error::Error;
};

namespace detail {
template <typename... Args>
std::string concat_message(const Args&... args) {
    std::ostringstream os;
    (os << ... << args);
    return os.str();
}
}  // namespace detail

}  // namespace rpf

// Throws rpf::Error with a message built from stream-able parts when `cond` is false.
#define RPF_CHECK(cond, ...)                                                         \
    do {                                                                             \
        if (!(cond)) throw ::rpf::Error(::rpf::detail::concat_message(__VA_ARGS__)); \
    } while (0)
