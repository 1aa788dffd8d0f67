# SPDX-License-Identifier: GPL-3.0-or-later
"""The "Starbow Lens" compositor node group: the relativistic lens evaluated in the compositor.

The group is the node twin of :func:`starbow.addon.core.remap.relativistic_image`: for every
output pixel it forms the observer's viewing direction, aberrates it into the rest frame S,
samples the per-basis equirectangular radiance maps there and applies the Doppler–searchlight
LUT.  Everything happens inside the node graph, so a final render needs no Python.

Structure (each step is its own, reusable node group)::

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

The *Map* panel (Map Beta, Map Rotation, Map Projection, Map Scale, Map Offset) says what
frame and parametrisation the radiance maps are in.  Its defaults (β_c = 0, no rotation,
equirectangular, identity window) are the full capture's world-aligned rest-frame map, for
which the lens is what it always was; the adaptive capture (:mod:`starbow.addon.core.
capture_plan`) stores its map in the frame of an observer moving with β_c = β, on the output's
own pixel grid, and fills the panel with :func:`map_inputs`.

Interface conventions: see :func:`build_lens_group` and :func:`lens_inputs`.
"""

from __future__ import annotations

import math

import bpy
import mathutils
import numpy as np

from ..addon.core import optics
from ..addon.core.remap import EFFECTS

__all__ = [
    "LENS_GROUP_NAME",
    "CAMERA_RAY_GROUP_NAME",
    "ABERRATION_GROUP_NAME",
    "EQUIRECT_UV_GROUP_NAME",
    "LUT_POSITION_GROUP_NAME",
    "LUT_ROW_GROUP_NAME",
    "PROJECTIONS",
    "EFFECT_ITEMS",
    "INTERPOLATIONS",
    "build_lens_group",
    "build_camera_ray_group",
    "build_aberration_group",
    "build_equirect_uv_group",
    "build_lut_position_group",
    "build_lut_row_group",
    "basis_socket_names",
    "lens_inputs",
    "map_inputs",
    "set_lens_inputs",
    "new_float_image",
    "new_canvas_image",
    "new_lut_image",
    "rotation_to_euler_xyz",
]

LENS_GROUP_NAME = "Starbow Lens"
CAMERA_RAY_GROUP_NAME = "Starbow Camera Ray"
ABERRATION_GROUP_NAME = "Starbow Aberration"
EQUIRECT_UV_GROUP_NAME = "Starbow Equirect UV"
LUT_POSITION_GROUP_NAME = "Starbow LUT Position"
LUT_ROW_GROUP_NAME = "Starbow LUT Row"

#: ``CameraModel.projection`` → item of the group's "Projection" menu.
PROJECTIONS = {"PERSP": "Perspective", "EQUIRECT": "Equirectangular"}
#: ``remap.EFFECTS`` name → item of the group's "Effects" menu.
EFFECT_ITEMS = {"geometry": "Geometry", "doppler": "Doppler", "all": "All"}
#: ``ObserverMap.projection`` → item of the group's "Map Projection" menu.
MAP_PROJECTIONS = {"EQUIRECT": "Equirectangular", "PERSP": "Perspective"}
#: Items of Map UV's interpolation menu that the "Interpolation" input passes through.
INTERPOLATIONS = ("Nearest", "Bilinear", "Bicubic", "Anisotropic")

_TAU = 2.0 * math.pi


# ---------------------------------------------------------------------------------------------
# Small graph-building helpers
# ---------------------------------------------------------------------------------------------
class _Graph:
    """Thin helper over a node tree: named nodes, links, constants, frames and a grid layout."""

    COL = 220.0  # horizontal grid step
    ROW = 190.0  # vertical grid step

    def __init__(self, tree):
        self.tree = tree
        self._frame = None

    # -- nodes ----------------------------------------------------------------------------------
    def frame(self, name, label, col=0.0, row=0.0):
        f = self.tree.nodes.new("NodeFrame")
        f.name = name
        f.label = label
        f.label_size = 16
        f.location = (col * self.COL, -row * self.ROW)
        self._frame = f
        return f

    def end_frame(self):
        self._frame = None

    def node(self, idname, name, col, row, label=None, **props):
        n = self.tree.nodes.new(idname)
        n.name = name
        if label:
            n.label = label
        for key, value in props.items():
            setattr(n, key, value)
        if self._frame is not None:
            n.parent = self._frame
        loc = (col * self.COL, -row * self.ROW)
        if hasattr(n, "location_absolute"):
            n.location_absolute = loc
        else:  # pragma: no cover - older API
            n.location = loc
        return n

    def set(self, socket, value):
        """Link ``value`` into ``socket`` if it is a socket, else set the socket's default."""
        if isinstance(value, bpy.types.NodeSocket):
            self.tree.links.new(value, socket)
        elif value is not None:
            socket.default_value = value

    def math(self, name, op, a, b=None, c=None, col=0, row=0, label=None):
        n = self.node("ShaderNodeMath", name, col, row, label=label, operation=op)
        n.use_clamp = False
        for i, v in enumerate((a, b, c)):
            self.set(n.inputs[i], v)
        return n.outputs[0]

    def vmath(self, name, op, a, b=None, scale=None, col=0, row=0, label=None, out=0):
        n = self.node("ShaderNodeVectorMath", name, col, row, label=label, operation=op)
        self.set(n.inputs[0], a)
        if b is not None:
            self.set(n.inputs[1], b)
        if scale is not None:
            self.set(n.inputs["Scale"], scale)
        return n.outputs[out]

    def combine(self, name, x, y, z, col=0, row=0, label=None):
        n = self.node("ShaderNodeCombineXYZ", name, col, row, label=label)
        for i, v in enumerate((x, y, z)):
            self.set(n.inputs[i], v)
        return n.outputs[0]

    def separate(self, name, vec, col=0, row=0, label=None):
        n = self.node("ShaderNodeSeparateXYZ", name, col, row, label=label)
        self.set(n.inputs[0], vec)
        return n.outputs

    def menu_switch(self, name, data_type, items, col=0, row=0, label=None):
        n = self.node("GeometryNodeMenuSwitch", name, col, row, label=label)
        n.data_type = data_type
        n.enum_items.clear()
        for item in items:
            n.enum_items.new(item)
        return n

    def map_uv(self, name, image, uv, interpolation, ext_x, ext_y, col=0, row=0, label=None):
        n = self.node("CompositorNodeMapUV", name, col, row, label=label)
        self.set(n.inputs["Image"], image)
        self.set(n.inputs["UV"], uv)
        self.set(n.inputs["Interpolation"], interpolation)
        self.set(n.inputs["Extension X"], ext_x)
        self.set(n.inputs["Extension Y"], ext_y)
        return n.outputs["Image"]

    def group(self, name, tree, col=0, row=0, label=None):
        n = self.node("CompositorNodeGroup", name, col, row, label=label)
        n.node_tree = tree
        return n

    def group_input(self, name, col, row):
        return self.node("NodeGroupInput", name, col, row).outputs

    def group_output(self, name, col, row):
        return self.node("NodeGroupOutput", name, col, row).inputs


# Interface specification: ("socket", in_out, name, socket_type, options) or ("panel", name, [...]).
def _sock(in_out, name, socket_type, **options):
    return ("socket", in_out, name, socket_type, options)


def _panel(name, items, closed=False):
    return ("panel", name, items, closed)


def _flatten(spec):
    out = []
    for item in spec:
        if item[0] == "panel":
            out.append(("panel", item[1]))
            out.extend(_flatten(item[2]))
        else:
            out.append(item[:4])
    return out


def _interface_signature(tree):
    sig = []
    for item in tree.interface.items_tree:
        if item.item_type == "PANEL":
            sig.append(("panel", item.name))
        else:
            sig.append(("socket", item.in_out, item.name, item.socket_type))
    return sig


def _apply_interface(tree, spec):
    """Make ``tree``'s interface equal ``spec``.

    An interface that already matches (names, types, order, panels) is kept, so links to the
    group's sockets in other trees survive a rebuild; otherwise it is recreated.  Options
    (defaults, limits, descriptions) are (re)applied either way.
    """
    flat = _flatten(spec)  # specs list outputs first, as ``items_tree`` does
    if _interface_signature(tree) != flat:
        tree.interface.clear()
        _create_items(tree, spec, None)
    _apply_options(tree, spec)


def _create_items(tree, spec, parent):
    for item in spec:
        if item[0] == "panel":
            panel = tree.interface.new_panel(item[1], default_closed=item[3])
            if parent is not None:  # pragma: no cover - no nested panels used
                tree.interface.move_to_parent(panel, parent, len(parent.interface_items))
            _create_items(tree, item[2], panel)
        else:
            _, in_out, name, socket_type, _opts = item
            tree.interface.new_socket(name, in_out=in_out, socket_type=socket_type,
                                      parent=parent)


def _socket_items(tree):
    return {(s.in_out, s.name): s for s in tree.interface.items_tree if s.item_type == "SOCKET"}


def _apply_options(tree, spec):
    sockets = _socket_items(tree)

    def walk(items):
        for item in items:
            if item[0] == "panel":
                walk(item[2])
                continue
            _, in_out, name, _socket_type, opts = item
            s = sockets[(in_out, name)]
            for key in ("subtype", "description", "min_value", "max_value", "hide_value"):
                if key in opts:
                    setattr(s, key, opts[key])
            # Menu defaults can only be set once the menu's items are known (after linking).
            if "default" in opts and s.socket_type != "NodeSocketMenu":
                s.default_value = opts["default"]

    walk(spec)


def _apply_menu_defaults(tree, spec):
    sockets = _socket_items(tree)
    for item in _walk_sockets(spec):
        _, in_out, name, socket_type, opts = item
        if socket_type == "NodeSocketMenu" and "default" in opts:
            sockets[(in_out, name)].default_value = opts["default"]


def _walk_sockets(spec):
    for item in spec:
        if item[0] == "panel":
            yield from _walk_sockets(item[2])
        else:
            yield item


def _reset_tree(name):
    tree = bpy.data.node_groups.get(name)
    if tree is not None and tree.bl_idname != "CompositorNodeTree":
        raise ValueError(f"node group {name!r} exists and is not a compositor node group")
    if tree is None:
        tree = bpy.data.node_groups.new(name, "CompositorNodeTree")
    tree.nodes.clear()
    return tree


def _finish(tree, spec, description):
    tree.description = description
    _apply_menu_defaults(tree, spec)
    tree.interface_update(bpy.context)
    return tree


# ---------------------------------------------------------------------------------------------
# Sub-groups
# ---------------------------------------------------------------------------------------------
def build_camera_ray_group(name=CAMERA_RAY_GROUP_NAME):
    """Build "Starbow Camera Ray": canvas pixel → unit viewing direction in world axes.

    Inputs: ``Canvas`` (its size is the output's), ``Projection`` (menu: Perspective /
    Equirectangular), ``Rotation`` (the camera's world rotation, Euler XYZ in radians), and
    the perspective image plane ``Scale X``, ``Scale Y``, ``Offset X``, ``Offset Y`` of
    :meth:`CameraModel.plane_params` (``x_cam = (px + ½) Scale X + Offset X``, same for y,
    ``z_cam = −1``, pixel indices from the bottom-left).  Equirectangular: the camera's −Z at
    the image centre, +Y at the top (:class:`CameraModel`).  Output: ``Direction``.
    """
    spec = [
        _sock("OUTPUT", "Direction", "NodeSocketVector"),
        _sock("INPUT", "Canvas", "NodeSocketColor", default=(0.0, 0.0, 0.0, 1.0)),
        _sock("INPUT", "Projection", "NodeSocketMenu", default="Perspective"),
        _sock("INPUT", "Rotation", "NodeSocketVector", subtype="EULER", default=(0.0, 0.0, 0.0)),
        _sock("INPUT", "Scale X", "NodeSocketFloat", default=1.0),
        _sock("INPUT", "Scale Y", "NodeSocketFloat", default=1.0),
        _sock("INPUT", "Offset X", "NodeSocketFloat", default=0.0),
        _sock("INPUT", "Offset Y", "NodeSocketFloat", default=0.0),
    ]
    tree = _reset_tree(name)
    _apply_interface(tree, spec)
    g = _Graph(tree)
    gi = g.group_input("Group Input", -1, 1)
    ic = g.node("CompositorNodeImageCoordinates", "Image Coordinates", 0, 1)
    g.set(ic.inputs[0], gi["Canvas"])

    g.frame("Frame Perspective", "Perspective: x = (px+½)·Scale X + Offset X, z = −1", 1, 0)
    px, py, _ = g.separate("Pixel XYZ", ic.outputs["Pixel"], 1, 0,
                           label="Pixel (bottom-left indices)")
    x = g.math("Plane X", "MULTIPLY_ADD", g.math("Centre X", "ADD", px, 0.5, col=2, row=-0.3,
                                                     label="px + ½"),
               gi["Scale X"], gi["Offset X"], col=3, row=-0.3, label="x on plane")
    y = g.math("Plane Y", "MULTIPLY_ADD", g.math("Centre Y", "ADD", py, 0.5, col=2, row=0.5,
                                                     label="py + ½"),
               gi["Scale Y"], gi["Offset Y"], col=3, row=0.5, label="y on plane")
    persp = g.vmath("Normalize Perspective", "NORMALIZE",
                    g.combine("Plane Point", x, y, -1.0, 4, 0, label="(x, y, −1)"),
                    col=5, row=0)
    g.end_frame()

    g.frame("Frame Equirect", "Equirectangular 360°: −Z at the centre, +Y up", 1, 2)
    u, v, _ = g.separate("Normalized XYZ", ic.outputs["Normalized"], 1, 2,
                         label="Normalized (pixel centres)")
    az = g.math("Azimuth", "MULTIPLY_ADD", u, _TAU, -math.pi, col=2, row=1.8,
                label="azimuth = (u − ½)·2π")
    lat = g.math("Latitude", "MULTIPLY_ADD", v, math.pi, -0.5 * math.pi, col=2, row=2.6,
                 label="latitude = (v − ½)·π")
    cl = g.math("Cos Latitude", "COSINE", lat, col=3, row=2.2)
    sl = g.math("Sin Latitude", "SINE", lat, col=3, row=3.0)
    ex = g.math("Equirect X", "MULTIPLY", cl, g.math("Sin Azimuth", "SINE", az, col=3, row=1.4),
                col=4, row=1.6, label="x = cos lat · sin az")
    ez = g.math("Equirect Z", "MULTIPLY", g.math("Minus Cos Latitude", "MULTIPLY", cl, -1.0,
                                                 col=4, row=2.4),
                g.math("Cos Azimuth", "COSINE", az, col=3, row=3.8), col=5, row=2.4,
                label="z = −cos lat · cos az")
    equi = g.combine("Equirect Direction", ex, sl, ez, 6, 2)
    g.end_frame()

    sw = g.menu_switch("Projection Switch", "VECTOR", ("Perspective", "Equirectangular"), 7, 1,
                       label="Projection")
    g.set(sw.inputs["Menu"], gi["Projection"])
    g.set(sw.inputs["Perspective"], persp)
    g.set(sw.inputs["Equirectangular"], equi)
    gi2 = g.group_input("Group Input Rotation", 7, 2.2)
    rot = g.node("ShaderNodeVectorRotate", "Camera To World", 8, 1, label="camera → world",
                 rotation_type="EULER_XYZ")
    g.set(rot.inputs["Vector"], sw.outputs[0])
    g.set(rot.inputs["Rotation"], gi2["Rotation"])
    go = g.group_output("Group Output", 9, 1)
    g.set(go["Direction"], rot.outputs[0])
    return _finish(tree, spec, "Canvas pixel → unit viewing direction in world axes (Starbow)")


def build_aberration_group(name=ABERRATION_GROUP_NAME):
    r"""Build "Starbow Aberration": observer-frame direction → rest-frame direction and D.

    With :math:`\hat u = \beta/|\beta|`, :math:`\mu = d\cdot\hat u`,
    :math:`d_\perp = d - \mu\hat u`:
    :math:`d_{rest} \propto d_\perp/\gamma + (\mu - \beta)\hat u` (normalised; its length
    is :math:`1 - \beta\mu`) and :math:`D = \gamma(1 - \beta\mu)` (:func:`optics.aberrate`,
    :func:`optics.doppler_factor`).  ``β = 0`` gives :math:`\hat u = 0`, so
    :math:`d_{rest} = d` and :math:`D = 1` with no division by zero.
    """
    spec = [
        _sock("OUTPUT", "Direction", "NodeSocketVector"),
        _sock("OUTPUT", "Doppler Factor", "NodeSocketFloat"),
        _sock("INPUT", "Direction", "NodeSocketVector", default=(0.0, 0.0, -1.0)),
        _sock("INPUT", "Beta", "NodeSocketVector", subtype="XYZ", default=(0.0, 0.0, 0.0)),
    ]
    tree = _reset_tree(name)
    _apply_interface(tree, spec)
    g = _Graph(tree)
    gi = g.group_input("Group Input", -1, 1)

    g.frame("Frame Speed", "speed |β|, direction û (0 at rest), 1/γ", 0, 0)
    b = g.vmath("Speed", "LENGTH", gi["Beta"], col=0, row=0, label="|β|", out=1)
    inv_b = g.math("Inverse Speed", "DIVIDE", 1.0,
                   g.math("Speed Floor", "MAXIMUM", b, 1e-30, col=1, row=0), col=2, row=0,
                   label="1 / max(|β|, 1e-30)")
    u_hat = g.vmath("Motion Direction", "SCALE", gi["Beta"], scale=inv_b, col=3, row=0,
                    label="û")
    inv_gamma = g.math("Inverse Gamma", "SQRT",
                       g.math("One Minus Beta Squared", "MULTIPLY",
                              g.math("One Minus Beta", "SUBTRACT", 1.0, b, col=1, row=0.8),
                              g.math("One Plus Beta", "ADD", 1.0, b, col=1, row=1.6),
                              col=2, row=1.0, label="(1 − β)(1 + β)"),
                       col=3, row=1.0, label="1/γ")
    g.end_frame()

    g.frame("Frame Aberrate", "d_rest ∝ d⊥/γ + (μ − β) û", 4, 0)
    mu = g.vmath("Mu", "DOT_PRODUCT", gi["Direction"], u_hat, col=4, row=0, label="μ = d·û",
                 out=1)
    d_par = g.vmath("Parallel Part", "SCALE", u_hat, scale=mu, col=5, row=0, label="μ û")
    d_perp = g.vmath("Perpendicular Part", "SUBTRACT", gi["Direction"], d_par, col=6, row=0,
                     label="d⊥ = d − μ û")
    a = g.vmath("Perp Over Gamma", "SCALE", d_perp, scale=inv_gamma, col=7, row=0,
                label="d⊥/γ")
    c = g.vmath("Parallel Rest", "SCALE", u_hat,
                scale=g.math("Mu Minus Beta", "SUBTRACT", mu, b, col=6, row=1, label="μ − β"),
                col=7, row=1, label="(μ − β) û")
    d_rest = g.vmath("Rest Direction", "NORMALIZE",
                     g.vmath("Sum Rest", "ADD", a, c, col=8, row=0.5), col=9, row=0.5,
                     label="d_rest")
    g.end_frame()

    g.frame("Frame Doppler", "D = γ (1 − β μ)", 4, 2)
    dop = g.math("Doppler", "DIVIDE",
                 g.math("One Minus Beta Mu", "SUBTRACT", 1.0,
                        g.math("Beta Mu", "MULTIPLY", b, mu, col=6, row=2.2, label="β μ"),
                        col=7, row=2.2, label="1 − β μ"),
                 inv_gamma, col=8, row=2.2, label="D")
    g.end_frame()

    go = g.group_output("Group Output", 10, 1)
    g.set(go["Direction"], d_rest)
    g.set(go["Doppler Factor"], dop)
    return _finish(tree, spec, "Relativistic aberration obs → rest and Doppler factor (Starbow)")


def build_equirect_uv_group(name=EQUIRECT_UV_GROUP_NAME):
    """Build "Starbow Equirect UV": world direction → Map UV coordinates of an equirect map.

    ``u = ½ − atan2(y, x)/2π``, ``v = ½ + atan2(z, √(x² + y²))/π`` (Blender's world-texture
    mapping, :func:`sphere.direction_to_equirect_uv`; ``atan2`` instead of ``asin`` stays exact
    at the poles and never sees an argument past ±1), ``UV.z = 1`` (Map UV's mask).
    """
    spec = [
        _sock("OUTPUT", "UV", "NodeSocketVector"),
        _sock("INPUT", "Direction", "NodeSocketVector", default=(1.0, 0.0, 0.0)),
    ]
    tree = _reset_tree(name)
    _apply_interface(tree, spec)
    g = _Graph(tree)
    gi = g.group_input("Group Input", 0, 1)
    x, y, z = g.separate("Direction XYZ", gi["Direction"], 1, 1)
    lon = g.math("Longitude", "ARCTAN2", y, x, col=2, row=0, label="atan2(y, x)")
    u = g.math("U", "MULTIPLY_ADD", lon, -1.0 / _TAU, 0.5, col=3, row=0,
               label="u = ½ − atan2(y, x)/2π")
    rho = g.vmath("Horizontal Length", "LENGTH", g.combine("Horizontal", x, y, 0.0, 2, 1),
                  col=3, row=1, label="√(x² + y²)", out=1)
    lat = g.math("Latitude", "ARCTAN2", z, rho, col=4, row=1, label="atan2(z, √(x² + y²))")
    v = g.math("V", "MULTIPLY_ADD", lat, 1.0 / math.pi, 0.5, col=5, row=1,
               label="v = ½ + latitude/π")
    uv = g.combine("UV", u, v, 1.0, 6, 0.5, label="(u, v, 1)")
    go = g.group_output("Group Output", 7, 0.5)
    g.set(go["UV"], uv)
    return _finish(tree, spec, "World direction → equirectangular UV, z = 1 (Starbow)")


def build_lut_position_group(name=LUT_POSITION_GROUP_NAME):
    """Build "Starbow LUT Position": the texture coordinate of D on the LUT's ln D grid.

    The LUT image (:meth:`DopplerLUT.to_image_rows`) has ``size`` texels per row, texel ``i``
    holding the table at ``ln D = Log D Min + i (Log D Max − Log D Min)/(size − 1)``, centred
    at ``u = (i + ½)/size``; ``size`` is read from the image itself (Image Info), so it cannot
    disagree with the data.  With ``f = (ln D − min)/(max − min)·(size − 1)`` clamped to
    ``[0, size − 1]`` (D outside the table takes the end values, as :meth:`DopplerLUT.lookup`):

    Outputs ``U`` = ``(f + ½)/size`` (a bilinear lookup there interpolates linearly in ln D)
    and ``Log D`` = ln D clamped to the table's range (for the D⁵ of the Doppler-only effect).

    For a grid symmetric about ln D = 0 (odd sizes, :func:`lut.build_lut`) D = 1 gives
    ``t = ½`` and ``f = (size − 1)/2`` exactly in float32, and ``U·size − ½`` is that texel
    index again, so β = 0 reads the D = 1 node exactly: the identity.
    """
    spec = [
        _sock("OUTPUT", "U", "NodeSocketFloat"),
        _sock("OUTPUT", "Log D", "NodeSocketFloat"),
        _sock("INPUT", "LUT", "NodeSocketColor", default=(1.0, 1.0, 1.0, 1.0)),
        _sock("INPUT", "Doppler Factor", "NodeSocketFloat", default=1.0, min_value=0.0),
        _sock("INPUT", "Log D Min", "NodeSocketFloat", default=-4.0),
        _sock("INPUT", "Log D Max", "NodeSocketFloat", default=4.0),
    ]
    tree = _reset_tree(name)
    _apply_interface(tree, spec)
    g = _Graph(tree)
    gi = g.group_input("Group Input", -1, 1)
    info = g.node("CompositorNodeImageInfo", "LUT Info", 0, 2, label="LUT size")
    g.set(info.inputs[0], gi["LUT"])
    size, _, _ = g.separate("LUT Resolution", info.outputs["Resolution"], 1, 2,
                            label="size = LUT width")
    last = g.math("Last Texel", "SUBTRACT", size, 1.0, col=2, row=2, label="size − 1")
    ln_d = g.math("Log D", "LOGARITHM", gi["Doppler Factor"], math.e, col=0, row=0,
                  label="ln D")
    t = g.math("Grid Position", "DIVIDE",
               g.math("Log D Offset", "SUBTRACT", ln_d, gi["Log D Min"], col=1, row=0,
                      label="ln D − min"),
               g.math("Log D Span", "SUBTRACT", gi["Log D Max"], gi["Log D Min"], col=1, row=1,
                      label="max − min"),
               col=2, row=0, label="t = (ln D − min)/(max − min)")
    f = g.math("Texel Index", "MULTIPLY", t, last, col=3, row=0, label="f = t·(size − 1)")
    fc = g.math("Clamp High", "MINIMUM", g.math("Clamp Low", "MAXIMUM", f, 0.0, col=4, row=0,
                                                label="max(f, 0)"),
                last, col=5, row=0, label="min(·, size − 1)")
    u = g.math("U", "DIVIDE", g.math("Texel Centre", "ADD", fc, 0.5, col=6, row=0,
                                     label="f + ½"),
               size, col=7, row=0, label="u = (f + ½)/size")
    ln_dc = g.math("Log D Clamped", "MINIMUM",
                   g.math("Log D At Least Min", "MAXIMUM", ln_d, gi["Log D Min"], col=1,
                          row=3),
                   gi["Log D Max"], col=2, row=3, label="ln D in [min, max]")
    go = g.group_output("Group Output", 8, 1)
    g.set(go["U"], u)
    g.set(go["Log D"], ln_dc)
    return _finish(tree, spec, "Doppler factor → texture u on the LUT's ln D grid (Starbow)")


def build_lut_row_group(name=LUT_ROW_GROUP_NAME):
    """Build "Starbow LUT Row": one LUT row, linearly interpolated at texture coordinate ``U``.

    Row ``Row`` (0 = the image's bottom row, :meth:`DopplerLUT.to_image_rows`) is cut out of
    the LUT image with Crop (a 1-pixel-high image) and sampled with Map UV (Bilinear, Extend)
    at ``(U, ½)``.  Cropping first keeps the neighbouring rows, whose values may differ by many
    orders of magnitude, out of the bilinear weights, whatever rounding ``v`` suffers.
    """
    spec = [
        _sock("OUTPUT", "Value", "NodeSocketColor"),
        _sock("INPUT", "LUT", "NodeSocketColor", default=(1.0, 1.0, 1.0, 1.0)),
        _sock("INPUT", "Row", "NodeSocketInt", default=0, min_value=0),
        _sock("INPUT", "U", "NodeSocketFloat", default=0.5),
    ]
    tree = _reset_tree(name)
    _apply_interface(tree, spec)
    g = _Graph(tree)
    gi = g.group_input("Group Input", -1, 1)
    info = g.node("CompositorNodeImageInfo", "LUT Info", 0, 2, label="LUT size")
    g.set(info.inputs[0], gi["LUT"])
    width, _, _ = g.separate("LUT Resolution", info.outputs["Resolution"], 1, 2,
                             label="LUT width")
    crop = g.node("CompositorNodeCrop", "Row Crop", 2, 1, label="cut out the row")
    g.set(crop.inputs["Image"], gi["LUT"])
    g.set(crop.inputs["X"], 0)
    g.set(crop.inputs["Y"], gi["Row"])
    g.set(crop.inputs["Width"], width)
    g.set(crop.inputs["Height"], 1)
    g.set(crop.inputs["Alpha Crop"], False)
    uv = g.combine("Row UV", gi["U"], 0.5, 1.0, 2, 0, label="(u, ½, 1)")
    value = g.map_uv("Row Sample", crop.outputs["Image"], uv, "Bilinear", "Extend", "Extend",
                     3, 0.5, label="row sample (Bilinear, Extend)")
    go = g.group_output("Group Output", 4, 0.5)
    g.set(go["Value"], value)
    return _finish(tree, spec, "One Doppler-LUT row, linear in ln D (Starbow)")


def basis_socket_names(n_basis, basis_names=None):
    """Names of the per-basis map inputs: ``"Basis 0"``… or the given ``basis_names``."""
    if basis_names is None:
        return [f"Basis {j}" for j in range(n_basis)]
    names = [str(n) for n in basis_names]
    if len(names) != n_basis or len(set(names)) != n_basis or any(not n for n in names):
        raise ValueError(f"need {n_basis} distinct non-empty basis names, got {names}")
    return names


#: Inputs of the lens besides the basis maps.
_LENS_INPUTS = ("Canvas", "Interpolation", "Exposure", "Effects", "Beta", "Projection",
                "Rotation", "Scale X", "Scale Y", "Offset X", "Offset Y", "Map Beta",
                "Map Rotation", "Map Projection", "Map Scale", "Map Offset", "LUT",
                "LUT log D min", "LUT log D max", "LUT Luminance")


def _look_and_camera_sockets(s):
    """Exposure, Effects, Beta and the Camera panel: the inputs the lens and the direct
    method's Doppler group share (``s``: the default image-plane scale)."""
    return [
        _sock("INPUT", "Exposure", "NodeSocketFloat", default=0.0,
              description="Exposure in stops (× 2^Exposure)"),
        _sock("INPUT", "Effects", "NodeSocketMenu", default="All",
              description="Geometry: aberration only. Doppler: plus the wavelength shift. "
                          "All: plus the searchlight effect"),
        _sock("INPUT", "Beta", "NodeSocketVector", subtype="XYZ", default=(0.0, 0.0, 0.0),
              description="Observer velocity over c in world coordinates, |β| < 1"),
        _panel("Camera", [
            _sock("INPUT", "Projection", "NodeSocketMenu", default="Perspective"),
            _sock("INPUT", "Rotation", "NodeSocketVector", subtype="EULER",
                  default=(0.0, 0.0, 0.0),
                  description="Camera world rotation, Euler XYZ (the object's world "
                              "rotation)"),
            _sock("INPUT", "Scale X", "NodeSocketFloat", default=s,
                  description="Image plane at z = −1: x = (px + ½)·Scale X + Offset X"),
            _sock("INPUT", "Scale Y", "NodeSocketFloat", default=s,
                  description="Image plane at z = −1: y = (py + ½)·Scale Y + Offset Y"),
            _sock("INPUT", "Offset X", "NodeSocketFloat", default=-960 * s),
            _sock("INPUT", "Offset Y", "NodeSocketFloat", default=-540 * s),
        ]),
    ]


def _lut_panel():
    """The Doppler LUT panel, shared by the lens and the Doppler group."""
    return (
        _panel("Doppler LUT", [
            _sock("INPUT", "LUT", "NodeSocketColor", default=(1.0, 1.0, 1.0, 1.0),
                  description="Float image of DopplerLUT.to_image_rows(): row j = ratio "
                              "R_j, row n + j = cross term Q_j"),
            _sock("INPUT", "LUT log D min", "NodeSocketFloat", default=-4.0,
                  description="ln D at the centre of the LUT's first texel"),
            _sock("INPUT", "LUT log D max", "NodeSocketFloat", default=4.0,
                  description="ln D at the centre of the LUT's last texel"),
            _sock("INPUT", "LUT Luminance", "NodeSocketVector",
                  default=(0.2126390, 0.7151687, 0.0721923),
                  description="Luminance weights w of the working space (cross terms "
                              "(w·c_j) Q_j)"),
        ])
    )


def _lens_spec(map_names):
    # A 36 mm / 50 mm camera at 1920 × 1080 until lens_inputs() sets the real plane.
    s = 36.0 / (1920 * 50.0)
    return [
        _sock("OUTPUT", "Image", "NodeSocketColor"),
        _sock("OUTPUT", "Doppler Factor", "NodeSocketFloat"),
        *[_sock("INPUT", n, "NodeSocketColor", default=(0.0, 0.0, 0.0, 1.0),
                description="Equirectangular radiance map of this basis (world-aligned, "
                            "scene-linear, Non-Color)") for n in map_names],
        _sock("INPUT", "Canvas", "NodeSocketColor", default=(0.0, 0.0, 0.0, 1.0),
              description="Any image of the output resolution (the render resolution): "
                          "its size is the output's"),
        _sock("INPUT", "Interpolation", "NodeSocketMenu", default="Bilinear",
              description="How the radiance maps are sampled"),
        *_look_and_camera_sockets(s),
        _panel("Map", [
            _sock("INPUT", "Map Beta", "NodeSocketVector", subtype="XYZ",
                  default=(0.0, 0.0, 0.0),
                  description="Velocity over c of the frame the maps are stored in (0: the "
                              "rest frame, a full capture; the frame's β: an adaptive one)"),
            _sock("INPUT", "Map Rotation", "NodeSocketVector", subtype="EULER",
                  default=(0.0, 0.0, 0.0),
                  description="The map frame's world rotation, Euler XYZ"),
            _sock("INPUT", "Map Projection", "NodeSocketMenu", default="Equirectangular",
                  description="Equirectangular: Blender's world mapping of the map frame. "
                              "Perspective: the image plane z = −1 of the map frame"),
            _sock("INPUT", "Map Scale", "NodeSocketVector", default=(1.0, 1.0, 1.0),
                  description="Window: u = a·Scale.x + Offset.x, v = b·Scale.y + Offset.y "
                              "(z unused)"),
            _sock("INPUT", "Map Offset", "NodeSocketVector", default=(0.0, 0.0, 0.0),
                  description="Window offset (z unused)"),
        ], closed=True),
        _lut_panel(),
    ]


def _map_lookup(g, d_rest, aberration_tree, uv_tree, col, row):
    """The *Map* stage: rest-frame direction → Map UV of the radiance maps (see module doc).

    ``d_map = aberrate(d_rest, −Map Beta)`` (the rest → map-frame aberration; exactly the
    direction for Map Beta = 0), rotated into the map frame (inverse of Map Rotation), then
    Equirectangular (Starbow Equirect UV) or Perspective (``(x, y)/(−z)``, UV.z = 1 in front
    of the plane, 0 behind: Map UV's mask), then the window ``(a·s_u + o_u, b·s_v + o_v)``.
    """
    g.frame("Frame Map", "d_rest → map frame (Map Beta, Map Rotation) → projection → window",
            col, row)
    gi = g.group_input("Group Input Map", col, row)
    minus = g.vmath("Minus Map Beta", "SCALE", gi["Map Beta"], scale=-1.0, col=col + 1,
                    row=row + 0.6, label="−β_c")
    mab = g.group("Map Aberration", aberration_tree, col + 2, row, label="rest → map frame")
    g.set(mab.inputs["Direction"], d_rest)
    g.set(mab.inputs["Beta"], minus)
    rot = g.node("ShaderNodeVectorRotate", "World To Map", col + 3, row,
                 label="world → map axes", rotation_type="EULER_XYZ", invert=True)
    g.set(rot.inputs["Vector"], mab.outputs["Direction"])
    g.set(rot.inputs["Rotation"], gi["Map Rotation"])
    equi = g.group("Map Equirect UV", uv_tree, col + 4, row - 0.5)
    g.set(equi.inputs["Direction"], rot.outputs[0])
    px, py, pz = g.separate("Map XYZ", rot.outputs[0], col + 4, row + 0.5)
    depth = g.math("Map Depth", "MAXIMUM", g.math("Map Minus Z", "MULTIPLY", pz, -1.0,
                                                  col=col + 5, row=row + 0.9, label="−z"),
                   1e-6, col=col + 6, row=row + 0.9, label="max(−z, 1e-6)")
    front = g.math("Map In Front", "LESS_THAN", pz, 0.0, col=col + 6, row=row + 1.4,
                   label="z < 0 (mask)")
    persp = g.combine("Map Plane", g.math("Map Plane X", "DIVIDE", px, depth, col=col + 7,
                                          row=row + 0.3, label="x/(−z)"),
                      g.math("Map Plane Y", "DIVIDE", py, depth, col=col + 7, row=row + 0.8,
                             label="y/(−z)"),
                      front, col + 8, row + 0.6, label="(x, y)/(−z), mask")
    sw = g.menu_switch("Map Projection Switch", "VECTOR", ("Equirectangular", "Perspective"),
                       col + 9, row, label="Map Projection")
    g.set(sw.inputs["Menu"], gi["Map Projection"])
    g.set(sw.inputs["Equirectangular"], equi.outputs["UV"])
    g.set(sw.inputs["Perspective"], persp)
    a, b, mask = g.separate("Map Coordinates", sw.outputs[0], col + 10, row)
    su, sv, _ = g.separate("Map Scale XYZ", gi["Map Scale"], col + 10, row + 0.6)
    ou, ov, _ = g.separate("Map Offset XYZ", gi["Map Offset"], col + 10, row + 1.2)
    uv = g.combine("Map UV", g.math("Window U", "MULTIPLY_ADD", a, su, ou, col=col + 11,
                                    row=row, label="a·s_u + o_u"),
                   g.math("Window V", "MULTIPLY_ADD", b, sv, ov, col=col + 11, row=row + 0.5,
                          label="b·s_v + o_v"),
                   mask, col + 12, row + 0.3, label="(u, v, mask)")
    g.end_frame()
    return uv


def spectral_step(g, n_basis, cross, row_tree, pos, sample, caption):
    """Build the per-pixel spectral step shared by the lens and the direct method's group.

    Per basis j: ``c_j ⊙ R_j(D)``, plus ``(w·c_j) Q_j(D)`` where ``cross[j]`` (the LUT's rows
    ``j`` and ``n_basis + j``, read at the ``LUT Position`` node ``pos``); then the effects
    switch (Geometry Σ c_j, Doppler D⁵ Σ terms, All Σ terms) and ``2^Exposure``.
    ``sample(j, group_input, row)`` returns basis j's colour socket; ``caption(j)`` labels its
    frame.  Returns the exposed image socket.
    """
    def lut_row(gim, j, row, col, r):
        n = g.group(f"LUT Row {row}", row_tree, col, r,
                    label=f"{'R' if row < n_basis else 'Q'}_{j} (LUT row {row})")
        g.set(n.inputs["LUT"], gim["LUT"])
        n.inputs["Row"].default_value = row
        g.set(n.inputs["U"], pos.outputs["U"])
        return n.outputs["Value"]

    sum_geom = sum_lut = None
    for j in range(n_basis):
        r0 = 2.6 + 1.8 * j
        g.frame(f"Frame Basis {j}", caption(j) + (" + (w·c_j) Q_j(D)" if cross[j] else ""),
                4, r0)
        gim = g.group_input(f"Group Input Basis {j}", 4, r0)
        c = sample(j, gim, r0)
        ratio = lut_row(gim, j, j, 5, r0 + 0.8)
        term = g.vmath(f"Shifted {j}", "MULTIPLY", c, ratio, col=6, row=r0 + 0.4,
                       label="c_j ⊙ R_j")
        if cross[j]:
            q = lut_row(gim, j, n_basis + j, 6, r0 + 1.2)
            y = g.vmath(f"Luminance {j}", "DOT_PRODUCT", c, gim["LUT Luminance"], col=6,
                        row=r0 + 0.9, label="w·c_j", out=1)
            term = g.vmath(f"Term {j}", "ADD", term,
                           g.vmath(f"Cross {j}", "SCALE", q, scale=y, col=7, row=r0 + 1.1,
                                   label="(w·c_j) Q_j"),
                           col=8, row=r0 + 0.6, label="term j")
        g.end_frame()
        if j == 0:
            sum_geom, sum_lut = c, term
        else:
            sum_geom = g.vmath(f"Sum Geometry {j}", "ADD", sum_geom, c, col=9, row=r0,
                               label="Σ c_j")
            sum_lut = g.vmath(f"Sum LUT {j}", "ADD", sum_lut, term, col=9, row=r0 + 0.6,
                              label="Σ term j")

    rout = 2.6
    g.frame("Frame Effects", "Effects and exposure", 10, rout)
    d5 = g.math("D To The Fifth", "EXPONENT",
                g.math("Five Log D", "MULTIPLY", pos.outputs["Log D"], 5.0, col=10,
                       row=rout + 1.2, label="5 ln D"),
                col=11, row=rout + 1.2, label="D⁵ (undoes the searchlight)")
    doppler_only = g.vmath("Doppler Only", "SCALE", sum_lut, scale=d5, col=12,
                           row=rout + 1.2, label="D⁵ Σ term j")
    sw = g.menu_switch("Effects Switch", "VECTOR", ("Geometry", "Doppler", "All"), 13, rout,
                       label="Effects")
    gie = g.group_input("Group Input Effects", 12, rout - 0.6)
    g.set(sw.inputs["Menu"], gie["Effects"])
    g.set(sw.inputs["Geometry"], sum_geom)
    g.set(sw.inputs["Doppler"], doppler_only)
    g.set(sw.inputs["All"], sum_lut)
    gain = g.math("Exposure Gain", "POWER", 2.0, gie["Exposure"], col=13, row=rout + 1.2,
                  label="2^Exposure")
    img = g.vmath("Apply Exposure", "SCALE", sw.outputs[0], scale=gain, col=14, row=rout,
                  label="× 2^Exposure")
    g.end_frame()
    return img



def build_lens_group(n_basis, name=LENS_GROUP_NAME, basis_names=None, cross_terms=True):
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
    Panel *Map*: ``Map Beta`` (the maps' frame velocity β_c), ``Map Rotation`` (Euler XYZ,
        the map frame's world rotation), ``Map Projection`` (menu: Equirectangular /
        Perspective), ``Map Scale``, ``Map Offset`` (the window); defaults: a world-aligned
        rest-frame equirectangular map (:func:`map_inputs`).
    Panel *Doppler LUT*: ``LUT`` (the image of :meth:`DopplerLUT.to_image_rows`, see
        :func:`new_lut_image`), ``LUT log D min``, ``LUT log D max`` (``lut.log_d[0]``,
        ``lut.log_d[-1]``), ``LUT Luminance`` (``lut.luminance``).

    Use :func:`lens_inputs` / :func:`set_lens_inputs` to fill the values in.
    """
    n_basis = int(n_basis)
    if n_basis < 1:
        raise ValueError(f"the lens needs at least one basis, got {n_basis}")
    map_names = basis_socket_names(n_basis, basis_names)
    if set(_LENS_INPUTS) & set(map_names):
        raise ValueError(f"basis names clash with the lens's own inputs: {map_names}")
    if isinstance(cross_terms, bool):
        cross = [cross_terms] * n_basis
    else:
        cross = [bool(c) for c in cross_terms]
        if len(cross) != n_basis:
            raise ValueError(f"cross_terms needs one flag per basis ({n_basis}), got {cross}")

    ray_tree = build_camera_ray_group()
    aberration_tree = build_aberration_group()
    uv_tree = build_equirect_uv_group()
    pos_tree = build_lut_position_group()
    row_tree = build_lut_row_group()

    spec = _lens_spec(map_names)
    tree = _reset_tree(name)
    _apply_interface(tree, spec)
    g = _Graph(tree)

    # -- rays -------------------------------------------------------------------------------
    g.frame("Frame Rays", "Pixel → observer ray → rest-frame ray; Doppler factor D", 0, 0)
    gi = g.group_input("Group Input Camera", 0, 0)
    ray = g.group("Camera Ray", ray_tree, 1, 0)
    for key in ("Canvas", "Projection", "Rotation", "Scale X", "Scale Y", "Offset X",
                "Offset Y"):
        g.set(ray.inputs[key], gi[key])
    ab = g.group("Aberration", aberration_tree, 2, 0)
    g.set(ab.inputs["Direction"], ray.outputs["Direction"])
    g.set(ab.inputs["Beta"], gi["Beta"])
    dop = ab.outputs["Doppler Factor"]
    g.end_frame()
    uv = _map_lookup(g, ab.outputs["Direction"], aberration_tree, uv_tree, 3, -1.6)

    g.frame("Frame LUT Position", "Where D falls on the LUT's ln D grid", 0, 1.2)
    gil = g.group_input("Group Input LUT", 0, 1.2)
    pos = g.group("LUT Position", pos_tree, 2, 1.2)
    g.set(pos.inputs["LUT"], gil["LUT"])
    g.set(pos.inputs["Doppler Factor"], dop)
    g.set(pos.inputs["Log D Min"], gil["LUT log D min"])
    g.set(pos.inputs["Log D Max"], gil["LUT log D max"])
    g.end_frame()

    # -- per basis, effects and exposure ----------------------------------------------------
    def sample(j, gim, r0):
        mname = map_names[j]
        return g.map_uv(f"Sample {j}", gim[mname], uv, gim["Interpolation"], "Repeat",
                        "Extend", 5, r0, label=f"{mname} (Repeat × Extend)")

    img = spectral_step(g, n_basis, cross, row_tree, pos, sample,
                        lambda j: f"{map_names[j]}: c_j(d_rest) ⊙ R_j(D)")

    go = g.group_output("Group Output", 15, 2.6)
    g.set(go["Image"], img)
    g.set(go["Doppler Factor"], dop)
    return _finish(tree, spec, f"Starbow relativistic lens, {n_basis} basis map(s): "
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
                observer_map=None):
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

    Returns
    -------
    dict
        Input name → value, ready for :func:`set_lens_inputs`.  Perspective cameras get the
        image-plane inputs; equirectangular cameras leave them as they are.

    Raises
    ------
    ValueError
        Bad ``beta`` (:func:`optics.validate_beta`), unknown ``effects`` or
        ``interpolation``, a missing LUT, a non-increasing LUT grid, a non-finite exposure.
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
    return values


def map_inputs(observer_map=None):
    """The *Map* panel's values for an :class:`~starbow.addon.core.capture_plan.ObserverMap`.

    ``None`` gives the defaults: a full capture's world-aligned rest-frame equirectangular map
    (Map Beta 0, no rotation, identity window).
    """
    if observer_map is None:
        return {"Map Beta": (0.0, 0.0, 0.0), "Map Rotation": (0.0, 0.0, 0.0),
                "Map Projection": "Equirectangular", "Map Scale": (1.0, 1.0, 1.0),
                "Map Offset": (0.0, 0.0, 0.0)}
    v = observer_map.lens_values()
    b = optics.validate_beta(v["Map Beta"], name="map beta")
    return {"Map Beta": tuple(float(x) for x in b),
            "Map Rotation": rotation_to_euler_xyz(v["Map Rotation"]),
            "Map Projection": MAP_PROJECTIONS[observer_map.projection],
            "Map Scale": tuple(float(x) for x in v["Map Scale"]),
            "Map Offset": tuple(float(x) for x in v["Map Offset"])}


def set_lens_inputs(node, values):
    """Set ``values`` (from :func:`lens_inputs`) on a lens group node's input sockets."""
    for key, value in values.items():
        try:
            socket = node.inputs[key]
        except KeyError:
            raise KeyError(f"the lens group has no input {key!r}") from None
        socket.default_value = value


def new_float_image(name, array, *, pack=False):
    """A float ``bpy.types.Image`` (Non-Color) holding ``array`` (``(H, W, C)``, top row first).

    ``C`` is 1, 3 or 4; alpha defaults to 1.  Blender stores pixels bottom-up: the rows are
    flipped here.  ``pack=True`` packs it into the .blend (as a lossless float OpenEXR).
    """
    a = np.asarray(array, dtype=np.float32)
    if a.ndim == 2:
        a = a[..., None]
    if a.ndim != 3 or a.shape[-1] not in (1, 3, 4):
        raise ValueError(f"image array must be (H, W, 1|3|4), got shape {a.shape}")
    h, w, c = a.shape
    rgba = np.ones((h, w, 4), dtype=np.float32)
    if c == 1:
        rgba[..., :3] = a
    else:
        rgba[..., :c] = a
    img = bpy.data.images.new(name, w, h, alpha=True, float_buffer=True)
    img.colorspace_settings.name = "Non-Color"
    img.pixels.foreach_set(np.ascontiguousarray(rgba[::-1]).ravel())
    if pack:
        img.pack()
    return img


def new_canvas_image(width, height, name="Starbow Canvas"):
    """A blank generated image of the output size (it stores no pixels in the .blend)."""
    img = bpy.data.images.new(name, int(width), int(height), alpha=False, float_buffer=False)
    img.colorspace_settings.name = "Non-Color"
    return img


def new_lut_image(lut, name="Starbow LUT", *, pack=True):
    """The LUT as a float image for the lens's ``LUT`` input (:meth:`DopplerLUT.to_image_rows`).

    ``to_image_rows`` is already in Blender's bottom-up row order: row ``r`` of it is image
    row ``r`` from the bottom, the row :func:`build_lut_row_group` samples for ``Row = r``.
    """
    rows = np.asarray(lut.to_image_rows(), dtype=np.float32)
    if rows.ndim != 3 or rows.shape[-1] != 4 or rows.shape[1] < 2:
        raise ValueError(f"LUT image rows must be (rows, size >= 2, 4), got {rows.shape}")
    return new_float_image(name, rows[::-1], pack=pack)
