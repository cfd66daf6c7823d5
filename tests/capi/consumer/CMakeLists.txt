# The consumer of an installed librpf through its CMake package (tests/capi/check_install.sh).
cmake_minimum_required(VERSION 3.18)
project(rpf_consumer C)
find_package(rpf CONFIG REQUIRED)
add_executable(consumer consumer.c)
target_link_libraries(consumer PRIVATE rpf::rpf m)
