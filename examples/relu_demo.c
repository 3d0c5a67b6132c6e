/* relu_demo.c — the smallest program that links libgraf_cl:
 *   cc relu_demo.c $(pkg-config --cflags --libs graf_cl) -o relu_demo */
#include <graf_cl.h>

#include <stdio.h>

int main(void)
{
    graf_set_log_callback(graf_log_to_stderr, NULL);
    graf_context *ctx = NULL;
    graf_status st = graf_context_create_default(NULL, &ctx); /* honours GRAF_CL_DEVICE */
    if (st != GRAF_SUCCESS) return 1;

    float host[7] = {-3, -1.5f, -0.25f, 0, 0.5f, 2, 8};
    cl_int err;
    cl_mem buf = clCreateBuffer(graf_context_cl_context(ctx), CL_MEM_READ_WRITE | CL_MEM_COPY_HOST_PTR,
                                sizeof host, host, &err);
    if (err != CL_SUCCESS) {
        graf_context_release(ctx);
        return 1;
    }
    graf_tensor x = graf_tensor_1d(buf, 0, GRAF_DTYPE_FLOAT32, 7);
    st = graf_relu_forward(ctx, &x, &x, NULL); /* in place is allowed element-wise */
    if (st == GRAF_SUCCESS)
        err = clEnqueueReadBuffer(graf_context_queue(ctx), buf, CL_TRUE, 0, sizeof host, host, 0,
                                  NULL, NULL);
    if (st != GRAF_SUCCESS || err != CL_SUCCESS)
        fprintf(stderr, "relu_demo: %s\n", graf_context_last_error(ctx));
    else
        for (int i = 0; i < 7; ++i) printf("%g%s", host[i], i < 6 ? " " : "\n");
    clReleaseMemObject(buf);
    graf_context_release(ctx);
    return st == GRAF_SUCCESS && err == CL_SUCCESS ? 0 : 1;
}
