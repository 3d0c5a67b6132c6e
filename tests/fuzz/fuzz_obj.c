/* fuzz_obj.c — graf_scene_load_obj, then a BVH over what it accepted. */
#include "fuzz.h"
#include "graf_cl/scene.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    const char *path = fuzz_write_temp(data, size, ".obj");
    graf_scene *s = NULL;
    char err[512];
    fuzz_accepted = 0;
    if (!path || graf_scene_create(&s) != GRAF_SUCCESS) return 0;
    fuzz_accepted = graf_scene_load_obj(s, path, (const double[3]){0.5, 0.5, 0.5}, err, sizeof err) == GRAF_SUCCESS;
    graf_bvh bvh;
    if (fuzz_accepted && graf_bvh_build(s, 4, &bvh, err, sizeof err) == GRAF_SUCCESS) graf_bvh_free(&bvh);
    graf_scene_free(s);
    return 0;
}

void fuzz_seeds(fuzz_emit_fn emit, void *user)
{
    static const char tetra[] = "# a tetrahedron\nv 0 0 0\nv 1 0 0\nv 0 1 0 1\nv 0 0 1 0.5 0.5 0.5\n"
                                "vn 0 0 1\nvt 0 0\ng x\nf 1 2 3\nf 1//1 2//1 4//1\nf 1/1/1 3/1/1 4/1/1\nf -1 -2 -3\n";
    emit("tetra", tetra, sizeof tetra - 1, user);
}
