# SPDX-License-Identifier: GPL-3.0-or-later
"""Starbow's add-on code, in layers, lowest first (the module list: docs/development.md).

``core``: pure numpy (optics, spectra, LUTs, radiance maps, the capture plan); never imports bpy.
``starbow.node_groups`` (beside this package): the compositor node groups.
``blender``: the Blender glue (capture, cache, compositor, the direct method, the one-frame
pipeline).  ``ui``: the operators and the panel.  ``registration``: register / unregister.
``app``: the entry points (the ``starbow`` command, the farm, the demo), which nothing imports.
"""
