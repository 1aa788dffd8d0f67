# SPDX-License-Identifier: GPL-3.0-or-later
"""Starbow's Python package.

``core``: pure numpy (optics, spectra, LUTs, radiance-map geometry); never imports bpy.
``blender``: thin glue over bpy (capture, node groups, the one-frame pipeline).
``ui``: operators and panels.  ``cli``: the ``starbow`` command.
"""
