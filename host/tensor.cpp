// Tensor allocation through the device's pool, views, strided copies (kernel tensor.cl) and
// host transfers.
#include "host/tensor.hpp"

#include "host/derived_cache.hpp"

#include <numeric>
#include <sstream>

namespace rpf {

size_t dtype_size(DType t) { return t == DType::I64 ? 8 : 4; }
const char* dtype_name(DType t) {
    switch (t) {
        case DType::F32: return "f32";
        case DType::I32: return "i32";
        case DType::I64: return "i64";
    }
    return "?";
}

std::string shape_str(const Shape& s) {
    std::ostringstream os;
    os << "(";
    for (size_t i = 0; i < s.size(); ++i) os << (i ? ", " : "") << s[i];
    os << (s.size() == 1 ? ",)" : ")");
    return os.str();
}

int64_t shape_numel(const Shape& s) {
    int64_t n = 1;
    for (int64_t d : s) n *= d;
    return n;
}

Shape contiguous_strides(const Shape& shape) {
    Shape st(shape.size());
    int64_t acc = 1;
    for (int i = static_cast<int>(shape.size()) - 1; i >= 0; --i) {
        st[i] = acc;
        acc *= std::max<int64_t>(shape[i], 1);
    }
    return st;
}

Tensor Tensor::alloc(Device& dev, const Shape& shape, DType dtype) {
    for (int64_t d : shape)
        RPF_CHECK(d >= 0, "tensor: negative dimension in shape ", shape_str(shape));
    int64_t n = shape_numel(shape);
    RPF_CHECK(n < (int64_t(1) << 31), "tensor: shape ", shape_str(shape),
              " has more than 2^31 elements");
    Tensor t;
    t.dev_ = &dev;
    t.shape_ = shape;
    t.strides_ = contiguous_strides(shape);
    t.dtype_ = dtype;
    if (n > 0) t.buf_ = dev.pool().alloc(static_cast<size_t>(n) * dtype_size(dtype));
    return t;
}

Tensor Tensor::empty(Device& dev, const Shape& shape, DType dtype) {
    return alloc(dev, shape, dtype);
}

Tensor Tensor::zeros(Device& dev, const Shape& shape, DType dtype) {
    Tensor t = alloc(dev, shape, dtype);
    t.zero_();
    return t;
}

Tensor Tensor::full(Device& dev, const Shape& shape, float value) {
    Tensor t = alloc(dev, shape, DType::F32);
    if (t.numel() > 0)
        RPF_CL_CHECK(clEnqueueFillBuffer(dev.queue(), t.buffer(), &value, sizeof(float), 0,
                                         t.numel() * sizeof(float), 0, nullptr, nullptr));
    return t;
}

Tensor Tensor::from_host(Device& dev, const Shape& shape, const std::vector<float>& data) {
    RPF_CHECK(static_cast<int64_t>(data.size()) == shape_numel(shape), "from_host: ", data.size(),
              " values given for shape ", shape_str(shape));
    Tensor t = alloc(dev, shape, DType::F32);
    if (!data.empty()) dev.write(t.buffer(), 0, data.size() * sizeof(float), data.data());
    return t;
}

Tensor Tensor::from_host_i32(Device& dev, const Shape& shape, const std::vector<int32_t>& data) {
    RPF_CHECK(static_cast<int64_t>(data.size()) == shape_numel(shape),
              "from_host_i32: ", data.size(), " values given for shape ", shape_str(shape));
    Tensor t = alloc(dev, shape, DType::I32);
    if (!data.empty()) dev.write(t.buffer(), 0, data.size() * 4, data.data());
    return t;
}

Tensor Tensor::from_host_i64(Device& dev, const Shape& shape, const std::vector<int64_t>& data) {
    RPF_CHECK(static_cast<int64_t>(data.size()) == shape_numel(shape),
              "from_host_i64: ", data.size(), " values given for shape ", shape_str(shape));
    Tensor t = alloc(dev, shape, DType::I64);
    if (!data.empty()) dev.write(t.buffer(), 0, data.size() * 8, data.data());
    return t;
}

Device& Tensor::device() const {
    RPF_CHECK(dev_ != nullptr, "tensor: use of an undefined tensor");
    return *dev_;
}

int64_t Tensor::size(int d) const {
    int nd = ndim();
    if (d < 0) d += nd;
    RPF_CHECK(d >= 0 && d < nd, "tensor: dimension ", d, " out of range for ", describe());
    return shape_[d];
}

cl_mem Tensor::buffer() const {
    RPF_CHECK(buf_ != nullptr, "tensor: empty tensor ", describe(), " has no buffer");
    return buf_->mem();
}

bool Tensor::is_contiguous() const {
    int64_t acc = 1;
    for (int i = ndim() - 1; i >= 0; --i) {
        if (shape_[i] != 1 && strides_[i] != acc) return false;
        acc *= shape_[i];
    }
    return true;
}

std::string Tensor::describe() const {
    if (!dev_) return "undefined";
    return std::string(dtype_name(dtype_)) + shape_str(shape_) +
           (is_contiguous() ? "" : " strided");
}

Tensor Tensor::view(const Shape& shape) const {
    RPF_CHECK(is_contiguous(), "view: tensor ", describe(), " is not contiguous");
    Shape s = shape;
    int infer = -1;
    int64_t known = 1;
    for (size_t i = 0; i < s.size(); ++i) {
        if (s[i] == -1) {
            RPF_CHECK(infer < 0, "view: more than one -1 in ", shape_str(shape));
            infer = static_cast<int>(i);
        } else {
            known *= s[i];
        }
    }
    if (infer >= 0) {
        RPF_CHECK(known > 0 && numel() % known == 0, "view: cannot view ", describe(), " as ",
                  shape_str(shape));
        s[infer] = numel() / known;
    }
    RPF_CHECK(shape_numel(s) == numel(), "view: cannot view ", describe(), " as ",
              shape_str(shape));
    Tensor t = *this;
    t.shape_ = s;
    t.strides_ = contiguous_strides(s);
    return t;
}

Tensor Tensor::narrow(int dim, int64_t start, int64_t length) const {
    if (dim < 0) dim += ndim();
    RPF_CHECK(dim >= 0 && dim < ndim(), "narrow: dimension out of range for ", describe());
    RPF_CHECK(start >= 0 && length >= 0 && start + length <= shape_[dim], "narrow: [", start, ", ",
              start + length, ") out of range for dim ", dim, " of ", describe());
    Tensor t = *this;
    t.offset_ += start * strides_[dim];
    t.shape_[dim] = length;
    return t;
}

Tensor Tensor::select(int dim, int64_t index) const {
    if (dim < 0) dim += ndim();
    Tensor t = narrow(dim, index, 1);
    t.shape_.erase(t.shape_.begin() + dim);
    t.strides_.erase(t.strides_.begin() + dim);
    return t;
}

Tensor Tensor::transpose(int d0, int d1) const {
    if (d0 < 0) d0 += ndim();
    if (d1 < 0) d1 += ndim();
    RPF_CHECK(d0 >= 0 && d1 >= 0 && d0 < ndim() && d1 < ndim(), "transpose: bad dims for ",
              describe());
    Tensor t = *this;
    std::swap(t.shape_[d0], t.shape_[d1]);
    std::swap(t.strides_[d0], t.strides_[d1]);
    return t;
}

Tensor Tensor::unsqueeze(int dim) const {
    if (dim < 0) dim += ndim() + 1;
    RPF_CHECK(dim >= 0 && dim <= ndim(), "unsqueeze: bad dim for ", describe());
    Tensor t = *this;
    int64_t st = dim < ndim() ? strides_[dim] * shape_[dim] : 1;
    t.shape_.insert(t.shape_.begin() + dim, 1);
    t.strides_.insert(t.strides_.begin() + dim, st);
    return t;
}

void Tensor::copy_from(const Tensor& src) {
    RPF_CHECK(shape_ == src.shape_, "copy_from: shape ", src.describe(), " into ", describe());
    RPF_CHECK(dtype_ == src.dtype_, "copy_from: dtype ", src.describe(), " into ", describe());
    if (numel() == 0) return;
    Device& dev = device();
    derived_cache::written(buffer());  // copies derived from the old contents (packed weights)
    size_t es = dtype_size(dtype_);
    // 2-D fast path: destination rows with unit column stride (e.g. column blocks).
    if (ndim() == 2 && strides_[1] == 1 && src.strides_[0] >= 0) {
        cl_kernel k = dev.kernel("tensor", es == 8 ? "copy2d_u64" : "copy2d_u32");
        cl_int rows = as_int(shape_[0]), cols = as_int(shape_[1]);
        set_kernel_args(k, src.buffer(), as_int(src.offset_), as_int(src.strides_[0]),
                        as_int(src.strides_[1]), buffer(), as_int(offset_), as_int(strides_[0]),
                        rows, cols);
        size_t g[2] = {vec8_items(cols), static_cast<size_t>(rows)};
        dev.launch(k, 2, g);
        return;
    }
    if (!is_contiguous()) {
        RPF_CHECK(ndim() <= 8, "copy_from: more than 8 dimensions in ", describe());
        cl_int8 sz{}, ss{}, ds{};
        for (int i = 0; i < 8; ++i) {
            int j = i - (8 - ndim());
            sz.s[i] = j >= 0 ? as_int(shape_[j]) : 1;
            ss.s[i] = j >= 0 ? as_int(src.strides_[j]) : 0;
            ds.s[i] = j >= 0 ? as_int(strides_[j]) : 0;
        }
        cl_kernel k = dev.kernel("tensor", es == 8 ? "strided_copy2_u64" : "strided_copy2_u32");
        cl_int n = as_int(numel());
        set_kernel_args(k, src.buffer(), as_int(src.offset_), buffer(), as_int(offset_), n, sz, ss,
                        ds);
        dev.launch1d(k, static_cast<size_t>(n));
        return;
    }
    if (src.is_contiguous()) {
        dev.copy(src.buffer(), src.offset_ * es, buffer(), offset_ * es, numel() * es);
        return;
    }
    RPF_CHECK(src.ndim() <= 8, "copy_from: more than 8 dimensions in ", src.describe());
    cl_int8 sz{}, st{};
    for (int i = 0; i < 8; ++i) {
        int j = i - (8 - src.ndim());  // right-align dims
        sz.s[i] = j >= 0 ? as_int(src.shape_[j]) : 1;
        st.s[i] = j >= 0 ? as_int(src.strides_[j]) : 0;
    }
    const char* kname = es == 8 ? "strided_copy_u64" : "strided_copy_u32";
    cl_kernel k = dev.kernel("tensor", kname);
    cl_int n = as_int(numel());
    cl_int so = as_int(src.offset_), d_o = as_int(offset_);
    set_kernel_args(k, src.buffer(), so, buffer(), d_o, n, sz, st);
    dev.launch1d(k, static_cast<size_t>(n));
}

Tensor Tensor::contiguous() const {
    if (is_contiguous()) return *this;
    Tensor t = alloc(device(), shape_, dtype_);
    t.copy_from(*this);
    return t;
}

Tensor Tensor::clone() const {
    Tensor t = alloc(device(), shape_, dtype_);
    t.copy_from(*this);
    return t;
}

void Tensor::zero_() {
    if (numel() == 0) return;
    RPF_CHECK(is_contiguous(), "zero_: tensor ", describe(), " must be contiguous");
    device().fill_zero(buffer(), offset_ * dtype_size(dtype_), numel() * dtype_size(dtype_));
}

template <typename T>
std::vector<T> Tensor::to_host_impl(DType want) const {
    RPF_CHECK(dtype_ == want, "to_host: tensor is ", describe(), ", asked for ", dtype_name(want));
    std::vector<T> out(static_cast<size_t>(numel()));
    if (out.empty()) return out;
    Tensor c = contiguous();
    device().read(c.buffer(), c.offset_ * sizeof(T), out.size() * sizeof(T), out.data());
    return out;
}

std::vector<float> Tensor::to_host() const { return to_host_impl<float>(DType::F32); }
std::vector<int32_t> Tensor::to_host_i32() const { return to_host_impl<int32_t>(DType::I32); }
std::vector<int64_t> Tensor::to_host_i64() const { return to_host_impl<int64_t>(DType::I64); }

float Tensor::item() const {
    RPF_CHECK(numel() == 1, "item: tensor ", describe(), " has ", numel(), " elements");
    return to_host()[0];
}

void Tensor::write_host(const std::vector<float>& data) {
    RPF_CHECK(dtype_ == DType::F32 && is_contiguous(), "write_host: needs contiguous f32, got ",
              describe());
    RPF_CHECK(static_cast<int64_t>(data.size()) == numel(), "write_host: ", data.size(),
              " values for ", describe());
    device().write(buffer(), offset_ * 4, data.size() * 4, data.data());
}

void check_dtype(const char* op, const char* arg, const Tensor& t, DType want) {
    RPF_CHECK(t.defined(), op, ": ", arg, " is undefined");
    RPF_CHECK(t.dtype() == want, op, ": ", arg, " expected dtype ", dtype_name(want), ", got ",
              t.describe());
}

void check_shape(const char* op, const char* arg, const Tensor& t, const Shape& want) {
    RPF_CHECK(t.defined(), op, ": ", arg, " is undefined");
    bool ok = t.ndim() == static_cast<int>(want.size());
    for (size_t i = 0; ok && i < want.size(); ++i) ok = want[i] < 0 || want[i] == t.shape()[i];
    RPF_CHECK(ok, op, ": ", arg, " expected shape ", shape_str(want), " (-1 = any), got ",
              t.describe());
}

void check_nonempty(const char* op, const char* arg, const Tensor& t) {
    RPF_CHECK(t.defined() && t.numel() > 0, op, ": ", arg, " is empty (", t.describe(), ")");
}

void check_same_device(const char* op, const Tensor& a, const Tensor& b) {
    RPF_CHECK(&a.device() == &b.device(), op, ": tensors live on different devices");
}

}  // namespace rpf
