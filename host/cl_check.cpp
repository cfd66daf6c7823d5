// Names of OpenCL status codes and the constructors of the OpenCL error types.
#include "host/cl_check.hpp"

namespace rpf {

const char* cl_status_name(cl_int s) {
    switch (s) {
#define RPF_CASE(x) \
    case x: return #x;
        RPF_CASE(CL_SUCCESS)
        RPF_CASE(CL_DEVICE_NOT_FOUND)
        RPF_CASE(CL_DEVICE_NOT_AVAILABLE)
        RPF_CASE(CL_COMPILER_NOT_AVAILABLE)
        RPF_CASE(CL_MEM_OBJECT_ALLOCATION_FAILURE)
        RPF_CASE(CL_OUT_OF_RESOURCES)
        RPF_CASE(CL_OUT_OF_HOST_MEMORY)
        RPF_CASE(CL_PROFILING_INFO_NOT_AVAILABLE)
        RPF_CASE(CL_MEM_COPY_OVERLAP)
        RPF_CASE(CL_IMAGE_FORMAT_MISMATCH)
        RPF_CASE(CL_IMAGE_FORMAT_NOT_SUPPORTED)
        RPF_CASE(CL_BUILD_PROGRAM_FAILURE)
        RPF_CASE(CL_MAP_FAILURE)
        RPF_CASE(CL_MISALIGNED_SUB_BUFFER_OFFSET)
        RPF_CASE(CL_COMPILE_PROGRAM_FAILURE)
        RPF_CASE(CL_LINKER_NOT_AVAILABLE)
        RPF_CASE(CL_LINK_PROGRAM_FAILURE)
        RPF_CASE(CL_INVALID_VALUE)
        RPF_CASE(CL_INVALID_DEVICE_TYPE)
        RPF_CASE(CL_INVALID_PLATFORM)
        RPF_CASE(CL_INVALID_DEVICE)
        RPF_CASE(CL_INVALID_CONTEXT)
        RPF_CASE(CL_INVALID_QUEUE_PROPERTIES)
        RPF_CASE(CL_INVALID_COMMAND_QUEUE)
        RPF_CASE(CL_INVALID_HOST_PTR)
        RPF_CASE(CL_INVALID_MEM_OBJECT)
        RPF_CASE(CL_INVALID_BINARY)
        RPF_CASE(CL_INVALID_BUILD_OPTIONS)
        RPF_CASE(CL_INVALID_PROGRAM)
        RPF_CASE(CL_INVALID_PROGRAM_EXECUTABLE)
        RPF_CASE(CL_INVALID_KERNEL_NAME)
        RPF_CASE(CL_INVALID_KERNEL_DEFINITION)
        RPF_CASE(CL_INVALID_KERNEL)
        RPF_CASE(CL_INVALID_ARG_INDEX)
        RPF_CASE(CL_INVALID_ARG_VALUE)
        RPF_CASE(CL_INVALID_ARG_SIZE)
        RPF_CASE(CL_INVALID_KERNEL_ARGS)
        RPF_CASE(CL_INVALID_WORK_DIMENSION)
        RPF_CASE(CL_INVALID_WORK_GROUP_SIZE)
        RPF_CASE(CL_INVALID_WORK_ITEM_SIZE)
        RPF_CASE(CL_INVALID_GLOBAL_OFFSET)
        RPF_CASE(CL_INVALID_EVENT_WAIT_LIST)
        RPF_CASE(CL_INVALID_EVENT)
        RPF_CASE(CL_INVALID_OPERATION)
        RPF_CASE(CL_INVALID_BUFFER_SIZE)
        RPF_CASE(CL_INVALID_GLOBAL_WORK_SIZE)
        RPF_CASE(CL_INVALID_PROPERTY)
#undef RPF_CASE
        default: return "CL_UNKNOWN_ERROR";
    }
}

ClError::ClError(cl_int s, const std::string& call, const char* file, int line)
    : Error(std::string("OpenCL error ") + cl_status_name(s) + " (" + std::to_string(s) + ") in " +
            call + " at " + file + ":" + std::to_string(line)),
      status(s) {}

ClBuildError::ClBuildError(const std::string& fam, const std::string& device,
                           const std::string& build_log)
    : Error("OpenCL kernel family '" + fam + "' failed to build for device '" + device + "':\n" +
            build_log),
      family(fam),
      log(build_log) {}

}  // namespace rpf
