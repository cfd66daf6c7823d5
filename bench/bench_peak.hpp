// `rpf-bench peak`: the ceilings of the machine the bench runs on, measured in the same run as
// the figures they qualify. Two kernels, each as OpenCL (cl_kernels/peak.cl, on the device) and
// as C++ loops (host threads, the widest vector ISA the CPU has, chosen at run time), each on
// one thread and on all: an FMA-only loop over the native vector width (peak_gflops: no
// program does more floating-point work per second) and an L1-resident GEMM micro-kernel with
// gemm_cpu's register block (ceiling_gflops: a GEMM whose operands never leave L1 gets no
// more). The GEMM and attention benches measure both at their start and print them, with our
// shares of them, on every line.
#pragma once
#include <string>

#include "host/device.hpp"

namespace rpf::bench {

struct Peak {
    int vw = 0;           // native float vector width of the OpenCL device
    std::string cpp_isa;  // ISA of the C++ loops: avx512f, avx2+fma or sse2
    int threads = 0;      // host threads used for "all" (= hardware threads)
    double fma_cl_1 = 0, fma_cl_all = 0, gemm_cl_1 = 0, gemm_cl_all = 0;      // GFLOP/s
    double fma_cpp_1 = 0, fma_cpp_all = 0, gemm_cpp_1 = 0, gemm_cpp_all = 0;  // GFLOP/s
    double peak() const;     // the larger FMA figure on all threads (OpenCL or C++)
    double ceiling() const;  // the larger GEMM micro-kernel figure on all threads
};

// Measures every figure (best of `tries` runs of ~0.2 s each). Device must be a CPU for the
// C++ figures to mean the same machine; on a GPU they describe the host.
Peak measure_peak(Device& dev, int tries = 3);

// ,"peak_gflops":..,"ceiling_gflops":..,"peak_share":..,"ceiling_share":..,"load1":.. for a
// bench line that reached `gflops` (shares are gflops / peak and gflops / ceiling).
std::string peak_fields(const Peak& p, double gflops);

int bench_peak(int argc, char** argv);

}  // namespace rpf::bench
