"""A shutdown that hangs says where: report_if_stuck prints the stacks and lets the exit go on."""

import subprocess
import sys
import textwrap


def test_a_stuck_shutdown_prints_where_it_is_stuck_and_still_exits():
    program = textwrap.dedent("""
        import time
        from uam_common.shutdown import report_if_stuck

        def destroy_participant_slowly():
            time.sleep(1.5)

        report_if_stuck(0.3)
        destroy_participant_slowly()
        print('exited')
    """)
    done = subprocess.run([sys.executable, '-c', program], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == 'exited'
    assert 'Timeout' in done.stderr and 'destroy_participant_slowly' in done.stderr, done.stderr


def test_a_quick_shutdown_prints_nothing():
    program = ('from uam_common.shutdown import report_if_stuck\n'
               'report_if_stuck(5.0)\n')
    done = subprocess.run([sys.executable, '-c', program], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0 and done.stderr == '', done.stderr
