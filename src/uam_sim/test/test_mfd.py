"""MFD: Edie's measurements by hand, the fit recovers known parameters, capacity figures."""

import numpy as np
import pytest

from uam_sim import mfd


@pytest.mark.parametrize('alpha, beta, n_cr', [(0.05, 1.5, 12.0), (0.02, 0.8, 30.0),
                                               (0.1, 3.0, 5.0)])
def test_fit_recovers_parameters_from_noisy_samples(alpha, beta, n_cr):
    rng = np.random.default_rng(7)
    n = rng.uniform(0.05, 3.5, 400) * n_cr
    g = mfd.mfd_curve(n, alpha, beta, n_cr)
    noisy = g * (1.0 + 0.03 * rng.standard_normal(n.size))
    fit = mfd.fit_mfd(n, noisy)
    assert fit.alpha == pytest.approx(alpha, rel=0.05)
    assert fit.beta == pytest.approx(beta, rel=0.08)
    assert fit.critical_x == pytest.approx(n_cr, rel=0.05)
    assert fit.critical_y == pytest.approx(alpha * n_cr * np.exp(-1 / beta), rel=0.03)


def test_critical_point_is_the_maximum_of_the_curve():
    fit = mfd.MfdFit(alpha=0.04, beta=2.0, critical_x=10.0,
                     critical_y=0.04 * 10 * np.exp(-0.5), rmse=0.0)
    x = np.linspace(0.01, 40, 20001)
    assert x[np.argmax(fit(x))] == pytest.approx(10.0, abs=0.01)
    assert fit(10.0) == pytest.approx(fit.critical_y)


def test_edie_samples_by_hand():
    # Two windows of 3 steps of 1 s; area 2 km^2.
    accumulation = np.array([2, 2, 4, 1, 1, 1])
    distance = np.array([40.0, 40.0, 80.0, 20.0, 10.0, 0.0])
    exits = np.array([0, 1, 2, 0, 0, 3])
    s = mfd.edie_samples(1.0, accumulation, distance, exits, window_s=3.0, area_m2=2e6)
    np.testing.assert_allclose(s.accumulation, [8 / 3, 1.0])
    np.testing.assert_allclose(s.density_per_km2, [8 / 3 / 2, 0.5])
    np.testing.assert_allclose(s.flow_per_s_km, [0.160 / 3 / 2, 0.030 / 3 / 2])
    np.testing.assert_allclose(s.speed_mps, [160 / 8, 30 / 3])
    np.testing.assert_allclose(s.outflow_per_s, [1.0, 1.0])
    np.testing.assert_allclose(s.window_start_s, [0.0, 3.0])


def test_capacity_jam_density_is_where_flow_drops_to_the_fraction():
    k = np.linspace(1, 120, 200)
    q = mfd.mfd_curve(k, 0.008, 1.2, 20.0)
    cap = mfd.capacity(k, q, jam_fraction=0.05)
    assert cap.k_cr_per_km2 == pytest.approx(20.0, rel=1e-3)
    assert cap.q_cr_per_s_km == pytest.approx(0.008 * 20 * np.exp(-1 / 1.2), rel=1e-3)
    assert cap.k_jam_per_km2 > cap.k_cr_per_km2
    assert cap.fit(cap.k_jam_per_km2) == pytest.approx(0.05 * cap.q_cr_per_s_km, rel=1e-6)


def test_fit_needs_samples():
    with pytest.raises(ValueError, match='at least 3'):
        mfd.fit_mfd([1.0, 2.0], [0.1, 0.2])
