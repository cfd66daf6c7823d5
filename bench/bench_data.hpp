// `rpf-bench data`: objects per second of the data pipeline (load, area sampling of N points,
// transforms; optionally overlap labels) on ONE core, and of the DataLoader with worker
// threads; baseline: the same pipeline with plain uniform sampling, in the same process.
#pragma once

namespace rpf::bench {
// Options: --data ROOT (also time the real datasets under ROOT, val split), --points N
// (default 5000), --seconds S per case (default 1.0), --workers N (loader case; default 2).
int bench_data(int argc, char** argv);
}  // namespace rpf::bench
