"""The optics core against the public physics checks (docs/physics.md), plus round trips and
errors."""

import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from starbow.addon.core import optics

B09 = np.array([0.0, 0.0, 0.9])
GAMMA09 = 2.294157338705618


def unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def angle_deg(a, b):
    return math.degrees(math.acos(float(np.clip(np.dot(a, b), -1, 1))))


def random_dirs(rng, n):
    return unit(rng.normal(size=(n, 3)))


# --- the public checks (docs/physics.md) -----------------------------------------------------

def test_check1_beta_zero_is_bit_exact_identity():
    rng = np.random.default_rng(1)
    d = random_dirs(rng, 1000)
    # Only directions whose norm is 1 to a few ulp count as unit; these all are.
    out = optics.obs_to_rest(d, [0.0, 0.0, 0.0])
    assert np.array_equal(out, d)
    assert np.array_equal(optics.rest_to_obs(d, np.zeros(3)), d)
    assert np.all(optics.doppler_factor(d, np.zeros(3)) == 1.0)
    assert np.all(optics.doppler_factor_rest(d, np.zeros(3)) == 1.0)


def test_check2_fixed_points_and_doppler_extremes():
    fwd, back = np.array([0, 0, 1.0]), np.array([0, 0, -1.0])
    assert np.allclose(optics.obs_to_rest(fwd, B09), fwd, atol=1e-15)
    assert np.allclose(optics.obs_to_rest(back, B09), back, atol=1e-15)
    d_f = optics.doppler_factor(fwd, B09)
    d_b = optics.doppler_factor(back, B09)
    assert d_f == pytest.approx(0.2294157338705618, rel=1e-12)
    assert d_b == pytest.approx(4.358898943540674, rel=1e-12)
    assert round(float(d_f), 4) == 0.2294 and round(float(d_b), 3) == 4.359
    assert d_f * d_b == pytest.approx(1.0, rel=1e-14)
    assert optics.gamma(B09) == pytest.approx(GAMMA09, rel=1e-14)


def test_check3_aberration_angles_and_rapidity():
    side = np.array([1.0, 0, 0])
    seen = optics.rest_to_obs(side, B09)
    assert angle_deg(seen, [0, 0, 1]) == pytest.approx(25.841932763167, abs=1e-9)
    src = optics.obs_to_rest(side, B09)
    assert angle_deg(src, [0, 0, 1]) == pytest.approx(154.158067236833, abs=1e-9)
    assert round(angle_deg(seen, [0, 0, 1]), 2) == 25.84
    assert round(angle_deg(src, [0, 0, 1]), 2) == 154.16
    rng = np.random.default_rng(3)
    d = random_dirs(rng, 500)
    beta = np.array([0.3, -0.5, 0.7])
    assert np.allclose(optics.rest_to_obs(optics.obs_to_rest(d, beta), beta), d, atol=1e-13)
    w = optics.add_velocities([0, 0, 0.9], [0, 0, 0.9])
    assert w[2] == pytest.approx(0.994475138121547, rel=1e-14)
    assert round(float(w[2]), 5) == 0.99448
    assert optics.rapidity(w) == pytest.approx(2 * optics.rapidity(B09), rel=1e-13)


def test_check4_transverse_doppler_and_unit_ring():
    side = np.array([0.0, 1.0, 0.0])
    # Check 4 is often stated as "D = 1/gamma at 90 degrees in the observer's frame" (the note
    # under docs/physics.md's table of checks).  By the seed's own definition
    # D = gamma (1 - beta . d_obs) that holds at 90 degrees in the *rest* frame S; at
    # 90 degrees in the observer's frame D = gamma (redshift).  Both are checked here.
    assert optics.doppler_factor_rest(side, B09) == pytest.approx(0.4358898943540674, rel=1e-13)
    assert optics.doppler_factor(optics.rest_to_obs(side, B09), B09) == pytest.approx(
        1 / GAMMA09, rel=1e-13)
    assert optics.doppler_factor(side, B09) == pytest.approx(GAMMA09, rel=1e-13)
    theta = math.radians(51.19)
    ring = np.array([math.sin(theta), 0.0, math.cos(theta)])
    assert optics.doppler_factor(ring, B09) == pytest.approx(1.0, abs=2e-4)
    exact = math.degrees(math.acos((1 - 1 / GAMMA09) / 0.9))
    assert round(exact, 2) == 51.19


def test_check5_aberration_is_conformal_circles_stay_circles():
    rng = np.random.default_rng(5)
    beta = np.array([0.2, 0.6, -0.7])  # |beta| = 0.94
    for _ in range(20):
        centre = unit(rng.normal(size=3))
        radius = rng.uniform(0.02, 0.6)
        a = unit(np.cross(centre, rng.normal(size=3)))
        b = np.cross(centre, a)
        t = np.linspace(0, 2 * np.pi, 64, endpoint=False)[:, None]
        circle = math.cos(radius) * centre + math.sin(radius) * (np.cos(t) * a + np.sin(t) * b)
        seen = optics.rest_to_obs(circle, beta)
        # Points on a circle of the sphere lie in one plane: fit n.x = c, check the residual.
        m = np.c_[seen, -np.ones(len(seen))]
        sv = np.linalg.svd(m, compute_uv=False)
        assert sv[-1] / sv[0] < 1e-12


def _sphere_mean(f, n=400_000, seed=7):
    rng = np.random.default_rng(seed)
    d = random_dirs(rng, n)
    return float(np.mean(f(d)))


def test_check7_uniform_environment_mean_radiance():
    # Exact integrals over the observer's sphere (Gauss-Legendre in mu = cos angle to beta).
    mu, w = np.polynomial.legendre.leggauss(200)
    d = np.stack([np.sqrt(1 - mu**2), np.zeros_like(mu), mu], axis=-1)
    dop = optics.doppler_factor(d, B09)
    mean_d4 = 0.5 * np.sum(w * dop**-4.0)
    mean_d2 = 0.5 * np.sum(w * dop**-2.0)
    assert mean_d4 == pytest.approx(GAMMA09**2 * (1 + 0.81 / 3), rel=1e-12)
    assert round(mean_d4, 3) == 6.684
    assert mean_d2 == pytest.approx(1.0, rel=1e-12)
    # Monte Carlo over random directions with an oblique velocity agrees.
    beta = unit([1.0, 2.0, -0.5]) * 0.9
    assert _sphere_mean(lambda x: optics.doppler_factor(x, beta) ** -4.0) == pytest.approx(
        6.684, rel=0.02)


def test_check8_no_rainbow_ring_monotonic_toward_motion():
    # Brightness (D^-4) and blueness (1/D) rise monotonically toward the direction of motion.
    theta = np.linspace(np.pi, 0, 2001)
    d = np.stack([np.sin(theta), np.zeros_like(theta), np.cos(theta)], axis=-1)
    for s in (0.1, 0.6, 0.9, 0.99, 0.9999):
        dop = optics.doppler_factor(d, [0, 0, s])
        assert np.all(np.diff(dop) < 0)


# --- stability near |beta| -> 1 ----------------------------------------------------------------

@pytest.mark.parametrize("s", [1 - 1e-3, 1 - 1e-6, 1 - 1e-9])
def test_stable_near_speed_of_light(s):
    beta = np.array([0.0, 0.0, s])
    g = 1 / math.sqrt((1 - s) * (1 + s))
    for th in (1e-8, 1e-5, 1e-3, 0.5, 2.0, math.pi - 1e-6):
        d = np.array([math.sin(th), 0.0, math.cos(th)])
        # Exact half-angle form: tan(theta'/2) = sqrt((1+b)/(1-b)) tan(theta/2)
        exact = 2 * math.atan(math.sqrt((1 + s) / (1 - s)) * math.tan(th / 2))
        got = optics.obs_to_rest(d, beta)
        assert math.atan2(got[0], got[2]) == pytest.approx(exact, rel=1e-9, abs=1e-15)
        dop = optics.doppler_factor(d, beta)
        # D = gamma (1 - b cos th) = gamma ((1 - b) + 2 b sin^2(th/2))
        assert dop == pytest.approx(g * ((1 - s) + 2 * s * math.sin(th / 2) ** 2), rel=1e-9)
        # The rest-frame formula at the aberrated direction gives the same D.
        assert optics.doppler_factor_rest(got, beta) == pytest.approx(dop, rel=1e-6)


def test_no_warnings_over_the_whole_range():
    rng = np.random.default_rng(11)
    d = np.concatenate([random_dirs(rng, 200), np.eye(3), -np.eye(3)])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with np.errstate(all="raise"):
            for s in (0.0, 1e-12, 0.5, 1 - 1e-9):
                b = np.array([0, 0, s])
                optics.obs_to_rest(d, b)
                optics.doppler_factor(d, b)
                optics.doppler_factor_rest(d, b)


# --- property-based round trips and n-d input -------------------------------------------------

finite = st.floats(-1.0, 1.0, allow_nan=False, width=64)


@st.composite
def velocities(draw):
    v = np.array(draw(st.lists(finite, min_size=3, max_size=3)))
    n = np.linalg.norm(v)
    if n == 0:
        return np.zeros(3)
    speed = draw(st.floats(0.0, 0.999))
    return v / n * speed


@st.composite
def directions(draw):
    v = np.array(draw(st.lists(st.floats(-1, 1, allow_nan=False), min_size=3, max_size=3)))
    if np.linalg.norm(v) < 1e-3:
        v = np.array([1.0, 0.0, 0.0])
    return unit(v)


@settings(max_examples=300, deadline=None)
@given(directions(), velocities())
def test_prop_boost_then_inverse_is_identity(d, beta):
    back = optics.rest_to_obs(optics.obs_to_rest(d, beta), beta)
    assert np.allclose(back, d, atol=1e-9)


@settings(max_examples=300, deadline=None)
@given(directions(), velocities())
def test_prop_doppler_frames_agree(d, beta):
    d_rest = optics.obs_to_rest(d, beta)
    assert optics.doppler_factor(d, beta) == pytest.approx(
        optics.doppler_factor_rest(d_rest, beta), rel=1e-9)


@settings(max_examples=200, deadline=None)
@given(st.floats(-0.999, 0.999), st.floats(-0.999, 0.999))
def test_prop_collinear_rapidities_add(a, b):
    w = optics.add_velocities([a, 0, 0], [b, 0, 0])
    assert w[0] == pytest.approx(math.tanh(math.atanh(a) + math.atanh(b)), rel=1e-9, abs=1e-12)
    assert abs(w[1]) < 1e-15 and abs(w[2]) < 1e-15


@settings(max_examples=50, deadline=None)
@given(hnp.array_shapes(min_dims=1, max_dims=4, max_side=4), velocities())
def test_prop_nd_input_matches_flat(shape, beta):
    rng = np.random.default_rng(sum(shape))
    d = random_dirs(rng, int(np.prod(shape))).reshape(shape + (3,))
    out = optics.obs_to_rest(d, beta)
    assert out.shape == shape + (3,)
    flat = optics.obs_to_rest(d.reshape(-1, 3), beta)
    assert np.array_equal(out.reshape(-1, 3), flat)
    assert optics.doppler_factor(d, beta).shape == shape


def _textbook(d, beta):
    """Aberration and Doppler factor from the velocity-addition formula, written out here
    independently: photons travel along n = -d, n_rest = [n_perp/γ + (n·û + |β|) û] /
    (1 + |β| n·û), and D = γ (1 - β·d)."""
    s = np.linalg.norm(beta)
    u = beta / s
    g = 1.0 / math.sqrt(1.0 - s * s)
    n = -np.asarray(d, float)
    nu = n @ u
    n_rest = ((n - nu * u) / g + (nu + s) * u) / (1.0 + s * nu)
    return -n_rest, g * (1.0 - np.dot(beta, d))


def test_per_pixel_velocities_match_the_textbook_formula():
    """β of shape (..., 3) (one velocity per direction: the broadcast kernel) gives what the
    formula gives for each pair, and what one velocity at a time gives."""
    rng = np.random.default_rng(7)
    d = random_dirs(rng, 64).reshape(8, 8, 3)
    beta = unit(rng.normal(size=(8, 8, 3))) * rng.uniform(0.05, 0.99, size=(8, 8, 1))
    beta[0, 0] = 0.0  # at rest: the identity
    rest, dop = optics.observer_to_rest(d, beta)
    ab = optics.aberrate(d, beta)
    df = optics.doppler_factor(d, beta)
    assert rest.shape == d.shape and dop.shape == d.shape[:-1]
    for i in range(8):
        for j in range(8):
            if i == j == 0:
                want_d, want_f = d[0, 0], 1.0
            else:
                want_d, want_f = _textbook(d[i, j], beta[i, j])
            np.testing.assert_allclose(rest[i, j], want_d, atol=1e-12)
            np.testing.assert_allclose(ab[i, j], want_d, atol=1e-12)
            assert dop[i, j] == pytest.approx(want_f, rel=1e-12)
            assert df[i, j] == pytest.approx(want_f, rel=1e-12)
            one_d, one_f = optics.observer_to_rest(d[i, j], beta[i, j])
            np.testing.assert_allclose(rest[i, j], one_d, atol=1e-14)
            assert dop[i, j] == pytest.approx(float(one_f), rel=1e-14)


def test_non_unit_directions_are_normalised():
    beta = np.array([0.0, 0.5, 0.0])
    assert np.allclose(optics.obs_to_rest([[0, 0, 7.0]], beta), optics.obs_to_rest([[0, 0, 1.0]], beta))


# --- errors -----------------------------------------------------------------------------------

@pytest.mark.parametrize("beta", [[0, 0, 1.0], [0.8, 0.8, 0.0], [0, 0, -1.5], [0, 0, 1 - 1e-10]])
def test_speed_of_light_or_faster_is_refused(beta):
    with pytest.raises(ValueError, match="below 1"):
        optics.obs_to_rest([0, 0, 1], beta)


@pytest.mark.parametrize("bad", [[np.nan, 0, 0], [0, np.inf, 0]])
def test_nan_or_inf_beta_is_refused(bad):
    with pytest.raises(ValueError, match="NaN or infinite"):
        optics.doppler_factor([0, 0, 1], bad)


def test_bad_shapes_and_directions_are_refused():
    with pytest.raises(ValueError, match="3-vector"):
        optics.gamma([0.1, 0.2])
    with pytest.raises(ValueError, match="shape"):
        optics.obs_to_rest([1, 0], [0, 0, 0.1])
    with pytest.raises(ValueError, match="zero-length"):
        optics.obs_to_rest([[0, 0, 0]], [0, 0, 0.1])
    with pytest.raises(ValueError, match="NaN"):
        optics.obs_to_rest([[np.nan, 0, 1]], [0, 0, 0.1])
    with pytest.raises(ValueError, match="3-vector"):
        optics.validate_beta(0.5)
