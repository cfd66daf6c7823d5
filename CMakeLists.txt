# rpf-cl: Rectified Point Flow in C++ and OpenCL.
# Libraries: rpf_base (errors, files, safetensors: no OpenCL), rpf_core (host/ + embedded
# cl_kernels/), rpf_datasets (datasets/), rpf_model (model/).
# Executables: rpf (CLI), rpf-bench (benchmarks), test_* (doctest suites registered with ctest).
cmake_minimum_required(VERSION 3.18)
project(rpf_cl LANGUAGES C CXX VERSION 0.1.0)

option(RPF_BUILD_TESTS "Build the doctest suites" ON)
option(RPF_BUILD_BENCH "Build rpf-bench (needs OpenBLAS)" ON)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
add_compile_options(-Wall -Wextra)

# ---- dependencies (each fails with a clear message naming the Debian package) ----
macro(rpf_require found pkg)
  if(NOT ${found})
    message(FATAL_ERROR "rpf-cl: missing dependency '${pkg}'. Run: bash scripts/setup.sh (or apt-get install ${pkg})")
  endif()
endmacro()

find_package(PkgConfig)
rpf_require(PKG_CONFIG_FOUND pkg-config)
find_package(OpenCL)
rpf_require(OpenCL_FOUND "ocl-icd-opencl-dev opencl-headers")
find_package(Eigen3 3.3 NO_MODULE)
rpf_require(Eigen3_FOUND libeigen3-dev)
find_package(OpenMesh QUIET)
if(NOT OpenMesh_FOUND)
  find_library(OPENMESH_CORE_LIB OpenMeshCore)
  find_path(OPENMESH_INCLUDE_DIR OpenMesh/Core/Mesh/TriMesh_ArrayKernelT.hh)
  rpf_require(OPENMESH_CORE_LIB libopenmesh-dev)
  add_library(OpenMeshCore UNKNOWN IMPORTED)
  set_target_properties(OpenMeshCore PROPERTIES IMPORTED_LOCATION ${OPENMESH_CORE_LIB}
                        INTERFACE_INCLUDE_DIRECTORIES ${OPENMESH_INCLUDE_DIR})
endif()
pkg_check_modules(FLANN flann)
rpf_require(FLANN_FOUND libflann-dev)
pkg_check_modules(LZ4 liblz4)
rpf_require(LZ4_FOUND liblz4-dev)
set(HDF5_PREFER_PARALLEL OFF)
find_package(HDF5 COMPONENTS C)
rpf_require(HDF5_FOUND libhdf5-dev)
find_package(nlohmann_json 3)
rpf_require(nlohmann_json_FOUND nlohmann-json3-dev)
find_path(CLI11_INCLUDE_DIR CLI/CLI.hpp)
rpf_require(CLI11_INCLUDE_DIR libcli11-dev)
find_package(Threads REQUIRED)

# ---- OpenCL sources embedded at build time (RPF_CL_SOURCE_DIR overrides at run time) ----
file(GLOB RPF_CL_FILES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/cl_kernels/*.cl ${CMAKE_SOURCE_DIR}/cl_kernels/*.clh)
set(RPF_EMBED_CPP ${CMAKE_BINARY_DIR}/generated/cl_sources.cpp)
add_custom_command(
  OUTPUT ${RPF_EMBED_CPP}
  COMMAND ${CMAKE_COMMAND} -DOUT=${RPF_EMBED_CPP} -DSRC_DIR=${CMAKE_SOURCE_DIR}/cl_kernels
          -P ${CMAKE_SOURCE_DIR}/cmake/embed_cl.cmake
  DEPENDS ${RPF_CL_FILES} ${CMAKE_SOURCE_DIR}/cmake/embed_cl.cmake
  COMMENT "Embedding OpenCL kernels")

# ---- rpf_base: what every layer shares without OpenCL (rpf::Error in host/error.hpp, the RPF_*
# knobs, atomic file writes, list parsing, the progress bar, safetensors); rpf_datasets links it ----
set(RPF_BASE_FILES host/env.cpp host/file_io.cpp host/progress.cpp host/safetensors.cpp
                   host/strings.cpp)
list(TRANSFORM RPF_BASE_FILES PREPEND ${CMAKE_SOURCE_DIR}/ OUTPUT_VARIABLE RPF_BASE_SRC)
add_library(rpf_base STATIC ${RPF_BASE_SRC})
target_include_directories(rpf_base PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(rpf_base PUBLIC nlohmann_json::nlohmann_json)

# ---- rpf_core: devices, buffers, program cache, tensors, autograd, ops ----
file(GLOB RPF_CORE_SRC CONFIGURE_DEPENDS host/*.cpp host/ops/*.cpp)
list(REMOVE_ITEM RPF_CORE_SRC ${RPF_BASE_SRC})
add_library(rpf_core STATIC ${RPF_CORE_SRC} ${RPF_EMBED_CPP})
target_include_directories(rpf_core PUBLIC ${CMAKE_SOURCE_DIR})
target_compile_definitions(rpf_core PUBLIC CL_TARGET_OPENCL_VERSION=120 CL_USE_DEPRECATED_OPENCL_1_2_APIS)
target_link_libraries(rpf_core PUBLIC rpf_base OpenCL::OpenCL Threads::Threads nlohmann_json::nlohmann_json)

# ---- rpf_datasets: meshes, sampling, part data, overlap labels, generators ----
file(GLOB_RECURSE RPF_DATASETS_SRC CONFIGURE_DEPENDS datasets/*.cpp)
add_library(rpf_datasets STATIC ${RPF_DATASETS_SRC})
target_include_directories(rpf_datasets PUBLIC ${CMAKE_SOURCE_DIR} ${FLANN_INCLUDE_DIRS} ${HDF5_INCLUDE_DIRS})
target_link_libraries(rpf_datasets PUBLIC rpf_base Eigen3::Eigen ${FLANN_LINK_LIBRARIES} ${LZ4_LINK_LIBRARIES}
                      ${HDF5_C_LIBRARIES} Threads::Threads nlohmann_json::nlohmann_json)
if(TARGET OpenMeshCore)
  target_link_libraries(rpf_datasets PUBLIC OpenMeshCore)
endif()
target_compile_definitions(rpf_datasets PUBLIC _USE_MATH_DEFINES)
# OpenMesh 9's PropertyT<VectorT>::push_back trips GCC 12's -Wmaybe-uninitialized when inlined
# (a false positive inside the library's headers); silence it for the one file that uses them.
set_source_files_properties(datasets/mesh_io.cpp PROPERTIES COMPILE_OPTIONS -Wno-maybe-uninitialized)

# ---- rpf_model: encoders, flow model, sampler, pose recovery, metrics ----
file(GLOB_RECURSE RPF_MODEL_SRC CONFIGURE_DEPENDS model/*.cpp)
add_library(rpf_model STATIC ${RPF_MODEL_SRC})
target_link_libraries(rpf_model PUBLIC rpf_core rpf_datasets Eigen3::Eigen)

# ---- the command-line tool ----
file(GLOB RPF_CLI_SRC CONFIGURE_DEPENDS host/cli/*.cpp)
add_executable(rpf ${RPF_CLI_SRC})
target_include_directories(rpf PRIVATE ${CLI11_INCLUDE_DIR})
target_link_libraries(rpf PRIVATE rpf_model)

if(RPF_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(RPF_BUILD_BENCH)
  add_subdirectory(bench)
endif()
