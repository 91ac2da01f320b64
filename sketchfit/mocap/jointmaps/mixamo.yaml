# Mixamo-style hierarchies (mixamorig:Hips, mixamorig:LeftUpLeg, ...); a namespace prefix
# before ':' is ignored when matching, so "Hips" and "mixamorig:Hips" both fit.
name: mixamo
description: Mixamo-style rig names (Hips, Spine1, LeftArm, LeftForeArm, LeftUpLeg, ...)
up: y
joints:
  pelvis: {mean: [LeftUpLeg, RightUpLeg]}
  chest: Spine1
  neck: Neck
  head: [HeadTop_End, Head_end]   # alternatives: the first the file has
  shoulder_l: LeftArm
  elbow_l: LeftForeArm
  wrist_l: LeftHand
  shoulder_r: RightArm
  elbow_r: RightForeArm
  wrist_r: RightHand
  hip_l: LeftUpLeg
  knee_l: LeftLeg
  ankle_l: LeftFoot
  hip_r: RightUpLeg
  knee_r: RightLeg
  ankle_r: RightFoot
