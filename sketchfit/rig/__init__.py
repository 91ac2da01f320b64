"""The fitted pose on the user's own character: a BVH or glTF rig, posed in its own terms."""
from .mapping import RigMapping, map_rig
from .load import load_rig
from .model import Rig, rig_from_motion
from .output import posed_bytes, posed_suffix, write_posed
from .transfer import RigPose, bone_errors_deg, pose_rig

__all__ = ["Rig", "RigMapping", "RigPose", "bone_errors_deg", "load_rig", "map_rig", "pose_rig", "posed_bytes",
           "posed_suffix", "rig_from_motion", "write_posed"]
