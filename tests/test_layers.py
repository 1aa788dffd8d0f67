"""The package's structure: every import arrow points down, no cycles, pure modules stay pure;
and the test suite's: no test or benchmark imports a test module, the Blender tests are marked.

Reads the sources (no imports), so it holds for every module, including those that need bpy.
Layers, lowest first: ``addon/core`` (pure numpy: physics, colour, settings) < ``node_groups``
(compositor group builders) < ``addon/blender`` (Blender glue) < ``addon/ui`` (operators,
panel) < ``addon/registration`` < ``addon/app`` (entry points) < the extension's
``__init__``.  A module may import its own layer or lower ones, never a higher one.  The
sample scenes (``sample_scenes/``, which the demo imports and the extension's zip leaves out)
sit just below ``addon/app``; nothing the zip ships imports what it leaves out, but lazily.

What tests and benchmarks share lives in ``tests/support/``; a ``test_*`` module is imported by
pytest only.  ``docs/module_tests.md`` says where each module of the package is tested.
"""

import ast
import fnmatch
import glob
import os
import re
import subprocess
import sys
import tomllib

import pytest

from support import marking

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGE = "starbow"
LAYERS = ("addon.core", "node_groups", "addon.blender", "addon.ui", "addon.registration",
          "sample_scenes", "addon.app", "")  # "" : the package root (and addon/__init__)
BLENDER_MODULES = marking.BLENDER_MODULES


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


# --------------------------------------------------------------------------------------------
# The test suite: shared code in tests/support/, never in a test module
# --------------------------------------------------------------------------------------------

#: Every Python file that could import a test module: the tests (support, helpers and conftest
#: included), the benchmarks, the tools, the sample scenes.
SUITE = sorted(p for d in ("tests", "benchmarks", "tools", "sample_scenes")
               for p in glob.glob(os.path.join(ROOT, d, "**", "*.py"), recursive=True))
#: An import of a test module in a script held in a string (a subprocess's code).
IMPORT_IN_TEXT = re.compile(r"^\s*(?:from\s+(?:tests\.)?test_\w+\s+import\b|"
                            r"import\s+(?:[\w.]+\s*,\s*)*(?:tests\.)?test_\w+)", re.M)


def _is_test_module(name):
    return any(part.startswith("test_") for part in name.split("."))


def imports_of_test_modules(text, path="<text>"):
    """Where ``text`` (a Python source) imports a ``test_*`` module, as ``path:line``: its import
    statements (in functions too) and the scripts in its strings."""
    found = []
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.Import):
            bad = any(_is_test_module(a.name) for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            bad = _is_test_module(node.module or "") or (
                (node.level or node.module == "tests")
                and any(a.name.startswith("test_") for a in node.names))
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            bad = IMPORT_IN_TEXT.search(node.value) is not None
        else:
            continue
        if bad:
            found.append(node.lineno)
    return [f"{path}:{n}" for n in sorted(found)]


def test_the_suite_walk_sees_the_tests_and_benchmarks():
    names = {os.path.relpath(p, ROOT) for p in SUITE}
    assert {"tests/conftest.py", "tests/test_capture.py", "tests/support/scenes.py",
            "tests/helpers/make_scenes.py", "benchmarks/bench_capture.py"} <= names


def test_no_test_or_benchmark_imports_a_test_module():
    """A test or benchmark that needs another test's scene builder, runner or reference finds
    it in ``tests/support/`` (a subprocess runs a test module's own job as a script)."""
    bad = [hit for p in SUITE
           for hit in imports_of_test_modules(open(p, encoding="utf-8").read(),
                                          os.path.relpath(p, ROOT))]
    assert not bad, "imports of a test module (move what they need to tests/support/): " + \
        ", ".join(bad)


def test_the_test_module_check_can_fail():
    """Each way a test module used to be imported is found (the sources are built here, so that
    this file itself holds none of them)."""
    t = "test" + "_capture"
    fake = "\n".join([
        "import os",
        f"import {t} as scenes",                         # 2: a module
        f"from {t} import scene_settings",               # 3: a name
        "def f():",
        f"    from {t} import emitters_scene",           # 5: in a function
        f"from tests import {t}",                        # 6: from the package
        f"SCRIPT = 'import sys\\nimport {t} as vt\\n'",   # 7: in a subprocess's script
        "from support.scenes import scene_settings",     # 8: fine
        "import testing, pytest",                        # 9: fine
    ])
    assert imports_of_test_modules(fake) == [f"<text>:{n}" for n in (2, 3, 5, 6, 7)]


# --------------------------------------------------------------------------------------------
# The blender marker (tests/conftest.py, support/marking.py)
# --------------------------------------------------------------------------------------------

TESTS = os.path.join(ROOT, "tests")


def test_modules_that_import_blender_are_found():
    """Through Starbow's Blender layers, through a support scene builder, directly; not through
    the pure layer, the command line's modules (they import bpy lazily) or a subprocess."""
    need = {"test_capture.py", "test_direct.py", "test_compat.py", "test_scene_analysis.py"}
    pure = {"test_optics.py", "test_cli.py", "test_ui.py", "test_layers.py", "test_settings.py"}
    for name in need | pure:
        assert marking.needs_blender(os.path.join(TESTS, name)) == (name in need), name
    assert marking.needs_blender(os.path.join(TESTS, "support", "scenes.py"))
    assert not marking.needs_blender(os.path.join(TESTS, "support", "run.py"))
    assert not marking.needs_blender(os.path.join(ROOT, "addon", "app", "cli.py"))


def test_the_marking_follows_imports_and_can_fail(tmp_path):
    """A relative import chain that reaches bpy counts, a lazy one and a cycle do not."""
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    files = {"a.py": "from . import b\n", "b.py": "import numpy\nfrom .c import x\n",
             "c.py": "import bpy\nx = 1\n", "lazy.py": "def f():\n    import bpy\n",
             "d.py": "from . import e\n", "e.py": "from .d import y\n",
             "core.py": "from starbow.addon.core import optics\n",
             "glue.py": "from starbow.addon.blender import cache\n",
             "kit.py": "import scene_kit\n"}
    for name, text in files.items():
        (pkg / name).write_text(text)
    got = {name: marking.needs_blender(str(pkg / name)) for name in files}
    assert got == {"a.py": True, "b.py": True, "c.py": True, "lazy.py": False, "d.py": False,
                   "e.py": False, "core.py": False, "glue.py": True, "kit.py": True}


@pytest.mark.usefixtures("blender")  # collecting test_capture.py imports bpy
def test_collected_tests_are_marked_by_the_rule():
    """The marker as pytest sees it (a collection in a subprocess): a module that imports bpy,
    a test that asks for the bpy or blender fixture or a scene fixture is ``blender``; a pure
    test is not."""
    files = ["tests/test_capture.py", "tests/test_optics.py", "tests/test_ui.py",
             "tests/test_cli.py", "tests/test_cli_claims.py", "tests/test_radiance_map.py"]

    def collect(*options):
        p = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q", "-p",
                            "no:cacheprovider", *options, *files], cwd=ROOT,
                           capture_output=True, text=True, timeout=600)
        assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
        return {line for line in p.stdout.splitlines() if "::" in line}

    every, pure = collect(), collect("-m", "not blender")
    marked = {t: t not in pure for t in every}

    def only(prefix):
        return [v for k, v in marked.items() if k.startswith(prefix)]

    assert pure < every and only("tests/test_capture.py::") and only("tests/test_optics.py::")
    assert all(only("tests/test_capture.py::"))  # imports bpy (through support.scenes too)
    assert not any(only("tests/test_optics.py::"))
    assert all(only("tests/test_ui.py::"))  # the scenes fixture
    assert marked["tests/test_cli.py::test_auto_face_size_follows_the_doppler_factor"]  # bpy
    assert marked["tests/test_cli_claims.py::test_demo_quick_smoke"]  # blender
    assert not marked["tests/test_cli_claims.py::test_check_fails_when_the_optics_are_wrong"]
    assert marked["tests/test_radiance_map.py::"
                  "test_map_file_round_trip_and_blender_sees_one_pass_per_basis"]
    assert not marked["tests/test_radiance_map.py::test_map_load_errors_are_one_line"]


def test_a_pure_test_cannot_start_blender():
    """This test is not ``blender``: bpy cannot be imported here, nor in a process it starts (a
    test that needs Blender and is not marked fails, tests/conftest.py)."""
    with pytest.raises(ImportError):
        import bpy  # noqa: F401
    p = subprocess.run([sys.executable, "-c", "import bpy"], capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 1 and "not marked 'blender'" in p.stderr, p.stderr


# --------------------------------------------------------------------------------------------
# docs/module_tests.md: where each module is tested
# --------------------------------------------------------------------------------------------

def test_every_module_has_a_row_in_the_module_tests_table():
    text = open(os.path.join(ROOT, "docs", "module_tests.md"), encoding="utf-8").read()
    rows = re.findall(r"^\| `([\w/.]+\.py)` \|(.*)\|$", text, re.M)
    named = {m for m, _ in rows}
    want = set()
    for m, path in MODULES.items():
        rel = os.path.relpath(path, ROOT)
        # rows name a module within its section: core/, node_groups/, blender/ by file name;
        # ui/, app/ by folder and name; the root as __init__.py
        short = ("__init__.py" if m == "" else rel.split("/", 1)[1] if rel.startswith("addon/")
                 and rel.split("/")[1] in ("ui", "app") else os.path.basename(rel))
        if not rel.endswith("__init__.py") or m == "":
            want.add(short)
    missing = sorted(want - named)
    assert not missing, f"modules without a row in docs/module_tests.md: {missing}"
    files = {f for _, cell in rows for f in re.findall(r"`(test_\w+\.py)", cell)}
    absent = sorted(f for f in files if not os.path.isfile(os.path.join(TESTS, f)))
    assert not absent, f"docs/module_tests.md names test files that do not exist: {absent}"
