/* fuzz_scene.c — graf_scene_file_parse (scene YAML over the config reader). */
#include "fuzz.h"
#include "graf_cl/scene.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    graf_scene_file f;
    char err[512];
    fuzz_accepted = graf_scene_file_parse((const char *)data, size, "fuzz.yaml", &f, err, sizeof err) == GRAF_SUCCESS;
    return 0;
}

void fuzz_seeds(fuzz_emit_fn emit, void *user)
{
    static const char scene[] =
        "precision: float32\nshading: specular\nlight:\n  direction: [-0.4, 0.6, 0.7]\n  frame: camera\n"
        "  intensity: 0.75\nspecular: {strength: 0.3, shininess: 32}\nambient: 0.3\nshadows:\n  strength: 0.5\n"
        "  bias: 0.0001\nantialias: 4\nbackground: [1, 1, 1]\naubry: {distance: 2.5, margin: 0.04}\n"
        "graf: {fov: 30, radius: \"9.5,10.5\", u: \"0,1\", v: \"0.25,0.45\", views: 8, object_radius: 2}\n"
        "meshes: {colour: [0.7, 0.7, 0.7]}\n";
    emit("full", scene, sizeof scene - 1, user);
}
