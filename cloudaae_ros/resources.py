# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Locate the package's shared files: config, bundled data and the default model."""

from pathlib import Path

PACKAGE = 'cloudaae_ros'


def share_directory():
    """Return the package share directory (installed) or the source tree root.

    Returns:
        Path to a directory holding ``config/``, ``data/`` and ``models/``.

    """
    try:
        from ament_index_python.packages import get_package_share_directory
        share = Path(get_package_share_directory(PACKAGE))
        if (share / 'config').is_dir():
            return share
    except Exception:  # noqa: BLE001 - not installed through ament: use the source tree
        pass
    return Path(__file__).resolve().parents[1]


def config_path(name):
    """Return the path of ``config/<name>`` in the share directory."""
    return share_directory() / 'config' / name


def data_path(*parts):
    """Return a path under the bundled ``data/`` directory."""
    return share_directory().joinpath('data', *parts)


def default_checkpoint():
    """Return the path of the bundled default model checkpoint directory."""
    return share_directory() / 'models' / 'ycbv_default'


def use_large_image_transport(env):
    """Point Fast DDS at the bundled large-image profile unless the user set one.

    Args:
        env: mutable mapping of environment variables (``os.environ`` or a copy).

    Returns:
        the same mapping.

    """
    env.setdefault('FASTRTPS_DEFAULT_PROFILES_FILE', str(config_path('fastdds_large_images.xml')))
    return env
