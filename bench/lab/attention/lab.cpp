// Standalone kernel lab for varlen multi-head attention: raw OpenCL C API, a double reference,
// and the in-process OpenBLAS baseline (QK^T sgemm, softmax, PV sgemm per segment and head).
// Build: see build.sh. Usage: ./attn_lab check | ./attn_lab bench <case> <fwd|bwd> <variant> [reps]
// Not part of the main build.
#define CL_TARGET_OPENCL_VERSION 120
#include <CL/cl.h>
#include <cblas.h>

#include <algorithm>
#include <chrono>
#include <ctime>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <random>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#define CK(x)                                                                         \
    do {                                                                              \
        cl_int e_ = (x);                                                              \
        if (e_ != CL_SUCCESS) {                                                       \
            std::fprintf(stderr, "%s:%d %s -> %d\n", __FILE__, __LINE__, #x, e_);     \
            std::exit(1);                                                             \
        }                                                                             \
    } while (0)

static double cpu_ms() {
    timespec ts;
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
    return ts.tv_sec * 1e3 + ts.tv_nsec * 1e-6;
}
static double now_ms() {
    using namespace std::chrono;
    return duration<double, std::milli>(steady_clock::now().time_since_epoch()).count();
}

struct Cl {
    cl_platform_id plat;
    cl_device_id dev;
    cl_context ctx;
    cl_command_queue q;
    std::string src;
    Cl() {
        CK(clGetPlatformIDs(1, &plat, nullptr));
        CK(clGetDeviceIDs(plat, CL_DEVICE_TYPE_ALL, 1, &dev, nullptr));
        cl_int e;
        ctx = clCreateContext(nullptr, 1, &dev, nullptr, nullptr, &e);
        CK(e);
        q = clCreateCommandQueue(ctx, dev, 0, &e);
        CK(e);
        const char* dir = std::getenv("LAB_DIR");
        std::string path = std::string(dir ? dir : ".") + "/attention_lab.cl";
        std::ifstream f(path);
        if (!f) throw std::runtime_error("cannot open " + path);
        std::stringstream ss;
        ss << f.rdbuf();
        src = ss.str();
    }
    cl_program build(const std::string& opts) {
        const char* s = src.c_str();
        cl_int e;
        cl_program p = clCreateProgramWithSource(ctx, 1, &s, nullptr, &e);
        CK(e);
        e = clBuildProgram(p, 1, &dev, opts.c_str(), nullptr, nullptr);
        if (e != CL_SUCCESS) {
            size_t n;
            clGetProgramBuildInfo(p, dev, CL_PROGRAM_BUILD_LOG, 0, nullptr, &n);
            std::string log(n, 0);
            clGetProgramBuildInfo(p, dev, CL_PROGRAM_BUILD_LOG, n, &log[0], nullptr);
            std::fprintf(stderr, "build failed (%s):\n%s\n", opts.c_str(), log.c_str());
            std::exit(1);
        }
        return p;
    }
    cl_mem buf(size_t n_floats, const void* host = nullptr) {
        cl_int e;
        cl_mem m = clCreateBuffer(ctx, CL_MEM_READ_WRITE | (host ? CL_MEM_COPY_HOST_PTR : 0),
                                  std::max<size_t>(n_floats, 1) * 4, const_cast<void*>(host), &e);
        CK(e);
        return m;
    }
    void read(cl_mem m, size_t n, void* out) {
        CK(clEnqueueReadBuffer(q, m, CL_TRUE, 0, n * 4, out, 0, nullptr, nullptr));
    }
};

struct Problem {
    int T, H, D;
    std::vector<int> cu;
    std::vector<float> qkv;  // (T, 3*H*D)
    std::vector<float> dout; // (T, H*D)
    float scale;
    int max_len() const {
        int m = 0;
        for (size_t s = 0; s + 1 < cu.size(); ++s) m = std::max(m, cu[s + 1] - cu[s]);
        return m;
    }
    double sum_len2() const {
        double a = 0;
        for (size_t s = 0; s + 1 < cu.size(); ++s) a += double(cu[s + 1] - cu[s]) * (cu[s + 1] - cu[s]);
        return a;
    }
};

static Problem make_problem(std::vector<int> lens, int H, int D, unsigned seed) {
    Problem p;
    p.H = H;
    p.D = D;
    p.cu = {0};
    for (int l : lens) p.cu.push_back(p.cu.back() + l);
    p.T = p.cu.back();
    p.scale = 1.0f / std::sqrt(float(D));
    std::mt19937 g(seed);
    std::normal_distribution<float> n(0.f, 1.f);
    p.qkv.resize(size_t(p.T) * 3 * H * D);
    for (auto& x : p.qkv) x = n(g);
    p.dout.resize(size_t(p.T) * H * D);
    for (auto& x : p.dout) x = n(g);
    return p;
}

// ---- double reference ----
struct Ref {
    std::vector<double> o, lse, dq, dk, dv;
};
static Ref reference(const Problem& p, bool bwd) {
    const int H = p.H, D = p.D, W = 3 * H * D, HD = H * D;
    Ref r;
    r.o.assign(size_t(p.T) * HD, 0);
    r.lse.assign(size_t(p.T) * H, 0);
    if (bwd) {
        r.dq.assign(size_t(p.T) * HD, 0);
        r.dk.assign(size_t(p.T) * HD, 0);
        r.dv.assign(size_t(p.T) * HD, 0);
    }
    auto Q = [&](int t, int h, int d) { return double(p.qkv[size_t(t) * W + h * D + d]); };
    auto K = [&](int t, int h, int d) { return double(p.qkv[size_t(t) * W + HD + h * D + d]); };
    auto V = [&](int t, int h, int d) { return double(p.qkv[size_t(t) * W + 2 * HD + h * D + d]); };
    for (size_t s = 0; s + 1 < p.cu.size(); ++s) {
        const int b = p.cu[s], e = p.cu[s + 1], n = e - b;
        std::vector<double> P(size_t(n) * n);
        for (int h = 0; h < H; ++h) {
            for (int i = 0; i < n; ++i) {
                double mx = -INFINITY;
                for (int j = 0; j < n; ++j) {
                    double a = 0;
                    for (int d = 0; d < D; ++d) a += Q(b + i, h, d) * K(b + j, h, d);
                    P[size_t(i) * n + j] = a * p.scale;
                    mx = std::max(mx, a * p.scale);
                }
                double sum = 0;
                for (int j = 0; j < n; ++j) sum += std::exp(P[size_t(i) * n + j] - mx);
                const double L = mx + std::log(sum);
                r.lse[size_t(b + i) * H + h] = L;
                for (int j = 0; j < n; ++j) P[size_t(i) * n + j] = std::exp(P[size_t(i) * n + j] - L);
                for (int d = 0; d < D; ++d) {
                    double a = 0;
                    for (int j = 0; j < n; ++j) a += P[size_t(i) * n + j] * V(b + j, h, d);
                    r.o[size_t(b + i) * HD + h * D + d] = a;
                }
            }
            if (!bwd) continue;
            auto dO = [&](int t, int d) { return double(p.dout[size_t(t) * HD + h * D + d]); };
            for (int i = 0; i < n; ++i) {
                double Di = 0;
                for (int d = 0; d < D; ++d) Di += dO(b + i, d) * r.o[size_t(b + i) * HD + h * D + d];
                for (int j = 0; j < n; ++j) {
                    const double pij = P[size_t(i) * n + j];
                    double dp = 0;
                    for (int d = 0; d < D; ++d) dp += dO(b + i, d) * V(b + j, h, d);
                    const double ds = pij * (dp - Di) * p.scale;
                    for (int d = 0; d < D; ++d) {
                        r.dv[size_t(b + j) * HD + h * D + d] += pij * dO(b + i, d);
                        r.dq[size_t(b + i) * HD + h * D + d] += ds * K(b + j, h, d);
                        r.dk[size_t(b + j) * HD + h * D + d] += ds * Q(b + i, h, d);
                    }
                }
            }
        }
    }
    return r;
}

// ---- OpenBLAS baseline (straightforward: per segment and head, query chunks of QC rows) ----
template <class F>
static void par_rows(int n, F f) {
    const int nt = 2;
    std::vector<std::thread> th;
    for (int t = 0; t < nt; ++t)
        th.emplace_back([&, t] {
            for (int i = t * n / nt; i < (t + 1) * n / nt; ++i) f(i);
        });
    for (auto& x : th) x.join();
}

static const int QC = 512;
static void blas_fwd(const Problem& p, std::vector<float>& o, std::vector<float>& lse,
                     std::vector<float>& S) {
    const int H = p.H, D = p.D, W = 3 * H * D, HD = H * D;
    o.assign(size_t(p.T) * HD, 0);
    lse.assign(size_t(p.T) * H, 0);
    for (size_t s = 0; s + 1 < p.cu.size(); ++s) {
        const int b = p.cu[s], n = p.cu[s + 1] - b;
        if (S.size() < size_t(QC) * n) S.resize(size_t(QC) * n);
        for (int h = 0; h < H; ++h)
            for (int i0 = 0; i0 < n; i0 += QC) {
                const int m = std::min(QC, n - i0);
                const float* q = &p.qkv[size_t(b + i0) * W + h * D];
                const float* k = &p.qkv[size_t(b) * W + HD + h * D];
                const float* v = &p.qkv[size_t(b) * W + 2 * HD + h * D];
                cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasTrans, m, n, D, p.scale, q, W, k, W,
                            0.f, S.data(), n);
                par_rows(m, [&](int i) {
                    float* r = &S[size_t(i) * n];
                    float mx = -INFINITY;
                    for (int j = 0; j < n; ++j) mx = std::max(mx, r[j]);
                    float sum = 0;
                    for (int j = 0; j < n; ++j) sum += (r[j] = std::exp(r[j] - mx));
                    const float inv = 1.f / sum;
                    for (int j = 0; j < n; ++j) r[j] *= inv;
                    lse[size_t(b + i0 + i) * H + h] = mx + std::log(sum);
                });
                cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasNoTrans, m, D, n, 1.f, S.data(), n, v, W,
                            0.f, &o[size_t(b + i0) * HD + h * D], HD);
            }
    }
}

static void blas_bwd(const Problem& p, const std::vector<float>& o, const std::vector<float>& lse,
                     std::vector<float>& dq, std::vector<float>& dk, std::vector<float>& dv,
                     std::vector<float>& S, std::vector<float>& dP) {
    const int H = p.H, D = p.D, W = 3 * H * D, HD = H * D;
    dq.assign(size_t(p.T) * HD, 0);
    dk.assign(size_t(p.T) * HD, 0);
    dv.assign(size_t(p.T) * HD, 0);
    std::vector<float> Dd(size_t(p.T) * H);
    for (int t = 0; t < p.T; ++t)
        for (int h = 0; h < H; ++h) {
            float a = 0;
            for (int d = 0; d < D; ++d) a += p.dout[size_t(t) * HD + h * D + d] * o[size_t(t) * HD + h * D + d];
            Dd[size_t(t) * H + h] = a;
        }
    for (size_t s = 0; s + 1 < p.cu.size(); ++s) {
        const int b = p.cu[s], n = p.cu[s + 1] - b;
        if (S.size() < size_t(QC) * n) S.resize(size_t(QC) * n);
        if (dP.size() < size_t(QC) * n) dP.resize(size_t(QC) * n);
        for (int h = 0; h < H; ++h)
            for (int i0 = 0; i0 < n; i0 += QC) {
                const int m = std::min(QC, n - i0);
                const float* q = &p.qkv[size_t(b + i0) * W + h * D];
                const float* k = &p.qkv[size_t(b) * W + HD + h * D];
                const float* v = &p.qkv[size_t(b) * W + 2 * HD + h * D];
                const float* go = &p.dout[size_t(b + i0) * HD + h * D];
                cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasTrans, m, n, D, p.scale, q, W, k, W,
                            0.f, S.data(), n);
                cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasTrans, m, n, D, 1.f, go, HD, v, W, 0.f,
                            dP.data(), n);
                par_rows(m, [&](int i) {
                    float* r = &S[size_t(i) * n];
                    float* g = &dP[size_t(i) * n];
                    const float L = lse[size_t(b + i0 + i) * H + h], Di = Dd[size_t(b + i0 + i) * H + h];
                    for (int j = 0; j < n; ++j) {
                        r[j] = std::exp(r[j] - L);
                        g[j] = r[j] * (g[j] - Di) * p.scale;
                    }
                });
                // dV += P^T dO ; dK += dS^T Q ; dQ = dS K
                cblas_sgemm(CblasRowMajor, CblasTrans, CblasNoTrans, n, D, m, 1.f, S.data(), n, go, HD,
                            1.f, &dv[size_t(b) * HD + h * D], HD);
                cblas_sgemm(CblasRowMajor, CblasTrans, CblasNoTrans, n, D, m, 1.f, dP.data(), n, q, W,
                            1.f, &dk[size_t(b) * HD + h * D], HD);
                cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasNoTrans, m, D, n, 1.f, dP.data(), n, k, W,
                            0.f, &dq[size_t(b + i0) * HD + h * D], HD);
            }
    }
}

// ---- device runner ----
struct Variant {
    std::string name;  // vec16, vec8, wi
    std::string extra;
    int vw = 16, kb = 16, ks = 4, ds = 4, wg = 64, tk = 32, nqb = 4, kc = 64, nkb = 2;
    bool wi = false, rp = false, cp = false;
};

static Variant parse_variant(const std::string& s) {
    Variant v;
    v.name = s;
    // forms: vec<VW>[_kb<KB>][_ks<KS>][_ds<DS>] or wi[_wg<WG>][_tk<TK>]
    std::stringstream ss(s);
    std::string tok;
    bool first = true;
    while (std::getline(ss, tok, '_')) {
        if (first) {
            if (tok.rfind("vec", 0) == 0) v.vw = std::atoi(tok.c_str() + 3);
            else if (tok == "wi") v.wi = true;
            else throw std::runtime_error("bad variant " + s);
            first = false;
        } else if (tok.rfind("kb", 0) == 0) v.kb = std::atoi(tok.c_str() + 2);
        else if (tok.rfind("ks", 0) == 0) v.ks = std::atoi(tok.c_str() + 2);
        else if (tok.rfind("ds", 0) == 0) v.ds = std::atoi(tok.c_str() + 2);
        else if (tok.rfind("wg", 0) == 0) v.wg = std::atoi(tok.c_str() + 2);
        else if (tok.rfind("tk", 0) == 0) v.tk = std::atoi(tok.c_str() + 2);
        else if (tok.rfind("nqb", 0) == 0) v.nqb = std::atoi(tok.c_str() + 3);
        else if (tok.rfind("nkb", 0) == 0) v.nkb = std::atoi(tok.c_str() + 3);
        else if (tok.rfind("kc", 0) == 0) v.kc = std::atoi(tok.c_str() + 2);
        else if (tok == "rp") v.rp = true;
        else if (tok == "cp") v.cp = true;
        else if (tok == "fexp") v.extra += " -DEXP2=exp2_fast";
        else if (tok == "skipsm") v.extra += " -DSKIPSM";
        else if (tok == "skipacc") v.extra += " -DSKIPACC";
        else if (tok == "fold") v.extra += " -DFOLD";
        else if (tok == "fexp2") v.extra += " -DEXP2=exp2_fast2";
        else if (tok == "nexp") v.extra += " -DEXP2=native_exp2";
        else if (tok == "fm") v.extra += " -cl-fast-relaxed-math";
        else if (tok == "mad") v.extra += " -cl-mad-enable";
    }
    return v;
}

struct Runner {
    Cl& cl;
    Variant var;
    const Problem& p;
    cl_program prog;
    cl_kernel kf, kdot, kdq, kdkv, krp;
    cl_mem qkv, dout, cu, o, lse, dd, dqkv, scratch;
    int pad = 0;
    Runner(Cl& c, Variant v, const Problem& pr) : cl(c), var(v), p(pr) {
        std::string opts = "-cl-std=CL1.2 -DHEAD_DIM=" + std::to_string(p.D) +
                           " -DVW=" + std::to_string(var.vw) + " -DKB=" + std::to_string(var.kb) +
                           " -DKS=" + std::to_string(var.ks) + " -DDS=" + std::to_string(var.ds) +
                           " -DWG=" + std::to_string(var.wg) + " -DTK=" + std::to_string(var.tk) + " -DNQB=" + std::to_string(var.nqb) +
                           " -DNKB=" + std::to_string(var.nkb) + " -DKC=" + std::to_string(var.kc) + var.extra;
        prog = cl.build(opts);
        cl_int e;
        kf = clCreateKernel(prog, var.wi ? "attn_fwd_wi" : var.cp ? "attn_fwd_vecp" : "attn_fwd_vec", &e);
        CK(e);
        krp = clCreateKernel(prog, "attn_repack_kv", &e);
        CK(e);
        kdot = clCreateKernel(prog, "attn_bwd_dot", &e);
        CK(e);
        kdq = clCreateKernel(prog, var.wi ? "attn_bwd_dq_wi" : var.cp ? "attn_bwd_dq_vecp" : "attn_bwd_dq_vec", &e);
        CK(e);
        kdkv = clCreateKernel(prog, var.wi ? "attn_bwd_dkv_wi" : var.cp ? "attn_bwd_dkv_vecp" : "attn_bwd_dkv_vec", &e);
        CK(e);
        const int HD = p.H * p.D;
        pad = std::getenv("LAB_PAD") ? std::atoi(std::getenv("LAB_PAD")) : 0;
        {
            const size_t W0 = 3 * HD, W1 = W0 + pad;
            std::vector<float> tmp(size_t(p.T) * W1, 0.f);
            for (int t = 0; t < p.T; ++t)
                std::copy(&p.qkv[t * W0], &p.qkv[t * W0] + W0, &tmp[t * W1]);
            qkv = cl.buf(tmp.size(), tmp.data());
        }
        dout = cl.buf(p.dout.size(), p.dout.data());
        cu = cl.buf(p.cu.size(), p.cu.data());
        o = cl.buf(size_t(p.T) * HD);
        lse = cl.buf(size_t(p.T) * p.H);
        dd = cl.buf(size_t(p.T) * p.H);
        dqkv = cl.buf(size_t(p.T) * (3 * HD + pad));
        scratch = cl.buf(size_t(p.T) * 2 * HD);
    }
    template <class T>
    void arg(cl_kernel k, int i, T v) { CK(clSetKernelArg(k, i, sizeof(T), &v)); }
    void grid(size_t g[3], size_t l[3], int per) {
        const int mx = p.max_len();
        if (var.wi) {
            g[0] = size_t((mx + var.wg - 1) / var.wg) * var.wg;
            l[0] = var.wg;
        } else {
            g[0] = size_t((mx + per - 1) / per);
            l[0] = 1;
        }
        g[1] = p.cu.size() - 1;
        g[2] = p.H;
        l[1] = l[2] = 1;
    }
    void fwd() {
        const int HD = p.H * p.D, W = 3 * HD + pad, S = int(p.cu.size()) - 1;
        (void)S;
        int a = 0;
        arg(kf, a++, qkv); arg(kf, a++, 0); arg(kf, a++, W);
        if (var.wi) {
            arg(kf, a++, qkv); arg(kf, a++, HD); arg(kf, a++, W);
            arg(kf, a++, qkv); arg(kf, a++, 2 * HD); arg(kf, a++, W);
        } else if (var.rp) {
            int b = 0;
            arg(krp, b++, qkv); arg(krp, b++, HD); arg(krp, b++, W);
            arg(krp, b++, qkv); arg(krp, b++, 2 * HD); arg(krp, b++, W);
            arg(krp, b++, p.T); arg(krp, b++, p.H); arg(krp, b++, scratch);
            size_t g2[2] = {size_t(p.T), size_t(p.H)};
            CK(clEnqueueNDRangeKernel(cl.q, krp, 2, nullptr, g2, nullptr, 0, nullptr, nullptr));
            arg(kf, a++, scratch); arg(kf, a++, 0); arg(kf, a++, p.D); arg(kf, a++, p.T * p.D);
            arg(kf, a++, scratch); arg(kf, a++, HD * p.T); arg(kf, a++, p.D); arg(kf, a++, p.T * p.D);
        } else {
            arg(kf, a++, qkv); arg(kf, a++, HD); arg(kf, a++, W); arg(kf, a++, p.D);
            arg(kf, a++, qkv); arg(kf, a++, 2 * HD); arg(kf, a++, W); arg(kf, a++, p.D);
        }
        arg(kf, a++, cu); arg(kf, a++, o); arg(kf, a++, 0); arg(kf, a++, HD);
        arg(kf, a++, lse); arg(kf, a++, p.H); arg(kf, a++, p.scale);
        size_t g[3], l[3];
        grid(g, l, var.vw * var.nqb);
        CK(clEnqueueNDRangeKernel(cl.q, kf, 3, nullptr, g, l, 0, nullptr, nullptr));
        CK(clFinish(cl.q));
    }
    void bwd() {
        const int HD = p.H * p.D, W = 3 * HD + pad;
        int a = 0;
        arg(kdot, a++, dout); arg(kdot, a++, 0); arg(kdot, a++, HD);
        arg(kdot, a++, o); arg(kdot, a++, 0); arg(kdot, a++, HD);
        arg(kdot, a++, p.T); arg(kdot, a++, p.H); arg(kdot, a++, dd);
        size_t g2[2] = {size_t(p.T), size_t(p.H)};
        CK(clEnqueueNDRangeKernel(cl.q, kdot, 2, nullptr, g2, nullptr, 0, nullptr, nullptr));
        for (cl_kernel k : {kdq, kdkv}) {
            a = 0;
            arg(k, a++, qkv); arg(k, a++, 0); arg(k, a++, W);
            arg(k, a++, qkv); arg(k, a++, HD); arg(k, a++, W);
            arg(k, a++, qkv); arg(k, a++, 2 * HD); arg(k, a++, W);
            arg(k, a++, dout); arg(k, a++, 0); arg(k, a++, HD);
            arg(k, a++, lse); arg(k, a++, dd); arg(k, a++, cu);
            if (k == kdq) {
                arg(k, a++, dqkv); arg(k, a++, 0); arg(k, a++, W);
            } else {
                arg(k, a++, dqkv); arg(k, a++, HD); arg(k, a++, W);
                arg(k, a++, dqkv); arg(k, a++, 2 * HD); arg(k, a++, W);
            }
            arg(k, a++, p.H); arg(k, a++, p.scale);
            size_t g[3], l[3];
            grid(g, l, var.vw * (k == kdq ? var.nqb : var.nkb));
            CK(clEnqueueNDRangeKernel(cl.q, k, 3, nullptr, g, l, 0, nullptr, nullptr));
        }
        CK(clFinish(cl.q));
    }
};

static double max_err(const std::vector<float>& a, const std::vector<double>& r, double atol,
                      double rtol, size_t stride = 0, size_t off = 0, size_t w = 0) {
    double worst = 0;  // max |a-r| / (atol + rtol |r|); NaN -> inf
    const size_t n = stride ? r.size() / w : r.size();
    for (size_t i = 0; i < n; ++i)
        for (size_t c = 0; c < (stride ? w : 1); ++c) {
            const size_t ia = stride ? i * stride + off + c : i, ir = stride ? i * w + c : i;
            const double e = std::fabs(double(a[ia]) - r[ir]) / (atol + rtol * std::fabs(r[ir]));
            if (!(e <= worst)) worst = std::isnan(e) ? INFINITY : e;
        }
    return worst;
}

static int check(Cl& cl, const std::vector<std::string>& variants) {
    struct Cfg { std::vector<int> lens; int H, D; };
    std::vector<Cfg> cfgs = {
        {{1}, 2, 16}, {{7}, 3, 64}, {{93, 1, 40}, 2, 16}, {{513, 1, 7, 93}, 2, 64},
        {{300, 17, 1, 200}, 3, 16}, {{33, 64, 15}, 1, 64},
    };
    int fails = 0;
    for (const auto& c : cfgs) {
        Problem p = make_problem(c.lens, c.H, c.D, 1234);
        Ref r = reference(p, true);
        for (const auto& vn : variants) {
            Runner run(cl, parse_variant(vn), p);
            run.fwd();
            run.bwd();
            const int HD = p.H * p.D;
            std::vector<float> o(size_t(p.T) * HD), lse(size_t(p.T) * p.H), g(size_t(p.T) * 3 * HD);
            cl.read(run.o, o.size(), o.data());
            cl.read(run.lse, lse.size(), lse.data());
            cl.read(run.dqkv, g.size(), g.data());
            const double eo = max_err(o, r.o, 1e-5, 1e-4), el = max_err(lse, r.lse, 1e-5, 1e-5);
            const double eq = max_err(g, r.dq, 1e-4, 1e-3, 3 * HD, 0, HD);
            const double ek = max_err(g, r.dk, 1e-4, 1e-3, 3 * HD, HD, HD);
            const double ev = max_err(g, r.dv, 1e-4, 1e-3, 3 * HD, 2 * HD, HD);
            const bool ok = eo <= 1 && el <= 1 && eq <= 1 && ek <= 1 && ev <= 1;
            fails += !ok;
            std::printf("%-18s T=%-5d S=%zu H=%d D=%-3d  o %.3f lse %.3f dq %.3f dk %.3f dv %.3f  %s\n",
                        vn.c_str(), p.T, p.cu.size() - 1, p.H, p.D, eo, el, eq, ek, ev,
                        ok ? "ok" : "FAIL");
        }
    }
    return fails ? 1 : 0;
}

static Problem bench_problem(const std::string& c) {
    if (c == "global") return make_problem({5000}, 8, 64, 7);
    if (c == "global1") return make_problem({5000}, 1, 64, 7);
    if (c == "global2") return make_problem({5000}, 2, 64, 7);
    if (c == "global2k") return make_problem({2000}, 8, 64, 7);
    if (c == "part") return make_problem(std::vector<int>(10, 500), 8, 64, 7);
    if (c == "ptv3h2") return make_problem(std::vector<int>(5, 1024), 2, 16, 7);
    if (c == "ptv3h32") return make_problem(std::vector<int>(5, 1024), 32, 16, 7);
    throw std::runtime_error("unknown case " + c);
}

int main(int argc, char** argv) {
    Cl cl;
    {
        char name[256];
        clGetDeviceInfo(cl.dev, CL_DEVICE_NAME, sizeof name, name, nullptr);
        std::fprintf(stderr, "device: %s\n", name);
    }
    std::string mode = argc > 1 ? argv[1] : "check";
    if (mode == "check") {
        std::vector<std::string> v;
        for (int i = 2; i < argc; ++i) v.push_back(argv[i]);
        if (v.empty()) v = {"vec16", "vec8", "wi"};
        return check(cl, v);
    }
    if (mode == "bench" && argc >= 5) {
        Problem p = bench_problem(argv[2]);
        const bool bwd = std::string(argv[3]) == "bwd";
        const std::string vn = argv[4];
        const int reps = argc > 5 ? std::atoi(argv[5]) : 3;
        const double flop = (bwd ? 10.0 : 4.0) * p.sum_len2() * p.D * p.H;
        double best = 1e30;
        if (vn == "blas") {
            std::vector<float> o, lse, dq, dk, dv, S, dP;
            blas_fwd(p, o, lse, S);
            for (int r = 0; r < reps; ++r) {
                double t0 = now_ms();
                if (bwd) blas_bwd(p, o, lse, dq, dk, dv, S, dP);
                else blas_fwd(p, o, lse, S);
                best = std::min(best, now_ms() - t0);
            }
        } else {
            Runner run(cl, parse_variant(vn), p);
            double t0 = now_ms();
            run.fwd();
            if (bwd) run.bwd();
            const double first = now_ms() - t0;
            for (int r = 0; r < reps; ++r) {
                t0 = now_ms();
                if (bwd) run.bwd();
                else run.fwd();
                best = std::min(best, now_ms() - t0);
            }
            std::fprintf(stderr, "first call %.1f ms\n", first);
        }
        std::printf("{\"case\":\"%s\",\"pass\":\"%s\",\"variant\":\"%s\",\"ms\":%.2f,\"gflops\":%.1f}\n",
                    argv[2], bwd ? "bwd" : "fwd", vn.c_str(), best, flop / best * 1e-6);
        return 0;
    }
    if (mode == "cmp" && argc >= 5) {
        // cmp <case> <fwd|bwd> <reps> v1 v2 ...: interleaved runs, min time per variant
        Problem p = bench_problem(argv[2]);
        const bool bwd = std::string(argv[3]) == "bwd";
        const int reps = std::atoi(argv[4]);
        const double flop = (bwd ? 10.0 : 4.0) * p.sum_len2() * p.D * p.H;
        std::vector<std::string> names;
        std::vector<Runner*> runs;
        for (int i = 5; i < argc; ++i) {
            names.push_back(argv[i]);
            runs.push_back(names.back() == "blas" ? nullptr : new Runner(cl, parse_variant(argv[i]), p));
        }
        std::vector<double> best(names.size(), 1e30), bcpu(names.size(), 1e30);
        std::vector<float> o, lse, dq, dk, dv, S, dP;
        blas_fwd(p, o, lse, S);
        for (auto* r : runs) if (r) r->fwd();
        for (int rep = 0; rep < reps; ++rep)
            for (size_t i = 0; i < names.size(); ++i) {
                const double t0 = now_ms(), c0 = cpu_ms();
                if (!runs[i]) {
                    if (bwd) blas_bwd(p, o, lse, dq, dk, dv, S, dP);
                    else blas_fwd(p, o, lse, S);
                } else if (bwd) runs[i]->bwd();
                else runs[i]->fwd();
                best[i] = std::min(best[i], now_ms() - t0);
                bcpu[i] = std::min(bcpu[i], cpu_ms() - c0);
            }
        for (size_t i = 0; i < names.size(); ++i)
            std::printf("%-8s %-4s %-28s %9.2f ms %7.1f GFLOP/s  cpu %9.2f ms %6.1f GFLOP/cpu-s\n",
                        argv[2], argv[3], names[i].c_str(), best[i], flop / best[i] * 1e-6, bcpu[i],
                        flop / bcpu[i] * 1e-6);
        return 0;
    }
    std::fprintf(stderr, "usage: attn_lab check [variants] | bench <case> <fwd|bwd> <variant> [reps]\n");
    return 2;
}
