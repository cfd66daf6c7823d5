// Checkpoint conversion benchmark (`rpf-bench ckpt`): writes a full RPF checkpoint of the
// official size (the released layout: PTv3 + overlap head + DiT, 668 float32 tensors, random
// weights, in torch.save's ZIP layout with a Lightning-style dict; ~357 MB), then times, each in
// its own child process so that the peak resident memory (getrusage) is its own:
//   read            baseline: the whole file read (pread) into fresh memory
//   copy            baseline: the file read in 8 MiB chunks and written atomically (fsync)
//   convert_file    what `rpf convert` does: open + plan + stream to a safetensors file
//                   (compared with copy: the same reads and the same fsync'd write)
//   convert_file_nocrc  the same without the CRC-32 check of the storages
//   convert_memory  what every --ckpt does: the model file in memory (compared with read)
// Minimum over --reps runs (page cache warm after the first). JSON lines; figures are
// relative to the read baseline of the same run. Options: --dir D (default $TMPDIR or /tmp),
// --reps N (3), --keep (keep the files).
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "bench/registry.hpp"
#include "host/error.hpp"
#include "host/io/byte_source.hpp"
#include "model/io/convert.hpp"
#include "tests/torch_writer.hpp"

namespace rpf::bench {

namespace {

double now() {
    return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch())
        .count();
}

// Writes the official-size checkpoint; returns its size.
uint64_t write_official(const std::string& path) {
    std::vector<std::pair<std::string, std::vector<int64_t>>> layout;
    const Ptv3Config ptv3 = ptv3_preset("official");
    for (const auto& [n, s] : official_ptv3_layout(ptv3))
        layout.push_back({"feature_extractor.encoder." + n, s});
    for (const auto& [n, s] : official_overlap_layout(64))
        layout.push_back({"feature_extractor." + n, s});
    for (const auto& [n, s] : official_dit_layout(flow_preset("official")))
        layout.push_back({"flow_model." + n, s});
    std::vector<test::WriterTensor> ts;
    for (const auto& [n, s] : layout) {
        const bool count =
            n.size() > 20 && n.compare(n.size() - 20, 20, ".num_batches_tracked") == 0;
        ts.push_back({n, s, count ? "LongStorage" : "FloatStorage"});
    }
    test::PickleWriter p = test::state_dict_pickle(ts, false);
    io::AtomicFile f(path);
    test::ZipWriter z([&](const void* d, size_t n) { f.write(d, n); });
    z.add("archive/data.pkl", p.bytes.data(), p.bytes.size());
    uint64_t x = 0x2545F4914F6CDD1Dull;
    std::vector<uint8_t> buf;
    for (size_t i = 0; i < ts.size(); ++i) {
        int64_t n = 1;
        for (int64_t d : ts[i].shape) n *= d;
        const size_t esz = ts[i].storage_type == "LongStorage" ? 8 : 4;
        buf.assign(static_cast<size_t>(n) * esz, 0);
        if (esz == 4) {
            float* w = reinterpret_cast<float*>(buf.data());
            for (int64_t k = 0; k < n; ++k) {
                x ^= x << 13, x ^= x >> 7, x ^= x << 17;
                w[k] = static_cast<float>((x >> 40) * (1.0 / (1 << 24)) - 0.5) * 0.1f;
            }
        }
        z.add("archive/data/" + std::to_string(i), buf.data(), buf.size());
    }
    z.add("archive/version", "3\n", 2);
    z.finish();
    const uint64_t size = f.written();
    f.commit();
    return size;
}

struct Run {
    double ms = 0, cpu_ms = 0;  // wall; user + system CPU of the child
    long peak_kb = 0;
    bool ok = false;
};

// Runs fn in a child process; wall time of fn and the child's peak RSS.
template <class F>
Run in_child(F fn) {
    int fd[2];
    if (pipe(fd) != 0) return {};
    const pid_t pid = fork();
    if (pid == 0) {
        close(fd[0]);
        Run r;
        try {
            const double t0 = now();
            fn();
            r.ms = (now() - t0) * 1e3;
            r.ok = true;
        } catch (const std::exception& e) {
            std::fprintf(stderr, "rpf-bench ckpt: %s\n", e.what());
        }
        struct rusage ru;
        getrusage(RUSAGE_SELF, &ru);
        r.peak_kb = ru.ru_maxrss;
        r.cpu_ms = (ru.ru_utime.tv_sec + ru.ru_stime.tv_sec) * 1e3 +
                   (ru.ru_utime.tv_usec + ru.ru_stime.tv_usec) / 1e3;
        if (write(fd[1], &r, sizeof(r)) != sizeof(r)) _exit(2);
        _exit(0);
    }
    close(fd[1]);
    Run r;
    if (read(fd[0], &r, sizeof(r)) != sizeof(r)) r.ok = false;
    close(fd[0]);
    int st = 0;
    waitpid(pid, &st, 0);
    return r;
}

}  // namespace

int bench_ckpt(int argc, char** argv) {
    std::string dir = std::getenv("TMPDIR") ? std::getenv("TMPDIR") : "/tmp";
    int reps = 3;
    bool keep = false;
    for (int i = 1; i < argc; ++i) {
        std::string a = argv[i];
        if (a == "--dir" && i + 1 < argc) dir = argv[++i];
        else if (a == "--reps" && i + 1 < argc) reps = std::max(1, std::atoi(argv[++i]));
        else if (a == "--keep") keep = true;
        else {
            std::fprintf(stderr, "rpf-bench ckpt: unknown option %s\n", a.c_str());
            return 2;
        }
    }
    const std::string in = dir + "/rpf-bench-official-" + std::to_string(getpid()) + ".ckpt";
    const std::string out =
        dir + "/rpf-bench-official-" + std::to_string(getpid()) + ".safetensors";
    double t0 = now();
    const uint64_t bytes = write_official(in);
    std::printf("{\"bench\":\"ckpt\",\"case\":\"write\",\"bytes\":%llu,\"ms\":%.1f}\n",
                (unsigned long long)bytes, (now() - t0) * 1e3);
    std::fflush(stdout);

    struct Case {
        const char* name;
        std::function<void()> fn;
    };
    const std::vector<Case> cases = {
        {"read",
         [&] {  // baseline of convert_memory: the file into fresh memory
             io::ByteSource s = io::ByteSource::open_file(in);
             std::vector<uint8_t> all(s.size());
             s.read(0, all.data(), all.size());
             if (all[all.size() / 2] == 1) std::fprintf(stderr, " ");
         }},
        {"copy",
         [&] {  // baseline of convert_file: read in 8 MiB chunks, atomic write (fsync)
             io::ByteSource s = io::ByteSource::open_file(in);
             io::AtomicFile w(out);
             std::vector<uint8_t> buf(8u << 20);
             for (uint64_t off = 0; off < s.size(); off += buf.size()) {
                 const size_t n =
                     static_cast<size_t>(std::min<uint64_t>(buf.size(), s.size() - off));
                 s.read(off, buf.data(), n);
                 w.write(buf.data(), n);
             }
             w.commit();
         }},
        {"convert_file",
         [&] {
             io::TorchFile f = io::TorchFile::open(in);
             convert_to_file(f, plan_conversion(f), out);
         }},
        {"convert_file_nocrc",
         [&] {
             io::TorchFile f = io::TorchFile::open(in);
             f.set_verify_crc(false);
             convert_to_file(f, plan_conversion(f), out);
         }},
        {"convert_memory",
         [&] {
             SafeTensors st = read_checkpoint_file(in);
             if (st.tensors.size() != 176 + 486) throw Error("wrong tensor count");
         }},
    };
    std::vector<Run> best(cases.size());
    for (int r = 0; r < reps; ++r)
        for (size_t c = 0; c < cases.size(); ++c) {
            Run run = in_child(cases[c].fn);
            if (!run.ok) {
                std::fprintf(stderr, "rpf-bench ckpt: %s failed\n", cases[c].name);
                return 1;
            }
            if (r == 0 || run.ms < best[c].ms) best[c].ms = run.ms, best[c].cpu_ms = run.cpu_ms;
            best[c].peak_kb = std::max(best[c].peak_kb, run.peak_kb);
        }
    const double mb = bytes / 1e6;
    double load[1] = {0};
    getloadavg(load, 1);
    for (size_t c = 0; c < cases.size(); ++c) {
        // convert_file is compared with copy (the same reads and the same fsync'd write),
        // convert_memory and the others with read.
        const size_t base = std::string(cases[c].name).rfind("convert_file", 0) == 0 ? 1 : 0;
        std::printf(
            "{\"bench\":\"ckpt\",\"case\":\"%s\",\"bytes\":%llu,\"ms\":%.1f,\"cpu_ms\":%.1f,"
            "\"MBps\":%.0f,\"baseline\":\"%s\",\"time_vs_baseline\":%.2f,"
            "\"peak_rss_MB\":%.1f,\"peak_vs_file\":%.2f,\"reps\":%d,\"load\":%.1f}\n",
            cases[c].name, (unsigned long long)bytes, best[c].ms, best[c].cpu_ms,
            mb / (best[c].ms / 1e3), cases[base].name, best[c].ms / best[base].ms,
            best[c].peak_kb / 1024.0, best[c].peak_kb * 1024.0 / bytes, reps, load[0]);
    }
    if (!keep) {
        std::remove(in.c_str());
        std::remove(out.c_str());
    }
    return 0;
}

RPF_BENCH("ckpt", "official-size checkpoint conversion vs reading the file (time, peak memory)",
          bench_ckpt);

}  // namespace rpf::bench
