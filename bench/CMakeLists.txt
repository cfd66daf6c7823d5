# rpf-bench: JSON-lines benchmarks; the baselines (OpenBLAS, PyTorch) run in the same process/run.
pkg_check_modules(OPENBLAS openblas)
rpf_require(OPENBLAS_FOUND libopenblas-dev)
file(GLOB RPF_BENCH_SRC CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_executable(rpf-bench ${RPF_BENCH_SRC})
target_include_directories(rpf-bench PRIVATE ${OPENBLAS_INCLUDE_DIRS})
target_link_libraries(rpf-bench PRIVATE rpf_train rpf::rpf ${OPENBLAS_LINK_LIBRARIES} ${CMAKE_DL_LIBS})
target_compile_definitions(rpf-bench PRIVATE RPF_SOURCE_DIR="${CMAKE_SOURCE_DIR}"
                           RPF_LIBRARY_FILE="$<TARGET_FILE:rpf_shared>")
set_target_properties(rpf-bench PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
