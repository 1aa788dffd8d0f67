"""Which test modules need Blender, read from what they import (nothing is imported or run).

A module *needs Blender* when one of its top-level imports (any import outside a function
body) is one of Blender's modules (:data:`BLENDER_MODULES`), or a module of this repository
that needs Blender: Starbow's own (``starbow.…`` and the package's relative imports), the
support package's (``support.…``), the sample scenes' (``scene_kit``), followed to any depth.
A function-level (lazy) import does not count: a test that needs Blender only inside its body
asks for the ``bpy`` fixture instead (``tests/conftest.py``, which marks both ``blender``).
"""

import ast
import os

from . import ROOT, SAMPLE_SCENES, TESTS

#: Blender's own modules (the bpy wheel's top-level names).
BLENDER_MODULES = frozenset({"bpy", "mathutils", "bpy_extras", "bl_math", "gpu", "blf", "bmesh",
                             "cycles", "addon_utils", "_bpy"})

#: Where an absolute import that is not ``starbow.…`` may resolve in this repository.
SEARCH = (TESTS, SAMPLE_SCENES)


def top_level_imports(tree):
    """``(module, names, level)`` of each import of a parsed module outside any function."""
    out = []

    def visit(node):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
                continue
            if isinstance(child, ast.Import):
                out.extend((a.name, (), 0) for a in child.names)
            elif isinstance(child, ast.ImportFrom):
                out.append((child.module or "", tuple(a.name for a in child.names), child.level))
            visit(child)

    visit(tree)
    return out


def _module_files(base, parts, names):
    """The files that ``import`` of ``base/parts…`` (then ``names`` from it) executes."""
    files = []
    for k in range(len(parts) + 1):  # each package on the way, then the module itself
        here = os.path.join(base, *parts[:k])
        files += [here + ".py"] if k and os.path.isfile(here + ".py") else []
        files += [os.path.join(here, "__init__.py")]
    here = os.path.join(base, *parts)
    files += [os.path.join(here, n + ".py") for n in names]
    files += [os.path.join(here, n, "__init__.py") for n in names]
    return [f for f in files if os.path.isfile(f)]


def resolve(module, names, level, path):
    """The repository files an import in the file ``path`` executes (none for a third-party
    module or one of Blender's)."""
    parts = module.split(".") if module else []
    if level:  # relative: from the file's package, up level - 1
        base = os.path.dirname(path)
        for _ in range(level - 1):
            base = os.path.dirname(base)
        return _module_files(base, parts, names)
    if parts[0] == "starbow":
        return _module_files(ROOT, parts[1:], names)
    for base in SEARCH:
        first = os.path.join(base, parts[0])
        if os.path.isfile(first + ".py") or os.path.isfile(os.path.join(first, "__init__.py")):
            return _module_files(base, parts, names)
    return []


_MEMO = {}  # path -> needs Blender (the files do not change during a run)


def needs_blender(path):
    """Whether importing the Python file ``path`` imports one of Blender's modules."""
    path = os.path.abspath(path)
    if path in _MEMO:
        return _MEMO[path]
    _MEMO[path] = False  # while it is being read (an import cycle adds nothing)
    with open(path, encoding="utf-8") as f:
        tree = ast.parse(f.read(), path)
    found = False
    for module, names, level in top_level_imports(tree):
        if not level and module.split(".")[0] in BLENDER_MODULES:
            found = True
        elif any(needs_blender(f) for f in resolve(module, names, level, path)):
            found = True
        if found:
            break
    _MEMO[path] = found
    return found
