# SPDX-License-Identifier: GPL-3.0-or-later
"""The "Starbow Doppler" compositor node group: the Doppler–searchlight step of the direct method.

The direct method (:mod:`starbow.addon.blender.direct`) renders the per-basis channels ``c_j``
with an aberrating OSL camera at the output's own pixels, so there is nothing to resample: each
pixel already holds the rest-frame radiance that arrives along its observer-frame ray.  What is
left is the colour and brightness of that light in the observer's frame, and that is this
group: for every pixel it forms the observer's viewing direction ``d_obs`` again from the pixel
position (the lens's "Starbow Camera Ray" sub-group, the same pixel → ray model as
:meth:`CameraModel.plane_params`), computes ``D = γ (1 − β·d_obs)`` ("Starbow Aberration") and
applies the Doppler–searchlight LUT (:meth:`DopplerLUT.apply`)::

    c_0 (first basis: its size is the output's) ──► Starbow Camera Ray ──► d_obs
                                                           │
    Beta ─────────────────────────────────────► Starbow Aberration ──► D
                                                           │
                           LUT ──► Starbow LUT Position ◄──┘
                                         │ u
    Basis j ──────────────┬──► c_j ⊙ R_j(D) + (w·c_j) Q_j(D)     (Q only where flagged)
                          │    default basis, Spectral: + S ρ_Y(D) Δ(k, D)  (rgb_model)
                          ▼
       Effects: Geometry Σ c_j │ All Σ term j │ Doppler D⁵ Σ term j   × 2^Exposure ──► Image

D is computed from the pixel's *own* ray, at the pixel centre, rather than written by the
renderer as an AOV: an AOV would be blended across neighbouring pixels (and across object
edges) by the pixel filter, while the ray of a pixel centre is exact.  The rendered ``c_j`` is
itself a filter-weighted average of rays around the centre, over which D changes by up to
γ|β| per radian; with Blender's symmetric pixel filters the first-order part of that cancels,
leaving an error of second order in the pixel's angular size (the cubemap lens evaluates D at
pixel centres too).

The sub-groups come from :mod:`.subgroups` (built or rebuilt in place by the builders there)
and the spectral step from :mod:`.terms`, so the cubemap lens and this group share one
definition of the camera ray, the Doppler factor, the LUT lookup and the spectral step.
Precision: float32, as the lens.
"""

from __future__ import annotations

from ..addon.core.rgb_model import DEFAULT_MODEL as DEFAULT_RGB_MODEL
from .lens import basis_socket_names, lens_inputs
from .panels import (MOTION_INPUTS, RGB_INPUTS, look_and_camera_sockets, lut_panel,
                     motion_panel, moving_part_socket, rgb_panel, varying_panel)
from .subgroups import aberration, camera_ray
from .terms import (combine_extras, emitter_doppler_factor, lut_lookups, moving_parts_term,
                    spectral_step, varying_temperature_term)
from .toolkit import Graph, apply_interface, finish, reset_tree, set_inputs, sock

__all__ = [
    "DOPPLER_GROUP_NAME",
    "build_doppler_group",
    "doppler_inputs",
    "set_doppler_inputs",
]

DOPPLER_GROUP_NAME = "Starbow Doppler"

#: Inputs of the group besides the basis images.
_DOPPLER_INPUTS = ("Exposure", "Effects", "Beta", "Projection", "Rotation", "Scale X",
                   "Scale Y", "Offset X", "Offset Y", "LUT", "LUT log D min", "LUT log D max",
                   "LUT Luminance")


def _doppler_spec(map_names, rgb=False):
    s = 36.0 / (1920 * 50.0)  # a 36 mm / 50 mm camera at 1920 × 1080 until the inputs are set
    return [
        sock("OUTPUT", "Image", "NodeSocketColor"),
        sock("OUTPUT", "Doppler Factor", "NodeSocketFloat"),
        *[sock("INPUT", n, "NodeSocketColor", default=(0.0, 0.0, 0.0, 1.0),
               description="This basis's channel as rendered by the aberrating camera at the "
                           "output's pixels (scene-linear, Non-Color); the first one's size "
                           "is the output's") for n in map_names],
        *look_and_camera_sockets(s),
        lut_panel(),
        *([rgb_panel()] if rgb else []),
    ]


def build_doppler_group(n_basis, name=DOPPLER_GROUP_NAME, basis_names=None, cross_terms=True,
                        rgb_basis=None, varying=False, moving=False, moving_bases=()):
    """Build (or rebuild in place) the compositor node group "Starbow Doppler".

    Parameters
    ----------
    n_basis : int
        Number of spectral basis channels, at least 1.
    name : str
        Name of the node group; an existing group of that name is rebuilt in place (its
        interface is kept when it already matches, so nodes using it keep their links).
    basis_names : sequence of str, optional
        Input names of the basis channels (default ``"Basis 0"``…).
    cross_terms : bool or sequence of bool
        Whether basis j adds the LUT's cross term ``(w·c_j) Q_j(D)``
        (``lut.flagged.any(axis=1)``; the others are all zero and skipped).
    rgb_basis : int, optional
        Index of the default basis: adds the *RGB Content* panel and the spectral model of its
        content, as :func:`.lens.build_lens_group`.
    varying : bool
        Add the *Varying Temperature* panel (:func:`.panels.varying_panel`), images of
        the output's size like the basis channels.
    moving : bool
        Add the *Moving Objects* panel (:func:`.panels.motion_panel`): the image of ln D_e
        of objects that move (the direct render's AOVs) and the total D = ``D_obs · D_e``.
    moving_bases : sequence of int
        With ``moving``: the bases whose light from the moving objects is an input of its own
        (``"<basis name> Moving"``), shifted at the total D (as the lens's).

    Returns
    -------
    bpy.types.CompositorNodeTree

    Notes
    -----
    Outputs ``Image`` (colour) and ``Doppler Factor`` (D of each pixel's centre ray).  Inputs:
    the basis channels ``c_j`` (colour images of the output size: the first one sets the size,
    and pixel positions are counted in it), ``Exposure`` (stops), ``Effects`` (menu: Geometry /
    Doppler / All), ``Beta`` (world frame); panel *Camera*: ``Projection``, ``Rotation``,
    ``Scale X/Y``, ``Offset X/Y`` as the lens (:func:`.subgroups.build_camera_ray_group`); panel
    *Doppler LUT* and (with ``rgb_basis``) *RGB Content* as the lens.  Fill them in with
    :func:`doppler_inputs` / :func:`set_doppler_inputs`.
    """
    n_basis = int(n_basis)
    if n_basis < 1:
        raise ValueError(f"the Doppler group needs at least one basis, got {n_basis}")
    names = basis_socket_names(n_basis, basis_names)
    if set(_DOPPLER_INPUTS + RGB_INPUTS + MOTION_INPUTS) & set(names):
        raise ValueError(f"basis names clash with the group's own inputs: {names}")
    if isinstance(cross_terms, bool):
        cross = [cross_terms] * n_basis
    else:
        cross = [bool(c) for c in cross_terms]
        if len(cross) != n_basis:
            raise ValueError(f"cross_terms needs one flag per basis ({n_basis}), got {cross}")

    spec = _doppler_spec(names, rgb=rgb_basis is not None) + (
        [varying_panel()] if varying else []) + (
        [motion_panel([names[j] for j in moving_bases], rgb_basis in moving_bases)]
        if moving else [])
    tree = reset_tree(name)
    apply_interface(tree, spec)
    g = Graph(tree)

    # -- the pixel's observer-frame ray and its Doppler factor --------------------------------
    g.frame("Frame Rays", "Pixel → observer ray d_obs → D = γ (1 − β·d_obs)", -22, -5)
    gi = g.group_input("Group Input Camera", -22, -5)
    inp = {key: gi[key] for key in ("Projection", "Rotation", "Scale X", "Scale Y", "Offset X",
                                    "Offset Y")}
    inp["Canvas"] = gi[names[0]]
    with g.scope("Camera Ray", -21, -5):
        d_obs = camera_ray(g, inp)
    with g.scope("Doppler Factor", -11, -5):
        _, dop = aberration(g, d_obs, gi["Beta"], with_direction=False)
    g.end_frame()
    if moving:
        gim = g.group_input("Group Input Motion", -6, -3.2)
        dop_total = emitter_doppler_factor(g, dop, gim["Motion Log D"], -5, -3.2)

    (log_d, ln_d, row_value), (log_d_t, ln_d_t, row_value_t) = lut_lookups(
        g, n_basis, dop, dop_total if moving else None)

    # -- per basis, effects and exposure (shared with the lens) -------------------------------
    def varying_term():
        giv = g.group_input("Group Input Varying Maps", 5, 0.6)
        return varying_temperature_term(g, giv["Varying"], giv["Varying Log T"], log_d_t,
                                        7, -4.0)

    def moving_term():
        parts = []
        for j in moving_bases:
            name = moving_part_socket(names[j])
            gim = g.group_input(f"Group Input {name}", 5, -6.0 - 1.8 * len(parts))
            parts.append((j, gim[name]))
        return moving_parts_term(g, row_value_t, parts, cross, n_basis, ln_d_t, rgb_basis,
                                 7, -6.0)

    img = spectral_step(g, n_basis, cross, row_value, log_d,
                        lambda j, gim, r0: gim[names[j]],
                        lambda j: f"{names[j]}: c_j ⊙ R_j(D)",
                        rgb_basis=rgb_basis, log_doppler=ln_d,
                        extra=combine_extras(g, varying_term if varying else None,
                                             moving_term if moving_bases else None))

    go = g.group_output("Group Output", 15, 2.6)
    g.set(go["Image"], img)
    g.set(go["Doppler Factor"], dop_total if moving else dop)
    return finish(tree, spec, f"Starbow Doppler–searchlight step of the direct method, "
                              f"{n_basis} basis channel(s): D from each pixel's own ray")


def doppler_inputs(camera, beta, lut=None, effects="all", exposure=0.0, rgb_table=None,
                   rgb_model=DEFAULT_RGB_MODEL):
    """The values of the Doppler group node's non-image inputs for one frame.

    As :func:`.lens.lens_inputs` (same checks, same camera and LUT inputs), without the
    resampling interpolation, which the direct method does not have.

    Parameters
    ----------
    camera : CameraModel
        The output camera; its resolution must be the basis images' (the render resolution).
    beta : array_like
        Observer velocity over c in world coordinates, shape ``(3,)``.
    lut : DopplerLUT, optional
        Needed unless ``effects == 'geometry'``.
    effects : {'geometry', 'doppler', 'all'}
    exposure : float
        Stops.
    rgb_table : RGBTable, optional
        For a group built with ``rgb_basis``: the *RGB Content* panel's values.
    rgb_model : {'spectral', 'tint'}

    Returns
    -------
    dict
        Input name → value, for :func:`set_doppler_inputs`.

    Raises
    ------
    ValueError
        As :func:`.lens.lens_inputs`.
    """
    values = lens_inputs(camera, beta, lut, effects, exposure, rgb_table=rgb_table,
                         rgb_model=rgb_model)
    values.pop("Interpolation")
    return values


#: Set ``values`` (from :func:`doppler_inputs`) on a Doppler group node's input sockets.
set_doppler_inputs = set_inputs
