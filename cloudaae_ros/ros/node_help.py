# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""``--help`` of the node executables: what the node does, its parameters, how to set them.

``ros2 run cloudaae_ros <node> --help`` (the setup.py console_scripts) and ``python -m
cloudaae_ros <node> --help`` (cli.py) both reach the node's ``main()``, whose
:func:`cloudaae_ros.ros.runtime.run_node` prints :func:`usage` and returns 0 before
``rclpy.init`` when :func:`help_requested`: nothing of ROS starts. The parameter list is
made from the same dataclass fields the node declares (description, default, range,
choices, read-only), so it cannot drift from ``ros2 param describe``.
"""

import textwrap

from cloudaae_ros.ros.parameters import descriptor, parameter_fields

#: the arguments that ask for the usage text (before ``--ros-args``)
HELP_FLAGS = ('-h', '--help')
#: width of the usage text, columns
WIDTH = 79


def help_requested(argv):
    """Return True when ``-h`` or ``--help`` is among the program's own arguments.

    Args:
        argv: list of str, the command line with the program first (``sys.argv``); what
            follows ``--ros-args`` (up to ``--``) belongs to ROS and is not looked at.

    Returns:
        bool.

    Raises:
        TypeError: ``argv`` is not a list or tuple of str.

    """
    if not isinstance(argv, (list, tuple)) or not all(isinstance(a, str) for a in argv):
        raise TypeError(f'argv must be a list of str, got {argv!r}')
    ros = False
    for arg in argv[1:]:
        if arg == '--ros-args':
            ros = True
        elif arg == '--' and ros:
            ros = False
        elif not ros and arg in HELP_FLAGS:
            return True
    return False


def _value_text(value):
    """Return a parameter value as it is written after ``-p name:=`` (YAML)."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, str):
        return f"'{value}'" if not value or value.strip() != value else value
    if isinstance(value, tuple):
        return '[' + ', '.join(_value_text(v) for v in value) + ']'
    return repr(value)


def _type_text(value):
    if isinstance(value, tuple):
        return 'string array'
    return type(value).__name__


def parameter_lines(cls):
    """Return the parameter list of a parameter dataclass, two or more lines per parameter.

    Args:
        cls: frozen dataclass type whose fields are made with
            :func:`cloudaae_ros.ros.parameters.param`.

    Returns:
        list of str: ``'  name (type, default D[, range a..b][, read-only])'`` followed by
        the description wrapped to :data:`WIDTH` columns.

    """
    lines = []
    for f in parameter_fields(cls):
        desc = descriptor(f)
        facts = [_type_text(f.default), f'default {_value_text(f.default)}']
        bounds = list(desc.integer_range) + list(desc.floating_point_range)
        if bounds:
            facts.append(f'range {bounds[0].from_value}..{bounds[0].to_value}')
        if desc.read_only:
            facts.append('read-only')
        lines.append(f'  {f.name} ({", ".join(facts)})')
        lines += textwrap.wrap(desc.description, WIDTH, initial_indent=' ' * 6,
                               subsequent_indent=' ' * 6, break_on_hyphens=False)
    return lines


def summary(doc):
    """Return the first paragraph of a module docstring, on one line."""
    paragraph = (doc or '').strip().split('\n\n')[0]
    return ' '.join(paragraph.split())


def usage(executable, doc, cls, params_file=None, module=None):
    """Return the usage text of a node executable.

    Args:
        executable: str, the console script name (``pose_estimator``).
        doc: str, the node module's docstring (its first paragraph says what it does).
        cls: the node's parameter dataclass (see :func:`parameter_lines`).
        params_file: path of the node's example parameter file, or None.
        module: str, the node's module (its docstring has the topics), or None.

    Returns:
        str, ending with a newline.

    Raises:
        ValueError: an empty ``executable``.

    """
    if not executable:
        raise ValueError('executable must name the console script')
    text = [f'usage: ros2 run cloudaae_ros {executable} [--ros-args ROS_ARGUMENTS]',
            f'       python -m cloudaae_ros {executable} [--ros-args ROS_ARGUMENTS]', '']
    text += textwrap.wrap(summary(doc), WIDTH)
    if module:
        text.append(f'Topics and behaviour: python -m pydoc {module}')
    text += ['', 'ROS arguments (after --ros-args):',
             '  -p NAME:=VALUE      set one parameter (one -p for each)',
             '  --params-file FILE  parameters from a YAML file (/**: ros__parameters: ...)']
    if params_file:
        text += ['                      (every default is in', f'                      '
                 f'{params_file})']
    text += ['  -r FROM:=TO         remap a topic, e.g. -r depth:=/camera/depth/image_rect',
             '  --log-level LEVEL   debug, info, warn, error']
    if not all(descriptor(f).read_only for f in parameter_fields(cls)):
        text += ['A parameter that is not read-only can change while the node runs:',
                 f'  ros2 param set /{executable} NAME VALUE']
    text += ['', 'parameters:']
    text += parameter_lines(cls)
    return '\n'.join(text) + '\n'
