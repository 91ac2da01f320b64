# The synthesiser's default hand with the drawing habits of scripts/eval_grid.py's "habits"
# column: each stroke drawn from its other end with probability 1/2 (a leg from the foot up,
# an arm from the wrist, a trunk from the pelvis), ends overshot or stopped short.
proportion: 0.08
jitter: 0.012
wobble: 0.02
spacing_px: 6.0
spacing_jitter: 0.5
tremor_px: 0.4
overshoot: 0.15
reverse: 0.5
