// Entry point of the `rpf` tool: dispatches to the registered sub-commands and turns every
// exception into a one-line error on stderr with a non-zero exit code.
#include <algorithm>
#include <cstdio>
#include <cstring>
#include <exception>
#include <string>

#include "host/cli/command.hpp"

namespace rpf::cli {
std::vector<Command>& command_registry() {
    static std::vector<Command> registry;
    return registry;
}
}  // namespace rpf::cli

static void print_usage() {
    auto cmds = rpf::cli::command_registry();
    std::sort(cmds.begin(), cmds.end(),
              [](const auto& a, const auto& b) { return a.name < b.name; });
    std::printf(
        "rpf: Rectified Point Flow on OpenCL\n\nusage: rpf <command> [options]\n\ncommands:\n");
    for (const auto& c : cmds) std::printf("  %-12s %s\n", c.name.c_str(), c.summary.c_str());
    std::printf("\n`rpf <command> --help` describes a command's options.\n");
}

int main(int argc, char** argv) {
    if (argc < 2 || !std::strcmp(argv[1], "--help") || !std::strcmp(argv[1], "-h")) {
        print_usage();
        return argc < 2 ? 2 : 0;
    }
    const std::string name = argv[1];
    for (const auto& c : rpf::cli::command_registry()) {
        if (c.name != name) continue;
        std::string prog = "rpf " + name;
        std::vector<char*> args;
        args.push_back(prog.data());
        for (int i = 2; i < argc; ++i) args.push_back(argv[i]);
        try {
            return c.fn(static_cast<int>(args.size()), args.data());
        } catch (const std::exception& e) {
            std::fprintf(stderr, "rpf %s: error: %s\n", name.c_str(), e.what());
            return 1;
        }
    }
    std::fprintf(stderr, "rpf: unknown command '%s' (see rpf --help)\n", name.c_str());
    return 2;
}
