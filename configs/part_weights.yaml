description: part weights of partial matching, fitted by scripts/fit_weights.py on
  600 noisy copies (seed 0)
weights:
  trunk: 0.570045
  shoulder_l: 0.013219
  shoulder_r: 0.034445
  arm_l: 0.066091
  arm_r: 0.106411
  leg_l: 0.164514
  leg_r: 0.17161
