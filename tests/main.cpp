// doctest main shared by every test suite: prints the OpenCL device under test (RPF_DEVICE
// picks another) before running.
#define DOCTEST_CONFIG_IMPLEMENT
#include <doctest/doctest.h>

#include <cstdio>

#include "tests/ref_support.hpp"

int main(int argc, char** argv) {
    try {
        std::printf("rpf tests on device: %s\n", rpf::test::device().description().c_str());
    } catch (const std::exception& e) {
        std::printf("rpf tests: no OpenCL device (%s)\n", e.what());
    }
    doctest::Context ctx(argc, argv);
    return ctx.run();
}
