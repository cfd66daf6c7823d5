# The layering of rpf-cl, checked on the sources (ctest "layers"; cmake -P, no build needed):
#   rpf_base (BASE: host/error.hpp and the files of RPF_BASE_SRC): no OpenCL header, and no
#     other header of host/, model/ or datasets/;
#   host/ (the runtime): nothing from model/ or datasets/, except the application layer
#     host/cli/ and host/capi/;
#   datasets/: nothing from model/, and from host/ only rpf_base.
# Usage: cmake -DSRC_DIR=<repo> -DBASE=host/file_io.cpp,host/strings.cpp,... -P check_layers.cmake
# (BASE: RPF_BASE_FILES of CMakeLists.txt, comma-separated). Prints each offending #include as
# file:line and fails when there is one.
string(REPLACE "," ";" BASE "${BASE}")
set(base_headers host/error.hpp)
foreach(f ${BASE})
  string(REGEX REPLACE "\\.cpp$" ".hpp" h "${f}")
  list(APPEND base_headers "${h}")
endforeach()
list(REMOVE_DUPLICATES base_headers)

set(violations 0)
function(check_file rel forbidden_regex why)
  file(STRINGS "${SRC_DIR}/${rel}" lines)
  set(n 0)
  foreach(line IN LISTS lines)
    math(EXPR n "${n} + 1")
    if(line MATCHES "^[ \t]*#[ \t]*include[ \t]*[<\"]([^>\"]+)[>\"]")
      set(inc "${CMAKE_MATCH_1}")
      if(inc MATCHES "${forbidden_regex}")
        list(FIND base_headers "${inc}" is_base)
        if(NOT (why STREQUAL "datasets" AND is_base GREATER -1))
          message("${rel}:${n}: includes ${inc} (${why} layer rule)")
          math(EXPR v "${violations} + 1")
          set(violations ${v} PARENT_SCOPE)
        endif()
      endif()
    endif()
  endforeach()
endfunction()

file(GLOB_RECURSE host_files RELATIVE "${SRC_DIR}" "${SRC_DIR}/host/*.hpp" "${SRC_DIR}/host/*.cpp" "${SRC_DIR}/host/*.h")
foreach(f ${host_files})
  list(FIND base_headers "${f}" hb)
  list(FIND BASE "${f}" cb)
  if(hb GREATER -1 OR cb GREATER -1)
    # rpf_base: only the standard library, nlohmann/json and other base headers
    file(STRINGS "${SRC_DIR}/${f}" lines)
    set(n 0)
    foreach(line IN LISTS lines)
      math(EXPR n "${n} + 1")
      if(line MATCHES "^[ \t]*#[ \t]*include[ \t]*[<\"]([^>\"]+)[>\"]")
        set(inc "${CMAKE_MATCH_1}")
        list(FIND base_headers "${inc}" ok)
        if(inc MATCHES "^(CL/|host/|model/|datasets/)" AND ok EQUAL -1)
          message("${f}:${n}: includes ${inc} (rpf_base needs no OpenCL and no other layer)")
          math(EXPR violations "${violations} + 1")
        endif()
      endif()
    endforeach()
  elseif(NOT f MATCHES "^host/(cli|capi)/")
    check_file("${f}" "^(model|datasets)/" "runtime")
  endif()
endforeach()

file(GLOB_RECURSE data_files RELATIVE "${SRC_DIR}" "${SRC_DIR}/datasets/*.hpp" "${SRC_DIR}/datasets/*.cpp")
foreach(f ${data_files})
  check_file("${f}" "^(model|host)/|^CL/" "datasets")
endforeach()

if(violations GREATER 0)
  message(FATAL_ERROR "check_layers: ${violations} include(s) break the layering (see above)")
endif()
list(LENGTH host_files nh)
list(LENGTH data_files nd)
message(STATUS "check_layers: ${nh} host/ and ${nd} datasets/ files keep the layering")
