# SPDX-License-Identifier: GPL-3.0-or-later
"""Print a deterministic description of every node group Starbow builds, for "no behaviour
change" checks of refactors: run it before and after, and ``diff`` the two outputs.

Each group (the lens and Doppler groups in their configurations: 1-4 bases, cross terms, the RGB
panel, the varying-temperature panel; the sub-groups they use) is written as its interface, its
nodes (type, name, every input's default value and every property that differs from a new
node's) and its links, sorted, so that equal trees print equal text::

    .venv/bin/python tools/snapshot_trees.py > before.txt
    ... refactor ...
    .venv/bin/python tools/snapshot_trees.py > after.txt && diff before.txt after.txt

A final line holds the SHA-256 of everything above it.
"""

from __future__ import annotations

import hashlib
import sys

import bpy

from starbow.node_groups import doppler, lens

CONFIGS = [
    dict(n_basis=1), dict(n_basis=3), dict(n_basis=2, cross_terms=[True, False]),
    dict(n_basis=2, rgb_basis=1), dict(n_basis=3, rgb_basis=0, varying=True),
    dict(n_basis=1, varying=True),
]


def _value(v):
    if isinstance(v, str):
        return repr(v)
    try:
        return repr(tuple(round(float(x), 9) for x in v))
    except (TypeError, ValueError):
        pass
    if isinstance(v, float):
        return repr(round(v, 9))
    if isinstance(v, bpy.types.ID):
        return f"<{type(v).__name__} {v.name}>"
    return repr(v)


def describe(tree):
    lines = [f"tree {tree.name} ({tree.bl_idname})"]
    for item in tree.interface.items_tree:
        kind = getattr(item, "in_out", "PANEL")
        extra = ""
        if hasattr(item, "default_value"):
            extra = f" default={_value(item.default_value)}"
        lines.append(f"  iface {kind} {item.name} {getattr(item, 'socket_type', '')}{extra}")
    for node in sorted(tree.nodes, key=lambda n: n.name):
        lines.append(f"  node {node.name} {node.bl_idname} label={node.label!r}")
        for p in node.bl_rna.properties:
            if p.identifier in {"rna_type", "name", "label", "location", "width", "height",
                                "dimensions", "select", "location_absolute", "warning_propagation"}:
                continue
            if p.type in {"POINTER", "COLLECTION"} and p.identifier != "node_tree":
                continue
            try:
                val = getattr(node, p.identifier)
            except AttributeError:
                continue
            if p.identifier == "node_tree":
                val = val.name if val else None
            lines.append(f"    prop {p.identifier}={_value(val)}")
        for i, s in enumerate(node.inputs):
            dv = _value(s.default_value) if hasattr(s, "default_value") else "-"
            lines.append(f"    in {i} {s.identifier} {s.bl_idname} {dv} linked={s.is_linked}")
    for link in sorted(tree.links, key=lambda l: (l.from_node.name, l.from_socket.identifier,
                                                  l.to_node.name, l.to_socket.identifier)):
        lines.append(f"  link {link.from_node.name}.{link.from_socket.identifier} -> "
                     f"{link.to_node.name}.{link.to_socket.identifier}")
    return lines


def main():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    out = []
    for i, cfg in enumerate(CONFIGS):
        lens.build_lens_group(name=f"Lens {i}", **cfg)
        doppler.build_doppler_group(name=f"Doppler {i}", **cfg)
    for tree in sorted(bpy.data.node_groups, key=lambda t: t.name):
        out += describe(tree)
    text = "\n".join(out) + "\n"
    sys.stdout.write(text)
    sys.stdout.write(f"sha256 {hashlib.sha256(text.encode()).hexdigest()}\n")


if __name__ == "__main__":
    main()
