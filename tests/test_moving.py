"""Objects that move (addon/core/moving.py) against independent references.

The references here do not restate the module's formulas: the light's emission time is found by
bisection on the light-cone condition itself, the emitter's Doppler factor by Lorentz-boosting
the photon's four-momentum into the emitter's frame, the contraction by measuring lengths, and
the refinement rule's promise by sampling the exact image of each edge densely.
"""

import math
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from starbow.addon.core import moving
from starbow.addon.core.camera import CameraModel
from starbow.addon.core.errors import StarbowError


def boost(beta):
    """The 4×4 Lorentz boost (c = 1) into the frame moving with ``beta`` (t, x, y, z)."""
    b = np.asarray(beta, float)
    s = np.linalg.norm(b)
    g = 1 / math.sqrt(1 - s * s)
    L = np.eye(4)
    L[0, 0] = g
    L[0, 1:] = L[1:, 0] = -g * b
    if s > 0:
        L[1:, 1:] += (g - 1) * np.outer(b, b) / (s * s)
    return L


def emission_time_by_bisection(x0, beta, observer):
    """The path length τ ≥ 0 with |x0 + β(−τ) − observer| = τ, found by bisection."""
    x0, beta, observer = (np.asarray(v, float) for v in (x0, beta, observer))

    def f(tau):  # increasing in τ for |β| < 1
        return tau - np.linalg.norm(x0 - beta * tau - observer)

    lo, hi = 0.0, 1.0
    while f(hi) < 0:
        hi *= 2
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if f(mid) < 0 else (lo, mid)
    return 0.5 * (lo + hi)


vectors = st.tuples(*[st.floats(-20, 20, allow_nan=False)] * 3)


def velocities():
    return st.tuples(*[st.floats(-0.57, 0.57)] * 3)


# -- light-travel time ----------------------------------------------------------------------

def test_the_abeam_example_of_the_docs():
    """At β = 0.8 an object 6 units abeam is seen 8 units behind, light 10 units old."""
    seen = moving.seen_positions([[0.0, 6.0, 0.0]], [0, 6, 0], [0.8, 0, 0], [0, 0, 0])
    np.testing.assert_allclose(seen, [[-8.0, 6.0, 0.0]], atol=1e-12)
    assert moving.light_path_length([0.0, 6.0, 0.0], [0.8, 0, 0]) == pytest.approx(10.0)


@settings(max_examples=200, deadline=None)
@given(a=vectors, beta=velocities())
def test_light_path_length_solves_the_light_cone_equation(a, beta):
    tau = float(moving.light_path_length(a, beta))
    ref = emission_time_by_bisection(a, beta, (0, 0, 0))
    assert tau == pytest.approx(ref, rel=1e-9, abs=1e-9)
    # the emitted point lies on the past light cone: |a − βτ| = τ
    assert np.linalg.norm(np.asarray(a) - np.asarray(beta) * tau) == pytest.approx(
        tau, rel=1e-9, abs=1e-9)


def test_light_path_length_is_exact_at_the_extremes():
    """Both forms, either side of a·β = 0, near |β| = 1: against exact rational arithmetic."""
    for a, beta in (((3.0, 0.0, 0.0), (0.9999, 0.0, 0.0)),   # ahead of the motion
                    ((-3.0, 0.0, 0.0), (0.9999, 0.0, 0.0)),  # behind
                    ((1e-3, 5.0, 0.0), (0.9999, 0.0, 0.0)),  # abeam
                    ((0.0, 0.0, 0.0), (0.5, 0.0, 0.0))):     # at the camera
        tau = float(moving.light_path_length(a, beta))
        ref = emission_time_by_bisection(a, beta, (0, 0, 0))
        assert tau == pytest.approx(ref, rel=1e-12, abs=1e-15)
    # a point straight ahead moving toward the camera at 1 − 1e-4: τ = a/(1 + β) exactly
    a, b = Fraction(3), Fraction(9999, 10000)
    tau = float(moving.light_path_length([-3.0, 0.0, 0.0], [0.9999, 0.0, 0.0]))
    assert tau == pytest.approx(float(a / (1 - b)), rel=1e-12)  # receding: a/(1 − β)
    tau = float(moving.light_path_length([3.0, 0.0, 0.0], [-0.9999, 0.0, 0.0]))
    assert tau == pytest.approx(float(a / (1 - b)), rel=1e-12)
    tau = float(moving.light_path_length([3.0, 0.0, 0.0], [0.9999, 0.0, 0.0]))
    assert tau == pytest.approx(float(a / (1 + b)), rel=1e-14)


def test_light_path_length_broadcasts():
    a = np.random.default_rng(1).normal(size=(4, 5, 3))
    tau = moving.light_path_length(a, (0.3, -0.2, 0.5))
    assert tau.shape == (4, 5)
    assert float(tau[2, 3]) == float(moving.light_path_length(a[2, 3], (0.3, -0.2, 0.5)))


def test_at_rest_is_the_identity_bit_for_bit():
    pts = np.random.default_rng(2).normal(size=(50, 3)) * 7
    for f in (lambda: moving.seen_positions(pts, (1, 2, 3), (0, 0, 0), (4, 5, 6)),
              lambda: moving.contract(pts, (1, 2, 3), (0, 0, 0))):
        out = f()
        assert out.dtype == np.float64 and np.array_equal(out, pts)
    assert np.array_equal(moving.emitter_doppler((0, 0, 0), pts / 7), np.ones(50))
    assert moving.chord_error(pts, [[0, 1], [1, 2]], (0, 0, 0), (0, 0, 0), (5, 5, 5)) == 0.0


# -- contraction --------------------------------------------------------------------------

@settings(max_examples=100, deadline=None)
@given(p=vectors, q=vectors, beta=velocities())
def test_contraction_shortens_only_along_the_motion(p, q, beta):
    b = np.asarray(beta)
    s = np.linalg.norm(b)
    if s < 1e-6:
        return
    u = b / s
    g = 1 / math.sqrt(1 - s * s)
    pc, qc = moving.contract([p, q], (0.5, -1.0, 2.0), beta)
    d, dc = np.subtract(q, p), qc - pc
    assert dc @ u == pytest.approx((d @ u) / g, abs=1e-9)
    np.testing.assert_allclose(dc - (dc @ u) * u, d - (d @ u) * u, atol=1e-9)
    # the origin stays
    np.testing.assert_allclose(moving.contract([(0.5, -1.0, 2.0)], (0.5, -1.0, 2.0), beta),
                               [(0.5, -1.0, 2.0)], atol=1e-15)


def test_contraction_and_delay_are_both_needed():
    """A rod along its motion, passing abeam: contraction alone, delay alone and both give
    three different images, and only 'both' matches a worldline computation."""
    beta = np.array([0.9, 0.0, 0.0])
    g = 1 / math.sqrt(1 - 0.81)
    rod = np.array([[-1.0, 5.0, 0.0], [1.0, 5.0, 0.0]])  # rest length 2, centre at (0, 5, 0)
    both = moving.seen_positions(rod, (0, 5, 0), beta, (0, 0, 0))
    only_contraction = moving.contract(rod, (0, 5, 0), beta)
    only_delay = rod - beta * moving.light_path_length(rod, beta)[:, None]
    # the worldline reference: each end moves as x_end(t) = x_end(0)/γ-contracted + β t
    ref = []
    for end in rod:
        x0 = np.array([end[0] / g, end[1], end[2]])
        tau = emission_time_by_bisection(x0, beta, (0, 0, 0))
        ref.append(x0 - beta * tau)
    np.testing.assert_allclose(both, ref, atol=1e-9)
    assert np.abs(only_contraction - ref).max() > 1.0
    assert np.abs(only_delay - ref).max() > 0.5


# -- the emitter's Doppler factor ------------------------------------------------------------

@settings(max_examples=200, deadline=None)
@given(beta=velocities(), k=st.tuples(*[st.floats(-1, 1)] * 3))
def test_emitter_doppler_is_the_boosted_photon_energy(beta, k):
    k = np.asarray(k, float)
    n = np.linalg.norm(k)
    if n < 1e-3:
        return
    k = k / n
    # photon toward the camera in S: four-momentum (E, p) = (1, k); in the emitter's frame
    # its energy is E'; λ_S / λ_emitted = E' / E = D_e
    e_rest = (boost(beta) @ np.concatenate([[1.0], k]))[0]
    assert float(moving.emitter_doppler(beta, k)) == pytest.approx(e_rest, rel=1e-12)


def test_emitter_doppler_public_numbers():
    """β = 0.9: ahead γ(1 − β) = 0.2294, behind γ(1 + β) = 4.359, abeam in S γ = 2.294 (light
    seen perpendicular to the motion in S shows the transverse shift ν_S/ν_rest = 1/γ)."""
    d = moving.emitter_doppler((0.9, 0, 0), [[1, 0, 0], [-1, 0, 0], [0, 1, 0]])
    np.testing.assert_allclose(d, [0.22942, 4.35890, 2.29416], atol=5e-5)
    assert float(np.prod(d[:2])) == pytest.approx(1.0, rel=1e-12)
    assert np.allclose(moving.log_emitter_doppler((0.9, 0, 0), [[0, 1, 0]]), math.log(d[2]))


def test_emitter_doppler_has_no_cancellation_near_c():
    b = 1 - 1e-9
    d = float(moving.emitter_doppler((b, 0, 0), (1.0, 0.0, 0.0)))
    exact = math.sqrt((1 - b) / (1 + b))  # γ(1 − β), formed exactly
    assert d == pytest.approx(exact, rel=1e-7)


def test_photon_directions_point_at_the_camera():
    k = moving.photon_directions([[0, 5, 0], [3, 0, 4]], (0, 0, 0))
    np.testing.assert_allclose(k, [[0, -1, 0], [-0.6, 0, -0.8]])


# -- refinement ----------------------------------------------------------------------------

def exact_error_px(points, edges, origin, beta, observer, level, pixel_angle, samples=64):
    """The largest angular distance (px) of the exact image of each edge from the polyline
    of its 2**level mapped segments, sampled densely."""
    p = np.asarray(points, float)
    worst = 0.0
    n = 2 ** level
    for i, j in edges:
        t = np.linspace(0, 1, n * samples + 1)
        exact = moving.seen_positions(p[i] + t[:, None] * (p[j] - p[i]), origin, beta,
                                      observer) - observer
        knots = exact[::samples]
        seg = np.minimum(np.arange(len(t)) // samples, n - 1)
        f = (t * n - seg)[:, None]
        chord = knots[seg] * (1 - f) + knots[seg + 1] * f
        u = exact / np.linalg.norm(exact, axis=1, keepdims=True)
        v = chord / np.linalg.norm(chord, axis=1, keepdims=True)
        worst = max(worst, float(np.max(np.arccos(np.clip((u * v).sum(1), -1, 1)))))
    return worst / pixel_angle


@pytest.mark.parametrize("beta", [(0.5, 0, 0), (0.9, 0, 0), (0.6, 0.0, 0.6)])
def test_refinement_level_keeps_the_promised_error(beta):
    # the edges of a 2-unit cube passing 6 units abeam
    c = np.array([[x, y, z] for x in (-1, 1) for y in (5, 7) for z in (-1, 1)], float)
    edges = [(i, j) for i in range(8) for j in range(i + 1, 8)
             if np.count_nonzero(c[i] != c[j]) == 1]
    origin, obs, pix = (0, 6, 0), np.zeros(3), 2e-3
    level, predicted = moving.refinement_level(c, edges, origin, beta, obs, pix)
    measured = exact_error_px(c, edges, origin, beta, obs, level, pix)
    assert level >= 1
    assert measured <= 0.3  # the tolerance 0.25 px, with the rule's estimate's slack
    assert measured == pytest.approx(predicted, rel=0.5)
    if level > 0:  # one level less would not do
        assert exact_error_px(c, edges, origin, beta, obs, level - 1, pix) > 0.25


def test_refinement_level_caps_and_checks():
    c = [[-1, 6, -1], [1, 6, -1]]
    level, err = moving.refinement_level(c, [[0, 1]], (0, 6, 0), (0.99, 0, 0), (0, 0, 0),
                                         1e-6, max_level=2)
    assert level == 2 and err > 0.25
    with pytest.raises(ValueError, match="pixel_angle"):
        moving.refinement_level(c, [[0, 1]], (0, 6, 0), (0.5, 0, 0), (0, 0, 0), 0.0)
    assert moving.refinement_level(c, [], (0, 6, 0), (0.5, 0, 0), (0, 0, 0), 1e-3) == (0, 0.0)


# -- bad input ----------------------------------------------------------------------------

@pytest.mark.parametrize("beta, match", [
    ((0.8, 0.8, 0.0), r"'Cube': \|velocity\| = 1.131 is above the limit 0.9999"),
    ((0.99995, 0.0, 0.0), r"1 is above the limit 0.9999"),
    ((float("nan"), 0.0, 0.0), "NaN or infinite"),
    ((0.1, 0.2), "3 numbers"),
])
def test_check_object_velocity_refuses_bad_values(beta, match):
    with pytest.raises(StarbowError, match=match):
        moving.check_object_velocity(beta, "Cube")


def test_check_object_velocity_accepts_the_limit():
    assert moving.check_object_velocity((0.9999, 0, 0)).tolist() == [0.9999, 0, 0]


# -- the radiance map's motion channel -------------------------------------------------------

def test_radiance_map_round_trips_the_motion_channel(tmp_path):
    from starbow.addon.core.radiance_map import RadianceMap

    rng = np.random.default_rng(3)
    c = rng.random((8, 16, 3)).astype(np.float32)
    ld = (rng.random((8, 16, 2)) - 0.5).astype(np.float32)
    rmap = RadianceMap(temperatures=[5900], basis=[c], combined=c, default_temperature=6504,
                       observer=(0, 0, 0), face_size=4, log_doppler=ld)
    assert rmap.log_doppler.shape == (8, 16, 2)
    rmap.save(tmp_path / "m.exr")
    back = RadianceMap.load(tmp_path / "m.exr")
    assert np.array_equal(back.log_doppler, ld)
    still = RadianceMap(temperatures=[5900], basis=[c], combined=c, default_temperature=6504,
                        observer=(0, 0, 0), face_size=4)
    still.save(tmp_path / "s.exr")
    assert RadianceMap.load(tmp_path / "s.exr").log_doppler is None
    assert "starbow/moving" not in still.attributes()
    with pytest.raises(ValueError, match="log_doppler"):
        RadianceMap(temperatures=[5900], basis=[c], combined=c, default_temperature=6504,
                    observer=(0, 0, 0), face_size=4, log_doppler=ld[:4])


def test_view_pixel_angle_is_the_smallest_angle_a_pixel_spans():
    """``view_pixel_angle`` promises "the smallest angle one output pixel spans" (the angle a flat
    face may stray by, :func:`refinement_level`).  In a perspective view the pixels away from the
    centre span less than the centre's (radially by 1/(1 + x² + y²) on the image plane at
    z = −1): half at the corners of a 90° view.  Measured here from the camera's own pixel
    directions, not from the formula the function uses; the centre's angle (what it once
    returned, found by the gallery's refinement benchmark) is 1.96 × the smallest and fails; a
    bound far below it (0.85 × here: the corner pixel's outer edge) would refine for nothing."""
    cam = CameraModel(width=64, height=36, lens=18.0, sensor_width=36.0)
    d = cam.world_directions()

    def angle(a, b):
        return np.arccos(np.clip((a * b).sum(-1), -1.0, 1.0))

    smallest = min(angle(d[:, 1:], d[:, :-1]).min(), angle(d[1:], d[:-1]).min())
    got = moving.view_pixel_angle(cam)
    assert 0.8 * smallest <= got <= 1.02 * smallest, (got, smallest)
