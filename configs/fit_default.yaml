# A batch-fitting run: `sketchfit fit --config configs/fit_default.yaml` (flags override these keys).
sketches:
  - ../examples/*.json      # files or glob patterns, relative to this file
database: null              # null: the built-in database (built into the user cache on first use)
out: ../fit_out
method: pso+grad            # none | pso | grad | pso+grad
seed: 0
jobs: 1
top_k: 20
time_budget_s: null         # seconds of refinement per sketch (null: the counts below decide)
alternatives: 0             # depth alternatives written to each result
refine:
  freeze_threshold: 0.9     # drawn parts the start pose matches this well (dist2) keep their joints
  evidence_weight: 30.0     # the 2D term (joints against the strokes) in what refinement maximises; 0: the paper's
  direction_share: 0.5      # the share of that term measured along the drawn bones' directions
  pso: {particles: 20, iterations: 30}
  polish: {steps: 60, lr: 0.03, prior_weight: 0.02, placement: true, hypotheses: 4, plausibility: 5.0}
rerank:                     # the final candidates and the seeds: the descriptor's best `pool`, re-ranked
  pool: 200                 # by how well their placed bones follow the strokes (null: the descriptor order)
  direction: 1.0
  length: 0.15
  position: 0.25
