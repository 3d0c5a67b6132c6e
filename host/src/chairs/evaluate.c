/* evaluate.c — the paper's unseen-view comparison (graf_cl/chairs.h):
 * the network's held-out renderings and the nearest training view of the
 * same chair, each against the held-out image, per-pixel squared error. */
#include "chairs_internal.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

/* The training view of the same chair whose camera direction is closest. */
static size_t nearest_training_view(const graf_chairs_data *d, size_t i)
{
    const double r = acos(-1.0) / 180.0;
    const ch_view *v = &d->views[i];
    size_t best = i;
    double best_cos = -2.0;
    for (size_t j = 0; j < d->count; ++j) {
        const ch_view *w = &d->views[j];
        if (w->model != v->model || w->heldout) continue;
        double c = sin(v->elevation * r) * sin(w->elevation * r) +
                   cos(v->elevation * r) * cos(w->elevation * r) * cos((v->azimuth - w->azimuth) * r);
        if (c > best_cos) {
            best_cos = c;
            best = j;
        }
    }
    return best;
}

static double clamp01(double x) { return x < 0 ? 0 : x > 1 ? 1 : x; }

/* rgb (+ coverage) as an image on white in [0, 1]: black targets carry colour × mask. */
static double on_white(double rgb, double coverage, graf_augment_background bg)
{
    return clamp01(bg == GRAF_AUGMENT_BLACK ? rgb + (1.0 - coverage) : rgb);
}

graf_status graf_chairs_evaluate(graf_chairs *net, const graf_chairs_data *d, const graf_chairs_loss_config *lcfg,
                                 graf_augment_background bg, size_t batch, graf_chairs_eval *out)
{
    if (!net || !d || !lcfg || !out) return graf_fail(net ? net->ctx : NULL, GRAF_ERROR_NULL_HANDLE, "chairs_evaluate: NULL argument");
    if (net->cfg.dtype != GRAF_DTYPE_FLOAT32)
        return graf_fail(net->ctx, GRAF_ERROR_UNSUPPORTED, "chairs_evaluate: float32 networks only");
    if (net->cfg.classes != d->classes)
        return graf_fail(net->ctx, GRAF_ERROR_CONFIG, "chairs_evaluate: the network knows %u chairs, the data has %zu",
                         net->cfg.classes, d->classes);
    if (batch < 1) batch = 1;
    memset(out, 0, sizeof *out);
    graf_context *ctx = net->ctx;
    cl_command_queue q = graf_context_queue(ctx);
    const size_t S = net->cfg.size, C = d->classes, img = 3 * S * S, B = batch;
    const size_t side = d->side, nhwc[4] = {d->count, side, side, 4};
    graf_status st = GRAF_SUCCESS;
    cl_mem idx = ch_buffer(net, 2 * B, &st, "indices"); /* float32-sized slots hold cl_uint */
    cl_mem cls = ch_buffer(net, B * C, &st, "class"), view = ch_buffer(net, B * 4, &st, "view");
    cl_mem theta = ch_buffer(net, B * 8, &st, "theta");
    cl_mem bufs[6];
    for (int k = 0; k < 6; ++k) bufs[k] = ch_buffer(net, B * img, &st, "images");
    float *host = malloc((B * C + B * 4 + 6 * B * img) * sizeof(float));
    cl_uint *hidx = malloc(2 * B * sizeof(cl_uint));
    if (!st && (!host || !hidx)) st = graf_fail(ctx, GRAF_ERROR_OUT_OF_HOST_MEMORY, "chairs_evaluate");
    float *h_cls = host, *h_view = host ? host + B * C : NULL, *h_img = host ? host + B * C + B * 4 : NULL;
    if (!st) {
        const cl_uchar z = 0;
        cl_int e = clEnqueueFillBuffer(q, theta, &z, 1, 0, B * 8 * sizeof(float), 0, NULL, NULL);
        if (e) st = graf_fail(ctx, (graf_status)e, "chairs_evaluate: zeroing theta");
    }
    double sum_net = 0, sum_nn = 0, sum_loss = 0;
    size_t i = 0;
    while (!st && i < d->count) {
        size_t n = 0;
        memset(h_cls, 0, B * C * sizeof(float));
        for (; i < d->count && n < B; ++i) {
            if (!d->views[i].heldout) continue;
            hidx[n] = (cl_uint)i;
            hidx[B + n] = (cl_uint)nearest_training_view(d, i);
            h_cls[n * C + d->views[i].model] = 1.0f;
            double vv[4];
            graf_chairs_view_vector(d->views[i].elevation, d->views[i].azimuth, vv);
            for (int k = 0; k < 4; ++k) h_view[4 * n + k] = (float)vv[k];
            ++n;
        }
        if (!n) break;
        cl_int e = clEnqueueWriteBuffer(q, idx, CL_FALSE, 0, 2 * B * sizeof(cl_uint), hidx, 0, NULL, NULL);
        if (!e) e = clEnqueueWriteBuffer(q, cls, CL_FALSE, 0, n * C * sizeof(float), h_cls, 0, NULL, NULL);
        if (!e) e = clEnqueueWriteBuffer(q, view, CL_TRUE, 0, n * 4 * sizeof(float), h_view, 0, NULL, NULL);
        if (e) {
            st = graf_fail(ctx, (graf_status)e, "chairs_evaluate: uploading a batch");
            break;
        }
        graf_tensor t_cls = graf_tensor_2d(cls, 0, GRAF_DTYPE_FLOAT32, n, C);
        graf_tensor t_view = graf_tensor_2d(view, 0, GRAF_DTYPE_FLOAT32, n, 4);
        graf_tensor t_theta = graf_tensor_2d(theta, 0, GRAF_DTYPE_FLOAT32, n, 8);
        graf_tensor t[6];
        for (int k = 0; k < 6; ++k) t[k] = ch_img(net, bufs[k], n, 3, S); /* rgb, mask, target ×2, neighbour ×2 */
        st = graf_augment_target_u8(ctx, d->images, 0, nhwc, idx, 0, &t_theta, bg, &t[2], &t[3], NULL);
        if (!st) st = graf_augment_target_u8(ctx, d->images, 0, nhwc, idx, B * sizeof(cl_uint), &t_theta, bg, &t[4],
                                             &t[5], NULL);
        if (!st) st = graf_chairs_forward(net, &t_cls, &t_view, &t_theta, &t[0], &t[1]);
        graf_chairs_loss_value lv;
        if (!st) st = graf_chairs_loss(net, &t[0], &t[1], &t[2], &t[3], lcfg, &lv, NULL, NULL);
        for (int k = 0; k < 6 && !st; ++k)
            if (clEnqueueReadBuffer(q, bufs[k], CL_TRUE, 0, n * img * sizeof(float), h_img + k * B * img, 0, NULL, NULL))
                st = graf_fail(ctx, GRAF_ERROR_IO, "chairs_evaluate: reading images");
        if (st) break;
        sum_loss += lv.total * (double)n;
        const float *rgb = h_img, *mask = h_img + B * img, *tr = h_img + 2 * B * img, *tm = h_img + 3 * B * img,
                    *nr = h_img + 4 * B * img, *nm = h_img + 5 * B * img;
        for (size_t p = 0; p < n * img; ++p) {
            double m = mask[p];
            m = lcfg->mask_loss == GRAF_CHAIRS_MASK_BCE ? 1.0 / (1.0 + exp(-m)) : clamp01(m);
            const double want = on_white(tr[p], tm[p], bg);
            const double a = on_white(rgb[p], m, bg) - want, b = on_white(nr[p], nm[p], bg) - want;
            sum_net += a * a;
            sum_nn += b * b;
        }
        out->views += n;
    }
    if (!st && out->views) {
        const double pixels = (double)out->views * (double)img;
        out->network_error = sum_net / pixels;
        out->neighbour_error = sum_nn / pixels;
        out->heldout_loss = sum_loss / (double)out->views;
    }
    free(host);
    free(hidx);
    cl_mem all[] = {idx, cls, view, theta, bufs[0], bufs[1], bufs[2], bufs[3], bufs[4], bufs[5]};
    for (size_t k = 0; k < sizeof all / sizeof *all; ++k)
        if (all[k]) clReleaseMemObject(all[k]);
    return st;
}
