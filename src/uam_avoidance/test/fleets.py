"""Random fleets shared by the ORCA tests."""

import numpy as np


def random_fleet(seed, n, dim, box, with_band=True):
    """Ids (N,), positions (N,3) in a box of half-width box [m], velocities and preferred
    velocities [m/s] (v_z = 0 in 2D), and the [450, 550] m band in 3D (None without).
    """
    rng = np.random.default_rng(seed)
    ids = rng.permutation(10 * n)[:n] + 1
    pos = rng.uniform(-box, box, (n, 3))
    pos[:, 2] = rng.uniform(460.0, 540.0, n) if dim == 3 else 500.0
    vel = rng.uniform(-20, 20, (n, 3))
    pref = rng.uniform(-25, 25, (n, 3))
    if dim == 2:
        vel[:, 2] = pref[:, 2] = 0.0
    bands = np.tile([450.0, 550.0], (n, 1)) if (dim == 3 and with_band) else None
    return ids, pos, vel, pref, bands
