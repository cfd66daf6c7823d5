// The checked load of one stored tensor (host/tensor_io.hpp).
#include "host/tensor_io.hpp"

#include <cmath>
#include <vector>

namespace rpf {

void load_checked(const SafeTensors& st, const std::string& name, const StTensor& t, Tensor& dst,
                  const char* owner) {
    RPF_CHECK(t.shape == dst.shape(), st.source, ": tensor '", name, "' has shape ",
              shape_str(t.shape), ", ", owner, " expects ", shape_str(dst.shape()));
    std::vector<float> v = st_to_f32(t, st.source + ": " + name);
    for (float x : v)
        RPF_CHECK(std::isfinite(x), st.source, ": tensor '", name, "' holds NaN or Inf");
    dst.write_host(v);
}

}  // namespace rpf
