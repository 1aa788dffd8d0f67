# SPDX-License-Identifier: GPL-3.0-or-later
"""The toolkit Starbow's node groups are built with: a graph helper and interface specs.

Nothing here knows about relativity: :class:`Graph` places named nodes on a grid, links them
and sets constants; an *interface spec* is a list of :func:`sock` and :func:`panel` items that
:func:`apply_interface` makes a node group's interface equal to; :func:`reset_tree` and
:func:`finish` open and close the (re)building of a compositor node group in place.

A builder reads::

    spec = [sock("OUTPUT", "Value", "NodeSocketFloat"),
            sock("INPUT", "X", "NodeSocketFloat", default=1.0)]
    tree = reset_tree("My Group")
    apply_interface(tree, spec)
    g = Graph(tree)
    gi = g.group_input("Group Input", 0, 0)
    g.set(g.group_output("Group Output", 2, 0)["Value"],
          g.math("Double", "MULTIPLY", gi["X"], 2.0, col=1, row=0))
    finish(tree, spec, "Doubles X")
"""

from __future__ import annotations

from contextlib import contextmanager

import bpy

__all__ = [
    "Graph",
    "sock",
    "panel",
    "apply_interface",
    "interface_signature",
    "reset_tree",
    "finish",
    "set_inputs",
]


class Graph:
    """Thin helper over a node tree: named nodes, links, constants, frames and a grid layout.

    Parameters
    ----------
    tree : bpy.types.NodeTree
        The tree nodes are added to.

    Notes
    -----
    Positions are given in grid cells (``col`` to the right, ``row`` downwards; fractions are
    fine), :attr:`COL` × :attr:`ROW` units each.  Between :meth:`frame` and :meth:`end_frame`
    every new node is parented to that frame (frames nest).  Inside :meth:`scope` node names
    get a prefix and positions an offset, so that one building block can be built into a
    tree several times.  Input arguments called ``a``, ``b``, ``x``, ``value`` ... take
    either a socket (linked) or a constant (set as the default); see :meth:`set`.
    """

    COL = 220.0  # horizontal grid step
    ROW = 190.0  # vertical grid step

    def __init__(self, tree):
        self.tree = tree
        self._frame = None
        self._frames = []  # the enclosing frames of the current one
        self._prefix = ""
        self._origin = (0.0, 0.0)

    @contextmanager
    def scope(self, prefix, col=0.0, row=0.0):
        """Build a block inside: node names start with ``"<prefix>: "``, grid positions are
        relative to ``(col, row)`` (in the enclosing scope's grid) and the block's frames sit
        in the current frame."""
        saved = (self._prefix, self._origin, self._frame, self._frames)
        self._prefix = f"{self._prefix}{prefix}: "
        self._origin = (self._origin[0] + col, self._origin[1] + row)
        self._frames = []
        try:
            yield self
        finally:
            self._prefix, self._origin, self._frame, self._frames = saved

    def _name(self, name):
        return f"{self._prefix}{name}"

    def _place(self, n, col, row):
        loc = ((col + self._origin[0]) * self.COL, -(row + self._origin[1]) * self.ROW)
        if self._frame is not None:
            n.parent = self._frame
        if hasattr(n, "location_absolute"):
            n.location_absolute = loc
        else:  # pragma: no cover - older API
            n.location = loc

    # -- nodes ----------------------------------------------------------------------------------
    def frame(self, name, label, col=0.0, row=0.0):
        """Add a frame node and parent the following nodes to it, up to :meth:`end_frame`
        (inside the current frame, if any)."""
        f = self.tree.nodes.new("NodeFrame")
        f.name = self._name(name)
        f.label = label
        f.label_size = 16
        self._place(f, col, row)
        self._frames.append(self._frame)
        self._frame = f
        return f

    def end_frame(self):
        """Stop parenting new nodes to the current frame (back to the enclosing one)."""
        self._frame = self._frames.pop() if self._frames else None

    def node(self, idname, name, col, row, label=None, **props):
        """Add a node of type ``idname`` named ``name`` at grid cell ``(col, row)``.

        Parameters
        ----------
        idname : str
            The node type (``bl_idname``), e.g. ``"ShaderNodeMath"``.
        name : str
            The node's name (unique in the tree; the tests and the asset library refer to it).
        col, row : float
            Grid position.
        label : str, optional
            The label shown in the editor.
        **props
            Node properties to set, e.g. ``operation="ADD"``.

        Returns
        -------
        bpy.types.Node
        """
        n = self.tree.nodes.new(idname)
        n.name = self._name(name)
        if label:
            n.label = label
        for key, value in props.items():
            setattr(n, key, value)
        self._place(n, col, row)
        return n

    def set(self, socket, value):
        """Link ``value`` into ``socket`` if it is a socket, else set the socket's default.

        ``None`` leaves the socket as it is.
        """
        if isinstance(value, bpy.types.NodeSocket):
            self.tree.links.new(value, socket)
        elif value is not None:
            socket.default_value = value

    def math(self, name, op, a, b=None, c=None, col=0, row=0, label=None):
        """A Math node (``operation=op``, no clamping) on ``a``, ``b``, ``c``; its output."""
        n = self.node("ShaderNodeMath", name, col, row, label=label, operation=op)
        n.use_clamp = False
        for i, v in enumerate((a, b, c)):
            self.set(n.inputs[i], v)
        return n.outputs[0]

    def vmath(self, name, op, a, b=None, scale=None, col=0, row=0, label=None, out=0):
        """A Vector Math node on ``a``, ``b`` and ``scale``; its output ``out``.

        ``out=1`` is the float output (``LENGTH``, ``DOT_PRODUCT``, ...).
        """
        n = self.node("ShaderNodeVectorMath", name, col, row, label=label, operation=op)
        self.set(n.inputs[0], a)
        if b is not None:
            self.set(n.inputs[1], b)
        if scale is not None:
            self.set(n.inputs["Scale"], scale)
        return n.outputs[out]

    def combine(self, name, x, y, z, col=0, row=0, label=None):
        """A Combine XYZ node of ``x``, ``y``, ``z``; its vector output."""
        n = self.node("ShaderNodeCombineXYZ", name, col, row, label=label)
        for i, v in enumerate((x, y, z)):
            self.set(n.inputs[i], v)
        return n.outputs[0]

    def separate(self, name, vec, col=0, row=0, label=None):
        """A Separate XYZ node of ``vec``; its outputs (unpack as ``x, y, z``)."""
        n = self.node("ShaderNodeSeparateXYZ", name, col, row, label=label)
        self.set(n.inputs[0], vec)
        return n.outputs

    def menu_switch(self, name, data_type, items, col=0, row=0, label=None):
        """A Menu Switch node of ``data_type`` with the menu ``items``; the node itself.

        Its inputs are ``"Menu"`` and one per item, named after the item.
        """
        n = self.node("GeometryNodeMenuSwitch", name, col, row, label=label)
        n.data_type = data_type
        n.enum_items.clear()
        for item in items:
            n.enum_items.new(item)
        return n

    def map_uv(self, name, image, uv, interpolation, ext_x, ext_y, col=0, row=0, label=None):
        """A Map UV node sampling ``image`` at ``uv``; its image output.

        ``interpolation``, ``ext_x`` and ``ext_y`` are menu items (``"Bilinear"``,
        ``"Repeat"``, ``"Extend"``, ...) or menu sockets.
        """
        n = self.node("CompositorNodeMapUV", name, col, row, label=label)
        self.set(n.inputs["Image"], image)
        self.set(n.inputs["UV"], uv)
        self.set(n.inputs["Interpolation"], interpolation)
        self.set(n.inputs["Extension X"], ext_x)
        self.set(n.inputs["Extension Y"], ext_y)
        return n.outputs["Image"]

    def group(self, name, tree, col=0, row=0, label=None):
        """A group node using the compositor node group ``tree``; the node itself."""
        n = self.node("CompositorNodeGroup", name, col, row, label=label)
        n.node_tree = tree
        return n

    def group_input(self, name, col, row):
        """A Group Input node; its outputs (the group's inputs, by name)."""
        return self.node("NodeGroupInput", name, col, row).outputs

    def group_output(self, name, col, row):
        """A Group Output node; its inputs (the group's outputs, by name)."""
        return self.node("NodeGroupOutput", name, col, row).inputs


# Interface specification: ("socket", in_out, name, socket_type, options) or ("panel", name, [...]).
def sock(in_out, name, socket_type, **options):
    """One socket of an interface spec.

    Parameters
    ----------
    in_out : {'INPUT', 'OUTPUT'}
    name : str
    socket_type : str
        E.g. ``"NodeSocketFloat"``, ``"NodeSocketVector"``, ``"NodeSocketMenu"``.
    **options
        Any of ``default``, ``subtype``, ``description``, ``min_value``, ``max_value``,
        ``hide_value`` (a menu's ``default`` is applied by :func:`finish`, once the menu's
        items are known).

    Returns
    -------
    tuple
        ``("socket", in_out, name, socket_type, options)``.
    """
    return ("socket", in_out, name, socket_type, options)


def panel(name, items, closed=False):
    """A panel of an interface spec holding the socket specs ``items`` (closed by default if
    ``closed``); returns ``("panel", name, items, closed)``."""
    return ("panel", name, items, closed)


def _flatten(spec):
    out = []
    for item in spec:
        if item[0] == "panel":
            out.append(("panel", item[1]))
            out.extend(_flatten(item[2]))
        else:
            out.append(item[:4])
    return out


def interface_signature(tree):
    """What defines ``tree``'s interface layout, in ``items_tree`` order.

    Returns
    -------
    list of tuple
        ``("panel", name)`` or ``("socket", in_out, name, socket_type)`` per item: equal for
        two interfaces that group nodes can be linked to alike (options are left out).
    """
    sig = []
    for item in tree.interface.items_tree:
        if item.item_type == "PANEL":
            sig.append(("panel", item.name))
        else:
            sig.append(("socket", item.in_out, item.name, item.socket_type))
    return sig


def apply_interface(tree, spec):
    """Make ``tree``'s interface equal ``spec`` (a list of :func:`sock` / :func:`panel` items).

    An interface that already matches (names, types, order, panels;
    :func:`interface_signature`) is kept, so links to the group's sockets in other trees
    survive a rebuild; otherwise it is recreated.  Options (defaults, limits, descriptions)
    are (re)applied either way, except menu defaults, which :func:`finish` sets.  Specs list
    the outputs first, as ``items_tree`` does.
    """
    flat = _flatten(spec)  # specs list outputs first, as ``items_tree`` does
    if interface_signature(tree) != flat:
        tree.interface.clear()
        _create_items(tree, spec, None)
    _apply_options(tree, spec)


def _create_items(tree, spec, parent):
    for item in spec:
        if item[0] == "panel":
            new = tree.interface.new_panel(item[1], default_closed=item[3])
            if parent is not None:  # pragma: no cover - no nested panels used
                tree.interface.move_to_parent(new, parent, len(parent.interface_items))
            _create_items(tree, item[2], new)
        else:
            _, in_out, name, socket_type, _opts = item
            tree.interface.new_socket(name, in_out=in_out, socket_type=socket_type,
                                      parent=parent)


def _socket_items(tree):
    return {(s.in_out, s.name): s for s in tree.interface.items_tree if s.item_type == "SOCKET"}


def _apply_options(tree, spec):
    sockets = _socket_items(tree)

    def walk(items):
        for item in items:
            if item[0] == "panel":
                walk(item[2])
                continue
            _, in_out, name, _socket_type, opts = item
            s = sockets[(in_out, name)]
            for key in ("subtype", "description", "min_value", "max_value", "hide_value"):
                if key in opts:
                    setattr(s, key, opts[key])
            # Menu defaults can only be set once the menu's items are known (after linking).
            if "default" in opts and s.socket_type != "NodeSocketMenu":
                s.default_value = opts["default"]

    walk(spec)


def _apply_menu_defaults(tree, spec):
    sockets = _socket_items(tree)
    for item in _walk_sockets(spec):
        _, in_out, name, socket_type, opts = item
        if socket_type == "NodeSocketMenu" and "default" in opts:
            sockets[(in_out, name)].default_value = opts["default"]


def _walk_sockets(spec):
    for item in spec:
        if item[0] == "panel":
            yield from _walk_sockets(item[2])
        else:
            yield item


def reset_tree(name):
    """The compositor node group ``name``, emptied of nodes (created if missing).

    Its interface is left as it is (:func:`apply_interface` keeps it where it matches).

    Raises
    ------
    ValueError
        A node group of that name exists and is not a compositor node group.
    """
    tree = bpy.data.node_groups.get(name)
    if tree is not None and tree.bl_idname != "CompositorNodeTree":
        raise ValueError(f"node group {name!r} exists and is not a compositor node group")
    if tree is None:
        tree = bpy.data.node_groups.new(name, "CompositorNodeTree")
    tree.nodes.clear()
    return tree


def finish(tree, spec, description):
    """Close a build: set the description and the menu defaults of ``spec``, update the tree.

    Menu sockets get their items from the links to Menu Switch / Map UV nodes, so their
    defaults can only be set once the graph is complete.  Returns ``tree``.
    """
    tree.description = description
    _apply_menu_defaults(tree, spec)
    tree.interface_update(bpy.context)
    return tree


def set_inputs(node, values):
    """Set ``values`` (``{input name: value}``) on a group node's input sockets.

    Raises
    ------
    KeyError
        The group has no input of that name.
    """
    for key, value in values.items():
        try:
            socket = node.inputs[key]
        except KeyError:
            group = getattr(getattr(node, "node_tree", None), "name", node.name)
            raise KeyError(f"the group {group!r} has no input {key!r}") from None
        socket.default_value = value
