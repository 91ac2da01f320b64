"""Run inside Blender (``blender -b --factory-startup --python blender_bvh_import.py -- IN.bvh OUT.json``):
import a BVH with Blender's own importer and write what came in as JSON: the armature's bones
(parent, rest length in file units) and every posed bone's head and tail in world coordinates
(Blender's z up) at each frame of the imported action."""

import builtins
import json
import sys

import bpy

src, dst = sys.argv[sys.argv.index("--") + 1:][:2]
bpy.ops.wm.read_factory_settings(use_empty=True)
import io_anim_bvh.import_bvh as importer  # noqa: E402

# Blender 3.4's importer opens the file with mode "rU", which Python 3.11 refuses (Debian's
# Blender runs on the system's Python): the same read, without the U
importer.open = lambda f, mode="r", *a, **k: builtins.open(f, mode.replace("U", ""), *a, **k)
bpy.ops.import_anim.bvh(filepath=src)
arm = next(o for o in bpy.data.objects if o.type == "ARMATURE")
act = arm.animation_data.action if arm.animation_data and arm.animation_data.action else None
first, last = (int(round(f)) for f in act.frame_range) if act else (1, 1)
out = {"bones": {b.name: {"parent": b.parent.name if b.parent else None, "length": b.length} for b in arm.data.bones},
       "frames": {}}
for f in range(first, last + 1):
    bpy.context.scene.frame_set(f)
    out["frames"][str(f)] = {b.name: [list(arm.matrix_world @ b.head), list(arm.matrix_world @ b.tail)]
                             for b in arm.pose.bones}
with open(dst, "w") as fh:
    json.dump(out, fh)
