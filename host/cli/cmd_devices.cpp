// `rpf devices`: lists OpenCL platforms and devices with memory and compute units, marking the
// one rpf would pick by default (RPF_DEVICE, else first GPU, else first CPU).
#include <CLI/CLI.hpp>
#include <cstdio>

#include "host/cli/command.hpp"
#include "host/device.hpp"

namespace {
int cmd_devices(int argc, char** argv) {
    CLI::App app{"List OpenCL platforms and devices"};
    bool json = false;
    app.add_flag("--json", json, "print one JSON object");
    try {
        app.parse(argc, argv);
    } catch (const CLI::ParseError& e) {
        return app.exit(e);
    }
    auto devs = rpf::list_devices();
    if (devs.empty()) throw rpf::Error("no OpenCL device found (install pocl-opencl-icd or a GPU ICD)");
    int def = rpf::default_device_index();
    if (json) {
        std::printf("{\"default\":%d,\"devices\":[", def);
        for (size_t i = 0; i < devs.size(); ++i) {
            const auto& d = devs[i];
            std::printf("%s{\"index\":%d,\"platform\":\"%s\",\"name\":\"%s\",\"type\":\"%s\","
                        "\"global_mem_bytes\":%llu,\"compute_units\":%u}",
                        i ? "," : "", d.index, d.platform.c_str(), d.name.c_str(),
                        d.is_gpu ? "gpu" : d.is_cpu ? "cpu" : "other",
                        static_cast<unsigned long long>(d.global_mem_bytes), d.compute_units);
        }
        std::printf("]}\n");
        return 0;
    }
    std::string last_platform;
    for (const auto& d : devs) {
        if (d.platform != last_platform) {
            std::printf("platform: %s (%s)\n", d.platform.c_str(), d.platform_version.c_str());
            last_platform = d.platform;
        }
        std::printf("  [%d]%s %s  type=%s  compute_units=%u  global_mem=%.2f GiB  max_alloc=%.2f GiB"
                    "  local_mem=%llu KiB  driver=%s\n",
                    d.index, d.index == def ? "*" : " ", d.name.c_str(),
                    d.is_gpu ? "gpu" : d.is_cpu ? "cpu" : "other", d.compute_units,
                    d.global_mem_bytes / 1073741824.0, d.max_alloc_bytes / 1073741824.0,
                    static_cast<unsigned long long>(d.local_mem_bytes / 1024), d.driver_version.c_str());
    }
    std::printf("(* = default; choose with --device N or RPF_DEVICE=N)\n");
    return 0;
}
}  // namespace

RPF_COMMAND("devices", "list OpenCL platforms and devices", cmd_devices);
