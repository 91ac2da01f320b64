# The benchmark database: every frame of the default clips, mirrored, 32 views: 1,620 frames x 2 x 32 = 103,680 entries,
# with LSH and a first stage (128 principal components per part: the LSH session ranks with them, then re-scores exactly).
sources:
  - {}
selection:
  threshold_m2: 0.0         # keep every frame
mirror: true
views:
  mode: fixed
  yaws: 16
  pitches: [0.0, 25.0]
lsh:
  enabled: true             # per-part LSH for index="lsh" (k=14, L=16, U=2 by default)
first_stage:
  enabled: true
  dims: 128
