# CMU mocap in the 3ds Max-friendly BVH conversion (Hips, LHipJoint, LeftHip, Chest2, ...)
name: cmu_bvh
description: CMU motion capture, BVH conversion with LeftHip/LeftKnee/LeftAnkle names
up: y
joints:
  pelvis: {mean: [LeftHip, RightHip]}     # the mid-hip point; CMU's Hips root sits above and behind it
  chest: Chest
  neck: lowerneck
  head: Head_end
  shoulder_l: LeftShoulder
  elbow_l: LeftElbow
  wrist_l: LeftWrist
  shoulder_r: RightShoulder
  elbow_r: RightElbow
  wrist_r: RightWrist
  hip_l: LeftHip
  knee_l: LeftKnee
  ankle_l: LeftAnkle
  hip_r: RightHip
  knee_r: RightKnee
  ankle_r: RightAnkle
