// Variable-length multi-head attention (cl_kernels/attention.cl), forward and backward, with
// flash-attn varlen semantics: segments given by int32 offsets cu_seqlens (S+1), no mask,
// O = softmax(scale * Q K^T) V per segment and head. Used for the DiT's part-wise and global
// attention and PTv3's serialized patches. Any head dim from 1 to 1024 (one program per head
// dim, parameters per head dim). Memory is linear in T.
// CPU devices get the SIMD-lane kernels, GPUs the local-memory ones (RPF_ATTN_VARIANT=
// cpu|cpu-fused|gpu or the `variant` argument forces one). On CPUs the backward for head dims
// >= 64 is one fused pass (dQ, dK, dV together, dQ partials per key group summed afterwards).
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "host/tensor.hpp"

namespace rpf::ops {

// kCpu: SIMD-lane kernels, backward as a dQ pass and a dK/dV pass; kCpuFused: the same
// forward, backward in one pass over (key group, segment, head) plus a sum of dQ partials;
// kGpu: local-memory tiles.
enum class AttnVariant { kAuto = -1, kCpu = 0, kGpu = 1, kCpuFused = 2 };
// The variant picked for `dev` under kAuto (RPF_ATTN_VARIANT overrides). Under kAuto with
// kCpuFused picked, the backward of head dims < 64 runs kCpu (the fused pass pays off at 64).
AttnVariant attention_default_variant(const Device& dev);
// The CPU kernels' parameters for `head_dim` on `dev` (from kernel_params.hpp), for bench lines.
std::string attention_params_desc(const Device& dev, int64_t head_dim);

// Validated segment offsets: cu[0] = 0, non-decreasing (empty segments allowed), cu[S] = T.
struct AttnSegments {
    Tensor cu;            // int32 (S+1) on the device
    int64_t tokens = 0;   // T
    int64_t count = 0;    // S
    int64_t max_len = 0;  // longest segment
    double sum_len2 = 0;  // sum of squared segment lengths (work per head)
};
// Checks host offsets (throws rpf::Error naming the problem) and uploads them.
AttnSegments attention_segments(Device& dev, const std::vector<int32_t>& cu_seqlens);
// The same for offsets already on the device (read back once to be checked).
AttnSegments attention_segments(const Tensor& cu_seqlens);

struct AttentionOut {
    Tensor o;    // (T, H*D)
    Tensor lse;  // (T, H) natural-log logsumexp of the scaled scores of each query row
};

// q, k, v: (T, H*D) f32 with unit column stride and any row stride, e.g. the blocks
// qkv.narrow(1, s*H*D, H*D), s = 0, 1, 2, of the DiT's packed QKV projection output
// (T, 3*H*D), row t, channel s*H*D + h*D + d: consumed in place, no copies.
// heads = H; D = size(1) / H any head dim up to 1024; scale is the softmax scale (1/sqrt(D)).
AttentionOut attention_fwd(const Tensor& q, const Tensor& k, const Tensor& v,
                           const AttnSegments& seg, int heads, float scale);
// o (T, H*D) with unit column stride, lse (T, H) contiguous.
void attention_fwd_into(const Tensor& q, const Tensor& k, const Tensor& v, const AttnSegments& seg,
                        int heads, float scale, Tensor& o, Tensor& lse,
                        AttnVariant variant = AttnVariant::kAuto);

struct AttentionGrads {
    Tensor dq, dk, dv;  // (T, H*D) each
};
// o, lse from the forward; dout (T, H*D) with unit column stride.
AttentionGrads attention_bwd(const Tensor& q, const Tensor& k, const Tensor& v, const Tensor& o,
                             const Tensor& lse, const Tensor& dout, const AttnSegments& seg,
                             int heads, float scale);
// dq, dk, dv: (T, H*D) views with unit column stride (e.g. the blocks of a packed (T, 3*H*D)
// gradient), written as d = beta_acc * d + grad (beta_acc 0 never reads d).
void attention_bwd_into(const Tensor& q, const Tensor& k, const Tensor& v, const Tensor& o,
                        const Tensor& lse, const Tensor& dout, const AttnSegments& seg, int heads,
                        float scale, Tensor& dq, Tensor& dk, Tensor& dv, float beta_acc = 0.0f,
                        AttnVariant variant = AttnVariant::kAuto);

// Packed forms: qkv (T, 3*H*D) as above; the gradient is returned packed the same way.
AttentionOut attention_qkv_fwd(const Tensor& qkv, const AttnSegments& seg, int heads, float scale);
Tensor attention_qkv_bwd(const Tensor& qkv, const Tensor& o, const Tensor& lse, const Tensor& dout,
                         const AttnSegments& seg, int heads, float scale);

}  // namespace rpf::ops
