// Double-precision CPU reference for varlen multi-head attention (host/ops/attention.hpp):
// explicit scores and probabilities per segment and head, forward (O, logsumexp) and backward
// through the softmax Jacobian (dS = P * (dP - rowsum(P * dP))). Plain loops; tests only.
#pragma once
#include <cstdint>
#include <vector>

namespace rpf::ref {

using Vec = std::vector<double>;

// q, k, v, o, dout, dq, dk, dv: (T, H*D) row-major; cu (S+1) offsets; lse (T, H).
void attention_fwd(const Vec& q, const Vec& k, const Vec& v, const std::vector<int32_t>& cu,
                   int heads, int head_dim, double scale, Vec* o, Vec* lse);
void attention_bwd(const Vec& q, const Vec& k, const Vec& v, const Vec& dout,
                   const std::vector<int32_t>& cu, int heads, int head_dim, double scale, Vec* dq,
                   Vec* dk, Vec* dv);

}  // namespace rpf::ref
