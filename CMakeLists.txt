# rpf-cl: Rectified Point Flow in C++ and OpenCL.
# Libraries: rpf_base (errors, files, safetensors: no OpenCL), rpf_core (host/ + embedded
# cl_kernels/), rpf_data + rpf_datasets (datasets/), rpf_model + rpf_train (model/); librpf
# (host/capi/, shared, C API).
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
# Everything is built hidden: librpf exports only the rpf_* C API (plus its version script).
set(CMAKE_C_VISIBILITY_PRESET hidden)
set(CMAKE_CXX_VISIBILITY_PRESET hidden)
set(CMAKE_VISIBILITY_INLINES_HIDDEN ON)
include(GNUInstallDirs)
# The C ABI version (rpf.h's RPF_ABI_VERSION): librpf's SOVERSION, separate from the project's.
file(STRINGS ${CMAKE_SOURCE_DIR}/host/capi/rpf/rpf.h RPF_ABI_LINE REGEX "^#define RPF_ABI_VERSION [0-9]+")
string(REGEX REPLACE "^#define RPF_ABI_VERSION ([0-9]+).*" "\\1" RPF_ABI_VERSION "${RPF_ABI_LINE}")
# Build tree laid out as the install tree: build/rpf, build/lib/librpf.so*, build/share/rpf/.
set(CMAKE_LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)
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
find_package(ZLIB)
rpf_require(ZLIB_FOUND zlib1g-dev)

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
# knobs, atomic file writes, list parsing, the progress bar, safetensors, the file formats of
# host/io: ZIP, pickle, torch.save); rpf_datasets links it ----
set(RPF_BASE_FILES host/env.cpp host/file_io.cpp host/progress.cpp host/safetensors.cpp
    host/strings.cpp host/io/byte_source.cpp host/io/pickle.cpp host/io/torch_file.cpp
    host/io/zip.cpp)
list(TRANSFORM RPF_BASE_FILES PREPEND ${CMAKE_SOURCE_DIR}/ OUTPUT_VARIABLE RPF_BASE_SRC)
add_library(rpf_base STATIC ${RPF_BASE_SRC})
target_include_directories(rpf_base PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(rpf_base PUBLIC nlohmann_json::nlohmann_json ZLIB::ZLIB)

# ---- rpf_core: devices, buffers, program cache, tensors, autograd, ops ----
file(GLOB RPF_CORE_SRC CONFIGURE_DEPENDS host/*.cpp host/ops/*.cpp)
list(REMOVE_ITEM RPF_CORE_SRC ${RPF_BASE_SRC})
add_library(rpf_core STATIC ${RPF_CORE_SRC} ${RPF_EMBED_CPP})
target_include_directories(rpf_core PUBLIC ${CMAKE_SOURCE_DIR})
target_compile_definitions(rpf_core PUBLIC CL_TARGET_OPENCL_VERSION=120 CL_USE_DEPRECATED_OPENCL_1_2_APIS)
target_link_libraries(rpf_core PUBLIC rpf_base OpenCL::OpenCL Threads::Threads nlohmann_json::nlohmann_json)

# ---- rpf_data: the sampling pipeline, part types, collate (no file formats, no FLANN) ----
# Inference (librpf) links this part of datasets/ only; the readers, writers, loaders and overlap
# labels (HDF5, OpenMesh, FLANN, LZ4) are rpf_datasets, which training and the CLI link.
set(RPF_DATA_SRC datasets/common.cpp datasets/pipeline.cpp datasets/batch.cpp datasets/normals.cpp)
list(TRANSFORM RPF_DATA_SRC PREPEND ${CMAKE_SOURCE_DIR}/)
add_library(rpf_data STATIC ${RPF_DATA_SRC})
target_include_directories(rpf_data PUBLIC ${CMAKE_SOURCE_DIR})
target_compile_definitions(rpf_data PUBLIC _USE_MATH_DEFINES)
target_link_libraries(rpf_data PUBLIC rpf_base Eigen3::Eigen)

# ---- rpf_datasets: meshes, part data, datasets, loader, overlap labels, generators ----
file(GLOB_RECURSE RPF_DATASETS_SRC CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/datasets/*.cpp)
list(REMOVE_ITEM RPF_DATASETS_SRC ${RPF_DATA_SRC})
add_library(rpf_datasets STATIC ${RPF_DATASETS_SRC})
target_include_directories(rpf_datasets PUBLIC ${CMAKE_SOURCE_DIR} ${FLANN_INCLUDE_DIRS} ${HDF5_INCLUDE_DIRS})
target_link_libraries(rpf_datasets PUBLIC rpf_data rpf_base Eigen3::Eigen ${FLANN_LINK_LIBRARIES} ${LZ4_LINK_LIBRARIES}
                      ${HDF5_C_LIBRARIES} Threads::Threads nlohmann_json::nlohmann_json)
if(TARGET OpenMeshCore)
  target_link_libraries(rpf_datasets PUBLIC OpenMeshCore)
endif()
# OpenMesh 9's PropertyT<VectorT>::push_back trips GCC 12's -Wmaybe-uninitialized when inlined
# (a false positive inside the library's headers); silence it for the one file that uses them.
set_source_files_properties(datasets/mesh_io.cpp PROPERTIES COMPILE_OPTIONS -Wno-maybe-uninitialized)

# ---- rpf_model: encoders, flow model, sampler, inference pipeline, checkpoints ----
# model/train/ and model/eval/ (training loops, metrics: they read datasets) are rpf_train.
file(GLOB_RECURSE RPF_MODEL_SRC CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/model/*.cpp)
set(RPF_TRAIN_SRC ${RPF_MODEL_SRC})
list(FILTER RPF_MODEL_SRC EXCLUDE REGEX "/model/(train|eval)/")
list(FILTER RPF_TRAIN_SRC INCLUDE REGEX "/model/(train|eval)/")
add_library(rpf_model STATIC ${RPF_MODEL_SRC})
target_link_libraries(rpf_model PUBLIC rpf_core rpf_data Eigen3::Eigen)

# ---- rpf_train: training loops, BN recalibration, metrics ----
add_library(rpf_train STATIC ${RPF_TRAIN_SRC})
target_link_libraries(rpf_train PUBLIC rpf_model rpf_datasets)

# ---- librpf: the C API (host/capi/) as one shared library, target rpf::rpf ----
# Built from the static libraries above, which stay private: only rpf_* symbols are exported
# (hidden visibility plus a version script), so a host's own Eigen, JSON or OpenCL wrappers never
# clash; kernels are embedded (rpf_core), so the library is relocatable.
file(GLOB RPF_CAPI_SRC CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/host/capi/*.cpp)
add_library(rpf_shared SHARED ${RPF_CAPI_SRC})
add_library(rpf::rpf ALIAS rpf_shared)
target_include_directories(rpf_shared PUBLIC $<BUILD_INTERFACE:${CMAKE_SOURCE_DIR}/host/capi>
                                             $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
file(RELATIVE_PATH RPF_LIB_TO_DATA /${CMAKE_INSTALL_LIBDIR} /${CMAKE_INSTALL_DATADIR}/rpf)
target_compile_definitions(rpf_shared PRIVATE RPF_PROJECT_VERSION="${PROJECT_VERSION}"
                           RPF_LIB_TO_DATA="${RPF_LIB_TO_DATA}")
target_link_libraries(rpf_shared PRIVATE rpf_model ${CMAKE_DL_LIBS})
target_link_options(rpf_shared PRIVATE -Wl,--version-script=${CMAKE_SOURCE_DIR}/host/capi/rpf.map
                    -Wl,--no-undefined -Wl,--exclude-libs,ALL)
set_target_properties(rpf_shared PROPERTIES OUTPUT_NAME rpf EXPORT_NAME rpf
                      SOVERSION ${RPF_ABI_VERSION} VERSION ${RPF_ABI_VERSION}
                      LINK_DEPENDS ${CMAKE_SOURCE_DIR}/host/capi/rpf.map)

# The shipped models, where the library and the CLI look for them (build/share/rpf as installed).
file(GLOB RPF_SHIPPED_MODELS CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/model/weights/*.safetensors)
foreach(m ${RPF_SHIPPED_MODELS})
  get_filename_component(mname ${m} NAME)
  configure_file(${m} ${CMAKE_BINARY_DIR}/share/rpf/${mname} COPYONLY)
endforeach()

# ---- the command-line tool ----
# `rpf assemble` and `rpf register` go through librpf (rpf/rpf.hpp); training links the static
# libraries. The preview PNGs use libpng.
find_package(PNG)
rpf_require(PNG_FOUND libpng-dev)
file(GLOB RPF_CLI_SRC CONFIGURE_DEPENDS host/cli/*.cpp)
add_executable(rpf ${RPF_CLI_SRC})
target_include_directories(rpf PRIVATE ${CLI11_INCLUDE_DIR})
target_link_libraries(rpf PRIVATE rpf::rpf rpf_train PNG::PNG)
set_target_properties(rpf PROPERTIES INSTALL_RPATH "$ORIGIN/../${CMAKE_INSTALL_LIBDIR}")

# ---- install: bin/rpf, include/rpf/, lib*/librpf.so*, lib*/cmake/rpf/, lib*/pkgconfig/rpf.pc,
# share/rpf/ (models), lib/python3/dist-packages/rpfcl/ ----
install(TARGETS rpf RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(TARGETS rpf_shared EXPORT rpfTargets
        LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
        INCLUDES DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(FILES host/capi/rpf/rpf.h host/capi/rpf/rpf.hpp DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/rpf)
install(FILES ${RPF_SHIPPED_MODELS} DESTINATION ${CMAKE_INSTALL_DATADIR}/rpf)
set(RPF_CMAKE_DIR ${CMAKE_INSTALL_LIBDIR}/cmake/rpf)
install(EXPORT rpfTargets NAMESPACE rpf:: DESTINATION ${RPF_CMAKE_DIR})
include(CMakePackageConfigHelpers)
configure_package_config_file(cmake/rpfConfig.cmake.in ${CMAKE_BINARY_DIR}/rpfConfig.cmake
                              INSTALL_DESTINATION ${RPF_CMAKE_DIR})
write_basic_package_version_file(${CMAKE_BINARY_DIR}/rpfConfigVersion.cmake
                                 VERSION ${PROJECT_VERSION} COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_BINARY_DIR}/rpfConfig.cmake ${CMAKE_BINARY_DIR}/rpfConfigVersion.cmake
        DESTINATION ${RPF_CMAKE_DIR})
# rpf.pc, relocatable: prefix from the .pc file's own folder
file(RELATIVE_PATH RPF_PC_TO_PREFIX /${CMAKE_INSTALL_LIBDIR}/pkgconfig /)
string(REGEX REPLACE "/$" "" RPF_PC_TO_PREFIX "${RPF_PC_TO_PREFIX}")
configure_file(cmake/rpf.pc.in ${CMAKE_BINARY_DIR}/rpf.pc @ONLY)
install(FILES ${CMAKE_BINARY_DIR}/rpf.pc DESTINATION ${CMAKE_INSTALL_LIBDIR}/pkgconfig)
# Python: the package as it is, plus where librpf lies relative to it
set(RPF_PY_DIR lib/python3/dist-packages/rpfcl)
file(RELATIVE_PATH RPF_PY_TO_LIB /${RPF_PY_DIR} /${CMAKE_INSTALL_LIBDIR})
configure_file(cmake/rpfcl_install.py.in ${CMAKE_BINARY_DIR}/rpfcl/_install.py @ONLY)
file(GLOB RPF_PY_SRC CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/host/capi/python/rpfcl/*.py)
install(FILES ${RPF_PY_SRC} ${CMAKE_BINARY_DIR}/rpfcl/_install.py DESTINATION ${RPF_PY_DIR})

if(RPF_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(RPF_BUILD_BENCH)
  add_subdirectory(bench)
endif()
