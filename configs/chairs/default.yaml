# The chairs generator (docs/chairs.md): the authors' 64-px network, trained
# with Adam as the PAMI version / NYU re-implementation (chairs.md §A.4).
data:
  path: data/chairs64        # graf-cl dataset chairs --out data/chairs64
size: 64
batch: 64
lr: 5.0e-4
beta1: 0.9
beta2: 0.999
eps: 1.0e-6
plateau: {factor: 0.5, patience: 2}   # ReduceLROnPlateau on the held-out loss
eval_every: 500                       # iterations per held-out evaluation ("epoch")
loss: {mask: squared, lambda: 0.1}    # per-image SSE of RGB + 0.1 · squared mask error
target: black                         # the authors' RGB target: image × mask
split: default                        # 8 of 62 views per chair held out
augment:                              # the authors' spreads and ramp (chairs.md §A.1)
  c0: 0.0
  c1: 1.0
  gamma: 1.0e-5
  spread: {dx: 0.1, dy: 0.1, angle: 0.2, zoom: 0.3, squeeze: 0.1, saturation: 0.7, brightness: 0.7, hue: 1.5}
seed: 0
