// Every RPF_* environment knob of rpf-cl in one table (name, accepted values, effect), read
// through one parser; host/README.md lists the same table (a test keeps the two equal). A knob
// is parsed when first read and again only when its value changes (tests and benchmarks setenv
// between cases); an empty value is the same as unset; a bad value throws rpf::Error naming the
// variable and what it accepts. rpf_base: no OpenCL.
#pragma once
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace rpf::env {

enum class Knob : int {
    kDevice,
    kDebug,
    kProfile,
    kClSourceDir,
    kClCacheDir,
    kGemmVariant,
    kGemmVw,
    kGemmKc,
    kGemmNc,
    kGemmA,
    kAttnQv,
    kAttnVariant,
    kSpconvFwd,
    kSpconvNtRows,
    kSpconvDx,
    kSpconvDw,
    kSpconvChunkRows,
    kSpconvRows,
    kPtv3Profile,
    kWeightsDir,
    kLibrary,
    kDemoData,
    kBenchUnsetOpenblasEnv,
    kBenchTorchPython,
    kCount
};

enum class Kind {
    kInt,     // a base-10 integer in [lo, hi]
    kChoice,  // one of the '|'-separated `values`
    kText,    // any text (a folder, a path)
};

struct KnobInfo {
    Knob knob;
    const char* name;  // "RPF_GEMM_VW"
    Kind kind;
    const char* values;  // kChoice: "8|16"; kText: what it names ("DIR"); kInt: ""
    int64_t lo, hi;      // kInt: accepted range
    const char* effect;  // one line, as host/README.md gives it
};

const std::vector<KnobInfo>& table();  // in Knob order, one entry per knob
const KnobInfo& info(Knob k);

// The value, or nullopt when unset or empty. text() takes kText and kChoice knobs (a choice is
// checked against its values); integer() takes kInt knobs.
std::optional<std::string> text(Knob k);
std::optional<int64_t> integer(Knob k);
// integer(k) when set, else `fallback`.
int64_t integer_or(Knob k, int64_t fallback);
// True when the choice knob k is set to `value` (checked: `value` must be one of its values).
bool is(Knob k, const char* value);

}  // namespace rpf::env
