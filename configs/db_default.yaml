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
lsh:
  enabled: auto             # per-part LSH from 50,000 entries (this one has 30,816: exact scans)
first_stage:
  enabled: auto             # 128 principal components per part from 200,000 entries (AUTO_FIRST_STAGE_ENTRIES)
graph:
  # no graph index at any size measured: at 1M entries its range-filtered search lost recall
  # (0.918 against 0.966 on the LSH buckets); set enabled: true to build one (report/scale.md)
  enabled: false
