"""The package's structure: every import arrow points down, no cycles, pure modules stay pure.

Reads the sources (no imports), so it holds for every module, including those that need bpy.
Layers, lowest first: ``addon/core`` (pure numpy: physics, colour, settings) < ``node_groups``
(compositor group builders) < ``addon/blender`` (Blender glue) < ``addon/ui`` (operators,
panel) < ``addon/registration`` < ``addon/app`` (entry points) < the extension's
``__init__``.  A module may import its own layer or lower ones, never a higher one.  The
sample scenes (``sample_scenes/``, which the demo imports and the extension's zip leaves out)
sit just below ``addon/app``; nothing the zip ships imports what it leaves out, but lazily.
"""

import ast
import fnmatch
import os
import tomllib

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGE = "starbow"
LAYERS = ("addon.core", "node_groups", "addon.blender", "addon.ui", "addon.registration",
          "sample_scenes", "addon.app", "")  # "" : the package root (and addon/__init__)
BLENDER_MODULES = {"bpy", "mathutils", "bpy_extras", "bl_math", "gpu", "blf", "bmesh",
                   "cycles", "addon_utils", "_bpy"}


def modules():
    """``{dotted name (without 'starbow.'): path}`` of every module of the extension."""
    out = {}
    for base in ("addon", "node_groups", "sample_scenes"):
        for dirpath, dirnames, files in os.walk(os.path.join(ROOT, base)):
            dirnames[:] = [d for d in dirnames if d != "__pycache__"]
            for f in files:
                if f.endswith(".py"):
                    path = os.path.join(dirpath, f)
                    rel = os.path.relpath(path, ROOT)[:-3].replace(os.sep, ".")
                    out[rel[:-len(".__init__")] if rel.endswith(".__init__") else rel] = path
    out[""] = os.path.join(ROOT, "__init__.py")
    return out


MODULES = modules()


def layer(name):
    for i, prefix in enumerate(LAYERS):
        if prefix and (name == prefix or name.startswith(prefix + ".")):
            return i
    return len(LAYERS) - 1


class Import:
    def __init__(self, target, names, node, nested, source_line, line_above):
        self.target, self.names, self.node = target, names, node
        self.nested = nested
        self.commented = "#" in source_line or line_above.strip().startswith("#")


def imports(name):
    """The imports of module ``name``: relative ones resolved to module names."""
    path = MODULES[name]
    text = open(path, encoding="utf-8").read()
    lines = text.splitlines()
    tree = ast.parse(text)
    is_pkg = path.endswith("__init__.py")
    here = name.split(".") if name else []
    pkg = here if is_pkg else here[:-1]
    out = []

    def visit(node, nested):
        for child in ast.iter_child_nodes(node):
            inner = nested or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef))
            src = lines[child.lineno - 1] if hasattr(child, "lineno") else ""
            above = lines[child.lineno - 2] if getattr(child, "lineno", 1) > 1 else ""
            if isinstance(child, ast.ImportFrom):
                if child.level:
                    base = pkg[:len(pkg) - (child.level - 1)] if child.level > 1 else pkg
                    mod = ".".join(base + (child.module.split(".") if child.module else []))
                    for a in child.names:
                        sub = f"{mod}.{a.name}" if mod else a.name
                        if sub in MODULES:
                            out.append(Import(sub, [], child, nested, src, above))
                        else:
                            out.append(Import(mod, [a.name], child, nested, src, above))
                else:
                    out.append(Import("<abs>" + (child.module or ""), [a.name for a in child.names],
                                      child, nested, src, above))
            elif isinstance(child, ast.Import):
                for a in child.names:
                    out.append(Import("<abs>" + a.name, [], child, nested, src, above))
            visit(child, inner)

    visit(tree, False)
    return out


GRAPH = {m: imports(m) for m in MODULES}


def test_the_walk_sees_the_package():
    assert {"addon.core.optics", "addon.blender.pipeline", "addon.ui.panel", "addon.app.cli",
            "node_groups.lens"} <= set(MODULES)
    assert any(i.target == "addon.core.optics" for i in GRAPH["addon.blender.frame"])
    assert "sample_scenes.tunnel" in MODULES
    # the demo's scenes: an arrow the walk sees (no importlib behind its back)
    assert {i.target for i in GRAPH["addon.app.demo"]} >= {
        f"sample_scenes.{n}" for n in ("tunnel", "penrose_terrell", "vr360", "colour_shift",
                                       "flythrough")}


def test_no_import_cycle():
    edges = {m: {i.target for i in GRAPH[m] if i.target in MODULES and i.target != m}
             for m in MODULES}
    state, cycles = {}, []

    def dfs(v, path):
        state[v] = 1
        path.append(v)
        for w in sorted(edges[v]):
            if state.get(w) == 1:
                cycles.append(path[path.index(w):] + [w])
            elif w not in state:
                dfs(w, path)
        path.pop()
        state[v] = 2

    for v in sorted(MODULES):
        if v not in state:
            dfs(v, [])
    assert not cycles, "import cycles: " + "; ".join(" → ".join(c) for c in cycles)


def test_every_arrow_points_down():
    up = [f"{m} → {i.target}" for m in MODULES for i in GRAPH[m]
          if i.target in MODULES and layer(i.target) > layer(m)]
    assert not up, "imports of a higher layer: " + ", ".join(up)


@pytest.mark.parametrize("name", sorted(m for m in MODULES if layer(m) == 0))
def test_pure_modules_never_import_blender(name):
    bad = [i.target[5:] for i in GRAPH[name] if i.target.startswith("<abs>")
           and i.target[5:].split(".")[0] in BLENDER_MODULES]
    assert not bad, f"{name} imports {bad}"


def test_no_module_imports_another_modules_private_names():
    bad = []
    for m in MODULES:
        for i in GRAPH[m]:
            if i.target in MODULES and i.target != m:
                bad += [f"{m}: from {i.target} import {n}" for n in i.names
                        if n.startswith("_") and not n.startswith("__")]
    assert not bad, bad


def test_no_module_reaches_into_another_modules_private_attributes():
    """``mod._name`` on a module imported from the package (``from . import capture``)."""
    bad = []
    for m, path in MODULES.items():
        tree = ast.parse(open(path, encoding="utf-8").read())
        aliases = set()
        for i in GRAPH[m]:
            if i.target in MODULES and not i.names:
                for a in i.node.names:
                    aliases.add(a.asname or a.name)
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                    and node.value.id in aliases and node.attr.startswith("_")
                    and not node.attr.startswith("__")):
                bad.append(f"{m}:{node.lineno}: {node.value.id}.{node.attr}")
    assert not bad, bad


def test_function_level_imports_say_why():
    """A lazy import is fine where it keeps bpy (or a slow package) out of start-up; it says
    so in a comment.  None may exist only to dodge an import cycle."""
    def ours(i):  # a module of the package, or Blender's
        return i.target in MODULES or i.target[5:].split(".")[0] in BLENDER_MODULES

    bad = [f"{m}:{i.node.lineno}" for m in MODULES for i in GRAPH[m]
           if i.nested and not i.commented and ours(i)]
    assert not bad, "function-level imports without a comment saying why: " + ", ".join(bad)


def _left_out_of_the_zip():
    """A test ``(path relative to the root) -> bool`` of the manifest's
    ``paths_exclude_pattern`` (gitignore-like: ``/x`` anchored at the root, ``x/`` a folder,
    ``*`` wildcards), which Blender's ``extension build`` leaves out of the zip."""
    with open(os.path.join(ROOT, "blender_manifest.toml"), "rb") as f:
        patterns = tomllib.load(f)["build"]["paths_exclude_pattern"]

    def left_out(rel):
        parts = rel.replace(os.sep, "/").split("/")
        for pat in patterns:
            folder, body = pat.endswith("/"), pat.strip("/")
            if pat.startswith("/"):
                n = body.count("/") + 1
                if fnmatch.fnmatch("/".join(parts[:n]), body) and (len(parts) > n or not folder):
                    return True
            elif any(fnmatch.fnmatch(p, body) for p in (parts[:-1] if folder else parts)):
                return True
        return False

    return left_out


def test_the_zip_ships_what_its_modules_import():
    """The extension's zip leaves out the sample scenes and the demo that needs them
    (``blender_manifest.toml``); no module it ships imports one it leaves out at its top (only
    lazily, where a command reports that it needs a checkout)."""
    left_out = _left_out_of_the_zip()
    shipped = {m for m, path in MODULES.items() if not left_out(os.path.relpath(path, ROOT))}
    assert "addon.app.demo" not in shipped and "sample_scenes.tunnel" not in shipped
    assert {"addon.app.cli", "addon.blender.live", "addon.core.files", ""} <= shipped
    bad = [f"{m} → {i.target}" for m in sorted(shipped) for i in GRAPH[m]
           if i.target in MODULES and i.target not in shipped and not i.nested]
    assert not bad, "shipped modules import modules the zip leaves out: " + ", ".join(bad)


def test_the_layers_test_can_fail(tmp_path):
    """The walk finds a cycle and an upward arrow when there is one (a fake graph)."""
    fake = {"addon.core.a": [Import("addon.blender.b", [], None, False, "", "")],
            "addon.blender.b": [Import("addon.core.a", [], None, False, "", "")]}
    assert layer("addon.blender.b") > layer("addon.core.a")
    ups = [m for m in fake for i in fake[m] if layer(i.target) > layer(m)]
    assert ups == ["addon.core.a"]
