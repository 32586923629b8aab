"""Runs one benchmark of ``bench/benchmarks`` and prints (and optionally writes) its figures.

Usage: bench/run --list | bench/run NAME [--quick] [--json OUT]
"""

import argparse
import importlib
import json
import pathlib
import pkgutil
import sys
import time

BENCH_DIR = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(BENCH_DIR))

import benchmarks  # noqa: E402  (path set just above)


def discover():
    """Return {name: module} for every benchmark module."""
    found = {}
    for info in pkgutil.iter_modules(benchmarks.__path__):
        module = importlib.import_module(f'benchmarks.{info.name}')
        if hasattr(module, 'NAME') and hasattr(module, 'run'):
            found[module.NAME] = module
    return dict(sorted(found.items()))


def format_value(value):
    if isinstance(value, float):
        return f'{value:.4g}'
    return str(value)


def print_table(records, out=sys.stdout):
    """Print records as an aligned text table (columns = union of keys, in first-seen order)."""
    if not records:
        print('(no records)', file=out)
        return
    columns = []
    for record in records:
        for key in record:
            if key not in columns:
                columns.append(key)
    rows = [[format_value(r.get(c, '')) for c in columns] for r in records]
    widths = [max(len(c), *(len(row[i]) for row in rows)) for i, c in enumerate(columns)]
    print('  '.join(c.rjust(w) for c, w in zip(columns, widths)), file=out)
    print('  '.join('-' * w for w in widths), file=out)
    for row in rows:
        print('  '.join(v.rjust(w) for v, w in zip(row, widths)), file=out)


def main(argv=None):
    parser = argparse.ArgumentParser(prog='bench/run', description=__doc__.splitlines()[0])
    parser.add_argument('name', nargs='?', help='benchmark to run (see --list)')
    parser.add_argument('--list', action='store_true', help='name the benchmarks and exit')
    parser.add_argument('--quick', action='store_true',
                        help='a small configuration that finishes in under a minute')
    parser.add_argument('--json', metavar='OUT', help='write the records as a JSON list to OUT')
    args = parser.parse_args(argv)
    found = discover()
    if args.list or not args.name:
        for name, module in found.items():
            print(f'{name:24s} {module.DESCRIPTION}')
        return 0 if args.list else 2
    if args.name not in found:
        print(f'bench/run: unknown benchmark {args.name!r}; known: {", ".join(found)}',
              file=sys.stderr)
        return 2
    started = time.perf_counter()
    records = found[args.name].run(quick=args.quick)
    print(f'# {args.name}{" (quick)" if args.quick else ""}: {len(records)} records in '
          f'{time.perf_counter() - started:.1f} s')
    print_table(records)
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(records, indent=2) + '\n')
        print(f'# records written to {args.json}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
