"""uam reproduce: the tiny profile's pipeline, tables recomputed from stored runs, resuming."""

import csv
import json
import re
import shutil

import numpy as np
import pytest

from uam_experiments import derived, experiments, paper_report, reproduce
from uam_experiments.report.common import airspace_of
from uam_sim import mfd

# The tiny runs' few MFD samples are degenerate; scipy's least squares warns while fitting them.
pytestmark = pytest.mark.filterwarnings('ignore:divide by zero encountered:RuntimeWarning')

EXPECTED_FIGURES = {
    'fig_motivating_trajectories.png', 'fig_heatmaps_2d.png', 'fig_heatmaps_3d_100.png',
    'fig_heatmaps_3d_200.png', 'fig_mfd_plus.png', 'fig_mfd_hash.png', 'fig_mfd_star.png',
    'fig_flow_density.png', 'fig_trajectories_star_3d_200.png', 'fig_heatmaps_single_layer.png',
    'fig_heatmaps_two_layer.png', 'fig_trajectories_two_layer.png', 'fig_no_fly_timeline.png',
    'fig_heatmaps_no_fly.png', 'fig_no_fly_subcells.png', 'fig_gap_time_and_cost.png',
    'fig_gap_paths.png', 'anim_plus_3d_200.gif'}
EXPECTED_TABLES = {
    'table_motivating', 'table_intersection_accumulation', 'table_mfd_critical_points',
    'table2_capacity', 'table3_metrics', 'table3_demand', 'table3_metrics_x0.5',
    'table_two_layer', 'table_two_layer_x0.5', 'table_no_fly_dynamic',
    'table_no_fly_subcells', 'table_gap', 'parameters_common', 'parameters_per_scenario'}


@pytest.fixture(scope='module')
def tiny_out(tmp_path_factory):
    out = tmp_path_factory.mktemp('reproduce') / 'tiny'
    assert reproduce.main(['--profile', 'tiny', '--out', str(out), '--jobs', '2']) == 0
    return out


def _copy(tiny_out, tmp_path):
    target = tmp_path / 'copy'
    shutil.copytree(tiny_out, target)
    return target


def _table(out, key):
    with open(out / 'tables' / f'{key}.csv', newline='', encoding='utf-8') as handle:
        return list(csv.DictReader(handle))


def _mean_of(cell: str) -> float:
    """The mean of a 'mean ± std (n=k)' cell (or a plain number)."""
    return float(re.match(r'^[+]?(-?[0-9.e+-]+)', cell).group(1))


def test_tiny_pipeline_writes_every_figure_and_table_and_references_them(tiny_out):
    report = (tiny_out / 'report.md').read_text()
    html = (tiny_out / 'report.html').read_text()
    figures = {p.name for p in (tiny_out / 'figures').iterdir()}
    assert EXPECTED_FIGURES <= figures
    for name in EXPECTED_FIGURES:
        assert (tiny_out / 'figures' / name).stat().st_size > 1000, name
        assert f'figures/{name}' in report, name
        assert f'figures/{name}' in html, name
    tables = {p.stem for p in (tiny_out / 'tables').glob('*.csv')}
    assert EXPECTED_TABLES <= tables
    for key in EXPECTED_TABLES:
        assert f'tables/{key}.csv' in report, key
        assert _table(tiny_out, key), f'{key} has no rows'
    # The paper's values stand beside ours, and every run's parameters are listed.
    assert '303.9' in report and '-74.1 %' in report and '+56.3 %' in report
    assert 'control_gain_per_s' in report and 'time_horizon_s' in report
    assert 'Shortened by this profile' in report


def test_table3_is_recomputed_from_the_stored_metrics(tiny_out, tmp_path):
    out = _copy(tiny_out, tmp_path)
    profile = experiments.load_profile('tiny')
    runs = experiments.load_runs(out, 'near_critical', 'plus_2d_near_critical', 'guidance')
    assert len(runs) == len(profile.seeds)
    key = 'average_travel_speed_mps'
    assert all(r.metrics[key] is not None for r in runs)     # every tiny run has flights
    row = next(r for r in _table(out, 'table3_metrics') if r['metric'].startswith('Average '
                                                                                 'travel'))
    expected = np.mean([r.metrics[key] for r in runs])
    assert _mean_of(row['proposed (ours)']) == pytest.approx(expected, rel=1e-3)
    # Edit one stored run: the rebuilt table follows.
    path = runs[0].run_dir / 'metrics.json'
    data = json.loads(path.read_text())
    data[key] = 1234.5
    path.write_text(json.dumps(data))
    paper_report.build_report(out, profile, gif=False)
    row = next(r for r in _table(out, 'table3_metrics') if r['metric'].startswith('Average '
                                                                                 'travel'))
    edited = np.mean([1234.5] + [r.metrics[key] for r in runs[1:]])
    assert _mean_of(row['proposed (ours)']) == pytest.approx(edited, rel=1e-3)
    base = {r.seed: r.metrics[key] for r in experiments.load_runs(
        out, 'near_critical', 'plus_2d_near_critical', 'baseline')}
    change = np.mean([100 * (1234.5 - base[runs[0].seed]) / base[runs[0].seed]] +
                     [100 * (r.metrics[key] - base[r.seed]) / base[r.seed] for r in runs[1:]])
    assert _mean_of(row['change (ours, paired)']) == pytest.approx(change, rel=5e-3)  # 3 digits


def test_capacity_table_is_recomputed_from_the_stored_samples(tiny_out, tmp_path):
    out = _copy(tiny_out, tmp_path)
    profile = experiments.load_profile('tiny')
    group = [r for r in experiments.load_runs(out, 'intersections') if r.name.endswith('_2d')]

    def pooled_k_cr():
        k = np.concatenate([r.metrics['mfd']['samples']['density_per_km2'] for r in group])
        q = np.concatenate([r.metrics['mfd']['samples']['flow_per_s_km'] for r in group])
        return mfd.capacity(k, q).k_cr_per_km2

    def table_k_cr():
        row = next(r for r in _table(out, 'table2_capacity')
                   if r['altitude band'] == 'z = 500 m' and r['quantity'].startswith('K_cr'))
        return float(row['ours: all seeds pooled'])

    assert table_k_cr() == pytest.approx(pooled_k_cr(), rel=1e-3)
    # Doubling every stored flow sample of one run changes the pooled fit and the table.
    before = table_k_cr()
    path = group[0].run_dir / 'metrics.json'
    data = json.loads(path.read_text())
    samples = data['mfd']['samples']
    samples['density_per_km2'] = [3.0 * v + 5.0 for v in samples['density_per_km2']]
    path.write_text(json.dumps(data))
    group[0].metrics = data
    paper_report.build_report(out, profile, gif=False)
    assert table_k_cr() == pytest.approx(pooled_k_cr(), rel=1e-3)
    assert table_k_cr() != pytest.approx(before, rel=1e-6)


def test_resuming_does_not_redo_finished_runs(tiny_out, tmp_path, capsys):
    out = _copy(tiny_out, tmp_path)
    metrics = sorted(out.glob('runs/*/*/*/seed*/metrics.json'))
    stamps = {p: p.stat().st_mtime_ns for p in metrics}
    gap_stamps = {p: p.stat().st_mtime_ns for p in out.glob('runs/gap/n*.json')}
    report_stamp = (out / 'report.md').stat().st_mtime_ns
    assert reproduce.main(['--profile', 'tiny', '--out', str(out), '--jobs', '1',
                           '--no-report']) == 0
    printed = capsys.readouterr().out
    assert 'runs: 0 done now' in printed and 'report: not built (--no-report' in printed
    assert (out / 'report.md').stat().st_mtime_ns == report_stamp
    assert all(p.stat().st_mtime_ns == t for p, t in stamps.items())
    assert all(p.stat().st_mtime_ns == t for p, t in gap_stamps.items())
    # A run without its metrics.json (interrupted) is the only one redone.
    victim = metrics[0]
    victim.unlink()
    assert reproduce.main(['--profile', 'tiny', '--out', str(out), '--jobs', '1',
                           '--no-report']) == 0
    assert 'runs: 1 done now' in capsys.readouterr().out
    assert victim.is_file()
    assert all(p.stat().st_mtime_ns == t for p, t in stamps.items() if p != victim)


def test_another_profile_in_the_same_directory_is_refused(tiny_out, tmp_path, capsys):
    out = _copy(tiny_out, tmp_path)
    assert reproduce.main(['--profile', 'quick', '--out', str(out), '--only', 'motivating',
                           '--no-gif']) == 2
    assert "profile 'tiny'" in capsys.readouterr().err


def test_no_fly_table_counts_aircraft_inside_from_the_trajectories(tiny_out):
    runs = experiments.load_runs(tiny_out, 'no_fly', 'no_fly_zone')
    rows = _table(tiny_out, 'table_no_fly_dynamic')
    assert [int(r['seed']) for r in rows] == [r.seed for r in runs]
    for run, row in zip(runs, rows):
        scenario = run.scenario()
        closure = scenario.closures[0]
        airspace = airspace_of(run)
        s = run.series
        k0 = int(round(closure.start_s / scenario.dt_s))
        at_close = s['traj_pos'][s['traj_step'] == k0]
        inside = np.isin(airspace.region_of(at_close), closure.region_ids).sum() \
            if len(at_close) else 0
        assert int(row['inside at closing']) == inside


def test_profile_errors_name_the_file_and_the_key(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('name: bad\nseeds: [1, 1]\n')
    with pytest.raises(experiments.ProfileError, match=r'bad.yaml: seeds: expected distinct'):
        experiments.load_profile(bad)
    bad.write_text('name: bad\ngap: {sizes: [2, 3], picture_size: 9}\n')
    with pytest.raises(experiments.ProfileError, match=r'bad.yaml: gap.picture_size'):
        experiments.load_profile(bad)
    bad.write_text('name: bad\ntime_scal: 0.5\n')
    with pytest.raises(experiments.ProfileError, match=r'bad.yaml: time_scal: unknown key'):
        experiments.load_profile(bad)
    bad.write_text('name: bad\ntime_scale: -1\n')
    with pytest.raises(experiments.ProfileError, match=r'bad.yaml: time_scale: expected a value'):
        experiments.load_profile(bad)
    with pytest.raises(experiments.ProfileError, match='known profiles: .*quick'):
        experiments.load_profile('no_such_profile')
    with pytest.raises(ValueError, match='unknown experiment'):
        experiments.resolve_experiments(['motivatin'])


def test_scale_times_compresses_every_time_but_not_the_rates():
    data = {'duration_s': 2700.0,
            'demand': {'inflow': [{'profile': [[0.0, 0.0], [1200.0, 0.2], [2100.0, 0.0]]},
                                  {'rate_per_s': 0.1, 'start_s': 100.0, 'end_s': 900.0},
                                  {'count': 3, 'departure_s': [10.0, 20.0]}]},
            'closures': [{'regions': [0], 'start_s': 2400.0, 'end_s': 3000.0}]}
    scaled = experiments.scale_times(data, 0.5)
    assert scaled['duration_s'] == 1350.0
    assert scaled['demand']['inflow'][0]['profile'] == [[0.0, 0.0], [600.0, 0.2], [1050.0, 0.0]]
    assert scaled['demand']['inflow'][1] == {'rate_per_s': 0.1, 'start_s': 50.0, 'end_s': 450.0}
    assert scaled['demand']['inflow'][2]['departure_s'] == [5.0, 10.0]
    assert scaled['closures'][0]['start_s'] == 1200.0 and scaled['closures'][0]['end_s'] == 1500.0
    assert data['duration_s'] == 2700.0           # the input is not modified


def test_every_profile_file_loads_and_defines_every_experiment():
    for path in sorted(experiments.PROFILE_DIR.glob('*.yaml')):
        profile = experiments.load_profile(path)
        specs = experiments.run_specs(profile)
        assert {s.experiment for s in specs} == set(experiments.EXPERIMENTS) - {'gap'}
        # Baseline and guidance of a comparison get the same demand (only the strategy differs).
        pairs = {}
        for s in specs:
            data = dict(s.data, strategy=None)
            pairs.setdefault((s.experiment, s.name, s.seed), []).append(json.dumps(
                data, sort_keys=True))
        assert all(len(set(v)) == 1 for v in pairs.values())


def test_near_critical_demand_is_the_derived_critical_outflow(tiny_out):
    values = json.loads((tiny_out / 'derived.json').read_text())
    assert values == json.loads(json.dumps(derived.derive(tiny_out)))  # from the stored runs
    near = values['near_critical']
    assert near['runs'] == [f'intersections/plus_2d/baseline/seed{s}'
                            for s in experiments.load_profile('tiny').seeds]
    file_rates = [s['rate_per_s'] for s in experiments._scenario_dict(
        'plus_2d_near_critical')['demand']['inflow']]
    for run in experiments.load_runs(tiny_out, 'near_critical', 'plus_2d_near_critical'):
        rates = [s.profile[0][1] for s in run.scenario().demand.inflow]
        if near['inside_data']:
            assert rates == pytest.approx([near['critical_outflow_per_s'] / 4] * 4)
        else:                       # tiny runs rarely show a critical point: the file's rate
            assert rates == pytest.approx(file_rates)
    # A fitted point inside the data sets every stream to its share; one beyond it does not.
    fitted = {'near_critical': {'inside_data': True, 'critical_outflow_per_s': 0.48}}
    data = experiments.near_critical_scenario(fitted)
    assert [s['rate_per_s'] for s in data['demand']['inflow']] == pytest.approx([0.12] * 4)
    fitted['near_critical']['inside_data'] = False
    data = experiments.near_critical_scenario(fitted)
    assert [s['rate_per_s'] for s in data['demand']['inflow']] == pytest.approx(file_rates)


def test_gap_uses_the_measured_critical_accumulation(tiny_out):
    values = json.loads((tiny_out / 'derived.json').read_text())['gap']
    records = experiments.load_gap(tiny_out)
    assert records
    expected = values['critical_accumulation']
    if expected is None:                       # no capacity fit: the airspace default
        from uam_common.airspace import Airspace, AirspaceConfig
        expected = float(Airspace(AirspaceConfig()).critical_accumulation[0])
    assert all(r['critical_accumulation'] == pytest.approx(expected) for r in records)


def test_completion_window_is_scaled_with_the_profile():
    profile = experiments.load_profile('quick')
    spec = next(s for s in experiments.run_specs(profile, ('near_critical',))
                if s.name == 'plus_2d_near_critical')
    window = experiments._scenario_dict('plus_2d_near_critical')['metrics']['completion_window_s']
    assert spec.data['metrics']['completion_window_s'] == [t * 0.5 for t in window]
    assert spec.data['stop_when_all_arrived'] is False


def test_a_failed_run_is_named_and_the_others_are_stored(tmp_path, monkeypatch):
    real_execute = experiments._execute

    def failing_once(spec):
        if spec.name == 'uniform_od_20' and spec.seed == 1:
            raise RuntimeError('solver diverged')
        return real_execute(spec)

    monkeypatch.setattr(experiments, '_execute', failing_once)
    profile = experiments.load_profile('tiny')
    lines = []
    result = experiments.run_all(profile, tmp_path / 'out', jobs=1, experiments=('motivating',),
                                 log=lines.append)
    key = 'motivating/uniform_od_20/baseline/seed1'
    assert result['failed'] == {key: 'RuntimeError: solver diverged'}
    assert any('FAILED ' + key in line for line in lines)
    specs = experiments.run_specs(profile, ('motivating',))
    assert len(result['ran']) == len(specs) - 1
    for spec in specs:
        assert spec.done(tmp_path / 'out') == (experiments._key(spec) != key)
        if spec.done(tmp_path / 'out'):
            assert (spec.run_dir(tmp_path / 'out') / 'reproduce_run.json').is_file()
