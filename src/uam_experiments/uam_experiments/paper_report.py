"""The reproduction report: tables recomputed from the stored runs, beside the paper's values.

``build_report(out, profile)`` reads ``<out>/runs`` (written by
``uam_experiments.experiments``) and assembles the sections of ``uam_experiments.report``, one
module per section of the paper's results, each returning its tables, figures, text and its
points for the discussion (``report.common.Section``):

    report.motivating      1. uniform vs directional OD (sec. 1)
    report.intersections   2. heat maps, intersection accumulation, outflow-accumulation MFDs
    report.capacity        3. capacity per altitude band (Table 2)
    report.near_critical   4. baseline vs proposed near the critical flow (Table 3)
    report.two_layer       5. two layers vs one (sec. 3.2.2)
    report.no_fly          6. dynamic and sub-cell no-fly zones (sec. 3.2.3)
    report.gap             7. fast approximation vs exhaustive search (sec. 3.2.4)
    report.parameters      every parameter of every run

Every figure is drawn into ``<out>/figures`` (``uam_experiments.paper_figures``), every table
written as CSV into ``<out>/tables``, and the report to ``<out>/report.md`` and, rendered with
Python-Markdown (``report.render``), ``<out>/report.html``. Nothing of ours in a table or in
the discussion is typed in: it comes from the stored metrics.json / timeseries.npz / gap records
every time the report is built; the paper's numbers are the constants in ``report.paper.PAPER``
with the table or section they come from. The agreement rules are in ``report.common``.
"""

import math
import pathlib
import time
from typing import Any

from uam_experiments import experiments as ex
from uam_experiments.report import (
    capacity,
    gap,
    intersections,
    motivating,
    near_critical,
    no_fly,
    parameters,
    render,
    two_layer,
)
from uam_experiments.report.common import (
    airspace_of,
    figures_module,
    Section,
    SIZE_FACTOR,
    STRATEGY_NAMES,
)
from uam_experiments.report.paper import PAPER

__all__ = ['build_report', 'PAPER']

SECTIONS = (motivating, intersections, capacity, near_critical, two_layer, no_fly, gap)


def _header(profile: ex.Profile, timing: dict | None) -> list[str]:
    lines = [f'# Reproduction of Weng et al. (2025), section 3 — profile `{profile.name}`', '',
             f'Profile: {profile.description}', '',
             'Every number in the tables below is recomputed from the stored runs under '
             '`runs/` each time this report is built (`uam reproduce --report-only`); the '
             "paper's values are constants in `uam_experiments/report/paper.py` with their "
             'table or section. Spread is the sample standard deviation over seeds (the paper '
             'reports single runs). Changes are paired by seed (same demand realisation). '
             f'Agreement: direction = same sign as the paper; size = within a factor of '
             f"{SIZE_FACTOR:g} of the paper's value.", '']
    if profile.time_scale != 1.0 or profile.duration_cap_s is not None:
        lines += [f'**Shortened by this profile**: every time of the long scenarios (ramped '
                  f'intersections, near-critical, two-layer, no-fly zones) is multiplied by '
                  f'{profile.time_scale:g} (durations, ramp knots, demand windows, closure '
                  'windows; rates unchanged, so the ramps reach the same peak faster)'
                  + (f', and every run is cut at {profile.duration_cap_s:g} s'
                     if profile.duration_cap_s else '') + '. The heat-map window is scaled '
                  'the same way. The `full` profile runs the scenario files as they are.', '']
    if timing:
        measured = timing.get('measured_s')
        lines += ['Run time on this 2-core machine (shared with other jobs): '
                  + (f'the command took {measured:.0f} s in all, ' if measured else '')
                  + f'{timing.get("measured_runs_s", math.nan):.0f} s of it for '
                  f'{timing.get("ran", "?")} runs with {timing.get("jobs", "?")} jobs '
                  f'({timing.get("skipped", 0)} runs reused from an earlier invocation); '
                  f'estimated up front: {timing.get("estimated_s", math.nan):.0f} s.', '']
    return lines


def _section_lines(section: Section, table_dir: pathlib.Path, tables: list[pathlib.Path],
                   figures: list[pathlib.Path]) -> list[str]:
    lines = [f'## {section.title}', '']
    lines += section.intro + ([''] if section.intro else [])
    for table in section.tables:
        tables.append(table.write_csv(table_dir))
        lines += [f'**{table.title}** ([{table.key}.csv](tables/{table.key}.csv))', '',
                  table.markdown(), '']
    for figure in section.figures:
        figures.append(figure.path)
        lines += [f'![{figure.caption}](figures/{figure.name})', '']
    return lines + section.text + ([''] if section.text else [])


def build_report(out: str | pathlib.Path, profile: ex.Profile, gif: bool = True,
                 timing: dict | None = None,
                 total_started: float | None = None) -> dict:
    """Draw every figure, write every table and the report from the stored runs in ``out``.

    Returns:
        {'markdown': path, 'html': path, 'figures': [paths], 'tables': [paths]}.
    """
    out = pathlib.Path(out)
    fig_dir, table_dir = out / 'figures', out / 'tables'
    fig_dir.mkdir(parents=True, exist_ok=True)
    table_dir.mkdir(parents=True, exist_ok=True)
    sections = [module.section(out, fig_dir, profile) for module in SECTIONS]
    figures: list[pathlib.Path] = []
    tables: list[pathlib.Path] = []
    gif_path = _animation(out, fig_dir) if gif else None
    lines = _header(profile, timing)
    for section in sections:
        lines += _section_lines(section, table_dir, tables, figures)
    if gif_path is not None:
        figures.append(gif_path)
        lines += ['## Animation', '', f'![Animated run: aircraft over the hexagonal airspace, '
                  f'coloured by altitude](figures/{gif_path.name})', '']
    points = [point for section in sections for point in section.discussion]
    lines += ['## Where we disagree with the paper, and why we think so', '']
    lines += [f'- {point}' for point in points] + ['']
    lines += _section_lines(parameters.section(out, fig_dir, profile), table_dir, tables, figures)
    if total_started is not None:
        lines += [f'Report built in {time.perf_counter() - total_started:.0f} s after the '
                  'command started.', '']
    markdown = '\n'.join(lines)
    md_path = out / 'report.md'
    md_path.write_text(markdown, encoding='utf-8')
    html_path = out / 'report.html'
    html_path.write_text(render.to_html(markdown, f'Reproduction ({profile.name})'),
                         encoding='utf-8')
    return {'markdown': md_path, 'html': html_path, 'figures': figures, 'tables': tables}


def _animation(out: pathlib.Path, fig_dir: pathlib.Path) -> pathlib.Path | None:
    """GIF of the '+' [400, 600] m runs with trajectories, baseline beside proposed."""
    name = 'plus_3d_200'
    # list[list[StoredRun]] here, list[StoredRun] from the next line on
    runs: list[Any] = [ex.load_runs(out, 'intersections', name, strategy) for strategy in
                       ('baseline', 'guidance')]
    runs = [group[0] for group in runs if group and len(group[0].series.get('traj_step', ()))]
    if not runs:
        return None
    scn = runs[0].scenario()
    panels = [(STRATEGY_NAMES[r.strategy], r.series['traj_step'], r.series['traj_id'],
               r.series['traj_pos']) for r in runs]
    return figures_module().animation_gif(airspace_of(runs[0]), panels, scn.dt_s,
                                          fig_dir / f'anim_{name}.gif',
                                          f'"+" scenario, z in [400, 600] m, seed '
                                          f'{runs[0].seed}')

