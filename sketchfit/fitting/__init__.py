"""Sketch files to poses: the fitter, batch fitting, synthetic sketches with ground truth,
evaluation against it, overlays."""
