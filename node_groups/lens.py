# SPDX-License-Identifier: GPL-3.0-or-later
"""The "Starbow Lens" compositor node group: the relativistic lens evaluated in the compositor.

The group is the node twin of :func:`starbow.addon.core.remap.relativistic_image`: for every
output pixel it forms the observer's viewing direction, aberrates it into the rest frame S,
samples the per-basis equirectangular radiance maps there and applies the Doppler–searchlight
LUT.  Everything happens inside the node graph, so a final render needs no Python.

Structure (each step is its own, reusable node group, from :mod:`.subgroups`)::

    Canvas ──► Starbow Camera Ray ──► d_obs (world axes)
                       │
    Beta ──────► Starbow Aberration ──► d_rest, D
                       │                      │
    Map Beta ──► Starbow Aberration (−β_c) ──► d_map     (identity for β_c = 0)
                       │                      │
    Map Rotation ──► world → map frame        │
                       │                      │
    Map Projection: Starbow Equirect UV │ (x, y)/(−z) ──► × Map Scale + Map Offset
                       │ uv                   │
                       │                Starbow LUT Position ◄── LUT (ln D grid)
                       │                      │ u
    Basis j ──► Map UV (Repeat × Extend)      ├─► Starbow LUT Row j     ──► R_j(D)
                       │ c_j                  └─► Starbow LUT Row n + j ──► Q_j(D)
                       ▼
       term j = c_j ⊙ R_j(D) + (w·c_j) Q_j(D)        (DopplerLUT.apply; Q only if flagged)
       default basis, RGB Model Spectral: + S ρ_Y(D) Δ(k, D)   (rgb_model.spectral_term)
       Effects: Geometry Σ c_j │ All Σ term j │ Doppler D⁵ Σ term j
                       │
              × 2^Exposure ──► Image          (and D ──► Doppler Factor)

Compositor facts this relies on (bpy 5.0.1, measured; see ``tests/test_lens_nodes.py``)
------------------------------------------------------------------------------------------
* ``Image Coordinates`` on an ``W × H`` image gives, for the pixel in column ``px`` and row
  ``py`` counted **from the bottom-left**: ``Pixel = (px, py, 0)`` (integer indices, i.e. the
  pixel's lower-left corner), ``Normalized = ((px + ½)/W, (py + ½)/H, 0)`` (pixel centres) and
  ``Uniform = (2(px + ½) − W, 2(py + ½) − H, 0) / max(W, H)`` (centres, the longer side spanning
  −1..1).
* ``Map UV`` samples at normalised ``(u, v)`` with texel centres at ``((col + ½)/w, (row + ½)/h)``
  (rows bottom-up); its output has the size of the *UV* input (here: the canvas), not of the
  sampled image.  It reads ``UV.z`` as a mask, so the UV vectors carry ``z = 1``.
* The group's output has the canvas's size; the render result has the scene's render resolution
  and shows the composite centred in it (cropped or padded with transparent black), so the
  canvas must be an image of exactly the render resolution.
* Menu sockets (Map UV's interpolation, Menu Switch) pass through group interfaces, and the
  Menu Switch node (``GeometryNodeMenuSwitch``) works in compositor trees.  Menu inputs cannot
  be driven or keyframed; the float and vector inputs can.
* Map UV's *Anisotropic* filter takes its footprint from UV differences between neighbouring
  pixels, so it smears a line along the map's u = 0/1 seam on small maps; Bilinear (the
  default) and Bicubic have no seam.  On a real GPU, Bilinear runs through the texture units
  (typically 8-bit interpolation weights); the LUT rows are interpolated by Map UV as well.

Precision: float32 throughout; against the float64 numpy lens the composite agrees to a few
1e-5 relative up to |β| = 0.99 (``tests/test_lens_nodes.py``).  Directions use ``atan2`` for
both angles (no ``asin`` near the poles), ``1/γ = √((1 − β)(1 + β))``, and ``β = 0`` is the
identity bit for bit (D = 1, the LUT's centre node read exactly).

The *Map* panel (Map Frame, Map Beta, Map Rotation, Map Projection, Map Scale, Map Offset)
says what frame and parametrisation the radiance maps are in.  Its defaults (Map Frame Rest,
no rotation, equirectangular, identity window) are the full capture's world-aligned rest-frame
map, for which the lens is what it always was; the adaptive capture (:mod:`starbow.addon.core.
capture_plan`) stores its map in the frame of an observer moving with β_c = β (Map Frame
Moving), on the output's own pixel grid, and fills the panel with :func:`map_inputs`.

Interface conventions: see :func:`build_lens_group` and :func:`lens_inputs`.

The sub-groups are built by :mod:`.subgroups`; the spectral step the lens shares with the
direct method's "Starbow Doppler" group (:mod:`.doppler`) and the other per-pixel terms by
:mod:`.terms`, the interface specs of their common inputs by :mod:`.panels`; the graph-building
helpers are in :mod:`.toolkit`, and :mod:`.images` makes the images for the group's inputs.
"""

from __future__ import annotations

import math

import bpy  # noqa: F401  (first: in the bpy module, mathutils exists once bpy is imported)
import mathutils
import numpy as np

from ..addon.core import optics
from ..addon.core.remap import EFFECTS
from ..addon.core.rgb_model import DEFAULT_MODEL as DEFAULT_RGB_MODEL
from .panels import (MOTION_INPUTS, RGB_INPUTS, look_and_camera_sockets, lut_panel,
                     motion_panel, moving_part_socket, rgb_panel, varying_panel)
from .subgroups import aberration, camera_ray, equirect_uv, euler_rows, rotate_by_rows
from .terms import (combine_extras, emitter_doppler_factor, lut_lookups, moving_parts_term,
                    spectral_step, varying_temperature_term)
from .toolkit import Graph, apply_interface, finish, panel, reset_tree, set_inputs, sock

__all__ = [
    "LENS_GROUP_NAME",
    "PROJECTIONS",
    "EFFECT_ITEMS",
    "MAP_PROJECTIONS",
    "INTERPOLATIONS",
    "build_lens_group",
    "basis_socket_names",
    "RGB_MODEL_ITEMS",
    "lens_inputs",
    "map_inputs",
    "rgb_inputs",
    "set_lens_inputs",
    "rotation_to_euler_xyz",
]

LENS_GROUP_NAME = "Starbow Lens"

#: ``CameraModel.projection`` → item of the group's "Projection" menu.
PROJECTIONS = {"PERSP": "Perspective", "EQUIRECT": "Equirectangular"}
#: ``remap.EFFECTS`` name → item of the group's "Effects" menu.
EFFECT_ITEMS = {"geometry": "Geometry", "doppler": "Doppler", "all": "All"}
#: ``ObserverMap.projection`` → item of the group's "Map Projection" menu.
MAP_PROJECTIONS = {"EQUIRECT": "Equirectangular", "PERSP": "Perspective"}
#: ``rgb_model.MODELS`` name → item of the group's "RGB Model" menu.
RGB_MODEL_ITEMS = {"tint": "Tint", "spectral": "Spectral"}
#: Items of Map UV's interpolation menu that the "Interpolation" input passes through.
INTERPOLATIONS = ("Nearest", "Bilinear", "Bicubic", "Anisotropic")


# ---------------------------------------------------------------------------------------------
# Building the group
# ---------------------------------------------------------------------------------------------
def basis_socket_names(n_basis, basis_names=None):
    """Names of the per-basis map inputs: ``"Basis 0"``… or the given ``basis_names``.

    Raises
    ------
    ValueError
        ``basis_names`` are not ``n_basis`` distinct non-empty names.
    """
    if basis_names is None:
        return [f"Basis {j}" for j in range(n_basis)]
    names = [str(n) for n in basis_names]
    if len(names) != n_basis or len(set(names)) != n_basis or any(not n for n in names):
        raise ValueError(f"need {n_basis} distinct non-empty basis names, got {names}")
    return names


#: Inputs of the lens besides the basis maps.
_LENS_INPUTS = ("Canvas", "Interpolation", "Exposure", "Effects", "Beta", "Projection",
                "Rotation", "Scale X", "Scale Y", "Offset X", "Offset Y", "Map Frame",
                "Map Beta", "Map Rotation", "Map Projection", "Map Scale", "Map Offset", "LUT",
                "LUT log D min", "LUT log D max", "LUT Luminance")


def _lens_spec(map_names, rgb=False):
    # A 36 mm / 50 mm camera at 1920 × 1080 until lens_inputs() sets the real plane.
    s = 36.0 / (1920 * 50.0)
    return [
        sock("OUTPUT", "Image", "NodeSocketColor"),
        sock("OUTPUT", "Doppler Factor", "NodeSocketFloat"),
        *[sock("INPUT", n, "NodeSocketColor", default=(0.0, 0.0, 0.0, 1.0),
               description="Equirectangular radiance map of this basis (world-aligned, "
                           "scene-linear, Non-Color)") for n in map_names],
        sock("INPUT", "Canvas", "NodeSocketColor", default=(0.0, 0.0, 0.0, 1.0),
             description="Any image of the output resolution (the render resolution): "
                         "its size is the output's"),
        sock("INPUT", "Interpolation", "NodeSocketMenu", default="Bilinear",
             description="How the radiance maps are sampled"),
        *look_and_camera_sockets(s),
        panel("Map", [
            sock("INPUT", "Map Frame", "NodeSocketMenu", default="Rest",
                 description="Rest: the maps are in the scene's rest frame (a full capture; "
                             "Map Beta is not used). Moving: in the frame moving with Map "
                             "Beta (an adaptive capture)"),
            sock("INPUT", "Map Beta", "NodeSocketVector", subtype="XYZ",
                 default=(0.0, 0.0, 0.0),
                 description="Velocity over c of the frame the maps are stored in, with Map "
                             "Frame Moving (the frame's β: an adaptive capture)"),
            sock("INPUT", "Map Rotation", "NodeSocketVector", subtype="EULER",
                 default=(0.0, 0.0, 0.0),
                 description="The map frame's world rotation, Euler XYZ"),
            sock("INPUT", "Map Projection", "NodeSocketMenu", default="Equirectangular",
                 description="Equirectangular: Blender's world mapping of the map frame. "
                             "Perspective: the image plane z = −1 of the map frame"),
            sock("INPUT", "Map Scale", "NodeSocketVector", default=(1.0, 1.0, 1.0),
                 description="Window: u = a·Scale.x + Offset.x, v = b·Scale.y + Offset.y "
                             "(z unused)"),
            sock("INPUT", "Map Offset", "NodeSocketVector", default=(0.0, 0.0, 0.0),
                 description="Window offset (z unused)"),
        ], closed=True),
        lut_panel(),
        *([rgb_panel()] if rgb else []),
    ]


def _map_lookup(g, d_rest, col, row):
    """The *Map* stage: rest-frame direction → Map UV of the radiance maps (see module doc).

    Map Frame Rest: ``d_map = d_rest``; Moving: ``d_map = aberrate(d_rest, −Map Beta)`` (the
    rest → map-frame aberration; the Menu Switch leaves the branch not chosen unevaluated, so
    a full capture's map pays nothing for it), rotated into the map frame (inverse of Map
    Rotation), then
    Equirectangular (:func:`.subgroups.equirect_uv`) or Perspective (``(x, y)/(−z)``, UV.z = 1
    in front of the plane, 0 behind: Map UV's mask), then the window ``(a·s_u + o_u, b·s_v +
    o_v)``.
    """
    g.frame("Frame Map", "d_rest → map frame (Map Beta, Map Rotation) → projection → window",
            col, row)
    gi = g.group_input("Group Input Map", col, row)
    minus = g.vmath("Minus Map Beta", "SCALE", gi["Map Beta"], scale=-1.0, col=col + 1,
                    row=row + 0.6, label="−β_c")
    with g.scope("Map Aberration", col + 2, row):
        d_moving, _ = aberration(g, d_rest, minus)
    frame_sw = g.menu_switch("Map Frame Switch", "VECTOR", ("Rest", "Moving"), col + 10, row,
                             label="Map Frame")
    g.set(frame_sw.inputs["Menu"], gi["Map Frame"])
    g.set(frame_sw.inputs["Rest"], d_rest)
    g.set(frame_sw.inputs["Moving"], d_moving)
    rows = euler_rows(g, gi["Map Rotation"], "Map", invert=True, col=col + 11, row=row + 1.2)
    local = rotate_by_rows(g, frame_sw.outputs[0], rows, "World To Map", col + 12, row)
    with g.scope("Map Equirect UV", col + 14, row - 1.5):
        equi = equirect_uv(g, local)
    px, py, pz = g.separate("Map XYZ", local, col + 14, row + 0.5)
    depth = g.math("Map Depth", "MAXIMUM", g.math("Map Minus Z", "MULTIPLY", pz, -1.0,
                                                  col=col + 15, row=row + 0.9, label="−z"),
                   1e-6, col=col + 16, row=row + 0.9, label="max(−z, 1e-6)")
    front = g.math("Map In Front", "LESS_THAN", pz, 0.0, col=col + 16, row=row + 1.4,
                   label="z < 0 (mask)")
    persp = g.combine("Map Plane", g.math("Map Plane X", "DIVIDE", px, depth, col=col + 17,
                                          row=row + 0.3, label="x/(−z)"),
                      g.math("Map Plane Y", "DIVIDE", py, depth, col=col + 17, row=row + 0.8,
                             label="y/(−z)"),
                      front, col + 18, row + 0.6, label="(x, y)/(−z), mask")
    sw = g.menu_switch("Map Projection Switch", "VECTOR", ("Equirectangular", "Perspective"),
                       col + 21, row, label="Map Projection")
    g.set(sw.inputs["Menu"], gi["Map Projection"])
    g.set(sw.inputs["Equirectangular"], equi)
    g.set(sw.inputs["Perspective"], persp)
    a, b, mask = g.separate("Map Coordinates", sw.outputs[0], col + 22, row)
    su, sv, _ = g.separate("Map Scale XYZ", gi["Map Scale"], col + 22, row + 0.6)
    ou, ov, _ = g.separate("Map Offset XYZ", gi["Map Offset"], col + 22, row + 1.2)
    uv = g.combine("Map UV", g.math("Window U", "MULTIPLY_ADD", a, su, ou, col=col + 23,
                                    row=row, label="a·s_u + o_u"),
                   g.math("Window V", "MULTIPLY_ADD", b, sv, ov, col=col + 23, row=row + 0.5,
                          label="b·s_v + o_v"),
                   mask, col + 24, row + 0.3, label="(u, v, mask)")
    g.end_frame()
    return uv


def build_lens_group(n_basis, name=LENS_GROUP_NAME, basis_names=None, cross_terms=True,
                     rgb_basis=None, varying=False, moving=False, moving_bases=()):
    """Build (or rebuild in place) the compositor node group "Starbow Lens".

    Parameters
    ----------
    n_basis : int
        Number of spectral basis channels (radiance maps), at least 1.
    name : str
        Name of the node group.  An existing group of that name is rebuilt in place (its
        interface is kept when it already matches, so group nodes using it keep their links).
    basis_names : sequence of str, optional
        Input names of the maps (default ``"Basis 0"``…).
    cross_terms : bool or sequence of bool
        Whether basis j adds the LUT's cross term ``(w·c_j) Q_j(D)`` (:mod:`.lut`; only bases
        with flagged channels have a non-zero one: ``lut.flagged.any(axis=1)``).  Skipping
        the all-zero ones saves two LUT samples per pixel and basis.
    rgb_basis : int, optional
        Index of the default basis (RGB content, at the RGB table's 6504 K): adds the *RGB
        Model* panel and the spectral model of that basis's content
        (:func:`.terms.rgb_spectral_term`, :mod:`starbow.addon.core.rgb_model`).  Without
        it every basis is a Planck basis (the tint model, as before).
    varying : bool
        Add the *Varying Temperature* panel (:func:`.panels.varying_panel`): the map of
        light with a driven Blackbody temperature, shifted by each pixel's own temperature
        (:func:`.terms.varying_temperature_term`).
    moving : bool
        Add the *Moving Objects* panel (:func:`.panels.motion_panel`): the map of ln D_e of
        objects that move, sampled like the basis maps, and the total ``D = D_obs · D_e``
        (:func:`.terms.emitter_doppler_factor`) of their light.  Without it the group is
        exactly the static one.
    moving_bases : sequence of int
        With ``moving``: the bases whose light from moving objects seen directly is a map of
        its own (input ``"<basis name> Moving"``), shifted at the total D
        (:func:`.terms.moving_parts_term`); the basis maps hold the rest, at D_obs.  The
        driven-temperature light is shifted at the total D too.

    Returns
    -------
    bpy.types.CompositorNodeTree

    Notes
    -----
    Outputs: ``Image`` (colour, alpha 1) and ``Doppler Factor`` (D per pixel).  Inputs:

    ``Basis j`` (colour)
        Equirectangular radiance map ``c_j``, world-aligned, Non-Color (no colour transform).
    ``Canvas`` (colour)
        Any image of the output size; normally a blank generated image of the render size.
    ``Interpolation`` (menu)
        Map UV interpolation of the radiance maps: Bilinear (default), Bicubic, Anisotropic,
        Nearest.  The maps wrap around in u (Repeat) and clamp at the poles (Extend).
    ``Exposure`` (float, stops), ``Effects`` (menu: Geometry / Doppler / All)
    ``Beta`` (vector)
        Observer velocity over c, world frame.
    Panel *Camera*: ``Projection`` (menu: Perspective / Equirectangular), ``Rotation``
        (Euler XYZ, radians, the camera's world rotation), ``Scale X``, ``Scale Y``,
        ``Offset X``, ``Offset Y`` (:meth:`CameraModel.plane_params`, in canvas pixels).
    Panel *Map*: ``Map Frame`` (menu: Rest / Moving), ``Map Beta`` (the maps' frame velocity
        β_c, with Moving), ``Map Rotation`` (Euler XYZ,
        the map frame's world rotation), ``Map Projection`` (menu: Equirectangular /
        Perspective), ``Map Scale``, ``Map Offset`` (the window); defaults: a world-aligned
        rest-frame equirectangular map (:func:`map_inputs`).
    Panel *Doppler LUT*: ``LUT`` (the image of :meth:`DopplerLUT.to_image_rows`, see
        :func:`.images.new_lut_image`), ``LUT log D min``, ``LUT log D max`` (``lut.log_d[0]``,
        ``lut.log_d[-1]``), ``LUT Luminance`` (``lut.luminance``).
    Panel *RGB Content* (only with ``rgb_basis``): ``RGB Model`` (menu: Tint / Spectral),
        ``RGB Table`` (:func:`.images.new_rgb_table_image`), ``RGB Rest White``, ``RGB Warp``,
        ``RGB t max``, ``RGB D Nodes``, ``RGB Chroma Nodes`` (:func:`.panels.rgb_panel`).

    Use :func:`lens_inputs` / :func:`set_lens_inputs` to fill the values in.
    """
    n_basis = int(n_basis)
    if n_basis < 1:
        raise ValueError(f"the lens needs at least one basis, got {n_basis}")
    map_names = basis_socket_names(n_basis, basis_names)
    if set(_LENS_INPUTS + RGB_INPUTS + MOTION_INPUTS) & set(map_names):
        raise ValueError(f"basis names clash with the lens's own inputs: {map_names}")
    if isinstance(cross_terms, bool):
        cross = [cross_terms] * n_basis
    else:
        cross = [bool(c) for c in cross_terms]
        if len(cross) != n_basis:
            raise ValueError(f"cross_terms needs one flag per basis ({n_basis}), got {cross}")

    spec = _lens_spec(map_names, rgb=rgb_basis is not None) + (
        [varying_panel()] if varying else []) + (
        [motion_panel([map_names[j] for j in moving_bases], rgb_basis in moving_bases)]
        if moving else [])
    tree = reset_tree(name)
    apply_interface(tree, spec)
    g = Graph(tree)

    # -- rays -------------------------------------------------------------------------------
    g.frame("Frame Rays", "Pixel → observer ray → rest-frame ray; Doppler factor D", -22, -5)
    gi = g.group_input("Group Input Camera", -22, -5)
    with g.scope("Camera Ray", -21, -5):
        d_obs = camera_ray(g, gi)
    with g.scope("Aberration", -11, -5):
        d_rest, dop = aberration(g, d_obs, gi["Beta"])
    g.end_frame()
    uv = _map_lookup(g, d_rest, -22, -1.6)
    if moving:
        gim = g.group_input("Group Input Motion", -6, -3.2)
        log_d_e = g.map_uv("Sample Motion Log D", gim["Motion Log D"], uv, gim["Interpolation"],
                           "Repeat", "Extend", -5, -3.2, label="Motion Log D (Repeat × Extend)")
        dop_total = emitter_doppler_factor(g, dop, log_d_e, -4, -3.2)

    (log_d, ln_d, row_value), (log_d_t, ln_d_t, row_value_t) = lut_lookups(
        g, n_basis, dop, dop_total if moving else None)

    # -- per basis, effects and exposure ----------------------------------------------------
    def sample(j, gim, r0):
        mname = map_names[j]
        return g.map_uv(f"Sample {j}", gim[mname], uv, gim["Interpolation"], "Repeat",
                        "Extend", 5, r0, label=f"{mname} (Repeat × Extend)")

    def varying_term():
        giv = g.group_input("Group Input Varying Maps", 5, 0.6)
        c = g.map_uv("Sample Varying", giv["Varying"], uv, giv["Interpolation"], "Repeat",
                     "Extend", 6, 0.6, label="Varying (Repeat × Extend)")
        a = g.map_uv("Sample Varying Log T", giv["Varying Log T"], uv, giv["Interpolation"],
                     "Repeat", "Extend", 6, 1.0, label="Varying Log T (Repeat × Extend)")
        return varying_temperature_term(g, c, a, log_d_t, 7, -4.0)

    def moving_term():
        parts = []
        for j in moving_bases:
            name = moving_part_socket(map_names[j])
            gim = g.group_input(f"Group Input {name}", 5, -6.0 - 1.8 * len(parts))
            parts.append((j, g.map_uv(f"Sample {name}", gim[name], uv, gim["Interpolation"],
                                      "Repeat", "Extend", 6, -6.0 - 1.8 * len(parts),
                                      label=f"{name} (Repeat × Extend)")))
        return moving_parts_term(g, row_value_t, parts, cross, n_basis, ln_d_t, rgb_basis,
                                 7, -6.0)

    img = spectral_step(g, n_basis, cross, row_value, log_d, sample,
                        lambda j: f"{map_names[j]}: c_j(d_rest) ⊙ R_j(D)",
                        rgb_basis=rgb_basis, log_doppler=ln_d,
                        extra=combine_extras(g, varying_term if varying else None,
                                             moving_term if moving_bases else None))

    go = g.group_output("Group Output", 15, 2.6)
    g.set(go["Image"], img)
    g.set(go["Doppler Factor"], dop_total if moving else dop)
    return finish(tree, spec, f"Starbow relativistic lens, {n_basis} basis map(s): "
                              "aberration, Doppler shift and searchlight effect")


# ---------------------------------------------------------------------------------------------
# Feeding the group
# ---------------------------------------------------------------------------------------------
def rotation_to_euler_xyz(rotation):
    """Euler XYZ angles (radians) of a 3×3 rotation, as Blender's ``rotation_euler`` uses them.

    The columns are normalised first, so a world matrix's scaled 3×3 part may be passed.
    ``Vector Rotate`` (Euler XYZ) in the group applies ``Rz(z) Ry(y) Rx(x)``.
    """
    r = np.asarray(rotation, dtype=np.float64)
    if r.shape != (3, 3) or not np.all(np.isfinite(r)):
        raise ValueError("rotation must be a finite 3×3 matrix")
    n = np.linalg.norm(r, axis=0)
    if np.any(n == 0):
        raise ValueError("rotation has a zero column")
    m = mathutils.Matrix((r / n).tolist())
    return tuple(float(a) for a in m.to_euler("XYZ"))


def lens_inputs(camera, beta, lut=None, effects="all", exposure=0.0, interpolation="Bilinear",
                observer_map=None, rgb_table=None, rgb_model=DEFAULT_RGB_MODEL):
    """The values of the lens group node's non-image inputs for one frame.

    Parameters
    ----------
    camera : CameraModel
        The output camera; its resolution must be the canvas's (the render resolution).
    beta : array_like
        Observer velocity over c in world coordinates, shape ``(3,)``.
    lut : DopplerLUT, optional
        Its ``log_d`` (uniform ln D grid) and ``luminance`` go to the LUT inputs; needed
        unless ``effects == 'geometry'``.
    effects : {'geometry', 'doppler', 'all'}
    exposure : float
        Stops.
    interpolation : {'Bilinear', 'Bicubic', 'Anisotropic', 'Nearest'}
    observer_map : ObserverMap, optional
        The maps' geometry (:mod:`starbow.addon.core.capture_plan`): adds the *Map* panel's
        values (:func:`map_inputs`).  Without it they are left as they are (the defaults:
        a full capture's map).
    rgb_table : RGBTable, optional
        For a group built with ``rgb_basis``: the *RGB Content* panel's values
        (:func:`rgb_inputs`; its image is fed separately, :func:`.images.new_rgb_table_image`).
    rgb_model : {'spectral', 'tint'}
        The *RGB Model* menu (with ``rgb_table``).

    Returns
    -------
    dict
        Input name → value, ready for :func:`set_lens_inputs`.  Perspective cameras get the
        image-plane inputs; equirectangular cameras leave them as they are.

    Raises
    ------
    ValueError
        Bad ``beta`` (:func:`optics.validate_beta`), unknown ``effects`` or
        ``interpolation``, a missing LUT, a non-increasing LUT grid, a non-finite exposure,
        an unknown ``rgb_model``, an RGB table of another working space than the LUT's.
    """
    b = optics.validate_beta(beta)
    if b.shape != (3,):
        raise ValueError(f"beta must be one 3-vector, got shape {b.shape}")
    if effects not in EFFECTS:
        raise ValueError(f"effects must be one of {EFFECTS}, got {effects!r}")
    if interpolation not in INTERPOLATIONS:
        raise ValueError(f"interpolation must be one of {INTERPOLATIONS}, got {interpolation!r}")
    if effects != "geometry" and lut is None:
        raise ValueError("the Doppler and searchlight effects need a LUT")
    exposure = float(exposure)
    if not math.isfinite(exposure):
        raise ValueError("exposure must be finite")
    values = {
        "Projection": PROJECTIONS[camera.projection],
        "Rotation": rotation_to_euler_xyz(camera.rotation),
        "Beta": tuple(float(x) for x in b),
        "Effects": EFFECT_ITEMS[effects],
        "Exposure": exposure,
        "Interpolation": interpolation,
    }
    if camera.projection == "PERSP":
        sx, sy, ox, oy = camera.plane_params()
        values.update({"Scale X": float(sx), "Scale Y": float(sy), "Offset X": float(ox),
                       "Offset Y": float(oy)})
    if lut is not None:
        log_d = np.asarray(lut.log_d, dtype=np.float64)
        if log_d.ndim != 1 or log_d.size < 2 or not log_d[-1] > log_d[0]:
            raise ValueError("the LUT's log_d must be an increasing grid of at least 2 points")
        values["LUT log D min"] = float(log_d[0])
        values["LUT log D max"] = float(log_d[-1])
        values["LUT Luminance"] = tuple(float(x) for x in np.asarray(lut.luminance))
    if observer_map is not None:
        values.update(map_inputs(observer_map))
    if rgb_table is not None:
        if lut is not None and rgb_table.working_space != lut.working_space:
            raise ValueError(f"the RGB table is for {rgb_table.working_space!r}, the LUT for "
                             f"{lut.working_space!r}")
        values.update(rgb_inputs(rgb_table, rgb_model))
    return values


def rgb_inputs(table, model=DEFAULT_RGB_MODEL):
    """The *RGB Content* panel's values (:func:`.panels.rgb_panel`) for an
    :class:`~starbow.addon.core.rgb_model.RGBTable` and a model.

    Raises
    ------
    ValueError
        ``model`` is not one of :data:`starbow.addon.core.rgb_model.MODELS`.
    """
    if model not in RGB_MODEL_ITEMS:
        raise ValueError(f"rgb model must be one of {tuple(RGB_MODEL_ITEMS)}, got {model!r}")
    return {"RGB Model": RGB_MODEL_ITEMS[model],
            "RGB Rest White": tuple(float(x) for x in np.asarray(table.rest_white)),
            "RGB Warp": float(table.warp), "RGB t max": float(table.t_max),
            "RGB D Nodes": int(table.n_d), "RGB Chroma Nodes": int(table.n_chroma)}


def map_inputs(observer_map=None):
    """The *Map* panel's values for an :class:`~starbow.addon.core.capture_plan.ObserverMap`.

    ``None`` gives the defaults: a full capture's world-aligned rest-frame equirectangular map
    (Map Frame Rest, Map Beta 0, no rotation, identity window); a map gives Map Frame Moving
    and its β_c.
    """
    if observer_map is None:
        return {"Map Frame": "Rest", "Map Beta": (0.0, 0.0, 0.0),
                "Map Rotation": (0.0, 0.0, 0.0), "Map Projection": "Equirectangular",
                "Map Scale": (1.0, 1.0, 1.0), "Map Offset": (0.0, 0.0, 0.0)}
    v = observer_map.lens_values()
    b = optics.validate_beta(v["Map Beta"], name="map beta")
    return {"Map Frame": "Moving", "Map Beta": tuple(float(x) for x in b),
            "Map Rotation": rotation_to_euler_xyz(v["Map Rotation"]),
            "Map Projection": MAP_PROJECTIONS[observer_map.projection],
            "Map Scale": tuple(float(x) for x in v["Map Scale"]),
            "Map Offset": tuple(float(x) for x in v["Map Offset"])}


#: Set ``values`` (from :func:`lens_inputs`) on a lens group node's input sockets.
set_lens_inputs = set_inputs
