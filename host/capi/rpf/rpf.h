/* rpf.h: the C API of librpf (rpf-cl), Rectified Point Flow on OpenCL.
 *
 * Poses of rigid parts from their points: multi-part shape assembly (rpf_assemble) and pairwise
 * registration (rpf_register), with the same pipeline as the `rpf` command-line tool, plus the
 * pieces for tools that drive their own sampler (rpf_encode, rpf_velocity, rpf_fit_poses).
 * C99; link with -lrpf (pkg-config rpf, or CMake: find_package(rpf CONFIG), target rpf::rpf).
 *
 * Conventions
 *   - Points are float32, row-major (n, 3), in the caller's units and frame. Normals, where
 *     given, are (n, 3) unit vectors of the same points.
 *   - A pose is a row-major 4x4 float matrix T with x' = T x (column vectors): rows 0..2 are
 *     [R | t], row 3 is [0 0 0 1], in the caller's units. rpf_assemble's poses map each part
 *     from its own frame into one common assembled frame (as `rpf assemble` writes poses.json).
 *   - Every function that can fail returns an rpf_status; RPF_OK (0) is success. On failure the
 *     outputs are untouched (or NULL for handles) and rpf_last_error() says what went wrong,
 *     naming the argument, the part or the file. No exception, exit() or abort() crosses this
 *     API: every entry point catches everything.
 *   - Parameter structs start with uint32_t struct_size and are filled with defaults by their
 *     *_init function before the caller changes fields; a struct from a newer header than the
 *     library (larger struct_size) is refused with RPF_ERR_ABI_MISMATCH, one from an older
 *     header (smaller) gets the library's defaults for the fields it lacks.
 *   - Handles are opaque; every *_free accepts NULL.
 *
 * Thread safety
 *   - rpf_last_error() is per thread: each thread sees the message of its own last failure.
 *   - Contexts are independent: calls on different contexts may run in parallel threads.
 *   - Calls on one context (and on the models, results and latents made from it) are
 *     serialized by the library: a lock per context, so two threads may share one, but they
 *     take turns.
 *   - A model is immutable after rpf_model_load (per-call options live in the params); results
 *     and latents are read-only except through the functions that take them.
 *   - Progress callbacks run on the calling thread, inside the call.
 */
#ifndef RPF_RPF_H
#define RPF_RPF_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#if defined(_WIN32)
#define RPF_API
#elif defined(RPF_BUILDING_LIBRARY)
#define RPF_API __attribute__((visibility("default")))
#else
#define RPF_API
#endif

/* The ABI of this header; bumped on any incompatible change (it is the SOVERSION of librpf). */
#define RPF_ABI_VERSION 1

/* ---- statuses ---------------------------------------------------------------------------- */
typedef int32_t rpf_status;
#define RPF_OK 0
#define RPF_ERR_INVALID_ARGUMENT                            \
    1 /* a NULL pointer, a count or option out of range, an \
         uninitialised parameter struct (struct_size 0) */
#define RPF_ERR_BAD_INPUT                                                                \
    2                           /* the points: fewer than 2 or more parts than the model \
                                   takes, an empty part, NaN/Inf, zero extent, bad faces */
#define RPF_ERR_NOT_FOUND 3     /* a file that does not exist (the model, the default model) */
#define RPF_ERR_BAD_MODEL 4     /* a model file that is corrupt or not a flow model */
#define RPF_ERR_DEVICE 5        /* OpenCL: no device, a failed call or kernel build */
#define RPF_ERR_OUT_OF_MEMORY 6 /* host or device memory */
#define RPF_ERR_ABI_MISMATCH 7  /* the caller was built against another rpf.h ABI */
#define RPF_ERR_ABORTED 8       /* the progress callback asked to stop */
#define RPF_ERR_INTERNAL 9      /* anything else: a bug, please report it */

/* "RPF_OK", "RPF_ERR_BAD_INPUT", ...; "RPF_ERR_UNKNOWN" for other values. Never NULL. */
RPF_API const char* rpf_status_name(rpf_status status);

/* ---- versions and errors ----------------------------------------------------------------- */
RPF_API uint32_t rpf_abi_version(void);       /* == RPF_ABI_VERSION of the library's header */
RPF_API const char* rpf_version_string(void); /* "rpf-cl 0.1.0 (ABI 1)" */
/* This thread's last failure message ("" when none yet). Never NULL; valid until this thread's
   next failing call. */
RPF_API const char* rpf_last_error(void);

/* ---- devices ----------------------------------------------------------------------------- */
typedef struct rpf_device_info {
    uint32_t struct_size; /* set by the caller: sizeof(rpf_device_info) */
    int32_t index;        /* as rpf_context_params.device takes it */
    int32_t is_gpu, is_cpu;
    int32_t is_default; /* the device a context with .device = -1 uses */
    uint32_t compute_units;
    uint64_t global_mem_bytes;
    char name[128]; /* NUL-terminated, truncated if longer */
    char platform[128];
} rpf_device_info;
/* The number of OpenCL devices (0 when there is no platform: not an error). */
RPF_API rpf_status rpf_device_count(int32_t* count);
RPF_API rpf_status rpf_device_get_info(int32_t index, rpf_device_info* info);

/* ---- contexts: one OpenCL device with its queue, kernels and buffers ----------------------- */
typedef struct rpf_context rpf_context;
typedef struct rpf_model rpf_model;
typedef struct rpf_result rpf_result;
typedef struct rpf_latent rpf_latent;

typedef struct rpf_context_params {
    uint32_t struct_size;
    uint32_t abi_version; /* RPF_ABI_VERSION of the caller's header (set by the init macro) */
    int32_t device;       /* -1: as the CLI picks (RPF_DEVICE, else the first GPU, else
                             the first CPU); else an index of rpf_device_get_info */
} rpf_context_params;

RPF_API void rpf_context_params_init_v(rpf_context_params* p, uint32_t struct_size,
                                       uint32_t abi_version);
/* Fills *p with the defaults (device = -1) for the caller's header. */
#define rpf_context_params_init(p) \
    rpf_context_params_init_v((p), (uint32_t)sizeof(*(p)), RPF_ABI_VERSION)

/* params NULL: the defaults. RPF_ERR_ABI_MISMATCH when params->abi_version differs from the
   library's; RPF_ERR_DEVICE when the device cannot be opened. */
RPF_API rpf_status rpf_context_create(const rpf_context_params* params, rpf_context** out);
/* Frees the context; its models, results and latents must be freed first. */
RPF_API void rpf_context_free(rpf_context* ctx);
/* "name (platform, driver)" of the context's device; never NULL. */
RPF_API const char* rpf_context_device_name(const rpf_context* ctx);

/* ---- models ------------------------------------------------------------------------------ */
#define RPF_TASK_ASSEMBLY 0     /* multi-part shape assembly: cylinders-small.safetensors */
#define RPF_TASK_REGISTRATION 1 /* pairwise registration: pairs-small.safetensors */

/* path: a .safetensors file written by `rpf train`, or an official .ckpt; NULL: the shipped
   default assembly model, looked up in $RPF_WEIGHTS_DIR, then <librpf's folder>/../share/rpf
   (installed, and the build tree). RPF_ERR_NOT_FOUND: no such file; RPF_ERR_BAD_MODEL: not
   readable or not a flow model. */
RPF_API rpf_status rpf_model_load(rpf_context* ctx, const char* path, rpf_model** out);
/* The shipped default model of a task (RPF_TASK_*): its path into buf (NUL-terminated, at most
   size bytes); RPF_ERR_NOT_FOUND naming the file when it is not installed, RPF_ERR_INVALID_ARGUMENT
   when buf is too small. */
RPF_API rpf_status rpf_default_model_path(int32_t task, char* buf, size_t size);
RPF_API void rpf_model_free(rpf_model* model);
/* Points per object the model samples by default (what it was trained with). */
RPF_API int32_t rpf_model_num_points(const rpf_model* model);
/* The most parts one call takes (64). */
RPF_API int32_t rpf_model_max_parts(const rpf_model* model);
/* 1 if the model was trained anchor-free (the official default), 0 if anchor-fixed. */
RPF_API int32_t rpf_model_anchor_free(const rpf_model* model);
/* The task in the model's metadata: "assembly", "registration", or "" when it does not say. */
RPF_API const char* rpf_model_task(const rpf_model* model);

/* ---- assembly and registration ----------------------------------------------------------- */
/* Called after every flow-model call with (done, total) calls; return non-zero to stop: the
   call then fails with RPF_ERR_ABORTED. Runs on the calling thread. */
typedef int32_t (*rpf_progress_fn)(int64_t done, int64_t total, void* user_data);

#define RPF_INTEGRATOR_EULER 0
#define RPF_INTEGRATOR_RK2 1 /* Heun */
#define RPF_INTEGRATOR_RK4 2

typedef struct rpf_assemble_params {
    uint32_t struct_size;
    int32_t n_hypotheses;     /* K generations, ranked best first (default 1) */
    int32_t n_steps;          /* ODE steps (default 50, the official value) */
    int32_t integrator;       /* RPF_INTEGRATOR_* (default Euler) */
    int32_t num_points;       /* points sampled over all parts; 0: the model's (default) */
    int32_t deterministic;    /* PTv3 encoders: 1 = serialization orders unshuffled (default 0) */
    uint64_t seed;            /* every random draw: sampling, noise, order shuffle (default 0) */
    rpf_progress_fn progress; /* NULL: none (default) */
    void* user_data;          /* passed to progress */
    /* Optional initial noise x_1 (n_hypotheses x N x 3 floats, model frame, N = the points the
       call samples: num_points or rpf_model_num_points); NULL: drawn from seed (default). */
    const float* noise;
    /* Registration: 1 = refine every hypothesis by point-to-plane ICP on the full parts before
       ranking (default 0). */
    int32_t refine;
} rpf_assemble_params;

RPF_API void rpf_assemble_params_init_v(rpf_assemble_params* p, uint32_t struct_size);
#define rpf_assemble_params_init(p) rpf_assemble_params_init_v((p), (uint32_t)sizeof(*(p)))

/* points: the parts' points concatenated (sum(part_sizes) x 3); normals: the same shape or
   NULL; part_sizes[n_parts] > 0; 2 <= n_parts <= rpf_model_max_parts. params NULL: defaults. */
RPF_API rpf_status rpf_assemble(rpf_model* model, const float* points, const float* normals,
                                const int64_t* part_sizes, int32_t n_parts,
                                const rpf_assemble_params* params, rpf_result** out);

/* One part given as a mesh or as points (a fixed layout, part of the ABI). With triangles the
   part's surface is sampled in proportion to its area, as `rpf assemble` does with mesh files;
   if any part has no faces, all are sampled as point sets (the official rule). */
typedef struct rpf_part {
    const float* points;  /* n_points x 3 (the vertices of a mesh) */
    const float* normals; /* n_points x 3 or NULL */
    int64_t n_points;
    const int32_t* faces; /* n_faces x 3 vertex indices into this part's points, or NULL */
    int64_t n_faces;
} rpf_part;
RPF_API rpf_status rpf_assemble_parts(rpf_model* model, const rpf_part* parts, int32_t n_parts,
                                      const rpf_assemble_params* params, rpf_result** out);

/* Pairwise registration: the target is the anchor and the source is posed against it.
   T_target_source (row-major 4x4) maps the source points into the target's frame. all (may be
   NULL): every hypothesis, best first, each with 2 poses: [0] = T_target_source, [1] = identity
   (the target's frame). */
RPF_API rpf_status rpf_register(rpf_model* model, const float* src, int64_t n_src, const float* tgt,
                                int64_t n_tgt, const rpf_assemble_params* params,
                                float T_target_source[16], rpf_result** all);
RPF_API rpf_status rpf_register_parts(rpf_model* model, const rpf_part* source,
                                      const rpf_part* target, const rpf_assemble_params* params,
                                      float T_target_source[16], rpf_result** all);

/* ---- results ----------------------------------------------------------------------------- */
RPF_API int32_t rpf_result_count(const rpf_result* r);   /* hypotheses, best first; 0 if NULL */
RPF_API int32_t rpf_result_n_parts(const rpf_result* r); /* 0 if NULL */
/* Hypothesis k's score: the point-weighted RMS of the per-part rigid-fit residuals, in the
   caller's units; lower is better (assembly results are ranked by it). NaN if r is NULL or k is
   out of range. */
RPF_API double rpf_result_score(const rpf_result* r, int32_t k);
/* Registration results: hypothesis k's overlap, the share of source points that have a target
   point within 2 % of the target's bounding-box diagonal (higher is better; registrations are
   ranked by it). NaN for assembly results, NULL or k out of range. */
RPF_API double rpf_result_overlap(const rpf_result* r, int32_t k);
/* Hypothesis k's poses: n_parts row-major 4x4 matrices (out: n_parts x 16 floats). */
RPF_API rpf_status rpf_result_get_poses(const rpf_result* r, int32_t k, float* out);
/* The same in double precision. */
RPF_API rpf_status rpf_result_get_poses_f64(const rpf_result* r, int32_t k, double* out);
/* Points per object the model saw. */
RPF_API int32_t rpf_result_num_points(const rpf_result* r);
/* Warnings for the user (e.g. a model trained for another task); valid while r lives. */
RPF_API int32_t rpf_result_warning_count(const rpf_result* r);
RPF_API const char* rpf_result_warning(const rpf_result* r, int32_t i); /* NULL if out of range */
RPF_API void rpf_result_free(rpf_result* r);

/* ---- for tools that drive their own sampler ---------------------------------------------- */
/* The parts through the pipeline and the encoder, once: a latent. The model frame is the one
   the flow works in (the object centred and scaled to |coord| <= 1, each part centred). Only
   num_points, deterministic and seed of params are used. */
RPF_API rpf_status rpf_encode(rpf_model* model, const float* points, const float* normals,
                              const int64_t* part_sizes, int32_t n_parts,
                              const rpf_assemble_params* params, rpf_latent** out);
RPF_API int64_t rpf_latent_num_points(const rpf_latent* lat); /* N; 0 if NULL */
RPF_API int32_t rpf_latent_n_parts(const rpf_latent* lat);
/* The model-frame condition points (N x 3), the part of each point (N), and 1 for the points of
   the anchor part (N); any output may be NULL. Points are grouped by part in part order. An
   anchor-fixed model (rpf_model_anchor_free == 0) expects the sampler to keep the anchor's
   points at their condition coordinates after every step. */
RPF_API rpf_status rpf_latent_get_points(const rpf_latent* lat, float* condition,
                                         int32_t* part_of_point, uint8_t* anchor);
/* One batched flow-model call: x_t (batch x N x 3, model frame) at times t (batch), in the
   official convention (t = 1 noise, t = 0 data, x_t = (1 - t) x_0 + t noise); writes the
   velocity v (batch x N x 3), which an Euler sampler uses as x <- x - dt v from t = 1 to 0. */
RPF_API rpf_status rpf_velocity(rpf_model* model, rpf_latent* lat, const float* x_t, const float* t,
                                int32_t batch, float* v);
/* Predicted points (N x 3, model frame, the latent's point order) -> the parts' poses in the
   caller's frame (n_parts x 16, as rpf_result_get_poses) and the score (may be NULL). */
RPF_API rpf_status rpf_fit_poses(const rpf_latent* lat, const float* x0, float* poses,
                                 double* score);
RPF_API void rpf_latent_free(rpf_latent* lat);

#ifdef __cplusplus
}
#endif
#endif /* RPF_RPF_H */
