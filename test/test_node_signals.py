"""Every node exits 0 on SIGINT and on SIGTERM: idle, and in the middle of a lock-step run.

(The launcher stops its processes with SIGINT, then SIGTERM; a supervisor may send either.)
"""

import pathlib
import signal
import time

import pytest
from run_nodes import Nodes

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCENARIO = ROOT / 'config' / 'scenarios' / 'default.yaml'

pytestmark = pytest.mark.system

# node -> a line of its log that says it is up (subscribed, spinning)
UP = {'sim': 'mode lockstep', 'guidance': 'guidance: planner', 'host0': 'host 0/2',
      'recorder': 'recorder: recording'}


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
@pytest.mark.parametrize('name', sorted(UP))
def test_an_idle_node_exits_0_on_the_signal(ros_env, tmp_path, name, sig):
    nodes = Nodes(ros_env, tmp_path, SCENARIO, hosts=2, record=True)
    try:
        proc = nodes.start(name)
        assert nodes.wait_for_log(name, UP[name], 60), nodes.log(name)[-2000:]
        time.sleep(0.5)
        proc.send_signal(sig)
        status = proc.wait(timeout=15)
    finally:
        nodes.stop()
    assert status == 0, nodes.log(name)[-3000:]
    assert 'Traceback' not in nodes.log(name)


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_every_node_exits_0_on_the_signal_in_the_middle_of_a_run(ros_env, tmp_path, sig):
    import re
    nodes = Nodes(ros_env, tmp_path, SCENARIO, hosts=2, record=True,
                  sim={'progress_period_s': 0.05})
    try:
        nodes.start_all()
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            found = re.findall(r'step (\d+)/', nodes.log('sim'))
            if found and int(found[-1]) >= 60:
                break
            time.sleep(0.02)
        assert found and int(found[-1]) >= 60, nodes.log('sim')[-3000:]
        started = time.monotonic()
        codes = nodes.stop(sig=sig, grace_s=10.0)
        stop_s = time.monotonic() - started
    finally:
        nodes.stop()
    for name in codes:
        assert 'Traceback' not in nodes.log(name), nodes.log(name)[-3000:]
    assert codes == dict.fromkeys(codes, 0), codes
    assert stop_s < 10.0
