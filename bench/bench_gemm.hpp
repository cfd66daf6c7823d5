// `rpf-bench gemm`: the DiT GEMM shapes (linear layers, x (M, K) @ W (N, K)^T) on the device
// against OpenBLAS cblas_sgemm in the same process; one JSON line per case.
#pragma once

namespace rpf::bench {
// Options: --case MxKxN (repeatable; default: the six DiT shapes), --pass fwd|bwd|all
// (default fwd; bwd times linear_bwd: dx and dW), --reps N (default 5),
// --device N. Returns 0 on success, 1 if a result disagrees with OpenBLAS.
int bench_gemm(int argc, char** argv);
}  // namespace rpf::bench
