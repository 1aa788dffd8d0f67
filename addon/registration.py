# SPDX-License-Identifier: GPL-3.0-or-later
"""Register and unregister Starbow's Blender classes (called from the extension's __init__)."""

import bpy

from .blender import props
from .ui import op_bake, op_live, op_render, op_setup_compositor, panel

#: Modules with CLASSES tuples or register()/unregister(), in registration order.
MODULES = (props, op_bake, op_setup_compositor, op_render, op_live, panel)


def register():
    for mod in MODULES:
        if hasattr(mod, "register"):
            mod.register()
        else:
            for c in mod.CLASSES:
                bpy.utils.register_class(c)


def unregister():
    for mod in reversed(MODULES):
        if hasattr(mod, "unregister"):
            mod.unregister()
        else:
            for c in reversed(mod.CLASSES):
                bpy.utils.unregister_class(c)
