# SPDX-License-Identifier: GPL-3.0-or-later
"""The "Starbow Motion" geometry-nodes group: a moving object as the camera sees it.

Applied (temporarily, by the capture) as the last modifier of an object that moves with
``beta_e``: every vertex of the evaluated rest shape is contracted by ``1/gamma_e`` along
``beta_e`` about the object's origin and moved to where it was when the light now reaching the
camera at ``Observer`` left it (:mod:`starbow.addon.core.moving`, steps 1 and 2).  The mesh is
first subdivided ``Level`` times (linear subdivision: the rest shape is unchanged) so that flat
faces can bend where the exact image does (:func:`starbow.addon.core.moving.refinement_level`).

Inputs (set per object and capture by the Blender glue, not driven):

``Observer``
    The camera's world position at the frame's time.
``Beta``
    The object's velocity over c, world axes.
``Shrink``
    ``1 - 1/gamma_e``, formed without cancellation in Python.
``Inverse Gamma Squared``
    ``1 - |beta_e|^2`` = ``(1 - |beta_e|)(1 + |beta_e|)``.
``Level``
    Subdivision level (0: none).

The light's path length uses the cancellation-free pair of forms of the module docstring of
:mod:`starbow.addon.core.moving`, switched on the sign of ``a.beta_e``.  All arithmetic is
float32 (Blender's geometry nodes): at scene scales of 1e3 units a position is good to ~1e-4.

References
----------
.. [1] J. Terrell, "Invisibility of the Lorentz contraction", Phys. Rev. 116, 1041 (1959).
"""

from __future__ import annotations

import bpy

from .toolkit import Graph, apply_interface, sock

__all__ = ["MOTION_GROUP_NAME", "build_motion_group", "motion_spec"]

MOTION_GROUP_NAME = "Starbow Motion"


def motion_spec():
    """The interface of the motion group (outputs first, as :func:`.toolkit.apply_interface`
    expects)."""
    return [
        sock("OUTPUT", "Geometry", "NodeSocketGeometry"),
        sock("INPUT", "Geometry", "NodeSocketGeometry"),
        sock("INPUT", "Observer", "NodeSocketVector", default=(0.0, 0.0, 0.0),
             description="The camera's world position at the frame's time"),
        sock("INPUT", "Beta", "NodeSocketVector", default=(0.0, 0.0, 0.0),
             description="The object's world-frame velocity over c"),
        sock("INPUT", "Shrink", "NodeSocketFloat", default=0.0,
             description="1 - 1/gamma: the contraction along the velocity"),
        sock("INPUT", "Inverse Gamma Squared", "NodeSocketFloat", default=1.0,
             description="1 - |beta|^2"),
        sock("INPUT", "Level", "NodeSocketInt", default=0, min_value=0, max_value=8,
             description="Linear subdivisions before the vertices are moved"),
    ]


def build_motion_group(name=MOTION_GROUP_NAME):
    """Build (or rebuild in place) the geometry-nodes group ``name``; returns it.

    Raises
    ------
    ValueError
        A node group of that name exists and is not a geometry-nodes group.
    """
    tree = bpy.data.node_groups.get(name)
    if tree is not None and tree.bl_idname != "GeometryNodeTree":
        raise ValueError(f"node group {name!r} exists and is not a geometry-nodes group")
    if tree is None:
        tree = bpy.data.node_groups.new(name, "GeometryNodeTree")
    tree.nodes.clear()
    spec = motion_spec()
    apply_interface(tree, spec)
    g = Graph(tree)
    gi = g.group_input("Group Input", 0, 0)
    out = g.group_output("Group Output", 12, 0)

    self_ob = g.node("GeometryNodeSelfObject", "Self", 0, 1).outputs[0]
    info = g.node("GeometryNodeObjectInfo", "Object Info", 1, 1, transform_space="ORIGINAL")
    g.set(info.inputs["Object"], self_ob)
    matrix, origin = info.outputs["Transform"], info.outputs["Location"]
    inverse = g.node("FunctionNodeInvertMatrix", "Inverse", 2, 2)
    g.set(inverse.inputs["Matrix"], matrix)

    sub = g.node("GeometryNodeSubdivideMesh", "Subdivide", 1, 0)
    g.set(sub.inputs["Mesh"], gi["Geometry"])
    g.set(sub.inputs["Level"], gi["Level"])

    pos = g.node("GeometryNodeInputPosition", "Position", 1, 3).outputs[0]
    world = g.node("FunctionNodeTransformPoint", "To World", 2, 3)
    g.set(world.inputs["Vector"], pos)
    g.set(world.inputs["Transform"], matrix)

    # 1. contraction about the origin: rel - shrink (rel.u) u
    rel = g.vmath("Rel", "SUBTRACT", world.outputs[0], origin, col=3, row=3)
    u = g.vmath("Axis", "NORMALIZE", gi["Beta"], col=3, row=4)
    along = g.vmath("Along", "DOT_PRODUCT", rel, u, col=4, row=3, out=1)
    cut = g.math("Cut", "MULTIPLY", along, gi["Shrink"], col=5, row=3)
    rel_c = g.vmath("Contracted", "SUBTRACT", rel,
                    g.vmath("Cut Vector", "SCALE", u, scale=cut, col=6, row=4), col=6, row=3)
    # 2. light-travel time: a = x' - x_c; tau from (1 - b^2) tau^2 + 2 (a.b) tau - a^2 = 0
    a = g.vmath("A", "SUBTRACT", g.vmath("Point", "ADD", origin, rel_c, col=7, row=3),
                gi["Observer"], col=7, row=2)
    ab = g.vmath("A Dot Beta", "DOT_PRODUCT", a, gi["Beta"], col=8, row=1, out=1)
    a2 = g.vmath("A Squared", "DOT_PRODUCT", a, a, col=8, row=2, out=1)
    root = g.math("Root", "SQRT",
                  g.math("Discriminant", "MULTIPLY_ADD", a2, gi["Inverse Gamma Squared"],
                         g.math("AB Squared", "MULTIPLY", ab, ab, col=8, row=3), col=9, row=3),
                  col=9, row=2)
    tau_pos = g.math("Tau (a.b >= 0)", "DIVIDE", a2,
                     g.math("AB + Root", "ADD", ab, root, col=10, row=2), col=10, row=1)
    tau_neg = g.math("Tau (a.b < 0)", "DIVIDE",
                     g.math("Root - AB", "SUBTRACT", root, ab, col=10, row=4),
                     gi["Inverse Gamma Squared"], col=10, row=3)
    sign = g.node("FunctionNodeCompare", "A.B >= 0", 10, 0, data_type="FLOAT",
                  operation="GREATER_EQUAL")
    g.set(sign.inputs["A"], ab)
    g.set(sign.inputs["B"], 0.0)
    tau = g.node("GeometryNodeSwitch", "Tau", 11, 1, input_type="FLOAT")
    g.set(tau.inputs["Switch"], sign.outputs[0])
    g.set(tau.inputs["False"], tau_neg)
    g.set(tau.inputs["True"], tau_pos)
    seen = g.vmath("Seen", "ADD", gi["Observer"],
                   g.vmath("A - Beta Tau", "SUBTRACT", a,
                           g.vmath("Beta Tau", "SCALE", gi["Beta"], scale=tau.outputs[0],
                                   col=11, row=2), col=11, row=3), col=11, row=4)
    local = g.node("FunctionNodeTransformPoint", "To Local", 11, 5)
    g.set(local.inputs["Vector"], seen)
    g.set(local.inputs["Transform"], inverse.outputs["Matrix"])
    setpos = g.node("GeometryNodeSetPosition", "Set Position", 12, 1)
    g.set(setpos.inputs["Geometry"], sub.outputs[0])
    g.set(setpos.inputs["Position"], local.outputs[0])
    g.set(out["Geometry"], setpos.outputs[0])
    tree.description = ("A moving object as the camera sees it: contracted along its velocity "
                        "and where its light left it")
    return tree
