# SPDX-License-Identifier: GPL-3.0-or-later
"""The pieces the Starbow Lens and the Starbow Doppler groups are made of.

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
  (:meth:`DopplerLUT.to_image_rows`), linear in ln D;

plus what the two top-level groups (:mod:`.lens`, :mod:`.doppler`) share in their own trees:
the per-pixel spectral step (:func:`spectral_step`, :meth:`DopplerLUT.apply` and the effects
switch), the spectral RGB model's term of the default basis (:func:`rgb_spectral_term`, kept
apart from the Planck bases' step: :func:`starbow.addon.core.rgb_model.spectral_term`) and the
interface specs of their common inputs (:func:`look_and_camera_sockets`, :func:`lut_panel`,
:func:`rgb_panel`).  The compositor facts the builders rely on are listed in :mod:`.lens`.
"""

from __future__ import annotations

import math

from ..addon.core import lut as lut_mod
from .toolkit import Graph, apply_interface, finish, panel, reset_tree, sock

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
    "look_and_camera_sockets",
    "lut_panel",
    "RGB_INPUTS",
    "rgb_panel",
    "rgb_spectral_term",
    "spectral_step",
    "varying_panel",
    "varying_temperature_term",
    "VARYING_INPUTS",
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


# ---------------------------------------------------------------------------------------------
# Shared by the lens and the Doppler group
# ---------------------------------------------------------------------------------------------
def look_and_camera_sockets(s):
    """Exposure, Effects, Beta and the Camera panel: the inputs the lens and the direct
    method's Doppler group share.

    Parameters
    ----------
    s : float
        The default image-plane scale (``Scale X``, ``Scale Y``; the offsets default to a
        1920 × 1080 canvas centred on the axis) until the real inputs are set.

    Returns
    -------
    list
        Interface spec items (:func:`.toolkit.sock`, :func:`.toolkit.panel`), in order.
    """
    return [
        sock("INPUT", "Exposure", "NodeSocketFloat", default=0.0,
             description="Exposure in stops (× 2^Exposure)"),
        sock("INPUT", "Effects", "NodeSocketMenu", default="All",
             description="Geometry: aberration only. Doppler: plus the wavelength shift. "
                         "All: plus the searchlight effect"),
        sock("INPUT", "Beta", "NodeSocketVector", subtype="XYZ", default=(0.0, 0.0, 0.0),
             description="Observer velocity over c in world coordinates, |β| < 1"),
        panel("Camera", [
            sock("INPUT", "Projection", "NodeSocketMenu", default="Perspective"),
            sock("INPUT", "Rotation", "NodeSocketVector", subtype="EULER",
                 default=(0.0, 0.0, 0.0),
                 description="Camera world rotation, Euler XYZ (the object's world "
                             "rotation)"),
            sock("INPUT", "Scale X", "NodeSocketFloat", default=s,
                 description="Image plane at z = −1: x = (px + ½)·Scale X + Offset X"),
            sock("INPUT", "Scale Y", "NodeSocketFloat", default=s,
                 description="Image plane at z = −1: y = (py + ½)·Scale Y + Offset Y"),
            sock("INPUT", "Offset X", "NodeSocketFloat", default=-960 * s),
            sock("INPUT", "Offset Y", "NodeSocketFloat", default=-540 * s),
        ]),
    ]


def lut_panel():
    """The *Doppler LUT* panel, shared by the lens and the Doppler group.

    Returns
    -------
    tuple
        An interface spec panel (:func:`.toolkit.panel`): ``LUT`` (the image of
        :meth:`DopplerLUT.to_image_rows`), ``LUT log D min``, ``LUT log D max`` and
        ``LUT Luminance``.
    """
    return (
        panel("Doppler LUT", [
            sock("INPUT", "LUT", "NodeSocketColor", default=(1.0, 1.0, 1.0, 1.0),
                 description="Float image of DopplerLUT.to_image_rows(): row j = ratio "
                             "R_j, row n + j = cross term Q_j"),
            sock("INPUT", "LUT log D min", "NodeSocketFloat", default=-4.0,
                 description="ln D at the centre of the LUT's first texel"),
            sock("INPUT", "LUT log D max", "NodeSocketFloat", default=4.0,
                 description="ln D at the centre of the LUT's last texel"),
            sock("INPUT", "LUT Luminance", "NodeSocketVector",
                 default=(0.2126390, 0.7151687, 0.0721923),
                 description="Luminance weights w of the working space (cross terms "
                             "(w·c_j) Q_j)"),
        ])
    )


#: The inputs of the *RGB Content* panel (:func:`rgb_panel`).
RGB_INPUTS = ("RGB Model", "RGB Table", "RGB Rest White", "RGB Warp", "RGB t max",
              "RGB D Nodes", "RGB Chroma Nodes")


def rgb_panel():
    """The *RGB Content* panel: the spectral model of default-basis (RGB) content.

    Returns
    -------
    tuple
        An interface spec panel (:func:`.toolkit.panel`): ``RGB Model`` (menu: Tint /
        Spectral), ``RGB Table`` (the atlas of :func:`.images.rgb_table_atlas`), ``RGB Rest
        White`` (:attr:`RGBTable.rest_white`), ``RGB Warp``, ``RGB t max`` (the table's D
        axis), ``RGB D Nodes`` and ``RGB Chroma Nodes`` (its shape).  The defaults are those
        of the shipped Rec.709 table; :func:`.lens.lens_inputs` sets them from the table.
    """
    return panel("RGB Content", [
        sock("INPUT", "RGB Model", "NodeSocketMenu", default="Spectral",
             description="Doppler colour of default-basis (RGB) content. Tint: the "
                         "illuminant's colour shifts, the surface's hue never does. "
                         "Spectral: a smooth reflectance spectrum per RGB (Jakob & Hanika "
                         "2019), shifted exactly"),
        sock("INPUT", "RGB Table", "NodeSocketColor", default=(0.0, 0.0, 0.0, 1.0),
             description="Float image of rgb_table_atlas(): one tile of Δ(k_r, k_g) per "
                         "D node, with a one-texel replicated border"),
        sock("INPUT", "RGB Rest White", "NodeSocketVector",
             default=(1.0430537, 0.9836057, 1.0355966),
             description="u = X(1)/Y(X(1)): the default illuminant's rest colour at unit "
                         "luminance"),
        sock("INPUT", "RGB Warp", "NodeSocketFloat", default=1.5, min_value=1e-6,
             description="D axis: t = tanh(ln D / warp)"),
        sock("INPUT", "RGB t max", "NodeSocketFloat", default=0.99732485, min_value=1e-6,
             description="D axis: t of the last node"),
        sock("INPUT", "RGB D Nodes", "NodeSocketInt", default=65, min_value=3,
             description="Nodes on the D axis (odd: the centre one is D = 1)"),
        sock("INPUT", "RGB Chroma Nodes", "NodeSocketInt", default=43, min_value=2,
             description="Chromaticity nodes per axis (k_r, k_g)"),
    ], closed=True)


def rgb_spectral_term(g, c, ratio, cross_row, doppler, col, row):
    r"""The spectral model's term :math:`S\, \rho_Y(D)\, \Delta(k, D)` of one pixel
    (:func:`starbow.addon.core.rgb_model.spectral_term`), built into ``g``.

    With the group inputs of :func:`rgb_panel` (u, the table atlas and its axes) and
    ``LUT Luminance`` (w): :math:`q = \max(c \oslash u, 0)`, :math:`S = \sum q`,
    :math:`k = q/S` (:math:`S` floored at 1e-30: where :math:`S = 0`, :math:`q = 0` and the
    term is 0 whatever :math:`k`), :math:`\rho_Y(D) = w\cdot(u \odot R_j(D) + (w\cdot u)
    Q_j(D))` (the cross part only where the basis has one).  :math:`\Delta` is read
    bilinearly in :math:`(k_r, k_g)` from two tiles of the atlas (:func:`.images.
    rgb_table_atlas`), nodes :math:`m_0` and :math:`m_0 + 1` around the D position
    :math:`u_D = \mathrm{clamp}(c_m + c_m \tanh(\ln D / a)/t_{max}, 0, n_D - 1)`,
    :math:`c_m = (n_D - 1)/2` (:meth:`RGBTable.d_position`), and blended linearly in
    :math:`u_D` (:meth:`RGBTable.lookup`).  Sample coordinates are texel centres inside a
    tile's replicated border, so a tile never bleeds into its neighbour.  At D = 1,
    :math:`u_D = c_m` exactly and the centre tile is exactly 0: the term is exactly 0.

    Parameters
    ----------
    g : Graph
        The group being built; it needs the inputs of :func:`rgb_panel` and ``LUT Luminance``.
    c : bpy.types.NodeSocket
        The default basis's colour :math:`c_j`.
    ratio, cross_row : bpy.types.NodeSocket or None
        :math:`R_j(D)` and :math:`Q_j(D)` (None: the basis has no cross term).
    doppler : bpy.types.NodeSocket
        The pixel's Doppler factor D (unclamped).
    col, row : float
        Grid position of the block.

    Returns
    -------
    bpy.types.NodeSocket
        The term (a vector).

    References
    ----------
    .. [1] W. Jakob and J. Hanika, "A Low-Dimensional Function Space for Efficient Spectral
       Upsampling", Computer Graphics Forum 38(2), 147-155 (2019), doi:10.1111/cgf.13626.
    """
    g.frame("Frame RGB Spectral", "RGB spectral model: S ρ_Y(D) Δ(k, D) (Jakob & Hanika "
            "2019)", col, row)
    gi = g.group_input("Group Input RGB", col, row)
    u = gi["RGB Rest White"]
    w = gi["LUT Luminance"]

    # -- amount S and chromaticity k of the reflectance q = max(c/u, 0) -------------------
    q = g.vmath("RGB Reflectance", "MAXIMUM",
                g.vmath("RGB Over White", "DIVIDE", c, u, col=col + 1, row=row, label="c ⊘ u"),
                (0.0, 0.0, 0.0), col=col + 2, row=row, label="q = max(c ⊘ u, 0)")
    s = g.vmath("RGB Amount", "DOT_PRODUCT", q, (1.0, 1.0, 1.0), col=col + 3, row=row + 0.5,
                label="S = Σ q", out=1)
    s_floor = g.math("RGB Amount Floor", "MAXIMUM", s, 1e-30, col=col + 4, row=row + 0.5,
                     label="max(S, 1e-30)")
    qr, qg, _ = g.separate("RGB Reflectance XYZ", q, col + 3, row, label="q_r, q_g")
    n = gi["RGB Chroma Nodes"]
    last = g.math("RGB Chroma Last", "SUBTRACT", n, 1.0, col=col + 1, row=row + 1.5,
                  label="n − 1")

    def chroma_index(name, qc, r):
        k = g.math(f"RGB k_{name}", "DIVIDE", qc, s_floor, col=col + 5, row=r, label=f"k_{name}")
        kc = g.math(f"RGB k_{name} Clamped", "MINIMUM",
                    g.math(f"RGB k_{name} At Least 0", "MAXIMUM", k, 0.0, col=col + 6, row=r),
                    1.0, col=col + 7, row=r, label=f"k_{name} in [0, 1]")
        return g.math(f"RGB Index {name}", "MULTIPLY", kc, last, col=col + 8, row=r,
                      label=f"k_{name}·(n − 1)")

    x = chroma_index("r", qr, row)
    y = chroma_index("g", qg, row + 0.5)

    # -- the D position on the table's tanh axis ------------------------------------------
    n_d = gi["RGB D Nodes"]
    centre = g.math("RGB D Centre", "MULTIPLY",
                    g.math("RGB D Last", "SUBTRACT", n_d, 1.0, col=col + 1, row=row + 2.5,
                           label="n_D − 1"),
                    0.5, col=col + 2, row=row + 2.5, label="c_m = (n_D − 1)/2")
    ln_d = g.math("RGB Log D", "LOGARITHM",
                  g.math("RGB D Floor", "MAXIMUM", doppler, 1e-30, col=col + 1, row=row + 2,
                         label="max(D, 1e-30)"),
                  math.e, col=col + 2, row=row + 2, label="ln D")
    t = g.math("RGB t", "TANH", g.math("RGB Log D Over Warp", "DIVIDE", ln_d, gi["RGB Warp"],
                                       col=col + 3, row=row + 2, label="ln D / a"),
               col=col + 4, row=row + 2, label="t = tanh(ln D / a)")
    u_d = g.math("RGB D Position", "MULTIPLY_ADD",
                 g.math("RGB t Ratio", "DIVIDE", t, gi["RGB t max"], col=col + 5, row=row + 2,
                        label="t / t_max"),
                 centre, centre, col=col + 6, row=row + 2, label="u_D = c_m + c_m t/t_max")
    u_last = g.math("RGB D Last Index", "SUBTRACT", n_d, 1.0, col=col + 6, row=row + 2.5)
    u_dc = g.math("RGB D Position Clamped", "MINIMUM",
                  g.math("RGB D Position At Least 0", "MAXIMUM", u_d, 0.0, col=col + 7,
                         row=row + 2),
                  u_last, col=col + 8, row=row + 2, label="u_D in [0, n_D − 1]")
    m0 = g.math("RGB Node Below", "MINIMUM",
                g.math("RGB Floor D", "FLOOR", u_dc, col=col + 9, row=row + 2,
                       label="⌊u_D⌋"),
                g.math("RGB D Second Last", "SUBTRACT", n_d, 2.0, col=col + 9, row=row + 2.5,
                       label="n_D − 2"),
                col=col + 10, row=row + 2, label="m₀ = min(⌊u_D⌋, n_D − 2)")
    frac = g.math("RGB D Fraction", "SUBTRACT", u_dc, m0, col=col + 11, row=row + 2,
                  label="f = u_D − m₀")

    # -- two tiles of the atlas, bilinear in (k_r, k_g) ----------------------------------
    info = g.node("CompositorNodeImageInfo", "RGB Table Info", col + 1, row + 3,
                  label="atlas size")
    g.set(info.inputs[0], gi["RGB Table"])
    width, height, _ = g.separate("RGB Table Resolution", info.outputs["Resolution"], col + 2,
                                  row + 3, label="W, H")
    stride = g.math("RGB Tile Stride", "ADD", n, 2.0, col=col + 2, row=row + 3.5,
                    label="n + 2 (with the border)")
    tiles_x = g.math("RGB Tile Columns", "FLOOR",
                     g.math("RGB Width In Tiles", "DIVIDE", width, stride, col=col + 3,
                            row=row + 3.5),
                     col=col + 4, row=row + 3.5, label="tile columns ⌊W/(n + 2)⌋")
    px = g.math("RGB Texel X", "ADD", x, 1.5, col=col + 9, row=row, label="x + 1 + ½")
    py = g.math("RGB Texel Y", "ADD", y, 1.5, col=col + 9, row=row + 0.5, label="y + 1 + ½")

    def tile_sample(tag, m, c0):
        ty = g.math(f"RGB Tile Row {tag}", "FLOOR",
                    g.math(f"RGB Tile Div {tag}", "DIVIDE", m, tiles_x, col=c0, row=row + 4),
                    col=c0 + 1, row=row + 4, label="tile row ⌊m / columns⌋")
        tx = g.math(f"RGB Tile Column {tag}", "MULTIPLY_ADD", ty,
                    g.math(f"RGB Minus Columns {tag}", "MULTIPLY", tiles_x, -1.0, col=c0,
                           row=row + 4.5),
                    m, col=c0 + 2, row=row + 4, label="tile column m − row·columns")
        uu = g.math(f"RGB Atlas U {tag}", "DIVIDE",
                    g.math(f"RGB Atlas X {tag}", "MULTIPLY_ADD", tx, stride, px, col=c0 + 3,
                           row=row + 4),
                    width, col=c0 + 4, row=row + 4, label="u = (tx(n+2) + x + 1½)/W")
        vv = g.math(f"RGB Atlas V {tag}", "DIVIDE",
                    g.math(f"RGB Atlas Y {tag}", "MULTIPLY_ADD", ty, stride, py, col=c0 + 3,
                           row=row + 4.5),
                    height, col=c0 + 4, row=row + 4.5, label="v = (ty(n+2) + y + 1½)/H")
        uv = g.combine(f"RGB Atlas UV {tag}", uu, vv, 1.0, c0 + 5, row + 4.2)
        return g.map_uv(f"RGB Tile Sample {tag}", gi["RGB Table"], uv, "Bilinear", "Extend",
                        "Extend", c0 + 6, row + 4.2, label=f"Δ at node m₀{tag} (Bilinear)")

    lo = tile_sample("", m0, col + 3)
    hi = tile_sample(" + 1", g.math("RGB Node Above", "ADD", m0, 1.0, col=col + 11,
                                    row=row + 2.5, label="m₀ + 1"), col + 3.5)
    delta = g.vmath("RGB Delta", "ADD",
                    g.vmath("RGB Delta Low", "SCALE", lo,
                            scale=g.math("RGB One Minus f", "SUBTRACT", 1.0, frac,
                                         col=col + 12, row=row + 2.5, label="1 − f"),
                            col=col + 11, row=row + 4),
                    g.vmath("RGB Delta High", "SCALE", hi, scale=frac, col=col + 11,
                            row=row + 4.6),
                    col=col + 12, row=row + 4.3, label="Δ(k, D), linear in u_D")

    # -- ρ_Y(D) = w·(u ⊙ R_j + (w·u) Q_j) --------------------------------------------------
    rho = g.vmath("RGB White Ratio", "DOT_PRODUCT",
                  g.vmath("RGB White Shifted", "MULTIPLY", u, ratio, col=col + 10, row=row + 1,
                          label="u ⊙ R_j"),
                  w, col=col + 11, row=row + 1, label="w·(u ⊙ R_j)", out=1)
    if cross_row is not None:
        wu = g.vmath("RGB White Luminance", "DOT_PRODUCT", u, w, col=col + 10, row=row + 1.5,
                     label="w·u", out=1)
        wq = g.vmath("RGB White Cross", "DOT_PRODUCT", cross_row, w, col=col + 10,
                     row=row + 2.0, label="w·Q_j", out=1)
        rho = g.math("RGB White Ratio Cross", "MULTIPLY_ADD", wu, wq, rho, col=col + 12,
                     row=row + 1, label="ρ_Y = w·(u ⊙ R_j) + (w·u)(w·Q_j)")
    amount = g.math("RGB Amount Times Ratio", "MULTIPLY", s, rho, col=col + 13, row=row + 1,
                    label="S ρ_Y(D)")
    term = g.vmath("RGB Spectral Term", "SCALE", delta, scale=amount, col=col + 13,
                   row=row + 4.3, label="S ρ_Y(D) Δ(k, D)")
    g.end_frame()
    return term


def spectral_step(g, n_basis, cross, row_tree, pos, sample, caption, rgb_basis=None,
                  doppler=None, extra=None):
    """Build the per-pixel spectral step shared by the lens and the direct method's group.

    Per basis j: ``c_j ⊙ R_j(D)``, plus ``(w·c_j) Q_j(D)`` where ``cross[j]`` (the LUT's rows
    ``j`` and ``n_basis + j``, :meth:`DopplerLUT.apply`); then the effects switch (Geometry
    Σ c_j, Doppler D⁵ Σ terms, All Σ terms) and ``2^Exposure``.

    Parameters
    ----------
    g : Graph
        The group being built; it needs the group inputs ``LUT``, ``LUT Luminance``,
        ``Effects`` and ``Exposure`` (:func:`look_and_camera_sockets`, :func:`lut_panel`).
    n_basis : int
        Number of basis channels.
    cross : sequence of bool
        Per basis: add the cross term.
    row_tree : bpy.types.CompositorNodeTree
        The "Starbow LUT Row" group (:func:`build_lut_row_group`).
    pos : bpy.types.Node
        The "Starbow LUT Position" group node giving ``U`` and ``Log D`` of each pixel's D.
    sample : callable
        ``sample(j, group_input, row)`` → basis j's colour socket (``group_input``: the
        outputs of a Group Input node placed for basis j, ``row``: its grid row).
    caption : callable
        ``caption(j)`` → the label of basis j's frame.
    rgb_basis : int, optional
        Index of the default basis (RGB content at the RGB table's temperature): its term
        gets the *RGB Model* switch, Tint (the term as above) or Spectral (plus
        :func:`rgb_spectral_term`).  The group then needs the inputs of :func:`rgb_panel`.
    doppler : bpy.types.NodeSocket, optional
        The pixel's Doppler factor; needed with ``rgb_basis``.
    extra : callable, optional
        ``extra()`` → ``(c, term)``: one more colour and its shifted term, added to the sums
        after the bases (:func:`varying_temperature_term`).

    Returns
    -------
    bpy.types.NodeSocket
        The exposed image.
    """
    if rgb_basis is not None:
        rgb_basis = int(rgb_basis)
        if not 0 <= rgb_basis < n_basis or doppler is None:
            raise ValueError(f"the RGB model needs a basis index in [0, {n_basis}) and the "
                             f"Doppler factor, got {rgb_basis}")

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
        if j == rgb_basis:
            term = _rgb_switch(g, j, term, c, ratio, q if cross[j] else None, doppler, n_basis)
        if j == 0:
            sum_geom, sum_lut = c, term
        else:
            sum_geom = g.vmath(f"Sum Geometry {j}", "ADD", sum_geom, c, col=9, row=r0,
                               label="Σ c_j")
            sum_lut = g.vmath(f"Sum LUT {j}", "ADD", sum_lut, term, col=9, row=r0 + 0.6,
                              label="Σ term j")

    if extra is not None:
        c, term = extra()
        sum_geom = g.vmath("Sum Geometry Extra", "ADD", sum_geom, c, col=9, row=1.4,
                           label="Σ c_j + c_var")
        sum_lut = g.vmath("Sum LUT Extra", "ADD", sum_lut, term, col=9, row=2.0,
                          label="Σ term j + term_var")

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


def _rgb_switch(g, j, term, c, ratio, cross_row, doppler, n_basis):
    """Basis j's term under the *RGB Model* menu: Tint (``term``) or Spectral (plus the term
    of :func:`rgb_spectral_term`)."""
    r0 = 2.6 + 1.8 * n_basis
    spec = rgb_spectral_term(g, c, ratio, cross_row, doppler, 0, r0)
    spectral = g.vmath("RGB Spectral Sum", "ADD", term, spec, col=14, row=r0 + 4.3,
                       label="term j + spectral term")
    sw = g.menu_switch("RGB Model Switch", "VECTOR", ("Tint", "Spectral"), 15, r0 + 4.3,
                       label="RGB Model")
    gi = g.group_input("Group Input RGB Model", 14, r0 + 5)
    g.set(sw.inputs["Menu"], gi["RGB Model"])
    g.set(sw.inputs["Tint"], term)
    g.set(sw.inputs["Spectral"], spectral)
    return sw.outputs[0]


# ---------------------------------------------------------------------------------------------
# Driven Blackbody temperatures (the varying-temperature term)
# ---------------------------------------------------------------------------------------------
#: Inputs of the *Varying Temperature* panel (:func:`varying_panel`).
VARYING_INPUTS = ("Varying", "Varying Log T", "Planck Table", "Planck log T min",
                  "Planck log T max")


def varying_panel():
    """The *Varying Temperature* panel: the light of emitters with a driven Blackbody
    temperature and the 1-D Planck table (:mod:`starbow.addon.core.vartemp`).

    Returns
    -------
    tuple
        An interface spec panel: ``Varying`` (colour c), ``Varying Log T`` (``Y(c) ln T`` in
        its first channel), ``Planck Table`` (the image of :meth:`PlanckTable.to_image_rows`),
        ``Planck log T min`` / ``max`` (``table.log_t_min``, ``table.log_t_max``).
    """
    return panel("Varying Temperature", [
        sock("INPUT", "Varying", "NodeSocketColor", default=(0.0, 0.0, 0.0, 1.0),
             description="Light of emitters whose Blackbody temperature is driven, seen "
                         "directly (scene-linear, Non-Color)"),
        sock("INPUT", "Varying Log T", "NodeSocketColor", default=(0.0, 0.0, 0.0, 1.0),
             description="Y(c)·ln T of that light in the first channel (T in K)"),
        sock("INPUT", "Planck Table", "NodeSocketColor", default=(1.0, 1.0, 1.0, 1.0),
             description="Float image of PlanckTable.to_image_rows(): rows x̂, flag, ln Y"),
        sock("INPUT", "Planck log T min", "NodeSocketFloat", default=1.9,
             description="ln T' at the centre of the table's first texel"),
        sock("INPUT", "Planck log T max", "NodeSocketFloat", default=15.6,
             description="ln T' at the centre of the table's last texel"),
    ], closed=True)


def varying_temperature_term(g, pos_tree, row_tree, colour, weighted, log_d, col, row,
                             log_t_range=(math.log(lut_mod.T_MIN), math.log(lut_mod.T_MAX)),
                             channel_floor=lut_mod.CHANNEL_FLOOR):
    """Per pixel, :meth:`PlanckTable.apply` (``effects='all'``) of the varying light.

    ``ln T = A / max(Y(c), 1e-30)`` clamped to ``log_t_range`` (the rest temperatures),
    ``T' = exp(ln T − ln D)``; both are looked up in the table (the "Starbow LUT Position"
    group with the table's ln T' range as its Log D range, then "Starbow LUT Row" rows 0 x̂,
    1 flag m, 2 ℓ), and

    ``c' = e^{ℓ(T') − ℓ(T)} [(1 − m) ⊙ c ⊙ x̂(T') / max(x̂(T), ε/2) + m ⊙ (c + Y(c)(x̂(T') − x̂(T)))]``.

    Parameters
    ----------
    g : Graph
        The group being built; it needs the inputs of :func:`varying_panel` and
        ``LUT Luminance``.
    pos_tree, row_tree : bpy.types.CompositorNodeTree
        "Starbow LUT Position" and "Starbow LUT Row".
    colour, weighted : bpy.types.NodeSocket
        c and the sampled ``Y(c) ln T`` (first channel).
    log_d : bpy.types.NodeSocket
        ln D clamped to the LUT's range (the LUT Position group's ``Log D``).
    col, row : float
        Where the frame goes.
    log_t_range : tuple of float, optional
        (ln T_MIN, ln T_MAX) of :mod:`.lut` by default.
    channel_floor : float, optional
        ε, :data:`.lut.CHANNEL_FLOOR` by default.

    Returns
    -------
    tuple of bpy.types.NodeSocket
        ``(c, c')``.
    """
    g.frame("Frame Varying", "Varying temperature: c ⊙ R(T, D), T per pixel", col, row)
    gi = g.group_input("Group Input Varying", col, row)
    y = g.vmath("Varying Luminance", "DOT_PRODUCT", colour, gi["LUT Luminance"], col=col + 1,
                row=row, label="Y(c)", out=1)
    a, _, _ = g.separate("Varying A", weighted, col + 1, row + 0.5, label="A = Y(c) ln T")
    lt = g.math("Varying Log T", "DIVIDE", a, g.math("Varying Y Floor", "MAXIMUM", y, 1e-30,
                                                      col=col + 2, row=row + 0.3),
                col=col + 3, row=row + 0.3, label="ln T = A / Y(c)")
    lt = g.math("Varying Log T Max", "MINIMUM", g.math(
        "Varying Log T Min", "MAXIMUM", lt, float(log_t_range[0]), col=col + 4, row=row + 0.3),
        float(log_t_range[1]), col=col + 5, row=row + 0.3, label="clamp to T_MIN..T_MAX")
    t_rest = g.math("Varying T", "EXPONENT", lt, col=col + 6, row=row, label="T")
    t_obs = g.math("Varying T Observed", "EXPONENT",
                   g.math("Varying Log T Observed", "SUBTRACT", lt, log_d, col=col + 6,
                          row=row + 0.6, label="ln T − ln D"),
                   col=col + 7, row=row + 0.6, label="T' = T / D")

    def position(name, t, r):
        n = g.group(name, pos_tree, col + 8, r, label=name)
        g.set(n.inputs["LUT"], gi["Planck Table"])
        g.set(n.inputs["Doppler Factor"], t)
        g.set(n.inputs["Log D Min"], gi["Planck log T min"])
        g.set(n.inputs["Log D Max"], gi["Planck log T max"])
        return n.outputs["U"]

    def table_row(name, u, k, r):
        n = g.group(name, row_tree, col + 9, r, label=f"{name} (table row {k})")
        g.set(n.inputs["LUT"], gi["Planck Table"])
        n.inputs["Row"].default_value = k
        g.set(n.inputs["U"], u)
        return n.outputs["Value"]

    u0 = position("Varying Position T", t_rest, row)
    u1 = position("Varying Position T Observed", t_obs, row + 1.2)
    x0 = table_row("x(T)", u0, 0, row)
    m0 = table_row("m(T)", u0, 1, row + 0.4)
    l0, _, _ = g.separate("l(T) XYZ", table_row("l(T)", u0, 2, row + 0.8), col + 10, row + 0.8)
    x1 = table_row("x(T')", u1, 0, row + 1.2)
    l1, _, _ = g.separate("l(T') XYZ", table_row("l(T')", u1, 2, row + 1.6), col + 10,
                          row + 1.6)
    rho = g.math("Varying Rho", "EXPONENT", g.math("Varying Log Rho", "SUBTRACT", l1, l0,
                                                   col=col + 11, row=row + 1.2),
                 col=col + 12, row=row + 1.2, label="ρ = Y(T')/Y(T)")
    half = 0.5 * float(channel_floor)
    safe = g.vmath("Varying Safe x(T)", "MAXIMUM", x0, (half, half, half), col=col + 11,
                   row=row, label="max(x̂(T), ε/2)")
    unflagged = g.vmath("Varying Unflagged", "MULTIPLY",
                        g.vmath("Varying Ratio", "DIVIDE",
                                g.vmath("Varying c x(T')", "MULTIPLY", colour, x1,
                                        col=col + 11, row=row + 0.4),
                                safe, col=col + 12, row=row + 0.2, label="c ⊙ x̂(T')/x̂(T)"),
                        g.vmath("Varying One Minus m", "SUBTRACT", (1.0, 1.0, 1.0), m0,
                                col=col + 12, row=row + 0.6, label="1 − m"),
                        col=col + 13, row=row + 0.3)
    flagged = g.vmath("Varying Flagged", "MULTIPLY", m0, g.vmath(
        "Varying Cross", "ADD", colour, g.vmath(
            "Varying Y dx", "SCALE", g.vmath("Varying dx", "SUBTRACT", x1, x0, col=col + 11,
                                             row=row + 0.8, label="x̂(T') − x̂(T)"),
            scale=y, col=col + 12, row=row + 0.9), col=col + 13, row=row + 0.9),
        col=col + 14, row=row + 0.7, label="m ⊙ (c + Y(c) Δx̂)")
    term = g.vmath("Varying Term", "SCALE", g.vmath("Varying Sum", "ADD", unflagged, flagged,
                                                    col=col + 15, row=row + 0.4),
                   scale=rho, col=col + 16, row=row + 0.4, label="term_var = ρ [...]")
    g.end_frame()
    return colour, term
