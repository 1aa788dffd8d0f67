# SPDX-License-Identifier: GPL-3.0-or-later
"""The interface specs of the inputs the Starbow Lens and the Starbow Doppler groups share.

:func:`look_and_camera_sockets` (Exposure, Effects, Beta and the Camera panel) and the panels
*Doppler LUT* (:func:`lut_panel`), *RGB Content* (:func:`rgb_panel`, the spectral model of
RGB content) and *Varying Temperature* (:func:`varying_panel`, driven Blackbody
temperatures), as items for :func:`.toolkit.apply_interface`; :mod:`.lens` and :mod:`.doppler`
put them into their groups' interfaces, and the per-pixel terms of :mod:`.terms` read them.
"""

from __future__ import annotations

from .toolkit import panel, sock

__all__ = [
    "look_and_camera_sockets",
    "lut_panel",
    "RGB_INPUTS",
    "rgb_panel",
    "VARYING_INPUTS",
    "varying_panel",
]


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
        :func:`.images.new_lut_image`), ``LUT log D min``, ``LUT log D max`` and
        ``LUT Luminance``.
    """
    return (
        panel("Doppler LUT", [
            sock("INPUT", "LUT", "NodeSocketColor", default=(1.0, 1.0, 1.0, 1.0),
                 description="Float image of DopplerLUT.to_image_rows() (ratios R_j, cross "
                             "terms Q_j), packed four values to a texel (new_lut_image)"),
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
        its first channel), ``Planck Table`` (:func:`.images.new_planck_table_image`),
        ``Planck log T min`` / ``max`` (``table.log_t_min``, ``table.log_t_max``).
    """
    return panel("Varying Temperature", [
        sock("INPUT", "Varying", "NodeSocketColor", default=(0.0, 0.0, 0.0, 1.0),
             description="Light of emitters whose Blackbody temperature is driven, seen "
                         "directly (scene-linear, Non-Color)"),
        sock("INPUT", "Varying Log T", "NodeSocketColor", default=(0.0, 0.0, 0.0, 1.0),
             description="Y(c)·ln T of that light in the first channel (T in K)"),
        sock("INPUT", "Planck Table", "NodeSocketColor", default=(1.0, 1.0, 1.0, 1.0),
             description="Float image of PlanckTable.to_image_rows() (x̂, flag, ln Y), "
                         "packed (new_planck_table_image)"),
        sock("INPUT", "Planck log T min", "NodeSocketFloat", default=1.9,
             description="ln T' at the centre of the table's first texel"),
        sock("INPUT", "Planck log T max", "NodeSocketFloat", default=15.6,
             description="ln T' at the centre of the table's last texel"),
    ], closed=True)


#: Inputs of the *Moving Objects* panel (:func:`motion_panel`), besides the moving parts.
MOTION_INPUTS = ("Motion Log D",)


def moving_part_socket(name):
    """The input name of basis ``name``'s moving part: ``"T5900 Moving"``."""
    return f"{name} Moving"


def motion_panel(part_names=(), rgb_menu=False):
    """The *Moving Objects* panel: the emitter's Doppler factor of objects that move.

    Returns
    -------
    tuple
        An interface spec panel holding ``Motion Log D`` (colour: R is ``ln D_e``, the moving
        objects' own Doppler factor, weighted by their coverage of the pixel, G that coverage;
        0 where nothing moves: :mod:`starbow.addon.core.moving`).  Along each ray the factors
        multiply, ``D = D_obs · exp(R/G)`` (:func:`.terms.emitter_doppler_factor`); and one
        colour input per name of ``part_names``, :func:`moving_part_socket`: the part of that
        basis that the moving objects seen directly give (:func:`.terms.moving_parts_term`);
        with ``rgb_menu`` the menu ``Moving RGB Model`` of the default basis's moving part
        (set like *RGB Model*).
    """
    return panel("Moving Objects", [
        sock("INPUT", "Motion Log D", "NodeSocketColor", default=(0.0, 0.0, 0.0, 1.0),
             description="Moving objects seen directly: R ln D_e × coverage, G coverage "
                         "(Non-Color)"),
        *[sock("INPUT", moving_part_socket(n), "NodeSocketColor", default=(0.0, 0.0, 0.0, 1.0),
               description="This basis's light from the moving objects seen directly "
                           "(scene-linear, Non-Color)") for n in part_names],
        *([sock("INPUT", "Moving RGB Model", "NodeSocketMenu", default="Spectral",
                description="The RGB model of the default basis's moving part (as RGB "
                            "Model)")] if rgb_menu else []),
    ], closed=True)
