// `rpf-bench data`: objects per second of the data pipeline (load, area sampling of N points,
// transforms; optionally overlap labels) on ONE core, and of the DataLoader with worker
// threads; baseline: the same pipeline with plain uniform sampling, in the same process.
#pragma once

namespace rpf::bench {
// Options: --data ROOT (also time the real datasets under ROOT, val split), --points N
// (default 5000), --seconds S per case (default 1.0), --workers N (loader case; default 2).
// Pipeline cases report thread CPU time per object (the one-core cost; wall_ms beside it);
// loader cases report wall time over a temporary 64-object PLY dataset.
int bench_data(int argc, char** argv);
}  // namespace rpf::bench
