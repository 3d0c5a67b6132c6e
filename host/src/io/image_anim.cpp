// image_anim.cpp — animated GIFs through OpenImageIO (its GIF writer takes
// one subimage per frame and the frame rate as "FramesPerSecond").
// Exceptions never cross into C.
#include "graf_cl/image.h"

#include <OpenImageIO/imageio.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <fcntl.h>
#include <sys/stat.h>
#include <string>
#include <unistd.h>
#include <vector>

extern "C" graf_status graf_fail(graf_context *ctx, graf_status status, const char *fmt, ...);

namespace {

graf_status fail(char *err, size_t err_len, graf_status status, const std::string &msg)
{
    if (err && err_len) std::snprintf(err, err_len, "%s", msg.c_str());
    return graf_fail(nullptr, status, "%s", msg.c_str());
}

bool ends_with_gif(const std::string &path)
{
    if (path.size() < 4) return false;
    std::string ext = path.substr(path.size() - 4);
    for (char &c : ext) c = (char)std::tolower((unsigned char)c);
    return ext == ".gif";
}

// Flushes the finished temporary file so the rename publishes whole frames.
bool sync_file(const std::string &path)
{
    int fd = open(path.c_str(), O_RDONLY);
    if (fd < 0) return false;
    bool ok = fsync(fd) == 0;
    close(fd);
    return ok;
}

}  // namespace

extern "C" graf_status graf_image_write_gif(const char *path, int width, int height, int channels,
                                            const unsigned char *frames, size_t n_frames, double fps,
                                            char *err, size_t err_len)
{
    if (!path || !frames) return fail(err, err_len, GRAF_ERROR_NULL_HANDLE, "image_write_gif: NULL path or frames");
    std::string p(path);
    if (width <= 0 || height <= 0 || width > 65535 || height > 65535 || (channels != 1 && channels != 3))
        return fail(err, err_len, GRAF_ERROR_INVALID_ARGUMENT,
                    p + ": cannot write a " + std::to_string(width) + "x" + std::to_string(height) + "x" +
                        std::to_string(channels) + " animation (1 or 3 channels)");
    if (n_frames == 0 || n_frames > 100000)
        return fail(err, err_len, GRAF_ERROR_INVALID_ARGUMENT,
                    p + ": an animation needs 1 to 100000 frames, got " + std::to_string(n_frames));
    // GIF delays are whole hundredths of a second: 0.5 … 100 frames per second.
    if (!(fps >= 0.5 && fps <= 100))
        return fail(err, err_len, GRAF_ERROR_INVALID_ARGUMENT,
                    p + ": frames per second must be in [0.5, 100], got " + std::to_string(fps));
    if (!ends_with_gif(p)) return fail(err, err_len, GRAF_ERROR_INVALID_ARGUMENT, p + ": an animation's name must end in .gif");

    // Atomic: write "<path>.tmp-XXXXXX.gif" (OpenImageIO picks the writer from
    // the extension), flush it, then rename it over path.
    std::string tmp = p + ".tmp-XXXXXX.gif";
    int fd = mkstemps(&tmp[0], 4);
    if (fd < 0) return fail(err, err_len, GRAF_ERROR_IO, p + ": cannot create a temporary file beside it");
    // mkstemps makes the file private (0600); give it the permissions a plain
    // fopen would (0666 less the umask).
    mode_t mask = umask(0);
    umask(mask);
    fchmod(fd, 0666 & ~mask);
    close(fd);
    const size_t frame_pixels = (size_t)width * (size_t)height;
    try {
        auto out = OIIO::ImageOutput::create(tmp);
        if (!out || !out->supports("multiimage") || !out->supports("appendsubimage")) {
            unlink(tmp.c_str());
            return fail(err, err_len, GRAF_ERROR_IO, p + ": this OpenImageIO has no animated GIF writer");
        }
        OIIO::ImageSpec spec(width, height, 3, OIIO::TypeDesc::UINT8);
        // A rational frame rate in thousandths, so 7.5 fps stays 7.5.
        int rate[2] = {(int)std::lround(fps * 1000.0), 1000};
        spec.attribute("FramesPerSecond", OIIO::TypeRational, rate);
        spec.attribute("oiio:Movie", 1);
        spec.attribute("gif:LoopCount", 0);  // loop forever
        std::vector<unsigned char> rgb(channels == 1 ? frame_pixels * 3 : 0);
        bool ok = out->open(tmp, spec, OIIO::ImageOutput::Create);
        for (size_t f = 0; ok && f < n_frames; ++f) {
            const unsigned char *src = frames + f * frame_pixels * (size_t)channels;
            if (channels == 1) {  // grey → RGB (GIF frames are palette images of RGB)
                for (size_t i = 0; i < frame_pixels; ++i) rgb[3 * i] = rgb[3 * i + 1] = rgb[3 * i + 2] = src[i];
                src = rgb.data();
            }
            if (f > 0) ok = out->open(tmp, spec, OIIO::ImageOutput::AppendSubimage);
            ok = ok && out->write_image(OIIO::TypeDesc::UINT8, src);
        }
        ok = ok && out->close();
        if (!ok) {
            std::string why = out->geterror();
            unlink(tmp.c_str());
            return fail(err, err_len, GRAF_ERROR_IO, p + ": writing failed (" + why + ")");
        }
    } catch (const std::exception &e) {
        unlink(tmp.c_str());
        return fail(err, err_len, GRAF_ERROR_IO, p + ": writing failed (" + e.what() + ")");
    }
    if (!sync_file(tmp) || std::rename(tmp.c_str(), path) != 0) {
        unlink(tmp.c_str());
        return fail(err, err_len, GRAF_ERROR_IO, p + ": could not flush and rename the finished file");
    }
    return GRAF_SUCCESS;
}
