# SPDX-License-Identifier: GPL-3.0-or-later
"""Starbow: special-relativistic rendering for Blender 5.

This folder is the extension (Blender imports it as ``bl_ext.<repo>.starbow``) and, for
development, the Python package ``starbow``.  Importing it does not import ``bpy``: the pure
physics and colour code in :mod:`.addon.core` must stay usable without Blender.
"""


def register():
    from .addon import registration  # lazily: importing the package must not import bpy

    registration.register()


def unregister():
    from .addon import registration  # lazily, as in register()

    registration.unregister()
