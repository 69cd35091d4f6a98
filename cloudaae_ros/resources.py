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


def load_yaml(path, what='YAML file'):
    """Read a YAML file with one-line errors.

    Args:
        path: file path.
        what: what the file is, for messages ('training config', 'class table', ...).

    Returns:
        the parsed document (``{}`` for an empty file).

    Raises:
        FileNotFoundError: the file does not exist.
        ValueError: the YAML does not parse; the message names file, line and column.

    """
    import yaml
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f'{what} not found: {path}')
    try:
        return yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f' at line {mark.line + 1}, column {mark.column + 1}' if mark else ''
        problem = getattr(exc, 'problem', None) or str(exc).splitlines()[0]
        raise ValueError(f'bad YAML in {path}{where}: {problem}') from None
