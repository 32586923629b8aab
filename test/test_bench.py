"""The benchmark convention: --list names them, NAME --quick prints a table and writes records."""

import json
import pathlib
import subprocess

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_bench_list_names_benchmarks():
    out = subprocess.run([str(ROOT / 'bench' / 'run'), '--list'], capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr
    assert 'interfaces-serialize' in out.stdout


def test_bench_quick_writes_records(tmp_path):
    target = tmp_path / 'records.json'
    out = subprocess.run([str(ROOT / 'bench' / 'run'), 'interfaces-serialize', '--quick',
                          '--json', str(target)], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert 'serialize_ms' in out.stdout
    records = json.loads(target.read_text())
    assert [r['n_aircraft'] for r in records] == [250, 1000]
    assert all(r['serialize_ms'] > 0 and r['bytes'] > 1000 for r in records)


def test_bench_unknown_name_fails():
    out = subprocess.run([str(ROOT / 'bench' / 'run'), 'no-such-bench'], capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 2
    assert 'unknown benchmark' in out.stderr
