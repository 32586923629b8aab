"""Exact first-order velocity tracking: closed form, convergence, per-aircraft gains."""

import numpy as np
import pytest

from uam_sim.kinematics import decay_factors, track_velocity


def closed_form(p0, v0, vc, gain, t):
    """p(t), v(t) of dv/dt = -l (v - vc) with constant vc."""
    v = vc + (v0 - vc) * np.exp(-gain * t)
    p = p0 + vc * t + (v0 - vc) * (1.0 - np.exp(-gain * t)) / gain
    return p, v


@pytest.mark.parametrize('gain, dt', [(5.0, 1.0), (0.3, 0.5), (50.0, 0.1), (1e-4, 1.0)])
def test_steps_match_closed_form(gain, dt):
    p = np.array([[10.0, -3.0, 500.0]])
    v = np.array([[2.0, 7.0, -1.0]])
    vc = np.array([[-15.0, 4.0, 0.5]])
    p0, v0 = p.copy(), v.copy()
    for k in range(1, 21):
        p, v = track_velocity(p, v, vc, gain, dt)
        p_ref, v_ref = closed_form(p0, v0, vc, gain, k * dt)
        np.testing.assert_allclose(v, v_ref, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(p, p_ref, rtol=1e-12, atol=1e-7)


@pytest.mark.parametrize('omega', [1e-3, 0.5, 1.0, 2.0, 5.0, 20.0, 200.0])
def test_converges_without_overshoot_for_any_l_dt(omega):
    # The paper's l = 5, dt = 1 s (omega = 5) makes the explicit update diverge (factor -4).
    v = np.array([[0.0, 0.0, 0.0]])
    vc = np.array([[20.0, -5.0, 1.0]])
    errors = []
    p = np.zeros((1, 3))
    for _ in range(400):
        p, v = track_velocity(p, v, vc, omega, 1.0)
        errors.append(np.linalg.norm(v - vc))
        # Velocity moves monotonically from 0 towards the command: never beyond it.
        assert np.all((v - vc) * (0.0 - vc) >= -1e-12)
    errors = np.array(errors)
    assert np.all(np.diff(errors) <= 1e-15)
    assert errors[-1] < 1e-6 * np.linalg.norm(vc) or omega < 0.05


def test_paper_gain_converges_where_explicit_diverges():
    v_exact = np.zeros((1, 3))
    v_explicit = np.zeros(3)
    vc = np.array([20.0, 0.0, 0.0])
    omega = 5.0
    for _ in range(10):
        _, v_exact = track_velocity(np.zeros((1, 3)), v_exact, vc[None], omega, 1.0)
        v_explicit = (1.0 - omega) * v_explicit + omega * vc
    assert np.linalg.norm(v_exact[0] - vc) < 1e-12 * 1e3
    assert np.linalg.norm(v_explicit - vc) > 1e5     # (-4)^10 * 20 m/s


def test_per_aircraft_gain():
    p = np.zeros((3, 3))
    v = np.zeros((3, 3))
    vc = np.tile([10.0, 0.0, 0.0], (3, 1))
    gains = np.array([0.5, 5.0, 50.0])
    p1, v1 = track_velocity(p, v, vc, gains, 1.0)
    for i, gain in enumerate(gains):
        p_ref, v_ref = closed_form(p[i], v[i], vc[i], gain, 1.0)
        np.testing.assert_allclose(p1[i], p_ref, rtol=1e-12)
        np.testing.assert_allclose(v1[i], v_ref, rtol=1e-12)


def test_small_gain_limit_is_free_flight():
    decay, lag = decay_factors(1e-12, 2.0)
    assert decay == pytest.approx(1.0)
    assert lag == pytest.approx(2.0)


@pytest.mark.parametrize('gain, dt', [(0.0, 1.0), (-1.0, 1.0), (5.0, 0.0), (np.nan, 1.0)])
def test_rejects_bad_gain_or_step(gain, dt):
    with pytest.raises(ValueError):
        decay_factors(gain, dt)
