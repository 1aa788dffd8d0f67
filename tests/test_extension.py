"""The extension: Blender's validator accepts it, tools/build_extension.py builds one zip per
platform with that platform's OpenEXR wheels, the zip ships only what it needs, and it installs,
enables and disables cleanly in an isolated bpy session, where Starbow's EXR code runs on the
OpenEXR unpacked from the bundled wheel (the environment's own OpenEXR is hidden there)."""

import importlib.util
import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _build_tool():
    spec = importlib.util.spec_from_file_location("build_extension",
                                                  ROOT / "tools" / "build_extension.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


build_extension = _build_tool()


@pytest.fixture(scope="module")
def built_zips(blender, tmp_path_factory):
    """All platform zips, built by tools/build_extension.py.  The wheels are downloaded into
    wheels/ once (PyPI); without network and without them there, this fails, saying so: an
    extension without its wheels cannot read or write EXR files, so skipping would hide that.
    Blender's validator comes with bpy (the blender fixture)."""
    out = tmp_path_factory.mktemp("ext")
    try:
        return build_extension.build(out, ROOT)
    except build_extension.BuildError as exc:
        pytest.fail(f"cannot build the extension: {exc}", pytrace=False)


@pytest.fixture(scope="module")
def built_zip(built_zips):
    """The zip for the platform these tests run on."""
    return built_zips[build_extension.this_platform()]


def test_one_zip_per_platform_with_its_wheels(built_zips):
    assert sorted(built_zips) == sorted(build_extension.PLATFORMS)
    for plat, z in built_zips.items():
        names = zipfile.ZipFile(z).namelist()
        wheels = sorted(Path(n).name for n in names if n.endswith(".whl"))
        assert len(wheels) == len(build_extension.PYTHON_VERSIONS), (plat, wheels)
        for py in build_extension.PYTHON_VERSIONS:  # exactly one per Python, of this platform
            assert sum(build_extension.wheel_matches(w, py, plat) for w in wheels) == 1, (
                plat, py, wheels)
        manifest = zipfile.ZipFile(z).read("blender_manifest.toml").decode()
        assert f'platforms = ["{plat}"]' in manifest  # the tool's generated section


def test_manifest_lists_the_wheels_that_were_downloaded():
    import tomllib

    m = tomllib.loads((ROOT / "blender_manifest.toml").read_text())
    assert sorted(m["platforms"]) == sorted(build_extension.PLATFORMS)
    assert len(m["wheels"]) == len(build_extension.PLATFORMS) * len(
        build_extension.PYTHON_VERSIONS)
    for w in m["wheels"]:
        assert w.startswith("./wheels/openexr-3.5.3-") and (ROOT / w).is_file(), w


def test_zip_ships_only_the_extension(built_zip):
    names = zipfile.ZipFile(built_zip).namelist()
    assert "blender_manifest.toml" in names and "__init__.py" in names
    assert "addon/core/data/cie1931_2deg.csv" in names
    from starbow.addon.core import rgb_model

    infos = {i.filename: i for i in zipfile.ZipFile(built_zip).infolist()}
    for space in rgb_model.SHIPPED_SPACES:  # every spectral RGB table, whole
        stem = f"addon/core/data/{rgb_model.table_file_stem(space)}"
        assert f"{stem}.json" in names, stem
        assert infos[f"{stem}.npy"].file_size == (ROOT / f"{stem}.npy").stat().st_size, stem
    assert sum(i.file_size for n, i in infos.items() if "/rgb_jakob2019_" in n) < 6_000_000
    for banned in ("tests/", "benchmarks/", "sample_scenes/", "tools/", ".ci/", ".venv/",
                   "dist/", "pyproject.toml", "setup.sh", "constraints.txt",
                   "addon/app/demo.py"):  # the demo needs sample_scenes/: out with them
        assert not any(n.startswith(banned) for n in names), banned
    assert not any("__pycache__" in n for n in names)


def test_manifest_fields():
    import tomllib

    m = tomllib.loads((ROOT / "blender_manifest.toml").read_text())
    assert m["id"] == "starbow" and m["type"] == "add-on"
    assert m["blender_version_min"] == "5.0.0"
    assert m["license"] == ["SPDX:GPL-3.0-or-later"]
    assert "files" in m["permissions"]
    for excluded in ("/wheels/", "wheels/"):  # the wheels must go into the zips
        assert excluded not in m["build"]["paths_exclude_pattern"]


def test_no_bl_info_and_relative_imports_only():
    for py in list((ROOT / "addon").rglob("*.py")) + [ROOT / "__init__.py"] + list(
            (ROOT / "node_groups").rglob("*.py")):
        text = py.read_text()
        assert "bl_info" not in text, py
        for line in text.splitlines():
            s = line.strip()
            assert not s.startswith(("from starbow", "import starbow")), f"{py}: {s}"


@pytest.mark.usefixtures("blender")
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
    user = os.path.realpath(tmp_path / "user")
    assert os.path.realpath(r["exr_module"]).startswith(user)
    # The environment's OpenEXR (r["hidden"]: where it was) was hidden, so none was importable
    # before the install; after it, the one from the extension's wheel is, and Starbow's EXR
    # code wrote and read a file with it.
    assert r["openexr_before_install"] is None
    assert os.path.realpath(r["openexr_file"]).startswith(user), r["openexr_file"]
    assert "site-packages" in r["openexr_file"] and r["openexr_version"] == "3.5.3"
    assert r["exr_round_trip"] and r["exr_attribute"] == [5900.0]
