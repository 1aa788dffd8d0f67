# SPDX-License-Identifier: GPL-3.0-or-later
"""Which Planck basis temperatures a scene uses, and which emitter belongs to which basis.

Starbow models the scene's light as a sum of Planck spectra (docs/physics.md, "The spectral model and where it approximates"):
one basis channel per temperature that the scene actually uses, plus a *default basis* (a
setting, 6504 K unless chosen otherwise) for everything that has no temperature.

What counts as a temperature
----------------------------
* A **Blackbody** node (``ShaderNodeBlackbody``) whose *Temperature* is a constant (unlinked, or
  fed by a Value node, through reroutes and node-group sockets) and whose colour reaches the
  *Color* of an **Emission** or **Background** node or the *Emission Color* of a **Principled
  BSDF** / **Principled Volume**.  The walk from the active Material/World Output follows Mix
  Shader, Add Shader, reroutes, muted nodes (their internal links) and node groups (into the
  group's active Group Output and back out through Group Input).  A Blackbody reached through
  other colour nodes (Mix Color, Multiply, textures...) still sets the temperature: the result
  is treated as a *tinted* Planck spectrum, which the Doppler LUT keeps (c' = c ⊙ X(D)/X(1)).
* The **Principled Volume**'s own blackbody emission (*Blackbody Intensity* > 0, constant
  *Temperature*).
* A **light** with ``use_temperature`` (Blender 5.0: the emitted colour is
  ``color × blackbody(temperature)``; the tint ``color`` is kept like a surface tint).  For
  Cycles, a light's node tree (``use_nodes``) is searched like a material when
  ``use_temperature`` is off.
* The **World**'s Background colour fed by a Blackbody node.

Everything else that emits (plain RGB emission, textures, HDRIs, RGB lights) belongs to the
default basis.

Varying temperatures
--------------------
A Blackbody node whose *Temperature* is driven by anything but a constant (a texture, an
attribute, a Map Range, math, a driver) is a *varying* emitter: its emission gets the
pseudo-temperature :data:`VARYING` and the material is listed in
:attr:`BasisPlan.varying_materials` (with its emission nodes and the Blackbody node), so that the
capture can record each pixel's own temperature (:mod:`.capture`, :mod:`..core.vartemp`).
That needs the Emission (or Principled BSDF) node and the Blackbody node in the material's own
tree (not inside a node group), one Blackbody per emission, and a material that mixes no other
temperature; otherwise the emission goes to the default basis, with a warning naming the
material (as it always did).

Mixed emitters
--------------
Cycles separates bases with light groups, which are per *object* (and per light, and the world).
The plan says what :mod:`.basis_split` needs to separate the rest exactly: an object whose material
slots emit at different temperatures is marked :attr:`Emitter.mixed` (the capture splits it into
one temporary part per basis), and a material that mixes several temperatures (two Blackbody
emissions in a Mix or Add Shader) is listed in :attr:`BasisPlan.separable_materials` with the
emission nodes of each basis (the capture renders it once per basis, the others switched off).
Eevee (no light groups) uses the same list to separate such a material's emission seen
directly, rendering it basis by basis.  Where that is impossible (the emission nodes sit in a
node group, one Emission is fed by several Blackbody nodes) the material is
assigned to its **dominant** temperature (largest constant emission strength) and a warning
names it with the share of its emission Doppler-shifted at the wrong temperature.  Its radiance
is still exact (the channels add up to the normal image); only its colour shift is approximate.

Nothing here renders; :func:`analyse_scene` only reads the scene.
"""

from __future__ import annotations

import warnings as _warnings
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "DEFAULT_TEMPERATURE",
    "VARYING",
    "VaryingEmission",
    "Emitter",
    "BasisPlan",
    "analyse_scene",
    "basis_name",
    "round_temperature",
]

#: Default basis temperature in kelvin: the Planckian temperature nearest D65.
DEFAULT_TEMPERATURE = 6504.0

_NON_CONSTANT = object()  # marker: a temperature that is not a constant

#: Pseudo-temperature of emission whose Blackbody temperature is driven (varies per pixel).
#: It appears in :attr:`BasisPlan.temperatures` (sorted first) and as an emitter's or a
#: material's temperature; it is never a basis of its own (:mod:`.capture`).
VARYING = -1.0


def round_temperature(t):
    """Temperatures are deduplicated to 1 K: round to the nearest kelvin (as a float)."""
    return float(round(float(t)))


def basis_name(t):
    """Channel / pass name of a basis: ``'T5900'`` for 5900 K, ``'Tvar'`` for :data:`VARYING`."""
    if round_temperature(t) == VARYING:
        return "Tvar"
    return f"T{int(round_temperature(t))}"


@dataclass(frozen=True)
class VaryingEmission:
    """A material's emission whose Blackbody temperature is driven.

    Attributes
    ----------
    emissions : tuple of (str, str)
        ``(node name, strength socket identifier)`` of every emission node it feeds.
    blackbody : str
        The Blackbody node's name (its *Temperature* input is what the capture records).
    """

    emissions: tuple
    blackbody: str


@dataclass(frozen=True)
class Emitter:
    """One emitting thing and the basis it belongs to.

    Attributes
    ----------
    kind : {'OBJECT', 'LIGHT', 'WORLD'}
    name : str
        Object name (for lights too), or the World's name.
    temperature : float
        The basis temperature in K it is assigned to (the default temperature if it has none).
    has_temperature : bool
        False when it landed in the default basis for want of a temperature.
    materials : dict
        OBJECT only: emitting material name -> its basis temperature.
    mixed : bool
        Several temperatures were found; ``temperature`` is the dominant one.
    instanced : bool
        OBJECT only: it (also) renders as an instance (collection instance, particles,
        geometry nodes), so a capture cannot replace it by per-basis parts.
    shares : dict
        OBJECT with ``mixed``: temperature -> fraction of its emission (constant strength
        times face area), for the size of the error where it cannot be separated.
    """

    kind: str
    name: str
    temperature: float
    has_temperature: bool
    materials: dict = field(default_factory=dict, hash=False, compare=True)
    mixed: bool = False
    instanced: bool = False
    shares: dict = field(default_factory=dict, hash=False, compare=True)


@dataclass(frozen=True)
class BasisPlan:
    """The result of :func:`analyse_scene`.

    Attributes
    ----------
    temperatures : tuple of float
        The basis temperatures, K, sorted, deduplicated to 1 K.  It contains the default
        temperature only if something belongs to the default basis.
    default_temperature : float
        The default basis temperature (rounded to 1 K).
    emitters : tuple of Emitter
    material_temperatures : dict
        Every emitting material's name -> its basis temperature (the per-material rule).
    warnings : tuple of str
        One line each: non-constant temperatures, emission that cannot be separated.
    material_bases : dict
        Every emitting material's name -> ``{temperature: weight}``: all of its bases (one
        for most materials), weighted by constant emission strength.
    separable_materials : dict
        Materials with several bases whose emission nodes can be switched off basis by basis
        (:func:`_separable`): name -> ``{temperature: ((node name, strength socket), ...)}``.
    varying_materials : dict
        Materials whose emission has a driven Blackbody temperature (:data:`VARYING`): name ->
        :class:`VaryingEmission`.
    """

    temperatures: tuple
    default_temperature: float
    emitters: tuple
    material_temperatures: dict
    warnings: tuple = ()
    material_bases: dict = field(default_factory=dict)
    separable_materials: dict = field(default_factory=dict)
    varying_materials: dict = field(default_factory=dict)

    @property
    def has_varying(self):
        """Whether some emission has a per-pixel (driven) Blackbody temperature."""
        return VARYING in self.temperatures

    @property
    def constant_temperatures(self):
        """:attr:`temperatures` without :data:`VARYING`: the real basis temperatures."""
        return tuple(t for t in self.temperatures if t != VARYING)

    @property
    def uses_default(self):
        return self.default_temperature in self.temperatures

    def names(self):
        """Basis channel names, in the order of :attr:`temperatures`."""
        return [basis_name(t) for t in self.temperatures]

    def emitters_of(self, temperature):
        t = round_temperature(temperature)
        return [e for e in self.emitters if e.temperature == t]

    def object_temperature(self, name):
        """The basis of an object or light (``None`` when it is not an emitter)."""
        for e in self.emitters:
            if e.kind in ("OBJECT", "LIGHT") and e.name == name:
                return e.temperature
        return None

    @property
    def world_temperature(self):
        for e in self.emitters:
            if e.kind == "WORLD":
                return e.temperature
        return None


# --------------------------------------------------------------------------------------------
# Node-graph walking
# --------------------------------------------------------------------------------------------

class _Walker:
    """Follows links backwards through reroutes, muted nodes and node groups."""

    def __init__(self, where):
        self.where = where  # for messages, e.g. "material 'Lamp'"
        self.warnings = []
        #: One entry per emitting shader node reached: ``(node, strength socket name or None,
        #: group stack, temperatures)`` (what :func:`_separable` needs to switch one basis off).
        self.emission_nodes = []
        #: Blackbody nodes with a driven temperature: ``(node, group stack)``.
        self.varying = []
        #: Emission nodes fed by exactly one driven Blackbody, both in the material's own tree:
        #: ``(emission node, strength socket identifier, Blackbody node)``.
        self.varying_emissions = []
        #: Emission reached through a driven Blackbody that the capture cannot follow.
        self.varying_unsupported = False
        self._varying_fed = []

    @staticmethod
    def _link_into(socket):
        for link in socket.links:
            if link.is_valid and not link.is_muted:
                return link
        return None

    def source(self, socket, stack):
        """The (node, output socket, group stack) that really feeds input ``socket``.

        Returns ``(None, socket, stack)`` when the chain ends at an unlinked input (its
        ``default_value`` applies), ``None`` when it ends in nothing (a muted node without a
        pass-through, a missing group socket, a cycle); otherwise the first node that is not a
        reroute, muted node, group node or group input.  ``stack`` is
        the tuple of group nodes we are inside (innermost last).
        """
        seen = 0
        while True:
            seen += 1
            if seen > 10000:  # a cycle: give up
                return None
            link = self._link_into(socket)
            if link is None:
                return (None, socket, stack)
            node, out = link.from_node, link.from_socket
            if node.bl_idname == "NodeReroute":
                socket = node.inputs[0]
                continue
            if node.mute:
                inner = [lk.from_socket for lk in node.internal_links if lk.to_socket == out]
                if not inner:
                    return None  # a muted node without pass-through: outputs nothing
                socket = inner[0]
                continue
            if node.bl_idname.endswith("NodeGroup") and node.node_tree is not None:
                tree = node.node_tree
                outputs = [n for n in tree.nodes if n.bl_idname == "NodeGroupOutput"]
                active = [n for n in outputs if n.is_active_output] or outputs
                if not active:
                    return None
                target = next((s for s in active[0].inputs if s.identifier == out.identifier),
                              None)
                if target is None:
                    return None
                socket = target
                stack = stack + (node,)
                continue
            if node.bl_idname == "NodeGroupInput":
                if not stack:
                    return None
                group = stack[-1]
                target = next((s for s in group.inputs if s.identifier == out.identifier), None)
                if target is None:
                    return None
                socket = target
                stack = stack[:-1]
                continue
            return (node, out, stack)

    def constant(self, socket, stack):
        """The constant value of an input socket, or ``_NON_CONSTANT``."""
        src = self.source(socket, stack)
        if src is None:
            return _NON_CONSTANT
        node, out, _ = src
        if node is None:
            v = getattr(out, "default_value", None)
            return _NON_CONSTANT if v is None else v
        if node.bl_idname == "ShaderNodeValue":
            return out.default_value
        if node.bl_idname == "ShaderNodeRGB":
            return tuple(out.default_value)
        return _NON_CONSTANT

    def blackbody_temperatures(self, node, stack, depth=0, seen=None):
        """All Blackbody temperatures upstream of ``node`` (constants, or _NON_CONSTANT)."""
        seen = set() if seen is None else seen
        key = (node.as_pointer(), tuple(n.as_pointer() for n in stack))
        if key in seen or depth > 200:
            return []
        seen.add(key)
        if node.bl_idname == "ShaderNodeBlackbody":
            t = self.constant(node.inputs["Temperature"], stack)
            if isinstance(t, (int, float)):
                return [t]
            self.varying.append((node, stack))
            return [_NON_CONSTANT]
        out = []
        for inp in node.inputs:
            src = self.source(inp, stack)
            if src is None or src[0] is None:
                continue
            out += self.blackbody_temperatures(src[0], src[2], depth + 1, seen)
        return out

    def colour_terms(self, socket, stack, what):
        """Basis of the colour arriving at an emission Color input.

        Returns a list of temperatures (float), ``None`` for an RGB (no-temperature) colour,
        or ``[]`` when the colour is a constant black (no emission).
        """
        src = self.source(socket, stack)
        if src is None:
            return []
        node, out, inner = src
        if node is None:
            v = getattr(out, "default_value", None)
            if v is not None and max(tuple(v)[:3]) <= 0.0:
                return []
            return [None]
        if node.bl_idname == "ShaderNodeRGB":
            return [] if max(tuple(out.default_value)[:3]) <= 0.0 else [None]
        before = len(self.varying)
        temps = self.blackbody_temperatures(node, inner)
        if not temps:
            return [None]  # a texture, attribute, ...: an RGB emitter
        self._varying_fed = self.varying[before:]
        result = []
        for t in temps:
            if t is _NON_CONSTANT:
                result.append(VARYING)
            else:
                result.append(round_temperature(t))
        return result

    def strength(self, socket, stack):
        """A constant strength, or 1.0 (unknown but assumed non-zero)."""
        v = self.constant(socket, stack)
        return float(v) if isinstance(v, (int, float)) else 1.0

    def shader_terms(self, socket, stack, weight=1.0, depth=0):
        """``[(temperature or None, weight), ...]`` for the shader arriving at ``socket``."""
        if depth > 200 or weight <= 0.0:
            return []
        src = self.source(socket, stack)
        if src is None or src[0] is None:
            return []
        node, out, inner = src
        kind = node.bl_idname
        if kind == "ShaderNodeMixShader":
            fac = self.constant(node.inputs[0], inner)
            f = float(fac) if isinstance(fac, (int, float)) else 0.5
            f = min(max(f, 0.0), 1.0)
            return (self.shader_terms(node.inputs[1], inner, weight * (1 - f), depth + 1)
                    + self.shader_terms(node.inputs[2], inner, weight * f, depth + 1))
        if kind == "ShaderNodeAddShader":
            return (self.shader_terms(node.inputs[0], inner, weight, depth + 1)
                    + self.shader_terms(node.inputs[1], inner, weight, depth + 1))
        if kind in ("ShaderNodeEmission", "ShaderNodeBackground"):
            return self._emission(node.inputs["Color"], node.inputs["Strength"], inner, weight,
                                  node)
        if kind == "ShaderNodeBsdfPrincipled":
            return self._emission(node.inputs["Emission Color"], node.inputs["Emission Strength"],
                                  inner, weight, node)
        if kind == "ShaderNodeVolumePrincipled":
            terms = self._emission(node.inputs["Emission Color"],
                                   node.inputs["Emission Strength"], inner, weight, node)
            bb = self.strength(node.inputs["Blackbody Intensity"], inner)
            if bb > 0.0:
                t = self.constant(node.inputs["Temperature"], inner)
                attr = node.inputs.get("Temperature Attribute")
                attr_name = getattr(attr, "default_value", "") if attr is not None else ""
                # The volume's own blackbody cannot be switched off apart from its emission.
                self.emission_nodes.append((node, None, inner, (None, None)))
                if isinstance(t, (int, float)) and not attr_name:
                    terms.append((round_temperature(t), weight * bb))
                else:
                    self.warnings.append(f"{self.where}: volume blackbody temperature of "
                                         f"{node.name!r} is not a constant; default basis")
                    terms.append((None, weight * bb))
            return terms
        if kind == "ShaderNodeEeveeSpecular":
            return self._emission(node.inputs["Emissive Color"], None, inner, weight, node)
        return []

    def _emission(self, colour, strength, stack, weight, node):
        s = 1.0 if strength is None else self.strength(strength, stack)
        if s == 0.0:
            return []
        self._varying_fed = []
        temps = self.colour_terms(colour, stack, f"node {node.name!r}")
        if not temps:
            return []
        if VARYING in temps:
            fed = self._varying_fed
            if (len(temps) == 1 and len(fed) == 1 and not stack and not fed[0][1]
                    and strength is not None
                    and node.bl_idname in ("ShaderNodeEmission", "ShaderNodeBsdfPrincipled")):
                self.varying_emissions.append((node, strength.identifier, fed[0][0]))
            else:
                why = ("it sits in a node group" if stack or any(st for _, st in fed) else
                       "several Blackbody nodes feed one emission" if len(temps) > 1 else
                       "it is not an Emission or Principled BSDF surface"
                       if node.bl_idname not in ("ShaderNodeEmission",
                                                 "ShaderNodeBsdfPrincipled") else
                       "the node has no strength input")
                self.warnings.append(f"{self.where}: a Blackbody temperature is not a "
                                     f"constant (node {node.name!r}) and {why}, which Starbow "
                                     f"cannot follow; that emission goes to the default basis")
                self.varying_unsupported = True
                temps = [None if t == VARYING else t for t in temps]
        self.emission_nodes.append((node, None if strength is None else strength.identifier,
                                    stack, tuple(temps)))
        return [(t, weight * abs(s) / len(temps)) for t in temps]


def _separable(walker, default):
    """Per basis, the emission nodes to switch off to keep only the others, or ``None``.

    A material's emission can be split into its bases exactly (one temporary render per basis,
    :mod:`.basis_split`) when every emitting node sits in the material's own tree (not inside a
    node group, which other materials may share), has a strength input, and carries exactly
    one temperature.  Returns ``{temperature: ((node name, strength socket identifier),
    ...)}``.
    """
    bases = {}
    for node, socket, stack, temps in walker.emission_nodes:
        if socket is None or stack or len(set(temps)) != 1 or VARYING in temps:
            return None
        t = temps[0] if temps[0] is not None else default
        bases.setdefault(t, [])
        if (node.name, socket) not in bases[t]:
            bases[t].append((node.name, socket))
    return {t: tuple(v) for t, v in bases.items()}


def _tree_terms(tree, where, engine_target, walker_out=None):
    """Emission terms of a material / world / light node tree from its active output."""
    walker = _Walker(where)
    if walker_out is not None:
        walker_out.append(walker)
    if tree is None:
        return [], walker.warnings
    try:
        output = tree.get_output_node(engine_target)
    except (AttributeError, TypeError, RuntimeError):
        output = None
    if output is None:
        outputs = [n for n in tree.nodes
                   if n.bl_idname in ("ShaderNodeOutputMaterial", "ShaderNodeOutputWorld",
                                      "ShaderNodeOutputLight")]
        active = [n for n in outputs if getattr(n, "is_active_output", False)] or outputs
        output = active[0] if active else None
    if output is None:
        return [], walker.warnings
    terms = []
    for name in ("Surface", "Volume"):
        sock = output.inputs.get(name)
        if sock is not None:
            terms += walker.shader_terms(sock, ())
    return terms, walker.warnings


def _no_varying(terms, warnings, where):
    """Lights and the World keep no per-pixel temperature: driven ones go to the default."""
    if any(t == VARYING for t, _ in terms):
        warnings.append(f"{where}: a Blackbody temperature is not a constant; Starbow follows "
                        "driven temperatures per pixel only in materials, so that emission goes "
                        "to the default basis")
        return [(None if t == VARYING else t, w) for t, w in terms]
    return terms


def _dominant(terms):
    """Group terms by temperature; return (dominant temperature or None, {t: weight})."""
    weights = {}
    for t, w in terms:
        weights[t] = weights.get(t, 0.0) + w
    if not weights:
        return None, weights
    # Largest weight wins; ties go to a real temperature, then to the hotter one.
    best = max(weights.items(), key=lambda kv: (kv[1], kv[0] is not None, kv[0] or 0.0))
    return best[0], weights


def _describe(weights, default):
    parts = []
    for t, w in sorted(weights.items(), key=lambda kv: -kv[1]):
        parts.append(f"{basis_name(t if t is not None else default)}"
                     f"{'' if t is not None else ' (no temperature)'}")
    return ", ".join(parts)


# --------------------------------------------------------------------------------------------
# The scene
# --------------------------------------------------------------------------------------------

_GEOMETRY_TYPES = {"MESH", "CURVE", "SURFACE", "FONT", "META", "VOLUME", "POINTCLOUD",
                   "CURVES", "GREASEPENCIL"}


def _iter_scene_objects(scene, view_layer):
    """Yield ``(original object, evaluated object, is an instance)`` for what renders in
    ``view_layer``.

    Walks the view layer's evaluated dependency graph (collection instances and geometry-node
    instances included, with their evaluated materials); objects hidden in the viewport but
    rendered come from ``scene.objects``.  ``hide_render`` objects are skipped.  An instance's
    evaluated object is only valid until the next item: use it before advancing.
    """
    depsgraph = view_layer.depsgraph
    depsgraph.update()  # objects added since the last evaluation
    seen = set()
    for inst in depsgraph.object_instances:
        ob_eval = inst.object
        orig = ob_eval.original
        if orig.hide_render:
            continue
        seen.add(orig.name)
        yield orig, ob_eval, bool(inst.is_instance)
    for ob in scene.objects:
        if ob.name not in seen and not ob.hide_render and ob.hide_viewport:
            yield ob, ob, False


def _material_weights(ob_eval, emitting_indices):
    """Face area per material slot index (mesh objects), else 1 per slot."""
    weights = {i: 1.0 for i in emitting_indices}
    data = getattr(ob_eval, "data", None)
    polys = getattr(data, "polygons", None)
    if polys is None or len(polys) == 0:
        return weights
    n = len(polys)
    area = np.empty(n, np.float32)
    index = np.empty(n, np.int32)
    polys.foreach_get("area", area)
    polys.foreach_get("material_index", index)
    for i in emitting_indices:
        weights[i] = float(area[index == i].sum())
    return weights


def _quiet_getattr(obj, name, default):
    """``getattr`` without Blender 5.0's DeprecationWarning (``World/Light.use_nodes``)."""
    with _warnings.catch_warnings():
        _warnings.simplefilter("ignore", DeprecationWarning)
        return getattr(obj, name, default)


def analyse_scene(scene, *, view_layer=None, default_temperature=DEFAULT_TEMPERATURE,
                  engine=None):
    """Find the scene's Planck basis and assign every emitter to one basis temperature.

    Parameters
    ----------
    scene : bpy.types.Scene
        Evaluated at its current frame (call ``scene.frame_set`` first).
    view_layer : bpy.types.ViewLayer, optional
        Whose objects count; default: the scene's first view layer that is used for rendering.
    default_temperature : float
        Basis for everything without a temperature, K.
    engine : str, optional
        ``'CYCLES'`` or ``'BLENDER_EEVEE'`` (which output nodes and light node trees count);
        default: the scene's engine.

    Returns
    -------
    BasisPlan
    """
    if not np.isfinite(default_temperature) or default_temperature <= 0:
        raise ValueError(f"default temperature must be a positive number of kelvin, got "
                         f"{default_temperature!r}")
    default = round_temperature(default_temperature)
    engine = engine or scene.render.engine
    target = "CYCLES" if engine == "CYCLES" else "EEVEE"
    if view_layer is None:
        view_layer = next((vl for vl in scene.view_layers if vl.use), scene.view_layers[0])
    warnings = []
    emitters = []
    material_cache = {}

    separable = {}
    varying = {}

    def material_terms(mat):
        if mat.name not in material_cache:
            tree = mat.node_tree
            walkers = []
            terms, warn = _tree_terms(tree, f"material {mat.name!r}", target, walkers)
            warnings.extend(warn)
            if any(k == VARYING for k, _ in terms) and len({k for k, _ in terms}) > 1:
                # A driven Blackbody mixed with other emission in one material: the capture
                # switches only the driven emission between its renders, so it cannot keep it
                # apart from the rest of the material.
                warnings.append(f"material {mat.name!r} mixes a driven Blackbody temperature "
                                f"with other emission: Starbow cannot follow it per pixel; its "
                                f"emission goes to the default basis {basis_name(default)}")
                terms = [(None if k == VARYING else k, w) for k, w in terms]
            elif any(k == VARYING for k, _ in terms) and len(
                    {bb.name for _, _, bb in walkers[0].varying_emissions}) > 1:
                warnings.append(f"material {mat.name!r} has several Blackbody nodes with driven "
                                f"temperatures: Starbow records one temperature per pixel and "
                                f"material; its emission goes to the default basis "
                                f"{basis_name(default)}")
                terms = [(None if k == VARYING else k, w) for k, w in terms]
            elif any(k == VARYING for k, _ in terms):
                varying[mat.name] = VaryingEmission(
                    tuple((n.name, ident) for n, ident, _ in walkers[0].varying_emissions),
                    walkers[0].varying_emissions[0][2].name)
            t, weights = _dominant(terms)
            bases = {}
            for k, w in weights.items():
                k = k if k is not None else default
                bases[k] = bases.get(k, 0.0) + w
            split = _separable(walkers[0], default) if len(bases) > 1 else None
            if split is not None and len(split) != len(bases):
                split = None
            if split is not None:
                separable[mat.name] = split
            elif len(bases) > 1:
                dom = t if t is not None else default
                share = 1.0 - bases[dom] / sum(bases.values())
                why = ("its emission nodes cannot be switched off one basis at a time "
                       "(a node group, or one emission fed by several Blackbody nodes)")
                warnings.append(f"material {mat.name!r} mixes temperatures "
                                f"({_describe(weights, default)}) and {why}: all of its "
                                f"emission is Doppler-shifted as {basis_name(dom)}, "
                                f"{share:.0%} of it (by strength) at the wrong temperature")
            material_cache[mat.name] = (t, sum(weights.values()), weights, bases)
        return material_cache[mat.name][:3]

    objects = {}  # name -> ("LIGHT", object) or ("OBJECT", {material: [t, strength, area]})
    instanced = set()
    for orig, ob_eval, is_instance in _iter_scene_objects(scene, view_layer):
        if is_instance:
            instanced.add(orig.name)
        if orig.type == "LIGHT":
            objects.setdefault(orig.name, ("LIGHT", orig))
            continue
        if orig.type not in _GEOMETRY_TYPES:
            continue
        per_slot = {}
        for i, slot in enumerate(ob_eval.material_slots):
            mat = slot.material
            if mat is None or mat.node_tree is None:
                continue
            t, w, weights = material_terms(mat)
            if weights:
                per_slot[i] = (mat.name, t, w)
        if not per_slot:
            continue
        # Instances of one object (and geometry-node instances) share the original's light
        # group: pool their emitting materials, by face area when temperatures differ.
        area = (_material_weights(ob_eval, per_slot.keys())
                if len({t for _, t, _ in per_slot.values()}) > 1 else
                {i: 1.0 for i in per_slot})
        pooled = objects.setdefault(orig.name, ("OBJECT", {}))[1]
        for i, (mat_name, t, w) in per_slot.items():
            pooled.setdefault(mat_name, [t, w, 0.0])[2] += area[i]

    for name, entry in objects.items():
        if entry[0] == "LIGHT":
            orig = entry[1]
            light = orig.data
            if light.energy == 0.0 or max(light.color) <= 0.0:
                continue
            t = None
            if light.use_temperature:
                t = round_temperature(light.temperature)
            if (engine == "CYCLES" and _quiet_getattr(light, "use_nodes", False)
                    and light.node_tree):
                terms, warn = _tree_terms(light.node_tree, f"light {name!r}", target)
                warnings.extend(warn)
                terms = _no_varying(terms, warnings, f"light {name!r}")
                nt, weights = _dominant(terms)
                if not weights:
                    continue  # its node tree emits nothing
                if nt is not None:
                    if t is not None and nt != t:
                        warnings.append(f"light {name!r}: both use_temperature "
                                        f"({basis_name(t)}) and a Blackbody node "
                                        f"({basis_name(nt)}); using {basis_name(t)}")
                    t = t if t is not None else nt
            emitters.append(Emitter("LIGHT", name, t if t is not None else default,
                                    t is not None))
            continue
        pooled = entry[1]
        mats = {m: (t if t is not None else default) for m, (t, _, _) in pooled.items()}
        distinct = {t for t, _, _ in pooled.values()}
        mixed = len(distinct) > 1
        shares = {}
        if mixed:
            # Cycles: the capture gives each basis its own part of the object
            # (basis_split.separate_emitters); it warns where it cannot.
            t, weights = _dominant([(t, w * a) for t, w, a in pooled.values()])
            for k, w in weights.items():
                k = k if k is not None else default
                shares[k] = shares.get(k, 0.0) + w
            total = sum(shares.values()) or 1.0
            shares = {k: w / total for k, w in shares.items()}
        else:
            t = next(iter(distinct))
        mixed = mixed or any(m in separable for m in pooled)
        emitters.append(Emitter("OBJECT", name, t if t is not None else default,
                                t is not None, mats, mixed, name in instanced, shares))

    world = scene.world
    if world is not None:
        if world.node_tree is not None and _quiet_getattr(world, "use_nodes", True):
            terms, warn = _tree_terms(world.node_tree, f"world {world.name!r}", target)
            warnings.extend(warn)
            terms = _no_varying(terms, warnings, f"world {world.name!r}")
        else:
            terms = [(None, 1.0)] if max(world.color) > 0.0 else []
        t, weights = _dominant(terms)
        if len(weights) > 1:
            warnings.append(f"world {world.name!r} mixes temperatures "
                            f"({_describe(weights, default)}): assigned to "
                            f"{basis_name(t if t is not None else default)}")
        if weights:
            emitters.append(Emitter("WORLD", world.name, t if t is not None else default,
                                    t is not None, {}, len(weights) > 1))

    material_temperatures = {name: (t if t is not None else default)
                             for name, (t, _, weights, _) in material_cache.items() if weights}
    material_bases = {name: bases for name, (_, _, weights, bases) in material_cache.items()
                      if weights}
    temps = sorted({e.temperature for e in emitters} | set(material_temperatures.values())
                   | {t for split in separable.values() for t in split})
    # Deduplicate warnings, keeping their order.
    warnings = list(dict.fromkeys(warnings))
    return BasisPlan(tuple(temps), default, tuple(emitters), material_temperatures,
                     tuple(warnings), material_bases, separable, varying)
