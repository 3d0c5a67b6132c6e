// image_resize.cpp — GRAF's torchvision preprocessing of one image on top of
// OpenImageIO (decode, resize). Exceptions never cross into C.
#include "image_resize.h"

#include <OpenImageIO/filter.h>
#include <OpenImageIO/imagebuf.h>
#include <OpenImageIO/imagebufalgo.h>
#include <OpenImageIO/imageio.h>
#include <OpenImageIO/parallel.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <memory>
#include <string>
#include <vector>

extern "C" {
#include "files.h"
}

extern "C" graf_status graf_fail(graf_context *ctx, graf_status status, const char *fmt, ...);

namespace {

graf_status fail(char *err, size_t err_len, graf_status status, const std::string &msg)
{
    if (err && err_len) std::snprintf(err, err_len, "%s", msg.c_str());
    return graf_fail(nullptr, status, "%s", msg.c_str());
}

// The internal functions put their one-line message in `why` (and log
// nothing, so that parallel decodes report only the first failure).
graf_status note(std::string &why, graf_status status, const std::string &msg)
{
    why = msg;
    return status;
}

// OpenImageIO's messages can span lines; an error here is one line.
std::string one_line(std::string s)
{
    std::replace(s.begin(), s.end(), '\n', ' ');
    while (!s.empty() && s.back() == ' ') s.pop_back();
    return s.empty() ? "no reason given" : s;
}

struct FilterDeleter {
    void operator()(OIIO::Filter2D *f) const { OIIO::Filter2D::destroy(f); }
};

// The file's pixels as floats in [0, 1], RGB over white, cropped to the
// window (x0, y0, w, h). Colour is read straight (unassociated) where the
// format allows it; a premultiplied file (EXR) is composited as such.
graf_status decode_rgb(const std::string &path, unsigned center_crop, std::vector<float> &rgb, int &w,
                       int &h, std::string &why)
{
    // Missing, unreadable or non-regular files (a FIFO would block the
    // decoder) are I/O errors; the rest is the decoder's word.
    char regular_err[512];
    graf_status regular = graf_io_check_regular(path.c_str(), regular_err, sizeof regular_err);
    if (regular != GRAF_SUCCESS) return note(why, regular, regular_err);
    if (FILE *f = std::fopen(path.c_str(), "rb")) {
        std::fclose(f);
    } else {
        return note(why, GRAF_ERROR_IO, path + ": cannot open (" + std::strerror(errno) + ")");
    }
    OIIO::ImageSpec config;
    config.attribute("oiio:UnassociatedAlpha", 1);
    auto in = OIIO::ImageInput::open(path, &config);
    if (!in) {
        std::string reason = one_line(OIIO::geterror());
        return note(why, GRAF_ERROR_PARSE, path + ": cannot read as an image (" + reason + ")");
    }
    const OIIO::ImageSpec spec = in->spec();
    const int fw = spec.width, fh = spec.height, c = spec.nchannels;
    if (fw <= 0 || fh <= 0 || c <= 0 || (size_t)fw * fh > ((size_t)1 << 28)) {
        in->close();
        return note(why, GRAF_ERROR_PARSE,
                    path + ": unsupported image size " + std::to_string(fw) + "x" + std::to_string(fh));
    }
    if (center_crop && ((unsigned)fw < center_crop || (unsigned)fh < center_crop)) {
        in->close();
        return note(why, GRAF_ERROR_CONFIG,
                    path + ": " + std::to_string(fw) + "x" + std::to_string(fh) +
                        " image is smaller than center_crop " + std::to_string(center_crop));
    }
    std::vector<float> px((size_t)fw * fh * c);
    if (!in->read_image(0, 0, 0, c, OIIO::TypeDesc::FLOAT, px.data())) {
        std::string reason = one_line(in->geterror());
        in->close();
        return note(why, GRAF_ERROR_PARSE, path + ": decoding failed (" + reason + ")");
    }
    // Some decoders report trouble (a truncated file) without failing the
    // read, and OpenImageIO 2.4's TIFF reader records it without has_error():
    // any recorded message is an error.
    {
        std::string reason = in->has_error() ? in->geterror() : std::string();
        if (reason.empty()) reason = in->geterror();
        if (!reason.empty()) {
            in->close();
            return note(why, GRAF_ERROR_PARSE, path + ": decoding failed (" + one_line(reason) + ")");
        }
    }
    const bool straight = in->spec().get_int_attribute("oiio:UnassociatedAlpha", 0) != 0;
    in->close();

    int alpha = spec.alpha_channel;
    if (alpha < 0 && (c == 2 || c == 4)) alpha = c - 1;  // grey+alpha, RGBA without a tag
    const int colour = c >= 3 ? 3 : 1;  // else grey, replicated
    w = center_crop ? (int)center_crop : fw;
    h = center_crop ? (int)center_crop : fh;
    const int x0 = center_crop ? (int)graf_center_crop_offset((unsigned)fw, center_crop) : 0;
    const int y0 = center_crop ? (int)graf_center_crop_offset((unsigned)fh, center_crop) : 0;
    rgb.assign((size_t)w * h * 3, 0.0f);
    for (int y = 0; y < h; ++y) {
        for (int x = 0; x < w; ++x) {
            const float *s = &px[((size_t)(y + y0) * fw + (x + x0)) * c];
            float *d = &rgb[((size_t)y * w + x) * 3];
            const float a = alpha >= 0 ? std::clamp(s[alpha], 0.0f, 1.0f) : 1.0f;
            for (int k = 0; k < 3; ++k) {
                float v = s[colour == 3 ? k : 0];
                if (!(v == v)) v = 0.0f;  // NaN (float files) → black
                v = std::clamp(v, 0.0f, 1.0f);
                d[k] = (straight ? v * a : v) + (1.0f - a);  // over white
                d[k] = std::clamp(d[k], 0.0f, 1.0f);
            }
        }
    }
    return GRAF_SUCCESS;
}

// PIL's bilinear resize (what torchvision's Resize runs on PIL images): for
// each output pixel, a triangle reaching max(1, in/out) input pixels either
// side, its weights renormalised over the pixels inside the image.
// OpenImageIO sizes filters in output pixels and clamps at the border
// instead, so the image goes in with a zero border and a coverage channel
// (1 inside, 0 in the border) outside its display window; dividing by the
// resized coverage is PIL's renormalisation.
graf_status resize_like_pil(const std::vector<float> &rgb, int w, int h, int ow, int oh, OIIO::ImageBuf &out,
                            const std::string &path, std::string &why)
{
    const int px = (int)std::ceil(std::max(1.0, (double)w / ow)) + 1;
    const int py = (int)std::ceil(std::max(1.0, (double)h / oh)) + 1;
    OIIO::ImageSpec spec(w + 2 * px, h + 2 * py, 4, OIIO::TypeDesc::FLOAT);
    spec.x = -px, spec.y = -py;
    spec.full_x = 0, spec.full_y = 0, spec.full_width = w, spec.full_height = h;
    std::vector<float> padded((size_t)spec.width * spec.height * 4, 0.0f);
    for (int y = 0; y < h; ++y)
        for (int x = 0; x < w; ++x) {
            const float *s = &rgb[((size_t)y * w + x) * 3];
            float *d = &padded[((size_t)(y + py) * spec.width + (x + px)) * 4];
            d[0] = s[0], d[1] = s[1], d[2] = s[2], d[3] = 1.0f;
        }
    OIIO::ImageBuf in(spec, padded.data());
    const float fx = 2.0f * std::max(1.0f, (float)ow / (float)w);
    const float fy = 2.0f * std::max(1.0f, (float)oh / (float)h);
    std::unique_ptr<OIIO::Filter2D, FilterDeleter> filter(OIIO::Filter2D::create("triangle", fx, fy));
    if (!filter) return note(why, GRAF_ERROR_UNSUPPORTED, path + ": OpenImageIO has no triangle filter");
    OIIO::ImageBuf covered(OIIO::ImageSpec(ow, oh, 4, OIIO::TypeDesc::FLOAT));
    if (!OIIO::ImageBufAlgo::resize(covered, in, filter.get(), OIIO::ROI(), 1))
        return note(why, GRAF_ERROR_PARSE, path + ": resize failed (" + one_line(covered.geterror()) + ")");
    std::vector<float> px4((size_t)ow * oh * 4);
    covered.get_pixels(OIIO::ROI(0, ow, 0, oh, 0, 1, 0, 4), OIIO::TypeDesc::FLOAT, px4.data());
    std::vector<float> px3((size_t)ow * oh * 3);
    for (size_t i = 0; i < (size_t)ow * oh; ++i)
        for (int k = 0; k < 3; ++k) px3[i * 3 + k] = px4[i * 4 + 3] > 0.0f ? px4[i * 4 + k] / px4[i * 4 + 3] : 0.0f;
    out.reset(OIIO::ImageSpec(ow, oh, 3, OIIO::TypeDesc::FLOAT));
    out.set_pixels(OIIO::ROI(0, ow, 0, oh, 0, 1, 0, 3), OIIO::TypeDesc::FLOAT, px3.data());
    return GRAF_SUCCESS;
}

}  // namespace

extern "C" unsigned graf_center_crop_offset(unsigned size, unsigned crop)
{
    const unsigned d = size - crop;
    if (d % 2 == 0) return d / 2;
    const unsigned k = d / 2;      // (size − crop)/2 = k + 0.5
    return k % 2 == 0 ? k : k + 1; // Python rounds halves to even
}

namespace {

graf_status read_one(const std::string &p, unsigned center_crop, unsigned imsize, unsigned char *rgb,
                     std::string &why)
{
    if (imsize < 1) return note(why, GRAF_ERROR_CONFIG, p + ": imsize must be at least 1");
    try {
        std::vector<float> src;
        int w = 0, h = 0;
        graf_status st = decode_rgb(p, center_crop, src, w, h, why);
        if (st != GRAF_SUCCESS) return st;

        // torchvision Resize(int): the shorter side to imsize, the longer one
        // to int(imsize · long / short) (truncated).
        const unsigned shorter = (unsigned)std::min(w, h), longer = (unsigned)std::max(w, h);
        const unsigned long_out = (unsigned)(((unsigned long long)imsize * longer) / shorter);
        const int ow = w <= h ? (int)imsize : (int)long_out;
        const int oh = w <= h ? (int)long_out : (int)imsize;

        OIIO::ImageBuf resized;
        if (ow != w || oh != h) {
            st = resize_like_pil(src, w, h, ow, oh, resized, p, why);
            if (st != GRAF_SUCCESS) return st;
        } else {
            resized.reset(OIIO::ImageSpec(w, h, 3, OIIO::TypeDesc::FLOAT));
            resized.set_pixels(OIIO::ROI(0, w, 0, h, 0, 1, 0, 3), OIIO::TypeDesc::FLOAT, src.data());
        }
        // CenterCrop(imsize) to a square, then one rounding to 8 bits.
        const int x0 = (int)graf_center_crop_offset((unsigned)ow, imsize);
        const int y0 = (int)graf_center_crop_offset((unsigned)oh, imsize);
        std::vector<float> square((size_t)imsize * imsize * 3);
        OIIO::ROI roi(x0, x0 + (int)imsize, y0, y0 + (int)imsize, 0, 1, 0, 3);
        if (!resized.get_pixels(roi, OIIO::TypeDesc::FLOAT, square.data()))
            return note(why, GRAF_ERROR_PARSE, p + ": crop failed (" + one_line(resized.geterror()) + ")");
        for (size_t i = 0; i < square.size(); ++i)
            rgb[i] = (unsigned char)std::floor(std::clamp(square[i], 0.0f, 1.0f) * 255.0f + 0.5f);
    } catch (const std::exception &e) {
        return note(why, GRAF_ERROR_IO, p + ": reading failed (" + one_line(e.what()) + ")");
    }
    return GRAF_SUCCESS;
}

}  // namespace

extern "C" graf_status graf_image_read_graf(const char *path, unsigned center_crop, unsigned imsize,
                                            unsigned char *rgb, char *err, size_t err_len)
{
    if (!path || !rgb) return fail(err, err_len, GRAF_ERROR_NULL_HANDLE, "image_read_graf: NULL path or output");
    std::string why;
    graf_status st = read_one(path, center_crop, imsize, rgb, why);
    return st == GRAF_SUCCESS ? st : fail(err, err_len, st, why);
}

extern "C" graf_status graf_image_read_graf_many(const char *const *paths, size_t n, unsigned center_crop,
                                                 unsigned imsize, unsigned char *const *rgb, char *err,
                                                 size_t err_len)
{
    if (n && (!paths || !rgb))
        return fail(err, err_len, GRAF_ERROR_NULL_HANDLE, "image_read_graf_many: NULL paths or outputs");
    std::vector<graf_status> status(n, GRAF_SUCCESS);
    std::vector<std::string> why(n);
    try {
        OIIO::parallel_for(uint64_t(0), uint64_t(n), [&](uint64_t i) {
            status[i] = paths[i] && rgb[i]
                            ? read_one(paths[i], center_crop, imsize, rgb[i], why[i])
                            : note(why[i], GRAF_ERROR_NULL_HANDLE, "image_read_graf_many: NULL path or output");
        });
    } catch (const std::exception &e) {
        return fail(err, err_len, GRAF_ERROR_IO, std::string("image_read_graf_many: ") + one_line(e.what()));
    }
    for (size_t i = 0; i < n; ++i)  // the first failure in list order, whatever finished first
        if (status[i] != GRAF_SUCCESS) return fail(err, err_len, status[i], why[i]);
    return GRAF_SUCCESS;
}
