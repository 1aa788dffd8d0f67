"""The camera settings' velocity modes and the one limit rule (|β| ≤ 0.9999: refused when set
directly, limited with a warning when keyed), with its one message."""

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
def test_a_keyed_overshoot_is_limited_with_the_one_warning(raw):
    v = vel.evaluate("WORLD", velocity=raw, name="Camera", animated=True)
    assert v.limited
    assert v.speed == pytest.approx(vel.BETA_LIMIT)
    assert np.allclose(np.asarray(v.beta) / v.speed, np.asarray(raw) / np.linalg.norm(raw))
    assert math.isfinite(v.gamma)
    assert v.warning == "'Camera': the keyed velocity reaches c; limited to |β| = 0.9999"


def test_the_motion_mode_counts_as_keyed():
    v = vel.evaluate("MOTION", camera_velocity=(0, 0, 20.0), light_speed=10.0, name="Cam")
    assert v.limited and v.warning == "'Cam': the keyed velocity reaches c; limited to |β| = 0.9999"


@pytest.mark.parametrize("raw, shown", [((0.9, 0.9, 0.0), "1.273"), ((0, 0, 1.0), "1"),
                                        ((0, 0, 0.99995), "0.99995"),
                                        ((0, 0.99990001, 0), "0.99990001")])
def test_a_velocity_set_directly_above_the_limit_is_refused(raw, shown):
    with pytest.raises(StarbowError) as e:
        vel.evaluate("WORLD", velocity=raw, name="Camera")
    assert str(e.value) == f"'Camera': |velocity| = {shown} is above the limit 0.9999"


def test_the_limit_itself_is_allowed_and_nothing_below_it_warns():
    for raw in [(0, 0, 0.9999), (0.6, 0.0, 0.0), (0, 0, 0)]:
        for animated in (False, True):
            v = vel.evaluate("WORLD", velocity=raw, animated=animated)
            assert not v.limited and v.warning is None


def test_the_command_line_check_has_the_same_rule_and_message():
    from starbow.addon.core.settings import FrameSettings, check_velocity

    assert check_velocity((0, 0, 0.9999)) == (0.0, 0.0, 0.9999)
    for raw, shown in [((0, 0, 0.99995), "0.99995"), ((0.8, 0.8, 0), "1.131"),
                       ((1e308, 1e308, 0), "1.414e+308")]:
        with pytest.raises(StarbowError) as e:
            FrameSettings(velocity=raw)
        assert str(e.value) == f"|velocity| = {shown} is above the limit 0.9999"


def test_bad_settings_are_refused():
    with pytest.raises(StarbowError, match="NaN"):
        vel.evaluate("WORLD", velocity=(math.nan, 0, 0))
    with pytest.raises(StarbowError, match="speed of light"):
        vel.evaluate("MOTION", camera_velocity=(1, 0, 0), light_speed=0.0)
    with pytest.raises(StarbowError, match="mode"):
        vel.evaluate("SIDEWAYS")


def test_every_message_names_whose_velocity_it_is():
    for kwargs, said in [(dict(mode="WORLD", velocity=(math.inf, 0, 0)), "NaN or infinite"),
                         (dict(mode="MOTION", light_speed=0.0), "the speed of light"),
                         (dict(mode="VIEW", speed=0.5, view_direction=(0, 0, 0)), "view"),
                         (dict(mode="WORLD", velocity=(0, 0, 2.0)), "above the limit"),
                         (dict(mode="SIDEWAYS"), "mode")]:
        with pytest.raises(StarbowError) as e:
            vel.evaluate(name="Cube", **kwargs)
        assert str(e.value).startswith("'Cube': ") and said in str(e.value), str(e.value)
