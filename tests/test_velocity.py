"""The camera settings' velocity modes and the limit that keeps |beta| below 1."""

import math

import numpy as np
import pytest

from starbow.addon.core import velocity as vel
from starbow.addon.core.errors import StarbowError


def test_world_mode_passes_beta_through():
    v = vel.evaluate("WORLD", velocity=(0.3, -0.4, 0.0))
    assert v.beta == pytest.approx((0.3, -0.4, 0.0)) and not v.limited
    assert v.gamma == pytest.approx(1 / math.sqrt(1 - 0.25))


def test_view_mode_points_along_the_view():
    v = vel.evaluate("VIEW", speed=0.9, view_direction=(0, 2, 0))
    assert v.beta == pytest.approx((0, 0.9, 0))
    assert v.gamma == pytest.approx(2.294157338705618)
    back = vel.evaluate("VIEW", speed=-0.5, view_direction=(1, 0, 0))
    assert back.beta == pytest.approx((-0.5, 0, 0))


def test_motion_mode_divides_by_light_speed():
    v = vel.evaluate("MOTION", camera_velocity=(0, 0, 6.0), light_speed=10.0)
    assert v.beta == pytest.approx((0, 0, 0.6))


@pytest.mark.parametrize("raw", [(0.9, 0.9, 0.0), (0, 0, 1.0), (0, 0, 7.0)])
def test_overshoot_is_limited_and_reported(raw):
    v = vel.evaluate("WORLD", velocity=raw)
    assert v.limited
    assert v.speed == pytest.approx(vel.BETA_LIMIT)
    assert np.allclose(np.asarray(v.beta) / v.speed, np.asarray(raw) / np.linalg.norm(raw))
    assert math.isfinite(v.gamma)


def test_bad_settings_are_refused():
    with pytest.raises(StarbowError, match="NaN"):
        vel.evaluate("WORLD", velocity=(math.nan, 0, 0))
    with pytest.raises(StarbowError, match="speed of light"):
        vel.evaluate("MOTION", camera_velocity=(1, 0, 0), light_speed=0.0)
    with pytest.raises(StarbowError, match="mode"):
        vel.evaluate("SIDEWAYS")
