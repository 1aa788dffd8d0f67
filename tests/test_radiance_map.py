"""The radiance-map file (addon/core/radiance_map.py): a multilayer EXR with one pass per
basis that round-trips and that Blender opens as such; load errors in one line."""

import numpy as np
import pytest

from starbow.addon.core import exr
from starbow.addon.core.radiance_map import RadianceMap


def test_map_file_round_trip_and_blender_sees_one_pass_per_basis(tmp_path, bpy):
    rng = np.random.default_rng(1)
    basis = [rng.random((8, 16, 3), dtype=np.float32) for _ in range(3)]
    rm = RadianceMap(temperatures=[3000, 5900, 6504], basis=basis, combined=sum(basis),
                     default_temperature=6504, observer=(1.0, -2.0, 0.5), face_size=4,
                     frame=7, engine="CYCLES", method="cube", residual=0.01,
                     info={"warnings": ["material 'x' mixes temperatures"]})
    path = tmp_path / "map.exr"
    rm.save(path)
    channels, attrs = exr.read_exr(path)
    assert sorted(channels) == sorted(f"Starbow.{p}.{c}" for p in ("Combined", "T3000", "T5900",
                                                                   "T6504") for c in "RGB")
    assert attrs["starbow/temperatures"] == [3000.0, 5900.0, 6504.0]
    assert attrs["starbow/observer"] == (1.0, -2.0, 0.5)
    for k in ("starbow/default_temperature", "starbow/face_size", "starbow/frame",
              "starbow/engine", "starbow/version", "starbow/format"):
        assert k in attrs
    back = RadianceMap.load(path)
    assert back.temperatures == rm.temperatures and back.observer == rm.observer
    assert (back.frame, back.face_size, back.engine, back.residual) == (7, 4, "CYCLES", 0.01)
    assert back.info["warnings"] == ["material 'x' mixes temperatures"]
    for a, b in zip(back.basis, rm.basis):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(back.basis_for(5900.4), rm.basis[1])
    # Blender opens it as a multilayer image: layer 'Starbow', one pass per basis.
    from starbow.addon.blender import compat  # Blender glue (this test asks for bpy)

    img = bpy.data.images.load(str(path))
    tree = bpy.data.node_groups.new("probe", "CompositorNodeTree")
    node = tree.nodes.new("CompositorNodeImage")
    node.image = img
    assert img.type == "MULTILAYER" and node.layer == "Starbow"
    # (5.0 adds an "Alpha" output after Combined; 5.2 and 5.3 do not.)
    assert compat.image_pass_outputs(node) == ["Combined", "T3000", "T5900", "T6504"]
    bpy.data.node_groups.remove(tree)
    bpy.data.images.remove(img)


def test_map_load_errors_are_one_line(tmp_path):
    with pytest.raises(ValueError, match="no such radiance map"):
        RadianceMap.load(tmp_path / "missing.exr")
    junk = tmp_path / "junk.exr"
    junk.write_bytes(b"hello")
    with pytest.raises(ValueError) as info:
        RadianceMap.load(junk)
    assert "\n" not in str(info.value) and str(junk) in str(info.value)
    plain = tmp_path / "plain.exr"
    exr.write_exr(plain, {c: np.zeros((2, 4), np.float32) for c in "RGB"})
    with pytest.raises(ValueError, match="not a Starbow radiance map"):
        RadianceMap.load(plain)
    with pytest.raises(ValueError, match="distinct and ascending"):
        RadianceMap(temperatures=[5000, 3000], basis=[np.zeros((2, 4, 3))] * 2,
                    combined=np.zeros((2, 4, 3)), default_temperature=6504,
                    observer=(0, 0, 0), face_size=1)
