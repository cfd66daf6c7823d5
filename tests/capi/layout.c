/* Prints the C layout of rpf.h's structs as JSON (sizeof, and offsetof per field), for the
   Python test that checks rpfcl's ctypes mirrors against it. Also proves rpf.h compiles as
   strict C99 (the build uses -std=c99 -pedantic -Werror for this file). */
#include <stddef.h>
#include <stdio.h>

#include "rpf/rpf.h"

#define F(T, f) printf("%s\"%s\":%zu", first ? "" : ",", #f, offsetof(T, f)), first = 0
#define BEGIN(T) printf("%s\"%s\":{\"sizeof\":%zu,\"fields\":{", n++ ? "," : "", #T, sizeof(T)), first = 1
#define END() printf("}}")

int main(void) {
    int n = 0, first = 1;
    printf("{\"abi\":%d,", RPF_ABI_VERSION);
    printf("\"structs\":{");
    BEGIN(rpf_context_params);
    F(rpf_context_params, struct_size); F(rpf_context_params, abi_version); F(rpf_context_params, device);
    END();
    BEGIN(rpf_assemble_params);
    F(rpf_assemble_params, struct_size); F(rpf_assemble_params, n_hypotheses);
    F(rpf_assemble_params, n_steps); F(rpf_assemble_params, integrator);
    F(rpf_assemble_params, num_points); F(rpf_assemble_params, deterministic);
    F(rpf_assemble_params, seed); F(rpf_assemble_params, progress);
    F(rpf_assemble_params, user_data); F(rpf_assemble_params, noise);
    F(rpf_assemble_params, refine);
    END();
    BEGIN(rpf_device_info);
    F(rpf_device_info, struct_size); F(rpf_device_info, index); F(rpf_device_info, is_gpu);
    F(rpf_device_info, is_cpu); F(rpf_device_info, is_default); F(rpf_device_info, compute_units);
    F(rpf_device_info, global_mem_bytes); F(rpf_device_info, name); F(rpf_device_info, platform);
    END();
    BEGIN(rpf_part);
    F(rpf_part, points); F(rpf_part, normals); F(rpf_part, n_points); F(rpf_part, faces);
    F(rpf_part, n_faces);
    END();
    printf("}}\n");
    return 0;
}
