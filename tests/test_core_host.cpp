// Host layer: device choice, tensors and views, strided copies, the buffer pool, the program
// cache (atomic entries, corrupt entries fall back to a rebuild), and error reporting.
#include <doctest/doctest.h>

#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <map>
#include <numeric>
#include <regex>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "host/cl_sources.hpp"
#include "host/ops/elementwise.hpp"
#include "host/program_cache.hpp"
#include "host/tensor.hpp"
#include "tests/ref_support.hpp"
#include "tests/temp_dir.hpp"

using namespace rpf;

TEST_CASE("sha256 matches FIPS 180-4 test vectors") {
    CHECK(sha256_hex("") == "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
    CHECK(sha256_hex("abc") == "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
    CHECK(sha256_hex("abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq") ==
          "248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1");
}

TEST_CASE("device discovery and choice") {
    auto devs = list_devices();
    REQUIRE(!devs.empty());
    for (const auto& d : devs) {
        CHECK(!d.name.empty());
        CHECK(d.global_mem_bytes > 0);
        CHECK(d.compute_units > 0);
    }
    CHECK_THROWS_WITH_AS(Device(static_cast<int>(devs.size()) + 3),
                         doctest::Contains("unknown OpenCL device index"), Error);
    setenv("RPF_DEVICE", "999", 1);
    CHECK_THROWS_WITH_AS(default_device_index(), doctest::Contains("RPF_DEVICE=999"), Error);
    unsetenv("RPF_DEVICE");
}

TEST_CASE("tensor round trip, views and strided copies") {
    Device& dev = test::device();
    std::vector<float> h(2 * 3 * 5);
    std::iota(h.begin(), h.end(), 0.0f);
    Tensor t = Tensor::from_host(dev, {2, 3, 5}, h);
    CHECK(t.to_host() == h);
    CHECK(t.is_contiguous());

    Tensor tr = t.transpose(1, 2);  // (2, 5, 3)
    CHECK_FALSE(tr.is_contiguous());
    auto got = tr.to_host();
    for (int b = 0; b < 2; ++b)
        for (int i = 0; i < 5; ++i)
            for (int j = 0; j < 3; ++j) CHECK(got[(b * 5 + i) * 3 + j] == h[(b * 3 + j) * 5 + i]);

    Tensor nr = t.narrow(2, 1, 3).select(0, 1);  // (3, 3): rows of object 1, columns 1..3
    auto g2 = nr.to_host();
    for (int j = 0; j < 3; ++j)
        for (int k = 0; k < 3; ++k) CHECK(g2[j * 3 + k] == h[(1 * 3 + j) * 5 + 1 + k]);

    Tensor v = t.view({6, -1});
    CHECK(v.shape() == Shape{6, 5});
    CHECK_THROWS_WITH_AS(t.view({7, -1}), doctest::Contains("cannot view"), Error);
    CHECK_THROWS_WITH_AS(tr.view({30}), doctest::Contains("not contiguous"), Error);
    CHECK_THROWS_AS(t.narrow(1, 2, 2), Error);

    std::vector<int64_t> hi = {1, -2, 1ll << 40, 7};
    Tensor ti = Tensor::from_host_i64(dev, {2, 2}, hi);
    CHECK(ti.transpose(0, 1).to_host_i64() == std::vector<int64_t>{1, 1ll << 40, -2, 7});
    CHECK_THROWS_WITH_AS(ti.to_host(), doctest::Contains("asked for f32"), Error);

    Tensor z = Tensor::zeros(dev, {0, 4});
    CHECK(z.numel() == 0);
    CHECK(z.to_host().empty());
    CHECK_THROWS_WITH_AS(z.buffer(), doctest::Contains("empty tensor"), Error);
}

TEST_CASE("buffer pool reuses freed buffers without new allocations") {
    Device& dev = test::device();
    auto step = [&] {
        Tensor a = Tensor::empty(dev, {1000, 64});
        Tensor b = Tensor::empty(dev, {333});
        Tensor c = Tensor::empty(dev, {5000, 3});
        (void)a, (void)b, (void)c;
    };
    step();
    auto before = dev.pool().stats();
    for (int i = 0; i < 5; ++i) step();
    auto after = dev.pool().stats();
    CHECK(after.creates == before.creates);
    CHECK(after.reuses >= before.reuses + 15);
    CHECK(BufferPool::bucket_bytes(1000) >= 1000);
    CHECK(BufferPool::bucket_bytes(1000) <= 1250);
    CHECK(BufferPool::bucket_bytes(1 << 20) == (1 << 20));
}

TEST_CASE("allocation beyond the device limit is a clear OutOfMemory") {
    Device& dev = test::device();
    int64_t too_many = static_cast<int64_t>(dev.info().max_alloc_bytes / 4) + (1 << 20);
    if (too_many < (int64_t(1) << 31)) {
        CHECK_THROWS_AS(Tensor::empty(dev, {too_many}), OutOfMemory);
    } else {
        CHECK_THROWS_WITH_AS(Tensor::empty(dev, {too_many}), doctest::Contains("2^31"), Error);
    }
}

TEST_CASE("program cache: atomic store, load, corrupt entry falls back") {
    test::TempDir tmp("rpf-cache-test");
    ProgramCache cache(tmp.path);
    std::string key = ProgramCache::key("src", "-DX=1", "dev", "drv", "plat");
    CHECK(key != ProgramCache::key("src", "-DX=2", "dev", "drv", "plat"));
    CHECK(key != ProgramCache::key("src", "-DX=1", "dev", "drv2", "plat"));
    CHECK_FALSE(cache.load(key).has_value());
    std::vector<unsigned char> bin = {1, 2, 3, 4, 5, 6, 7};
    REQUIRE(cache.store(key, bin));
    auto got = cache.load(key);
    REQUIRE(got.has_value());
    CHECK(*got == bin);
    {  // corrupt one byte of the payload: the digest no longer matches
        std::fstream f(cache.path_for(key), std::ios::in | std::ios::out | std::ios::binary);
        f.seekp(17);
        f.put(99);
    }
    CHECK_FALSE(cache.load(key).has_value());
    {  // truncate
        std::ofstream f(cache.path_for(key), std::ios::binary | std::ios::trunc);
        f << "RPFCL";
    }
    CHECK_FALSE(cache.load(key).has_value());
}

TEST_CASE("kernel programs are cached on disk and rebuilt when the entry is broken") {
    test::TempDir tmp("rpf-cache-dev");
    setenv("RPF_CL_CACHE_DIR", tmp.path.c_str(), 1);
    {
        Device d1;
        d1.kernel("tensor", "strided_copy_u32", "-DRPF_TEST_CACHE=1");
        CHECK(d1.programs_compiled() == 1);
    }
    {
        Device d2;
        d2.kernel("tensor", "strided_copy_u32", "-DRPF_TEST_CACHE=1");
        CHECK(d2.programs_loaded_from_cache() == 1);
        CHECK(d2.programs_compiled() == 0);
    }
    // Break every entry: the next device must rebuild from source and still work.
    int broken = 0;
    for (const auto& e : std::filesystem::directory_iterator(tmp.path))
        if (e.path().extension() == ".bin") {
            std::ofstream(e.path(), std::ios::binary | std::ios::trunc) << "RPFCLBN1garbage";
            ++broken;
        }
    REQUIRE(broken >= 1);
    {
        Device d3;
        d3.kernel("tensor", "strided_copy_u32", "-DRPF_TEST_CACHE=1");
        CHECK(d3.programs_compiled() == 1);
    }
    unsetenv("RPF_CL_CACHE_DIR");
}

// y += 0.5 x on n elements through axpy_ (a 1-D launch without a local size), checked on the
// host: padding the global size to the local size must not touch elements past n.
static void axpy_checked(Device& dev, int64_t n) {
    auto hx = test::randn(n, 3), hy = test::randn(n + 9, 4);
    Tensor x = Tensor::from_host(dev, {n}, hx), yfull = Tensor::from_host(dev, {n + 9}, hy);
    Tensor y = yfull.narrow(0, 0, n);
    ops::axpy_(y, 0.5f, x);
    auto got = yfull.to_host();
    for (int64_t i = 0; i < n + 9; ++i)
        REQUIRE(got[i] == (i < n ? hy[i] + 0.5f * hx[i] : hy[i]));
}

TEST_CASE("launches without a local size: one variant per kernel over 1-D sizes, counted across "
          "processes by the launch manifest") {
    test::TempDir tmp("rpf-cache-launch");
    setenv("RPF_CL_CACHE_DIR", tmp.path.c_str(), 1);
    {
        Device d1;
        // Small sizes (fewer work-items than 4 groups of 256 per compute unit) get smaller
        // groups; padding to them must not touch elements past n.
        for (int64_t n : {1, 5, 8, 9, 100, 999}) axpy_checked(d1, n);
        CHECK(d1.launch_variants() >= 1);
        CHECK(d1.new_launch_variants() == d1.launch_variants());  // an empty cache: all new
    }
    // From 1024 work-items (8 elements each) per compute unit on, every size of one grid class
    // (any dimension >= 65535 work-items or not: PoCL compiles each) shares one local size.
    Device d2;
    const int64_t base = 1024 * 8 * std::max<int64_t>(1, d2.info().compute_units);
    const std::vector<int64_t> sizes = {base, base + 1, base + 7, base + 13, base + 1001,
                                        base + 4097, base + 33333};
    std::set<bool> classes;
    for (int64_t n : sizes) classes.insert(vec8_items(n) >= 65535);
    const int before = d2.launch_variants();
    for (int64_t n : sizes) axpy_checked(d2, n);
    if (d2.is_cpu()) CHECK(d2.launch_variants() - before == static_cast<int>(classes.size()));
    {
        Device d3;  // another device (context) on the same cache: nothing new
        for (int64_t n : sizes) axpy_checked(d3, n);
        CHECK(d3.launch_variants() >= 1);
        CHECK(d3.new_launch_variants() == 0);
    }
    unsetenv("RPF_CL_CACHE_DIR");
}

TEST_CASE("a kernel that fails to build raises ClBuildError with the log") {
    Device& dev = test::device();
    CHECK_THROWS_WITH_AS(
        dev.kernel("tensor", "strided_copy_u32", "-DRPF_FORCE_ERROR -Dint=garbage_type"),
        doctest::Contains("failed to build"), ClBuildError);
    CHECK_THROWS_WITH_AS(dev.kernel("no_such_family", "k"), doctest::Contains("no_such_family"),
                         Error);
    CHECK_THROWS_AS(dev.kernel("tensor", "no_such_kernel"), ClError);
}

TEST_CASE("embedded sources are present and RPF_CL_SOURCE_DIR overrides them") {
    CHECK(cl_source("common.clh").find("rpf_gelu_erf") != std::string::npos);
    setenv("RPF_CL_SOURCE_DIR", "/nonexistent-rpf-dir", 1);
    CHECK_THROWS_WITH_AS(cl_source("tensor.cl"),
                         doctest::Contains("/nonexistent-rpf-dir/tensor.cl"), Error);
    unsetenv("RPF_CL_SOURCE_DIR");
}

TEST_CASE("copy into a strided destination view (column blocks)") {
    Device& dev = test::device();
    auto hs = test::randn(7 * 3, 11);
    Tensor src = Tensor::from_host(dev, {7, 3}, hs);
    Tensor dst = Tensor::zeros(dev, {7, 10});
    dst.narrow(1, 4, 3).copy_from(src);
    dst.narrow(1, 0, 3).copy_from(src.transpose(0, 1).transpose(0, 1));
    auto got = dst.to_host();
    for (int r = 0; r < 7; ++r)
        for (int c = 0; c < 10; ++c) {
            float want = c >= 4 && c < 7 ? hs[r * 3 + c - 4] : c < 3 ? hs[r * 3 + c] : 0.0f;
            CHECK(got[r * 10 + c] == want);
        }
    CHECK_THROWS_WITH_AS(dst.narrow(1, 0, 2).copy_from(src), doctest::Contains("copy_from: shape"),
                         Error);
    // Wider rows (the kernel moves 8 columns at a time, then the rest), from a row-major source
    // and from a transposed one (column stride != 1).
    auto hw = test::randn(5 * 21, 12);
    Tensor wide = Tensor::from_host(dev, {5, 21}, hw);
    Tensor wt = Tensor::from_host(dev, {21, 5}, hw).transpose(0, 1);  // wt[r][c] = hw[c * 5 + r]
    Tensor out = Tensor::zeros(dev, {5, 50});
    out.narrow(1, 1, 21).copy_from(wide);
    out.narrow(1, 27, 21).copy_from(wt);
    auto o = out.to_host();
    for (int r = 0; r < 5; ++r)
        for (int c = 0; c < 50; ++c) {
            float want = c >= 1 && c < 22    ? hw[r * 21 + c - 1]
                         : c >= 27 && c < 48 ? hw[(c - 27) * 5 + r]
                                             : 0.0f;
            CHECK(o[r * 50 + c] == want);
        }
}

TEST_CASE("kernel names: each starts with its family or with the op that launches it") {
    // The naming convention of cl_kernels/: <family>_... or <op>_..., the op being the host
    // wrapper of the family's header that launches it (ops::gemm -> gemm_*, ops::batch_norm_fwd
    // -> batch_norm_*). A kernel added with a generic name ("accumulate") fails here.
    const std::map<std::string, std::vector<std::string>> prefixes = {
        {"attention", {"attention_"}},
        {"elementwise",
         {"binary_", "sum_to_shape", "axpy", "scale_", "activation_", "row_scale_add", "geglu_"}},
        {"embed", {"timestep_embed_", "nerf_embed_"}},
        {"gather_scatter", {"gather_rows", "segment_reduce"}},
        {"loss", {"loss_", "mse_", "bce_"}},
        {"matmul", {"gemm_"}},
        {"norm", {"norm_", "layer_norm_", "adaln_modulate_", "qk_norm_", "batch_norm_"}},
        {"optim", {"adamw_", "sum_of_squares_", "clip_grad_norm_"}},
        {"peak", {"peak_"}},
        {"random", {"philox_"}},
        {"serialize",
         {"grid_", "encode_curve_", "radix_", "inverse_perm", "patch_", "compose_index",
          "neighbour_", "pool_"}},
        {"sparse_conv", {"sparse_conv_"}},
        {"tensor", {"strided_copy", "copy2d_"}},
    };
    const std::regex kernel(
        R"((?:__)?kernel\s+(?:__attribute__\(\([^)]*\)\)\s*)?void\s+(\w+)\s*\()");
    const std::regex macro(R"(^(?:STRIDED_COPY2?|COPY2D)\((\w+),)");
    size_t families = 0;
    for (const auto& e : std::filesystem::directory_iterator(RPF_SOURCE_DIR "/cl_kernels")) {
        if (e.path().extension() != ".cl") continue;
        const std::string family = e.path().stem().string();
        CAPTURE(family);
        auto it = prefixes.find(family);
        REQUIRE_MESSAGE(it != prefixes.end(), "a new kernel family: add its prefixes here");
        ++families;
        std::ifstream in(e.path());
        std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
        std::vector<std::string> names;
        for (std::sregex_iterator m(text.begin(), text.end(), kernel), end; m != end; ++m)
            if ((*m)[1] != "NAME") names.push_back((*m)[1]);
        std::istringstream lines(text);
        for (std::string line; std::getline(lines, line);) {
            std::smatch m;
            if (std::regex_search(line, m, macro)) names.push_back(m[1]);
        }
        CHECK(!names.empty());
        for (const auto& n : names) {
            bool ok = false;
            for (const auto& p : it->second) ok = ok || n.rfind(p, 0) == 0;
            CHECK_MESSAGE(ok, "kernel ", n);
        }
    }
    CHECK(families == prefixes.size());
}
