# SPDX-License-Identifier: GPL-3.0-or-later
"""The building blocks the Starbow Lens and the Starbow Doppler groups are made of.

Five blocks, each a function that builds its nodes into a tree being built (``g``, a
:class:`.toolkit.Graph`) and returns its output sockets, and each also a reusable compositor
node group of its own, (re)built in place by its ``build_*_group`` and saved as an asset of
``node_groups/starbow_nodes.blend`` (:mod:`.build_library`):

* :func:`camera_ray` ("Starbow Camera Ray", :func:`build_camera_ray_group`): canvas pixel →
  unit viewing direction in world axes, the node twin of :meth:`CameraModel.plane_params` and
  the equirectangular camera of :class:`CameraModel`;
* :func:`aberration` ("Starbow Aberration", :func:`build_aberration_group`): observer-frame
  direction → rest-frame direction and the Doppler factor D (:func:`optics.aberrate`,
  :func:`optics.doppler_factor`);
* :func:`equirect_uv` ("Starbow Equirect UV", :func:`build_equirect_uv_group`): world
  direction → equirectangular Map UV coordinates (:func:`sphere.direction_to_equirect_uv`);
* :func:`lut_position` and :func:`lut_row` ("Starbow LUT Position",
  :func:`build_lut_position_group`, and "Starbow LUT Row", :func:`build_lut_row_group`): the
  lookup of :meth:`DopplerLUT.lookup` in the LUT image (:meth:`DopplerLUT.to_image_rows`),
  linear in ln D.

The two top-level groups (:mod:`.lens`, :mod:`.doppler`) build the blocks straight into their
own trees (:meth:`.toolkit.Graph.scope`), not as group nodes: since Blender 5.1 the compositor
evaluates a group node as an operation of its own, so every group node's outputs become whole
images in memory and the per-pixel arithmetic on either side of it cannot be fused; inlined,
a block costs only its arithmetic (docs/accuracy-and-speed.md, "Composite cost").  What else
they build with them is :mod:`.terms` (the per-pixel spectral step, the spectral RGB model's
term, the varying-temperature term); the interface specs of their common inputs are
:mod:`.panels`.  The compositor facts the builders rely on are listed in :mod:`.lens`.

Rotations (the camera's, the map frame's) are turned into their matrix once per frame, from
the Euler angles of the input (three ``Vector Rotate`` nodes on the axis vectors: single
values, not images), and applied per pixel as dot products; a ``Vector Rotate`` on an image
would rebuild the matrix from the angles at every pixel.
"""

from __future__ import annotations

import math

from .toolkit import Graph, apply_interface, finish, reset_tree, sock

__all__ = [
    "CAMERA_RAY_GROUP_NAME",
    "ABERRATION_GROUP_NAME",
    "EQUIRECT_UV_GROUP_NAME",
    "LUT_POSITION_GROUP_NAME",
    "LUT_ROW_GROUP_NAME",
    "camera_ray",
    "aberration",
    "equirect_uv",
    "euler_rows",
    "rotate_by_rows",
    "lut_position",
    "lut_uv",
    "lut_row",
    "PackedRows",
    "build_camera_ray_group",
    "build_aberration_group",
    "build_equirect_uv_group",
    "build_lut_position_group",
    "build_lut_row_group",
]

CAMERA_RAY_GROUP_NAME = "Starbow Camera Ray"
ABERRATION_GROUP_NAME = "Starbow Aberration"
EQUIRECT_UV_GROUP_NAME = "Starbow Equirect UV"
LUT_POSITION_GROUP_NAME = "Starbow LUT Position"
LUT_ROW_GROUP_NAME = "Starbow LUT Row"

_TAU = 2.0 * math.pi
_AXES = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


# ---------------------------------------------------------------------------------------------
# Rotations: the matrix once, dot products per pixel
# ---------------------------------------------------------------------------------------------
def _rotate_axis(g, name, axis, rotation, invert, col, row, label=None):
    n = g.node("ShaderNodeVectorRotate", name, col, row, label=label,
               rotation_type="EULER_XYZ", invert=invert)
    n.inputs["Vector"].default_value = axis
    g.set(n.inputs["Rotation"], rotation)
    return n.outputs[0]


def euler_columns(g, rotation, name="Rotation", invert=False, col=0, row=0):
    """The columns ``R e_k`` (or ``R⁻¹ e_k`` with ``invert``) of the Euler XYZ rotation
    ``rotation`` (a single value: group input or constant), as three vector sockets."""
    return [_rotate_axis(g, f"{name} Column {k}", axis, rotation, invert, col, row + 0.4 * k,
                         label=f"{'R⁻¹' if invert else 'R'} e_{'xyz'[k]}")
            for k, axis in enumerate(_AXES)]


def euler_rows(g, rotation, name="Rotation", invert=False, col=0, row=0):
    """The rows of ``R`` (or of ``R⁻¹`` with ``invert``), the Euler XYZ rotation that
    ``Vector Rotate`` applies (``Rz Ry Rx``): row k of ``R`` is ``Rᵀ e_k = R⁻¹ e_k``."""
    return [_rotate_axis(g, f"{name} Row {k}", axis, rotation, not invert, col, row + 0.4 * k,
                         label=f"row {'xyz'[k]} of {'R⁻¹' if invert else 'R'}")
            for k, axis in enumerate(_AXES)]


def rotate_by_rows(g, v, rows, name="Rotated", col=0, row=0):
    """``M v`` for the rows of ``M`` (:func:`euler_rows`): three dot products and a Combine
    XYZ per pixel."""
    comps = [g.vmath(f"{name} {'XYZ'[k]}", "DOT_PRODUCT", rows[k], v, col=col,
                     row=row + 0.4 * k, out=1) for k in range(3)]
    return g.combine(name, *comps, col + 1, row + 0.4, label="M v")


# ---------------------------------------------------------------------------------------------
# The blocks
# ---------------------------------------------------------------------------------------------
def camera_ray(g, inp):
    """Canvas pixel → unit viewing direction in world axes; returns the direction socket.

    ``inp`` maps ``Canvas`` (its size is the output's), ``Projection`` (menu: Perspective /
    Equirectangular), ``Rotation`` (the camera's world rotation, Euler XYZ in radians) and the
    perspective image plane ``Scale X``, ``Scale Y``, ``Offset X``, ``Offset Y`` of
    :meth:`CameraModel.plane_params` to sockets or values: ``x_cam = (px + ½) Scale X + Offset
    X``, same for y, ``z_cam = −1``, pixel indices from the bottom-left.  Perspective: with the
    camera's axes ``c_x, c_y, c_z`` in world coordinates (the rotation's columns) the world ray
    ``R (x, y, −1) = px (s_x c_x) + py (s_y c_y) + k``, ``k = (½ s_x + o_x) c_x + (½ s_y +
    o_y) c_y − c_z``, is affine in the pixel indices: every factor but ``px``, ``py`` is one
    value per frame, then normalised.  Equirectangular: the camera's −Z at the image centre,
    +Y at the top (:class:`CameraModel`), rotated by the rotation's rows.
    """
    ic = g.node("CompositorNodeImageCoordinates", "Image Coordinates", 0, 1)
    g.set(ic.inputs[0], inp["Canvas"])
    rot = inp["Rotation"]

    g.frame("Frame Perspective", "Perspective: R (x, y, −1), x = (px+½)·Scale X + Offset X",
            1, 0)
    cx, cy, cz = euler_columns(g, rot, "Camera", col=1, row=-1.2)
    px, py, _ = g.separate("Pixel XYZ", ic.outputs["Pixel"], 1, 0,
                           label="Pixel (bottom-left indices)")
    step_x = g.vmath("Step X", "SCALE", cx, scale=inp["Scale X"], col=2, row=-1.2,
                     label="s_x c_x (per pixel in x)")
    step_y = g.vmath("Step Y", "SCALE", cy, scale=inp["Scale Y"], col=2, row=-0.8,
                     label="s_y c_y (per pixel in y)")
    kx = g.math("Centre X", "MULTIPLY_ADD", inp["Scale X"], 0.5, inp["Offset X"], col=2,
                row=-0.4, label="½ s_x + o_x")
    ky = g.math("Centre Y", "MULTIPLY_ADD", inp["Scale Y"], 0.5, inp["Offset Y"], col=2,
                row=0.0, label="½ s_y + o_y")
    k = g.vmath("Plane Origin", "SUBTRACT",
                g.vmath("Plane Origin XY", "ADD",
                        g.vmath("Origin X", "SCALE", cx, scale=kx, col=3, row=-0.4),
                        g.vmath("Origin Y", "SCALE", cy, scale=ky, col=3, row=0.0),
                        col=4, row=-0.2),
                cz, col=5, row=-0.2, label="k = (½s_x+o_x) c_x + (½s_y+o_y) c_y − c_z")
    ray = g.vmath("Plane Point", "ADD",
                  g.vmath("Plane Point XY", "ADD",
                          g.vmath("Pixel Step X", "SCALE", step_x, scale=px, col=3, row=0.4),
                          g.vmath("Pixel Step Y", "SCALE", step_y, scale=py, col=3, row=0.8),
                          col=4, row=0.6),
                  k, col=5, row=0.6, label="px s_x c_x + py s_y c_y + k")
    persp = g.vmath("Normalize Perspective", "NORMALIZE", ray, col=6, row=0.6)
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
    rows = euler_rows(g, rot, "Camera", col=6, row=3.0)
    equi_world = rotate_by_rows(g, equi, rows, "Equirect World", 7, 2)
    g.end_frame()

    sw = g.menu_switch("Projection Switch", "VECTOR", ("Perspective", "Equirectangular"), 9, 1,
                       label="Projection")
    g.set(sw.inputs["Menu"], inp["Projection"])
    g.set(sw.inputs["Perspective"], persp)
    g.set(sw.inputs["Equirectangular"], equi_world)
    return sw.outputs[0]


def aberration(g, direction, beta, with_direction=True):
    r"""Observer-frame direction → rest-frame direction and D; returns ``(d_rest, D)``
    (``d_rest`` None without ``with_direction``).

    With :math:`\hat u = \beta/|\beta|`, :math:`\mu = d\cdot\hat u`,
    :math:`d_\perp = d - \mu\hat u`:
    :math:`d_{rest} \propto d_\perp/\gamma + (\mu - \beta)\hat u` (normalised; its length
    is :math:`1 - \beta\mu`) and :math:`D = \gamma(1 - \beta\mu)` (:func:`optics.aberrate`,
    :func:`optics.doppler_factor`).  ``β = 0`` gives :math:`\hat u = 0`, so
    :math:`d_{rest} = d` and :math:`D = 1` with no division by zero.  Everything of β alone
    (|β|, û, 1/γ) is one value per frame.
    """
    g.frame("Frame Speed", "speed |β|, direction û (0 at rest), 1/γ", 0, 0)
    b = g.vmath("Speed", "LENGTH", beta, col=0, row=0, label="|β|", out=1)
    inv_b = g.math("Inverse Speed", "DIVIDE", 1.0,
                   g.math("Speed Floor", "MAXIMUM", b, 1e-30, col=1, row=0), col=2, row=0,
                   label="1 / max(|β|, 1e-30)")
    u_hat = g.vmath("Motion Direction", "SCALE", beta, scale=inv_b, col=3, row=0,
                    label="û")
    inv_gamma = g.math("Inverse Gamma", "SQRT",
                       g.math("One Minus Beta Squared", "MULTIPLY",
                              g.math("One Minus Beta", "SUBTRACT", 1.0, b, col=1, row=0.8),
                              g.math("One Plus Beta", "ADD", 1.0, b, col=1, row=1.6),
                              col=2, row=1.0, label="(1 − β)(1 + β)"),
                       col=3, row=1.0, label="1/γ")
    g.end_frame()

    mu = g.vmath("Mu", "DOT_PRODUCT", direction, u_hat, col=4, row=0, label="μ = d·û", out=1)
    d_rest = None
    if with_direction:
        g.frame("Frame Aberrate", "d_rest ∝ d⊥/γ + (μ − β) û", 4, 0)
        d_par = g.vmath("Parallel Part", "SCALE", u_hat, scale=mu, col=5, row=0, label="μ û")
        d_perp = g.vmath("Perpendicular Part", "SUBTRACT", direction, d_par, col=6, row=0,
                         label="d⊥ = d − μ û")
        a = g.vmath("Perp Over Gamma", "SCALE", d_perp, scale=inv_gamma, col=7, row=0,
                    label="d⊥/γ")
        c = g.vmath("Parallel Rest", "SCALE", u_hat,
                    scale=g.math("Mu Minus Beta", "SUBTRACT", mu, b, col=6, row=1,
                                 label="μ − β"),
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
    return d_rest, dop


def equirect_uv(g, direction):
    """World direction → Map UV coordinates of an equirectangular map; returns the UV socket.

    ``u = ½ − atan2(y, x)/2π``, ``v = ½ + atan2(z, √(x² + y²))/π`` (Blender's world-texture
    mapping, :func:`sphere.direction_to_equirect_uv`; ``atan2`` instead of ``asin`` stays exact
    at the poles and never sees an argument past ±1), ``UV.z = 1`` (Map UV's mask).
    """
    x, y, z = g.separate("Direction XYZ", direction, 1, 1)
    lon = g.math("Longitude", "ARCTAN2", y, x, col=2, row=0, label="atan2(y, x)")
    u = g.math("U", "MULTIPLY_ADD", lon, -1.0 / _TAU, 0.5, col=3, row=0,
               label="u = ½ − atan2(y, x)/2π")
    rho = g.vmath("Horizontal Length", "LENGTH", g.combine("Horizontal", x, y, 0.0, 2, 1),
                  col=3, row=1, label="√(x² + y²)", out=1)
    lat = g.math("Latitude", "ARCTAN2", z, rho, col=4, row=1, label="atan2(z, √(x² + y²))")
    v = g.math("V", "MULTIPLY_ADD", lat, 1.0 / math.pi, 0.5, col=5, row=1,
               label="v = ½ + latitude/π")
    return g.combine("UV", u, v, 1.0, 6, 0.5, label="(u, v, 1)")


def lut_position(g, lut, doppler, log_d_min, log_d_max):
    """The texture coordinate of D on the LUT's ln D grid; returns ``(U, Log D, ln D)``.

    The LUT image (:meth:`DopplerLUT.to_image_rows`) has ``size`` texels per row, texel ``i``
    holding the table at ``ln D = Log D Min + i (Log D Max − Log D Min)/(size − 1)``, centred
    at ``u = (i + ½)/size``; ``size`` is read from the image itself (Image Info), so it cannot
    disagree with the data.  With ``f = (ln D − min)/(max − min)·(size − 1)`` clamped to
    ``[0, size − 1]`` (D outside the table takes the end values, as :meth:`DopplerLUT.lookup`):
    ``U`` = ``(f + ½)/size`` (a bilinear lookup there interpolates linearly in ln D),
    ``Log D`` = ln D clamped to the table's range (for the D⁵ of the Doppler-only effect) and
    ln D itself (the spectral RGB model's D axis).

    For a grid symmetric about ln D = 0 (odd sizes, :func:`lut.build_lut`) D = 1 gives
    ``t = ½`` and ``f = (size − 1)/2`` exactly in float32, and ``U·size − ½`` is that texel
    index again, so β = 0 reads the D = 1 node exactly: the identity.
    """
    info = g.node("CompositorNodeImageInfo", "LUT Info", 0, 2, label="LUT size")
    g.set(info.inputs[0], lut)
    size, _, _ = g.separate("LUT Resolution", info.outputs["Resolution"], 1, 2,
                            label="size = LUT width")
    last = g.math("Last Texel", "SUBTRACT", size, 1.0, col=2, row=2, label="size − 1")
    ln_d = g.math("Log D", "LOGARITHM", doppler, math.e, col=0, row=0, label="ln D")
    t = g.math("Grid Position", "DIVIDE",
               g.math("Log D Offset", "SUBTRACT", ln_d, log_d_min, col=1, row=0,
                      label="ln D − min"),
               g.math("Log D Span", "SUBTRACT", log_d_max, log_d_min, col=1, row=1,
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
                   g.math("Log D At Least Min", "MAXIMUM", ln_d, log_d_min, col=1, row=3),
                   log_d_max, col=2, row=3, label="ln D in [min, max]")
    return u, ln_dc, ln_d


def lut_uv(g, u, name="Row UV", col=0, row=0):
    """The Map UV coordinates ``(U, ½, 1)`` every row of a LUT is read at (:func:`lut_row`)."""
    return g.combine(name, u, 0.5, 1.0, col, row, label="(u, ½, 1)")


def lut_row(g, lut, index, uv, name="Row", col=0, row=0, label=None):
    """One LUT row, linearly interpolated at ``uv`` (:func:`lut_uv`); returns the colour.

    Row ``index`` (0 = the image's bottom row, :meth:`DopplerLUT.to_image_rows`; a socket or
    an int) is cut out of the LUT image with Crop (a 1-pixel-high image) and sampled with Map
    UV (Bilinear, Extend) at ``(U, ½)``.  Cropping first keeps the neighbouring rows, whose
    values may differ by many orders of magnitude, out of the bilinear weights, whatever
    rounding ``v`` suffers.  The rows of one LUT share one ``uv`` (one coordinate image).
    """
    info = g.node("CompositorNodeImageInfo", f"{name} Info", col, row + 0.5, label="LUT size")
    g.set(info.inputs[0], lut)
    width, _, _ = g.separate(f"{name} Resolution", info.outputs["Resolution"], col + 0.5,
                             row + 0.5, label="LUT width")
    crop = g.node("CompositorNodeCrop", f"{name} Crop", col + 1, row, label="cut out the row")
    g.set(crop.inputs["Image"], lut)
    g.set(crop.inputs["X"], 0)
    g.set(crop.inputs["Y"], index)
    g.set(crop.inputs["Width"], width)
    g.set(crop.inputs["Height"], 1)
    g.set(crop.inputs["Alpha Crop"], False)
    return g.map_uv(f"{name} Sample", crop.outputs["Image"], uv, "Bilinear", "Extend",
                    "Extend", col + 2, row, label=label or "row sample (Bilinear, Extend)")


class PackedRows:
    """The rows of a packed table image (:func:`.images.pack_rows`) at one position.

    Each image row the rows asked for touch is cut out and sampled once (:func:`lut_row`, at
    ``uv``: :func:`lut_uv`); a table row is then that sample (three channels from channel 0
    of one image row), one channel of it, or its channels gathered (Separate Color, Combine
    XYZ).  A value read is bit for bit the unpacked table's.

    Parameters
    ----------
    g : Graph
    image : bpy.types.NodeSocket
        The packed table image.
    uv : bpy.types.NodeSocket
        ``(U, ½, 1)``.
    layout : sequence of (int, int)
        The image's packing (:func:`.images.lut_layout`, :data:`.images.PLANCK_LAYOUT`).
    name : str
        Prefix of the nodes' names.
    col, row : float
        Where the reads go.
    """

    def __init__(self, g, image, uv, layout, name, col=0.0, row=0.0):
        self.g, self.image, self.uv, self.name = g, image, uv, name
        self.col, self.row = col, row
        self.offsets = {}
        k = 0
        for r, ch in layout:
            self.offsets[int(r)] = (k, int(ch))
            k += int(ch)
        self._samples = {}
        self._channels = {}

    def sample(self, p):
        """The colour of packed image row ``p`` at the position (read once)."""
        if p not in self._samples:
            self._samples[p] = lut_row(self.g, self.image, p, self.uv, f"{self.name} {p}",
                                       self.col, self.row + 1.2 * len(self._samples),
                                       label=f"{self.name}: image row {p} (Bilinear, Extend)")
        return self._samples[p]

    def _channel(self, p, c):
        if p not in self._channels:
            self._channels[p] = self.g.node(
                "CompositorNodeSeparateColor", f"{self.name} {p} RGBA", self.col + 3,
                self.row + 1.2 * list(self._samples).index(p) if p in self._samples
                else self.row, label=f"image row {p}: R, G, B, A")
            self.g.set(self._channels[p].inputs[0], self.sample(p))
        return self._channels[p].outputs[c]

    def value(self, r, label=None):
        """Table row ``r`` (its channels of the layout): a colour/vector socket for three
        channels, a float socket for one."""
        k, ch = self.offsets[r]
        if ch == 3 and k % 4 == 0:
            return self.sample(k // 4)
        comps = [self._channel((k + i) // 4, (k + i) % 4) for i in range(ch)]
        if ch == 1:
            return comps[0]
        return self.g.combine(f"{self.name} Row {r}", *comps, self.col + 4,
                              self.row + 0.4 * r, label=label or f"table row {r}")


# ---------------------------------------------------------------------------------------------
# The blocks as node groups (the asset library's)
# ---------------------------------------------------------------------------------------------
def _group(name, spec):
    tree = reset_tree(name)
    apply_interface(tree, spec)
    return tree, Graph(tree)


def build_camera_ray_group(name=CAMERA_RAY_GROUP_NAME):
    """Build "Starbow Camera Ray" (:func:`camera_ray` as a group): inputs ``Canvas``,
    ``Projection``, ``Rotation``, ``Scale X``, ``Scale Y``, ``Offset X``, ``Offset Y``; output
    ``Direction``."""
    spec = [
        sock("OUTPUT", "Direction", "NodeSocketVector"),
        sock("INPUT", "Canvas", "NodeSocketColor", default=(0.0, 0.0, 0.0, 1.0)),
        sock("INPUT", "Projection", "NodeSocketMenu", default="Perspective"),
        sock("INPUT", "Rotation", "NodeSocketVector", subtype="EULER", default=(0.0, 0.0, 0.0)),
        sock("INPUT", "Scale X", "NodeSocketFloat", default=1.0),
        sock("INPUT", "Scale Y", "NodeSocketFloat", default=1.0),
        sock("INPUT", "Offset X", "NodeSocketFloat", default=0.0),
        sock("INPUT", "Offset Y", "NodeSocketFloat", default=0.0),
    ]
    tree, g = _group(name, spec)
    gi = g.group_input("Group Input", -1, 1)
    g.set(g.group_output("Group Output", 10, 1)["Direction"], camera_ray(g, gi))
    return finish(tree, spec, "Canvas pixel → unit viewing direction in world axes (Starbow)")


def build_aberration_group(name=ABERRATION_GROUP_NAME):
    """Build "Starbow Aberration" (:func:`aberration` as a group): inputs ``Direction``,
    ``Beta``; outputs ``Direction`` (rest frame) and ``Doppler Factor``."""
    spec = [
        sock("OUTPUT", "Direction", "NodeSocketVector"),
        sock("OUTPUT", "Doppler Factor", "NodeSocketFloat"),
        sock("INPUT", "Direction", "NodeSocketVector", default=(0.0, 0.0, -1.0)),
        sock("INPUT", "Beta", "NodeSocketVector", subtype="XYZ", default=(0.0, 0.0, 0.0)),
    ]
    tree, g = _group(name, spec)
    gi = g.group_input("Group Input", -1, 1)
    d_rest, dop = aberration(g, gi["Direction"], gi["Beta"])
    go = g.group_output("Group Output", 10, 1)
    g.set(go["Direction"], d_rest)
    g.set(go["Doppler Factor"], dop)
    return finish(tree, spec, "Relativistic aberration obs → rest and Doppler factor (Starbow)")


def build_equirect_uv_group(name=EQUIRECT_UV_GROUP_NAME):
    """Build "Starbow Equirect UV" (:func:`equirect_uv` as a group): input ``Direction``,
    output ``UV``."""
    spec = [
        sock("OUTPUT", "UV", "NodeSocketVector"),
        sock("INPUT", "Direction", "NodeSocketVector", default=(1.0, 0.0, 0.0)),
    ]
    tree, g = _group(name, spec)
    gi = g.group_input("Group Input", 0, 1)
    g.set(g.group_output("Group Output", 7, 0.5)["UV"], equirect_uv(g, gi["Direction"]))
    return finish(tree, spec, "World direction → equirectangular UV, z = 1 (Starbow)")


def build_lut_position_group(name=LUT_POSITION_GROUP_NAME):
    """Build "Starbow LUT Position" (:func:`lut_position` as a group): inputs ``LUT``,
    ``Doppler Factor``, ``Log D Min``, ``Log D Max``; outputs ``U`` and ``Log D``."""
    spec = [
        sock("OUTPUT", "U", "NodeSocketFloat"),
        sock("OUTPUT", "Log D", "NodeSocketFloat"),
        sock("INPUT", "LUT", "NodeSocketColor", default=(1.0, 1.0, 1.0, 1.0)),
        sock("INPUT", "Doppler Factor", "NodeSocketFloat", default=1.0, min_value=0.0),
        sock("INPUT", "Log D Min", "NodeSocketFloat", default=-4.0),
        sock("INPUT", "Log D Max", "NodeSocketFloat", default=4.0),
    ]
    tree, g = _group(name, spec)
    gi = g.group_input("Group Input", -1, 1)
    u, ln_dc, _ = lut_position(g, gi["LUT"], gi["Doppler Factor"], gi["Log D Min"],
                               gi["Log D Max"])
    go = g.group_output("Group Output", 8, 1)
    g.set(go["U"], u)
    g.set(go["Log D"], ln_dc)
    return finish(tree, spec, "Doppler factor → texture u on the LUT's ln D grid (Starbow)")


def build_lut_row_group(name=LUT_ROW_GROUP_NAME):
    """Build "Starbow LUT Row" (:func:`lut_row` as a group): inputs ``LUT``, ``Row``, ``U``;
    output ``Value``."""
    spec = [
        sock("OUTPUT", "Value", "NodeSocketColor"),
        sock("INPUT", "LUT", "NodeSocketColor", default=(1.0, 1.0, 1.0, 1.0)),
        sock("INPUT", "Row", "NodeSocketInt", default=0, min_value=0),
        sock("INPUT", "U", "NodeSocketFloat", default=0.5),
    ]
    tree, g = _group(name, spec)
    gi = g.group_input("Group Input", -1, 1)
    value = lut_row(g, gi["LUT"], gi["Row"], lut_uv(g, gi["U"], col=1, row=0), col=1, row=0.5)
    g.set(g.group_output("Group Output", 4, 0.5)["Value"], value)
    return finish(tree, spec, "One Doppler-LUT row, linear in ln D (Starbow)")
