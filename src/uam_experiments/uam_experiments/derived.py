"""Values the experiments take from our own measurements: one place, computed from stored runs.

Two figures of the paper's experiments are not given by the paper and are derived here from the
intersection runs (the ramped "+", "#", "*" demand) that ``uam reproduce`` makes anyway:

* **Table 3's demand.** The paper adjusts "the demand to a fixed level close to the critical
  flow" (sec. 3.2.1). The critical flow in the paper's own sense is the critical point of the
  fitted outflow-accumulation MFD, G(N_cr) = alpha N_cr exp(-1/beta) (sec. 3.2.1, the fit of
  Safadi et al.). We fit it to the outflow-accumulation samples of the "+" 2D baseline runs of
  the same profile (every seed pooled; the scenario Table 3 uses, under the strategy that
  congests) and give each of the near-critical scenario's streams an equal share of G(N_cr).
  The fit is used only when its critical point lies inside the observed accumulation (an
  extrapolated critical point is not a measured one); otherwise the scenario file's rate stays
  and the report says so.
* **N_cr of the speed rule for the planner comparison.** Eq. 3 needs N_cr per region; the
  default derives it from the paper's Table 2 (K_cr x hexagon area, 2.2 aircraft), which is
  about a fifth of what our own simulator sustains. For the planner comparison we use our own
  measured K_cr of the z = 500 m band (``mfd.capacity`` over the flow-density samples of every
  2D intersection run, both strategies, all seeds pooled: the "all seeds pooled" column of our
  Table 2) times the hexagon area.

``derive(out)`` computes both from the stored runs and ``load_or_derive(out)`` keeps them in
``<out>/derived.json`` (written once, so that a resumed directory keeps the demand its
near-critical runs were made with; delete the file and those runs to derive again).
"""

import json
import math
import pathlib

import numpy as np

from uam_experiments.stored import load_runs, StoredRun

DERIVED_FILE = 'derived.json'
NEAR_CRITICAL_SOURCE = ('intersections', 'plus_2d', 'baseline')
CAPACITY_BAND = '2d'


def _stored(out: pathlib.Path, experiment: str, name: str, strategy: str | None = None
            ) -> list[StoredRun]:
    return load_runs(out, experiment, name, strategy)


def critical_outflow(out: pathlib.Path) -> dict:
    """The fitted critical point of the "+" 2D baseline runs (see the module docstring).

    Returns:
        {'critical_outflow_per_s', 'critical_accumulation', 'max_observed_accumulation',
        'inside_data', 'runs'}; the first two are None without a fit.
    """
    from uam_experiments.report.common import fit, pooled_samples
    experiment, name, strategy = NEAR_CRITICAL_SOURCE
    runs = _stored(out, experiment, name, strategy)
    x, y = pooled_samples(runs, 'accumulation', 'outflow_per_s')
    fitted = fit(x, y) if len(x) else None
    n_max = float(np.nanmax(x)) if len(x) else math.nan
    ok = (fitted is not None and math.isfinite(fitted.critical_y) and fitted.critical_y > 0
          and fitted.critical_x < n_max)
    return {'critical_outflow_per_s': float(fitted.critical_y) if fitted is not None else None,
            'critical_accumulation': float(fitted.critical_x) if fitted is not None else None,
            'max_observed_accumulation': n_max if math.isfinite(n_max) else None,
            'inside_data': bool(ok),
            'runs': [f'{experiment}/{name}/{strategy}/seed{r.seed}' for r in runs]}


def measured_critical_accumulation(out: pathlib.Path) -> dict:
    """N_cr = our K_cr of the z = 500 m band x the hexagon area (see the module docstring).

    Returns:
        {'k_cr_per_km2', 'region_area_km2', 'critical_accumulation', 'runs'}; None values
        without a fit.
    """
    from uam_common.airspace import Airspace, AirspaceConfig
    from uam_experiments.report.common import capacity, pooled_samples
    runs = [r for r in load_runs(out, 'intersections') if r.name.endswith('_' + CAPACITY_BAND)]
    k, q = pooled_samples(runs, 'density_per_km2', 'flow_per_s_km')
    cap = capacity(k, q) if len(k) else None
    area_km2 = Airspace(AirspaceConfig()).region_area_m2 / 1e6
    k_cr = float(cap.k_cr_per_km2) if cap is not None and math.isfinite(cap.k_cr_per_km2) \
        and cap.k_cr_per_km2 > 0 else None
    return {'k_cr_per_km2': k_cr, 'region_area_km2': area_km2,
            'critical_accumulation': k_cr * area_km2 if k_cr is not None else None,
            'runs': [f'intersections/{r.name}/{r.strategy}/seed{r.seed}' for r in runs]}


def derive(out: pathlib.Path) -> dict:
    """Both derived values from the stored runs under ``out`` (nothing is written)."""
    return {'near_critical': critical_outflow(out),
            'gap': measured_critical_accumulation(out)}


def load_or_derive(out: pathlib.Path) -> dict:
    """``<out>/derived.json`` if it exists, else ``derive(out)`` written there."""
    path = pathlib.Path(out) / DERIVED_FILE
    if path.is_file():
        return json.loads(path.read_text())
    values = derive(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(values, indent=2) + '\n')
    return values


def stored(out: str | pathlib.Path) -> dict | None:
    """``<out>/derived.json`` or None."""
    path = pathlib.Path(out) / DERIVED_FILE
    return json.loads(path.read_text()) if path.is_file() else None


def near_critical_rate_per_stream(values: dict | None, n_streams: int) -> float | None:
    """Each stream's share of the critical outflow [aircraft/s], or None (use the file's)."""
    near = (values or {}).get('near_critical') or {}
    if not near.get('inside_data') or not near.get('critical_outflow_per_s'):
        return None
    return float(near['critical_outflow_per_s']) / n_streams


def gap_critical_accumulation(values: dict | None) -> float | None:
    """N_cr for the planner comparison [aircraft], or None (use the airspace default)."""
    return ((values or {}).get('gap') or {}).get('critical_accumulation')
