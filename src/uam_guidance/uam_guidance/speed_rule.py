"""Regional speed rule, paper eq. 3: V = V_max * sigmoid(N_cr - N).

``V(N) = V_max * exp(N_cr - N) / (1 + exp(N_cr - N)) = V_max / (1 + exp(N - N_cr))``, which
is strictly decreasing in the accumulation N, equals V_max / 2 at N = N_cr and tends to V_max
for an empty region with a large N_cr. The exponent is capped at ``EXPONENT_CAP`` (speed about
1e-217 V_max) so that the travel time L / V of hopelessly over-saturated regions stays finite.
"""

from typing import TypeVar

import numpy as np
import numpy.typing as npt

from uam_common.numba_cache import njit_cached

EXPONENT_CAP = 500.0

# numpy arrays (inverse_sigmoid_speed) or scalars (the numba kernels)
_ArrayOrScalar = TypeVar('_ArrayOrScalar', np.ndarray, float)


def sigmoid_speed(accumulation: npt.ArrayLike, critical_accumulation: npt.ArrayLike,
                  max_speed_mps: npt.ArrayLike) -> np.ndarray:
    """Eq. 3, vectorised (broadcasting).

    Args:
        accumulation: N, aircraft in the region [aircraft].
        critical_accumulation: N_cr of the region [aircraft].
        max_speed_mps: V_max of the region [m/s].

    Returns:
        Speed [m/s].
    """
    x = np.minimum(np.asarray(accumulation, dtype=float) - critical_accumulation, EXPONENT_CAP)
    return np.asarray(max_speed_mps, dtype=float) / (1.0 + np.exp(x))


def _inverse_speed(accumulation: _ArrayOrScalar, critical_accumulation: _ArrayOrScalar | float,
                   max_speed_mps: _ArrayOrScalar) -> _ArrayOrScalar:
    # the one formula of 1 / V: numpy arrays here, scalars in the numba kernels
    x = np.minimum(accumulation - critical_accumulation, EXPONENT_CAP)
    return (1.0 + np.exp(x)) / max_speed_mps


def inverse_sigmoid_speed(accumulation: npt.ArrayLike, critical_accumulation: np.ndarray | float,
                          max_speed_mps: npt.ArrayLike) -> np.ndarray:
    """1 / V of eq. 3 [s/m] (no division by a tiny speed), vectorised (broadcasting)."""
    return _inverse_speed(np.asarray(accumulation, dtype=float), critical_accumulation,
                          np.asarray(max_speed_mps, dtype=float))


# The same for scalars inside numba kernels (uam_guidance.search): accumulation [aircraft],
# N_cr [aircraft], V_max [m/s] -> 1 / V [s/m].
inverse_sigmoid_speed_scalar = njit_cached(inline='always')(_inverse_speed)
