// `rpf-bench attention`: varlen multi-head attention (ops::attention_fwd / attention_bwd) on
// the RPF shapes against a straightforward OpenBLAS attention in the same process; one JSON
// line per case and pass.
#pragma once

namespace rpf::bench {
// Options: --case global|part|ptv3-h2|ptv3-h32 (repeatable; default all four), --pass fwd|bwd
// (default both), --reps N (default 3), --device N. Returns 0 on success, 1 if a result
// disagrees with the baseline.
int bench_attention(int argc, char** argv);
}  // namespace rpf::bench
