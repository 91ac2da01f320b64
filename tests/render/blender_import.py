"""Run inside Blender (``blender -b --factory-startup --python blender_import.py -- IN.glb OUT.json``):
import a GLB with Blender's own glTF importer and write what came in as JSON: the armatures
and their bones, the meshes and their modifiers, the actions and NLA tracks, and every posed
bone's head in world coordinates (Blender's z up) at the first and the last frame of the
active action."""

import json
import sys

import bpy

src, dst = sys.argv[sys.argv.index("--") + 1:][:2]
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_scene.gltf(filepath=src)
arms = [o for o in bpy.data.objects if o.type == "ARMATURE"]
out = {
    "armatures": [{"name": a.name, "bones": [b.name for b in a.data.bones],
                   "parents": {b.name: b.parent.name if b.parent else None for b in a.data.bones},
                   "action": a.animation_data.action.name if a.animation_data and a.animation_data.action else None,
                   "nla": [[t.name, t.mute] for t in (a.animation_data.nla_tracks if a.animation_data else [])]}
                  for a in arms],
    "meshes": [{"name": m.name, "modifiers": [[md.type, md.object.name if getattr(md, "object", None) else None]
                                              for md in m.modifiers], "vertex_groups": len(m.vertex_groups)}
               for m in bpy.data.objects if m.type == "MESH"],
    "actions": {a.name: list(a.frame_range) for a in bpy.data.actions},
    "heads": {},
}
if arms:
    a = arms[0]
    act = a.animation_data.action if a.animation_data and a.animation_data.action else None
    frames = [int(round(f)) for f in act.frame_range] if act else [bpy.context.scene.frame_current]
    for f in frames:
        bpy.context.scene.frame_set(f)
        out["heads"][str(f)] = {b.name: list(a.matrix_world @ b.head) for b in a.pose.bones}
with open(dst, "w") as fh:
    json.dump(out, fh)
