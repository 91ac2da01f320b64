# NaturalMotion endorphin ASF/AMC export (LeftHipJoint, LeftKneeJoint, ..., *_dum dummy bones)
name: endorphin
description: NaturalMotion endorphin ASF/AMC bone names
up: y
joints:
  pelvis: {mean: [LeftHipJoint, RightHipJoint]}
  chest: {mean: [MiddleSpineJoint, UpperSpineJoint]}
  neck: LowerNeckJoint
  head: UpperNeckJoint_end
  shoulder_l: LeftShoulderJoint
  elbow_l: LeftElbowJoint
  wrist_l: LeftWristJoint
  shoulder_r: RightShoulderJoint
  elbow_r: RightElbowJoint
  wrist_r: RightWristJoint
  hip_l: LeftHipJoint
  knee_l: LeftKneeJoint
  ankle_l: LeftAnkleJoint
  hip_r: RightHipJoint
  knee_r: RightKneeJoint
  ankle_r: RightAnkleJoint
