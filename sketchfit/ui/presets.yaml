# The sketching interface's presets (`python app.py --presets FILE` to use others).
canvas_px: 720              # the canvas is canvas_px x canvas_px
top_k: 20                   # hints per stroke (and candidates kept)
methods: [grad, pso+grad, pso, none]
method: grad                # the method selected when the page opens: with a 1 s budget it measured best
                            # (report/time_to_accuracy.md; 100 held-out sketches at 1 s: 3D 19.3 deg, 2D 2.34 %
                            # against pso+grad's 20.5, 2.50)
budget_s: 1.0               # the budget slider: its start, range and step (seconds of refinement)
budget_min_s: 0.2
budget_max_s: 5.0
budget_step_s: 0.1
alternatives: 4             # depth alternatives offered after a fit (the fitted pose counts)
seed: 0
refine:                     # the time budget stops these counts long before they are reached
  pso: {particles: 20, iterations: 400}
  polish: {steps: 400}
