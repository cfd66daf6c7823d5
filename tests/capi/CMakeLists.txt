# librpf's own tests: the C API through the public headers only (test_capi links the shared
# library, nothing internal), the exported symbols, the C99 header and struct layouts, the Python
# package on PoCL, and an install into a temporary prefix used as a user would.
add_executable(test_capi test_capi.cpp)
target_include_directories(test_capi PRIVATE ${DOCTEST_INCLUDE_DIR})
target_link_libraries(test_capi PRIVATE rpf::rpf nlohmann_json::nlohmann_json Threads::Threads)
target_compile_definitions(test_capi PRIVATE RPF_CLI="$<TARGET_FILE:rpf>"
                           RPF_SHIPPED_MODEL="${CMAKE_SOURCE_DIR}/model/weights/cylinders-small.safetensors")
add_dependencies(test_capi rpf)
add_test(NAME capi COMMAND test_capi)
set_tests_properties(capi PROPERTIES TIMEOUT 600 ENVIRONMENT "RPF_WEIGHTS_DIR=")

# rpf.h is strict C99; this program prints the structs' layout for the Python mirror test.
add_executable(capi_layout layout.c)
target_link_libraries(capi_layout PRIVATE rpf::rpf)
set_target_properties(capi_layout PROPERTIES C_STANDARD 99 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF)
target_compile_options(capi_layout PRIVATE -pedantic -Werror)

add_test(NAME capi_exports COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/check_exports.sh
         $<TARGET_FILE:rpf_shared> ${RPF_ABI_VERSION})

find_program(RPF_PYTHON3 NAMES python3 PATHS /usr/bin NO_DEFAULT_PATH)
if(RPF_PYTHON3)
  add_test(NAME capi_python COMMAND ${RPF_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/test_rpfcl.py)
  set_tests_properties(capi_python PROPERTIES TIMEOUT 600 ENVIRONMENT
    "RPF_LIBRARY=$<TARGET_FILE:rpf_shared>;PYTHONPATH=${CMAKE_SOURCE_DIR}/host/capi/python;RPF_CLI=$<TARGET_FILE:rpf>;RPF_LAYOUT=$<TARGET_FILE:capi_layout>;RPF_SHIPPED_MODEL=${CMAKE_SOURCE_DIR}/model/weights/cylinders-small.safetensors")
endif()

add_test(NAME capi_install COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/check_install.sh ${CMAKE_BINARY_DIR}
         ${CMAKE_SOURCE_DIR} ${RPF_PYTHON3})
set_tests_properties(capi_install PROPERTIES TIMEOUT 600)
