# SPDX-License-Identifier: GPL-3.0-or-later
"""Build Starbow's node-group asset library, ``node_groups/starbow_nodes.blend``.

The file holds the "Starbow Lens" compositor group for 1 to 4 basis maps and the building
blocks it is made of (:mod:`.subgroups`, as groups of their own), each marked as an asset, so that they can be dragged from an asset library or
appended without the add-on.  The add-on itself builds its groups with
:func:`starbow.node_groups.lens.build_lens_group`; ``tests/test_lens_nodes.py`` checks that
this file still matches that code.

Run from the repository root (the file is committed; rebuild it after changing ``lens.py``,
``subgroups.py``, ``terms.py`` or ``panels.py``)::

    .venv/bin/python -m starbow.node_groups.build_library [OUTPUT.blend]

(``.venv/bin/python node_groups/build_library.py`` does the same: the repository is installed
editable as the package ``starbow``, and the lens module needs its package for its imports.)
"""

from __future__ import annotations

import os
import sys

if not __package__:  # run as a file: run it as the module of the installed package instead
    import runpy

    runpy.run_module("starbow.node_groups.build_library", run_name="__main__")
    sys.exit(0)

import bpy  # noqa: E402

from . import lens, subgroups  # noqa: E402

LIBRARY_PATH = os.path.join(os.path.dirname(os.path.abspath(__file__)), "starbow_nodes.blend")

#: Basis counts of the lens groups in the library.
LENS_BASES = (1, 2, 3, 4)

_SUB_GROUPS = (
    (subgroups.CAMERA_RAY_GROUP_NAME,
     "Canvas pixel → unit viewing direction in world axes (perspective or equirectangular "
     "camera)", subgroups.build_camera_ray_group),
    (subgroups.ABERRATION_GROUP_NAME,
     "Relativistic aberration: observer-frame direction → rest-frame direction, and the "
     "Doppler factor D", subgroups.build_aberration_group),
    (subgroups.EQUIRECT_UV_GROUP_NAME, "World direction → equirectangular Map UV coordinates",
     subgroups.build_equirect_uv_group),
    (subgroups.LUT_POSITION_GROUP_NAME,
     "Doppler factor → texture u on a Starbow LUT's ln D grid",
     subgroups.build_lut_position_group),
    (subgroups.LUT_ROW_GROUP_NAME, "One row of a Starbow LUT image, linear in ln D",
     subgroups.build_lut_row_group),
)


def lens_asset_name(n_basis):
    """Name of the library's lens group for ``n_basis`` basis maps."""
    return f"{lens.LENS_GROUP_NAME} ({n_basis} {'basis' if n_basis == 1 else 'bases'})"


def asset_names():
    """Names of every group in the library (all are assets)."""
    return [lens_asset_name(n) for n in LENS_BASES] + [name for name, _, _ in _SUB_GROUPS]


def build_groups():
    """Build the library's groups in the current file; returns them, marked as assets."""
    groups = [lens.build_lens_group(n, name=lens_asset_name(n)) for n in LENS_BASES]
    groups += [build() for _, _, build in _SUB_GROUPS]
    descriptions = {name: text for name, text, _ in _SUB_GROUPS}
    for g in groups:
        if g.asset_data is None:
            g.asset_mark()
        a = g.asset_data
        a.description = descriptions.get(g.name, g.description)
        a.author = "Starbow developers"
        a.license = "GPL-3.0-or-later"
        if "Starbow" not in a.tags:
            a.tags.new("Starbow")
        if "Relativity" not in a.tags:
            a.tags.new("Relativity")
    return groups


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    path = os.path.abspath(argv[0]) if argv else LIBRARY_PATH
    bpy.ops.wm.read_factory_settings(use_empty=True)
    groups = build_groups()
    tmp = path + ".tmp"
    bpy.data.libraries.write(tmp, set(groups), fake_user=True, compress=True)
    os.replace(tmp, path)
    print(f"wrote {path}: {', '.join(g.name for g in groups)} ({os.path.getsize(path)} bytes)")
    return path


if __name__ == "__main__":
    main()
