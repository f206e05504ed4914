"""Run inside Blender: import a BVH with Blender's own importer, dump bone heads per frame.

blender -b --factory-startup --python tests/blender_probe.py -- IN.bvh OUT.json
"""
import builtins
import json
import sys

_open = builtins.open


def _open_no_u(file, mode="r", *args, **kwargs):  # Blender 3.4's importer passes mode 'rU'
    return _open(file, mode.replace("U", ""), *args, **kwargs)


builtins.open = _open_no_u

import bpy  # noqa: E402

src, dst = sys.argv[sys.argv.index("--") + 1:][:2]
bpy.ops.import_anim.bvh(filepath=src, global_scale=1.0, frame_start=1, use_fps_scale=False,
                        update_scene_fps=True, update_scene_duration=True, rotate_mode="NATIVE")
arm = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
scene = bpy.context.scene
first, last = (int(round(v)) for v in arm.animation_data.action.frame_range)
frames = []
for f in range(first, last + 1):
    scene.frame_set(f)
    frames.append({b.name: list(arm.matrix_world @ b.head) for b in arm.pose.bones})
with _open(dst, "w") as fh:
    json.dump({"bones": [b.name for b in arm.data.bones], "fps": scene.render.fps / scene.render.fps_base,
               "frames": frames}, fh)
