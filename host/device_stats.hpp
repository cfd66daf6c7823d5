// Process-wide time spent building or loading OpenCL programs (Device::build_program, every
// device and thread together): what a first call pays for programs, beside the kernel variants
// PoCL compiles or loads at first launch (Device::new_launch_variants).
#pragma once

namespace rpf {

double program_build_ms_total();  // wall milliseconds so far

}  // namespace rpf
