// librpf through its public headers only (rpf/rpf.h, rpf/rpf.hpp): this suite links the shared
// library and nothing of rpf-cl's internals. Bad input of every kind gives a status and a message
// naming the problem; one pipeline: the C API, the CLI (`rpf assemble` / `rpf register` on the
// same points as PLY files) and a sampler of the caller's own over rpf_encode / rpf_velocity /
// rpf_fit_poses give the same poses.
#define DOCTEST_CONFIG_IMPLEMENT_WITH_MAIN
#include <doctest/doctest.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>
#include <nlohmann/json.hpp>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "rpf/rpf.hpp"

namespace fs = std::filesystem;
using rpf::api::AssembleParams;

namespace {

struct TempDir {
    fs::path path;
    TempDir() {
        char t[] = "/tmp/rpf-capi-XXXXXX";
        REQUIRE(mkdtemp(t) != nullptr);
        path = t;
    }
    ~TempDir() {
        std::error_code ec;
        fs::remove_all(path, ec);
    }
};

// Two halves of a cylinder (radius r, height 2h), split at y = 0, each shifted away and turned
// about y, so there is something to assemble. n points per part, seeded.
struct Parts {
    std::vector<float> points;  // (2n, 3)
    std::vector<int64_t> sizes;
};
Parts split_cylinder(int n, uint64_t seed, double r = 0.6, double h = 0.8) {
    std::mt19937_64 g(seed);
    std::uniform_real_distribution<double> u(0, 1);
    Parts p;
    for (int part = 0; part < 2; ++part) {
        const double turn = part ? 0.7 : -0.3, shift = part ? 1.5 : -0.4;
        for (int i = 0; i < n; ++i) {
            const double a = 2 * M_PI * u(g), y = (part ? 0.0 : -h) + h * u(g);
            const double x = r * std::cos(a), z = r * std::sin(a);
            p.points.push_back(float(std::cos(turn) * x + std::sin(turn) * z + shift));
            p.points.push_back(float(y));
            p.points.push_back(float(-std::sin(turn) * x + std::cos(turn) * z));
        }
        p.sizes.push_back(n);
    }
    return p;
}

void write_ply_points(const fs::path& file, const float* pts, int64_t n) {
    std::ofstream f(file);
    f << "ply\nformat ascii 1.0\nelement vertex " << n
      << "\nproperty float x\nproperty float y\nproperty float z\nend_header\n";
    char buf[128];
    for (int64_t i = 0; i < n; ++i) {
        std::snprintf(buf, sizeof buf, "%.9g %.9g %.9g\n", pts[3 * i], pts[3 * i + 1],
                      pts[3 * i + 2]);
        f << buf;
    }
}

// A safetensors file with one tensor and the given metadata (a model file of the wrong kind).
void write_safetensors(const fs::path& file, const std::string& tensor,
                       const nlohmann::json& meta) {
    nlohmann::json h;
    h["__metadata__"] = meta;
    h[tensor] = {{"dtype", "F32"}, {"shape", {2, 2}}, {"data_offsets", {0, 16}}};
    std::string js = h.dump();
    uint64_t n = js.size();
    std::ofstream f(file, std::ios::binary);
    f.write(reinterpret_cast<const char*>(&n), 8);
    f << js;
    const float zeros[4] = {0, 0, 0, 0};
    f.write(reinterpret_cast<const char*>(zeros), sizeof zeros);
}

rpf::api::Context& ctx() {
    static rpf::api::Context c;
    return c;
}
rpf::api::Model& model() {  // the shipped cylinder model, found by rpf_model_load(NULL)
    static rpf::api::Model m(ctx());
    return m;
}

AssembleParams quick(int steps = 3, uint64_t seed = 5) {
    AssembleParams p;
    p.n_steps = steps;
    p.seed = seed;
    return p;
}

std::string last_error() { return rpf_last_error(); }

// poses.json / registration.json matrix rows -> 16 doubles
std::vector<double> rows16(const nlohmann::json& m) {
    std::vector<double> out;
    for (const auto& row : m)
        for (const auto& v : row) out.push_back(v.get<double>());
    return out;
}

}  // namespace

TEST_CASE("capi: versions, statuses, devices") {
    CHECK(rpf_abi_version() == RPF_ABI_VERSION);
    CHECK(std::string(rpf_version_string()).find("ABI " + std::to_string(RPF_ABI_VERSION)) !=
          std::string::npos);
    CHECK(std::string(rpf_status_name(RPF_ERR_BAD_INPUT)) == "RPF_ERR_BAD_INPUT");
    CHECK(std::string(rpf_status_name(12345)) == "RPF_ERR_UNKNOWN");
    CHECK(rpf_last_error() != nullptr);
    auto devs = rpf::api::devices();
    REQUIRE(!devs.empty());
    int defaults = 0;
    for (const auto& d : devs) defaults += d.is_default;
    CHECK(defaults == 1);
    CHECK(std::strlen(devs[0].name) > 0);
    rpf_device_info bad;
    bad.struct_size = sizeof bad;
    CHECK(rpf_device_get_info(int32_t(devs.size()), &bad) == RPF_ERR_INVALID_ARGUMENT);
    CHECK(last_error().find("does not exist") != std::string::npos);
    CHECK(rpf_device_get_info(0, nullptr) == RPF_ERR_INVALID_ARGUMENT);
}

TEST_CASE("capi: contexts, ABI mismatch and parameter structs") {
    rpf_context* c = nullptr;
    rpf_context_params p;
    rpf_context_params_init(&p);
    CHECK(p.device == -1);
    CHECK(p.struct_size == sizeof p);
    p.abi_version = RPF_ABI_VERSION + 1;
    CHECK(rpf_context_create(&p, &c) == RPF_ERR_ABI_MISMATCH);
    CHECK(c == nullptr);
    CHECK(last_error().find("ABI") != std::string::npos);
    rpf_context_params_init(&p);
    p.struct_size = sizeof p + 8;  // built against a newer header
    CHECK(rpf_context_create(&p, &c) == RPF_ERR_ABI_MISMATCH);
    rpf_context_params_init(&p);
    p.device = 1000;
    CHECK(rpf_context_create(&p, &c) != RPF_OK);
    CHECK(last_error().find("1000") != std::string::npos);
    CHECK(rpf_context_create(nullptr, nullptr) == RPF_ERR_INVALID_ARGUMENT);
    rpf_context_free(nullptr);
    rpf_model_free(nullptr);
    rpf_result_free(nullptr);
    rpf_latent_free(nullptr);

    // an older header's smaller struct: the missing fields keep their defaults
    Parts pa = split_cylinder(100, 1);
    rpf_assemble_params full = quick(2, 9);
    struct Old {
        uint32_t struct_size;
        int32_t n_hypotheses, n_steps;
    } old{offsetof(rpf_assemble_params, integrator), 1, 2};
    full.seed = 0;  // Old has no seed: the default (0)
    rpf_result *a = nullptr, *b = nullptr;
    REQUIRE(rpf_assemble(model().get(), pa.points.data(), nullptr, pa.sizes.data(), 2, &full, &a) ==
            RPF_OK);
    REQUIRE(rpf_assemble(model().get(), pa.points.data(), nullptr, pa.sizes.data(), 2,
                         reinterpret_cast<const rpf_assemble_params*>(&old), &b) == RPF_OK);
    rpf::api::Result ra(a), rb(b);
    CHECK(ra.poses(0) == rb.poses(0));
    rpf_assemble_params zero;
    std::memset(&zero, 0, sizeof zero);
    rpf_result* r = nullptr;
    CHECK(rpf_assemble(model().get(), pa.points.data(), nullptr, pa.sizes.data(), 2, &zero, &r) ==
          RPF_ERR_INVALID_ARGUMENT);
    CHECK(last_error().find("struct_size is 0") != std::string::npos);
}

TEST_CASE("capi: bad input gives a status and a message naming the problem") {
    rpf_model* m = model().get();
    Parts pa = split_cylinder(50, 2);
    const float* P = pa.points.data();
    const int64_t* S = pa.sizes.data();
    rpf_result* r = nullptr;
    AssembleParams ok = quick();
    struct Case {
        const char* what;
        rpf_status expect;
        const char* message;
        std::function<rpf_status()> call;
    };
    std::vector<float> nan_pts = pa.points, inf_pts = pa.points;
    nan_pts[3 * 60 + 1] = std::nanf("");
    inf_pts[5] = INFINITY;
    std::vector<float> many(size_t(65) * 3 * 3);
    for (size_t i = 0; i < many.size(); ++i) many[i] = float(i % 7) + 0.1f * float(i);
    std::vector<int64_t> many_sizes(65, 3), empty_sizes = {50, 0, 50};
    AssembleParams bad_k = quick(), bad_steps = quick(), bad_int = quick(), bad_np = quick();
    bad_k.n_hypotheses = 0;
    bad_steps.n_steps = 0;
    bad_int.integrator = 7;
    bad_np.num_points = -5;
    std::vector<Case> cases = {
        {"NULL model", RPF_ERR_INVALID_ARGUMENT, "model is NULL",
         [&] { return rpf_assemble(nullptr, P, nullptr, S, 2, &ok, &r); }},
        {"NULL out", RPF_ERR_INVALID_ARGUMENT, "out is NULL",
         [&] { return rpf_assemble(m, P, nullptr, S, 2, &ok, nullptr); }},
        {"NULL points", RPF_ERR_INVALID_ARGUMENT, "points is NULL",
         [&] { return rpf_assemble(m, nullptr, nullptr, S, 2, &ok, &r); }},
        {"NULL sizes", RPF_ERR_INVALID_ARGUMENT, "part_sizes is NULL",
         [&] { return rpf_assemble(m, P, nullptr, nullptr, 2, &ok, &r); }},
        {"zero parts", RPF_ERR_BAD_INPUT, "at least 2 parts",
         [&] { return rpf_assemble(m, P, nullptr, S, 0, &ok, &r); }},
        {"one part", RPF_ERR_BAD_INPUT, "at least 2 parts are needed, got 1",
         [&] { return rpf_assemble(m, P, nullptr, S, 1, &ok, &r); }},
        {"negative parts", RPF_ERR_BAD_INPUT, "got -3",
         [&] { return rpf_assemble(m, P, nullptr, S, -3, &ok, &r); }},
        {"65 parts", RPF_ERR_BAD_INPUT, "more than the model takes (64)",
         [&] { return rpf_assemble(m, many.data(), nullptr, many_sizes.data(), 65, &ok, &r); }},
        {"empty part", RPF_ERR_BAD_INPUT, "part 1 is empty",
         [&] { return rpf_assemble(m, P, nullptr, empty_sizes.data(), 3, &ok, &r); }},
        {"NaN point", RPF_ERR_BAD_INPUT, "part 1 has a NaN or infinite coordinate (point 10)",
         [&] { return rpf_assemble(m, nan_pts.data(), nullptr, S, 2, &ok, &r); }},
        {"Inf point", RPF_ERR_BAD_INPUT, "part 0 has a NaN or infinite coordinate (point 1)",
         [&] { return rpf_assemble(m, inf_pts.data(), nullptr, S, 2, &ok, &r); }},
        {"NaN normal", RPF_ERR_BAD_INPUT, "part 1's normals has a NaN",
         [&] { return rpf_assemble(m, P, nan_pts.data(), S, 2, &ok, &r); }},
        {"0 hypotheses", RPF_ERR_INVALID_ARGUMENT, "n_hypotheses must be >= 1",
         [&] { return rpf_assemble(m, P, nullptr, S, 2, &bad_k, &r); }},
        {"0 steps", RPF_ERR_INVALID_ARGUMENT, "n_steps must be >= 1",
         [&] { return rpf_assemble(m, P, nullptr, S, 2, &bad_steps, &r); }},
        {"bad integrator", RPF_ERR_INVALID_ARGUMENT, "integrator 7",
         [&] { return rpf_assemble(m, P, nullptr, S, 2, &bad_int, &r); }},
        {"negative num_points", RPF_ERR_INVALID_ARGUMENT, "num_points must be >= 0",
         [&] { return rpf_assemble(m, P, nullptr, S, 2, &bad_np, &r); }},
        {"register: empty source", RPF_ERR_BAD_INPUT, "the source is empty",
         [&] {
             float T[16];
             return rpf_register(m, P, 0, P, 50, &ok, T, nullptr);
         }},
        {"register: NULL target", RPF_ERR_INVALID_ARGUMENT, "the target.points is NULL",
         [&] {
             float T[16];
             return rpf_register(m, P, 50, nullptr, 50, &ok, T, nullptr);
         }},
        {"register: NULL T", RPF_ERR_INVALID_ARGUMENT, "T_target_source is NULL",
         [&] { return rpf_register(m, P, 50, P, 50, &ok, nullptr, nullptr); }},
        {"mesh: face out of range", RPF_ERR_BAD_INPUT, "vertex index 99",
         [&] {
             const int32_t f[3] = {0, 1, 99};
             rpf_part parts[2] = {{P, nullptr, 50, f, 1}, {P + 150, nullptr, 50, f, 1}};
             return rpf_assemble_parts(m, parts, 2, &ok, &r);
         }},
        {"result: NULL", RPF_ERR_INVALID_ARGUMENT, "result is NULL",
         [&] {
             float o[32];
             return rpf_result_get_poses(nullptr, 0, o);
         }},
    };
    for (const auto& c : cases) {
        CAPTURE(c.what);
        r = nullptr;
        const rpf_status s = c.call();
        CHECK(s == c.expect);
        CHECK(last_error().find(c.message) != std::string::npos);
        CHECK(r == nullptr);
    }
    // a result's index checks, on a real result
    rpf::api::Result res = model().assemble(pa.points, pa.sizes, quick(2));
    std::vector<float> o(32);
    CHECK(rpf_result_get_poses(res.get(), 3, o.data()) == RPF_ERR_INVALID_ARGUMENT);
    CHECK(last_error().find("hypothesis 3 does not exist (1 hypotheses)") != std::string::npos);
    CHECK(std::isnan(rpf_result_score(res.get(), 5)));
    CHECK(rpf_result_warning(res.get(), 99) == nullptr);
}

TEST_CASE("capi: model files: missing, corrupt, of the wrong kind") {
    TempDir t;
    rpf_model* m = nullptr;
    const std::string missing = (t.path / "nope.safetensors").string();
    CHECK(rpf_model_load(ctx().get(), missing.c_str(), &m) == RPF_ERR_NOT_FOUND);
    CHECK(last_error().find(missing) != std::string::npos);
    const fs::path corrupt = t.path / "corrupt.safetensors";
    std::ofstream(corrupt) << "this is not a safetensors file at all";
    CHECK(rpf_model_load(ctx().get(), corrupt.c_str(), &m) == RPF_ERR_BAD_MODEL);
    CHECK(last_error().find(corrupt.string()) != std::string::npos);
    const fs::path enc = t.path / "encoder.safetensors";
    write_safetensors(enc, "encoder.mlp.0.weight",
                      {{"encoder", R"({"kind":"mlp","out_dim":2,"hidden":2})"}});
    CHECK(rpf_model_load(ctx().get(), enc.c_str(), &m) == RPF_ERR_BAD_MODEL);
    CHECK(last_error().find("not a flow model") != std::string::npos);
    CHECK(last_error().find("rpf pretrain") != std::string::npos);
    const fs::path other = t.path / "other.safetensors";
    write_safetensors(other, "weight", nlohmann::json::object());
    CHECK(rpf_model_load(ctx().get(), other.c_str(), &m) == RPF_ERR_BAD_MODEL);
    CHECK(last_error().find("not an rpf-cl model") != std::string::npos);
    CHECK(m == nullptr);
    CHECK(rpf_model_load(nullptr, nullptr, &m) == RPF_ERR_INVALID_ARGUMENT);
    char small[4];
    CHECK(rpf_default_model_path(RPF_TASK_ASSEMBLY, small, sizeof small) ==
          RPF_ERR_INVALID_ARGUMENT);
    CHECK(rpf_default_model_path(7, small, sizeof small) == RPF_ERR_INVALID_ARGUMENT);
    char buf[4096];
    REQUIRE(rpf_default_model_path(RPF_TASK_ASSEMBLY, buf, sizeof buf) == RPF_OK);
    CHECK(std::string(buf).find("cylinders-small.safetensors") != std::string::npos);
    if (rpf_default_model_path(RPF_TASK_REGISTRATION, buf, sizeof buf) != RPF_OK) {
        CHECK(last_error().find("pairs-small.safetensors") != std::string::npos);
    }
    CHECK(model().num_points() > 0);
    CHECK(rpf_model_max_parts(model().get()) == 64);
}

TEST_CASE("capi: the last error is per thread") {
    rpf_result* r = nullptr;
    CHECK(rpf_assemble(nullptr, nullptr, nullptr, nullptr, 2, nullptr, &r) ==
          RPF_ERR_INVALID_ARGUMENT);
    const std::string mine = last_error();
    std::string theirs;
    std::thread th([&] {
        rpf_model* m = nullptr;
        rpf_model_load(ctx().get(), "/nonexistent/x.safetensors", &m);
        theirs = last_error();
    });
    th.join();
    CHECK(theirs.find("/nonexistent/x.safetensors") != std::string::npos);
    CHECK(last_error() == mine);
}

TEST_CASE("capi: deterministic, seeded, progress and abort") {
    Parts pa = split_cylinder(120, 3);
    rpf::api::Model& m = model();
    auto a = m.assemble(pa.points, pa.sizes, quick(3, 11));
    auto b = m.assemble(pa.points, pa.sizes, quick(3, 11));
    auto c = m.assemble(pa.points, pa.sizes, quick(3, 12));
    CHECK(a.poses(0) == b.poses(0));
    CHECK(a.poses(0) != c.poses(0));
    CHECK(a.num_points() == m.num_points());
    // poses are rigid 4x4 with [0 0 0 1]
    auto T = a.poses(0);
    for (int p = 0; p < 2; ++p) {
        const double* M = &T[16 * p];
        CHECK(M[12] == 0);
        CHECK(M[15] == 1);
        for (int i = 0; i < 3; ++i)
            for (int j = 0; j < 3; ++j) {
                double d = 0;
                for (int k = 0; k < 3; ++k) d += M[4 * k + i] * M[4 * k + j];
                CHECK(d == doctest::Approx(i == j ? 1.0 : 0.0).epsilon(1e-9));
            }
    }
    // the points API and the parts API are one pipeline
    std::vector<rpf_part> parts = {{pa.points.data(), nullptr, 120, nullptr, 0},
                                   {pa.points.data() + 360, nullptr, 120, nullptr, 0}};
    CHECK(m.assemble_parts(parts, quick(3, 11)).poses(0) == a.poses(0));

    struct Count {
        int64_t calls = 0, total = 0, stop_at = 0;
    } cnt;
    AssembleParams p = quick(4, 1);
    p.n_hypotheses = 2;
    p.integrator = RPF_INTEGRATOR_RK2;
    p.user_data = &cnt;
    p.progress = [](int64_t done, int64_t total, void* u) -> int32_t {
        auto* c = static_cast<Count*>(u);
        c->calls = done;
        c->total = total;
        return c->stop_at && done >= c->stop_at;
    };
    auto k2 = m.assemble(pa.points, pa.sizes, p);
    CHECK(cnt.calls == 4 * 2 * 2);
    CHECK(cnt.total == 4 * 2 * 2);
    CHECK(k2.count() == 2);
    CHECK(k2.score(0) <= k2.score(1));
    cnt.stop_at = 3;
    rpf_result* r = nullptr;
    CHECK(rpf_assemble(m.get(), pa.points.data(), nullptr, pa.sizes.data(), 2, &p, &r) ==
          RPF_ERR_ABORTED);
    CHECK(cnt.calls == 3);
    CHECK(r == nullptr);
    CHECK(last_error().find("progress callback") != std::string::npos);
}

TEST_CASE("capi: a sampler of the caller's own over rpf_encode / rpf_velocity / rpf_fit_poses") {
    Parts pa = split_cylinder(150, 4);
    rpf::api::Model& m = model();
    const int steps = 4;
    AssembleParams p = quick(steps, 21);
    rpf::api::Latent lat = m.encode(pa.points, pa.sizes, p);
    const int64_t N = lat.num_points();
    REQUIRE(N == m.num_points());
    CHECK(lat.n_parts() == 2);
    std::vector<float> cond(static_cast<size_t>(N) * 3);
    std::vector<int32_t> part(static_cast<size_t>(N));
    std::vector<uint8_t> anchor(static_cast<size_t>(N));
    REQUIRE(rpf_latent_get_points(lat.get(), cond.data(), part.data(), anchor.data()) == RPF_OK);
    int64_t n_anchor = 0;
    for (auto a : anchor) n_anchor += a;
    CHECK(n_anchor > 0);
    CHECK(n_anchor < N);

    std::mt19937 g(99);
    std::normal_distribution<float> nd;
    std::vector<float> noise(size_t(N) * 3);
    for (auto& e : noise) e = nd(g);
    // Euler from t = 1 to 0, the anchor kept at its condition points for anchor-fixed models
    std::vector<float> x = noise;
    auto reset = [&] {
        if (m.anchor_free()) return;
        for (int64_t i = 0; i < N; ++i)
            if (anchor[size_t(i)])
                for (int d = 0; d < 3; ++d) x[size_t(3 * i + d)] = cond[size_t(3 * i + d)];
    };
    const float dt = 1.0f / float(steps);
    reset();
    for (int s = 0; s < steps; ++s) {
        const float t = 1.0f - float(s) * dt;
        std::vector<float> v = m.velocity(lat, x, {t});
        // batched: the same state twice gives the same velocity twice
        if (s == 1) {
            std::vector<float> x2 = x;
            x2.insert(x2.end(), x.begin(), x.end());
            std::vector<float> v2 = m.velocity(lat, x2, {t, t});
            CHECK(std::vector<float>(v2.begin(), v2.begin() + 3 * N) == v);
            CHECK(std::vector<float>(v2.begin() + 3 * N, v2.end()) == v);
        }
        for (size_t i = 0; i < x.size(); ++i) x[i] += -dt * v[i];
        reset();
    }
    auto [mine, score] = rpf::api::fit_poses(lat, x);
    p.noise = noise.data();
    rpf::api::Result lib = m.assemble(pa.points, pa.sizes, p);
    auto theirs = lib.poses(0);
    for (size_t i = 0; i < mine.size(); ++i)
        CHECK(mine[i] == doctest::Approx(theirs[i]).epsilon(1e-6));
    CHECK(score == doctest::Approx(lib.score(0)).epsilon(1e-9));

    std::vector<float> v(size_t(N) * 3);
    const float bad_t = 1.5f;
    CHECK(rpf_velocity(m.get(), lat.get(), x.data(), &bad_t, 1, v.data()) ==
          RPF_ERR_INVALID_ARGUMENT);
    CHECK(last_error().find("outside [0, 1]") != std::string::npos);
    const float t0 = 0.5f;
    CHECK(rpf_velocity(m.get(), lat.get(), x.data(), &t0, 0, v.data()) == RPF_ERR_INVALID_ARGUMENT);
    std::vector<float> nan_x = x;
    nan_x[7] = NAN;
    CHECK(rpf_fit_poses(lat.get(), nan_x.data(), v.data(), nullptr) == RPF_ERR_BAD_INPUT);
    rpf::api::Model other(ctx());
    CHECK(rpf_velocity(other.get(), lat.get(), x.data(), &t0, 1, v.data()) ==
          RPF_ERR_INVALID_ARGUMENT);
    CHECK(last_error().find("another model") != std::string::npos);
}

TEST_CASE("capi: the CLI and the C API give the same poses (assemble, register)") {
    TempDir t;
    Parts pa = split_cylinder(140, 6);
    write_ply_points(t.path / "a.ply", pa.points.data(), 140);
    write_ply_points(t.path / "b.ply", pa.points.data() + 3 * 140, 140);
    const std::string cli = RPF_CLI;
    const std::string args =
        " --steps 3 --seed 8 --generations 2 --no-preview --ckpt " + std::string(RPF_SHIPPED_MODEL);
    const std::string out = (t.path / "asm").string();
    REQUIRE(std::system((cli + " assemble " + (t.path / "a.ply").string() + " " +
                         (t.path / "b.ply").string() + " --out " + out + args + " > /dev/null 2>&1")
                            .c_str()) == 0);
    nlohmann::json j = nlohmann::json::parse(std::ifstream(out + "/poses.json"));
    AssembleParams p = quick(3, 8);
    p.n_hypotheses = 2;
    rpf::api::Model m(ctx(), RPF_SHIPPED_MODEL);
    rpf::api::Result r = m.assemble(pa.points, pa.sizes, p);
    REQUIRE(j["hypotheses"].size() == 2);
    for (int k = 0; k < 2; ++k) {
        auto T = r.poses(k);
        CHECK(j["hypotheses"][k]["score"].get<double>() ==
              doctest::Approx(r.score(k)).epsilon(1e-12));
        for (int part = 0; part < 2; ++part) {
            auto file = rows16(j["hypotheses"][k]["parts"][part]["transform"]);
            for (int i = 0; i < 16; ++i)
                CHECK(file[size_t(i)] == doctest::Approx(T[size_t(16 * part + i)]).epsilon(1e-12));
        }
    }

    const std::string reg = (t.path / "reg").string();
    REQUIRE(std::system((cli + " register " + (t.path / "a.ply").string() + " " +
                         (t.path / "b.ply").string() + " --out " + reg + args + " > /dev/null 2>&1")
                            .c_str()) == 0);
    nlohmann::json rj = nlohmann::json::parse(std::ifstream(reg + "/registration.json"));
    float T[16];
    rpf_result* all = nullptr;
    REQUIRE(rpf_register(m.get(), pa.points.data(), 140, pa.points.data() + 3 * 140, 140, &p, T,
                         &all) == RPF_OK);
    rpf::api::Result ra(all);
    auto file = rows16(rj["T_target_source"]);
    auto best = ra.poses(0);
    for (int i = 0; i < 16; ++i) {
        CHECK(file[size_t(i)] == doctest::Approx(best[size_t(i)]).epsilon(1e-12));
        CHECK(T[i] == doctest::Approx(best[size_t(i)]).epsilon(1e-6));
        CHECK(best[size_t(16 + i)] == (i % 5 == 0 ? 1.0 : 0.0));  // the target stays: identity
    }
    CHECK(rj["hypotheses"].size() == 2);
    CHECK(ra.overlap(0) >= ra.overlap(1));  // registrations are ranked by overlap
    CHECK(ra.overlap(1) >= 0.0);
    CHECK(ra.overlap(0) <= 1.0);
    CHECK(rj["overlap"].get<double>() == doctest::Approx(ra.overlap(0)).epsilon(1e-12));
    CHECK(std::isnan(r.overlap(0)));  // assembly results have none
    CHECK(fs::exists(reg + "/source_in_target.ply"));
    CHECK(!fs::exists(reg + "/preview.png"));  // --no-preview

    double RtR = 0;
    for (int i = 0; i < 3; ++i)
        for (int k = 0; k < 3; ++k) RtR += best[size_t(4 * k + i)] * best[size_t(4 * k + i)];
    CHECK(RtR == doctest::Approx(3.0).epsilon(1e-9));
}

namespace {
// The shipped model's file with its objective switched to anchor-free (every part centred), so
// that the model's input no longer depends on where the parts lie: the weights are unchanged.
std::string anchor_free_copy(const fs::path& dir) {
    std::ifstream in(RPF_SHIPPED_MODEL, std::ios::binary);
    std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    uint64_t n = 0;
    std::memcpy(&n, bytes.data(), 8);
    nlohmann::json h = nlohmann::json::parse(bytes.substr(8, n));
    h["__metadata__"]["objective"] = R"({"anchor_free":true,"t_min":0.01,"u_shape_a":4.0})";
    std::string js = h.dump();
    uint64_t m = js.size();
    const fs::path out = dir / "anchor-free.safetensors";
    std::ofstream f(out, std::ios::binary);
    f.write(reinterpret_cast<const char*>(&m), 8);
    f << js << bytes.substr(8 + n);
    return out.string();
}

// C = A B for row-major 4x4
std::vector<double> mul4(const std::vector<double>& A, const std::vector<double>& B) {
    std::vector<double> C(16, 0.0);
    for (int i = 0; i < 4; ++i)
        for (int j = 0; j < 4; ++j)
            for (int k = 0; k < 4; ++k)
                C[size_t(4 * i + j)] += A[size_t(4 * i + k)] * B[size_t(4 * k + j)];
    return C;
}
std::vector<double> translation(double x, double y, double z) {
    return {1, 0, 0, x, 0, 1, 0, y, 0, 0, 1, z, 0, 0, 0, 1};
}
}  // namespace

TEST_CASE("capi: poses are in the parts' own frames (anchor-free: moving a part moves its pose)") {
    // With every part centred (and a registration's scale from the parts' own extents) the model
    // sees the same input wherever the parts lie, so moving the source of a registration by D must
    // change T_target_source to T D^-1, moving the target by D to D T, and moving all parts of an
    // assembly by D must change each T_i to D T_i D^-1: a check of the frames and of the
    // composition T_target^-1 T_source that needs no trained model.
    TempDir t;
    rpf::api::Model m(ctx(), anchor_free_copy(t.path));
    REQUIRE(m.anchor_free());
    Parts pa = split_cylinder(160, 9);
    const double d[3] = {3.5, -2.0, 7.25};
    // assembly: the scale is the union's extent, so only a common motion keeps the input; the
    // assembled frame moves with the parts: T_i' = D T_i D^-1
    Parts moved = pa, all = pa;
    for (int i = 0; i < 320; ++i)
        for (int k = 0; k < 3; ++k) {
            all.points[size_t(3 * i + k)] += float(d[k]);
            if (i >= 160) moved.points[size_t(3 * i + k)] += float(d[k]);
        }
    const AssembleParams p = quick(3, 4);
    auto A = m.assemble(pa.points, pa.sizes, p).poses(0);
    auto B = m.assemble(all.points, all.sizes, p).poses(0);
    const std::vector<double> Dinv = translation(-d[0], -d[1], -d[2]),
                              D = translation(d[0], d[1], d[2]);
    for (int part = 0; part < 2; ++part) {
        const std::vector<double> Ai(A.begin() + 16 * part, A.begin() + 16 * (part + 1));
        auto expect = mul4(mul4(D, Ai), Dinv);
        for (int i = 0; i < 16; ++i)
            CHECK(B[size_t(16 * part + i)] ==
                  doctest::Approx(expect[size_t(i)]).epsilon(1e-4).scale(1.0));
    }
    // normals given (unit, arbitrary but fixed): estimated ones would face the origin, which moves
    std::vector<float> nrm(size_t(160) * 3);
    for (size_t i = 0; i < nrm.size(); i += 3) {
        const double a = 0.1 * double(i);
        nrm[i] = float(std::cos(a)), nrm[i + 1] = 0.f, nrm[i + 2] = float(std::sin(a));
    }
    auto reg = [&](const std::vector<float>& src, const std::vector<float>& tgt) {
        const rpf_part s{src.data(), nrm.data(), 160, nullptr, 0},
            t{tgt.data(), nrm.data(), 160, nullptr, 0};
        return m.register_parts(s, t, p).all.poses(0);
    };
    const std::vector<float> src(pa.points.begin() + 3 * 160, pa.points.end()),
        tgt(pa.points.begin(), pa.points.begin() + 3 * 160);
    const std::vector<float> src_moved(moved.points.begin() + 3 * 160, moved.points.end());
    std::vector<float> tgt_moved = tgt;
    for (size_t i = 0; i < tgt_moved.size(); ++i) tgt_moved[i] += float(d[i % 3]);
    auto T = reg(src, tgt);
    auto Ts = reg(src_moved, tgt), Tt = reg(src, tgt_moved);
    const std::vector<double> T0(T.begin(), T.begin() + 16);
    auto es = mul4(T0, Dinv), et = mul4(D, T0);
    for (int i = 0; i < 16; ++i) {
        CHECK(Ts[size_t(i)] == doctest::Approx(es[size_t(i)]).epsilon(1e-4).scale(1.0));
        CHECK(Tt[size_t(i)] == doctest::Approx(et[size_t(i)]).epsilon(1e-4).scale(1.0));
    }
}
