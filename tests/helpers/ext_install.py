"""Run in a fresh process: install the built extension zip into an isolated user repo, enable,
check what it registered and that its EXR code runs on the OpenEXR from the extension's own
bundled wheel, disable, and print a JSON report.  argv: ZIP.

The OpenEXR that this interpreter's environment may have (a test dependency of the bpy module)
is hidden before anything else: an import finder refuses it, so after the install the only
importable OpenEXR is the one Blender unpacked from the extension's wheel.
"""

import importlib
import importlib.machinery
import json
import os
import sys
from pathlib import Path


def _dirs_with_openexr():
    out = []
    for p in sys.path:
        try:
            if any(Path(p or ".").glob("OpenEXR*")):
                out.append(os.path.realpath(p or "."))
        except OSError:
            pass
    return out


HIDDEN = _dirs_with_openexr()


class _HideEnvironmentOpenEXR:
    """Find ``OpenEXR`` only outside the directories that held it before the install."""

    @staticmethod
    def find_spec(fullname, path=None, target=None):
        if fullname != "OpenEXR":
            return None
        search = [p for p in sys.path if os.path.realpath(p or ".") not in HIDDEN]
        spec = importlib.machinery.PathFinder.find_spec(fullname, search)
        if spec is None:
            raise ModuleNotFoundError("No module named 'OpenEXR' (outside the hidden "
                                      "environment)", name=fullname)
        return spec


sys.meta_path.insert(0, _HideEnvironmentOpenEXR)

import bpy  # noqa: E402  BLENDER_USER_RESOURCES is set by the caller before this import
import addon_utils  # noqa: E402
import numpy as np  # noqa: E402

zip_path = sys.argv[1]
report = {"hidden": HIDDEN, "numpy": np.__version__, "python": sys.version.split()[0],
          "blender": bpy.app.version_string}
try:
    import OpenEXR  # noqa: F401
    report["openexr_before_install"] = OpenEXR.__file__
except ImportError:
    report["openexr_before_install"] = None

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

# Starbow's own EXR module, as installed, writes and reads a radiance-map-like file.
exr = importlib.import_module(mod + ".addon.core.exr")
report["exr_module"] = exr.__file__
tmp = Path(os.environ["BLENDER_USER_RESOURCES"]) / "probe.exr"
img = np.arange(12, dtype=np.float32).reshape(3, 4)
exr.write_exr(tmp, {"Starbow.T5900.R": img, "Starbow.T5900.G": -img, "Starbow.T5900.B": img},
              attributes={"starbow/temperatures": exr.Attribute("floatvector", [5900.0])})
channels, attrs = exr.read_exr(tmp)
report["exr_round_trip"] = bool(np.array_equal(channels["Starbow.T5900.G"], -img))
report["exr_attribute"] = attrs["starbow/temperatures"]
report["openexr_file"] = sys.modules["OpenEXR"].__file__
report["openexr_version"] = getattr(sys.modules["OpenEXR"], "__version__", None)

addon_utils.disable(mod)
report["enabled_after_disable"] = addon_utils.check(mod)[1]
report["props_after_disable"] = hasattr(bpy.types.Object, "starbow")
report["panel_after_disable"] = hasattr(bpy.types, "STARBOW_PT_camera")
addon_utils.enable(mod)
report["reenabled"] = hasattr(bpy.types.Object, "starbow")
addon_utils.disable(mod)
print("REPORT" + json.dumps(report))
