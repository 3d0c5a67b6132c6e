expname: carla_128
data:
  imsize: 128
  datadir: data/carla
  type: carla
  radius: 10.
  near: 7.5
  far: 12.5
  fov: 30.0
