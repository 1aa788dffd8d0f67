# SPDX-License-Identifier: GPL-3.0-or-later
"""The per-pixel terms the Starbow Lens and the Starbow Doppler groups build into their own trees.

:func:`spectral_step` is the spectral step both share (:meth:`DopplerLUT.apply` per basis and
the effects switch), with the spectral RGB model's term of the default basis
(:func:`rgb_spectral_term`, kept apart from the Planck bases' step:
:func:`starbow.addon.core.rgb_model.spectral_term`) under the *RGB Model* switch, and
:func:`varying_temperature_term` the term of driven Blackbody temperatures
(:meth:`PlanckTable.apply`).  They read the sub-groups of :mod:`.subgroups` and the group
inputs of :mod:`.panels`; the compositor facts they rely on are listed in :mod:`.lens`.
"""

from __future__ import annotations

import math

from ..addon.core import lut as lut_mod
from .images import PLANCK_LAYOUT, lut_layout
from .subgroups import PackedRows, lut_position, lut_uv

__all__ = [
    "lut_lookups",
    "rgb_spectral_term",
    "rgb_switch",
    "spectral_step",
    "varying_temperature_term",
    "emitter_doppler_factor",
    "moving_parts_term",
    "combine_extras",
]


def rgb_spectral_term(g, c, ratio, cross_row, log_d, col, row):
    r"""The spectral model's term :math:`S\, \rho_Y(D)\, \Delta(k, D)` of one pixel
    (:func:`starbow.addon.core.rgb_model.spectral_term`), built into ``g``.

    With the group inputs of :func:`.panels.rgb_panel` (u, the table atlas and its axes) and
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
    Everything of the table's axes alone is one value per frame.

    Parameters
    ----------
    g : Graph
        The group being built; it needs the inputs of :func:`.panels.rgb_panel` and
        ``LUT Luminance``.
    c : bpy.types.NodeSocket
        The default basis's colour :math:`c_j`.
    ratio, cross_row : bpy.types.NodeSocket or None
        :math:`R_j(D)` and :math:`Q_j(D)` (None: the basis has no cross term).
    log_d : bpy.types.NodeSocket
        The pixel's ln D (unclamped: :func:`.subgroups.lut_position`'s before its clamp).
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

    def chroma(name, qc, r):
        k = g.math(f"RGB k_{name}", "DIVIDE", qc, s_floor, col=col + 5, row=r, label=f"k_{name}")
        return g.math(f"RGB k_{name} Clamped", "MINIMUM",
                      g.math(f"RGB k_{name} At Least 0", "MAXIMUM", k, 0.0, col=col + 6, row=r),
                      1.0, col=col + 7, row=r, label=f"k_{name} in [0, 1]")

    kx = chroma("r", qr, row)
    ky = chroma("g", qg, row + 0.5)

    # -- the D position on the table's tanh axis ------------------------------------------
    n_d = gi["RGB D Nodes"]
    centre = g.math("RGB D Centre", "MULTIPLY",
                    g.math("RGB D Last", "SUBTRACT", n_d, 1.0, col=col + 1, row=row + 2.5,
                           label="n_D − 1"),
                    0.5, col=col + 2, row=row + 2.5, label="c_m = (n_D − 1)/2")
    ln_d = log_d
    t = g.math("RGB t", "TANH", g.math("RGB Log D Over Warp", "DIVIDE", ln_d, gi["RGB Warp"],
                                       col=col + 3, row=row + 2, label="ln D / a"),
               col=col + 4, row=row + 2, label="t = tanh(ln D / a)")
    u_d = g.math("RGB D Position", "MULTIPLY_ADD", t,
                 g.math("RGB t Scale", "DIVIDE", centre, gi["RGB t max"], col=col + 5,
                        row=row + 2.5, label="c_m / t_max"),
                 centre, col=col + 6, row=row + 2, label="u_D = c_m + c_m t/t_max")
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
    px = g.math("RGB Texel X", "MULTIPLY_ADD", kx, last, 1.5, col=col + 9, row=row,
                label="x + 1 + ½, x = k_r (n − 1)")
    py = g.math("RGB Texel Y", "MULTIPLY_ADD", ky, last, 1.5, col=col + 9, row=row + 0.5,
                label="y + 1 + ½, y = k_g (n − 1)")
    tiles_x = g.math("RGB Tile Columns", "FLOOR",
                     g.math("RGB Width In Tiles", "DIVIDE", width, stride, col=col + 3,
                            row=row + 3.5),
                     col=col + 4, row=row + 3.5, label="tile columns ⌊W/(n + 2)⌋")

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


def spectral_step(g, n_basis, cross, row_value, log_d, sample, caption, rgb_basis=None,
                  log_doppler=None, extra=None):
    """Build the per-pixel spectral step shared by the lens and the direct method's group.

    Per basis j: ``c_j ⊙ R_j(D)``, plus ``(w·c_j) Q_j(D)`` where ``cross[j]`` (the LUT's rows
    ``j`` and ``n_basis + j``, :meth:`DopplerLUT.apply`); then the effects switch (Geometry
    Σ c_j, Doppler D⁵ Σ terms, All Σ terms) and ``2^Exposure``.

    Parameters
    ----------
    g : Graph
        The group being built; it needs the group inputs ``LUT Luminance``, ``Effects`` and
        ``Exposure`` (:func:`.panels.look_and_camera_sockets`, :func:`.panels.lut_panel`).
    n_basis : int
        Number of basis channels.
    cross : sequence of bool
        Per basis: add the cross term.
    row_value : callable
        ``row_value(index, col, row, label)`` → the pixel's value of LUT row ``index`` (a
        colour socket; :func:`.subgroups.lut_row` at the pixel's LUT position).
    log_d : bpy.types.NodeSocket
        The pixel's ln D clamped to the LUT's range (:func:`.subgroups.lut_position`).
    sample : callable
        ``sample(j, group_input, row)`` → basis j's colour socket (``group_input``: the
        outputs of a Group Input node placed for basis j, ``row``: its grid row).
    caption : callable
        ``caption(j)`` → the label of basis j's frame.
    rgb_basis : int, optional
        Index of the default basis (RGB content at the RGB table's temperature): its term
        gets the *RGB Model* switch, Tint (the term as above) or Spectral (plus
        :func:`rgb_spectral_term`).  The group then needs the inputs of :func:`.panels.rgb_panel`.
    log_doppler : bpy.types.NodeSocket, optional
        The pixel's ln D, unclamped (:func:`.subgroups.lut_position`); needed with
        ``rgb_basis``.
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
        if not 0 <= rgb_basis < n_basis or log_doppler is None:
            raise ValueError(f"the RGB model needs a basis index in [0, {n_basis}) and the "
                             f"Doppler factor, got {rgb_basis}")

    def lut_row(j, row, col, r):
        return row_value(row, col, r, f"{'R' if row < n_basis else 'Q'}_{j} (LUT row {row})")

    sum_geom = sum_lut = None
    for j in range(n_basis):
        r0 = 2.6 + 1.8 * j
        g.frame(f"Frame Basis {j}", caption(j) + (" + (w·c_j) Q_j(D)" if cross[j] else ""),
                4, r0)
        gim = g.group_input(f"Group Input Basis {j}", 4, r0)
        c = sample(j, gim, r0)
        ratio = lut_row(j, j, 5, r0 + 0.8)
        term = g.vmath(f"Shifted {j}", "MULTIPLY", c, ratio, col=6, row=r0 + 0.4,
                       label="c_j ⊙ R_j")
        if cross[j]:
            q = lut_row(j, n_basis + j, 6, r0 + 1.2)
            y = g.vmath(f"Luminance {j}", "DOT_PRODUCT", c, gim["LUT Luminance"], col=6,
                        row=r0 + 0.9, label="w·c_j", out=1)
            term = g.vmath(f"Term {j}", "ADD", term,
                           g.vmath(f"Cross {j}", "SCALE", q, scale=y, col=7, row=r0 + 1.1,
                                   label="(w·c_j) Q_j"),
                           col=8, row=r0 + 0.6, label="term j")
        g.end_frame()
        if j == rgb_basis:
            term = rgb_switch(g, j, term, c, ratio, q if cross[j] else None, log_doppler,
                              n_basis)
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
                g.math("Five Log D", "MULTIPLY", log_d, 5.0, col=10,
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


def rgb_switch(g, j, term, c, ratio, cross_row, log_doppler, n_basis, r0=None,
               menu="RGB Model"):
    """Basis j's term under the *RGB Model* menu: Tint (``term``) or Spectral (plus the term
    of :func:`rgb_spectral_term`, at the unclamped ``log_doppler``, ln D); ``r0``: the grid
    row of its frame (default: below the bases); ``menu``: the group input that switches it
    (one menu input per Menu Switch: two switches on one input would make its items
    ambiguous)."""
    r0 = 2.6 + 1.8 * n_basis if r0 is None else r0
    spec = rgb_spectral_term(g, c, ratio, cross_row, log_doppler, 0, r0)
    spectral = g.vmath("RGB Spectral Sum", "ADD", term, spec, col=14, row=r0 + 4.3,
                       label="term j + spectral term")
    sw = g.menu_switch(f"{menu} Switch", "VECTOR", ("Tint", "Spectral"), 15, r0 + 4.3,
                       label=menu)
    gi = g.group_input(f"Group Input {menu}", 14, r0 + 5)
    g.set(sw.inputs["Menu"], gi[menu])
    g.set(sw.inputs["Tint"], term)
    g.set(sw.inputs["Spectral"], spectral)
    return sw.outputs[0]


# ---------------------------------------------------------------------------------------------
# Driven Blackbody temperatures (the varying-temperature term)
# ---------------------------------------------------------------------------------------------
def varying_temperature_term(g, colour, weighted, log_d, col, row,
                             log_t_range=(math.log(lut_mod.T_MIN), math.log(lut_mod.T_MAX)),
                             channel_floor=lut_mod.CHANNEL_FLOOR):
    """Per pixel, :meth:`PlanckTable.apply` (``effects='all'``) of the varying light.

    ``ln T = A / max(Y(c), 1e-30)`` clamped to ``log_t_range`` (the rest temperatures),
    ``T' = exp(ln T − ln D)``; both are looked up in the table (:func:`.subgroups.
    lut_position` with the table's ln T' range as its Log D range, then rows 0 x̂, 1 flag m,
    2 ℓ of the packed image, :data:`.images.PLANCK_LAYOUT`: two reads at T, one at T'), and

    ``c' = e^{ℓ(T') − ℓ(T)} [(1 − m) ⊙ c ⊙ x̂(T') / max(x̂(T), ε/2) + m ⊙ (c + Y(c)(x̂(T') − x̂(T)))]``.

    Parameters
    ----------
    g : Graph
        The group being built; it needs the inputs of :func:`.panels.varying_panel` and
        ``LUT Luminance``.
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

    def table(name, t, r):
        with g.scope(name, col + 8, r):
            u, _, _ = lut_position(g, gi["Planck Table"], t, gi["Planck log T min"],
                                   gi["Planck log T max"])
            uv = lut_uv(g, u, "Row UV", 8, 0)
        return PackedRows(g, gi["Planck Table"], uv, PLANCK_LAYOUT, name, col + 9, r)

    at_t = table("Varying Table T", t_rest, row)
    at_t_obs = table("Varying Table T Observed", t_obs, row + 1.2)
    x0 = at_t.value(0, "x̂(T)")
    m0 = at_t.value(1, "m(T)")
    l0 = at_t.value(2)
    x1 = at_t_obs.value(0, "x̂(T')")
    l1 = at_t_obs.value(2)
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


# ---------------------------------------------------------------------------------------------
# Moving objects: the emitter's Doppler factor
# ---------------------------------------------------------------------------------------------
def emitter_doppler_factor(g, doppler, log_d_e, col, row):
    """``D = D_obs · exp(R / max(G, 1e-4))``: the observer's Doppler factor times the moving
    objects' own (:mod:`starbow.addon.core.moving`, step 3; the two multiply along a ray), R
    their coverage-weighted ``ln D_e`` and G their coverage: the mean ``ln D_e`` of what moves
    in the pixel, applied to the moving objects' parts of the pixel's light
    (:func:`moving_parts_term`; the rest keeps D_obs, so an edge against a bright backdrop is
    exact; docs/physics.md, "Objects that move").

    Parameters
    ----------
    g : Graph
    doppler : bpy.types.NodeSocket
        The pixel's D_obs.
    log_d_e : bpy.types.NodeSocket
        A colour (R, G) = (``ln D_e`` × coverage, coverage); (0, 0): at rest, D = D_obs
        exactly.
    col, row : float

    Returns
    -------
    bpy.types.NodeSocket
        The pixel's total D.
    """
    g.frame("Frame Motion", "Moving objects: D = D_obs · exp(ln D_e)", col, row)
    weighted, cover, _ = g.separate("Motion Log D XYZ", log_d_e, col, row,
                                    label="(ln D_e × coverage, coverage)")
    ld = g.math("Motion Log D Mean", "DIVIDE", weighted,
                g.math("Motion Coverage Floor", "MAXIMUM", cover, 1e-4, col=col + 1,
                       row=row + 0.4), col=col + 1, row=row, label="mean ln D_e")
    total = g.math("Total Doppler Factor", "MULTIPLY", doppler,
                   g.math("Emitter Doppler Factor", "EXPONENT", ld, col=col + 2, row=row,
                          label="D_e"),
                   col=col + 3, row=row, label="D = D_obs · D_e")
    g.end_frame()
    return total


#: The menu input of the default basis's moving part (it follows *RGB Model*:
#: :func:`starbow.addon.blender.compositor.follow_rgb_model`).
MOVING_RGB_MENU = "Moving RGB Model"


def moving_parts_term(g, row_value, parts, cross, n_basis, log_doppler, rgb_basis=None,
                      col=4, row=-8.0):
    """The moving objects' parts of the bases, each shifted at the pixel's total D.

    A basis j with light from moving objects seen directly has that part ``m_j`` as an input of
    its own (:func:`.panels.moving_part_socket`); it is shifted like the basis,
    ``m_j ⊙ R_j(D) + (w·m_j) Q_j(D)`` (plus the RGB model's spectral term for the default
    basis), but at ``D = D_obs · D_e`` (:func:`emitter_doppler_factor`), while the basis
    itself (the rest of its light) keeps ``D_obs``.

    Parameters
    ----------
    g : Graph
        The group being built; it needs the group input ``LUT Luminance``.
    row_value : callable
        ``row_value(index, col, row, label)`` → LUT row ``index`` at the total D (a colour
        socket; :class:`.subgroups.PackedRows` read at :func:`.subgroups.lut_position` of
        the total D).
    parts : sequence of (int, bpy.types.NodeSocket)
        ``(j, m_j)`` per moving part.
    cross : sequence of bool
        Per basis: whether its cross term is used.
    n_basis : int
    log_doppler : bpy.types.NodeSocket
        The total ln D, unclamped (for the RGB spectral term).
    rgb_basis : int, optional
        The default basis (its part gets the *RGB Model* switch).
    col, row : float

    Returns
    -------
    tuple of bpy.types.NodeSocket
        ``(Σ m_j, Σ shifted m_j)``.
    """
    sum_c = sum_term = None
    for k, (j, m) in enumerate(parts):
        r0 = row + 1.8 * k
        g.frame(f"Frame Moving {j}", f"Moving part of basis {j}: m_j ⊙ R_j(D_obs·D_e)", col, r0)
        gim = g.group_input(f"Group Input Moving {j}", col, r0)
        ratio = row_value(j, col + 1, r0 + 0.8, f"R_{j} at D_obs·D_e (LUT row {j})")
        term = g.vmath(f"Moving Shifted {j}", "MULTIPLY", m, ratio, col=col + 2, row=r0 + 0.4,
                       label="m_j ⊙ R_j")
        q = None
        if cross[j]:
            q = row_value(n_basis + j, col + 1, r0 + 1.2,
                          f"Q_{j} at D_obs·D_e (LUT row {n_basis + j})")
            y = g.vmath(f"Moving Luminance {j}", "DOT_PRODUCT", m, gim["LUT Luminance"],
                        col=col + 2, row=r0 + 0.9, label="w·m_j", out=1)
            term = g.vmath(f"Moving Term {j}", "ADD", term,
                           g.vmath(f"Moving Cross {j}", "SCALE", q, scale=y, col=col + 3,
                                   row=r0 + 1.1, label="(w·m_j) Q_j"),
                           col=col + 4, row=r0 + 0.6, label="moving term j")
        g.end_frame()
        if j == rgb_basis:
            term = rgb_switch(g, j, term, m, ratio, q, log_doppler, n_basis, r0=row - 8.0,
                              menu=MOVING_RGB_MENU)
        if sum_c is None:
            sum_c, sum_term = m, term
        else:
            sum_c = g.vmath(f"Moving Sum {j}", "ADD", sum_c, m, col=col + 5, row=r0)
            sum_term = g.vmath(f"Moving Sum Term {j}", "ADD", sum_term, term, col=col + 5,
                               row=r0 + 0.6)
    return sum_c, sum_term


def combine_extras(g, *makers):
    """One ``extra`` for :func:`.terms.spectral_step` from several (None: absent): their
    colours and terms summed; None when there are none."""
    makers = [m for m in makers if m is not None]
    if not makers:
        return None

    def extra():
        c = term = None
        for k, make in enumerate(makers):
            ck, tk = make()
            if c is None:
                c, term = ck, tk
            else:
                c = g.vmath(f"Extra Sum {k}", "ADD", c, ck, col=8.5, row=1.4 + 0.3 * k)
                term = g.vmath(f"Extra Sum Term {k}", "ADD", term, tk, col=8.5, row=2.0 + 0.3 * k)
        return c, term

    return extra


def lut_lookups(g, n_basis, doppler, doppler_total=None):
    """Where the pixel's D falls on the Doppler LUT, and the LUT's rows read there.

    One :func:`.subgroups.lut_position` of ``doppler`` (D_obs) and the packed LUT's rows read
    once at it (:class:`.subgroups.PackedRows`); with ``doppler_total`` (D_obs·D_e, moving
    objects: :func:`emitter_doppler_factor`) a second position and read for the moving parts
    and the varying light.

    Parameters
    ----------
    g : Graph
        The group being built; it needs the inputs of :func:`.panels.lut_panel`.
    n_basis : int
    doppler, doppler_total : bpy.types.NodeSocket
        D_obs, and the total D (None: nothing moves).

    Returns
    -------
    tuple
        ``(at_obs, at_total)``, each ``(log_d, ln_d, row_value)``: ln D clamped to the LUT's
        range, ln D unclamped, and ``row_value(index, col, row, label)`` → LUT row
        ``index`` (:func:`spectral_step`'s); ``at_total`` is ``at_obs`` without
        ``doppler_total``.
    """
    g.frame("Frame LUT Position", "Where D falls on the LUT's ln D grid", -9, 1.2)
    gil = g.group_input("Group Input LUT", -9, 1.2)
    places = [("", doppler, 1.2, 0.6)]
    if doppler_total is not None:  # the moving parts' and the varying light's D: D_obs · D_e
        places.append((" Total", doppler_total, 2.4, -8.0))
    found = []
    for suffix, d, r, _ in places:
        with g.scope(f"LUT Position{suffix}", -8, r):
            u, log_d, ln_d = lut_position(g, gil["LUT"], d, gil["LUT log D min"],
                                          gil["LUT log D max"])
        found.append((log_d, ln_d, lut_uv(g, u, f"LUT Row UV{suffix}", 0, r)))
    g.end_frame()
    result = []
    for (suffix, _, _, rows_row), (log_d, ln_d, uv) in zip(places, found):
        rows = PackedRows(g, gil["LUT"], uv, lut_layout(2 * n_basis), f"LUT{suffix}", 5,
                          rows_row)
        result.append((log_d, ln_d, lambda index, col, r, label, rows=rows:
                       rows.value(index, label)))
    return result[0], result[-1]
