"""The ``uam`` command: one entry point for running, testing aids, reports and replay.

Subcommands are implemented in their own modules and imported only when used, so
``uam --help`` is instant.
"""

import argparse
import importlib
import sys

# name -> (module, one-line help). Each module has main(argv) -> exit status.
COMMANDS = {
    'run': ('uam_tools.launcher', 'run a scenario through the distributed ROS 2 system, '
                                'recorded to MCAP, with its report'),
    'batch': ('uam_sim.batch', 'run scenarios in-process (no ROS), several seeds in parallel'),
    'report': ('uam_tools.report', 'metrics and figures from an MCAP recording alone'),
    'replay': ('uam_tools.replay', 'republish an MCAP recording with /clock'),
    'reproduce': ('uam_experiments.reproduce', "run the paper's experiments and write the report "
                                       "(figures and tables beside the paper's)"),
    'smoke': ('uam_tools.smoke_run', 'two processes exchanging uam_interfaces messages over DDS'),
}


def main(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ('-h', '--help') or argv[0] not in COMMANDS:
        parser = argparse.ArgumentParser(
            prog='uam', description='uam-atm: UAM traffic simulation and management on ROS 2.',
            formatter_class=argparse.RawDescriptionHelpFormatter,
            epilog='commands:\n' + '\n'.join(f'  {n:8s} {h}' for n, (_, h) in COMMANDS.items())
            + '\n\n"uam COMMAND --help" for the options of one command; '
            '"./uam test" runs the tests.')
        parser.add_argument('command', choices=sorted(COMMANDS), nargs='?')
        if argv and argv[0] not in ('-h', '--help'):
            parser.print_usage(sys.stderr)
            print(f'uam: unknown command {argv[0]!r}; known: {", ".join(COMMANDS)}',
                  file=sys.stderr)
            return 2
        parser.print_help()
        return 0
    module = importlib.import_module(COMMANDS[argv[0]][0])
    return module.main(argv[1:]) or 0


if __name__ == '__main__':
    sys.exit(main())
