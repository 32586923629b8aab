"""The Fast DDS profile ``uam run`` gives its processes: a shared-memory segment sized for the
run, taken by Fast DDS itself (checked in the process's own memory map).
"""

import subprocess
import sys
import xml.etree.ElementTree as ET

from uam_tools import dds_profile

# The largest fastrtps_ shared-memory mapping of a process with one participant: its own segment.
PROBE = """
import rclpy
rclpy.init()
node = rclpy.create_node('segment_probe')
sizes = [0]
for line in open('/proc/self/maps'):
    name = line.rstrip().rsplit('/', 1)[-1]
    if name.startswith('fastrtps_') and not name.endswith('_el'):
        low, high = line.split()[0].split('-')
        sizes.append(int(high, 16) - int(low, 16))
print(max(sizes))
node.destroy_node()
rclpy.shutdown()
"""


def _segment_of(env):
    done = subprocess.run([sys.executable, '-c', PROBE], env=env, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    return int(done.stdout.split()[-1])


def test_segment_grows_with_the_flights_and_a_users_own_profile_is_kept(tmp_path):
    env = dds_profile.environment(tmp_path / 'small', 1_000, {})
    assert set(env) == set(dds_profile.PROFILE_VARIABLES)
    path = env['FASTRTPS_DEFAULT_PROFILES_FILE']
    assert env['FASTDDS_DEFAULT_PROFILES_FILE'] == path
    ns = {'f': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}
    root = ET.parse(path).getroot()
    assert int(root.find('.//f:segment_size', ns).text) == dds_profile.MIN_SEGMENT_BYTES
    assert root.find('.//f:participant', ns).get('is_default_profile') == 'true'
    assert dds_profile.segment_bytes(100_000) == 100_000 * dds_profile.SEGMENT_BYTES_PER_FLIGHT
    assert dds_profile.segment_bytes(10 ** 9) == dds_profile.MAX_SEGMENT_BYTES
    for name in dds_profile.PROFILE_VARIABLES:
        assert dds_profile.environment(tmp_path / 'user', 1_000, {name: '/my/profile.xml'}) == {}
    assert not (tmp_path / 'user').exists()


def test_fast_dds_takes_the_profile_its_segment_is_the_size_written(tmp_path, ros_env):
    # Without the profile Fast DDS maps its default 512 KiB segment (plus its header); with it,
    # the size the profile gives. An XML that Fast DDS refused would leave the default.
    plain = {k: v for k, v in ros_env.items() if k not in dds_profile.PROFILE_VARIABLES}
    default = _segment_of(plain)
    assert default < 1 << 20
    flights = 20_000
    env = dict(plain, **dds_profile.environment(tmp_path, flights, {}))
    assert _segment_of(env) >= dds_profile.segment_bytes(flights) > 16 * default
