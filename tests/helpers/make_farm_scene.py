"""Build ``anim.blend`` and ``moving.blend`` for the farm tests.  argv: OUTPUT_DIR.

The ``sky.blend`` of :mod:`make_scenes` (also written to OUTPUT_DIR) with its 3 500 K box
keyed to move across the view over frames 1–8, so that every frame is different; in
``moving.blend`` the box also has a Starbow velocity of its own (β = 0.6 across the view:
contracted, seen where its light left it, Doppler-shifted by its own motion).
"""

import os
import runpy
import sys

import bpy

out = sys.argv[1]
runpy.run_path(os.path.join(os.path.dirname(os.path.abspath(__file__)), "make_scenes.py"),
               run_name="__main__")
bpy.ops.wm.open_mainfile(filepath=os.path.join(out, "sky.blend"))
scene = bpy.context.scene
box = next(o for o in scene.objects if o.type == "MESH" and o.dimensions.x < 10)
scene.frame_start, scene.frame_end = 1, 8
for frame, x in ((1, -4.0), (8, 4.0)):
    box.location.x = x
    box.keyframe_insert("location", index=0, frame=frame)
bpy.ops.wm.save_as_mainfile(filepath=os.path.join(out, "anim.blend"))

from starbow.addon import registration  # noqa: E402  (the object's Starbow settings)

registration.register()
box.starbow.velocity = (0.6, 0.0, 0.0)
bpy.ops.wm.save_as_mainfile(filepath=os.path.join(out, "moving.blend"))
print("made anim.blend in", out)
