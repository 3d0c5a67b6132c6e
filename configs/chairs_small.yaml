# The README's main job: GRAF on the built-in chairs, small enough for a CPU.
#   graf-cl dataset chairs --layout graf --models 32 --size 32 --seed 1 --out data/chairs_graf
#   graf-cl train configs/chairs_small.yaml --minutes 15
# Merged over GRAF's configs/default.yaml like GRAF's own files: a key not
# named here keeps GRAF's value (docs/training.md lists them all).
expname: chairs_small
data:
  datadir: data/chairs_graf/images   # graf-cl dataset chairs --layout graf writes images/ here
  type: chairs                 # informative: no crop, no flip (GRAF's carla/cub pipeline)
  imsize: 32                   # images resized to 32²: a 16² patch at scale 1 is the whole image at half resolution
  white_bkgd: True             # the chair renderer's background is white
  # The renderer's GRAF-layout camera (configs/scenes/chairs.yaml, graf: section):
  fov: 30                      # degrees, full angle → focal 59.7 px at 32²
  radius: 10                   # a fixed camera distance
  umin: 0                      # azimuth 0 …
  umax: 1                      # … 360°
  vmin: 0.25                   # polar angle 60° (30° above the horizon) …
  vmax: 0.45642                # … 85° (5° above), as graf.v "0.25,0.45642"
  # The chair is normalised into a sphere of radius 2 (graf.object_radius) at
  # the origin, so along the optical axis it lies within depths 8 … 12.
  near: 8
  far: 12
nerf:
  netdepth: 4                  # 4 layers (no skip: GRAF's skip is after layer 4) …
  netwidth: 64                 # … of 64 (colour branch 32): ~1/30 of GRAF's 8×256 per point, so that 15
                               # minutes on 2 cores are ~1000 iterations (128 wide: ~3× slower per iteration)
  multires: 6                  # frequencies 1 … 32 per unit: enough for 32² (a pixel is 0.17 units at the chair)
  multires_views: 4            # GRAF's; the light is fixed to the camera, so shading depends on the view
  N_samples: 24                # 0.17 units apart over depths 8 … 12, about one pixel's footprint
  perturb: 1.                  # GRAF's stratified jitter
  raw_noise_std: 1.            # GRAF's density noise, decreasing to 0 over 5000 iterations
  decrease_noise: True
z_dist:
  dim: 64                      # 32 shape + 32 appearance (GRAF: 128 + 128): 32 chair models, a few colours
  dim_appearance: 32
ray_sampler:
  N_samples: 256               # 16² patches (GRAF: 32²): a quarter of GRAF's rays per image
  min_scale: 0.5               # scale 0.5 samples the 32² image at its own resolution
  max_scale: 1.
  scale_anneal: 0              # no annealing: [0.5, 1] from the start — whole images (the silhouette) and
                               # full-resolution parts from the first iteration of a short run
discriminator:
  ndf: 32                      # libgraf_cl's 16² D (GRAF's 32² one without its first stage): 3 → 128 → 256 → 1,
  hflip: False                 # 0.53 M weights, in proportion to the small generator
training:
  outdir: ./results
  batch_size: 8                # GRAF's: 8 real + 8 fake 16² patches per step
  lr_g: 0.0005                 # GRAF's RMSprop learning rates and R1 weight (per pixel)
  lr_d: 0.0001
  reg_param: 10.
  take_model_average: true
  model_average_beta: 0.99     # a short run: the EMA forgets in ~100 iterations (GRAF: 0.999, ~1000)
  print_every: 10
  sample_every: 100            # iterations between test grids
  save_every: 60               # seconds between checkpoints
  backup_every: 1000
  seed: 0
