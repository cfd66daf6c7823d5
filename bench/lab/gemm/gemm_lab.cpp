// Standalone GEMM lab: times OpenCL kernel variants (bench/lab/gemm/v*.cl) against OpenBLAS
// cblas_sgemm in the same process, C(M,N) = A(M,K) * B(K,N), row-major, B packed on the host
// into column panels once (weights). Not part of the main build; see README.md.
#define CL_TARGET_OPENCL_VERSION 120
#include <CL/cl.h>
#include <cblas.h>

#include <algorithm>
#include <cctype>
#include <thread>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <functional>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#define CK(x)                                                                   \
    do {                                                                        \
        cl_int e_ = (x);                                                        \
        if (e_ != CL_SUCCESS) {                                                 \
            std::fprintf(stderr, "%s:%d: %s -> %d\n", __FILE__, __LINE__, #x, e_); \
            std::exit(1);                                                       \
        }                                                                       \
    } while (0)

struct Variant {
    std::string name;     // file stem: vN.cl
    std::string opts;     // extra build options
    int wi_rows, wi_cols; // C block per work-item
    int lx, ly;           // local size
    int nr;               // B panel width
    int panel_pad;        // extra floats between panels (anti-aliasing)
    int order;            // 0: x=cols, y=rows ; 1: x=rows, y=cols
    int kc;               // K block per launch (0: all of K in one launch)
};

static double now() {
    return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch())
        .count();
}

static std::string read_file(const std::string& p) {
    std::ifstream f(p);
    if (!f) {
        std::fprintf(stderr, "cannot open %s\n", p.c_str());
        std::exit(1);
    }
    std::stringstream ss;
    ss << f.rdbuf();
    return ss.str();
}

struct Cl {
    cl_platform_id plat;
    cl_device_id dev;
    cl_context ctx;
    cl_command_queue q;
};

static Cl cl_init() {
    Cl c;
    CK(clGetPlatformIDs(1, &c.plat, nullptr));
    CK(clGetDeviceIDs(c.plat, CL_DEVICE_TYPE_ALL, 1, &c.dev, nullptr));
    cl_int e;
    c.ctx = clCreateContext(nullptr, 1, &c.dev, nullptr, nullptr, &e);
    CK(e);
    c.q = clCreateCommandQueue(c.ctx, c.dev, 0, &e);
    CK(e);
    return c;
}

static cl_kernel build(Cl& c, const std::string& dir, const Variant& v, double* build_s) {
    std::string stem = v.name;
    while (!stem.empty() && std::isalpha((unsigned char)stem.back())) stem.pop_back();
    std::string src = read_file(dir + "/" + stem + ".cl");
    const char* s = src.c_str();
    cl_int e;
    cl_program p = clCreateProgramWithSource(c.ctx, 1, &s, nullptr, &e);
    CK(e);
    char opt[512];
    std::snprintf(opt, sizeof opt, "-cl-mad-enable -DNR=%d %s", v.nr, v.opts.c_str());
    double t0 = now();
    e = clBuildProgram(p, 1, &c.dev, opt, nullptr, nullptr);
    *build_s = now() - t0;
    if (e != CL_SUCCESS) {
        size_t n;
        clGetProgramBuildInfo(p, c.dev, CL_PROGRAM_BUILD_LOG, 0, nullptr, &n);
        std::string log(n, 0);
        clGetProgramBuildInfo(p, c.dev, CL_PROGRAM_BUILD_LOG, n, &log[0], nullptr);
        std::fprintf(stderr, "build %s failed:\n%s\n", v.name.c_str(), log.c_str());
        std::exit(1);
    }
    cl_kernel k = clCreateKernel(p, "gemm", &e);
    CK(e);
    clReleaseProgram(p);
    return k;
}

// B (K,N) row-major -> panels of nr columns, each K*nr floats (+pad), zero padded in N.
static std::vector<float> pack_b(const std::vector<float>& B, int K, int N, int nr, int pad,
                                 int* panel_stride) {
    int np = (N + nr - 1) / nr;
    *panel_stride = K * nr + pad;
    std::vector<float> P((size_t)np * *panel_stride, 0.f);
    for (int p = 0; p < np; ++p)
        for (int k = 0; k < K; ++k)
            for (int c = 0; c < nr; ++c) {
                int n = p * nr + c;
                P[(size_t)p * *panel_stride + (size_t)k * nr + c] =
                    n < N ? B[(size_t)k * N + n] : 0.f;
            }
    return P;
}

int main(int argc, char** argv) {
    std::string dir = ".";
    std::vector<std::string> want;
    std::vector<std::vector<int>> shapes;
    int reps = 3;
    int lda_pad = 0;
    bool blas = true;
    for (int i = 1; i < argc; ++i) {
        std::string a = argv[i];
        if (a == "--dir") dir = argv[++i];
        else if (a == "--reps") reps = std::atoi(argv[++i]);
        else if (a == "--lda-pad") lda_pad = std::atoi(argv[++i]);
        else if (a == "--no-blas") blas = false;
        else if (a == "--shape") {
            int m, k, n;
            std::sscanf(argv[++i], "%dx%dx%d", &m, &k, &n);
            shapes.push_back({m, k, n});
        } else want.push_back(a);
    }
    if (shapes.empty())
        shapes = {{5000, 512, 1536}, {5000, 512, 4096}, {5000, 2048, 512},
                  {5000, 512, 512},  {20000, 512, 1536}, {2048, 2048, 2048}};

    // name, opts, wi_rows, wi_cols, lx, ly, nr, panel_pad, order
    std::vector<Variant> all = {
        {"v1", "", 6, 16, 16, 1, 16, 0, 0, 0},
        {"v2", "", 6, 16, 16, 1, 16, 0, 0, 512},
        {"v2b", "", 6, 16, 16, 1, 16, 0, 0, 256},
        {"v3a", "-DMR=6 -DNV=2", 6, 16, 16, 1, 16, 0, 0, 512},
        {"v3b", "-DMR=4 -DNV=3", 4, 24, 16, 1, 24, 0, 0, 512},
        {"v3c", "-DMR=3 -DNV=4", 3, 32, 16, 1, 32, 0, 0, 512},
        {"v3d", "-DMR=6 -DNV=2 -DKU=4", 6, 16, 16, 1, 16, 0, 0, 512},
        {"v3e", "-DMR=4 -DNV=3 -DKU=4", 4, 24, 16, 1, 24, 0, 0, 512},
        {"v3f", "-DMR=6 -DNV=2", 6, 16, 8, 1, 16, 0, 0, 512},
        {"v3g", "-DMR=6 -DNV=2", 6, 16, 32, 1, 16, 0, 0, 512},
        {"v3h", "-DMR=6 -DNV=2", 6, 16, 4, 4, 16, 0, 0, 512},
        {"v3i", "-DMR=6 -DNV=2", 6, 16, 8, 4, 16, 0, 0, 512},
        {"v3j", "-DMR=6 -DNV=2", 6, 16, 2, 8, 16, 0, 0, 512},
        {"v3k", "-DMR=6 -DNV=2", 6, 16, 4, 4, 16, 0, 0, 256},
        {"v3l", "-DMR=6 -DNV=2", 6, 16, 8, 8, 16, 0, 0, 256},
    };
    std::vector<Variant> vs;
    for (auto& v : all)
        if (want.empty() || std::find(want.begin(), want.end(), v.name) != want.end())
            vs.push_back(v);

    Cl c = cl_init();
    char dn[256];
    clGetDeviceInfo(c.dev, CL_DEVICE_NAME, sizeof dn, dn, nullptr);
    std::printf("device: %s\n", dn);
    std::vector<cl_kernel> ks;
    for (auto& v : vs) {
        double bs;
        ks.push_back(build(c, dir, v, &bs));
        std::printf("built %s in %.2fs\n", v.name.c_str(), bs);
    }

    std::mt19937 rng(1234);
    std::uniform_real_distribution<float> U(-1.f, 1.f);
    for (auto& sh : shapes) {
        int M = sh[0], K = sh[1], N = sh[2];
        int lda = K + lda_pad, ldc = N;
        double flop = 2.0 * M * K * N;
        std::vector<float> A((size_t)M * lda), B((size_t)K * N), Cref((size_t)M * ldc),
            Cd((size_t)M * ldc);
        for (auto& x : A) x = U(rng);
        for (auto& x : B) x = U(rng);
        cl_int e;
        cl_mem dA = clCreateBuffer(c.ctx, CL_MEM_READ_ONLY | CL_MEM_COPY_HOST_PTR,
                                   A.size() * 4, A.data(), &e);
        CK(e);
        std::vector<cl_mem> dCs, dBs;
        std::vector<std::function<void()>> runs;
        for (size_t vi = 0; vi < vs.size(); ++vi) {
            const Variant& v = vs[vi];
            int ps;
            std::vector<float> P = pack_b(B, K, N, v.nr, v.panel_pad, &ps);
            cl_mem dB = clCreateBuffer(c.ctx, CL_MEM_READ_ONLY | CL_MEM_COPY_HOST_PTR,
                                       P.size() * 4, P.data(), &e);
            CK(e);
            cl_mem dC = clCreateBuffer(c.ctx, CL_MEM_READ_WRITE, Cd.size() * 4, nullptr, &e);
            CK(e);
            float nanv = NAN;
            CK(clEnqueueFillBuffer(c.q, dC, &nanv, 4, 0, Cd.size() * 4, 0, nullptr, nullptr));
            dBs.push_back(dB);
            dCs.push_back(dC);
            size_t tx = (N + v.wi_cols - 1) / v.wi_cols, ty = (M + v.wi_rows - 1) / v.wi_rows;
            size_t lx = v.lx, ly = v.ly;
            size_t ax = v.order == 0 ? tx : ty, ay = v.order == 0 ? ty : tx;
            size_t gx = (ax + lx - 1) / lx * lx, gy = (ay + ly - 1) / ly * ly;
            cl_kernel k = ks[vi];
            int kc = v.kc > 0 ? v.kc : K;
            runs.push_back([=, &c, &K, &M, &N]() mutable {
                CK(clSetKernelArg(k, 0, sizeof(cl_mem), &dA));
                CK(clSetKernelArg(k, 1, sizeof(int), &lda));
                CK(clSetKernelArg(k, 2, sizeof(cl_mem), &dB));
                CK(clSetKernelArg(k, 3, sizeof(int), &ps));
                CK(clSetKernelArg(k, 4, sizeof(cl_mem), &dC));
                CK(clSetKernelArg(k, 5, sizeof(int), &ldc));
                CK(clSetKernelArg(k, 6, sizeof(int), &M));
                CK(clSetKernelArg(k, 7, sizeof(int), &N));
                CK(clSetKernelArg(k, 8, sizeof(int), &K));
                size_t g[2] = {gx, gy}, l[2] = {lx, ly};
                for (int k0 = 0; k0 < K; k0 += kc) {
                    int k1 = std::min(K, k0 + kc), acc = k0 > 0;
                    CK(clSetKernelArg(k, 9, sizeof(int), &k0));
                    CK(clSetKernelArg(k, 10, sizeof(int), &k1));
                    CK(clSetKernelArg(k, 11, sizeof(int), &acc));
                    CK(clEnqueueNDRangeKernel(c.q, k, 2, nullptr, g, l, 0, nullptr, nullptr));
                }
                CK(clFinish(c.q));
            });
        }
        // rounds: baseline and every variant in turn, best time of each (robust to noise
        // from other processes on the shared cores); sleeps let OpenBLAS/PoCL threads idle.
        double tb = 1e30;
        std::vector<double> best(vs.size(), 1e30), first(vs.size(), 0);
        for (int r = 0; r < reps + 1; ++r) {
            if (blas) {
                double t0 = now();
                cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasNoTrans, M, N, K, 1.f, A.data(),
                            lda, B.data(), N, 0.f, Cref.data(), ldc);
                double t = now() - t0;
                if (r > 0) tb = std::min(tb, t);
                std::this_thread::sleep_for(std::chrono::milliseconds(300));
            }
            for (size_t vi = 0; vi < vs.size(); ++vi) {
                double t0 = now();
                runs[vi]();
                double t = now() - t0;
                if (r == 0) first[vi] = t;
                else best[vi] = std::min(best[vi], t);
                std::this_thread::sleep_for(std::chrono::milliseconds(50));
            }
        }
        if (blas)
            std::printf("%dx%dx%d openblas %.2f ms %.1f GF/s\n", M, K, N, tb * 1e3,
                        flop / tb * 1e-9);
        for (size_t vi = 0; vi < vs.size(); ++vi) {
            CK(clEnqueueReadBuffer(c.q, dCs[vi], CL_TRUE, 0, Cd.size() * 4, Cd.data(), 0,
                                   nullptr, nullptr));
            double maxerr = 0;
            bool bad = false;
            if (blas) {
                for (int i = 0; i < M; ++i)
                    for (int j = 0; j < N; ++j) {
                        double d = std::fabs((double)Cd[(size_t)i * ldc + j] -
                                             Cref[(size_t)i * ldc + j]);
                        if (!(d == d)) bad = true;
                        maxerr = std::max(maxerr, d);
                    }
            }
            bool ok = !bad && maxerr < 1e-5 * K;
            std::printf("%dx%dx%d %-4s %.2f ms %.1f GF/s (first %.1f ms) ratio %.3f err %.2e %s\n",
                        M, K, N, vs[vi].name.c_str(), best[vi] * 1e3, flop / best[vi] * 1e-9,
                        first[vi] * 1e3, tb / best[vi], maxerr, ok ? "ok" : "FAIL");
            clReleaseMemObject(dBs[vi]);
            clReleaseMemObject(dCs[vi]);
        }
        std::fflush(stdout);
        clReleaseMemObject(dA);
    }
    return 0;
}
