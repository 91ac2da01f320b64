# CMU VICON ASF/AMC (lhipjoint, lfemur, ltibia, lfoot, lhumerus, lradius, lwrist, ...).
# A joint sits at the start of its bone: lfemur is the hip, ltibia the knee.
name: cmu_asf
description: CMU motion capture, VICON ASF/AMC bone names
up: y
joints:
  pelvis: {mean: [lfemur, rfemur]}
  chest: upperback
  neck: lowerneck
  head: head_end
  shoulder_l: lhumerus
  elbow_l: lradius
  wrist_l: lwrist
  shoulder_r: rhumerus
  elbow_r: rradius
  wrist_r: rwrist
  hip_l: lfemur
  knee_l: ltibia
  ankle_l: lfoot
  hip_r: rfemur
  knee_r: rtibia
  ankle_r: rfoot
