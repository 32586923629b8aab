"""Section 3: airspace capacity per altitude band, Table 2 and Fig. 12 of the paper.

Flow-density samples of the intersection runs pooled per band over the three scenarios and both
strategies; ``mfd.capacity`` per seed (mean ± std) and over all seeds pooled.
"""

import inspect
import math
from typing import Any, TYPE_CHECKING

import numpy as np

from uam_experiments import experiments as ex
from uam_experiments.report.common import (
    capacity,
    Figure,
    figures_module,
    fmt,
    fmt_ms,
    mean_std,
    pooled_samples,
    Section,
    SIZE_FACTOR,
    STRATEGY_NAMES,
    Table,
)
from uam_experiments.report.paper import PAPER
from uam_sim import mfd

if TYPE_CHECKING:     # for the annotations only, not imported at run time
    import pathlib

TITLE = '3. Airspace capacity per altitude band (Table 2)'
QUANTITIES = (('k_jam_per_km2', 'K_jam [aircraft/km²]'), ('k_cr_per_km2', 'K_cr [aircraft/km²]'),
              ('q_cr_per_s_km', 'Q(K_cr) [aircraft/(s km)]'))


def band_capacity(runs: list[ex.StoredRun], band: str
                  ) -> tuple[list[ex.StoredRun], mfd.Capacity | None, dict[str, list[float]],
                             tuple[np.ndarray, np.ndarray]]:
    """Capacity of one band: (pooled Capacity or None, {quantity: [per-seed values]}, (k, q))."""
    group = [r for r in runs if r.name.endswith('_' + band)]
    k, q = pooled_samples(group, 'density_per_km2', 'flow_per_s_km')
    pooled = capacity(k, q) if group else None
    per_seed: dict[str, list] = {key: [] for key, _ in QUANTITIES}
    for seed in sorted({r.seed for r in group}):
        c = capacity(*pooled_samples([r for r in group if r.seed == seed],
                                     'density_per_km2', 'flow_per_s_km'))
        for key in per_seed:
            per_seed[key].append(getattr(c, key) if c is not None else math.nan)
    return group, pooled, per_seed, (k, q)


def section(out: 'pathlib.Path', fig_dir: 'pathlib.Path', profile: ex.Profile) -> Section:
    """Table 2 (capacity per band) and the aggregated flow-density figure."""
    runs = ex.load_runs(out, 'intersections')
    paper = PAPER['table2']
    cap = Table('table2_capacity', 'Airspace capacity per altitude band from the aggregated '
                f'flow-density MFD (paper {paper["cite"]}); Q in aircraft/(s km) (see note)',
                ['altitude band', 'quantity', 'ours: mean ± std over seeds',
                 'ours: all seeds pooled', 'paper', 'ours / paper',
                 'relative to z = 500 m: ours / paper', 'agreement'])
    panels = []
    band_values: dict[str, dict] = {}
    row_keys = []
    for band in ex.BANDS:
        group, pooled, per_seed, (k, q) = band_capacity(runs, band)
        if not group:
            continue
        band_values[band] = {key: mean_std(v)[0] for key, v in per_seed.items()}
        for key, label in QUANTITIES:
            stats = mean_std(per_seed[key])
            ratio = stats[0] / paper[band][key] if math.isfinite(stats[0]) else math.nan
            row_keys.append((band, key))
            cap.add(ex.BAND_LABELS[band], label, fmt_ms(stats),
                    fmt(getattr(pooled, key)) if pooled is not None else 'n/a',
                    fmt(paper[band][key]), fmt(ratio, 3), '', '')
        series: dict[str, dict[str, Any]] = {}
        for strategy in ('baseline', 'guidance'):
            sub = [r for r in group if r.strategy == strategy]
            kk, qq = pooled_samples(sub, 'density_per_km2', 'flow_per_s_km')
            series[STRATEGY_NAMES[strategy]] = {'x': kk, 'y': qq, 'fit': None,
                                                'style': strategy}
        series['fit, both pooled'] = {'x': np.zeros(0), 'y': np.zeros(0),
                                      'x_max': float(np.nanmax(k)) if len(k) else 0.0,
                                      'fit': pooled.fit if pooled is not None else None,
                                      'style': 'k'}
        panels.append((ex.BAND_LABELS[band], series))
    # Agreement: size within the factor, direction = grows with the band like the paper's.
    ratios = []
    for row, (band, key) in zip(cap.rows, row_keys):
        values = [band_values[b][key] for b in ex.BANDS if b in band_values]
        grows = len(values) == 3 and all(np.diff(values) > 0)
        try:
            ratio = float(row[5])
        except ValueError:
            ratio = math.nan
        ratios.append(ratio)
        size = math.isfinite(ratio) and 1 / SIZE_FACTOR <= ratio <= SIZE_FACTOR
        if '2d' in band_values:
            ours_rel = band_values[band][key] / band_values['2d'][key]
            row[6] = f'{ours_rel:.2f} / {paper[band][key] / paper["2d"][key]:.2f}'
        row[7] = (f'grows with band: {"yes" if grows else "NO"}, size '
                  f'{"yes" if size else "no"}') if math.isfinite(ratio) else 'n/a'
    figures = []
    if panels:
        path = figures_module().mfd_panels(panels, fig_dir / 'fig_flow_density.png',
                                           'Flow-density relationships (aggregated)',
                                           xlabel='density K [aircraft/km²]',
                                           ylabel='flow Q [aircraft/(s km)]')
        figures.append(Figure('fig_flow_density.png', 'Aggregated flow-density MFD per '
                              'altitude band (three scenarios, both strategies, all seeds), fit '
                              'and critical point (paper Fig. 12)', path))
    discussion = []
    density_ratios = [r for r, (_, key) in zip(ratios, row_keys)
                      if key != 'q_cr_per_s_km' and math.isfinite(r)]
    if runs:
        scn = runs[0].scenario()
        jam = inspect.signature(mfd.capacity).parameters['jam_fraction'].default
        spread = (f' (ours / paper {min(density_ratios):.1f} to {max(density_ratios):.1f} '
                  'for the densities)' if density_ratios else '')
        discussion.append(
            '**Capacity (Table 2)**: our densities are Edie measurements in the measurement '
            f'cylinder (radius {scn.measurement.radius_m:g} m) around the intersection, pooled '
            "over the three scenarios and both strategies; the paper's measurement area for "
            'the aggregated MFD is not stated' + spread + '. K_jam is extrapolated (the fitted '
            f'curve never reaches zero; defined where Q falls to {100 * jam:g} % of Q(K_cr)) '
            'and depends on how far past the critical point the samples go, so it is the least '
            'reliable figure. Because the absolute densities depend on the measurement area, '
            'the comparable figure is each value relative to the z = 500 m value (the column '
            '"relative to z = 500 m"). It cancels the area and tests the paper\'s finding that '
            'capacity grows with the altitude range.')
    return Section(TITLE, [cap], figures, [], discussion)
