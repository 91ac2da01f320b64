# sketchfit's own exports (sketchfit.export.write_bvh): the canonical skeleton by name
name: sketchfit
description: BVH files written by sketchfit (canonical joint names)
up: y
joints:
  pelvis: pelvis
  chest: chest
  neck: neck
  head: head
  shoulder_l: shoulder_l
  elbow_l: elbow_l
  wrist_l: wrist_l
  shoulder_r: shoulder_r
  elbow_r: elbow_r
  wrist_r: wrist_r
  hip_l: hip_l
  knee_l: knee_l
  ankle_l: ankle_l
  hip_r: hip_r
  knee_r: knee_r
  ankle_r: ankle_r
