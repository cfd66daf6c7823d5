// Strided-view copies into contiguous tensors (dims right-aligned into 8 slots).
#define STRIDED_COPY(NAME, T)                                                          \
    __kernel void NAME(__global const T* src, int src_off, __global T* dst, int dst_off, \
                       int n, int8 size, int8 stride) {                                \
        int i = RPF_GID0;                                                              \
        if (i >= n) return;                                                            \
        int rem = i, s = src_off;                                                      \
        int sz[8] = {size.s0, size.s1, size.s2, size.s3, size.s4, size.s5, size.s6, size.s7}; \
        int st[8] = {stride.s0, stride.s1, stride.s2, stride.s3,                       \
                     stride.s4, stride.s5, stride.s6, stride.s7};                      \
        for (int d = 7; d >= 0; --d) {                                                 \
            int c = rem % sz[d];                                                       \
            rem /= sz[d];                                                              \
            s += c * st[d];                                                            \
        }                                                                              \
        dst[dst_off + i] = src[s];                                                     \
    }
STRIDED_COPY(strided_copy_u32, uint)
STRIDED_COPY(strided_copy_u64, ulong)

// General strided copy: both source and destination are strided views of the same shape.
#define STRIDED_COPY2(NAME, T)                                                         \
    __kernel void NAME(__global const T* src, int src_off, __global T* dst, int dst_off, \
                       int n, int8 size, int8 sstride, int8 dstride) {                 \
        int i = RPF_GID0;                                                              \
        if (i >= n) return;                                                            \
        int rem = i, s = src_off, d_ = dst_off;                                        \
        int sz[8] = {size.s0, size.s1, size.s2, size.s3, size.s4, size.s5, size.s6, size.s7}; \
        int ss[8] = {sstride.s0, sstride.s1, sstride.s2, sstride.s3,                   \
                     sstride.s4, sstride.s5, sstride.s6, sstride.s7};                  \
        int ds[8] = {dstride.s0, dstride.s1, dstride.s2, dstride.s3,                   \
                     dstride.s4, dstride.s5, dstride.s6, dstride.s7};                  \
        for (int k = 7; k >= 0; --k) {                                                 \
            int c = rem % sz[k];                                                       \
            rem /= sz[k];                                                              \
            s += c * ss[k];                                                            \
            d_ += c * ds[k];                                                           \
        }                                                                              \
        dst[d_] = src[s];                                                              \
    }
STRIDED_COPY2(strided_copy2_u32, uint)
STRIDED_COPY2(strided_copy2_u64, ulong)

// 2-D views (ceil(cols / 8), rows range): dst[r*dst_ld + c] = src[r*src_ld + c*src_cs], eight
// columns per work-item (one vector load/store when src_cs is 1 and all eight exist).
#define COPY2D(NAME, T)                                                                   \
    __kernel void NAME(__global const T* src, int src_off, int src_ld, int src_cs,        \
                       __global T* dst, int dst_off, int dst_ld, int rows, int cols) {    \
        int c = RPF_VEC8_BASE, r = (int)get_global_id(1);                                 \
        if (c >= cols || r >= rows) return;                                               \
        __global const T* s = src + src_off + r * src_ld + c * src_cs;                    \
        __global T* d = dst + dst_off + r * dst_ld + c;                                   \
        int m = RPF_VEC8_COUNT(c, cols);                                                  \
        if (src_cs == 1 && m == 8) {                                                      \
            vstore8(vload8(0, s), 0, d);                                                  \
            return;                                                                       \
        }                                                                                 \
        for (int k = 0; k < m; ++k) d[k] = s[k * src_cs];                                 \
    }
COPY2D(copy2d_u32, uint)
COPY2D(copy2d_u64, ulong)
