"""The extension: Blender's validator accepts it, the zip ships only what it needs, and it
installs, enables and disables cleanly in an isolated bpy session."""

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def blender_ext_tool():
    import importlib.util

    spec = importlib.util.find_spec("bpy")
    base = Path(spec.origin).parent
    tool = next(base.glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"), None)
    assert tool is not None, "bpy wheel has no blender_ext.py"
    return tool


@pytest.fixture(scope="module")
def built_zip(tmp_path_factory):
    out = tmp_path_factory.mktemp("ext")
    tool = blender_ext_tool()
    v = subprocess.run([sys.executable, str(tool), "validate", str(ROOT)],
                       capture_output=True, text=True)
    assert v.returncode == 0, v.stdout + v.stderr
    b = subprocess.run([sys.executable, str(tool), "build", "--source-dir", str(ROOT),
                        "--output-dir", str(out)], capture_output=True, text=True)
    assert b.returncode == 0, b.stdout + b.stderr
    zips = list(out.glob("starbow-*.zip"))
    assert len(zips) == 1
    v2 = subprocess.run([sys.executable, str(tool), "validate", str(zips[0])],
                        capture_output=True, text=True)
    assert v2.returncode == 0, v2.stdout + v2.stderr
    return zips[0]


def test_zip_ships_only_the_extension(built_zip):
    names = zipfile.ZipFile(built_zip).namelist()
    assert "blender_manifest.toml" in names and "__init__.py" in names
    assert "addon/core/data/cie1931_2deg.csv" in names
    for banned in ("tests/", "benchmarks/", "sample_scenes/", "tools/", ".ci/", ".venv/",
                   "pyproject.toml", "setup.sh", "constraints.txt"):
        assert not any(n.startswith(banned) for n in names), banned
    assert not any("__pycache__" in n for n in names)


def test_manifest_fields():
    import tomllib

    m = tomllib.loads((ROOT / "blender_manifest.toml").read_text())
    assert m["id"] == "starbow" and m["type"] == "add-on"
    assert m["blender_version_min"] == "5.0.0"
    assert m["license"] == ["SPDX:GPL-3.0-or-later"]
    assert "files" in m["permissions"]


def test_no_bl_info_and_relative_imports_only():
    for py in list((ROOT / "addon").rglob("*.py")) + [ROOT / "__init__.py"] + list(
            (ROOT / "node_groups").rglob("*.py")):
        text = py.read_text()
        assert "bl_info" not in text, py
        for line in text.splitlines():
            s = line.strip()
            assert not s.startswith(("from starbow", "import starbow")), f"{py}: {s}"


def test_install_enable_disable_in_isolated_session(built_zip, tmp_path):
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path / "user"))
    p = subprocess.run([sys.executable, str(ROOT / "tests/helpers/ext_install.py"),
                        str(built_zip)], capture_output=True, text=True, env=env, timeout=300)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    line = next(l for l in p.stdout.splitlines() if l.startswith("REPORT"))
    r = json.loads(line[len("REPORT"):])
    assert r["install"] == ["FINISHED"]
    assert r["enabled_after_install"] and r["has_props"] and r["panel"]
    assert r["velocity"] == pytest.approx([0.1, 0.2, 0.3], abs=1e-6)
    assert not r["enabled_after_disable"]
    assert not r["props_after_disable"] and not r["panel_after_disable"]
    assert r["reenabled"]
    # Installed into the isolated user folder, not next to the sources.
    assert any((tmp_path / "user").rglob("blender_manifest.toml"))
