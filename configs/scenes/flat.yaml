# Silhouette-style renders: flat colours, no lighting, shadows or
# antialiasing compiled in; the cheapest renderer.
shading: flat
background: [1, 1, 1]
