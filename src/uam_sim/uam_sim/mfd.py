"""Macroscopic fundamental diagram: Edie's measurements over windows, the fit, capacity figures.

Measurement (Edie's generalised definitions, as in Safadi et al.'s simulator): over a window of
length T [s] in a measurement area of plan area A [m^2] (a vertical cylinder over the
measurement circle, so all altitudes count), with TTT the total time spent in the area by all
aircraft [s] and TTD the total distance they flew in it [m]:

    accumulation  N = TTT / T                [aircraft]
    density       K = TTT / (T A)            [aircraft/km^2 when A is in km^2]
    flow          Q = TTD / (T A)            [aircraft/(s km)]  (= K times space-mean speed)
    speed         u = TTD / TTT              [m/s]
    outflow       G = exits / T              [aircraft/s]

The paper's Table 2 writes Q in "aircraft/s/km^2", but Q / K_cr ~ 7 m/s there shows it is a
density times a speed: aircraft/(s km). This module uses aircraft/(s km) and says so.

Fit (Safadi et al. 2023, the paper's section 3.2.1): G(N) = alpha N exp(-(1/beta) (N/N_cr)^beta),
critical point (N_cr, alpha N_cr e^(-1/beta)). The same form fits Q(K) for the capacity table:
K_cr and Q(K_cr) are its critical point; the curve never reaches zero, so the jam density K_jam
is defined as the density beyond K_cr where the fitted flow falls to ``jam_fraction`` (5 % by
default) of Q(K_cr).
"""

from dataclasses import dataclass
import warnings

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import brentq, curve_fit, OptimizeWarning


@dataclass(frozen=True)
class EdieSamples:
    """One row per window: Edie's measurements (units in the module docstring)."""

    window_start_s: np.ndarray
    accumulation: np.ndarray        # N [aircraft]
    density_per_km2: np.ndarray     # K [aircraft/km^2]
    flow_per_s_km: np.ndarray       # Q [aircraft/(s km)]
    speed_mps: np.ndarray           # u [m/s] (NaN for an empty window)
    outflow_per_s: np.ndarray       # G [aircraft/s]


@dataclass(frozen=True)
class MfdFit:
    """Parameters of G(N) = alpha N exp(-(1/beta)(N/N_cr)^beta) and the critical point."""

    alpha: float          # [1/s] for outflow-accumulation; [m/s per km] units of Q/K otherwise
    beta: float           # [-]
    critical_x: float     # N_cr [aircraft] (or K_cr [aircraft/km^2])
    critical_y: float     # alpha N_cr e^(-1/beta) [aircraft/s] (or Q(K_cr) [aircraft/(s km)])
    rmse: float           # root mean square residual of the fit, in y units

    def __call__(self, x: ArrayLike) -> np.ndarray:
        return mfd_curve(x, self.alpha, self.beta, self.critical_x)


@dataclass(frozen=True)
class Capacity:
    """Capacity figures of the paper's Table 2 from a flow-density fit."""

    k_jam_per_km2: float         # K_jam [aircraft/km^2]
    k_cr_per_km2: float          # K_cr [aircraft/km^2]
    q_cr_per_s_km: float         # Q(K_cr) [aircraft/(s km)]
    fit: MfdFit


def mfd_curve(x: ArrayLike, alpha: float, beta: float, critical_x: float) -> np.ndarray:
    """G(x) = alpha x exp(-(1/beta) (x/x_cr)^beta), for x >= 0."""
    x = np.asarray(x, dtype=float)
    return alpha * x * np.exp(-(1.0 / beta) * np.power(np.maximum(x, 0.0) / critical_x, beta))


def edie_samples(dt_s: float, accumulation: np.ndarray, distance_m: np.ndarray,
                 exits: np.ndarray, window_s: float, area_m2: float,
                 start_s: float = 0.0) -> EdieSamples:
    """Edie's measurements over consecutive windows of per-step series in one area.

    Args:
        dt_s: step length [s].
        accumulation: (K,) aircraft inside the area at each step [aircraft].
        distance_m: (K,) distance flown inside the area during each step, summed [m].
        exits: (K,) aircraft that left the area (or arrived inside it) during each step.
        window_s: window length T [s]; a multiple of dt_s (rounded to whole steps, >= 1 step);
            the incomplete last window is dropped.
        area_m2: plan area A of the measurement area [m^2].
        start_s: time of step 0 [s].

    Returns:
        EdieSamples with one row per window.
    """
    if not window_s > 0 or not area_m2 > 0 or not dt_s > 0:
        raise ValueError(f'window_s, area_m2 and dt_s must be > 0, got {window_s}, {area_m2}, '
                         f'{dt_s}')
    per_window = max(1, int(round(window_s / dt_s)))
    n_windows = len(accumulation) // per_window
    used = n_windows * per_window
    t_window = per_window * dt_s
    area_km2 = area_m2 / 1e6

    def window_sum(series: np.ndarray) -> np.ndarray:
        return np.asarray(series[:used], dtype=float).reshape(n_windows, per_window).sum(axis=1)

    ttt_s = window_sum(accumulation) * dt_s
    ttd_m = window_sum(distance_m)
    with np.errstate(invalid='ignore', divide='ignore'):
        speed = np.where(ttt_s > 0, ttd_m / ttt_s, np.nan)
    return EdieSamples(
        window_start_s=start_s + np.arange(n_windows) * t_window,
        accumulation=ttt_s / t_window,
        density_per_km2=ttt_s / (t_window * area_km2),
        flow_per_s_km=(ttd_m / 1e3) / (t_window * area_km2),
        speed_mps=speed,
        outflow_per_s=window_sum(exits) / t_window)


def fit_mfd(x: np.ndarray, y: np.ndarray, p0: tuple[float, float, float] | None = None
            ) -> MfdFit:
    """Least-squares fit of y = alpha x exp(-(1/beta)(x/x_cr)^beta) (scipy curve_fit).

    Args:
        x: (M,) accumulation N [aircraft] or density K [aircraft/km^2].
        y: (M,) outflow G [aircraft/s] or flow Q [aircraft/(s km)].
        p0: initial (alpha, beta, x_cr); default from the data (x_cr at the largest y).

    Returns:
        MfdFit. Raises ValueError with fewer than 3 finite samples or when the fit fails.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    keep = np.isfinite(x) & np.isfinite(y)
    x, y = x[keep], y[keep]
    if len(x) < 3 or np.all(x <= 0):
        raise ValueError(f'MFD fit needs at least 3 finite samples with x > 0, got {len(x)}')
    if p0 is None:
        peak = int(np.argmax(y))
        x_cr0 = x[peak] if x[peak] > 0 else float(np.max(x))
        alpha0 = max(float(y[peak] / x_cr0) * np.e, 1e-9)
        p0 = (alpha0, 1.0, float(x_cr0))
    try:
        with warnings.catch_warnings():
            # An unidentifiable covariance (e.g. no descending branch) is not an error here:
            # the fit's rmse is reported and callers judge it.
            warnings.simplefilter('ignore', OptimizeWarning)
            params, _ = curve_fit(mfd_curve, x, y, p0=p0,
                                  bounds=([0.0, 0.05, 1e-9], [np.inf, 20.0, np.inf]),
                                  maxfev=20000)
    except (RuntimeError, ValueError) as error:
        raise ValueError(f'MFD fit failed: {error}') from error
    alpha, beta, x_cr = (float(v) for v in params)
    rmse = float(np.sqrt(np.mean((mfd_curve(x, alpha, beta, x_cr) - y) ** 2)))
    return MfdFit(alpha=alpha, beta=beta, critical_x=x_cr,
                  critical_y=float(alpha * x_cr * np.exp(-1.0 / beta)), rmse=rmse)


def capacity(density_per_km2: np.ndarray, flow_per_s_km: np.ndarray,
             jam_fraction: float = 0.05) -> Capacity:
    """K_jam, K_cr and Q(K_cr) (the paper's Table 2) from flow-density samples.

    Args:
        density_per_km2: (M,) densities K [aircraft/km^2].
        flow_per_s_km: (M,) flows Q [aircraft/(s km)].
        jam_fraction: K_jam is where the fitted Q falls to this share of Q(K_cr), beyond K_cr.

    Returns:
        Capacity.
    """
    fit = fit_mfd(density_per_km2, flow_per_s_km)
    target = jam_fraction * fit.critical_y

    def excess(k: float) -> float:
        return float(fit(k)) - target

    upper = fit.critical_x * 2.0
    while excess(upper) > 0 and upper < fit.critical_x * 1e6:
        upper *= 2.0
    k_jam = brentq(excess, fit.critical_x, upper) if excess(upper) <= 0 else float('inf')
    return Capacity(k_jam_per_km2=float(k_jam), k_cr_per_km2=fit.critical_x,
                    q_cr_per_s_km=fit.critical_y, fit=fit)
