# The GRAF layout with GRAF's carla camera (configs/carla.yaml: fov 30,
# radius 10, full azimuth, polar 0…85°), white background.
shading: lambert
light: {direction: [0.3, 0.5, 1.0], frame: camera, intensity: 0.8}
ambient: 0.25
antialias: {samples: 4}
background: [1, 1, 1]
graf:
  fov: 30
  radius: 10
  u: "0,1"
  v: "0,0.45642"
  views: 62
  object_radius: 2
