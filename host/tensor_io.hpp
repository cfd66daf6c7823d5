// Device tensors from safetensors files (the format itself is rpf_base's host/safetensors.hpp):
// the one checked load of a stored tensor into a tensor of the model, shared by every loader of
// weights and buffers (checkpoint parameters, their EMA, the PTv3 weights and BatchNorm stats).
#pragma once
#include <string>

#include "host/safetensors.hpp"
#include "host/tensor.hpp"

namespace rpf {

// Writes the values of `t` (stored as `name` in `st`; any float dtype, converted to f32) into
// `dst`. Throws rpf::Error naming st.source and `name` unless t's shape equals dst's
// ("<file>: tensor '<name>' has shape (2, 3), <owner> expects (3, 2)") and every value is
// finite ("<file>: tensor '<name>' holds NaN or Inf"); dst is not written then.
void load_checked(const SafeTensors& st, const std::string& name, const StTensor& t, Tensor& dst,
                  const char* owner = "the model");

}  // namespace rpf
