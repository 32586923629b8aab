"""Reading back the runs ``uam reproduce`` stored: one finished run per directory
``<out>/runs/<experiment>/<scenario>/<strategy>/seed<k>/`` (metrics.json, timeseries.npz,
scenario.yaml), and the planner-comparison records under ``<out>/runs/gap/``.
"""

from dataclasses import dataclass
import json
import pathlib
from typing import TYPE_CHECKING

import numpy as np
import yaml

if TYPE_CHECKING:     # for the annotations only, not imported at run time
    from uam_sim.scenario import Scenario


@dataclass
class StoredRun:
    """A finished run read back from its directory."""

    experiment: str
    name: str
    strategy: str
    seed: int
    run_dir: pathlib.Path
    metrics: dict
    _series: dict | None = None

    @property
    def series(self) -> dict:
        """The arrays of timeseries.npz (loaded on first use)."""
        if self._series is None:
            with np.load(self.run_dir / 'timeseries.npz') as data:
                self._series = {k: data[k] for k in data.files}
        return self._series

    def scenario(self) -> 'Scenario':
        from uam_sim.scenario import scenario_from_dict
        data = yaml.safe_load((self.run_dir / 'scenario.yaml').read_text())
        return scenario_from_dict(data, source=str(self.run_dir / 'scenario.yaml'))


def load_runs(out: pathlib.Path, experiment: str, name: str | None = None,
              strategy: str | None = None) -> list[StoredRun]:
    """Finished runs of an experiment under ``out`` (sorted by scenario, strategy, seed)."""
    root = pathlib.Path(out) / 'runs' / experiment
    runs = []
    for metrics_path in sorted(root.glob('*/*/seed*/metrics.json')):
        run_dir = metrics_path.parent
        scen, strat = run_dir.parent.parent.name, run_dir.parent.name
        if (name is not None and scen != name) or (strategy is not None and strat != strategy):
            continue
        if not (run_dir / 'timeseries.npz').is_file():
            continue
        runs.append(StoredRun(experiment, scen, strat, int(run_dir.name[4:]), run_dir,
                              json.loads(metrics_path.read_text())))
    runs.sort(key=lambda r: (r.name, r.strategy, r.seed))
    return runs


def load_gap(out: pathlib.Path) -> list[dict]:
    """Stored planner-comparison records, by problem size."""
    records = []
    for path in sorted((pathlib.Path(out) / 'runs' / 'gap').glob('n*.json'),
                       key=lambda p: int(p.stem[1:])):
        records.append(json.loads(path.read_text()))
    return records
