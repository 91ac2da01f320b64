# The default database: the DeepMimic clips inside pybullet, every representative frame
# and its mirror image, 12 yaws x 2 pitches. `sketchfit build-db --config configs/db_default.yaml`
sources:
  - {}                      # no path: the embedded DeepMimic clips
selection:
  window: 5                 # frames per KGP window (at 30 fps)
  threshold_m2: 0.002       # keep a frame when its KGP distance to the last kept one exceeds this
  fps: 30.0
mirror: true
views:
  mode: fixed               # fixed | optimal
  yaws: 12
  pitches: [0.0, 20.0]
descriptor:
  radial: 18
  angular: 30
