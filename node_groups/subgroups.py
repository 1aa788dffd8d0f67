# SPDX-License-Identifier: GPL-3.0-or-later
"""The sub-groups the Starbow Lens and the Starbow Doppler groups are made of.

Five reusable compositor node groups, each (re)built in place by its builder and saved as an
asset of ``node_groups/starbow_nodes.blend`` (:mod:`.build_library`):

* "Starbow Camera Ray" (:func:`build_camera_ray_group`): canvas pixel → unit viewing direction
  in world axes, the node twin of :meth:`CameraModel.plane_params` and the equirectangular
  camera of :class:`CameraModel`;
* "Starbow Aberration" (:func:`build_aberration_group`): observer-frame direction → rest-frame
  direction and the Doppler factor D (:func:`optics.aberrate`, :func:`optics.doppler_factor`);
* "Starbow Equirect UV" (:func:`build_equirect_uv_group`): world direction → equirectangular
  Map UV coordinates (:func:`sphere.direction_to_equirect_uv`);
* "Starbow LUT Position" (:func:`build_lut_position_group`) and "Starbow LUT Row"
  (:func:`build_lut_row_group`): the lookup of :meth:`DopplerLUT.lookup` in the LUT image
  (:meth:`DopplerLUT.to_image_rows`), linear in ln D.

What the two top-level groups (:mod:`.lens`, :mod:`.doppler`) build into their own trees with
these is :mod:`.terms` (the per-pixel spectral step, the spectral RGB model's term, the
varying-temperature term); the interface specs of their common inputs are :mod:`.panels`.  The
compositor facts the builders rely on are listed in :mod:`.lens`.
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
        sock("OUTPUT", "Direction", "NodeSocketVector"),
        sock("INPUT", "Canvas", "NodeSocketColor", default=(0.0, 0.0, 0.0, 1.0)),
        sock("INPUT", "Projection", "NodeSocketMenu", default="Perspective"),
        sock("INPUT", "Rotation", "NodeSocketVector", subtype="EULER", default=(0.0, 0.0, 0.0)),
        sock("INPUT", "Scale X", "NodeSocketFloat", default=1.0),
        sock("INPUT", "Scale Y", "NodeSocketFloat", default=1.0),
        sock("INPUT", "Offset X", "NodeSocketFloat", default=0.0),
        sock("INPUT", "Offset Y", "NodeSocketFloat", default=0.0),
    ]
    tree = reset_tree(name)
    apply_interface(tree, spec)
    g = Graph(tree)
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
    return finish(tree, spec, "Canvas pixel → unit viewing direction in world axes (Starbow)")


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
        sock("OUTPUT", "Direction", "NodeSocketVector"),
        sock("OUTPUT", "Doppler Factor", "NodeSocketFloat"),
        sock("INPUT", "Direction", "NodeSocketVector", default=(0.0, 0.0, -1.0)),
        sock("INPUT", "Beta", "NodeSocketVector", subtype="XYZ", default=(0.0, 0.0, 0.0)),
    ]
    tree = reset_tree(name)
    apply_interface(tree, spec)
    g = Graph(tree)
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
    return finish(tree, spec, "Relativistic aberration obs → rest and Doppler factor (Starbow)")


def build_equirect_uv_group(name=EQUIRECT_UV_GROUP_NAME):
    """Build "Starbow Equirect UV": world direction → Map UV coordinates of an equirect map.

    ``u = ½ − atan2(y, x)/2π``, ``v = ½ + atan2(z, √(x² + y²))/π`` (Blender's world-texture
    mapping, :func:`sphere.direction_to_equirect_uv`; ``atan2`` instead of ``asin`` stays exact
    at the poles and never sees an argument past ±1), ``UV.z = 1`` (Map UV's mask).
    """
    spec = [
        sock("OUTPUT", "UV", "NodeSocketVector"),
        sock("INPUT", "Direction", "NodeSocketVector", default=(1.0, 0.0, 0.0)),
    ]
    tree = reset_tree(name)
    apply_interface(tree, spec)
    g = Graph(tree)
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
    return finish(tree, spec, "World direction → equirectangular UV, z = 1 (Starbow)")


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
        sock("OUTPUT", "U", "NodeSocketFloat"),
        sock("OUTPUT", "Log D", "NodeSocketFloat"),
        sock("INPUT", "LUT", "NodeSocketColor", default=(1.0, 1.0, 1.0, 1.0)),
        sock("INPUT", "Doppler Factor", "NodeSocketFloat", default=1.0, min_value=0.0),
        sock("INPUT", "Log D Min", "NodeSocketFloat", default=-4.0),
        sock("INPUT", "Log D Max", "NodeSocketFloat", default=4.0),
    ]
    tree = reset_tree(name)
    apply_interface(tree, spec)
    g = Graph(tree)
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
    return finish(tree, spec, "Doppler factor → texture u on the LUT's ln D grid (Starbow)")


def build_lut_row_group(name=LUT_ROW_GROUP_NAME):
    """Build "Starbow LUT Row": one LUT row, linearly interpolated at texture coordinate ``U``.

    Row ``Row`` (0 = the image's bottom row, :meth:`DopplerLUT.to_image_rows`) is cut out of
    the LUT image with Crop (a 1-pixel-high image) and sampled with Map UV (Bilinear, Extend)
    at ``(U, ½)``.  Cropping first keeps the neighbouring rows, whose values may differ by many
    orders of magnitude, out of the bilinear weights, whatever rounding ``v`` suffers.
    """
    spec = [
        sock("OUTPUT", "Value", "NodeSocketColor"),
        sock("INPUT", "LUT", "NodeSocketColor", default=(1.0, 1.0, 1.0, 1.0)),
        sock("INPUT", "Row", "NodeSocketInt", default=0, min_value=0),
        sock("INPUT", "U", "NodeSocketFloat", default=0.5),
    ]
    tree = reset_tree(name)
    apply_interface(tree, spec)
    g = Graph(tree)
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
    return finish(tree, spec, "One Doppler-LUT row, linear in ln D (Starbow)")
