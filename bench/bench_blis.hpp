// BLIS's sgemm for the GEMM bench, beside OpenBLAS in the same process: both export
// cblas_sgemm, so BLIS (Debian's libblis4, any threading flavour) is opened at run time with
// its own symbol scope (RTLD_DEEPBIND) and called through its cblas_sgemm; its thread count is
// set to the hardware threads (BLIS defaults to one). Absent library: blis_sgemm() is null.
#pragma once
#include <dlfcn.h>

#include <thread>

namespace rpf::bench {

// cblas_sgemm with the CBLAS enum values (101 row-major, 111 no-trans, 112 trans) as ints.
using SgemmFn = void (*)(int order, int ta, int tb, int m, int n, int k, float alpha,
                         const float* a, int lda, const float* b, int ldb, float beta, float* c,
                         int ldc);

inline SgemmFn blis_sgemm() {
    static SgemmFn fn = [] {
        void* h = dlopen("libblis.so.4", RTLD_NOW | RTLD_LOCAL | RTLD_DEEPBIND);
        if (!h) return SgemmFn(nullptr);
        if (auto set = reinterpret_cast<void (*)(long)>(dlsym(h, "bli_thread_set_num_threads")))
            set(static_cast<long>(std::max(1u, std::thread::hardware_concurrency())));
        return reinterpret_cast<SgemmFn>(dlsym(h, "cblas_sgemm"));
    }();
    return fn;
}

}  // namespace rpf::bench
