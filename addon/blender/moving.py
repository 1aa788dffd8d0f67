# SPDX-License-Identifier: GPL-3.0-or-later
"""Objects that move, in a capture: found, checked, and shown as the camera sees them.

Any object other than the scene camera whose ``obj.starbow.velocity`` (or, in *Object Motion*
mode, its own animated motion over the camera's *Speed of Light*) is not zero moves with that
world-frame β (docs/physics.md, "Objects that move"; the physics is
:mod:`..core.moving`).  For a capture from the camera's position ``x_c`` at the frame's time
(:class:`MotionCapture`, made by the capture session; every change goes through its
:class:`.scene_state.Changes` and is undone):

* **Geometry**: each moving mesh (and what evaluates to one: curves, surfaces, text, geometry
  modifiers) gets the temporary last modifier "Starbow Motion" (:mod:`...node_groups.motion`):
  its rest shape subdivided ``level`` times (:func:`..core.moving.refinement_level` on the
  evaluated mesh, a face budget permitting), contracted along β and moved to where its light
  left it.
* **Colour**: every material of a moving object writes two value AOVs at the first camera
  hit: :data:`LOG_DOPPLER_AOV` = ``ln D_e = ln γ_e + ln(1 − β_e·I)``, ``I`` the shading
  point's *Incoming* vector (the photon's direction toward the camera, in S), and
  :data:`MASK_AOV` = 1, with β_e, ln γ_e and that 1 read from temporary object properties (so
  a material shared with objects at rest writes 0 for those, both AOVs).  An object without a material gets
  a temporary grey diffuse one (Blender's default look) for the same reason.  The pixel filter
  averages both over the pixel, so their ratio is the mean ``ln D_e`` of the moving objects in
  the pixel, antialiased edges included; the map keeps both (and resampling averages them
  alike), the lens divides (:func:`...node_groups.terms.emitter_doppler_factor`).

What cannot be moved is named in a warning and shown as it is at the frame's time, unshifted:
linked objects and materials, objects that take no modifiers (metaballs, empties that instance
collections, lights), and objects that are instanced (their instances would carry the
original's displacement).  Lights that move are not moved (their light is not shifted either).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import bpy
import numpy as np

from ...node_groups import motion as motion_group
from ..core import moving as phys
from . import compat, scene_state
from .props import evaluate_velocity

__all__ = ["Mover", "moving_objects", "MotionCapture", "LOG_DOPPLER_AOV", "MASK_AOV",
           "BETA_PROP",
           "LOG_GAMMA_PROP", "FACE_BUDGET", "MOVABLE_TYPES"]

#: The value AOV holding ln D_e (coverage-weighted) of moving objects seen directly.
LOG_DOPPLER_AOV = "starbow_lnDe"
#: The value AOV holding the moving objects' coverage of each pixel (1 written on them).
MASK_AOV = "starbow_mmask"
#: Temporary object properties read by the materials' AOV nodes.
BETA_PROP = "starbow_motion_beta"
LOG_GAMMA_PROP = "starbow_motion_log_gamma"
MASK_PROP = "starbow_motion_mask"
#: Object types the motion modifier applies to.
MOVABLE_TYPES = ("MESH", "CURVE", "SURFACE", "FONT", "CURVES", "POINTCLOUD")
#: The most faces the subdivision of all moving objects may make together.
FACE_BUDGET = 4_000_000
_MOD_NAME = "Starbow Motion"
_NODE_PREFIX = "Starbow Motion"
_DEFAULT_MATERIAL = "Starbow Motion Default Surface"


@dataclass(frozen=True)
class Mover:
    """A moving object at one frame: its name, world-frame ``beta`` and ``gamma``."""

    name: str
    beta: tuple
    gamma: float

    @property
    def speed(self):
        return math.sqrt(sum(b * b for b in self.beta))


def moving_objects(scene, view_layer, frame=None, *, light_speed=None):
    """The objects that move at ``frame`` (default: the current one), and warnings.

    Parameters
    ----------
    scene : bpy.types.Scene
    view_layer : bpy.types.ViewLayer
        Whose objects render.
    frame : int, optional
    light_speed : float, optional
        c in scene units per second for *Object Motion* (default: the scene camera's *Speed of
        Light*).

    Returns
    -------
    tuple
        ``(movers, warnings)``: :class:`Mover` per moving object (sorted by name), lines.

    Raises
    ------
    StarbowError
        A velocity that is not finite, or above the limit 0.9999 where it is set directly
        (not keyed): one line naming the object.  A keyed value that overshoots is limited to
        the limit like the camera's, with a warning (:func:`..core.velocity.settle`).
    """
    if frame is not None:  # evaluates the animation, even at the current frame
        scene.frame_set(frame)
    movers, warnings = [], []
    if not hasattr(bpy.types.Object, "starbow"):  # the add-on's properties are not registered
        return movers, warnings
    cam = scene.camera
    if light_speed is None:
        light_speed = float(cam.starbow.light_speed) if cam is not None else 10.0
    view_layer.update()  # objects linked since the last update are listed only after it
    for ob in view_layer.objects:
        if ob == cam or ob.hide_render or getattr(ob, "starbow", None) is None:
            continue
        s = ob.starbow
        if s.velocity_mode != "MOTION" and not any(s.velocity) and s.speed == 0.0:
            continue
        if s.velocity_mode == "VIEW" and s.speed == 0.0:
            continue
        v = evaluate_velocity(scene, ob, light_speed=light_speed)  # the one limit rule
        if v.speed == 0.0:
            continue
        if v.warning:
            warnings.append(v.warning)
        movers.append(Mover(ob.name, tuple(float(b) for b in v.beta), float(v.gamma)))
    movers.sort(key=lambda m: m.name)
    return movers, warnings


def _mesh_arrays(ob, depsgraph):
    """World-space vertex positions and edges of ``ob``'s evaluated geometry (or None)."""
    ob_eval = ob.evaluated_get(depsgraph)
    try:
        mesh = ob_eval.to_mesh()
    except RuntimeError:
        return None
    if mesh is None:
        return None
    try:
        n, m = len(mesh.vertices), len(mesh.edges)
        co = np.empty(3 * n, np.float64)
        mesh.vertices.foreach_get("co", co)
        ed = np.empty(2 * m, np.int64)
        mesh.edges.foreach_get("vertices", ed)
        faces = len(mesh.polygons)
    finally:
        ob_eval.to_mesh_clear()
    mw = np.array(ob_eval.matrix_world)
    pts = co.reshape(-1, 3) @ mw[:3, :3].T + mw[:3, 3]
    return pts, ed.reshape(-1, 2), faces


class MotionCapture:
    """The temporary set-up that shows ``movers`` as the camera at ``observer`` sees them.

    Parameters
    ----------
    changes : scene_state.Changes
        Every change is recorded here.
    scene : bpy.types.Scene
    vl : bpy.types.ViewLayer
    movers : sequence of Mover
    observer : sequence of float
        The camera's world position at the frame's time.
    pixel_angle : float
        The finest angle (radians) an output pixel spans, for the refinement level.
    warnings : list
        Lines are appended here.

    Attributes
    ----------
    aov_names : list of str
        The view layer's AOVs holding ``ln D_e`` and the coverage (:data:`LOG_DOPPLER_AOV`,
        :data:`MASK_AOV`, unless those names are taken).
    levels : dict
        ``{object name: subdivision level}`` of the moved objects.
    moved, shifted : list of str
        The objects whose geometry is moved, whose colour is shifted.
    """

    def __init__(self, changes, scene, vl, movers, observer, pixel_angle, warnings):
        self.changes, self.scene, self.vl = changes, scene, vl
        self.observer = tuple(float(x) for x in observer)
        self.levels, self.moved, self.shifted = {}, [], []
        self.errors_px = {}
        self.aov_names = [self._add_aov(LOG_DOPPLER_AOV), self._add_aov(MASK_AOV)]
        group = motion_group.build_motion_group(
            scene_state.unique_name(set(bpy.data.node_groups.keys()), _NODE_PREFIX))
        changes.push(lambda: bpy.data.node_groups.remove(group))
        self.group = group
        depsgraph = vl.depsgraph
        depsgraph.update()
        # instanced by another object (a curve's or text's own evaluated mesh is an instance
        # of itself, and moves with it)
        instanced = {inst.object.original.name for inst in depsgraph.object_instances
                     if inst.is_instance and inst.parent is not None
                     and inst.parent.original != inst.object.original}
        cannot = {}
        plans = []
        for m in movers:
            ob = bpy.data.objects[m.name]
            why = self._cannot_move(ob, instanced)
            if why:
                cannot.setdefault(why, []).append(m.name)
                continue
            arrays = _mesh_arrays(ob, depsgraph)
            if arrays is None:
                cannot.setdefault("it has no geometry", []).append(m.name)
                continue
            pts, edges, faces = arrays
            origin = tuple(ob.matrix_world.translation)
            level, err = phys.refinement_level(pts, edges, origin, m.beta, self.observer,
                                               pixel_angle)
            plans.append([m, ob, level, err, max(1, faces)])
        self._fit_budget(plans, warnings)
        materials = {}
        for m, ob, level, err, _ in plans:
            self._add_modifier(ob, m, level)
            self.levels[m.name] = level
            self.errors_px[m.name] = err
            self.moved.append(m.name)
            self._tag(ob, m)
            for mat in self._materials_of(ob):
                materials.setdefault(mat.name, mat)
        linked = []
        for mat in materials.values():
            if mat.library is not None or mat.node_tree is None:
                linked.append(mat.name)
                continue
            self._add_aov_nodes(mat)
        if linked:
            warnings.append(f"linked materials {', '.join(map(repr, linked[:5]))} of moving "
                            "objects cannot be prepared: their light is not shifted by the "
                            "objects' motion")
        for why, names in cannot.items():
            warnings.append(f"{', '.join(map(repr, names[:5]))}"
                            f"{'…' if len(names) > 5 else ''}: {why}, so "
                            f"{'it is' if len(names) == 1 else 'they are'} shown where "
                            "it is at the frame's time, without its own Doppler shift")

    def holdout_objects(self):
        """The objects that show moving geometry: the moved ones and the capture's temporary
        stand-ins for them (which copy their custom properties, :data:`BETA_PROP` included)."""
        return [ob for ob in self.scene.objects if BETA_PROP in ob.keys()]

    # -- set-up pieces -------------------------------------------------------------------------
    def _add_aov(self, wanted):
        vl = self.vl
        name = scene_state.unique_name({a.name for a in vl.aovs}, wanted)
        aov = vl.aovs.add()
        aov.name, aov.type = name, "VALUE"
        name = aov.name
        self.changes.push(lambda: vl.aovs.remove(next(a for a in vl.aovs if a.name == name)))
        return name

    @staticmethod
    def _cannot_move(ob, instanced):
        if ob.library is not None:
            return "linked objects cannot be changed"
        if ob.type == "LIGHT":
            return "lights are not moved"
        if ob.type == "EMPTY" and ob.instance_type != "NONE":
            return "an instancer holds no geometry of its own (its instances are not moved)"
        if ob.type not in MOVABLE_TYPES:
            return f"a {ob.type.lower()} object takes no geometry modifier"
        if ob.name in instanced:
            return "it is instanced"
        return None

    def _fit_budget(self, plans, warnings):
        """Lower the levels, deepest first, until the subdivided faces fit the budget."""
        def total():
            return sum(f * 4 ** level for _, _, level, _, f in plans)

        capped = []
        while plans and total() > FACE_BUDGET:
            p = max(plans, key=lambda p: (p[4] * 4 ** p[2], p[2]))
            if p[2] == 0:
                break
            p[2] -= 1
            p[3] *= 4.0
            capped.append(p[0].name)
        for name in sorted(set(capped)):
            p = next(p for p in plans if p[0].name == name)
            warnings.append(f"{name!r}: subdivided {p[2]} times only (face budget "
                            f"{FACE_BUDGET:,}); its flat faces stray up to ≈ {p[3]:.2g} px "
                            "from the exact, curved image")

    def _add_modifier(self, ob, m, level):
        mod = ob.modifiers.new(_MOD_NAME, "NODES")
        mod.node_group = self.group
        name = mod.name
        self.changes.push(lambda: ob.modifiers.remove(ob.modifiers[name]))
        s = m.speed
        values = {
            "Observer": self.observer,
            "Beta": m.beta,
            "Shrink": s * s / (1.0 + math.sqrt((1.0 - s) * (1.0 + s))),
            "Inverse Gamma Squared": (1.0 - s) * (1.0 + s),
            "Level": int(level),
        }
        for key, value in values.items():
            compat.set_modifier_input(mod, key, value)

    def _tag(self, ob, m):
        for key, value in ((BETA_PROP, list(m.beta)), (LOG_GAMMA_PROP, math.log(m.gamma)),
                           (MASK_PROP, 1.0)):
            had = key in ob.keys()
            old = ob[key] if had else None
            ob[key] = value
            self.changes.push(lambda ob=ob, key=key, had=had, old=old: (
                ob.__setitem__(key, old) if had else ob.pop(key, None)))
        self.shifted.append(m.name)
        ob.update_tag()

    def _materials_of(self, ob):
        """The materials ``ob`` renders with; one without any gets the default surface."""
        mats = [sl.material for sl in ob.material_slots if sl.material is not None]
        if mats or not hasattr(ob.data, "materials"):
            return mats
        mat = bpy.data.materials.get(_DEFAULT_MATERIAL)
        if mat is None:
            mat = bpy.data.materials.new(_DEFAULT_MATERIAL)
            if mat.node_tree is None:  # 5.0: no node tree until use_nodes (deprecated later)
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", DeprecationWarning)
                    mat.use_nodes = True
            self.changes.push(lambda: bpy.data.materials.remove(mat))
            nt = mat.node_tree
            nt.nodes.clear()
            diffuse = nt.nodes.new("ShaderNodeBsdfDiffuse")
            diffuse.inputs["Color"].default_value = (0.8, 0.8, 0.8, 1.0)
            out = nt.nodes.new("ShaderNodeOutputMaterial")
            nt.links.new(diffuse.outputs[0], out.inputs["Surface"])
        data = ob.data
        if len(ob.material_slots) == 0:
            data.materials.append(mat)
            self.changes.push(lambda: data.materials.pop(index=len(data.materials) - 1))
        else:  # empty slots
            for i, sl in enumerate(ob.material_slots):
                if sl.material is None:
                    self.changes.set(sl, "material", mat)
        return [mat]

    def _add_aov_nodes(self, mat):
        """``AOV = ln γ + ln(1 − β·I)`` at the material's first camera hit."""
        nt = mat.node_tree
        nodes = []

        def new(idname, **props):
            n = nt.nodes.new(idname)
            n.name = scene_state.unique_name(set(nt.nodes.keys()), f"{_NODE_PREFIX} {idname}")
            for k, v in props.items():
                setattr(n, k, v)
            nodes.append(n.name)
            return n

        beta = new("ShaderNodeAttribute", attribute_type="OBJECT", attribute_name=BETA_PROP)
        log_g = new("ShaderNodeAttribute", attribute_type="OBJECT",
                    attribute_name=LOG_GAMMA_PROP)
        geo = new("ShaderNodeNewGeometry")
        dot = new("ShaderNodeVectorMath", operation="DOT_PRODUCT")
        nt.links.new(beta.outputs["Vector"], dot.inputs[0])
        nt.links.new(geo.outputs["Incoming"], dot.inputs[1])
        one_minus = new("ShaderNodeMath", operation="SUBTRACT", use_clamp=False)
        one_minus.inputs[0].default_value = 1.0
        nt.links.new(dot.outputs["Value"], one_minus.inputs[1])
        log = new("ShaderNodeMath", operation="LOGARITHM", use_clamp=False)
        log.inputs[1].default_value = math.e
        nt.links.new(one_minus.outputs[0], log.inputs[0])
        add = new("ShaderNodeMath", operation="ADD", use_clamp=False)
        nt.links.new(log.outputs[0], add.inputs[0])
        nt.links.new(log_g.outputs["Fac"], add.inputs[1])
        aov = new("ShaderNodeOutputAOV")
        aov.aov_name = self.aov_names[0]
        nt.links.new(add.outputs[0], aov.inputs["Value"])
        mask = new("ShaderNodeOutputAOV")
        mask.aov_name = self.aov_names[1]
        moves = new("ShaderNodeAttribute", attribute_type="OBJECT", attribute_name=MASK_PROP)
        nt.links.new(moves.outputs["Fac"], mask.inputs["Value"])

        def remove(nt=nt, names=tuple(nodes)):
            for name in names:
                n = nt.nodes.get(name)
                if n is not None:
                    nt.nodes.remove(n)

        self.changes.push(remove)
