# DeepMimic humanoid (pybullet_data/data/motions/humanoid3d_*.txt)
name: deepmimic
description: DeepMimic humanoid of pybullet_data; the canonical skeleton's own proportions
up: y
joints:
  pelvis: root
  chest: chest
  neck: neck
  head: head_top
  shoulder_l: left_shoulder
  elbow_l: left_elbow
  wrist_l: left_wrist
  shoulder_r: right_shoulder
  elbow_r: right_elbow
  wrist_r: right_wrist
  hip_l: left_hip
  knee_l: left_knee
  ankle_l: left_ankle
  hip_r: right_hip
  knee_r: right_knee
  ankle_r: right_ankle
