# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Build script of the cloudaae_ros ament_python package."""

from glob import glob
import os

from setuptools import find_packages, setup

PACKAGE = 'cloudaae_ros'


def _tree(src, dst, skip=()):
    """List (install dir, files) pairs for every folder under ``src`` but ``skip``."""
    pairs = []
    for root, dirs, files in os.walk(src):
        dirs[:] = [d for d in dirs if d not in skip]
        if files:
            rel = os.path.relpath(root, src)
            target = os.path.normpath(os.path.join(dst, rel))
            pairs.append((target, [os.path.join(root, f) for f in files]))
    return pairs


share = os.path.join('share', PACKAGE)
setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'benchmarks', 'benchmarks.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        (share, ['package.xml']),
        (os.path.join(share, 'config'),
         glob('config/*.yaml') + glob('config/*.xml')),
        (os.path.join(share, 'launch'), glob('launch/*.launch.py')),
    ] + _tree('data', os.path.join(share, 'data'))
    # the training campaign's resumable state is the source tree's, not an installed model
    + _tree('models', os.path.join(share, 'models'), skip=('ycbv_campaign',)),
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='cloudaae_ros maintainers',
    maintainer_email='maintainers@cloudaae-ros.invalid',
    description='CloudAAE 6D object pose estimation for ROS 2 Jazzy.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'pose_estimator = cloudaae_ros.ros.pose_estimator_node:main',
            'trainer = cloudaae_ros.ros.trainer_node:main',
            'scene_player = cloudaae_ros.ros.scene_player_node:main',
            'cloudaae = cloudaae_ros.cli:main',
        ],
    },
)
