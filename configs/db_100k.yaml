# The benchmark database: every frame of the default clips, mirrored, 28 views (>= 100k entries).
sources:
  - {}
selection:
  threshold_m2: 0.0         # keep every frame
mirror: true
views:
  mode: fixed
  yaws: 14
  pitches: [0.0, 25.0]
