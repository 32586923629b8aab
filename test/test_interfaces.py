"""Every uam_interfaces message and service type imports and round-trips through rclpy."""

import importlib
import pathlib

from ament_index_python.packages import get_package_share_directory
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosidl_parser import definition

SHARE = pathlib.Path(get_package_share_directory('uam_interfaces'))
MESSAGES = sorted(p.stem for p in (SHARE / 'msg').glob('*.msg'))
SERVICES = sorted(p.stem for p in (SHARE / 'srv').glob('*.srv'))


def _value(slot_type, seed):
    """A non-default value for one field type (deterministic in seed)."""
    if isinstance(slot_type, definition.BasicType):
        t = slot_type.typename
        if t == 'boolean':
            return seed % 2 == 0
        if t in ('float', 'double'):
            return 0.5 + seed
        if t in ('octet', 'uint8', 'char'):
            return (seed % 250) + 1 if t != 'octet' else bytes([(seed % 250) + 1])
        return (seed % 100) + 1
    if isinstance(slot_type, (definition.UnboundedString, definition.BoundedString)):
        return f'value-{seed}'
    if isinstance(slot_type, definition.NamespacedType):
        module = importlib.import_module('.'.join(slot_type.namespaces))
        return _filled(getattr(module, slot_type.name), seed)
    if isinstance(slot_type, definition.Array):
        return [_value(slot_type.value_type, seed + i) for i in range(slot_type.size)]
    if isinstance(slot_type, definition.AbstractSequence):
        return [_value(slot_type.value_type, seed + i) for i in range(3)]
    raise TypeError(f'unhandled field type {slot_type!r}')


def _filled(cls, seed=1):
    msg = cls()
    for i, (name, slot_type) in enumerate(zip(cls.get_fields_and_field_types(), cls.SLOT_TYPES)):
        if name == 'structure_needs_at_least_one_member':
            continue
        setattr(msg, name, _value(slot_type, seed + 7 * i))
    return msg


def test_every_interface_file_is_listed():
    assert 'Traffic' in MESSAGES and 'SetRegionClosed' in SERVICES
    assert len(MESSAGES) >= 12 and len(SERVICES) >= 4


@pytest.mark.parametrize('name', MESSAGES)
def test_message_round_trip(name):
    cls = getattr(importlib.import_module('uam_interfaces.msg'), name)
    msg = _filled(cls)
    assert msg != cls(), 'filled message must differ from the default one'
    back = deserialize_message(serialize_message(msg), cls)
    assert back == msg


@pytest.mark.parametrize('name', SERVICES)
@pytest.mark.parametrize('part', ['Request', 'Response'])
def test_service_round_trip(name, part):
    srv = getattr(importlib.import_module('uam_interfaces.srv'), name)
    cls = getattr(srv, part)
    msg = _filled(cls)
    back = deserialize_message(serialize_message(msg), cls)
    assert back == msg


def test_traffic_arrays_keep_values_and_order():
    from uam_interfaces.msg import Traffic
    msg = Traffic()
    msg.aircraft_ids = [5, 2, 9]
    msg.positions = [0.1, 0.2, 500.0, -1e6, 3.25, 450.0, 7.0, 8.0, 9.0]
    back = deserialize_message(serialize_message(msg), Traffic)
    assert list(back.aircraft_ids) == [5, 2, 9]
    assert list(back.positions) == [0.1, 0.2, 500.0, -1e6, 3.25, 450.0, 7.0, 8.0, 9.0]
    assert Traffic.REGION_OUTSIDE == -1
