# Test suites: one doctest executable per area, each file named test_<area>_*.cpp.
# tests/ref/*.cpp are double-precision CPU references, linked into tests and benchmarks only.
find_path(DOCTEST_INCLUDE_DIR doctest/doctest.h)
rpf_require(DOCTEST_INCLUDE_DIR doctest-dev)

file(GLOB RPF_REF_SRC CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/ref/*.cpp)
add_library(rpf_testref STATIC ${RPF_REF_SRC} ${CMAKE_CURRENT_SOURCE_DIR}/ref_support.cpp)
target_include_directories(rpf_testref PUBLIC ${CMAKE_SOURCE_DIR} ${DOCTEST_INCLUDE_DIR})
target_link_libraries(rpf_testref PUBLIC rpf_core Eigen3::Eigen)

foreach(area core datasets model encoder)
  file(GLOB srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_${area}_*.cpp)
  if(srcs)
    add_executable(test_${area} ${CMAKE_CURRENT_SOURCE_DIR}/main.cpp ${srcs})
    set(area_lib rpf_train)
    if(area STREQUAL "core")
      set(area_lib rpf_core)
    elseif(area STREQUAL "datasets")
      set(area_lib rpf_datasets)
    endif()
    target_link_libraries(test_${area} PRIVATE rpf_testref ${area_lib})
    target_compile_definitions(test_${area} PRIVATE RPF_TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data"
                               RPF_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
    add_test(NAME ${area} COMMAND test_${area})
    set_tests_properties(${area} PROPERTIES TIMEOUT 1200)
  endif()
endforeach()

# The dataset tests read the committed tests/data/rpf-mini; the official demo folder beside the
# checkout (../shared/data/rpf-demo), when present, is an extra: the same demo cases run on it.
get_filename_component(RPF_DEMO_DIR ${CMAKE_SOURCE_DIR}/../shared/data/rpf-demo ABSOLUTE)
if(TARGET test_datasets AND IS_DIRECTORY ${RPF_DEMO_DIR})
  add_test(NAME datasets_demo COMMAND test_datasets -tc=*demo*)
  set_tests_properties(datasets_demo PROPERTIES ENVIRONMENT RPF_DEMO_DATA=${RPF_DEMO_DIR} TIMEOUT 1200)
  message(STATUS "ctest datasets_demo: the demo cases also run on ${RPF_DEMO_DIR}")
endif()

# No OpenCL object may outlive its owner: the core suite under PoCL's refcount tracing.
if(TARGET test_core)
  add_test(NAME core_leaks COMMAND bash ${CMAKE_SOURCE_DIR}/scripts/check_leaks.sh $<TARGET_FILE:test_core>)
  set_tests_properties(core_leaks PROPERTIES TIMEOUT 1200)
endif()

# rpf convert / rpf ckpt inspect on bad and good files: exit codes, one-line errors, no output.
add_test(NAME cli_ckpt COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli_ckpt.sh $<TARGET_FILE:rpf>
         ${CMAKE_CURRENT_SOURCE_DIR}/data)
set_tests_properties(cli_ckpt PROPERTIES TIMEOUT 300)

# The layering (cmake/check_layers.cmake): rpf_base without OpenCL, host/ without model/ and
# datasets/ outside host/cli/ and host/capi/, datasets/ on rpf_base only.
string(REPLACE ";" "," rpf_base_csv "${RPF_BASE_FILES}")
add_test(NAME layers COMMAND ${CMAKE_COMMAND} -DSRC_DIR=${CMAKE_SOURCE_DIR} -DBASE=${rpf_base_csv}
         -P ${CMAKE_SOURCE_DIR}/cmake/check_layers.cmake)

# librpf: the C API, its exports, Python and install (tests/capi/).
add_subdirectory(capi)
