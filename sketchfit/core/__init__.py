"""The canonical skeleton and its poses: joints, parts, limits, rotations, forward kinematics."""
