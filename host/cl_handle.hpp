// RAII owner for every OpenCL object type: moves transfer ownership, copies retain the object
// (clRetain*), so each copy releases its own reference. The only place in rpf-cl that calls
// clRelease*; a failing release is logged to stderr, never thrown from a destructor.
#pragma once
#include <cstdio>
#include <utility>

#include <CL/cl.h>

namespace rpf {

template <typename T, cl_int (*Release)(T), cl_int (*Retain)(T)>
class ClHandle {
public:
    ClHandle() = default;
    explicit ClHandle(T h) : h_(h) {}
    ~ClHandle() { reset(); }
    ClHandle(const ClHandle& o) : h_(o.h_) {
        if (h_) Retain(h_);
    }
    ClHandle& operator=(const ClHandle& o) {
        if (this != &o) {
            reset();
            h_ = o.h_;
            if (h_) Retain(h_);
        }
        return *this;
    }
    ClHandle(ClHandle&& o) noexcept : h_(std::exchange(o.h_, nullptr)) {}
    ClHandle& operator=(ClHandle&& o) noexcept {
        if (this != &o) {
            reset();
            h_ = std::exchange(o.h_, nullptr);
        }
        return *this;
    }
    void reset() {
        if (h_) {
            cl_int s = Release(h_);
            if (s != CL_SUCCESS) std::fprintf(stderr, "rpf: OpenCL release failed (%d)\n", s);
            h_ = nullptr;
        }
    }
    T get() const { return h_; }
    explicit operator bool() const { return h_ != nullptr; }

private:
    T h_ = nullptr;
};

using ClContext = ClHandle<cl_context, clReleaseContext, clRetainContext>;
using ClQueue = ClHandle<cl_command_queue, clReleaseCommandQueue, clRetainCommandQueue>;
using ClProgram = ClHandle<cl_program, clReleaseProgram, clRetainProgram>;
using ClKernel = ClHandle<cl_kernel, clReleaseKernel, clRetainKernel>;
using ClMem = ClHandle<cl_mem, clReleaseMemObject, clRetainMemObject>;
using ClEvent = ClHandle<cl_event, clReleaseEvent, clRetainEvent>;

}  // namespace rpf
