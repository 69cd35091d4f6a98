# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Start and stop a node process: ``rclpy.init`` with one-line errors and the main loop.

Every node's ``main()`` is :func:`run_node`: ``-h`` / ``--help`` prints the node's usage
and exits 0 before anything of ROS starts (:mod:`cloudaae_ros.ros.node_help`),
``cannot start: ...`` in one line and exit status 1 for malformed ``--ros-args`` or a
refused start-up, Ctrl-C and external shutdown end it quietly, and the node is destroyed
and the context shut down in every case (the Jazzy form of ros2/demos' ``with
rclpy.init(args=args):``).
"""

import re
import sys

import rclpy
from rclpy.executors import ExternalShutdownException

from cloudaae_ros.ros.node_help import help_requested


def rcl_error_text(exc):
    """Return the readable part of an rcl error message (without the C source locations).

    Args:
        exc: an exception raised by rclpy (e.g. RCLError from ``rclpy.init``).

    Returns:
        str, e.g. "Couldn't parse parameter override rule: '-p a:=[1:x]'. Error: ...".

    """
    text = str(exc)
    for prefix in ('failed to initialize rcl: ',):
        if text.startswith(prefix):
            text = text[len(prefix):]
    return re.sub(r',? at \S+:\d+', '', text).strip()


def init_ros(node_name, args=None):
    """``rclpy.init`` that reports malformed ``--ros-args`` in one line instead of a trace.

    Args:
        node_name: logger name for the message.
        args: command-line arguments for rclpy (None: sys.argv).

    Returns:
        True when rclpy is initialised, False after logging ``cannot start: ...``.

    """
    try:
        rclpy.init(args=args)
    except RuntimeError as exc:  # rclpy's RCLError: malformed --ros-args
        rclpy.logging.get_logger(node_name).error(
            f'cannot start: bad ROS arguments: {rcl_error_text(exc)}')
        return False
    return True


def run_node(name, make_node, spin=rclpy.spin, startup_errors=(), args=None, finish=None,
             usage=None):
    """Initialise rclpy, build a node, spin it until shut down, then clean up.

    Args:
        name: logger name for start-up errors (the node's name).
        make_node: callable () -> rclpy Node.
        spin: callable node -> None that runs the node (default ``rclpy.spin``).
        startup_errors: tuple of exception types that mean the node cannot start; they are
            logged as one ``cannot start: <message>`` line and give exit status 1.
        args: command-line arguments for rclpy (None: sys.argv).
        finish: callable node -> int exit status, run before the node is destroyed (e.g. to
            wait for a worker), or None (status 0).
        usage: str printed instead of running when the arguments ask for ``--help`` (see
            :func:`cloudaae_ros.ros.node_help.usage`), or None.

    A shutdown (Ctrl-C, SIGTERM, ``rclpy.shutdown``) ends the spin quietly, also when it
    lands while the executor builds its wait set (rclpy then raises an ``RCLError``, "the
    given context is not valid", instead of ``ExternalShutdownException``).

    Returns:
        int exit status: 0 (also after the usage), 1 when it could not start, or what
        ``finish`` returned.

    """
    if usage is not None and help_requested(list(sys.argv if args is None else args)):
        print(usage, end='')
        return 0
    if not init_ros(name, args):
        return 1
    node = None
    code = 0
    try:
        node = make_node()
        spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except startup_errors as exc:
        rclpy.logging.get_logger(name).error(f'cannot start: {exc}')
        code = 1
    except RuntimeError:  # rclpy's RCLError when Ctrl-C shut the context down mid-wait
        if node is None or rclpy.ok():
            raise
    finally:
        if node is not None:
            if finish is not None:
                code = finish(node) or code
            node.destroy_node()
        rclpy.try_shutdown()
    return code
