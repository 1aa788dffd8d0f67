# SPDX-License-Identifier: GPL-3.0-or-later
"""Capturing emission whose Blackbody temperature is driven: per-pixel temperature and colour.

:mod:`.scene_analysis` lists the materials whose Blackbody *Temperature* is driven by anything
(texture, attribute, Map Range, math, driver) as :attr:`.BasisPlan.varying_materials`; their
objects get the pseudo-temperature :data:`.scene_analysis.VARYING`.  For the capture
(:class:`.capture.CaptureSession`) every such material gets temporary nodes, all removed again
by the session's :class:`.scene_state.Changes`:

* two value AOVs written at the first camera hit: ``starbow_lnT`` = ln T (the Blackbody's own
  Temperature input, through a Math node) and ``starbow_vmask`` = 1, so that
  ``ln T = starbow_lnT / starbow_vmask`` is the coverage-weighted ln T of the material in the
  pixel, antialiased edges included;
* **Cycles**: every emission node it feeds gets its strength multiplied by
  ``s · IsCameraRay + (1 − s)(1 − IsCameraRay)``, ``s`` an object property (:data:`SWITCH`)
  of every object using the material.  The objects of the varying materials share one light
  group (``starbow_Tvar``).  The ordinary renders of a view run with ``s = 0``: the group
  holds exactly the light of the varying emitters that reached the camera via other surfaces
  (*bounced*; light sampling evaluates emission with no camera flag, measured); one extra render
  per view with ``s = 1`` gives the group's light seen directly (*direct*, with every
  weight Cycles applies: mix factors, alpha, coat).  Light is linear in the emission, so the
  ordinary image is the first render's Combined plus the extra render's group: the channels
  still add up.  Cost: one more render per view (``benchmarks/bench_vartemp_capture.py``).
* **Eevee** (no light groups): the Emission pass is split by the emission masks as for every
  material (:mod:`.basis_split`); the varying materials' share is the direct light; what they light
  up (bounced) lands in the default basis, as all of Eevee's bounced light.

The direct light is stored with ``A = Y(c) ln T`` (:mod:`..core.vartemp`).  For the bounced
light (Cycles), :func:`.basis_split.separate_varying` bakes every varying emitter's ln T per face
(:func:`bake_log_temperature`) and cuts its faces into temperature bins of at most
:data:`BIN_LOG_WIDTH` (:func:`bin_edges`), one light group each; each bin's bounced light
becomes a basis at the luminance-weighted geometric mean temperature of the directly seen
varying light in its range (:func:`bin_temperature`; an existing basis when one is within 2 %),
and what could not be cut (instanced, linked, other geometry types) a basis at the mean of all
of it (:func:`bounce_temperature`).  The warning names the objects and the error that remains
(:func:`..core.vartemp.nearest_basis_error` on the map's own temperatures, worst bin).
"""

from __future__ import annotations

import math

import numpy as np

from ..core import vartemp
from .scene_analysis import VARYING, basis_name
from . import scene_state

__all__ = ["VaryingCapture", "bounce_temperature", "place_bounce", "LNT_AOV", "MASK_AOV",
           "SWITCH", "MERGE_TOLERANCE"]

LNT_AOV = "starbow_lnT"
#: Object property read by the varying materials' switch (0: bounced light, 1: direct).
SWITCH = "starbow_direct"
MASK_AOV = "starbow_vmask"
_PREFIX = "starbow_"
#: The bounced light joins an existing basis whose temperature is within this ratio (ln).
MERGE_TOLERANCE = 0.02
#: Bounced light below this share of the varying emitters' light in the map needs no warning.
WARN_SHARE = 1e-3


def _log_of(tree, log, temperature):
    """Make the Math node ``log`` compute ln of the ``temperature`` socket's value (what feeds
    it, or its own value); returns ``log``."""
    log.operation = "LOGARITHM"
    log.inputs[1].default_value = math.e
    src = _source(tree, temperature)
    if src is not None:
        tree.links.new(src, log.inputs[0])
    else:
        log.inputs[0].default_value = temperature.default_value
    return log


def _source(tree, socket):
    """The output socket linked into ``socket``, or None."""
    for lk in socket.links:
        if lk.is_valid and not lk.is_muted:
            return lk.from_socket
    return None


class VaryingCapture:
    """The temporary set-up of the varying materials for one capture session.

    Parameters
    ----------
    changes : scene_state.Changes
    vl : bpy.types.ViewLayer
    plan : BasisPlan
    engine : str
    warnings : list
        Lines are appended here (linked materials that cannot be changed).
    """

    def __init__(self, changes, vl, plan, engine, warnings):
        import bpy  # lazy: the module's pure helpers (bounce_temperature, ...) need no bpy

        self.engine = engine
        self.switched = []  # objects carrying the SWITCH property
        self.lnt_aov = self.mask_aov = None
        self.materials = []
        self.objects = sorted(e.name for e in plan.emitters
                              if e.temperature == VARYING and e.kind == "OBJECT")
        existing = {a.name for a in vl.aovs}
        names = []
        for wanted in (LNT_AOV, MASK_AOV):
            name = scene_state.unique_name(existing, wanted)
            existing.add(name)
            aov = vl.aovs.add()
            aov.name, aov.type = name, "VALUE"
            name = aov.name
            changes.push(lambda vl=vl, name=name: vl.aovs.remove(
                next(a for a in vl.aovs if a.name == name)))
            names.append(name)
        self.lnt_aov, self.mask_aov = names
        skipped = []
        for mat_name, info in plan.varying_materials.items():
            mat = bpy.data.materials.get(mat_name)
            if mat is None or mat.node_tree is None:
                continue
            if mat.library is not None:
                skipped.append(mat_name)
                continue
            self._prepare(changes, mat.node_tree, info)
            self.materials.append(mat_name)
        if skipped:
            warnings.append(f"linked materials with a driven Blackbody temperature cannot be "
                            f"prepared: {', '.join(skipped[:5])}; their light seen directly "
                            "is shifted as their bounced light")
        if engine == "CYCLES":
            mats = set(self.materials)
            for ob in bpy.data.objects:
                if ob.library is None and any(sl.material is not None
                                              and sl.material.name in mats
                                              for sl in ob.material_slots):
                    self._tag(changes, ob)
        self.apply("bounce")

    def _tag(self, changes, ob):
        had = SWITCH in ob.keys()
        old = ob.get(SWITCH)

        def restore(ob=ob):
            if had:
                ob[SWITCH] = old
            elif SWITCH in ob.keys():
                del ob[SWITCH]
        changes.push(restore)
        ob[SWITCH] = 0.0
        self.switched.append(ob)

    def _new(self, changes, tree, idname, name):
        node = tree.nodes.new(idname)
        node.name = node.label = _PREFIX + name
        changes.push(lambda tree=tree, node=node: tree.nodes.remove(node))
        return node

    def _prepare(self, changes, tree, info):
        bb = tree.nodes[info.blackbody]
        temp_in = bb.inputs["Temperature"]
        log = _log_of(tree, self._new(changes, tree, "ShaderNodeMath", "lnT"), temp_in)
        out_t = self._new(changes, tree, "ShaderNodeOutputAOV", "lnT_aov")
        out_t.aov_name = self.lnt_aov
        tree.links.new(log.outputs[0], out_t.inputs["Value"])
        out_m = self._new(changes, tree, "ShaderNodeOutputAOV", "vmask_aov")
        out_m.aov_name = self.mask_aov
        out_m.inputs["Value"].default_value = 1.0
        if self.engine != "CYCLES":
            return
        # sel = s·IsCameraRay + (1 − s)(1 − IsCameraRay), s = the object's property SWITCH
        # (0: bounce, 1: direct): an object property, so that switching between the renders
        # of a view changes no node of the material.
        path = self._new(changes, tree, "ShaderNodeLightPath", "light_path")
        attr = self._new(changes, tree, "ShaderNodeAttribute", "switch")
        attr.attribute_type = "OBJECT"
        attr.attribute_name = SWITCH
        slope = self._new(changes, tree, "ShaderNodeMath", "switch_slope")
        slope.operation = "MULTIPLY_ADD"  # 2 s − 1
        tree.links.new(attr.outputs["Fac"], slope.inputs[0])
        slope.inputs[1].default_value, slope.inputs[2].default_value = 2.0, -1.0
        offset = self._new(changes, tree, "ShaderNodeMath", "switch_offset")
        offset.operation = "SUBTRACT"  # 1 − s
        offset.inputs[0].default_value = 1.0
        tree.links.new(attr.outputs["Fac"], offset.inputs[1])
        sel = self._new(changes, tree, "ShaderNodeMath", "camera_select")
        sel.operation = "MULTIPLY_ADD"
        tree.links.new(path.outputs["Is Camera Ray"], sel.inputs[0])
        tree.links.new(slope.outputs[0], sel.inputs[1])
        tree.links.new(offset.outputs[0], sel.inputs[2])
        for node_name, ident in info.emissions:
            sock = next(s for s in tree.nodes[node_name].inputs if s.identifier == ident)
            mul = self._new(changes, tree, "ShaderNodeMath", "strength_" + node_name[:40])
            mul.operation = "MULTIPLY"
            src = _source(tree, sock)
            old = sock.default_value
            if src is not None:
                tree.links.new(src, mul.inputs[0])
            else:
                mul.inputs[0].default_value = old
            tree.links.new(sel.outputs[0], mul.inputs[1])
            tree.links.new(mul.outputs[0], sock)

            def restore(tree=tree, sock=sock, src=src, old=old):
                for lk in list(sock.links):
                    tree.links.remove(lk)
                sock.default_value = old
                if src is not None:
                    tree.links.new(src, sock)
            changes.push(restore)

    @property
    def aov_names(self):
        return [self.lnt_aov, self.mask_aov]

    def apply(self, mode):
        """``'bounce'``: the varying emission only for rays other than camera rays; ``'direct'``:
        only for camera rays (Cycles; Eevee has nothing to switch)."""
        value = {"bounce": 0.0, "direct": 1.0}[mode]
        for ob in self.switched:
            ob[SWITCH] = value
            ob.update_tag()

    @staticmethod
    def weighted_log_t(colour, lnt, mask, luminance):
        """``A = Y(c) · lnT/mask`` (0 where the mask is 0), shape ``colour.shape[:-1] + (1,)``."""
        m = mask[..., 0]
        ok = m > 1e-6
        lt = np.where(ok, lnt[..., 0] / np.where(ok, m, 1.0), 0.0)
        return (colour @ luminance * lt)[..., None].astype(np.float32)

    def bounce_warning(self, placed, direct, weighted, luminance, t_range):
        """The warning for the bounced light, or None when it is negligible.

        ``placed``: ``(basis temperature, (ln T low, high) or None, light)`` per group of
        bounced light.  The error is estimated per group with
        :func:`..core.vartemp.nearest_basis_error` for the temperatures seen directly in its
        range (a stand-in for those of its bounced light), at β = 0.3 and 0.9 over every
        direction; the worst group is reported.
        """
        yb = sum(float(np.abs(light @ luminance).sum()) for _, _, light in placed)
        yd = float(np.abs(direct @ luminance).sum())
        share = yb / (yb + yd) if yb + yd > 0 else 0.0
        if share < WARN_SHARE:
            return None
        y = direct @ luminance
        ok = y > 0
        lt = weighted[..., 0][ok] / y[ok] if ok.any() else np.zeros(0)
        yw = y[ok]
        worst = {0.3: (0.0, 0.0), 0.9: (0.0, 0.0)}
        for t_b, rng, light in placed:
            if float(np.abs(light @ luminance).sum()) < WARN_SHARE * (yb + yd):
                continue
            sel = np.ones(lt.shape, bool) if rng is None else (lt >= rng[0] - 1e-6) & (
                lt <= rng[1] + 1e-6)
            if not sel.any():
                continue
            hist, edges = np.histogram(lt[sel], bins=16, weights=yw[sel])
            centres = np.exp(0.5 * (edges[1:] + edges[:-1]))
            keep = hist > 0
            for beta in worst:
                g = 1 / math.sqrt(1 - beta * beta)
                d = g * (1 - beta * np.linspace(-1, 1, 41))
                duv, dy = vartemp.nearest_basis_error(centres[keep], hist[keep], t_b, d,
                                                      lut_size=257)
                worst[beta] = (max(worst[beta][0], float(duv.max())),
                               max(worst[beta][1], float(np.abs(dy).max())))
        errs = [f"Δu'v' ≤ {u:.3f}, luminance ≤ {e:.0%} at β = {b}" for b, (u, e) in
                worst.items() if u > 0]
        names = ", ".join(repr(n) for n in self.objects[:5]) or "the varying emitters"
        rng = (f" ({t_range[0]:.0f}–{t_range[1]:.0f} K seen)" if t_range is not None else "")
        bases = sorted({t for t, _, light in placed if np.any(light)})
        how = (f"as one basis {basis_name(bases[0])}" if len(bases) == 1 else
               f"split by temperature into {len(bases)} bases "
               f"({', '.join(basis_name(t) for t in bases)})")
        return (f"{names}: driven Blackbody temperature{rng}; the light seen directly is "
                f"shifted by each pixel's own temperature, the light they send via other "
                f"surfaces ({share:.0%} of theirs in this map) {how}"
                + (f" ({'; '.join(errs)} on this map's temperatures)" if errs else ""))


def bin_temperature(direct, weighted, luminance, lo, hi):
    """The basis temperature of a bin [lo, hi] of ln T: the luminance-weighted geometric mean of
    the directly seen varying light in it, else the bin's geometric centre (rounded to 1 K)."""
    y = direct @ luminance
    ok = y > 0
    lt = np.where(ok, weighted[..., 0] / np.where(ok, y, 1.0), np.nan)
    sel = ok & (lt >= lo - 1e-6) & (lt <= hi + 1e-6)
    mean = float((lt[sel] * y[sel]).sum() / y[sel].sum()) if sel.any() else 0.5 * (lo + hi)
    from ..core import lut  # lazy: only where a map has varying light
    return float(round(min(max(math.exp(mean), lut.T_MIN), lut.T_MAX)))


#: Largest temperature ratio of one bin of bounced light (ln √2: Δu'v' ≲ 0.002 at β = 0.3 for
#: light spread evenly in ln T over a bin, ``benchmarks/bench_vartemp.py``).
BIN_LOG_WIDTH = 0.5 * math.log(2.0)
#: At most this many bins (each is one more basis channel).
MAX_BINS = 6


def bin_edges(log_t, width=BIN_LOG_WIDTH, max_bins=MAX_BINS):
    """Edges in ln T of the bins that split ``log_t`` (face temperatures) into ranges of at
    most ``width`` (at most ``max_bins`` bins, then wider); ``None`` when ``log_t`` is empty."""
    lt = np.asarray(log_t, dtype=np.float64)
    lt = lt[np.isfinite(lt)]
    if lt.size == 0:
        return None
    lo, hi = float(lt.min()), float(lt.max())
    k = min(max_bins, max(1, math.ceil((hi - lo) / width - 1e-9)))
    return np.linspace(lo, hi, k + 1)


def bake_log_temperature(scene, vl, ob_eval, blackbodies):
    """ln T of every face of ``ob_eval`` (its evaluated mesh), baked by Cycles.

    ``blackbodies``: material name → Blackbody node name (:class:`.VaryingEmission`).  A
    temporary copy of the mesh gets temporary copies of those materials whose surface is an
    Emission of ln(Temperature), baked (``EMIT``) into a corner colour attribute, averaged per
    face; faces of other materials get NaN.  Everything temporary is removed again.

    Returns
    -------
    numpy.ndarray or None
        ``(n_faces,)`` float64, or None when the bake fails.
    """
    import bpy  # lazy: the module's pure helpers need no bpy

    depsgraph = vl.depsgraph
    mesh = bpy.data.meshes.new_from_object(ob_eval, preserve_all_data_layers=True,
                                           depsgraph=depsgraph)
    temp_ob = None
    copies = []
    selected = [o for o in vl.objects if o.select_get(view_layer=vl)]
    active = vl.objects.active
    try:
        attr = mesh.color_attributes.new(_PREFIX + "lnT", "FLOAT_COLOR", "CORNER")
        mesh.color_attributes.active_color = attr
        mats = list(mesh.materials)
        var_slots = []
        for i, mat in enumerate(mats):
            if mat is None or mat.name not in blackbodies:
                continue
            copy = mat.copy()
            copies.append(copy)
            nt = copy.node_tree
            sock = nt.nodes[blackbodies[mat.name]].inputs["Temperature"]
            log = _log_of(nt, nt.nodes.new("ShaderNodeMath"), sock)
            em = nt.nodes.new("ShaderNodeEmission")
            nt.links.new(log.outputs[0], em.inputs["Color"])
            em.inputs["Strength"].default_value = 1.0
            out = nt.nodes.new("ShaderNodeOutputMaterial")
            out.target = "ALL"
            nt.links.new(em.outputs[0], out.inputs["Surface"])
            for n in nt.nodes:
                if n.bl_idname == "ShaderNodeOutputMaterial":
                    n.is_active_output = n == out
            mesh.materials[i] = copy
            var_slots.append(i)
        if not var_slots:
            return None
        temp_ob = bpy.data.objects.new(_PREFIX + "bake", mesh)
        temp_ob.matrix_world = ob_eval.matrix_world.copy()
        scene.collection.objects.link(temp_ob)
        for o in selected:
            o.select_set(False, view_layer=vl)
        temp_ob.select_set(True, view_layer=vl)
        vl.objects.active = temp_ob
        old_target = scene.render.bake.target
        scene.render.bake.target = "VERTEX_COLORS"
        try:
            with bpy.context.temp_override(scene=scene, view_layer=vl, active_object=temp_ob,
                                           object=temp_ob, selected_objects=[temp_ob],
                                           selected_editable_objects=[temp_ob]):
                result = bpy.ops.object.bake(type="EMIT", target="VERTEX_COLORS")
        finally:
            scene.render.bake.target = old_target
        if "FINISHED" not in result:
            return None
        n_faces = len(mesh.polygons)
        colours = np.empty(4 * len(mesh.loops), np.float32)
        attr.data.foreach_get("color", colours)
        start = np.empty(n_faces, np.int32)
        total = np.empty(n_faces, np.int32)
        index = np.empty(n_faces, np.int32)
        mesh.polygons.foreach_get("loop_start", start)
        mesh.polygons.foreach_get("loop_total", total)
        mesh.polygons.foreach_get("material_index", index)
        lt = np.add.reduceat(colours.reshape(-1, 4)[:, 0].astype(np.float64), start) / total
        return np.where(np.isin(index, var_slots), lt, np.nan)
    except (RuntimeError, ValueError, TypeError):
        return None
    finally:
        if temp_ob is not None:
            bpy.data.objects.remove(temp_ob)
        for o in selected:
            if o.name in vl.objects:
                o.select_set(True, view_layer=vl)
        vl.objects.active = active
        bpy.data.meshes.remove(mesh)
        for c in copies:
            bpy.data.materials.remove(c)


def bounce_temperature(direct, weighted, luminance, default):
    """The luminance-weighted geometric mean temperature of the directly seen varying light.

    ``exp(Σ A / Σ Y(c))``, clamped to [T_MIN, T_MAX] and rounded to 1 K; ``default`` when no
    varying light is seen directly.  Also returns the (min, max) temperature seen (or None).
    """
    from ..core import lut  # lazy: only where a map has varying light

    y = direct @ luminance
    ok = y > 0
    if not ok.any() or float(y[ok].sum()) <= 0:
        return float(default), None
    lt = weighted[..., 0][ok] / y[ok]
    mean = float((weighted[..., 0][ok]).sum() / y[ok].sum())
    t = float(round(min(max(math.exp(mean), lut.T_MIN), lut.T_MAX)))
    w = y[ok] / y[ok].sum()
    order = np.argsort(lt)
    cdf = np.cumsum(w[order])
    lo = float(np.exp(lt[order][np.searchsorted(cdf, 0.005)]))
    hi = float(np.exp(lt[order][min(np.searchsorted(cdf, 0.995), lt.size - 1)]))
    return t, (lo, hi)


def place_bounce(temps, parts, bounce, t_eff, total_y, luminance):
    """Add the bounced light to the basis within :data:`MERGE_TOLERANCE` of ``t_eff`` (or a new
    one; or, when it is negligible, to the nearest existing one).  Returns ``(temps, parts)``."""
    temps, parts = list(temps), list(parts)
    yb = float(np.abs(bounce @ luminance).max()) if bounce.size else 0.0
    if temps:
        k = int(np.argmin([abs(math.log(t / t_eff)) for t in temps]))
        if abs(math.log(temps[k] / t_eff)) <= MERGE_TOLERANCE or yb <= 1e-7 * total_y:
            parts[k] = parts[k] + bounce
            return temps, parts
    k = int(np.searchsorted(temps, t_eff))
    temps.insert(k, float(t_eff))
    parts.insert(k, bounce.astype(np.float32))
    return temps, parts
