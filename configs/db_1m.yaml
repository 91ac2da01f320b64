# A million-entry database: every frame of the default clips and of the real mocap in
# ../shared/data (CMU BVH, CMU ASF/AMC, endorphin), mirrored, 60 views:
# 16,746 poses x 60 = 1,004,760 entries (a 10 GB file), with LSH and a first stage.
# Build: sketchfit build-db --config configs/db_1m.yaml --out db_1m.npz [--scheduler local:2]
sources:
  - {}
  - {path: ../../shared/data/cmu_bvh, unit_m: null}
  - {path: ../../shared/data/cmu_asf_amc}
  - {path: ../../shared/data/asf_amc_endorphin}
selection:
  threshold_m2: 0.0         # keep every frame
mirror: true
views:
  mode: fixed
  yaws: 20
  pitches: [0.0, 15.0, 30.0]
lsh:
  enabled: true             # per-part LSH (k=14, L=16, U=2)
first_stage:
  enabled: true             # 128 principal components per part, float16 (1.8 GB at 1M entries)
  dims: 128
graph:
  # HNSW over the first stage of each part whose buckets admit > max_share of the rows. Off: at
  # 1M a trunk graph made strokes faster (median 84 against 103 ms) but cost recall (0.918 against 0.966),
  # because a range-filtered HNSW search misses within a narrow run of rows (report/scale.md)
  enabled: false
  max_share: 0.05
