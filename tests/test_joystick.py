"""The joystick model and the arrow-key mapping of `testbed drive`."""

import pytest

from testbed.joystick import (KEY_DOWN, KEY_LEFT, KEY_RIGHT, KEY_UP, Joystick, StickConfig, axes_to_twist,
                              dead_zone, key_axes, key_twist, quantise)


def test_key_codes_are_pybullets():
    p = pytest.importorskip("pybullet")
    assert (KEY_LEFT, KEY_RIGHT, KEY_UP, KEY_DOWN) == (p.B3G_LEFT_ARROW, p.B3G_RIGHT_ARROW,
                                                       p.B3G_UP_ARROW, p.B3G_DOWN_ARROW)


@pytest.mark.parametrize("keys, twist", [
    (set(), (0.0, 0.0)),
    ({KEY_UP}, (0.5, 0.0)),
    ({KEY_DOWN}, (-0.5, 0.0)),
    ({KEY_LEFT}, (0.0, 0.9)),
    ({KEY_RIGHT}, (0.0, -0.9)),
    ({KEY_UP, KEY_LEFT}, (0.5, 0.9)),
    ({KEY_DOWN, KEY_RIGHT}, (-0.5, -0.9)),
    ({KEY_UP, KEY_DOWN}, (0.0, 0.0)),
    ({KEY_LEFT, KEY_RIGHT, KEY_UP}, (0.5, 0.0)),
    ({ord("a"), KEY_UP}, (0.5, 0.0)),
])
def test_key_twist(keys, twist):
    assert key_twist(keys) == twist


def test_key_axes_are_unit_deflections():
    assert key_axes({KEY_UP, KEY_RIGHT}) == (1.0, -1.0)


def test_dead_zone_zeroes_small_axes_and_keeps_full_range():
    assert dead_zone(0.149, 0.15) == 0.0
    assert dead_zone(-0.1, 0.15) == 0.0
    assert dead_zone(0.15, 0.15) == 0.0
    assert dead_zone(1.0, 0.15) == 1.0
    assert dead_zone(-1.0, 0.15) == -1.0
    assert dead_zone(0.575, 0.15) == pytest.approx(0.5)


def test_quantise_rounds_to_levels_and_clips():
    assert quantise(0.5 / 127 + 1e-9, 127) == 1 / 127
    assert quantise(3.0, 127) == 1.0
    assert quantise(-3.0, 127) == -1.0
    assert quantise(0.3, 127) == round(0.3 * 127) / 127


def test_axes_to_twist_scales():
    assert axes_to_twist(1.0, -1.0) == (0.5, -0.9)
    assert axes_to_twist(0.1, 0.1) == (0.0, 0.0)
    v, w = axes_to_twist(0.6, 0.6)
    assert v == pytest.approx(0.5 * (round(0.6 * 127) / 127 - 0.15) / 0.85)
    assert w == pytest.approx(0.9 * (round(0.6 * 127) / 127 - 0.15) / 0.85)


def test_joystick_is_rate_limited():
    stick = Joystick(StickConfig(max_rate=5.0))
    v, _ = stick.move(1.0, 0.0, 0.04)  # 5 units/s for 0.04 s: the stick only gets to 0.2
    assert stick.linear == pytest.approx(0.2)
    assert v == axes_to_twist(0.2, 0.0)[0]
    for _ in range(4):
        v, w = stick.move(1.0, 0.0, 0.04)
    assert (v, w) == (0.5, 0.0)
    stick.move(-1.0, 0.0, 0.04)
    assert stick.linear == pytest.approx(0.8)


def test_stick_config_validates():
    with pytest.raises(ValueError):
        StickConfig(dead_zone=1.0)
    with pytest.raises(ValueError):
        StickConfig(levels=0)
