# The default scene of `graf-cl dataset` (graf_scene_file_default() equals
# this file; tests/c/test_scene.c checks). docs/scene.md describes every key.
# Effects named here are compiled into the renderer; the others are not.
shading: lambert            # flat | lambert | specular (= Lambert + highlight)
light:
  direction: [-0.4, 0.6, 0.7]   # towards the light: from the upper left, in front
  frame: camera                 # fixed relative to the camera, as chairs.md §B.4
  intensity: 0.75
ambient: 0.3
shadows:
  strength: 0.5
  bias: 1e-4
antialias:
  samples: 4
background: [1, 1, 1]       # white, as the Aubry renders
aubry:
  distance: 2.5             # camera distance / model radius (file names: r250)
  margin: 0.04              # border around the object, fraction of its longer side
graf:
  fov: 30
  radius: 10
  u: "0,1"                  # azimuth 0…360°
  v: "0.25,0.45642"         # polar angle 60…85°: 5…30° above the horizon
  views: 62
  object_radius: 2
meshes:
  colour: [0.7, 0.7, 0.7]
