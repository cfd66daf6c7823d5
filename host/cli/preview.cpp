// The preview renderer (preview.hpp).
#include "host/cli/preview.hpp"

#include <png.h>

#include <algorithm>
#include <cmath>
#include <limits>

#include "datasets/mesh_io.hpp"
#include "datasets/pipeline.hpp"
#include "host/error.hpp"

namespace rpf::cli {

namespace {

// Distinct, print-friendly colours (Tableau 10), cycled for more parts.
constexpr uint8_t kPalette[10][3] = {
    {31, 119, 180}, {255, 127, 14},  {44, 160, 44},   {214, 39, 40},  {148, 103, 189},
    {140, 86, 75},  {227, 119, 194}, {127, 127, 127}, {188, 189, 34}, {23, 190, 207}};

// View: azimuth 35 degrees about the up axis (y), elevation 25 degrees; screen x right, y up.
struct View {
    double r[3][3];
    View() {
        const double az = 35.0 * M_PI / 180, el = 25.0 * M_PI / 180;
        const double ca = std::cos(az), sa = std::sin(az), ce = std::cos(el), se = std::sin(el);
        // rotate about y by az, then about x by el
        const double ry[3][3] = {{ca, 0, sa}, {0, 1, 0}, {-sa, 0, ca}};
        const double rx[3][3] = {{1, 0, 0}, {0, ce, -se}, {0, se, ce}};
        for (int i = 0; i < 3; ++i)
            for (int j = 0; j < 3; ++j) {
                r[i][j] = 0;
                for (int k = 0; k < 3; ++k) r[i][j] += rx[i][k] * ry[k][j];
            }
    }
    void apply(const float* p, double out[3]) const {
        for (int i = 0; i < 3; ++i) out[i] = r[i][0] * p[0] + r[i][1] * p[1] + r[i][2] * p[2];
    }
};

void draw_panel(PreviewImage& img, int x0, int size, const std::vector<std::vector<float>>& parts) {
    const View v;
    double lo[3] = {1e300, 1e300, 1e300}, hi[3] = {-1e300, -1e300, -1e300};
    size_t total = 0;
    for (const auto& pts : parts)
        for (size_t i = 0; i + 2 < pts.size(); i += 3) {
            double q[3];
            v.apply(&pts[i], q);
            for (int k = 0; k < 3; ++k) {
                lo[k] = std::min(lo[k], q[k]);
                hi[k] = std::max(hi[k], q[k]);
            }
            ++total;
        }
    if (total == 0) return;
    const double extent = std::max({hi[0] - lo[0], hi[1] - lo[1], 1e-12});
    const double margin = 0.08 * size, scale = (size - 2 * margin) / extent;
    const double cx = 0.5 * (lo[0] + hi[0]), cy = 0.5 * (lo[1] + hi[1]);
    const double zr = std::max(hi[2] - lo[2], 1e-12);
    // splat radius from the point density: about one radius apart on a filled panel
    const int radius = std::clamp(int(std::lround(0.6 * size / std::sqrt(double(total)))), 1, 4);
    std::vector<float> depth(size_t(size) * size, std::numeric_limits<float>::infinity());
    for (size_t p = 0; p < parts.size(); ++p) {
        const uint8_t* c = kPalette[p % 10];
        for (size_t i = 0; i + 2 < parts[p].size(); i += 3) {
            double q[3];
            v.apply(&parts[p][i], q);
            const double sx = size / 2.0 + (q[0] - cx) * scale,
                         sy = size / 2.0 - (q[1] - cy) * scale;
            const float z = float(-(q[2] - lo[2]) / zr);    // nearer (larger q[2]) = smaller z
            const double shade = 0.55 + 0.45 * double(-z);  // nearer is brighter
            const int ix = int(std::lround(sx)), iy = int(std::lround(sy));
            for (int dy = -radius; dy <= radius; ++dy)
                for (int dx = -radius; dx <= radius; ++dx) {
                    if (dx * dx + dy * dy > radius * radius) continue;
                    const int px = ix + dx, py = iy + dy;
                    if (px < 0 || py < 0 || px >= size || py >= size) continue;
                    float& d = depth[size_t(py) * size + px];
                    if (z >= d) continue;
                    d = z;
                    uint8_t* o = &img.rgb[(size_t(py) * img.width + size_t(x0 + px)) * 3];
                    for (int k = 0; k < 3; ++k) o[k] = uint8_t(std::min(255.0, c[k] * shade + 10));
                }
        }
    }
}

}  // namespace

PreviewImage render_preview(const std::vector<std::vector<float>>& before,
                            const std::vector<std::vector<float>>& after, int panel_size) {
    PreviewImage img;
    img.width = 2 * panel_size + 2;
    img.height = panel_size;
    img.rgb.assign(size_t(img.width) * img.height * 3, 255);
    for (int y = 0; y < img.height; ++y)  // a grey divider
        for (int x = panel_size; x < panel_size + 2; ++x)
            for (int k = 0; k < 3; ++k) img.rgb[(size_t(y) * img.width + x) * 3 + k] = 180;
    draw_panel(img, 0, panel_size, before);
    draw_panel(img, panel_size + 2, panel_size, after);
    return img;
}

std::string encode_png(const PreviewImage& img) {
    png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, nullptr, nullptr, nullptr);
    RPF_CHECK(png, "preview: png_create_write_struct failed");
    png_infop info = png_create_info_struct(png);
    std::string out;
    if (!info || setjmp(png_jmpbuf(png))) {
        png_destroy_write_struct(&png, info ? &info : nullptr);
        throw Error("preview: libpng failed to encode the image");
    }
    png_set_write_fn(
        png, &out,
        [](png_structp p, png_bytep data, png_size_t n) {
            static_cast<std::string*>(png_get_io_ptr(p))
                ->append(reinterpret_cast<const char*>(data), n);
        },
        nullptr);
    png_set_IHDR(png, info, png_uint_32(img.width), png_uint_32(img.height), 8, PNG_COLOR_TYPE_RGB,
                 PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
    png_write_info(png, info);
    for (int y = 0; y < img.height; ++y)
        png_write_row(png, const_cast<png_bytep>(&img.rgb[size_t(y) * img.width * 3]));
    png_write_end(png, nullptr);
    png_destroy_write_struct(&png, &info);
    return out;
}

std::vector<float> preview_points(const data::PartMesh& part, size_t count, uint64_t seed) {
    if (!part.has_faces()) return part.vertices;
    data::ObjectData obj;
    obj.parts = {part};
    data::PipelineOptions po;
    po.num_points = int(count);
    po.min_points_per_part = 1;
    po.even_sampling = false;
    data::Rng rng(seed);
    return data::sample_points(obj, po, rng).points;
}

std::vector<float> transform_points(const std::vector<float>& pts, const double T[16]) {
    std::vector<float> out(pts.size());
    for (size_t i = 0; i + 2 < pts.size(); i += 3)
        for (int r = 0; r < 3; ++r)
            out[i + r] = float(T[4 * r] * pts[i] + T[4 * r + 1] * pts[i + 1] +
                               T[4 * r + 2] * pts[i + 2] + T[4 * r + 3]);
    return out;
}

void write_preview(const std::string& path, const std::vector<std::vector<float>>& before,
                   const std::vector<std::vector<float>>& after) {
    data::atomic_write_file(path, encode_png(render_preview(before, after)));
}

}  // namespace rpf::cli
