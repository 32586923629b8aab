"""The Fast DDS participant profile of the processes ``uam run`` starts.

``config/dds/shm_participant.xml`` says why: the default shared-memory segment (512 KiB) is
smaller than one city-scale traffic message, and what does not fit is repaired only at the next
heartbeat. Each run gets a copy with the segment sized for its number of flights.
"""

import os
import pathlib
import sys
import xml.etree.ElementTree as ET

from uam_tools.security import find_config

TEMPLATE = 'shm_participant.xml'
PROFILE_VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')
MIN_SEGMENT_BYTES = 16 * 2 ** 20
# A paths snapshot of everyone is about 0.7 kB per aircraft, a traffic row 56 bytes: room for
# two snapshots and a few steps' traffic in flight.
SEGMENT_BYTES_PER_FLIGHT = 2048
MAX_SEGMENT_BYTES = 2 ** 30
_NS = 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'


def segment_bytes(n_flights: int) -> int:
    """Shared-memory segment per participant for a run of n_flights [bytes]."""
    return int(min(MAX_SEGMENT_BYTES, max(MIN_SEGMENT_BYTES,
                                          SEGMENT_BYTES_PER_FLIGHT * int(n_flights))))


def write_profile(path: pathlib.Path, n_flights: int) -> pathlib.Path:
    """The template with the segment sized for n_flights, written to ``path``."""
    ET.register_namespace('', _NS)
    tree = ET.parse(find_config(TEMPLATE))
    (segment,) = tree.getroot().iterfind(f'.//{{{_NS}}}segment_size')
    segment.text = str(segment_bytes(n_flights))
    path.parent.mkdir(parents=True, exist_ok=True)
    tree.write(path, encoding='UTF-8', xml_declaration=True)
    return path


def environment(run_dir: pathlib.Path, n_flights: int,
                environ: 'os._Environ[str] | dict[str, str]') -> dict[str, str]:
    """The variables that give every process of the run the profile (written to
    ``run_dir/dds/participant.xml``); none when the user set a profile file of their own.
    """
    if any(environ.get(name) for name in PROFILE_VARIABLES):
        return {}
    try:
        path = write_profile(run_dir / 'dds' / 'participant.xml', n_flights)
    except FileNotFoundError as missing:
        # Only large messages suffer without it: warn, and run on Fast DDS's defaults.
        print(f'uam run: warning: {missing}; Fast DDS keeps its 512 KiB shared-memory segment',
              file=sys.stderr)
        return {}
    return {name: str(path.resolve()) for name in PROFILE_VARIABLES}
