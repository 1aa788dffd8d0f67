"""Run in a fresh process: install the built extension zip into an isolated user repo, enable,
check what it registered, disable, and print a JSON report.  argv: ZIP."""

import json
import sys

import bpy  # BLENDER_USER_RESOURCES is set by the caller before this import
import addon_utils

zip_path = sys.argv[1]
report = {}
res = bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default",
                                                enable_on_install=True)
report["install"] = sorted(res)
mod = "bl_ext.user_default.starbow"
report["enabled_after_install"] = addon_utils.check(mod)[1]
report["has_props"] = hasattr(bpy.types.Object, "starbow")
report["panel"] = hasattr(bpy.types, "STARBOW_PT_camera")
cam = bpy.data.objects.get("Camera")
cam.starbow.velocity = (0.1, 0.2, 0.3)
report["velocity"] = list(cam.starbow.velocity)
addon_utils.disable(mod)
report["enabled_after_disable"] = addon_utils.check(mod)[1]
report["props_after_disable"] = hasattr(bpy.types.Object, "starbow")
report["panel_after_disable"] = hasattr(bpy.types, "STARBOW_PT_camera")
addon_utils.enable(mod)
report["reenabled"] = hasattr(bpy.types.Object, "starbow")
addon_utils.disable(mod)
print("REPORT" + json.dumps(report))
