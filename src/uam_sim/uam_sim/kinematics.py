"""First-order velocity tracking with the exact discretisation (paper eq. 9-11, DESIGN.md).

The paper's model is dv/dt = -l (v - v_c) with a constant command v_c over a step of length
dt. Its explicit update v <- (1 - l dt) v + l dt v_c has the factor (1 - l dt) = -4 at the
paper's l = 5 1/s, dt = 1 s: the velocity error grows fourfold per step and flips sign. The exact
solution of the ODE over the step never diverges for any l dt > 0:

    v(t + dt) = v_c + (v - v_c) e^(-l dt)
    p(t + dt) = p + v_c dt + (v - v_c) (1 - e^(-l dt)) / l

the position being the integral of the same v(t), so position and velocity stay consistent.
"""

import numpy as np
from numpy.typing import ArrayLike


def decay_factors(gain_per_s: ArrayLike, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Return the velocity-error decay e^(-l dt) and the position factor (1 - e^(-l dt)) / l.

    Args:
        gain_per_s: control gain l [1/s], scalar or (N,); must be > 0.
        dt_s: step length [s], > 0.

    Returns:
        (decay [-], lag_s [s]) broadcastable like ``gain_per_s``. ``lag_s`` uses expm1 so that
        it stays accurate (-> dt) for small l dt.
    """
    gain = np.asarray(gain_per_s, dtype=float)
    if np.any(~(gain > 0.0)):
        raise ValueError(f'control gain must be > 0 [1/s], got {gain_per_s!r}')
    if not dt_s > 0.0:
        raise ValueError(f'time step must be > 0 [s], got {dt_s!r}')
    x = gain * dt_s
    decay = np.exp(-x)
    lag_s = -np.expm1(-x) / gain
    return decay, lag_s


def track_velocity(positions: np.ndarray, velocities: np.ndarray, commands: np.ndarray,
                   gain_per_s: ArrayLike, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Advance positions and velocities exactly over one step with constant velocity commands.

    Args:
        positions: (N, 3) positions at t_k [m].
        velocities: (N, 3) velocities at t_k [m/s].
        commands: (N, 3) velocity commands held over [t_k, t_k + dt] [m/s].
        gain_per_s: control gain l [1/s], scalar or (N,) per aircraft.
        dt_s: step length [s].

    Returns:
        (positions, velocities) at t_k + dt, new (N, 3) arrays [m], [m/s].
    """
    positions = np.asarray(positions, dtype=float)
    velocities = np.asarray(velocities, dtype=float)
    commands = np.asarray(commands, dtype=float)
    decay, lag_s = decay_factors(gain_per_s, dt_s)
    if decay.ndim == 1:
        decay = decay[:, None]
        lag_s = lag_s[:, None]
    error = velocities - commands
    new_positions = positions + commands * dt_s + error * lag_s
    new_velocities = commands + error * decay
    return new_positions, new_velocities
