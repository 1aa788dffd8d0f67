"""Radiance-map geometry (equirect, cube faces, stitching) and the camera model."""

import math

import numpy as np
import pytest

from starbow.addon.core import camera as cam_mod
from starbow.addon.core import sphere


def smooth_field(d):
    """A smooth RGB function of direction with structure everywhere (no symmetry to hide errors)."""
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    return np.stack([1 + 0.5 * np.sin(3 * x + 2 * y), 1 + 0.5 * np.cos(2 * y - 3 * z),
                     1 + 0.4 * x * z + 0.3 * y], axis=-1)


def test_equirect_convention_matches_blender_world_texture():
    uv = sphere.direction_to_equirect_uv(np.array([[1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1.0]]))
    assert np.allclose(uv[0], [0.5, 0.5])
    assert np.allclose(uv[1], [0.25, 0.5])
    assert np.allclose(uv[2], [0.75, 0.5])
    assert uv[3][1] == pytest.approx(1.0)


def test_equirect_round_trip():
    rng = np.random.default_rng(0)
    d = rng.normal(size=(1000, 3))
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    back = sphere.equirect_uv_to_direction(sphere.direction_to_equirect_uv(d))
    assert np.allclose(back, d, atol=1e-12)


def test_face_rotation_matrices_are_proper_and_look_forward():
    for f in sphere.CUBE_FACES:
        r = f.rotation_matrix()
        assert np.allclose(r.T @ r, np.eye(3)) and np.linalg.det(r) == pytest.approx(1.0)
        assert np.allclose(-r[:, 2], f.forward)
        # The centre pixel of a face render looks along the face's axis.
        d = sphere.face_directions(f, 4, margin=1)
        assert np.allclose((d[2, 2] + d[3, 3] + d[2, 3] + d[3, 2]) / 4 / np.linalg.norm(
            (d[2, 2] + d[3, 3] + d[2, 3] + d[3, 2]) / 4), f.forward, atol=1e-12)


@pytest.mark.parametrize("margin", [1, 2])
def test_stitch_is_seamless_against_the_analytic_field(margin):
    n = 64
    faces = {f.name: smooth_field(sphere.face_directions(f, n, margin)).astype(np.float32)
             for f in sphere.CUBE_FACES}
    m = sphere.stitch_cube_to_equirect(faces, n, margin)
    assert m.shape == (2 * n, 4 * n, 3)
    expected = smooth_field(sphere.equirect_directions(4 * n, 2 * n))
    err = np.abs(m - expected).max(axis=-1)
    # Bilinear error of this field at 64 px faces is ~1e-3; seams and poles are no worse.
    assert err.max() < 3e-3
    d = sphere.equirect_directions(4 * n, 2 * n)
    a = np.sort(np.abs(d), axis=-1)
    near_seam = (a[..., 2] - a[..., 1]) < 0.02
    assert err[near_seam].max() < 3e-3
    assert err[:2].max() < 3e-3 and err[-2:].max() < 3e-3


def test_stitch_reads_each_face_at_its_own_size():
    """Faces of different sizes (a shot's per-face densities): each is read at its own scale,
    so the map matches the analytic field everywhere, within each face's bilinear error."""
    sizes = dict(zip([f.name for f in sphere.CUBE_FACES], (96, 16, 40, 64, 24, 80)))
    faces = {f.name: smooth_field(sphere.face_directions(f, sizes[f.name], 1)).astype(np.float32)
             for f in sphere.CUBE_FACES}
    n = max(sizes.values())
    m = sphere.stitch_cube_to_equirect(faces, n, 1)
    assert m.shape == (2 * n, 4 * n, 3)
    d = sphere.equirect_directions(4 * n, 2 * n)
    err = np.abs(m - smooth_field(d)).max(axis=-1)
    axis = np.argmax(np.abs(d), axis=-1)
    for f in sphere.CUBE_FACES:
        k = int(np.flatnonzero(f.forward)[0])
        sel = (axis == k) & (np.sign(d[..., k]) == f.forward[k])
        # Bilinear error scales as 1/N²: 16-px faces ≈ 36× the 96-px face's.
        assert err[sel].max() < 3e-3 * (64 / sizes[f.name]) ** 2, f.name


def test_stitch_needs_a_margin():
    faces = {f.name: np.zeros((4, 4, 3), np.float32) for f in sphere.CUBE_FACES}
    with pytest.raises(ValueError, match="margin"):
        sphere.stitch_cube_to_equirect(faces, 4, 0)


def test_sample_equirect_wraps_u_and_clamps_at_poles():
    w, h = 256, 128
    img = smooth_field(sphere.equirect_directions(w, h))
    rng = np.random.default_rng(2)
    d = rng.normal(size=(2000, 3))
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    # Include the -X seam and the poles.
    d = np.concatenate([d, [[-1, 1e-9, 0], [-1, -1e-9, 0], [0, 0, 1], [0, 0, -1]]])
    err = np.abs(sphere.sample_equirect(img, d) - smooth_field(d)).max(axis=-1)
    assert err[:-2].max() < 2e-3  # the -X seam is continuous: u wraps
    # At the poles the map's top and bottom rows lie half a row (0.7 degrees) away and vary with
    # longitude: the error is bounded by |grad f| (< 3.6 here) times that angle.
    assert err[-2:].max() < 3.6 * math.radians(180 / h / 2)


def test_camera_principal_ray_and_field_of_view():
    c = cam_mod.CameraModel(200, 100, lens=36.0, sensor_width=36.0)
    d = c.camera_directions()
    # Horizontal fit: tan(half fov) = 36 / (2*36) = 0.5 at the image's left and right edges.
    left_edge = d[50, 0]
    x_at_edge = left_edge[0] / -left_edge[2]
    assert x_at_edge == pytest.approx(-0.5 + 0.5 / 200, abs=1e-12)
    assert np.allclose(c.view_direction, [0, 0, -1])
    # Top row first: row 0 looks up.
    assert d[0, 100, 1] > 0 > d[-1, 100, 1]


def test_camera_shift_and_vertical_fit():
    c = cam_mod.CameraModel(100, 200, lens=50.0, sensor_width=36.0, shift_x=0.1)
    sx, sy, ox, oy = c.plane_params()
    # AUTO fit with a portrait image: the sensor width spans the height (200 px).
    assert sx == pytest.approx(36 / (200 * 50))
    centre_x = (50) * sx + ox
    assert centre_x == pytest.approx(0.1 * 36 / 50)


def test_camera_equirect_projection_centre_is_view_direction():
    rot = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0.0]])  # Blender's default camera pose: looks +Y
    c = cam_mod.CameraModel(64, 32, projection="EQUIRECT", rotation=rot)
    d = c.world_directions()
    centre = d[15:17, 31:33].mean(axis=(0, 1))
    assert np.allclose(centre / np.linalg.norm(centre), [0, 1, 0], atol=1e-2)
    assert d[0, 32, 2] > 0.99  # top row looks up


def test_camera_bad_input():
    with pytest.raises(ValueError, match="resolution"):
        cam_mod.CameraModel(0, 10)
    with pytest.raises(ValueError, match="projection"):
        cam_mod.CameraModel(10, 10, projection="FISHEYE")
    with pytest.raises(ValueError, match="rotation"):
        cam_mod.CameraModel(10, 10, rotation=np.full((3, 3), np.nan))
