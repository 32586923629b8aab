"""Sectors for the spatial split: a partition of the plane, and a halo that holds every
neighbour an aircraft of the sector can see.
"""

import numpy as np
import pytest

from uam_common.airspace import Airspace, AirspaceConfig
from uam_common.sectors import HALO_MARGIN_M, Sectors

DETECTION_RADIUS_M = 200.0


@pytest.fixture(params=[1, 2, 3, 4])
def sectors(request):
    airspace = Airspace(AirspaceConfig(rings=7))
    return Sectors.of_airspace(airspace, request.param, DETECTION_RADIUS_M), airspace


def test_every_position_lies_in_exactly_one_sector(sectors):
    split, airspace = sectors
    rng = np.random.default_rng(1)
    positions = rng.uniform(-6000.0, 6000.0, size=(5000, 3))
    positions[:10, 0] = split.bounds[1:-1].repeat(10)[:10] if split.count > 1 else 0.0
    owner = split.sector_of(positions)
    assert ((owner >= 0) & (owner < split.count)).all()
    # a boundary itself belongs to the sector east of it
    for k, bound in enumerate(split.bounds[1:-1], start=1):
        assert split.sector_of(np.array([[bound, 0.0, 0.0]]))[0] == k


def test_sectors_hold_about_the_same_number_of_regions(sectors):
    split, airspace = sectors
    centres = airspace.centres[:airspace.regions_per_layer]
    counts = np.bincount(split.sector_of(centres), minlength=split.count)
    assert counts.sum() == airspace.regions_per_layer
    assert counts.max() - counts.min() <= max(2, counts.max() // 5), counts
    # no column of region centres is cut: the boundaries lie between centres
    for bound in split.bounds[1:-1]:
        assert np.abs(centres[:, 0] - bound).min() > 1.0


def test_a_sectors_message_holds_every_neighbour_within_the_detection_radius(sectors):
    split, _airspace = sectors
    rng = np.random.default_rng(7)
    # dense near the boundaries, where it matters, and spread over the airspace
    positions = rng.uniform(-4000.0, 4000.0, size=(3000, 3))
    near = rng.choice(len(positions), 1000, replace=False)
    positions[near, 0] = rng.choice(split.bounds[1:-1] if split.count > 1 else [0.0],
                                    len(near)) + rng.uniform(-250, 250, len(near))
    owner = split.sector_of(positions)
    gap = np.linalg.norm(positions[:, None, :] - positions[None, :, :], axis=2)
    for k in range(split.count):
        rows = split.rows_for(k, positions)
        assert rows[owner == k].all(), 'a sector message holds all its own aircraft'
        seen = (gap[owner == k] <= DETECTION_RADIUS_M).any(axis=0)
        assert rows[seen].all(), 'a neighbour within r_d of an own aircraft is missing'
        if split.count > 1:
            halo = rows & (owner != k)
            assert halo.any(), 'the test must exercise the halo'
            assert (rows.sum() < len(positions)), 'a sector message is not the whole traffic'


def test_the_halo_is_the_detection_radius_and_bad_arguments_are_refused():
    airspace = Airspace(AirspaceConfig(rings=3))
    split = Sectors.of_airspace(airspace, 2, DETECTION_RADIUS_M)
    assert split.halo_m == DETECTION_RADIUS_M + HALO_MARGIN_M
    with pytest.raises(ValueError, match='count must be >= 1'):
        Sectors(airspace.centres[:, :2], 0, 10.0)
    with pytest.raises(ValueError, match='at least as many regions'):
        Sectors(airspace.centres[:3, :2], 4, 10.0)
    with pytest.raises(ValueError, match='halo_m'):
        Sectors(airspace.centres[:, :2], 2, float('nan'))


def test_no_aircraft_is_no_rows():
    split = Sectors.of_airspace(Airspace(AirspaceConfig(rings=3)), 2, DETECTION_RADIUS_M)
    assert split.sector_of(np.zeros((0, 3))).shape == (0,)
    assert split.rows_for(1, np.zeros((0, 3))).shape == (0,)
