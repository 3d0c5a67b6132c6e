// image.cpp — the only C++ in libgraf_cl: a C shim over OpenImageIO for
// reading and writing 8-bit images. Exceptions never cross into C.
#include "graf_cl/image.h"

#include <OpenImageIO/filesystem.h>
#include <OpenImageIO/imageio.h>

#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

extern "C" {
#include "files.h"
}

namespace {

// OpenImageIO's messages can span lines: keep ours to one line of bounded length.
std::string one_line(std::string why)
{
    while (!why.empty() && (why.back() == '\n' || why.back() == ' ')) why.pop_back();
    for (char &c : why)
        if ((unsigned char)c < 0x20 || c == 0x7f) c = ' ';
    if (why.size() > 200) why = why.substr(0, 200) + "...";
    return why.empty() ? "no reason given" : why;
}

graf_status fail(char *err, size_t err_len, graf_status status, const std::string &msg)
{
    return graf_io_fail(err, err_len, status, "%s", one_line(msg).c_str());
}

std::string extension_of(const std::string &path)
{
    size_t dot = path.find_last_of('.');
    size_t slash = path.find_last_of('/');
    if (dot == std::string::npos || (slash != std::string::npos && dot < slash)) return "";
    return path.substr(dot);
}

// The error OpenImageIO recorded on an image (cleared), or the global one.
// OpenImageIO 2.4 can record an error while every call returned true and
// has_error() says false (a TIFF cut short reads "successfully"): a
// recorded message is a failure.
template <typename T> std::string error_of(T &image)
{
    std::string why = image.geterror();
    if (why.empty()) why = OIIO::geterror();
    return why;
}
template <typename T> bool recorded_error(T &image, std::string &why)
{
    std::string e = image.geterror();
    if (e.empty() && !image.has_error()) return false;
    if (why.empty()) why = e.empty() ? "unknown error" : e;
    return true;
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
    // The image is encoded into memory (OpenImageIO picks the format from
    // the extension), then written by the same atomic path as every other
    // file: PATH.tmp-XXXXXX, checked writes, fsync, rename. A full disk is an
    // error and never leaves a file under the final name; a temporary left by
    // a killed run ends in .tmp-XXXXXX, not the image's extension, so image
    // readers skip it.
    OIIO::ImageSpec spec(width, height, channels, OIIO::TypeDesc::UINT8);
    // Our pixels are straight (unassociated) alpha: store them as given.
    spec.attribute("oiio:UnassociatedAlpha", 1);
    std::vector<unsigned char> encoded;
    std::string why;
    try {
        OIIO::Filesystem::IOVecOutput memory(encoded);
        auto out = OIIO::ImageOutput::create(p, &memory);
        if (!out) return fail(err, err_len, GRAF_ERROR_INVALID_ARGUMENT, p + ": no image writer for '" + ext + "'");
        if (out->supports("ioproxy")) {
            bool ok = out->open(p, spec) && out->write_image(OIIO::TypeDesc::UINT8, pixels);
            ok = out->close() && ok;
            if (!ok) why = error_of(*out);
            if (recorded_error(*out, why) || encoded.empty()) ok = false;
            if (ok) {
                graf_io_piece piece = {encoded.data(), encoded.size()};
                return graf_io_write_atomic(path, &piece, 1, err, err_len);
            }
            why = "encoding failed: " + why;
        }
    } catch (const std::exception &e) {
        why = e.what();
    }
    // Formats that cannot encode into memory (TIFF in OpenImageIO 2.4) are
    // written to the temporary file by name and flushed and checked here.
    why.clear();
    std::string tmp = p + ".tmp-XXXXXX";
    int fd = mkstemp(&tmp[0]);
    if (fd < 0) return fail(err, err_len, GRAF_ERROR_IO, p + ": cannot create a temporary file beside it (" + std::strerror(errno) + ")");
    close(fd);
    bool ok = false;
    try {
        auto out = OIIO::ImageOutput::create(p);
        ok = out && out->open(tmp, spec) && out->write_image(OIIO::TypeDesc::UINT8, pixels);
        ok = out && out->close() && ok;
        if (!ok) why = out ? error_of(*out) : OIIO::geterror();
        if (out && recorded_error(*out, why)) ok = false;
    } catch (const std::exception &e) {
        ok = false;
        why = e.what();
    }
    struct stat sb;
    if (ok && ((fd = open(tmp.c_str(), O_RDONLY | O_CLOEXEC)) < 0 || fsync(fd) != 0 || fstat(fd, &sb) != 0 ||
               sb.st_size == 0)) {
        ok = false;
        why = std::string("flushing to disk failed: ") + std::strerror(errno);
    }
    if (fd >= 0) close(fd);
    if (ok) chmod(tmp.c_str(), 0644); // mkstemp makes 0600; not fatal
    if (ok && std::rename(tmp.c_str(), path) != 0) {
        ok = false;
        why = std::string("rename failed: ") + std::strerror(errno);
    }
    if (!ok) {
        unlink(tmp.c_str());
        return fail(err, err_len, GRAF_ERROR_IO, p + ": writing failed (" + why + ")");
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
    // A FIFO or device is refused here: OpenImageIO would wait on it. (The
    // file is opened by name, not decoded from memory: OpenImageIO 2.4's PNG
    // reader leaks on a truncated file read through a memory proxy.)
    graf_status st = graf_io_check_regular(path, err, err_len);
    if (st != GRAF_SUCCESS) return st;
    try {
        // Return alpha as stored, not premultiplied (OpenImageIO's default).
        OIIO::ImageSpec config;
        config.attribute("oiio:UnassociatedAlpha", 1);
        auto in = OIIO::ImageInput::open(p, &config);
        if (!in) return fail(err, err_len, GRAF_ERROR_PARSE, p + ": cannot read as an image (" + OIIO::geterror() + ")");
        const OIIO::ImageSpec &spec = in->spec();
        int w = spec.width, h = spec.height, c = spec.nchannels;
        if (w <= 0 || h <= 0 || c <= 0 || c > 64 || (size_t)w * h > ((size_t)1 << 28)) {
            in->close();
            return fail(err, err_len, GRAF_ERROR_PARSE, p + ": unsupported image size");
        }
        std::string buffer((size_t)w * h * c, '\0');
        // A truncated file can "succeed" with the error only recorded.
        std::string why;
        bool ok = in->read_image(0, 0, 0, c, OIIO::TypeDesc::UINT8, &buffer[0]);
        if (!ok) why = error_of(*in);
        if (recorded_error(*in, why)) ok = false;
        if (!in->close() && ok) {
            ok = false;
            why = error_of(*in);
        }
        if (!ok) return fail(err, err_len, GRAF_ERROR_PARSE, p + ": decoding failed (" + why + ")");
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
