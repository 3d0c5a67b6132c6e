# Every effect on: Lambert + Blinn-Phong highlight, shadows, ambient,
# 9 samples per pixel, a grey background; the light fixed in the world.
shading: specular
light:
  direction: [0.5, -0.3, 1.0]
  frame: world
  intensity: 0.8
specular:
  strength: 0.35
  shininess: 40
ambient: 0.2
shadows:
  strength: 0.7
antialias:
  samples: 9
background: [0.85, 0.85, 0.85]
