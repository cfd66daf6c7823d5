// Sub-command registry of the `rpf` tool. Each host/cli/cmd_*.cpp registers its commands with
// RPF_COMMAND; main.cpp dispatches on argv[1] and turns any exception into a one-line error.
#pragma once
#include <string>
#include <vector>

namespace rpf::cli {

// argv[0] is "rpf <name>"; returns the process exit code. Throwing is fine: main reports it.
using CommandFn = int (*)(int argc, char** argv);

struct Command {
    std::string name;     // e.g. "data", "train", "devices"
    std::string summary;  // one line for `rpf --help`
    CommandFn fn;
};

std::vector<Command>& command_registry();

struct CommandRegistrar {
    CommandRegistrar(const char* name, const char* summary, CommandFn fn) {
        command_registry().push_back({name, summary, fn});
    }
};

}  // namespace rpf::cli

#define RPF_CONCAT_INNER(a, b) a##b
#define RPF_CONCAT(a, b) RPF_CONCAT_INNER(a, b)
#define RPF_COMMAND(name, summary, fn) \
    static ::rpf::cli::CommandRegistrar RPF_CONCAT(rpf_command_, __LINE__)(name, summary, fn)
