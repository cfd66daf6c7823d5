// One OpenCL device with its context, in-order queue, program cache and buffer pool.
// Device discovery (list_devices), the default choice (first GPU, else first CPU, unless
// --device N / RPF_DEVICE says otherwise), and kernel launches with global sizes rounded up to
// the local size (kernels guard their index against the true size).
#pragma once
#include <array>
#include <atomic>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "host/cl_check.hpp"
#include "host/cl_handle.hpp"

namespace rpf {

struct DeviceInfo {
    int index = 0;  // global index across all platforms, as --device / RPF_DEVICE take it
    std::string platform, platform_version, name, vendor, driver_version, version;
    bool is_gpu = false, is_cpu = false;
    uint64_t global_mem_bytes = 0, max_alloc_bytes = 0, local_mem_bytes = 0;
    uint32_t compute_units = 0, max_work_group = 0;
    cl_platform_id platform_id = nullptr;
    cl_device_id device_id = nullptr;
};

// Every OpenCL device on this machine, in platform order. Empty when there is no platform.
std::vector<DeviceInfo> list_devices();

// Index chosen when the user gives none: RPF_DEVICE if set, else the first GPU, else the first
// CPU, else device 0. Throws if RPF_DEVICE names a device that does not exist.
int default_device_index();

class BufferPool;

// A pooled device allocation. Returned to its pool (not released) when the last owner drops it.
class Buffer {
public:
    Buffer(BufferPool* pool, cl_mem mem, size_t bytes) : pool_(pool), mem_(mem), bytes_(bytes) {}
    ~Buffer();
    Buffer(const Buffer&) = delete;
    Buffer& operator=(const Buffer&) = delete;
    cl_mem mem() const { return mem_; }
    size_t bytes() const { return bytes_; }

private:
    BufferPool* pool_;
    cl_mem mem_;
    size_t bytes_;
};

struct PoolStats {
    uint64_t creates = 0;        // clCreateBuffer calls so far
    uint64_t reuses = 0;         // allocations served from the free lists
    uint64_t bytes_created = 0;  // total bytes ever created
    uint64_t bytes_free = 0;     // bytes sitting in the free lists now
};

// Size-bucketed free lists (4 buckets per power of two, so at most 25 % slack): after the first
// training step every allocation of a step is served from the lists, with no clCreateBuffer.
class BufferPool {
public:
    BufferPool(cl_context ctx, uint64_t max_alloc, std::string device_name);
    ~BufferPool();
    std::shared_ptr<Buffer> alloc(size_t bytes);
    void release(cl_mem mem, size_t bytes);  // called by ~Buffer
    void trim();                             // releases every free buffer
    PoolStats stats() const;
    static size_t bucket_bytes(size_t bytes);

private:
    cl_context ctx_;
    uint64_t max_alloc_;
    std::string device_name_;
    mutable std::mutex mu_;
    std::map<size_t, std::vector<cl_mem>> free_;
    PoolStats stats_;
};

// Work-items of a 1-D range (or of dimension 0) whose kernel covers 8 consecutive elements per
// work-item (cl_kernels/common.clh, RPF_VEC8_BASE / RPF_VEC8_COUNT).
inline size_t vec8_items(int64_t n) { return static_cast<size_t>((n + 7) / 8); }

// Small argument builder: set_kernel_args(k, a, b, c) for PODs and cl_mem.
template <typename T>
void set_kernel_arg(cl_kernel k, cl_uint i, const T& v) {
    RPF_CL_CHECK(clSetKernelArg(k, i, sizeof(T), &v));
}
template <typename... Args>
void set_kernel_args(cl_kernel k, const Args&... args) {
    cl_uint i = 0;
    (set_kernel_arg(k, i++, args), ...);
}

// One OpenCL program: a kernel family (cl_kernels/<family>.cl) and its build options.
struct ProgramSpec {
    std::string family, options;
    bool operator<(const ProgramSpec& o) const {
        return family != o.family ? family < o.family : options < o.options;
    }
    bool operator==(const ProgramSpec& o) const {
        return family == o.family && options == o.options;
    }
};

class Device {
public:
    // index < 0: default_device_index(). Throws rpf::Error naming the index when it is unknown.
    explicit Device(int index = -1);
    ~Device();
    Device(const Device&) = delete;
    Device& operator=(const Device&) = delete;

    const DeviceInfo& info() const { return info_; }
    std::string description() const;  // "name (platform, driver)"
    cl_context context() const { return context_.get(); }
    cl_command_queue queue() const { return queue_.get(); }
    BufferPool& pool() { return *pool_; }
    bool is_cpu() const { return info_.is_cpu; }

    // Kernel `name` from family `family` (cl_kernels/<family>.cl with common.clh prepended),
    // compiled with `options` (e.g. "-DHEAD_DIM=64"). Programs are built lazily, once per
    // (family, options), and cached on disk (see ProgramCache). Not thread-safe by design: one
    // host thread drives a device.
    cl_kernel kernel(const std::string& family, const std::string& name,
                     const std::string& options = "");

    // Enqueues an ND-range; global sizes are rounded up to multiples of local (when given).
    void launch(cl_kernel k, int dims, const size_t* global, const size_t* local = nullptr);
    void launch1d(cl_kernel k, size_t n, size_t local = 0);

    void write(cl_mem dst, size_t offset_bytes, size_t bytes, const void* src);
    void read(cl_mem src, size_t offset_bytes, size_t bytes, void* dst);
    void copy(cl_mem src, size_t src_off, cl_mem dst, size_t dst_off, size_t bytes);
    void fill_zero(cl_mem dst, size_t offset_bytes, size_t bytes);
    void finish();
    // With RPF_PROFILE=1: the per-kernel wall-time table so far (also printed at destruction).
    std::string profile_report() const;

    // Builds (or loads from the disk cache) every program of `specs` not built yet, up to
    // `threads` at once (0: one per hardware thread), calling progress(done, total) from the
    // calling thread after each. Later kernel() calls for these programs build nothing.
    void prebuild(const std::vector<ProgramSpec>& specs, int threads = 0,
                  const std::function<void(int, int)>& progress = {});
    // Every program this device (name, driver and platform version) has built before, as
    // noted in the manifest beside the program cache (empty when the cache is off).
    std::vector<ProgramSpec> known_programs() const;

    // Number of programs compiled from source (not loaded from the disk cache) so far.
    int programs_compiled() const { return programs_compiled_; }
    int programs_loaded_from_cache() const { return programs_loaded_; }

    // Launch variants. A CPU driver (PoCL) compiles a kernel's work-group function at its first
    // launch with each (local size, zero global offset, grid width under 65535) and keeps it in
    // its own kernel cache. launch_variants(): distinct (program, kernel, local size, grid class)
    // launched on this device so far; new_launch_variants(): those that no process on this
    // program cache had launched before (the launch manifest beside it, ProgramCache::
    // note_launch), i.e. the launches that made the driver compile when its cache persists
    // with ours. RPF_DEBUG=1 logs each new one.
    int launch_variants() const { return launch_variants_; }
    int new_launch_variants() const { return new_launch_variants_; }

private:
    // Thread-safe (prebuild calls it from several threads): touches only the context, the disk
    // cache and the atomic counters.
    cl_program build_program(const std::string& family, const std::string& options);
    std::string device_key() const;
    void note_launch(cl_kernel k, int dims, const size_t* global, const size_t* local);

    DeviceInfo info_;
    ClContext context_;
    ClQueue queue_;
    std::unique_ptr<BufferPool> pool_;
    std::map<std::string, ClProgram> programs_;  // key: family + '\n' + options
    std::map<std::string, ClKernel> kernels_;    // key: program key + '\n' + name
    struct KernelLaunches {
        std::string key;              // kernels_' key of the kernel
        std::vector<uint64_t> codes;  // its launch variants so far (note_launch)
    };
    std::map<cl_kernel, KernelLaunches> launches_;
    int launch_variants_ = 0, new_launch_variants_ = 0;
    std::atomic<int> programs_compiled_{0}, programs_loaded_{0};
    int debug_ = 0;
    bool profile_ = false;  // RPF_PROFILE=1: finish after each launch, time per kernel name
    struct KernelTime {
        double ms = 0;
        int64_t calls = 0;
    };
    std::map<std::string, KernelTime> profile_table_;
};

}  // namespace rpf
