"""``uam smoke``: a talker and a listener process exchanging uam_interfaces/Traffic over DDS."""

import argparse

from uam_tools.executables import executable_path
from uam_tools.processes import ProcessGroup, ProcessSpec


def main(argv=None):
    parser = argparse.ArgumentParser(prog='uam smoke', description=__doc__)
    parser.add_argument('--aircraft', type=int, default=1000)
    parser.add_argument('--count', type=int, default=10)
    parser.add_argument('--timeout', type=float, default=60.0)
    args = parser.parse_args(argv)
    specs = [
        ProcessSpec('talker', [executable_path('uam_tools', 'smoke_talker'),
                               '--aircraft', str(args.aircraft)], required=True),
        ProcessSpec('listener', [executable_path('uam_tools', 'smoke_listener'),
                                 '--count', str(args.count), '--timeout', str(args.timeout)],
                    required=True, until_exit=True),
    ]
    group = ProcessGroup(specs)
    try:
        group.start()
        outcome = group.wait(timeout_s=args.timeout + 10)
    except KeyboardInterrupt:
        outcome = 'interrupted'
    finally:
        group.stop()
    status = group.returncodes()
    ok = outcome == 'done' and status['listener'] == 0
    print(f'smoke: {outcome}; exit codes {status}; {"OK" if ok else "FAILED"}')
    return 0 if ok else 1
