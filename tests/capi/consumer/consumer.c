/* A small program that uses an installed librpf: checks the ABI, loads the shipped default
   model (rpf_model_load(NULL): found relative to the installed library), assembles two
   synthetic parts with 2 steps and prints the best pose. Built by tests/capi/check_install.sh
   through find_package(rpf CONFIG) and through pkg-config. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include <rpf/rpf.h>

#define N 200

static int fail(const char* what, rpf_status s) {
    fprintf(stderr, "consumer: %s failed: %s: %s\n", what, rpf_status_name(s), rpf_last_error());
    return 1;
}

int main(void) {
    float pts[2 * N * 3];
    int64_t sizes[2] = {N, N};
    rpf_context* ctx = NULL;
    rpf_model* model = NULL;
    rpf_result* res = NULL;
    rpf_assemble_params ap;
    float poses[2 * 16];
    rpf_status s;
    int i;
    if (rpf_abi_version() != RPF_ABI_VERSION) {
        fprintf(stderr, "consumer: ABI %u, header %d\n", rpf_abi_version(), RPF_ABI_VERSION);
        return 1;
    }
    /* two halves of a cylinder of radius 1, height 2: y < 0 and y >= 0 */
    for (i = 0; i < 2 * N; ++i) {
        double a = 6.283185307179586 * (i % N) / N, y = (i < N ? -1.0 : 0.0) + (double)(i % 17) / 17.0;
        pts[3 * i] = (float)cos(a);
        pts[3 * i + 1] = (float)y;
        pts[3 * i + 2] = (float)sin(a);
    }
    if ((s = rpf_context_create(NULL, &ctx))) return fail("rpf_context_create", s);
    if ((s = rpf_model_load(ctx, NULL, &model))) return fail("rpf_model_load(NULL)", s);
    rpf_assemble_params_init(&ap);
    ap.n_steps = 2;
    ap.seed = 7;
    if ((s = rpf_assemble(model, pts, NULL, sizes, 2, &ap, &res))) return fail("rpf_assemble", s);
    if ((s = rpf_result_get_poses(res, 0, poses))) return fail("rpf_result_get_poses", s);
    printf("%s on %s: %d hypothesis, score %.6g, part 1 t = (%.4f %.4f %.4f)\n", rpf_version_string(),
           rpf_context_device_name(ctx), rpf_result_count(res), rpf_result_score(res, 0), poses[16 + 3],
           poses[16 + 7], poses[16 + 11]);
    rpf_result_free(res);
    rpf_model_free(model);
    rpf_context_free(ctx);
    return 0;
}
