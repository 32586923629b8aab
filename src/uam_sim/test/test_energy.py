"""Power models against hand-computed values."""

import numpy as np
import pytest

from uam_sim import energy


def test_safadi_vertical_power_is_about_290_w():
    expected = (3.5 * 9.8) ** 1.5 / np.sqrt(2 * 1.2 * 0.2)
    assert energy.safadi_vertical_power_w() == pytest.approx(expected)
    assert 289.0 < expected < 291.0


def test_safadi_horizontal_power_by_hand():
    # v = 20: 0.5 * 0.025 * 0.2 * 1.2 * 8000 = 24; 3.5^2 / (1.2 * 20 * 0.0625) = 8.1667
    assert energy.safadi_horizontal_power_w(20.0) == pytest.approx(24.0 + 12.25 / 1.5)
    # Clipped to [1, 20] m/s.
    assert energy.safadi_horizontal_power_w(35.0) == pytest.approx(24.0 + 12.25 / 1.5)
    assert energy.safadi_horizontal_power_w(0.2) == pytest.approx(
        0.5 * 0.025 * 0.2 * 1.2 + 12.25 / (1.2 * 0.0625))


def test_safadi_regimes():
    p_v = energy.safadi_vertical_power_w()
    velocities = np.array([
        [0.0, 0.0, 0.0],      # stopped
        [12.0, 16.0, 0.0],    # cruise at 20 m/s
        [0.3, 0.0, 2.0],      # climb
        [0.0, 0.0, -2.0],     # descent (|v_z| used)
        [12.0, 16.0, 3.0],    # both
        [0.5, 0.0, 0.2],      # hover
    ])
    power = energy.safadi_power_w(velocities)
    p_h20 = energy.safadi_horizontal_power_w(20.0)
    np.testing.assert_allclose(power, [0.0, p_h20, p_v, p_v, p_h20 + p_v, p_v])


def test_zeng_hover_and_cruise():
    hover = energy.zeng2019_power_w(np.zeros((1, 3)))[0]
    assert hover == pytest.approx(79.86 + 88.63)
    v = 10.0
    v0 = 4.03
    expected = (79.86 * (1 + 3 * v ** 2 / 120.0 ** 2)
                + 88.63 * np.sqrt(np.sqrt(1 + v ** 4 / (4 * v0 ** 4)) - v ** 2 / (2 * v0 ** 2))
                + 0.5 * 0.6 * 1.225 * 0.05 * 0.503 * v ** 3)
    assert energy.zeng2019_power_w(np.array([[6.0, 8.0, 0.0]]))[0] == pytest.approx(expected)


def test_step_energy_in_kwh_and_unknown_model():
    e = energy.step_energy_kwh('safadi', np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0]]), 3600.0)
    np.testing.assert_allclose(e, [0.0, energy.safadi_vertical_power_w() / 1000.0])
    with pytest.raises(ValueError, match='unknown energy model'):
        energy.power_w('bogus', np.zeros((1, 3)))


def test_variant_charges_the_vertical_power_every_airborne_second():
    p_v = energy.safadi_vertical_power_w()
    v = np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [10.0, 0.0, 0.0], [10.0, 0.0, 2.0]])
    np.testing.assert_allclose(energy.power_w('safadi_pv_throughout', v),
                               [p_v, p_v, p_v + energy.safadi_horizontal_power_w(10.0),
                                p_v + energy.safadi_horizontal_power_w(10.0)])
    # The literal model for the same velocities: stopped 0, hover P_V, cruise P_H alone.
    literal = energy.power_w('safadi', v)
    assert literal[0] == 0.0 and literal[1] == pytest.approx(p_v)
    assert literal[2] == pytest.approx(energy.safadi_horizontal_power_w(10.0))


def test_waiting_power_is_the_hover_power_of_each_model():
    assert energy.waiting_power_w('safadi') == pytest.approx(energy.safadi_vertical_power_w())
    assert energy.waiting_power_w('safadi_pv_throughout') == pytest.approx(
        energy.safadi_vertical_power_w())
    assert energy.waiting_power_w('zeng2019') == pytest.approx(
        energy.ZENG_BLADE_PROFILE_POWER_W + energy.ZENG_INDUCED_POWER_W)
    with pytest.raises(ValueError, match='unknown energy model'):
        energy.waiting_power_w('magic')
