# The default clips plus the real mocap in ../shared/data (CMU BVH, CMU ASF/AMC, endorphin).
sources:
  - {}
  - {path: ../../shared/data/cmu_bvh, unit_m: null}
  - {path: ../../shared/data/cmu_asf_amc}
  - {path: ../../shared/data/asf_amc_endorphin}
selection:
  threshold_m2: 0.004
mirror: true
views:
  yaws: 12
  pitches: [0.0, 20.0]
