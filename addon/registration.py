# SPDX-License-Identifier: GPL-3.0-or-later
"""Register and unregister Starbow's Blender classes (called from the extension's __init__)."""

import importlib

# Modules with CLASSES tuples or register()/unregister(), in registration order.
_MODULES = (
    ".blender.props",
    ".ui.op_bake",
    ".ui.op_setup_compositor",
    ".ui.op_render",
    ".ui.panel",
)


def _modules():
    return [importlib.import_module(m, __package__) for m in _MODULES]


def register():
    import bpy

    for mod in _modules():
        if hasattr(mod, "register"):
            mod.register()
        else:
            for c in mod.CLASSES:
                bpy.utils.register_class(c)


def unregister():
    import bpy

    for mod in reversed(_modules()):
        if hasattr(mod, "unregister"):
            mod.unregister()
        else:
            for c in reversed(mod.CLASSES):
                bpy.utils.unregister_class(c)
