"""ROS parameters of the airspace and of dataclass-shaped settings: declare, read, convert.

ROS parameters are flat (scalars and arrays of scalars), so the airspace configuration is
carried as ``airspace.*`` parameters (layer lists, flattened tube pairs) and rebuilt here; the
launcher fills them from a scenario, a user sets them in a parameter YAML (config/ros_params.yaml).
"""

import dataclasses

from rcl_interfaces.msg import ParameterDescriptor

from uam_common.airspace import AirspaceConfig, LayerConfig

AIRSPACE_DESCRIPTIONS = {
    'airspace.rings': 'rings of hexagons around the centre region per layer (2 -> 19 regions)',
    'airspace.region_radius_m': 'hexagon circumradius R [m]',
    'airspace.layer_z_m': 'reference altitude of each layer [m]',
    'airspace.layer_z_min_m': 'lower band edge of each layer [m]',
    'airspace.layer_z_max_m': 'upper band edge of each layer [m]',
    'airspace.tubes': 'vertical tubes as flattened region id pairs [a0, b0, a1, b1, ...]',
    'airspace.critical_accumulation': ('N_cr per region [aircraft]; negative = derived from '
                                       "the paper's Table 2 by band height"),
    'airspace.max_speed_mps': 'V_max of the speed rule [m/s]',
}


def airspace_parameters(config):
    """Flat parameter dict of an AirspaceConfig."""
    return {
        'airspace.rings': int(config.rings),
        'airspace.region_radius_m': float(config.region_radius_m),
        'airspace.layer_z_m': [float(layer.z_m) for layer in config.layers],
        'airspace.layer_z_min_m': [float(layer.z_min_m) for layer in config.layers],
        'airspace.layer_z_max_m': [float(layer.z_max_m) for layer in config.layers],
        'airspace.tubes': [int(r) for pair in config.tubes for r in pair] or [-1, -1],
        'airspace.critical_accumulation': (-1.0 if config.critical_accumulation is None
                                           else float(config.critical_accumulation)),
        'airspace.max_speed_mps': float(config.max_speed_mps),
    }


def airspace_config_from_parameters(values):
    """AirspaceConfig from the flat ``airspace.*`` parameters (ValueError if inconsistent)."""
    z, lo, hi = (list(values[k]) for k in ('airspace.layer_z_m', 'airspace.layer_z_min_m',
                                             'airspace.layer_z_max_m'))
    if not len(z) == len(lo) == len(hi):
        raise ValueError('airspace.layer_z_m, airspace.layer_z_min_m and airspace.layer_z_max_m '
                         f'must have one value per layer; got {len(z)}, {len(lo)}, {len(hi)}')
    flat = [int(r) for r in values['airspace.tubes'] if int(r) >= 0]
    if len(flat) % 2:
        raise ValueError(f'airspace.tubes must hold region id pairs; got {flat}')
    n_cr = float(values['airspace.critical_accumulation'])
    return AirspaceConfig(
        rings=int(values['airspace.rings']),
        region_radius_m=float(values['airspace.region_radius_m']),
        layers=tuple(LayerConfig(float(a), float(b), float(c)) for a, b, c in zip(z, lo, hi)),
        tubes=tuple((flat[i], flat[i + 1]) for i in range(0, len(flat), 2)),
        critical_accumulation=None if n_cr < 0 else n_cr,
        max_speed_mps=float(values['airspace.max_speed_mps']))


def dataclass_parameters(obj, prefix):
    """Flat parameter dict of a dataclass of scalars, keys ``prefix.field``."""
    return {f'{prefix}.{f.name}': getattr(obj, f.name) for f in dataclasses.fields(obj)}


def dataclass_from_parameters(cls, values, prefix):
    """Rebuild a dataclass of scalars from ``prefix.field`` values (missing fields: defaults)."""
    kwargs = {}
    for f in dataclasses.fields(cls):
        key = f'{prefix}.{f.name}'
        if key in values:
            kwargs[f.name] = values[key]
    return cls(**kwargs)


def declare_parameters(node, defaults, descriptions=None, read_only=True):
    """Declare every parameter of ``defaults`` with a descriptor; return their current values."""
    descriptions = descriptions or {}
    values = {}
    for name, default in defaults.items():
        descriptor = ParameterDescriptor(description=descriptions.get(name, name),
                                         read_only=read_only)
        values[name] = node.declare_parameter(name, default, descriptor).value
    return values
