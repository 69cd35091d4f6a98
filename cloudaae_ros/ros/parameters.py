# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""ROS parameters declared from a frozen dataclass, and mapped back to it once.

Each dataclass field is made with :func:`param`, which records a description, an optional
numeric range and whether the value is read-only (cannot change at run time)::

    @dataclass(frozen=True)
    class Params:
        rate_hz: float = param(2.0, 'Publish rate, Hz.', range=(0.01, 100.0))

        def __post_init__(self):
            check_fields(self)

:func:`declare` declares every field on a node with a matching ParameterDescriptor and
returns the dataclass built from the (possibly overridden) values; :func:`apply` validates a
run-time change and returns the new dataclass. Both raise :class:`ParameterError` (a
ValueError) whose message names the parameter and the problem.
"""

import dataclasses
import math

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import (InvalidParameterTypeException, InvalidParameterValueException,
                              ParameterException)
from rclpy.parameter import Parameter

_KEY = 'cloudaae_ros.parameter'


class ParameterError(ValueError):
    """A parameter value that was refused; the message names the parameter and the reason."""


def param(default, description, *, range=None, read_only=False, choices=None):  # noqa: A002
    """Make a dataclass field that is also a ROS parameter.

    Args:
        default: the default value: bool, int, float, str, or a tuple of str (a string
            array; use a tuple so that the frozen dataclass stays hashable).
        description: str, shown by ``ros2 param describe``; give units.
        range: (low, high) inclusive numeric bounds for an int or float field, or None.
        read_only: True if the value cannot change after start-up.
        choices: iterable of allowed str values, or None.

    Returns:
        dataclasses.Field.

    """
    if isinstance(default, list):
        raise TypeError('use a tuple, not a list, as the default of a string-array parameter')
    meta = {'description': str(description), 'range': range, 'read_only': bool(read_only),
            'choices': tuple(choices) if choices is not None else None}
    return dataclasses.field(default=default, metadata={_KEY: meta})


def _meta(f):
    return f.metadata.get(_KEY, {'description': '', 'range': None, 'read_only': False,
                                 'choices': None})


def _kind(f):
    default = f.default
    if isinstance(default, bool):
        return bool
    if isinstance(default, int):
        return int
    if isinstance(default, float):
        return float
    if isinstance(default, str):
        return str
    if isinstance(default, tuple):
        return tuple
    raise TypeError(f'parameter {f.name!r} has an unsupported default {default!r}')


def parameter_fields(cls_or_obj):
    """Return the dataclass fields that are parameters (all fields, in order)."""
    return [f for f in dataclasses.fields(cls_or_obj) if f.init]


def descriptor(f):
    """Return the rcl_interfaces/ParameterDescriptor of a dataclass field.

    Args:
        f: dataclasses.Field made with :func:`param`.

    Returns:
        ParameterDescriptor with name, description, read_only and (int or float fields with
        a range) integer_range or floating_point_range.

    """
    meta = _meta(f)
    text = meta['description']
    if meta['choices']:
        text += f' One of: {", ".join(meta["choices"])}.'
    desc = ParameterDescriptor(name=f.name, description=text, read_only=meta['read_only'])
    kind, bounds = _kind(f), meta['range']
    if bounds is not None and kind is int:
        desc.integer_range = [IntegerRange(from_value=int(bounds[0]), to_value=int(bounds[1]),
                                           step=1)]
    elif bounds is not None and kind is float:
        desc.floating_point_range = [FloatingPointRange(from_value=float(bounds[0]),
                                                        to_value=float(bounds[1]), step=0.0)]
    return desc


def coerce(f, value):
    """Convert and check one parameter value for field ``f``.

    Args:
        f: dataclasses.Field made with :func:`param`.
        value: the value (a ROS parameter value; None for an unset string array).

    Returns:
        the value in the field's Python type (tuple for string arrays).

    Raises:
        ParameterError: wrong type, out of range or not an allowed choice.

    """
    kind, meta = _kind(f), _meta(f)
    if kind is tuple:
        if value is None:
            return tuple(f.default)
        if isinstance(value, str) or not all(isinstance(v, str) for v in value):
            raise ParameterError(f'parameter {f.name!r} must be a list of strings, '
                                 f'got {value!r}')
        return tuple(value)
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if not isinstance(value, kind) or kind is int and isinstance(value, bool):
        raise ParameterError(f'parameter {f.name!r} must be of type {kind.__name__}, '
                             f'got {value!r}')
    if kind is float and not math.isfinite(value):
        raise ParameterError(f'parameter {f.name!r} must be finite, got {value}')
    bounds = meta['range']
    if bounds is not None and not bounds[0] <= value <= bounds[1]:
        raise ParameterError(f'parameter {f.name!r} = {value} is out of range '
                             f'[{bounds[0]}, {bounds[1]}]')
    if meta['choices'] is not None and value not in meta['choices']:
        raise ParameterError(f'parameter {f.name!r} = {value!r} is not one of '
                             f'{", ".join(meta["choices"])}')
    return value


def check_fields(obj):
    """Check every parameter field of a dataclass instance (call from ``__post_init__``).

    Raises:
        ParameterError: a field has a wrong type, is out of range or not an allowed choice.

    """
    for f in parameter_fields(obj):
        value = coerce(f, getattr(obj, f.name))
        if value is not getattr(obj, f.name):
            object.__setattr__(obj, f.name, value)


def from_values(cls, values):
    """Build the dataclass from a dict of parameter values.

    Args:
        cls: the frozen dataclass type.
        values: dict name -> value; missing names keep their defaults.

    Returns:
        an instance of ``cls``.

    Raises:
        ParameterError: an unknown name, or a value refused by :func:`coerce` or by the
            dataclass's own validation.

    """
    fields = {f.name: f for f in parameter_fields(cls)}
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise ParameterError(f'unknown parameter(s): {", ".join(unknown)}')
    kwargs = {name: coerce(fields[name], value) for name, value in values.items()}
    try:
        return cls(**kwargs)
    except ParameterError:
        raise
    except (TypeError, ValueError) as exc:
        raise ParameterError(str(exc)) from exc


def declare(node, cls):
    """Declare every field of ``cls`` as a parameter of ``node`` and build the dataclass.

    Overrides (``-p name:=value`` or ``--params-file``) are validated against the type and
    range by rclpy and then by :func:`from_values`.

    Args:
        node: rclpy.node.Node.
        cls: frozen dataclass type whose fields are made with :func:`param`.

    Returns:
        an instance of ``cls`` holding the parameter values.

    Raises:
        ParameterError: a value is refused (the message names the parameter).

    """
    return from_values(cls, declare_values(node, cls))


def declare_values(node, cls, refused=None):
    """Declare every field of ``cls`` as a parameter of ``node``; return the values unchecked.

    Args:
        node: rclpy.node.Node.
        cls: frozen dataclass type whose fields are made with :func:`param`.
        refused: None to raise at the first override rclpy refuses (wrong type, out of
            range); or a dict that receives name -> ParameterError for each such override,
            whose parameter is then declared with its default (a managed node reports it
            when it is configured, and a later ``set`` of the parameter can fix it).

    Returns:
        dict name -> value as declared (build the dataclass with :func:`from_values`).

    Raises:
        ParameterError: a value is refused and ``refused`` is None.

    """
    values = {}
    for f in parameter_fields(cls):
        default = f.default
        if isinstance(default, tuple):
            # an empty list cannot carry its type: declare a typed string array instead
            default = list(default) if default else Parameter.Type.STRING_ARRAY
        try:
            values[f.name] = node.declare_parameter(f.name, default, descriptor(f)).value
            continue
        except InvalidParameterTypeException as exc:
            error = ParameterError(f'parameter {f.name!r} has the wrong type: {exc}')
        except InvalidParameterValueException as exc:
            error = ParameterError(f'parameter {f.name!r} refused: {exc}')
        except ParameterException as exc:
            error = ParameterError(f'parameter {f.name!r}: {exc}')
        if refused is None:
            raise error from None
        refused[f.name] = error
        values[f.name] = node.declare_parameter(f.name, default, descriptor(f),
                                                ignore_override=True).value
    return values


def apply(config, parameters):
    """Validate a run-time parameter change and return the updated dataclass.

    Args:
        config: the current dataclass instance.
        parameters: list of rclpy.parameter.Parameter being set.

    Returns:
        a new instance of ``type(config)``.

    Raises:
        ParameterError: a read-only or unknown parameter, or a refused value.

    """
    fields = {f.name: f for f in parameter_fields(config)}
    values = {f.name: getattr(config, f.name) for f in fields.values()}
    for p in parameters:
        f = fields.get(p.name)
        if f is None:
            raise ParameterError(f'unknown parameter {p.name!r}')
        if _meta(f)['read_only']:
            raise ParameterError(f'parameter {p.name!r} is read-only (set it at start-up)')
        values[p.name] = p.value
    return from_values(type(config), values)


def to_dict(config):
    """Return the parameter values of a dataclass instance (tuples as lists), for YAML."""
    return {f.name: list(getattr(config, f.name)) if isinstance(getattr(config, f.name), tuple)
            else getattr(config, f.name) for f in parameter_fields(config)}
