// image.cpp — the only C++ in libgraf_cl: a C shim over OpenImageIO for
// reading and writing 8-bit images. Exceptions never cross into C.
#include "graf_cl/image.h"

#include <OpenImageIO/imageio.h>

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <unistd.h>

extern "C" graf_status graf_fail(graf_context *ctx, graf_status status, const char *fmt, ...);

namespace {

graf_status fail(char *err, size_t err_len, graf_status status, const std::string &msg)
{
    if (err && err_len) std::snprintf(err, err_len, "%s", msg.c_str());
    return graf_fail(nullptr, status, "%s", msg.c_str());
}

std::string extension_of(const std::string &path)
{
    size_t dot = path.find_last_of('.');
    size_t slash = path.find_last_of('/');
    if (dot == std::string::npos || (slash != std::string::npos && dot < slash)) return "";
    return path.substr(dot);
}

}  // namespace

extern "C" graf_status graf_image_write(const char *path, int width, int height, int channels,
                                        const unsigned char *pixels, char *err, size_t err_len)
{
    if (!path || !pixels) return fail(err, err_len, GRAF_ERROR_NULL_HANDLE, "image_write: NULL path or pixels");
    std::string p(path);
    if (width <= 0 || height <= 0 || width > 65536 || height > 65536 ||
        (channels != 1 && channels != 3 && channels != 4))
        return fail(err, err_len, GRAF_ERROR_INVALID_ARGUMENT,
                    p + ": cannot write a " + std::to_string(width) + "x" + std::to_string(height) + "x" +
                        std::to_string(channels) + " image");
    std::string ext = extension_of(p);
    if (ext.empty()) return fail(err, err_len, GRAF_ERROR_INVALID_ARGUMENT, p + ": no file extension to pick a format");
    // Atomic: write "<path>.tmp-XXXXXX<ext>" (OpenImageIO picks the format from
    // the extension), then rename over path.
    std::string tmpl = p + ".tmp-XXXXXX" + ext;
    std::string tmp = tmpl;
    int fd = mkstemps(&tmp[0], (int)ext.size());
    if (fd < 0) return fail(err, err_len, GRAF_ERROR_IO, p + ": cannot create a temporary file beside it");
    close(fd);
    try {
        auto out = OIIO::ImageOutput::create(tmp);
        if (!out) {
            unlink(tmp.c_str());
            return fail(err, err_len, GRAF_ERROR_IO, p + ": no image writer for '" + ext + "'");
        }
        OIIO::ImageSpec spec(width, height, channels, OIIO::TypeDesc::UINT8);
        // Our pixels are straight (unassociated) alpha: store them as given.
        spec.attribute("oiio:UnassociatedAlpha", 1);
        bool ok = out->open(tmp, spec) && out->write_image(OIIO::TypeDesc::UINT8, pixels) && out->close();
        if (!ok) {
            std::string why = out->geterror();
            unlink(tmp.c_str());
            return fail(err, err_len, GRAF_ERROR_IO, p + ": writing failed (" + why + ")");
        }
    } catch (const std::exception &e) {
        unlink(tmp.c_str());
        return fail(err, err_len, GRAF_ERROR_IO, p + ": writing failed (" + e.what() + ")");
    }
    if (std::rename(tmp.c_str(), path) != 0) {
        unlink(tmp.c_str());
        return fail(err, err_len, GRAF_ERROR_IO, p + ": rename failed");
    }
    return GRAF_SUCCESS;
}

extern "C" graf_status graf_image_read(const char *path, int want_channels, graf_image *out, char *err,
                                       size_t err_len)
{
    if (!out) return fail(err, err_len, GRAF_ERROR_NULL_HANDLE, "image_read: out is NULL");
    std::memset(out, 0, sizeof *out);
    if (!path) return fail(err, err_len, GRAF_ERROR_NULL_HANDLE, "image_read: path is NULL");
    std::string p(path);
    if (want_channels != 0 && want_channels != 1 && want_channels != 3)
        return fail(err, err_len, GRAF_ERROR_INVALID_ARGUMENT, p + ": want_channels must be 0, 1 or 3");
    try {
        // Return alpha as stored, not premultiplied (OpenImageIO's default).
        OIIO::ImageSpec config;
        config.attribute("oiio:UnassociatedAlpha", 1);
        auto in = OIIO::ImageInput::open(p, &config);
        if (!in) return fail(err, err_len, GRAF_ERROR_IO, p + ": cannot read as an image (" + OIIO::geterror() + ")");
        const OIIO::ImageSpec &spec = in->spec();
        int w = spec.width, h = spec.height, c = spec.nchannels;
        if (w <= 0 || h <= 0 || c <= 0 || (size_t)w * h > ((size_t)1 << 28)) {
            in->close();
            return fail(err, err_len, GRAF_ERROR_PARSE, p + ": unsupported image size");
        }
        std::string buffer((size_t)w * h * c, '\0');
        if (!in->read_image(0, 0, 0, c, OIIO::TypeDesc::UINT8, &buffer[0])) {
            std::string why = in->geterror();
            in->close();
            return fail(err, err_len, GRAF_ERROR_PARSE, p + ": decoding failed (" + why + ")");
        }
        in->close();
        int oc = want_channels ? want_channels : c;
        unsigned char *px = static_cast<unsigned char *>(std::malloc((size_t)w * h * oc));
        if (!px) return fail(err, err_len, GRAF_ERROR_OUT_OF_HOST_MEMORY, p);
        const unsigned char *src = reinterpret_cast<const unsigned char *>(buffer.data());
        for (size_t i = 0; i < (size_t)w * h; ++i) {
            const unsigned char *s = src + i * c;
            unsigned char *d = px + i * oc;
            if (oc == c) {
                std::memcpy(d, s, (size_t)c);
            } else if (oc == 1) {  // luminance, Rec. 601 weights, rounded
                d[0] = c >= 3 ? (unsigned char)((299 * s[0] + 587 * s[1] + 114 * s[2] + 500) / 1000) : s[0];
            } else {  // oc == 3
                for (int k = 0; k < 3; ++k) d[k] = c >= 3 ? s[k] : s[0];
            }
        }
        out->width = w;
        out->height = h;
        out->channels = oc;
        out->pixels = px;
    } catch (const std::exception &e) {
        return fail(err, err_len, GRAF_ERROR_IO, p + ": reading failed (" + e.what() + ")");
    }
    return GRAF_SUCCESS;
}

extern "C" void graf_image_free(graf_image *image)
{
    if (!image) return;
    std::free(image->pixels);
    std::memset(image, 0, sizeof *image);
}
