// image_anim.cpp — animated GIFs through OpenImageIO: its GIF writer takes one
// subimage per frame and the frame rate as "FramesPerSecond". The animation
// is encoded into memory and written by the atomic writer every file uses.
// Exceptions never cross into C.
#include "graf_cl/image.h"

#include <OpenImageIO/filesystem.h>
#include <OpenImageIO/imageio.h>

#include <cctype>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

extern "C" {
#include "files.h"
}

namespace {

// OpenImageIO's messages can span lines: keep ours to one line.
std::string one_line(std::string why)
{
    for (char &c : why)
        if ((unsigned char)c < 0x20 || c == 0x7f) c = ' ';
    while (!why.empty() && why.back() == ' ') why.pop_back();
    if (why.size() > 200) why = why.substr(0, 200) + "...";
    return why.empty() ? "no reason given" : why;
}

graf_status fail(char *err, size_t err_len, graf_status status, const std::string &msg)
{
    return graf_io_fail(err, err_len, status, "%s", msg.c_str());
}

std::string shown(double v)
{
    char buf[32];
    std::snprintf(buf, sizeof buf, "%g", v);
    return buf;
}

bool ends_with_gif(const std::string &path)
{
    if (path.size() < 4) return false;
    std::string ext = path.substr(path.size() - 4);
    for (char &c : ext) c = (char)std::tolower((unsigned char)c);
    return ext == ".gif";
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
                    p + ": frames per second must be in [0.5, 100], got " + shown(fps));
    if (!ends_with_gif(p)) return fail(err, err_len, GRAF_ERROR_INVALID_ARGUMENT, p + ": an animation's name must end in .gif");

    const size_t frame_pixels = (size_t)width * (size_t)height;
    std::vector<unsigned char> encoded;
    std::string why;
    bool ok = false;
    try {
        OIIO::Filesystem::IOVecOutput memory(encoded);
        auto out = OIIO::ImageOutput::create(p, &memory);
        if (!out || !out->supports("ioproxy") || !out->supports("multiimage") || !out->supports("appendsubimage"))
            return fail(err, err_len, GRAF_ERROR_IO, p + ": this OpenImageIO has no animated GIF writer");
        OIIO::ImageSpec spec(width, height, 3, OIIO::TypeDesc::UINT8);
        // A rational frame rate in thousandths, so 7.5 fps stays 7.5.
        int rate[2] = {(int)std::lround(fps * 1000.0), 1000};
        spec.attribute("FramesPerSecond", OIIO::TypeRational, rate);
        spec.attribute("oiio:Movie", 1);
        spec.attribute("gif:LoopCount", 0);  // loop forever
        std::vector<unsigned char> rgb(channels == 1 ? frame_pixels * 3 : 0);
        ok = out->open(p, spec, OIIO::ImageOutput::Create);
        for (size_t f = 0; ok && f < n_frames; ++f) {
            const unsigned char *src = frames + f * frame_pixels * (size_t)channels;
            if (channels == 1) {  // grey → RGB (GIF frames are palette images of RGB)
                for (size_t i = 0; i < frame_pixels; ++i) rgb[3 * i] = rgb[3 * i + 1] = rgb[3 * i + 2] = src[i];
                src = rgb.data();
            }
            if (f > 0) ok = out->open(p, spec, OIIO::ImageOutput::AppendSubimage);
            ok = ok && out->write_image(OIIO::TypeDesc::UINT8, src);
        }
        ok = out->close() && ok;
        // OpenImageIO 2.4 may record an error while its calls return true.
        bool recorded = out->has_error();
        why = out->geterror();
        if (recorded || !why.empty()) ok = false;
        if (!ok && why.empty()) why = OIIO::geterror();
        if (encoded.empty()) ok = false;
    } catch (const std::exception &e) {
        ok = false;
        why = e.what();
    }
    if (!ok) return fail(err, err_len, GRAF_ERROR_IO, p + ": encoding the animation failed (" + one_line(why) + ")");
    graf_io_piece piece = {encoded.data(), encoded.size()};
    return graf_io_write_atomic(path, &piece, 1, err, err_len);
}
