// Device tensors: float32 data plus int32/int64 index tensors, with a shape, element strides
// and an element offset into a pooled buffer. Views (reshape, narrow, transpose, select) share
// the buffer; kernels take (buffer, offset) pairs and most require contiguous inputs
// (contiguous() copies when needed). All shapes are checked on the host before any enqueue.
#pragma once
#include <cstdint>
#include <initializer_list>
#include <memory>
#include <string>
#include <vector>

#include "host/device.hpp"

namespace rpf {

enum class DType { F32, I32, I64 };
size_t dtype_size(DType t);
const char* dtype_name(DType t);

using Shape = std::vector<int64_t>;
std::string shape_str(const Shape& s);  // "(2, 3, 4)"
int64_t shape_numel(const Shape& s);

class Tensor {
public:
    Tensor() = default;

    static Tensor empty(Device& dev, const Shape& shape, DType dtype = DType::F32);
    static Tensor zeros(Device& dev, const Shape& shape, DType dtype = DType::F32);
    static Tensor full(Device& dev, const Shape& shape, float value);
    static Tensor from_host(Device& dev, const Shape& shape, const std::vector<float>& data);
    static Tensor from_host_i32(Device& dev, const Shape& shape, const std::vector<int32_t>& data);
    static Tensor from_host_i64(Device& dev, const Shape& shape, const std::vector<int64_t>& data);

    bool defined() const { return dev_ != nullptr; }
    Device& device() const;
    DType dtype() const { return dtype_; }
    const Shape& shape() const { return shape_; }
    const Shape& strides() const { return strides_; }
    int ndim() const { return static_cast<int>(shape_.size()); }
    int64_t size(int d) const;  // negative d counts from the end
    int64_t numel() const { return shape_numel(shape_); }
    int64_t offset() const { return offset_; }  // in elements
    cl_mem buffer() const;                      // throws for an empty (numel 0) tensor
    bool is_contiguous() const;
    std::string describe() const;  // "f32(2, 3) contiguous"

    // Views sharing storage.
    Tensor view(const Shape& shape) const;  // requires contiguity; one -1 allowed
    Tensor narrow(int dim, int64_t start, int64_t length) const;
    Tensor select(int dim, int64_t index) const;  // drops `dim`
    Tensor transpose(int d0, int d1) const;
    Tensor unsqueeze(int dim) const;

    Tensor contiguous() const;  // itself when already contiguous
    Tensor clone() const;
    void copy_from(const Tensor& src);  // same shape and dtype; any strides on either side
    void zero_();

    std::vector<float> to_host() const;  // f32 only; gathers strided views
    std::vector<int32_t> to_host_i32() const;
    std::vector<int64_t> to_host_i64() const;
    float item() const;                               // numel() == 1
    void write_host(const std::vector<float>& data);  // contiguous f32 only

private:
    template <typename T>
    std::vector<T> to_host_impl(DType want) const;
    static Tensor alloc(Device& dev, const Shape& shape, DType dtype);

    Device* dev_ = nullptr;
    std::shared_ptr<Buffer> buf_;
    Shape shape_, strides_;
    int64_t offset_ = 0;
    DType dtype_ = DType::F32;
};

Shape contiguous_strides(const Shape& shape);

// Throws rpf::Error "op: <what> expected <...>, got <...>" when the checks fail.
void check_dtype(const char* op, const char* arg, const Tensor& t, DType want);
void check_shape(const char* op, const char* arg, const Tensor& t, const Shape& want);  // -1: any
void check_nonempty(const char* op, const char* arg, const Tensor& t);
void check_same_device(const char* op, const Tensor& a, const Tensor& b);

}  // namespace rpf
