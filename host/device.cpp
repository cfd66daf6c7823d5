// Device discovery, context/queue setup, lazy per-family program builds through the disk
// cache, launches and transfers, and the size-bucketed buffer pool.
#include "host/device.hpp"
#include "host/device_stats.hpp"

#include <algorithm>
#include <chrono>
#include <condition_variable>
#include <cstdlib>
#include <cstring>
#include <iostream>
#include <sstream>
#include <thread>

#include "host/cl_sources.hpp"
#include "host/derived_cache.hpp"
#include "host/env.hpp"
#include "host/program_cache.hpp"

namespace rpf {

namespace {
// Work-items per work-group of a CPU launch that names no local size (Device::launch).
constexpr size_t kCpuAutoLocal = 256;
// Microseconds spent in Device::build_program, all devices and threads (device_stats.hpp).
std::atomic<int64_t> g_program_build_us{0};
std::string platform_str(cl_platform_id p, cl_platform_info what) {
    size_t n = 0;
    if (clGetPlatformInfo(p, what, 0, nullptr, &n) != CL_SUCCESS || n == 0) return "";
    std::string s(n, '\0');
    clGetPlatformInfo(p, what, n, s.data(), nullptr);
    while (!s.empty() && s.back() == '\0') s.pop_back();
    return s;
}
std::string device_str(cl_device_id d, cl_device_info what) {
    size_t n = 0;
    if (clGetDeviceInfo(d, what, 0, nullptr, &n) != CL_SUCCESS || n == 0) return "";
    std::string s(n, '\0');
    clGetDeviceInfo(d, what, n, s.data(), nullptr);
    while (!s.empty() && s.back() == '\0') s.pop_back();
    return s;
}
template <typename T>
T device_val(cl_device_id d, cl_device_info what) {
    T v{};
    clGetDeviceInfo(d, what, sizeof(T), &v, nullptr);
    return v;
}
}  // namespace

std::vector<DeviceInfo> list_devices() {
    std::vector<DeviceInfo> out;
    cl_uint np = 0;
    if (clGetPlatformIDs(0, nullptr, &np) != CL_SUCCESS || np == 0) return out;
    std::vector<cl_platform_id> plats(np);
    RPF_CL_CHECK(clGetPlatformIDs(np, plats.data(), nullptr));
    for (cl_platform_id p : plats) {
        cl_uint nd = 0;
        if (clGetDeviceIDs(p, CL_DEVICE_TYPE_ALL, 0, nullptr, &nd) != CL_SUCCESS || nd == 0)
            continue;
        std::vector<cl_device_id> devs(nd);
        RPF_CL_CHECK(clGetDeviceIDs(p, CL_DEVICE_TYPE_ALL, nd, devs.data(), nullptr));
        for (cl_device_id d : devs) {
            DeviceInfo di;
            di.index = static_cast<int>(out.size());
            di.platform = platform_str(p, CL_PLATFORM_NAME);
            di.platform_version = platform_str(p, CL_PLATFORM_VERSION);
            di.name = device_str(d, CL_DEVICE_NAME);
            di.vendor = device_str(d, CL_DEVICE_VENDOR);
            di.driver_version = device_str(d, CL_DRIVER_VERSION);
            di.version = device_str(d, CL_DEVICE_VERSION);
            auto type = device_val<cl_device_type>(d, CL_DEVICE_TYPE);
            di.is_gpu = (type & CL_DEVICE_TYPE_GPU) != 0;
            di.is_cpu = (type & CL_DEVICE_TYPE_CPU) != 0;
            di.global_mem_bytes = device_val<cl_ulong>(d, CL_DEVICE_GLOBAL_MEM_SIZE);
            di.max_alloc_bytes = device_val<cl_ulong>(d, CL_DEVICE_MAX_MEM_ALLOC_SIZE);
            di.local_mem_bytes = device_val<cl_ulong>(d, CL_DEVICE_LOCAL_MEM_SIZE);
            di.compute_units = device_val<cl_uint>(d, CL_DEVICE_MAX_COMPUTE_UNITS);
            di.max_work_group =
                static_cast<uint32_t>(device_val<size_t>(d, CL_DEVICE_MAX_WORK_GROUP_SIZE));
            di.platform_id = p;
            di.device_id = d;
            out.push_back(di);
        }
    }
    return out;
}

int default_device_index() {
    auto devs = list_devices();
    if (devs.empty())
        throw Error("no OpenCL device found (is an ICD such as pocl-opencl-icd installed?)");
    if (const auto chosen = env::integer(env::Knob::kDevice)) {
        const int env = static_cast<int>(*chosen);
        if (env >= static_cast<int>(devs.size()))
            throw Error("RPF_DEVICE=" + std::to_string(env) + " but only " +
                        std::to_string(devs.size()) +
                        " OpenCL device(s) exist (see `rpf devices`)");
        return env;
    }
    for (const auto& d : devs)
        if (d.is_gpu) return d.index;
    for (const auto& d : devs)
        if (d.is_cpu) return d.index;
    return 0;
}

// ---------------------------------------------------------------- buffer pool

Buffer::~Buffer() {
    derived_cache::released(mem_);  // the pool hands this cl_mem out again
    pool_->release(mem_, bytes_);
}

BufferPool::BufferPool(cl_context ctx, uint64_t max_alloc, std::string device_name)
    : ctx_(ctx), max_alloc_(max_alloc), device_name_(std::move(device_name)) {}

BufferPool::~BufferPool() { trim(); }

size_t BufferPool::bucket_bytes(size_t bytes) {
    if (bytes <= 256) return 256;
    size_t p = 1;
    while ((p << 1) <= bytes) p <<= 1;  // p = largest power of two <= bytes
    size_t step = p / 4;
    return (bytes + step - 1) / step * step;
}

std::shared_ptr<Buffer> BufferPool::alloc(size_t bytes) {
    size_t b = bucket_bytes(bytes);
    {
        std::lock_guard<std::mutex> lock(mu_);
        auto it = free_.find(b);
        if (it != free_.end() && !it->second.empty()) {
            cl_mem m = it->second.back();
            it->second.pop_back();
            stats_.reuses++;
            stats_.bytes_free -= b;
            return std::make_shared<Buffer>(this, m, b);
        }
    }
    if (b > max_alloc_)
        throw OutOfMemory("cannot allocate " + std::to_string(bytes) + " bytes on '" +
                          device_name_ + "': the device's largest allocation is " +
                          std::to_string(max_alloc_) + " bytes");
    cl_int st = CL_SUCCESS;
    cl_mem m = clCreateBuffer(ctx_, CL_MEM_READ_WRITE, b, nullptr, &st);
    if (st == CL_MEM_OBJECT_ALLOCATION_FAILURE || st == CL_OUT_OF_RESOURCES ||
        st == CL_OUT_OF_HOST_MEMORY || st == CL_INVALID_BUFFER_SIZE) {
        trim();  // give the free lists back and try once more
        m = clCreateBuffer(ctx_, CL_MEM_READ_WRITE, b, nullptr, &st);
        if (st != CL_SUCCESS)
            throw OutOfMemory("out of device memory allocating " + std::to_string(bytes) +
                              " bytes on '" + device_name_ + "' (" + cl_status_name(st) + ")");
    }
    if (st != CL_SUCCESS) throw ClError(st, "clCreateBuffer", __FILE__, __LINE__);
    std::lock_guard<std::mutex> lock(mu_);
    stats_.creates++;
    stats_.bytes_created += b;
    return std::make_shared<Buffer>(this, m, b);
}

void BufferPool::release(cl_mem mem, size_t bytes) {
    std::lock_guard<std::mutex> lock(mu_);
    free_[bytes].push_back(mem);
    stats_.bytes_free += bytes;
}

void BufferPool::trim() {
    std::lock_guard<std::mutex> lock(mu_);
    for (auto& [b, list] : free_)
        for (cl_mem m : list) clReleaseMemObject(m);
    free_.clear();
    stats_.bytes_free = 0;
}

PoolStats BufferPool::stats() const {
    std::lock_guard<std::mutex> lock(mu_);
    return stats_;
}

// ---------------------------------------------------------------- device

Device::Device(int index) {
    auto devs = list_devices();
    if (devs.empty())
        throw Error("no OpenCL device found (is an ICD such as pocl-opencl-icd installed?)");
    if (index < 0) index = default_device_index();
    if (index >= static_cast<int>(devs.size()))
        throw Error("unknown OpenCL device index " + std::to_string(index) + ": " +
                    std::to_string(devs.size()) + " device(s) exist (see `rpf devices`)");
    info_ = devs[index];
    debug_ = static_cast<int>(env::integer_or(env::Knob::kDebug, 0));
    profile_ = env::integer_or(env::Knob::kProfile, 0) > 0;
    cl_int st = CL_SUCCESS;
    cl_context_properties props[] = {CL_CONTEXT_PLATFORM,
                                     reinterpret_cast<cl_context_properties>(info_.platform_id), 0};
    context_ = ClContext(clCreateContext(props, 1, &info_.device_id, nullptr, nullptr, &st));
    if (st != CL_SUCCESS)
        throw ClError(st, "clCreateContext(" + info_.name + ")", __FILE__, __LINE__);
    queue_ = ClQueue(clCreateCommandQueue(context_.get(), info_.device_id, 0, &st));
    if (st != CL_SUCCESS)
        throw ClError(st, "clCreateCommandQueue(" + info_.name + ")", __FILE__, __LINE__);
    pool_ = std::make_unique<BufferPool>(context_.get(), info_.max_alloc_bytes, info_.name);
}

Device::~Device() {
    if (queue_) clFinish(queue_.get());
    if (profile_ && !profile_table_.empty()) std::cerr << profile_report();
    kernels_.clear();
    programs_.clear();
    pool_.reset();
}

double program_build_ms_total() { return g_program_build_us.load() * 1e-3; }

std::string Device::description() const {
    return info_.name + " (" + info_.platform + ", driver " + info_.driver_version + ")";
}

cl_program Device::build_program(const std::string& family, const std::string& options) {
    const auto t0 = std::chrono::steady_clock::now();
    struct AddTime {  // on every exit, the time spent here
        std::atomic<int64_t>& us;
        std::chrono::steady_clock::time_point t0;
        ~AddTime() {
            us += std::chrono::duration_cast<std::chrono::microseconds>(
                      std::chrono::steady_clock::now() - t0)
                      .count();
        }
    } add_time{g_program_build_us, t0};
    std::string source =
        cl_source("common.clh") + "\n#line 1 \"" + family + ".cl\"\n" + cl_source(family + ".cl");
    std::string opts = "-cl-std=CL1.2 -cl-mad-enable " + options;
    if (info_.is_cpu) opts += " -DRPF_DEVICE_CPU=1";
    if (info_.is_gpu) opts += " -DRPF_DEVICE_GPU=1";
    ProgramCache cache;
    std::string key =
        ProgramCache::key(source, opts, info_.name, info_.driver_version, info_.platform_version);
    cl_int st = CL_SUCCESS;
    if (auto bin = cache.load(key)) {
        const unsigned char* ptr = bin->data();
        size_t len = bin->size();
        cl_int bin_status = CL_SUCCESS;
        cl_program p = clCreateProgramWithBinary(context_.get(), 1, &info_.device_id, &len, &ptr,
                                                 &bin_status, &st);
        if (st == CL_SUCCESS && bin_status == CL_SUCCESS &&
            clBuildProgram(p, 1, &info_.device_id, opts.c_str(), nullptr, nullptr) == CL_SUCCESS) {
            programs_loaded_++;
            if (debug_ >= 1) std::cerr << "rpf: program " << family << " loaded from cache\n";
            return p;
        }
        if (p) clReleaseProgram(p);  // broken entry: rebuild from source below
    }
    const char* src = source.c_str();
    size_t len = source.size();
    cl_program p = clCreateProgramWithSource(context_.get(), 1, &src, &len, &st);
    if (st != CL_SUCCESS)
        throw ClError(st, "clCreateProgramWithSource(" + family + ")", __FILE__, __LINE__);
    st = clBuildProgram(p, 1, &info_.device_id, opts.c_str(), nullptr, nullptr);
    if (st != CL_SUCCESS) {
        size_t n = 0;
        clGetProgramBuildInfo(p, info_.device_id, CL_PROGRAM_BUILD_LOG, 0, nullptr, &n);
        std::string log(n, '\0');
        clGetProgramBuildInfo(p, info_.device_id, CL_PROGRAM_BUILD_LOG, n, log.data(), nullptr);
        clReleaseProgram(p);
        throw ClBuildError(family + " [" + opts + "]", info_.name, log);
    }
    programs_compiled_++;
    if (debug_ >= 1) std::cerr << "rpf: program " << family << " compiled [" << opts << "]\n";
    size_t bin_size = 0;
    if (clGetProgramInfo(p, CL_PROGRAM_BINARY_SIZES, sizeof(size_t), &bin_size, nullptr) ==
            CL_SUCCESS &&
        bin_size > 0) {
        std::vector<unsigned char> bin(bin_size);
        unsigned char* ptr = bin.data();
        if (clGetProgramInfo(p, CL_PROGRAM_BINARIES, sizeof(ptr), &ptr, nullptr) == CL_SUCCESS)
            cache.store(key, bin);
    }
    return p;
}

cl_kernel Device::kernel(const std::string& family, const std::string& name,
                         const std::string& options) {
    std::string pkey = family + "\n" + options;
    std::string kkey = pkey + "\n" + name;
    auto kit = kernels_.find(kkey);
    if (kit != kernels_.end()) return kit->second.get();
    auto pit = programs_.find(pkey);
    if (pit == programs_.end()) {
        pit = programs_.emplace(pkey, ClProgram(build_program(family, options))).first;
        ProgramCache().note_program(device_key(), family, options);
    }
    cl_int st = CL_SUCCESS;
    cl_kernel k = clCreateKernel(pit->second.get(), name.c_str(), &st);
    if (st != CL_SUCCESS)
        throw ClError(st, "clCreateKernel(" + family + "::" + name + ")", __FILE__, __LINE__);
    launches_[k].key = kkey;
    return kernels_.emplace(kkey, ClKernel(k)).first->second.get();
}

void Device::note_launch(cl_kernel k, int dims, const size_t* g, const size_t* local) {
    size_t width = 0;
    uint64_t code = static_cast<uint64_t>(dims);
    for (int i = 0; i < dims; ++i) {
        width = std::max(width, g[i]);
        code = code * 65537 + (local ? local[i] : 0);
    }
    const bool small = width < 65535;  // PoCL's grid_width_specialization_limit (USHRT_MAX)
    code = code * 2 + (small ? 1 : 0);
    KernelLaunches& kl = launches_[k];
    if (std::find(kl.codes.begin(), kl.codes.end(), code) != kl.codes.end()) return;
    kl.codes.push_back(code);
    ++launch_variants_;
    std::string line;
    if (!kl.key.empty()) {
        line = kl.key;
        for (char& c : line)
            if (c == '\n') c = '\t';
    } else {
        char name[256] = {0};
        clGetKernelInfo(k, CL_KERNEL_FUNCTION_NAME, sizeof(name) - 1, name, nullptr);
        line = std::string("?\t?\t") + name;
    }
    line += "\t";
    for (int i = 0; i < dims; ++i)
        line += (i ? "," : "") + (local ? std::to_string(local[i]) : std::string("auto"));
    line += small ? "\tsmall" : "\tlarge";
    if (ProgramCache().note_launch(device_key(), line)) {
        ++new_launch_variants_;
        if (debug_ >= 1) std::cerr << "rpf: new launch variant " << line << "\n";
    }
}

std::string Device::device_key() const {
    return ProgramCache::device_key(info_.name, info_.driver_version, info_.platform_version);
}

std::vector<ProgramSpec> Device::known_programs() const {
    std::vector<ProgramSpec> out;
    for (auto& [f, o] : ProgramCache().programs(device_key())) out.push_back({f, o});
    return out;
}

void Device::prebuild(const std::vector<ProgramSpec>& specs, int threads,
                      const std::function<void(int, int)>& progress) {
    std::vector<ProgramSpec> todo;
    for (const auto& sp : specs)
        if (!programs_.count(sp.family + "\n" + sp.options) &&
            std::find(todo.begin(), todo.end(), sp) == todo.end())
            todo.push_back(sp);
    const int total = static_cast<int>(todo.size());
    if (total == 0) {
        if (progress) progress(0, 0);
        return;
    }
    if (threads <= 0) threads = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
    threads = std::min(threads, total);
    // Workers take the next spec; the calling thread reports progress as results arrive.
    std::vector<cl_program> built(todo.size(), nullptr);
    std::vector<std::string> errors(todo.size());
    std::atomic<int> next{0}, done{0};
    std::mutex mu;
    std::condition_variable cv;
    std::vector<std::thread> pool;
    for (int t = 0; t < threads; ++t)
        pool.emplace_back([&] {
            for (int i; (i = next++) < total;) {
                try {
                    built[i] = build_program(todo[i].family, todo[i].options);
                } catch (const std::exception& e) {
                    errors[i] = e.what();
                }
                std::lock_guard<std::mutex> lock(mu);
                ++done;
                cv.notify_one();
            }
        });
    for (int reported = 0; reported < total;) {
        std::unique_lock<std::mutex> lock(mu);
        cv.wait(lock, [&] { return done > reported; });
        reported = done;
        lock.unlock();
        if (progress) progress(reported, total);
    }
    for (auto& th : pool) th.join();
    std::string first_error;
    for (int i = 0; i < total; ++i) {
        if (built[i]) {
            programs_.emplace(todo[i].family + "\n" + todo[i].options, ClProgram(built[i]));
            ProgramCache().note_program(device_key(), todo[i].family, todo[i].options);
        } else if (first_error.empty()) {
            first_error = errors[i];
        }
    }
    if (!first_error.empty()) throw Error("prebuild: " + first_error);
}

void Device::launch(cl_kernel k, int dims, const size_t* global, const size_t* local) {
    size_t g[3];
    for (int i = 0; i < dims; ++i) {
        g[i] = global[i];
        if (g[i] == 0) return;  // nothing to do
        if (local && local[i]) g[i] = (g[i] + local[i] - 1) / local[i] * local[i];
    }
    // CPU drivers (PoCL) compile a work-group function per local size (and grid class: any
    // dimension >= 65535 work-items or not) at its first launch. Left to pick (local ==
    // nullptr), PoCL takes a divisor of the global size, so every new tensor size (PTv3's
    // data-dependent voxel counts, another --points) compiled every elementwise kernel again
    // (the 78 s first call after `rpf devices --warm`); the largest power of two dividing the
    // size (ccc309a) still gave up to 11 local sizes per kernel, reached at random by the
    // data. Here the work-group budget takes one of three values by the launch's work-items:
    // 256 from 1024 per compute unit on (4 groups of 256 per unit), 16 from 64 per unit on,
    // else 1 (small launches still spread over the units). A 1-D launch takes the whole budget,
    // and each dimension of a 2-D or 3-D one min(budget left, the next power of two >= its
    // size), the budget divided by each dimension's local size (so a small first dimension,
    // e.g. channels / 8, is not padded 16-fold). The global size is rounded up to it (every
    // kernel launched without a local size guards its indices against the true sizes). So a
    // 1-D kernel meets at most three local sizes per grid class over all sizes, a 2-D one three
    // per size class of its small dimensions, and `rpf devices --warm` can reach them.
    size_t lp[3];
    if (!local && info_.is_cpu) {
        size_t items = 1;
        for (int i = 0; i < dims; ++i) items *= g[i];
        const size_t units = std::max<uint32_t>(1, info_.compute_units);
        size_t budget = items >= 4 * units * kCpuAutoLocal ? kCpuAutoLocal
                        : items >= 4 * units * 16          ? 16
                                                           : 1;
        while (info_.max_work_group && budget > info_.max_work_group) budget /= 2;
        for (int i = 0; i < dims; ++i) {
            size_t l = 1;
            while (l * 2 <= budget && (dims == 1 || l < g[i])) l *= 2;
            lp[i] = l;
            budget /= l;
            g[i] = (g[i] + l - 1) / l * l;
        }
        local = lp;
    }
    note_launch(k, dims, g, local);
    auto t0 = std::chrono::steady_clock::now();
    if (profile_) clFinish(queue_.get());
    cl_int st =
        clEnqueueNDRangeKernel(queue_.get(), k, dims, nullptr, g, local, 0, nullptr, nullptr);
    if (profile_ && st == CL_SUCCESS) {
        clFinish(queue_.get());
        char name[256] = {0};
        clGetKernelInfo(k, CL_KERNEL_FUNCTION_NAME, sizeof(name) - 1, name, nullptr);
        auto& e = profile_table_[name];
        e.ms += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0)
                    .count();
        e.calls++;
    }
    if (st != CL_SUCCESS) {
        char name[256] = {0};
        clGetKernelInfo(k, CL_KERNEL_FUNCTION_NAME, sizeof(name) - 1, name, nullptr);
        throw ClError(st, std::string("clEnqueueNDRangeKernel(") + name + ")", __FILE__, __LINE__);
    }
    if (debug_ >= 2) RPF_CL_CHECK(clFinish(queue_.get()));
}

void Device::launch1d(cl_kernel k, size_t n, size_t local) {
    size_t l = local;
    launch(k, 1, &n, l ? &l : nullptr);
}

void Device::write(cl_mem dst, size_t off, size_t bytes, const void* src) {
    if (bytes == 0) return;
    derived_cache::written(dst);
    RPF_CL_CHECK(
        clEnqueueWriteBuffer(queue_.get(), dst, CL_TRUE, off, bytes, src, 0, nullptr, nullptr));
}
void Device::read(cl_mem src, size_t off, size_t bytes, void* dst) {
    if (bytes == 0) return;
    RPF_CL_CHECK(
        clEnqueueReadBuffer(queue_.get(), src, CL_TRUE, off, bytes, dst, 0, nullptr, nullptr));
}
void Device::copy(cl_mem src, size_t so, cl_mem dst, size_t d_off, size_t bytes) {
    if (bytes == 0) return;
    derived_cache::written(dst);
    RPF_CL_CHECK(
        clEnqueueCopyBuffer(queue_.get(), src, dst, so, d_off, bytes, 0, nullptr, nullptr));
}
void Device::fill_zero(cl_mem dst, size_t off, size_t bytes) {
    if (bytes == 0) return;
    derived_cache::written(dst);
    if (off % 4 == 0 && bytes % 4 == 0) {
        cl_uint zero = 0;
        RPF_CL_CHECK(
            clEnqueueFillBuffer(queue_.get(), dst, &zero, 4, off, bytes, 0, nullptr, nullptr));
    } else {
        unsigned char zero = 0;
        RPF_CL_CHECK(
            clEnqueueFillBuffer(queue_.get(), dst, &zero, 1, off, bytes, 0, nullptr, nullptr));
    }
}
void Device::finish() { RPF_CL_CHECK(clFinish(queue_.get())); }

std::string Device::profile_report() const {
    std::vector<std::pair<std::string, KernelTime>> rows(profile_table_.begin(),
                                                         profile_table_.end());
    std::sort(rows.begin(), rows.end(), [](auto& a, auto& b) { return a.second.ms > b.second.ms; });
    double total = 0;
    for (auto& r : rows) total += r.second.ms;
    std::ostringstream os;
    os << "rpf profile (" << info_.name << "): " << total << " ms in kernels\n";
    for (auto& [name, t] : rows) {
        char line[256];
        std::snprintf(line, sizeof(line), "  %-32s %10.2f ms %6.1f %% %8lld calls\n", name.c_str(),
                      t.ms, total > 0 ? 100.0 * t.ms / total : 0.0, (long long)t.calls);
        os << line;
    }
    return os.str();
}

}  // namespace rpf
