"""Rotary-wing power models of horizontal and vertical speed, for energy per trip.

Two models, chosen by name in the scenario (``energy_model``):

``'safadi'`` (default; the model the paper cites, Safadi et al. 2024, 2025, as coded in their
public simulator XaMobility, ``CalEC_AG`` / ``Cal_EC_Model_AG``). Parameters, used as given there:
drag coefficient C_D = 0.025, reference area A = 0.2 m^2, air density rho = 1.2 kg/m^3,
W = 3.5 (a mass in kg, used as is in both terms), g = 9.8 m/s^2, b = 0.25 m.

    P_H(v) = 1/2 C_D A rho v^3 + W^2 / (rho v b^2),   v = min(20, max(1, |v_xy|))   [W]
    P_V    = (W g)^1.5 / sqrt(2 rho A) ~= 290 W                                     [W]

Regimes per aircraft-step: P = 0 when stopped (|v_xy| = 0 and v_z = 0); P_V when |v_xy| < 1 and
|v_z| >= 1 (climb/descent); P_H when |v_z| < 1 and |v_xy| > 1 (cruise); P_V + P_H when both
exceed 1 m/s; otherwise P_V (hover). Deviation from the reference: it tests the signed v_z, so
a descent counts as cruise or hover there; here |v_z| is used so that descending costs the same
as climbing.

``'zeng2019'`` (Zeng, Xu & Zhang, "Energy minimization for wireless communication with rotary-wing
UAV", IEEE Trans. Wireless Commun. 18(4), 2019, eq. 12) with their parameter values:
blade profile power P0 = 79.86 W, induced power in hover Pi = 88.63 W, mean rotor induced
velocity in hover v0 = 4.03 m/s, rotor blade tip speed U_tip = 120 m/s, fuselage drag ratio
d0 = 0.6, air density rho = 1.225 kg/m^3, rotor solidity s = 0.05, rotor disc area A = 0.503 m^2:

    P(V) = P0 (1 + 3 V^2 / U_tip^2) + Pi (sqrt(1 + V^4 / (4 v0^4)) - V^2 / (2 v0^2))^(1/2)
           + 1/2 d0 rho s A V^3                                                     [W]

with V the horizontal speed (the model is for level flight; vertical speed is ignored).

``'safadi_pv_throughout'`` (a variant, not Safadi's code): Safadi's powers, with the vertical
power P_V charged for every second an aircraft is airborne, P_H added when it moves
horizontally (|v_xy| > 1 m/s): P = P_V + P_H, or P_V when |v_xy| <= 1. It exists because the
paper's absolute energy per trip (0.0148 kWh, Table 3) is P_V for about three minutes, a whole
trip at hover power, which the literal model (P_H alone in level flight, 20-30 W) cannot give;
it is a reading of how the paper may have computed its figure, selectable, never the default.

Waiting to depart (Safadi's queue term). In Safadi's simulator an aircraft whose departure is
due but held on the ground (its origin not clear) is charged P_V for every step it waits; the
simulator calls this per waiting aircraft and step with ``waiting_power_w`` of the model (P_V
for the Safadi models, the hover power P(0) = P0 + Pi for zeng2019). A scenario can switch the
term off (``energy_charges_waiting: false``, the behaviour before the term was added).

Energy of a step: E = P dt. Reported in kWh.
"""

import numpy as np
from numpy.typing import ArrayLike

MODELS = ('safadi', 'safadi_pv_throughout', 'zeng2019')

# Safadi et al. (XaMobility CalEC_AG) parameters.
SAFADI_DRAG_COEFFICIENT = 0.025
SAFADI_AREA_M2 = 0.2
SAFADI_AIR_DENSITY_KG_M3 = 1.2
SAFADI_WEIGHT = 3.5
SAFADI_GRAVITY_MPS2 = 9.8
SAFADI_SPAN_M = 0.25

# Zeng, Xu & Zhang (2019) parameters.
ZENG_BLADE_PROFILE_POWER_W = 79.86
ZENG_INDUCED_POWER_W = 88.63
ZENG_INDUCED_VELOCITY_MPS = 4.03
ZENG_TIP_SPEED_MPS = 120.0
ZENG_FUSELAGE_DRAG_RATIO = 0.6
ZENG_AIR_DENSITY_KG_M3 = 1.225
ZENG_ROTOR_SOLIDITY = 0.05
ZENG_ROTOR_AREA_M2 = 0.503

J_PER_KWH = 3.6e6


def safadi_horizontal_power_w(horizontal_speed_mps: ArrayLike) -> np.ndarray:
    """Horizontal power P_H [W] of the Safadi model at the given horizontal speed [m/s]."""
    v = np.clip(np.asarray(horizontal_speed_mps, dtype=float), 1.0, 20.0)
    rho = SAFADI_AIR_DENSITY_KG_M3
    return (0.5 * SAFADI_DRAG_COEFFICIENT * SAFADI_AREA_M2 * rho * v ** 3
            + SAFADI_WEIGHT ** 2 / (rho * v * SAFADI_SPAN_M ** 2))


def safadi_vertical_power_w() -> float:
    """Vertical/hover power P_V [W] of the Safadi model (~290 W)."""
    return float((SAFADI_WEIGHT * SAFADI_GRAVITY_MPS2) ** 1.5
                 / np.sqrt(2.0 * SAFADI_AIR_DENSITY_KG_M3 * SAFADI_AREA_M2))


def safadi_power_w(velocities: np.ndarray) -> np.ndarray:
    """Power [W] of each aircraft flying with the given (N, 3) velocities [m/s]."""
    velocities = np.asarray(velocities, dtype=float).reshape(-1, 3)
    horizontal = np.hypot(velocities[:, 0], velocities[:, 1])
    vertical = np.abs(velocities[:, 2])
    p_h = safadi_horizontal_power_w(horizontal)
    p_v = safadi_vertical_power_w()
    climbing = vertical >= 1.0
    cruising = horizontal > 1.0
    power = np.full(len(velocities), p_v)            # hover, and climb/descent alone
    power = np.where(cruising & ~climbing, p_h, power)
    power = np.where(cruising & (vertical > 1.0), p_h + p_v, power)
    stopped = (horizontal == 0.0) & (vertical == 0.0)
    return np.where(stopped, 0.0, power)


def zeng2019_power_w(velocities: np.ndarray) -> np.ndarray:
    """Power [W] of the Zeng et al. (2019) rotary-wing model at the horizontal speed of (N, 3)."""
    velocities = np.asarray(velocities, dtype=float).reshape(-1, 3)
    v = np.hypot(velocities[:, 0], velocities[:, 1])
    v0 = ZENG_INDUCED_VELOCITY_MPS
    blade = ZENG_BLADE_PROFILE_POWER_W * (1.0 + 3.0 * v ** 2 / ZENG_TIP_SPEED_MPS ** 2)
    induced = ZENG_INDUCED_POWER_W * np.sqrt(
        np.sqrt(1.0 + v ** 4 / (4.0 * v0 ** 4)) - v ** 2 / (2.0 * v0 ** 2))
    parasite = (0.5 * ZENG_FUSELAGE_DRAG_RATIO * ZENG_AIR_DENSITY_KG_M3 * ZENG_ROTOR_SOLIDITY
                * ZENG_ROTOR_AREA_M2 * v ** 3)
    return blade + induced + parasite


def safadi_pv_throughout_power_w(velocities: np.ndarray) -> np.ndarray:
    """Power [W] of the variant charging P_V every airborne second (module docstring)."""
    velocities = np.asarray(velocities, dtype=float).reshape(-1, 3)
    horizontal = np.hypot(velocities[:, 0], velocities[:, 1])
    p_h = np.where(horizontal > 1.0, safadi_horizontal_power_w(horizontal), 0.0)
    return safadi_vertical_power_w() + p_h


def _check(model: str) -> None:
    if model not in MODELS:
        raise ValueError(f'unknown energy model {model!r}; known: {", ".join(MODELS)}')


def power_w(model: str, velocities: np.ndarray) -> np.ndarray:
    """Power [W] per aircraft of the named model (``MODELS``) at (N, 3) velocities [m/s]."""
    _check(model)
    if model == 'safadi':
        return safadi_power_w(velocities)
    if model == 'safadi_pv_throughout':
        return safadi_pv_throughout_power_w(velocities)
    return zeng2019_power_w(velocities)


def waiting_power_w(model: str) -> float:
    """Power [W] charged to an aircraft waiting on the ground to depart (the queue term)."""
    _check(model)
    if model == 'zeng2019':
        return float(zeng2019_power_w(np.zeros((1, 3)))[0])
    return safadi_vertical_power_w()


def step_energy_kwh(model: str, velocities: np.ndarray, dt_s: float) -> np.ndarray:
    """Energy [kWh] per aircraft of one step of dt_s [s] flown at (N, 3) velocities [m/s]."""
    return power_w(model, velocities) * dt_s / J_PER_KWH
