# The smallest GRAF configuration the tests train: seconds per iteration on
# PoCL. Not meant to learn anything; every path of the iteration still runs
# (jitter, density noise, R1, EMA, both schedules).
expname: chairs_tiny
data:
  datadir: data/chairs_tiny/images
  type: chairs
  imsize: 32
  white_bkgd: True
  fov: 30                      # the chair renderer's GRAF camera (configs/scenes/chairs.yaml)
  radius: 9.5,10.5             # a range, so the per-ray near/far shift runs too
  umin: 0
  umax: 1
  vmin: 0.25
  vmax: 0.45642
  near: 7.5
  far: 12.5
nerf:
  netdepth: 2                  # 2 layers of 32 (colour branch 16)
  netwidth: 32
  multires: 4
  multires_views: 2
  N_samples: 8
z_dist:
  dim: 16                      # 8 shape + 8 appearance
  dim_appearance: 8
ray_sampler:
  N_samples: 256               # 16² patches: the smallest discriminator (libgraf_cl's 16² variant)
  min_scale: 0.25              # GRAF's sampler with annealing (scales in [0.9, 1] at first)
  max_scale: 1.
  scale_anneal: 0.0025
discriminator:
  ndf: 8                       # 3 → 32 → 64 → 1
training:
  outdir: ./results
  batch_size: 2
  lr_anneal_every: 2,4         # milestones inside a short test run
  print_every: 1
  sample_every: 1000
  save_every: 3600
  backup_every: 1000
  seed: 0
