# SPDX-License-Identifier: GPL-3.0-or-later
"""The separation of light into Planck basis channels, under every capture (:mod:`.capture`).

A :class:`.capture.CaptureSession` sets the scene up with the functions here before it renders
(light groups, temporary per-basis parts, AOV masks, emission switches, all recorded in its
:class:`.scene_state.Changes`), and splits each rendered or resampled pass stack into basis
channels with them afterwards (:func:`close_light_groups`, :func:`split_eevee`).

How the basis channels are made
-------------------------------
**Cycles** (exact, bounces included): one light group per basis temperature
(``starbow_T5900``...) holding the objects, lights and the world of that basis
(:mod:`.scene_analysis`), plus one for everything else (:func:`setup_lightgroups`).  Light
groups are per object, so :func:`separate_emitters` first replaces every object whose slots
emit at several temperatures by temporary per-basis parts (its faces partitioned), and renders
each view once per basis of a material that mixes blackbody emissions (:class:`BasisRenders`):
every constant-temperature emitter lands in its own basis, bounced light included.  Light
groups sum to the noisy combined pass exactly (measured: max |Σ − combined| = 5e-7 at values
≈ 9); with denoising on the denoised ``Combined`` differs from that sum, and the difference is
given to the bases in proportion to their share of each pixel (luminance-weighted), so
``Σ c_j = combined`` always holds (:func:`close_light_groups`).  The relative size of what had
to be redistributed is :attr:`.RadianceMap.residual`.

**Eevee** (Blender 5.0 Eevee has no light-group passes: ``view_layer.lightgroups`` is ignored):
first-hit emission only.  Every emitting material gets a temporary AOV Output writing 1.0 into
the value AOV ``starbow_T<K>`` of its basis (:func:`setup_aovs`); the Emission pass is split
between bases in proportion to these masks (exact wherever one emitting material covers the
pixel, since both are filtered alike), a blackbody World's Environment pass goes to its basis,
and the **default basis is the remainder** ``combined − Σ others`` (:func:`split_eevee`).  What
is lost: light that *bounced* (emitters and lights illuminating other surfaces, reflections of
emitters), light from lights (Eevee lights are never seen directly) and volume emission all
land in the default basis, so their Doppler colour is computed as the default temperature's.
An Eevee map therefore has a channel per emitting material's temperature, the World's, and the
default; a temperature only lights have gets none (a warning names those lights).  A material
that mixes blackbody emissions (:attr:`.BasisPlan.separable_materials`, :func:`eevee_mixed`)
writes no mask: each view is rendered again with its emission switched off and once per basis
but the last with only that basis's emission on (:class:`EeveeBasisRenders`), and the
differences of the Emission passes are its first-hit emission per basis, exactly (the Emission
pass is linear in the emission).

**Driven Blackbody temperatures** (:mod:`.varying`): the varying emitters' light seen directly
gets its own channel with each pixel's temperature (``RadianceMap.varying``), from one extra
render per view in Cycles; their bounced light is split by temperature into a few basis
channels (:func:`separate_varying`).
"""

from __future__ import annotations

import bmesh
import bpy
import numpy as np

from . import scene_state, varying
from .scene_analysis import VARYING, basis_name

__all__ = [
    "setup_lightgroups",
    "separate_emitters",
    "separate_varying",
    "BasisRenders",
    "eevee_mixed",
    "EeveeBasisRenders",
    "setup_aovs",
    "close_light_groups",
    "split_eevee",
]

#: The name prefix of every temporary light group, AOV, part and node the separation adds.
_PREFIX = "starbow_"


# --------------------------------------------------------------------------------------------
# Cycles: light groups, per-basis parts and renders
# --------------------------------------------------------------------------------------------

def setup_lightgroups(changes, scene, vl, plan, temps, default, warnings):
    """Cycles: one light group per basis (+ one for the rest); returns ``({T: pass name},
    renders)``, ``renders`` the :class:`BasisRenders` of :func:`separate_emitters`."""
    existing = {lg.name for lg in vl.lightgroups}
    groups = {}
    for t in (list(temps) + ([default] if default not in temps else [])
              + ([VARYING] if plan.has_varying else [])):
        name = _PREFIX + basis_name(t)
        if name not in existing:
            lg = vl.lightgroups.add(name=name)
            name = lg.name
            changes.push(lambda vl=vl, name=name: vl.lightgroups.remove(vl.lightgroups[name]))
        groups[t] = name
    skipped = []
    for ob in bpy.data.objects:
        t = plan.object_temperature(ob.name)
        group = groups[t if t is not None else default]
        if ob.library is not None or not ob.is_editable:
            if t is not None:
                skipped.append(ob.name)
            continue
        changes.set(ob, "lightgroup", group)
    if scene.world is not None:
        t = plan.world_temperature
        if scene.world.library is None:
            changes.set(scene.world, "lightgroup", groups[t if t is not None else default])
        elif t is not None:
            skipped.append(scene.world.name)
    if skipped:
        warnings.append(f"linked data cannot join a light group: {', '.join(skipped[:5])}"
                        f"{'...' if len(skipped) > 5 else ''}; its light is shared out "
                        "among the bases as part of the residual")
    renders = separate_emitters(changes, scene, vl, plan, groups, warnings)
    return {t: f"Combined_{name}" for t, name in groups.items()}, renders


_CONVERTIBLE = {"MESH", "CURVE", "SURFACE", "FONT", "META"}
#: Object settings a temporary part copies from the object it stands in for.
_PART_SETTINGS = ("visible_camera", "visible_diffuse", "visible_glossy", "visible_transmission",
                  "visible_volume_scatter", "visible_shadow", "is_holdout", "is_shadow_catcher",
                  "pass_index", "color")


def _wrong_share(shares, t):
    return 1.0 - shares.get(t, 0.0)


def _split_mesh(mesh, keep, faces=None):
    """A copy of ``mesh`` with only the faces whose material index is in ``keep`` (and, when
    ``faces`` is given, a boolean per face, only those where it is True).

    The corner normals of the whole mesh are kept as custom normals, so smooth shading along
    the cut is the uncut object's.
    """
    part = mesh.copy()
    n_corners = len(mesh.loops)
    normals = np.empty(3 * n_corners, np.float32)
    mesh.corner_normals.foreach_get("vector", normals)
    attr = part.attributes.new(_PREFIX + "n", "FLOAT_VECTOR", "CORNER")
    attr.data.foreach_set("vector", normals)
    bm = bmesh.new()
    try:
        bm.from_mesh(part)
        bm.faces.ensure_lookup_table()
        bmesh.ops.delete(bm, geom=[f for f in bm.faces if f.material_index not in keep
                                   or (faces is not None and not faces[f.index])],
                         context="FACES")
        bm.to_mesh(part)
    finally:
        bm.free()
    attr = part.attributes[_PREFIX + "n"]
    kept = np.empty(3 * len(part.loops), np.float32)
    attr.data.foreach_get("vector", kept)
    part.attributes.remove(attr)
    part.normals_split_custom_set(kept.reshape(-1, 3).tolist())
    return part


def _add_part(changes, scene, ob, ob_eval, mesh, name):
    part = bpy.data.objects.new(name, mesh)
    changes.push(lambda part=part: bpy.data.objects.remove(part))
    part.matrix_world = ob_eval.matrix_world.copy()
    for attr in _PART_SETTINGS:
        setattr(part, attr, getattr(ob, attr))
    for key in ob.keys():  # its custom properties (materials' Object attributes read them)
        part[key] = ob[key]
    scene.collection.objects.link(part)
    return part


def _unsplit_material_warning(plan, m, why):
    """The warning for a material mixing bases that cannot be split (``why``: what it is)."""
    bases = plan.material_bases[m]
    dom = plan.material_temperatures[m]
    share = 1.0 - bases[dom] / sum(bases.values())
    return (f"material {m!r} mixes temperatures but {why}: all of its emission is "
            f"Doppler-shifted as {basis_name(dom)}, {share:.0%} of it (by strength) at the "
            "wrong temperature")


def separate_emitters(changes, scene, vl, plan, groups, warnings):
    """Cycles: make every basis of a multi-temperature object reach its own light group.

    Light groups are per object.  An object whose material slots emit at several
    temperatures is replaced, for the capture, by one temporary object per basis holding the
    faces of that basis's slots (the evaluated mesh, modifiers applied, its corner normals
    kept): the same surfaces, partitioned, so every light path is the uncut scene's.  A
    material that itself mixes bases (:attr:`.BasisPlan.separable_materials`) is rendered once
    per basis with the other bases' emission switched off (:class:`BasisRenders`).  What
    cannot be separated (instanced or linked objects, other geometry types) keeps the
    dominant basis, with a warning naming it and the share of its light at the wrong
    temperature.

    Returns
    -------
    BasisRenders
    """
    depsgraph = vl.depsgraph
    depsgraph.update()
    emitters = [e for e in plan.emitters if e.kind == "OBJECT"]

    def can_change(e, split):
        ob = bpy.data.objects.get(e.name)
        if ob is None or ob.library is not None or not ob.is_editable or e.instanced:
            return False
        return not split or ob.type in _CONVERTIBLE

    usable = {}
    for m, split in plan.separable_materials.items():
        users = [e for e in emitters if m in e.materials]
        bad = [e.name for e in users if not can_change(e, len(e.materials) > 1)]
        mat = bpy.data.materials.get(m)
        if bad or mat is None or mat.library is not None:
            warnings.append(_unsplit_material_warning(
                plan, m, f"is used by instanced or linked objects "
                         f"({', '.join(bad[:3]) or 'linked material'})"))
            continue
        usable[m] = split

    def key(mat):
        if mat is None or mat.name not in plan.material_bases:
            return None
        if mat.name in usable:
            return tuple(sorted(usable[mat.name]))
        return (plan.material_temperatures[mat.name],)

    multi = []  # (object, temperatures) rendered once per basis
    for e in emitters:
        if not e.mixed:
            continue
        ob = bpy.data.objects[e.name]
        ob_eval = ob.evaluated_get(depsgraph)
        slots = {}
        for i, slot in enumerate(ob_eval.material_slots):
            k = key(slot.material)
            slots.setdefault(k, []).append(i)
        keys = sorted(k for k in slots if k is not None)
        if len(keys) <= 1:
            if keys and len(keys[0]) > 1:
                multi.append((ob, keys[0]))
            continue
        if not can_change(e, True):
            why = ("an instance" if e.instanced else
                   "linked" if ob.library is not None or not ob.is_editable else
                   f"a {ob.type.lower()}")
            warnings.append(f"object {e.name!r} has materials at several temperatures "
                            f"({', '.join(basis_name(t) for t in sorted(e.shares))}) and is "
                            f"{why}, which Starbow cannot split: all of its light goes to "
                            f"{basis_name(e.temperature)}, "
                            f"{_wrong_share(e.shares, e.temperature):.0%} of it (by strength "
                            f"and area) Doppler-shifted at the wrong temperature")
            continue
        mesh = bpy.data.meshes.new_from_object(ob_eval, preserve_all_data_layers=True,
                                               depsgraph=depsgraph)
        try:
            for n, k in enumerate(keys):
                keep = set(slots[k]) | (set(slots.get(None, ())) if n == 0 else set())
                part_mesh = _split_mesh(mesh, keep)
                changes.push(lambda m=part_mesh: bpy.data.meshes.remove(m))
                part = _add_part(changes, scene, ob, ob_eval, part_mesh,
                                 f"{_PREFIX}{ob.name}_{n}")
                if len(k) == 1:
                    part.lightgroup = groups[k[0]]
                else:
                    multi.append((part, k))
        finally:
            bpy.data.meshes.remove(mesh)
        changes.set(ob, "hide_render", True)
    return BasisRenders(changes, vl, usable, multi, groups)


def separate_varying(changes, scene, vl, plan, groups, warnings):
    """Cycles: split the varying emitters' faces into temperature bins, one light group each.

    The light of a driven Blackbody that bounced off other surfaces has no per-pixel
    temperature; cut into bins of at most :data:`.varying.BIN_LOG_WIDTH` in ln T (at most
    :data:`.varying.MAX_BINS`), each bin's light becomes a basis of its own temperature
    (:meth:`.capture.CaptureSession.split`).  Each face's ln T is baked by Cycles
    (:func:`.varying.bake_log_temperature`); every object in the varying light group that can
    be cut (a mesh, curve, text or metaball, not instanced, not linked) is replaced by one
    temporary part per bin, as :func:`separate_emitters` does per material.  What cannot be cut
    stays in the varying group (one basis for its bounced light).

    Returns
    -------
    list of (str, float, float)
        ``(light group name, ln T low, ln T high)`` per bin; empty when one bin suffices.
    """
    depsgraph = vl.depsgraph
    depsgraph.update()
    blackbodies = {m: v.blackbody for m, v in plan.varying_materials.items()}
    group = groups[VARYING]
    instanced = {e.name for e in plan.emitters if e.instanced}
    obs = [ob for ob in scene.objects
           if ob.lightgroup == group and not ob.hide_render and ob.type in _CONVERTIBLE
           and ob.library is None and ob.is_editable and ob.name not in instanced]
    if not obs or not blackbodies:
        return []
    old_samples = scene.cycles.samples
    scene.cycles.samples = 1  # emission is evaluated at the bake points: one sample is exact
    try:
        baked = [(ob, varying.bake_log_temperature(scene, vl, ob.evaluated_get(depsgraph),
                                                   blackbodies)) for ob in obs]
    finally:
        scene.cycles.samples = old_samples
    failed = [ob.name for ob, lt in baked if lt is None]
    if failed:
        warnings.append(f"the temperature of {', '.join(failed[:3])} could not be baked: its "
                        "bounced light is shifted as one basis")
    baked = [(ob, lt) for ob, lt in baked if lt is not None]
    edges = varying.bin_edges(np.concatenate([lt for _, lt in baked]) if baked else [])
    if edges is None or len(edges) <= 2:
        return []
    n_bins = len(edges) - 1
    existing = {lg.name for lg in vl.lightgroups}
    bins = []
    for k in range(n_bins):
        name = scene_state.unique_name(existing, f"{_PREFIX}Tvar{k}")
        existing.add(name)
        lg = vl.lightgroups.add(name=name)
        changes.push(lambda name=lg.name: vl.lightgroups.remove(vl.lightgroups[name]))
        bins.append((lg.name, float(edges[k]), float(edges[k + 1])))
    for ob, lt in baked:
        ob_eval = ob.evaluated_get(depsgraph)
        which = np.clip(np.searchsorted(edges, np.nan_to_num(lt, nan=edges[0]), "right") - 1,
                        0, n_bins - 1)
        mesh = bpy.data.meshes.new_from_object(ob_eval, preserve_all_data_layers=True,
                                               depsgraph=depsgraph)
        try:
            keep = set(range(max(1, len(mesh.materials))))
            for k in range(n_bins):
                mask = which == k
                if not mask.any():
                    continue
                part_mesh = _split_mesh(mesh, keep, mask)
                changes.push(lambda m=part_mesh: bpy.data.meshes.remove(m))
                part = _add_part(changes, scene, ob, ob_eval, part_mesh,
                                 f"{_PREFIX}{ob.name}_T{k}")
                part.lightgroup = bins[k][0]
        finally:
            bpy.data.meshes.remove(mesh)
        changes.set(ob, "hide_render", True)
    return bins


class BasisRenders:
    """The renders one view needs when materials mix bases: one per basis of such a material.

    Every object whose material mixes the bases ``(T_0, T_1, ...)`` joins a light group of its
    own for that combination.  Render ``r`` keeps, in every such material, only the emission
    of its basis ``T_r`` (the other emission nodes' strength inputs are set to 0 and
    unlinked), so that group holds exactly basis ``T_r``'s light, bounces included, while
    everything else is as in render 0.  Light is linear in the emission, so basis ``T_j`` is
    render 0's light group of ``T_j`` plus the combination groups of every render whose basis
    is ``T_j``, and render 0's combined plus the later renders' combination groups is the
    ordinary render.  (Light groups are fixed for all renders of a view: Cycles' persistent
    data keeps an object's light group from one render to the next, measured in 5.0.1.)
    """

    def __init__(self, changes, vl, materials, multi, groups):
        self.count = max([len(k) for _, k in multi], default=1)
        self.groups = groups
        self.switches = []  # (material bases in order, {t: [(tree, socket, default, links)]})
        self.combos = []  # (pass name, bases in order)
        if self.count <= 1:
            return
        existing = {lg.name for lg in vl.lightgroups}
        by_key = {}
        for ob, k in multi:
            if k not in by_key:
                name = scene_state.unique_name(existing, f"{_PREFIX}mix{len(by_key)}")
                existing.add(name)
                lg = vl.lightgroups.add(name=name)
                changes.push(lambda name=lg.name: vl.lightgroups.remove(vl.lightgroups[name]))
                by_key[k] = lg.name
                self.combos.append((f"Combined_{lg.name}", k))
            changes.set(ob, "lightgroup", by_key[k])
        for name, split in materials.items():
            tree = bpy.data.materials[name].node_tree
            sockets = {}
            for t, nodes in split.items():
                for node_name, ident in nodes:
                    sock = next(s for s in tree.nodes[node_name].inputs
                                if s.identifier == ident)
                    sockets.setdefault(t, []).append(
                        (tree, sock, sock.default_value, [lk.from_socket for lk in sock.links]))
            self.switches.append((tuple(sorted(split)), sockets))
        changes.push(lambda: self.apply(None))

    @property
    def names(self):
        """The extra passes every render of a view reads (the combination groups)."""
        return [name for name, _ in self.combos]

    @staticmethod
    def _switch(tree, sock, default, sources, on):
        if on:
            sock.default_value = default
            for src in sources:
                if not any(lk.from_socket == src for lk in sock.links):
                    tree.links.new(src, sock)
        else:
            for lk in list(sock.links):
                tree.links.remove(lk)
            sock.default_value = 0.0

    def apply(self, r):
        """Set the materials up for render ``r`` (``None``: all emission on, as found)."""
        for temps, sockets in self.switches:
            for t, entries in sockets.items():
                on = r is None or (r < len(temps) and temps[r] == t)
                for entry in entries:
                    self._switch(*entry, on)

    def add(self, img, part, r, temps):
        """Add render ``r``'s combination groups (the last passes of ``part``) to ``img``
        (``Combined`` then one RGB pass per basis of ``temps``)."""
        base = part.shape[-1] - 3 * len(self.combos)
        for n, (_, k) in enumerate(self.combos):
            if r >= len(k):
                continue
            light = part[..., base + 3 * n:base + 3 * n + 3]
            j = 3 + 3 * temps.index(k[r])
            img[..., j:j + 3] += light
            if r > 0:
                img[..., 0:3] += light


# --------------------------------------------------------------------------------------------
# Eevee: emission masks and the mixed materials' extra renders
# --------------------------------------------------------------------------------------------

def eevee_mixed(plan, warnings):
    """Eevee: the materials mixing bases that :class:`EeveeBasisRenders` can switch (not
    linked); a linked one keeps its dominant basis, with a warning."""
    usable = {}
    for m, split in plan.separable_materials.items():
        mat = bpy.data.materials.get(m)
        if mat is None or mat.node_tree is None:
            continue
        if mat.library is not None:
            warnings.append(_unsplit_material_warning(plan, m, "is linked"))
            continue
        usable[m] = split
    return usable


class EeveeBasisRenders:
    """Eevee: the extra renders that split the first-hit emission of materials mixing bases.

    Eevee has no light groups, so what a view needs is only the emission seen directly.  With
    ``(T_0, ..., T_{K-1})`` the bases of all such materials (:attr:`temps`), a view is rendered
    ordinarily (all emission on; every other pass is read from it), then with those materials'
    emission off (``'off'``: the Emission pass ``E_off`` holds every other material's emission)
    and, for ``k < K - 1``, with only basis ``T_k``'s emission on (``E_k``).  The Emission
    pass is linear in the emission strengths (the same samples, filtered alike), so per pixel
    the mixed materials' emission of basis ``T_k`` is ``E_k - E_off`` and that of ``T_{K-1}``
    is ``E - E_off - sum_k (E_k - E_off)``: exact at every pixel, edges included.  That is
    ``K`` extra renders per view.  The switch is :class:`BasisRenders`'s (strength inputs set
    to 0 and unlinked, restored after).

    Parameters
    ----------
    changes : scene_state.Changes
    materials : dict
        Material name -> ``{temperature: ((node name, strength socket identifier), ...)}``
        (:attr:`.BasisPlan.separable_materials`, the usable ones).
    """

    def __init__(self, changes, materials):
        self.temps = sorted({t for split in materials.values() for t in split})
        self.entries = []  # (temperature, (tree, socket, default, sources))
        for name, split in materials.items():
            tree = bpy.data.materials[name].node_tree
            for t, nodes in split.items():
                for node_name, ident in nodes:
                    sock = next(s for s in tree.nodes[node_name].inputs
                                if s.identifier == ident)
                    sources = [lk.from_socket for lk in sock.links]
                    self.entries.append((t, (tree, sock, sock.default_value, sources)))
        if self.entries:
            changes.push(lambda: self.apply(None))

    @property
    def states(self):
        """The extra renders of a view, in order: ``'off'``, then ``T_0 ... T_{K-2}``."""
        return ["off"] + self.temps[:-1] if self.temps else []

    def apply(self, state):
        """``None``: all emission on (as found); ``'off'``: the mixed materials' emission off;
        a temperature: only that basis's emission on."""
        for t, entry in self.entries:
            BasisRenders._switch(*entry, state is None or state == t)

    def emission(self, full, extra):
        """``(E_off, [emission of basis T_k for k < K])`` from the ordinary render's Emission
        pass ``full`` and the extra renders' Emission passes ``extra`` (in :attr:`states`
        order)."""
        off = extra[0]
        parts = [e - off for e in extra[1:]]
        parts.append(full - off - sum(parts, np.zeros_like(full)))
        return off, parts


def setup_aovs(changes, scene, vl, plan, temps, warnings, mixed=()):
    """Eevee: emission masks per basis (value AOVs written by every emitting material but the
    ``mixed`` ones, which :class:`EeveeBasisRenders` separates)."""
    existing = {a.name for a in vl.aovs}
    aov_of = {}
    for t in sorted({t for m, t in plan.material_temperatures.items() if m not in mixed}):
        name = scene_state.unique_name(existing, _PREFIX + basis_name(t))
        existing.add(name)
        aov = vl.aovs.add()
        aov.name = name
        aov.type = "VALUE"
        name = aov.name
        # Look the AOV up again when removing it: adding AOVs may move the earlier ones.
        changes.push(lambda vl=vl, name=name: vl.aovs.remove(
            next(a for a in vl.aovs if a.name == name)))
        aov_of[t] = name
    skipped = []
    for mat_name, t in plan.material_temperatures.items():
        mat = bpy.data.materials.get(mat_name)
        if mat is None or mat.node_tree is None or mat_name in mixed:
            continue
        if mat.library is not None:
            skipped.append(mat_name)
            continue
        tree = mat.node_tree
        node = tree.nodes.new("ShaderNodeOutputAOV")
        node.name = node.label = _PREFIX + "mask"
        node.aov_name = aov_of[t]
        node.inputs["Value"].default_value = 1.0
        changes.push(lambda tree=tree, node=node: tree.nodes.remove(node))
    if skipped:
        warnings.append(f"linked materials cannot be tagged for Eevee: {', '.join(skipped[:5])}; "
                        "their emission goes to the default basis")
    changes.set(vl, "use_pass_emit", True)
    changes.set(vl, "use_pass_environment", True)
    return aov_of


# --------------------------------------------------------------------------------------------
# The split of a pass stack
# --------------------------------------------------------------------------------------------

def _luminance_share(parts):
    """Per-pixel weights (..., K) that sum to 1 where any part is non-zero."""
    w = np.stack([np.abs(p).mean(axis=-1) for p in parts], axis=-1)
    total = w.sum(axis=-1, keepdims=True)
    ok = total[..., 0] > 0
    w = np.where(ok[..., None], w / np.where(total > 0, total, 1.0), 0.0)
    return w, ok


def close_light_groups(combined, parts, temps, default):
    """Make the light-group parts add up to combined; returns (parts, relative residual)."""
    r = combined - sum(parts, np.zeros_like(combined))
    scale = float(np.abs(combined).max()) or 1.0
    residual = float(np.abs(r).max()) / scale
    w, ok = _luminance_share(parts)
    parts = [p + r * w[..., k:k + 1] for k, p in enumerate(parts)]
    if not ok.all():
        if default in temps:
            fb = temps.index(default)
        else:
            fb = int(np.argmax([float(np.abs(p).sum()) for p in parts]))
        parts[fb] = parts[fb] + np.where(ok[..., None], 0.0, r)
    return [p.astype(np.float32) for p in parts], residual


def split_eevee(combined, emission, environment, masks, temps, default, world_t, mixed=None):
    """First-hit emission per basis from the mask AOVs, plus ``mixed`` (``{T: emission}``, the
    mixed materials' first-hit emission per basis); default basis = the remainder."""
    parts = {t: np.zeros_like(combined) for t in temps}
    for t, light in (mixed or {}).items():
        if t != default:
            parts[t] += light
    if masks:
        ts = list(masks)
        m = np.stack([np.clip(masks[t][..., 0], 0.0, None) for t in ts], axis=-1)
        total = m.sum(axis=-1, keepdims=True)
        share = np.where(total > 1e-6, m / np.where(total > 1e-6, total, 1.0), 0.0)
        for k, t in enumerate(ts):
            if t != default:
                parts[t] += emission * share[..., k:k + 1]
    if world_t is not None and world_t != default:
        parts[world_t] += environment
    others = sum((parts[t] for t in temps if t != default), np.zeros_like(combined))
    parts[default] = combined - others
    return [parts[t].astype(np.float32) for t in temps]
