# The hand-drawing noise of `sketchfit synth-sketches --noise configs/noise_default.yaml`
# (sketchfit.synth.NoiseConfig; these are its defaults). Shares are of the figure's size.
proportion: 0.08      # each bone's length scaled by 1 + N(0, proportion)
jitter: 0.012         # every joint moved by N(0, jitter * figure size)
wobble: 0.02          # low-frequency sideways bend of each stroke, share of the stroke's length
spacing_px: 6.0       # mean distance between mouse samples
spacing_jitter: 0.5   # relative spread of that spacing
tremor_px: 0.4        # per-sample hand tremor
overshoot: 0.0        # habit: stroke ends run on / stop short by N(0, overshoot) x the end bone (0: off)
reverse: 0.0          # habit: probability that a stroke is drawn from its other end (0: off)
