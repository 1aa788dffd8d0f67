# SPDX-License-Identifier: GPL-3.0-or-later
"""The sample scenes (development side: not in the extension, see README.md here): scripts that
build each scene with bpy, also run on their own (``starbow python sample_scenes/<name>.py``).

A package so that ``starbow demo`` (:mod:`..addon.app.demo`) imports them as
``starbow.sample_scenes.<name>``, an import the layers test sees; they import nothing of
Starbow's and find their helpers (``scene_kit``) next to themselves.
"""
