"""ROS parameters of the airspace and of dataclass-shaped settings: declare, read, convert.

ROS parameters are flat (scalars and arrays of scalars), so the airspace configuration is
carried as ``airspace.*`` parameters (layer lists, flattened tube pairs) and rebuilt here; the
launcher fills them from a scenario, a user sets them in a parameter YAML (config/ros_params.yaml).

Every node declares its parameters through ``declare`` from a table of ``Spec`` (default,
description, range, settable while running, extra check): the range goes into the descriptor,
an integer given for a double is taken as the double, a bad value is a ValueError naming it;
``check_unknown_parameters`` names the keys a node was given but does not declare (with the
parameter file holding them); ``on_change`` validates and applies changes while running.
"""

import dataclasses
import difflib
import fnmatch
import math
import sys
import typing

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.parameter import Parameter
import yaml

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


def _finite_list(value):
    if any(not math.isfinite(float(v)) for v in value):
        return f'every value must be finite, got {list(value)}'
    return None


def airspace_specs(config, settable_capacity=False):
    """{name: Spec} of the ``airspace.*`` parameters, defaults from ``config``.

    ``settable_capacity``: ``airspace.critical_accumulation`` may change while running (the
    node holding the airspace's status applies it).
    """
    values = airspace_parameters(config)
    # The scenario schema's bounds (uam_sim.scenario), where it has them.
    limits = {'airspace.rings': (0, 60, None),
              'airspace.region_radius_m': (1e-3, None, None),
              'airspace.layer_z_m': (None, None, _finite_list),
              'airspace.layer_z_min_m': (None, None, _finite_list),
              'airspace.layer_z_max_m': (None, None, _finite_list),
              'airspace.tubes': (-1, None, None),
              'airspace.critical_accumulation': (-1.0, 1e6, None),
              'airspace.max_speed_mps': (1e-3, None, None)}
    return {name: Spec(values[name], AIRSPACE_DESCRIPTIONS[name], low, high,
                       settable_capacity and name == 'airspace.critical_accumulation', check)
            for name, (low, high, check) in limits.items()}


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


# -- declared parameters: ranges, types, unknown keys, changes while running ----------------------

class Spec(typing.NamedTuple):
    """One parameter of a node.

    ``low``/``high`` give its range (inclusive; a FloatingPointRange or IntegerRange in the
    descriptor, so ``ros2 param describe`` shows it and rclpy refuses a value outside it);
    ``settable`` makes it writable while the node runs (the node applies the change);
    ``check(value)`` returns why a value is refused (None: accepted), at start and at a change.
    """

    default: typing.Any
    description: str
    low: float | int | None = None
    high: float | int | None = None
    settable: bool = False
    check: typing.Callable[[typing.Any], str | None] | None = None


def specs_of(table):
    """{name: Spec} of a table of Specs or (default, description, ...) tuples."""
    return {name: value if isinstance(value, Spec) else Spec(*value)
            for name, value in table.items()}


_TYPE_NAMES = {ParameterType.PARAMETER_BOOL: 'a bool', ParameterType.PARAMETER_INTEGER:
               'an integer', ParameterType.PARAMETER_DOUBLE: 'a double',
               ParameterType.PARAMETER_STRING: 'a string',
               ParameterType.PARAMETER_BYTE_ARRAY: 'a byte array',
               ParameterType.PARAMETER_BOOL_ARRAY: 'a bool array',
               ParameterType.PARAMETER_INTEGER_ARRAY: 'an integer array',
               ParameterType.PARAMETER_DOUBLE_ARRAY: 'a double array',
               ParameterType.PARAMETER_STRING_ARRAY: 'a string array'}


def _type_of(value):
    return Parameter.Type.from_parameter_value(value).value


def coerce(parameter, expected_type):
    """The parameter as ``expected_type`` when only its spelling differs: an integer (or an
    integer array) given for a double (array), as ``-p replan_period_s:=30`` or ``30`` in a YAML
    file give it; otherwise the parameter unchanged.
    """
    if expected_type == ParameterType.PARAMETER_DOUBLE and \
            parameter.type_ == Parameter.Type.INTEGER:
        return Parameter(parameter.name, Parameter.Type.DOUBLE, float(parameter.value))
    if expected_type == ParameterType.PARAMETER_DOUBLE_ARRAY and \
            parameter.type_ == Parameter.Type.INTEGER_ARRAY:
        return Parameter(parameter.name, Parameter.Type.DOUBLE_ARRAY,
                         [float(v) for v in parameter.value])
    return parameter


def _range_text(spec):
    low = '-inf' if spec.low is None else f'{spec.low:g}'
    high = 'inf' if spec.high is None else f'{spec.high:g}'
    return f'[{low}, {high}]'


def _descriptor(name, spec):
    descriptor = ParameterDescriptor(description=spec.description, read_only=not spec.settable)
    kind = _type_of(spec.default)
    if spec.low is not None or spec.high is not None:
        if kind == ParameterType.PARAMETER_DOUBLE:
            descriptor.floating_point_range = [FloatingPointRange(
                from_value=float(-math.inf if spec.low is None else spec.low),
                to_value=float(math.inf if spec.high is None else spec.high), step=0.0)]
        elif kind == ParameterType.PARAMETER_INTEGER:
            descriptor.integer_range = [IntegerRange(
                from_value=int(-2 ** 63 if spec.low is None else spec.low),
                to_value=int(2 ** 63 - 1 if spec.high is None else spec.high), step=1)]
        descriptor.additional_constraints = f'in {_range_text(spec)}'
    return descriptor


def _refusal(name, spec, value):
    """Why ``value`` is refused for ``name``, or None."""
    numbers = value if isinstance(value, (list, tuple)) else [value]
    if not isinstance(value, (str, bool)) and all(isinstance(v, (int, float)) for v in numbers):
        for number in numbers:
            if not math.isfinite(float(number)) and (spec.low is not None
                                                     or spec.high is not None):
                return f'{name}: {number} is not a finite number'
            if (spec.low is not None and number < spec.low) or \
                    (spec.high is not None and number > spec.high):
                return f'{name}: {number} is outside its range {_range_text(spec)}'
    if spec.check is not None:
        reason = spec.check(value)
        if reason:
            return f'{name}: {reason}'
    return None


def declare(node, specs):
    """Declare every parameter of ``specs`` ({name: Spec}) and return their current values.

    An integer given for a double is taken as that double (here for the start's overrides, and
    by a pre-set callback for changes while running); a value of the wrong type or outside its
    range raises ValueError naming the parameter, the expected type and the range - never
    rclpy's exception traceback.
    """
    # The overrides (parameter files, -p, the constructor's) are what rclpy would declare with;
    # rclpy offers no public accessor for them (Node._parameter_overrides).
    overrides = node._parameter_overrides
    values = {}
    for name, spec in specs.items():
        expected = _type_of(spec.default)
        if name in overrides:
            given = coerce(overrides[name], expected)
            overrides[name] = given
            if given.type_.value != expected:
                raise ValueError(f'parameter {name}: expected {_TYPE_NAMES.get(expected)}, got '
                                 f'{_TYPE_NAMES.get(given.type_.value, given.type_.name)} '
                                 f'{given.value!r}')
            reason = _refusal(name, spec, given.value)
            if reason:
                raise ValueError(f'parameter {reason}')
        values[name] = node.declare_parameter(name, spec.default, _descriptor(name, spec)).value
        reason = _refusal(name, spec, values[name])
        if reason:
            raise ValueError(f'parameter {reason}')
    if not getattr(node, '_uam_coercion', False):
        node._uam_coercion = True
        node.add_pre_set_parameters_callback(lambda parameters: [
            coerce(p, node.describe_parameter(p.name).type) if node.has_parameter(p.name) else p
            for p in parameters])
    return values


def params_files(args=None):
    """The ``--params-file`` paths of a command line (``sys.argv`` when None)."""
    args = sys.argv if args is None else list(args)
    return [args[k + 1] for k, arg in enumerate(args[:-1]) if arg == '--params-file']


def _sections(data, node_fqn, prefix=''):
    """The ros__parameters of a parameter file's sections that name ``node_fqn`` exactly, and
    those of wildcard sections (``/**``, ``/uam/*``, ...), each as (exact, {key: value});
    namespaces may be nested (``/uam: {guidance: {ros__parameters: ...}}``) as rcl allows.
    """
    out = []
    if not isinstance(data, dict):
        return out
    for section, entry in data.items():
        if not isinstance(entry, dict):
            continue
        name = f'{prefix}/{str(section).strip("/")}'
        if not isinstance(entry.get('ros__parameters'), dict):
            out += _sections(entry, node_fqn, name)
        elif name == node_fqn:
            out.append((True, entry['ros__parameters']))
        elif '*' in name and fnmatch.fnmatchcase(node_fqn, name.replace('**', '*')):
            out.append((False, entry['ros__parameters']))
    return out


def _flatten(mapping, prefix=''):
    names = []
    for key, value in mapping.items():
        name = f'{prefix}{key}'
        names += _flatten(value, f'{name}.') if isinstance(value, dict) else [name]
    return names


def unknown_parameters(node, args=None):
    """[(key, where)] of the overrides this node got but never declared: a misspelt key.

    ``where`` is the parameter file whose section for this node holds the key, or '-p or the
    node's constructor'. Keys of wildcard sections (``/**``) are meant for many nodes and are
    not reported. rclpy itself only offers to accept such keys (allow_undeclared_parameters,
    automatically_declare_parameters_from_overrides), which hides a misspelling, and keeps the
    overrides without their file; the files come from the command line here.
    """
    declared = set(node._parameters)
    unknown = [name for name in node._parameter_overrides if name not in declared]
    if not unknown:
        return []
    fqn = node.get_fully_qualified_name()
    exact, shared = {}, set()
    for path in params_files(args):
        try:
            with open(path) as stream:
                data = yaml.safe_load(stream)
        except (OSError, yaml.YAMLError):
            continue
        for is_exact, mapping in _sections(data, fqn):
            for name in _flatten(mapping):
                if is_exact:
                    exact.setdefault(name, path)
                else:
                    shared.add(name)
    return [(name, exact.get(name, "-p or the node's constructor")) for name in unknown
            if name in exact or name not in shared]


def check_unknown_parameters(node, args=None):
    """ValueError naming every undeclared key (and its file) ``node`` was given."""
    unknown = unknown_parameters(node, args)
    if unknown:
        known = sorted(n for n in node._parameters if n not in ('use_sim_time',
                                                                 'start_type_description_service'))
        lines = []
        for name, where in unknown:
            close = difflib.get_close_matches(name, known, n=1)
            hint = f' (did you mean {close[0]!r}?)' if close else ''
            lines.append(f'{name!r} in {where}{hint}')
        raise ValueError(f'{node.get_fully_qualified_name()} has no parameter '
                         + '; '.join(lines))


def on_change(node, specs, apply):
    """Let the ``settable`` parameters of ``specs`` change while ``node`` runs.

    Every value of a request is checked (type and range by rclpy, then ``Spec.check``); a
    refused one refuses the whole request with the reason. ``apply({name: value})`` carries the
    change out and raises ValueError (its message the reason) to refuse it.
    """
    def callback(parameters):
        changes = {}
        for parameter in parameters:
            spec = specs.get(parameter.name)
            if spec is None:
                continue            # another helper's parameter (use_sim_time, ...)
            reason = _refusal(parameter.name, spec, parameter.value)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
            changes[parameter.name] = parameter.value
        if changes:
            try:
                apply(changes)
            except ValueError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)
    node.add_on_set_parameters_callback(callback)
