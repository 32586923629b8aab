"""What every report section shares: statistics, formatting, agreement rules, tables, figures
and helpers on stored runs.

Agreement column: for an effect (a relative change) the *direction* agrees when our mean change
has the paper's sign, the *size* agrees when our mean change is within a factor of
``SIZE_FACTOR`` of the paper's (1/2 <= ours / paper <= 2); for an absolute value (Table 2) the
size agrees within the same factor, the direction when the value grows with the altitude band as
the paper's does.
"""

import csv
from dataclasses import dataclass, field
import math
import pathlib
from typing import TYPE_CHECKING
import warnings

import numpy as np

if TYPE_CHECKING:     # for the annotations only, not imported at run time
    from collections.abc import Iterable, Sequence
    from types import ModuleType

    from uam_common.airspace import Airspace
    from uam_experiments.stored import StoredRun
    from uam_sim.mfd import Capacity, MfdFit

METRIC_LABELS = {
    'average_min_separation_m': 'Average minimum separation [m]',
    'average_travel_speed_mps': 'Average travel speed [m/s]',
    'trip_completion_rate_per_s': 'Trip completion rate [trip/s]',
    'energy_per_trip_kwh': 'Energy consumption [kWh/trip]',
    'steps_per_wall_s': 'Computational efficiency [step/s]',
}
STRATEGY_NAMES = {'baseline': 'baseline', 'guidance': 'proposed'}
SIZE_FACTOR = 2.0


# ---------------------------------------------------------------------------------------------
# Statistics and formatting

def mean_std(values: 'Iterable[float | None]') -> tuple[float, float, int]:
    """(mean, sample std (ddof 1; NaN for one value), n) over the finite values."""
    v = np.asarray([x for x in values if x is not None], dtype=float)
    v = v[np.isfinite(v)]
    if not len(v):
        return math.nan, math.nan, 0
    return float(v.mean()), float(v.std(ddof=1)) if len(v) > 1 else math.nan, len(v)


def fmt(value: float | np.integer | np.floating | None, digits: int = 4) -> str:
    """A number with ``digits`` significant digits ('n/a' for None or not finite)."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return 'n/a'
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    return f'{value:.{digits}g}'


def fmt_ms(stats: tuple[float, float, int], digits: int = 4, pct: bool = False) -> str:
    """'mean ± std (n=k)' of a ``mean_std`` triple (a signed percentage with ``pct``)."""
    mean, std, n = stats
    if n == 0:
        return 'n/a'
    unit = ' %' if pct else ''
    sign = '+' if pct and mean > 0 else ''
    if n == 1 or not math.isfinite(std):
        return f'{sign}{fmt(mean, digits)}{unit} (n=1)'
    return f'{sign}{fmt(mean, digits)} ± {fmt(std, 2)}{unit} (n={n})'


def pct_change(new: float | None, old: float | None) -> float:
    """100 (new - old) / |old| (NaN when either is missing or old is 0)."""
    if old is None or new is None or not math.isfinite(old) or old == 0:
        return math.nan
    return 100.0 * (new - old) / abs(old)


def agreement(ours_pct: float, paper_pct: float) -> str:
    """'direction yes/no, size yes/no' of our mean relative change against the paper's."""
    if not math.isfinite(ours_pct):
        return 'n/a'
    direction = np.sign(ours_pct) == np.sign(paper_pct)
    ratio = ours_pct / paper_pct if paper_pct else math.nan
    size = direction and 1.0 / SIZE_FACTOR <= ratio <= SIZE_FACTOR
    return (f'direction {"yes" if direction else "NO"}, size {"yes" if size else "no"} '
            f'(x{ratio:.2f})')


def paired_changes(base_runs: 'Iterable[StoredRun]', new_runs: 'Iterable[StoredRun]', key: str
                   ) -> list[float]:
    """Per seed: 100 (new - base) / base of ``key`` (seeds present in both)."""
    base = {r.seed: r.metrics.get(key) for r in base_runs}
    return [pct_change(r.metrics.get(key), base[r.seed]) for r in new_runs
            if r.seed in base and base[r.seed] is not None and r.metrics.get(key) is not None]


# ---------------------------------------------------------------------------------------------
# What a section returns

class Table:
    """A table: header, rows of strings, written as CSV and rendered as Markdown."""

    def __init__(self, key: str, title: str, header: list[str], note: str = '') -> None:
        self.key, self.title, self.header, self.note = key, title, header, note
        self.rows: list[list[str]] = []

    def add(self, *cells: object) -> None:
        self.rows.append([str(c) for c in cells])

    def write_csv(self, directory: pathlib.Path) -> pathlib.Path:
        path = directory / f'{self.key}.csv'
        with open(path, 'w', newline='', encoding='utf-8') as handle:
            writer = csv.writer(handle)
            writer.writerow(self.header)
            writer.writerows(self.rows)
        return path

    def markdown(self) -> str:
        lines = ['| ' + ' | '.join(self.header) + ' |',
                 '|' + '|'.join('---' for _ in self.header) + '|']
        lines += ['| ' + ' | '.join(c.replace('|', '/') for c in row) + ' |'
                  for row in self.rows]
        if not self.rows:
            lines.append('| ' + ' | '.join(['(no stored runs)'] + [''] *
                                           (len(self.header) - 1)) + ' |')
        return '\n'.join(lines)


@dataclass
class Figure:
    """A drawn figure: file name (under figures/), caption, path written."""

    name: str
    caption: str
    path: pathlib.Path


@dataclass
class Section:
    """One section of the report.

    Attributes:
        title: the section heading.
        intro: paragraphs shown before the tables.
        tables: its tables, in order.
        figures: its figures, in order.
        text: paragraphs shown after the tables and figures (numbers filled in from them).
        discussion: bullets for "where we disagree with the paper" (numbers filled in from the
            section's tables, the scenario parameters or the paper's constants, never typed).
    """

    title: str
    tables: list[Table] = field(default_factory=list)
    figures: list[Figure] = field(default_factory=list)
    text: list[str] = field(default_factory=list)
    discussion: list[str] = field(default_factory=list)
    intro: list[str] = field(default_factory=list)


def figures_module() -> 'ModuleType':
    """paper_figures, imported on first use (matplotlib is slow to import)."""
    from uam_experiments import paper_figures
    return paper_figures


# ---------------------------------------------------------------------------------------------
# Helpers on stored runs

def airspace_of(run: 'StoredRun') -> 'Airspace':
    """The Airspace a stored run flew in."""
    from uam_common.airspace import Airspace
    return Airspace(run.scenario().airspace)


def pooled_samples(runs: 'Sequence[StoredRun]', xkey: str, ykey: str
                   ) -> tuple[np.ndarray, np.ndarray]:
    """The MFD samples ``xkey``, ``ykey`` of several runs concatenated."""
    x = np.concatenate([np.asarray(r.metrics['mfd']['samples'][xkey], dtype=float)
                        for r in runs] or [np.zeros(0)])
    y = np.concatenate([np.asarray(r.metrics['mfd']['samples'][ykey], dtype=float)
                        for r in runs] or [np.zeros(0)])
    return x, y


def fit(x: np.ndarray, y: np.ndarray) -> 'MfdFit | None':
    """mfd.fit_mfd, or None when the samples cannot be fitted."""
    from uam_sim import mfd
    try:
        with warnings.catch_warnings():     # degenerate tiny samples: scipy's step warnings
            warnings.simplefilter('ignore', RuntimeWarning)
            return mfd.fit_mfd(x, y)
    except ValueError:
        return None


def capacity(k: np.ndarray, q: np.ndarray) -> 'Capacity | None':
    """mfd.capacity, or None when the samples cannot be fitted."""
    from uam_sim import mfd
    try:
        with warnings.catch_warnings():
            warnings.simplefilter('ignore', RuntimeWarning)
            return mfd.capacity(k, q)
    except ValueError:
        return None


def plateau(run: 'StoredRun') -> tuple[float, float]:
    """The time window of the peak demand rate of the run's (first) ramped stream [s]."""
    data = run.scenario().to_dict()
    stream = data['demand']['inflow'][0]
    knots = stream.get('profile')
    if not knots:
        return 0.0, float(data['duration_s'])
    peak = max(r for _, r in knots)
    times = [t for t, r in knots if r == peak]
    return float(times[0]), float(times[-1])


def inside_counts(airspace: 'Airspace', run: 'StoredRun', regions: 'Iterable[int]',
                  start_s: float, end_s: float) -> dict[int, set[int]] | None:
    """Per step in [start_s, end_s): ids of aircraft inside ``regions`` (from trajectories)."""
    s = run.series
    if 'traj_step' not in s or not len(s['traj_step']):
        return None
    dt = run.metrics.get('dt_s', 1.0)
    steps, ids, pos = s['traj_step'], s['traj_id'], s['traj_pos']
    mask = (steps * dt >= start_s) & (steps * dt < end_s)
    reg = airspace.region_of(pos[mask])
    inside = np.isin(reg, list(regions))
    per_step: dict[int, set] = {}
    for k, i in zip(steps[mask][inside], ids[mask][inside]):
        per_step.setdefault(int(k), set()).add(int(i))
    return per_step


def depth_m(airspace: 'Airspace', positions: np.ndarray, regions: np.ndarray) -> np.ndarray:
    """Distance of each point inside its region's hexagon from the hexagon's boundary [m]."""
    pts = np.atleast_2d(positions)
    rel = pts[:, :2] - airspace.centres[regions, :2]
    return airspace.apothem_m - np.max(np.abs(rel @ airspace.direction_unit[:3].T), axis=1)


EN_ROUTE_EXCLUSION_M = 250.0     # one region radius around each origin and destination


def en_route_min_separation_m(series: dict, exclusion_m: float = EN_ROUTE_EXCLUSION_M
                              ) -> float:
    """Average minimum separation counting only en-route samples [m].

    Like ``average_min_separation_m`` (per aircraft, the minimum over its flight of the distance
    to the nearest other active aircraft, averaged over aircraft), but an aircraft's samples
    within ``exclusion_m`` of its own origin or destination are left out (neighbours are all
    active aircraft). This separates what the traffic management does from the spacing imposed
    at departure and arrival. NaN without trajectories.
    """
    from scipy.spatial import cKDTree
    steps = series.get('traj_step')
    if steps is None or not len(steps):
        return math.nan
    ids, pos = series['traj_id'], series['traj_pos']
    origins, destinations = series['flight_origins_m'], series['flight_destinations_m']
    best = np.full(len(origins), np.inf)
    order = np.argsort(steps, kind='stable')
    steps, ids, pos = steps[order], ids[order], pos[order]
    bounds = np.flatnonzero(np.diff(steps)) + 1
    for idx in np.split(np.arange(len(steps)), bounds):
        if len(idx) < 2:
            continue
        p, i = pos[idx], ids[idx]
        en_route = ((np.linalg.norm(p - origins[i], axis=1) > exclusion_m)
                    & (np.linalg.norm(p - destinations[i], axis=1) > exclusion_m))
        if not en_route.any():
            continue
        dist, _ = cKDTree(p).query(p[en_route], k=2)
        np.minimum.at(best, i[en_route], dist[:, 1])
    finite = best[np.isfinite(best)]
    return float(finite.mean()) if len(finite) else math.nan
