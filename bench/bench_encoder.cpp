// `rpf-bench encoder`: PTv3 encoder forward (no tape) and forward+backward (loss =
// sum(features * w)), both in train mode (BN batch statistics, DropPath, shuffled orders) as
// flow training runs it, at the official and small presets on synthetic 5,000-point objects
// (surface samples of a box, 4 parts, extent 1: depth 6), batch 1 and 8 (--eval: the forward in
// eval mode instead, as inference runs it: BN running stats, no DropPath). With --baseline,
// scripts/ptv3_reference.py --bench (Debian's python3-torch, dense-conv path, 2 threads) runs the
// same cases on the same batch (passed as a file) in the same invocation, with OPENBLAS_CORETYPE
// and OPENBLAS_L2_SIZE unset; each line then carries baseline_ms and ratio (> 1: we are faster).
#include <sys/resource.h>
#include <sys/stat.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <random>
#include <string>
#include <vector>

#include "bench/bench_util.hpp"
#include "bench/registry.hpp"
#include "host/autograd_ops.hpp"
#include "host/device_stats.hpp"
#include "model/encoder/ptv3/encoder.hpp"
#include "model/encoder/ptv3/inputs.hpp"

namespace {
using namespace rpf;

// Points on the surface of a box [-0.5, 0.5] x [-0.4, 0.4] x [-0.3, 0.3] with face normals,
// split into 4 parts (34/28/22/16 %).
EncoderInputs synthetic_batch(Device& dev, int64_t B, int64_t N, uint64_t seed) {
    std::mt19937_64 rng(seed);
    std::uniform_real_distribution<float> u(-1.0f, 1.0f);
    std::uniform_int_distribution<int> face(0, 5);
    const float ext[3] = {0.5f, 0.4f, 0.3f};
    std::vector<float> c(B * N * 3), n(B * N * 3, 0.0f);
    for (int64_t i = 0; i < B * N; ++i) {
        int f = face(rng), ax = f / 2;
        float sgn = f % 2 ? 1.0f : -1.0f;
        for (int d = 0; d < 3; ++d) c[i * 3 + d] = u(rng) * ext[d];
        c[i * 3 + ax] = sgn * ext[ax];
        n[i * 3 + ax] = sgn;
    }
    std::vector<int64_t> counts;
    for (double f : {0.34, 0.28, 0.22}) counts.push_back(static_cast<int64_t>(std::llround(N * f)));
    counts.push_back(N - counts[0] - counts[1] - counts[2]);
    return encoder_inputs_from_host(dev, B, N, c, n, std::vector<std::vector<int64_t>>(B, counts));
}

// The reference's line for one (preset, batch): {"forward_ms":..,"train_ms":..} (only the
// `cases` asked for: "forward", "train" or both) on the same
// batch (written to a temporary file), keyed "<preset>_<mode>_b<B>_n<N>" (mode fwd | fwd_bwd).
std::map<std::string, double> run_torch_baseline(const EncoderInputs& in, int reps,
                                                 const std::string& preset,
                                                 const std::string& cases, std::string* note) {
    std::map<std::string, double> out;
    const std::string script = std::string(RPF_SOURCE_DIR) + "/scripts/ptv3_reference.py";
    struct stat sb;
    if (stat(script.c_str(), &sb) != 0) {
        *note = "scripts/ptv3_reference.py absent: no baseline";
        return out;
    }
    const int64_t B = in.batch, N = in.points;
    const std::string file =
        "/tmp/rpf_bench_encoder_" + std::to_string(::getpid()) + ".safetensors";
    std::vector<int32_t> pcu = in.part_segments.cu.to_host_i32();
    std::vector<int64_t> ppp(B * 64, 0);
    for (size_t q = 0, k = 0; q + 1 < pcu.size(); ++q) {
        const int64_t b = pcu[q] / N;  // parts never straddle objects
        k = q > 0 && pcu[q - 1] / N == b ? k + 1 : 0;
        ppp[b * 64 + static_cast<int64_t>(k)] = pcu[q + 1] - pcu[q];
    }
    write_safetensors(file, {{"pointclouds", st_from_f32({B, N, 3}, in.coords.to_host())},
                             {"pointclouds_normals", st_from_f32({B, N, 3}, in.normals.to_host())},
                             {"points_per_part", st_from_i64({B, 64}, ppp)}});
    std::string cmd = "env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE /usr/bin/python3 " + script +
                      " --bench --points " + std::to_string(N) + " --batch " + std::to_string(B) +
                      " --reps " + std::to_string(reps) + " --warmup 1 --config " + preset +
                      " --batch-file " + file + " --cases " + cases + " 2>/dev/null";
    int rc = 0;
    const auto lines = bench::json_lines_of(cmd, &rc);
    std::remove(file.c_str());
    if (rc == -1) {
        *note = "could not start the baseline";
        return out;
    }
    const std::string tag = "_b" + std::to_string(B) + "_n" + std::to_string(N);
    for (const auto& j : lines) {
        try {
            if (j.contains("forward_ms"))
                out[preset + "_fwd" + tag] = j["forward_ms"].get<double>();
            if (j.contains("train_ms"))
                out[preset + "_fwd_bwd" + tag] = j["train_ms"].get<double>();
        } catch (...) {
        }
    }
    if (out.empty()) *note = "baseline gave no timing (exit status " + std::to_string(rc) + ")";
    return out;
}

// User + system CPU seconds of this process (all threads): with the machine shared, cpu_ms
// beside the wall time shows how much of the machine the run actually got.
double cpu_s() {
    rusage ru;
    getrusage(RUSAGE_SELF, &ru);
    return ru.ru_utime.tv_sec + ru.ru_stime.tv_sec +
           1e-6 * (ru.ru_utime.tv_usec + ru.ru_stime.tv_usec);
}

int bench_encoder(int argc, char** argv) {
    std::string presets = "official,small", batches = "1,8", modes = "fwd,fwd_bwd";
    int64_t N = 5000;
    int reps = 3;
    bool baseline = false, eval = false;
    for (int i = 1; i < argc; ++i) {
        std::string a = argv[i];
        auto val = [&]() -> std::string {
            if (i + 1 >= argc) throw Error("rpf-bench encoder: " + a + " needs a value");
            return argv[++i];
        };
        if (a == "--presets") presets = val();
        else if (a == "--batches") batches = val();
        else if (a == "--modes") modes = val();
        else if (a == "--points") N = std::stoll(val());
        else if (a == "--reps") reps = std::stoi(val());
        else if (a == "--baseline") baseline = true;
        else if (a == "--eval") eval = true;
        else
            throw Error("rpf-bench encoder: unknown option " + a +
                        " (--presets official,small --batches 1,8 --modes fwd,fwd_bwd "
                        "--points N --reps R --baseline --eval)");
    }
    Device dev;
    for (const auto& preset : split_list(presets)) {
        Ptv3Config cfg = ptv3_preset(preset);
        ag::ParamStore ps;
        Ptv3Encoder enc(dev, ps, cfg, "encoder.", 7);
        enc.set_seed(1);
        for (const auto& bs : split_list(batches)) {
            const int64_t B = std::stoll(bs);
            EncoderInputs in = synthetic_batch(dev, B, N, 3);
            std::map<std::string, double> base;
            std::string note;
            if (baseline) {  // only the reference cases asked for (forward: fwd, train: fwd_bwd)
                std::string cases;
                for (const auto& m : split_list(modes))
                    if (m == "fwd" || m == "fwd_bwd")
                        cases += (cases.empty() ? "" : ",") +
                                 std::string(m == "fwd" ? "forward" : "train");
                if (!cases.empty()) base = run_torch_baseline(in, reps, preset, cases, &note);
            }
            const int64_t T = B * N, C = enc.out_dim();
            std::vector<float> wv(T * C);
            std::mt19937_64 rng(5);
            std::normal_distribution<float> nd;
            for (auto& x : wv) x = nd(rng);
            Tensor w = Tensor::from_host(dev, {T * C, 1}, wv);
            // Both modes in train mode (BN batch statistics, DropPath, shuffled orders), as the
            // reference's bench and RPF flow training run the encoder.
            auto forward = [&] {
                enc.set_training(!eval);
                ag::Tape tape;
                tape.enabled = false;
                enc.encode(tape, in)->value.to_host();
            };
            auto fwd_bwd = [&] {
                enc.set_training(true);
                ag::Tape tape;
                ps.zero_grad();
                ag::Var f = enc.encode(tape, in);
                ag::Var l = ag::matmul(tape, ag::view(tape, f, {1, T * C}), ag::constant(w));
                tape.backward(l);
                dev.finish();
            };
            for (const auto& mode : split_list(modes)) {
                auto fn =
                    mode == "fwd" ? std::function<void()>(forward) : std::function<void()>(fwd_bwd);
                const int nv0 = dev.new_launch_variants(), pc0 = dev.programs_compiled();
                const int pl0 = dev.programs_loaded_from_cache();
                const double pm0 = program_build_ms_total();
                double t0 = bench::now_s();
                fn();  // first call: kernel builds / cache loads, fresh buffers
                double first = (bench::now_s() - t0) * 1e3;
                // What the first call built: programs from source, programs from our cache, and
                // launch variants no process on this cache had launched (PoCL compiles each).
                const int first_new = dev.new_launch_variants() - nv0;
                const int first_compiled = dev.programs_compiled() - pc0;
                const int first_loaded = dev.programs_loaded_from_cache() - pl0;
                const double first_program_ms = program_build_ms_total() - pm0;
                std::vector<double> runs, cpu;
                for (int r = 0; r < reps; ++r) {
                    double t1 = bench::now_s(), c1 = cpu_s();
                    fn();
                    runs.push_back((bench::now_s() - t1) * 1e3);
                    cpu.push_back((cpu_s() - c1) * 1e3);
                }
                double ms = bench::median(runs);
                std::string key = preset + "_" + mode + "_b" + bs + "_n" + std::to_string(N);
                // --eval: the forward as inference runs it (BN running stats, no DropPath; the
                // baseline's forward stays in train mode, so no ratio is given for it)
                const bool eval_fwd = eval && mode == "fwd";
                nlohmann::json j = {{"bench", "encoder"},
                                    {"case", eval_fwd ? key + "_eval" : key},
                                    {"preset", preset},
                                    {"mode", mode},
                                    {"bn", eval_fwd ? "eval" : "train"},
                                    {"batch", B},
                                    {"points", N},
                                    {"ms", ms},
                                    {"first_call_ms", first},
                                    {"first_call_programs_compiled", first_compiled},
                                    {"first_call_programs_loaded", first_loaded},
                                    {"first_call_program_build_ms", first_program_ms},
                                    {"first_call_new_launch_variants", first_new},
                                    {"reps", reps},
                                    {"cpu_ms", bench::median(cpu)},
                                    {"points_per_s", T / (ms * 1e-3)},
                                    {"device", dev.info().name}};
                if (base.count(key) && !eval_fwd) {
                    j["baseline"] = "pytorch-cpu (scripts/ptv3_reference.py, dense conv)";
                    j["baseline_ms"] = base[key];
                    j["ratio"] = base[key] / ms;
                } else if (baseline) {
                    j["baseline_note"] = note.empty() ? "no baseline line for this case" : note;
                }
                std::printf("%s\n", j.dump().c_str());
                std::fflush(stdout);
            }
        }
    }
    return 0;
}
}  // namespace

RPF_BENCH("encoder", "PTv3 encoder forward / forward+backward (optionally vs PyTorch)",
          bench_encoder);

namespace {
// `rpf-bench first-calls`: the first PTv3 forward of a preset (eval BN, batch 1, the flow
// preset's point count: `rpf-bench encoder --presets P --points N --batches 1 --modes fwd --eval
// --reps 2` in a child process)
// in three cache states, each with its own empty RPF_CL_CACHE_DIR and POCL_CACHE_DIR under a
// temporary folder: "cold" (empty caches), "warm" (the same caches again, filled by the cold
// run) and "after_warm" (empty caches filled only by `rpf devices --warm --preset P`, timed as
// warm_s).
// One JSON line per state: the child's line plus state, warm_s and first_call_over_steady.
std::string self_dir() {
    char buf[4096];
    const ssize_t n = ::readlink("/proc/self/exe", buf, sizeof(buf) - 1);
    if (n <= 0) return ".";
    std::string p(buf, static_cast<size_t>(n));
    return p.substr(0, p.rfind('/'));
}

int bench_first_calls(int argc, char** argv) {
    std::string preset = "official";
    for (int i = 1; i < argc; ++i) {
        std::string a = argv[i];
        if (a == "--preset" && i + 1 < argc) preset = argv[++i];
        else
            throw Error("rpf-bench first-calls: unknown option " + a +
                        " (--preset official|small)");
    }
    std::string tmpl = (std::filesystem::temp_directory_path() / "rpf-first-calls-XXXXXX").string();
    if (!::mkdtemp(tmpl.data()))
        throw Error("rpf-bench first-calls: cannot create a folder " + tmpl + " (TMPDIR)");
    const std::string root = tmpl, dir = self_dir();
    auto env_for = [&](const std::string& sub) {
        return "env RPF_CL_CACHE_DIR=" + root + "/" + sub + "/rpf POCL_CACHE_DIR=" + root + "/" +
               sub + "/pocl ";
    };
    const std::string points = preset == "small" ? "1000" : "5000";  // the flow presets' counts
    const std::string enc = dir + "/rpf-bench encoder --presets " + preset + " --points " + points +
                            " --batches 1 --modes fwd --eval --reps 2";
    auto report = [&](const char* state, const std::string& sub, double warm_s) {
        int rc = 0;
        const auto lines = bench::json_lines_of(env_for(sub) + enc, &rc);
        if (lines.empty()) {
            std::printf(
                "{\"bench\":\"first-calls\",\"state\":\"%s\",\"error\":\"child exit %d\"}\n", state,
                rc);
            return;
        }
        nlohmann::json j = lines.back();
        j["bench"] = "first-calls";
        j["state"] = state;
        if (warm_s >= 0) j["warm_s"] = warm_s;
        j["first_call_over_steady"] = j["first_call_ms"].get<double>() / j["ms"].get<double>();
        std::printf("%s\n", j.dump().c_str());
        std::fflush(stdout);
    };
    report("cold", "a", -1);
    report("warm", "a", -1);
    const double t0 = bench::now_s();
    int rc = 0;
    bench::json_lines_of(
        env_for("b") + dir + "/rpf devices --warm --preset " + preset + " >/dev/null 2>&1", &rc);
    const double warm_s = bench::now_s() - t0;
    if (rc != 0)
        std::printf(
            "{\"bench\":\"first-calls\",\"state\":\"after_warm\",\"error\":"
            "\"rpf devices --warm exit %d\"}\n",
            rc);
    else report("after_warm", "b", warm_s);
    std::error_code ec;
    std::filesystem::remove_all(root, ec);
    return 0;
}
}  // namespace

RPF_BENCH("first-calls",
          "first PTv3 forward with cold caches, warm caches and after `rpf devices --warm`",
          bench_first_calls);
