# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Shared fixtures: the real YCB-V model point sets, the real pose file, a seeded rng."""

import os
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
YCBV = REPO / 'data' / 'ycbv'

# The suite's nodes find each other on this machine only: a DDS test never discovers (or
# answers) another machine's test that happens to pick the same ROS_DOMAIN_ID. Every node
# process a test starts inherits it. An explicit setting overrides.
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
# Every process a test starts writes its threads' stacks on a fatal signal, also on the
# SIGABRT that node_driver.stop_process sends a node that does not end after SIGINT.
os.environ.setdefault('PYTHONFAULTHANDLER', '1')


def pytest_configure(config):
    """Register the markers used across the suite."""
    config.addinivalue_line('markers', 'ros: needs rclpy and a ROS 2 environment')
    config.addinivalue_line('markers', 'slow: takes several seconds (still in the default run)')
    config.addinivalue_line('markers', 'linter: style checks (flake8, pep257, copyright)')
    # One intra-op thread: the suite shares a few cores with other work, and oversubscribed
    # OpenMP threads make small torch ops many times slower. OMP_NUM_THREADS overrides.
    if 'OMP_NUM_THREADS' not in os.environ:
        import torch
        torch.set_num_threads(1)


@pytest.fixture(scope='session')
def repo_root():
    """Root of the source tree."""
    return REPO


@pytest.fixture(scope='session')
def ycbv_points():
    """(21, 2048, 3) float64 object-frame points of the bundled YCB-V models, metres."""
    with np.load(YCBV / 'object_models.npz') as data:
        return data['points'][:, :, :3].astype(np.float64)


@pytest.fixture(scope='session')
def ycbv_pose_source():
    """FilePoseSource over the bundled YCB-V training poses."""
    from cloudaae_ros.data.pose_sources import FilePoseSource
    return FilePoseSource.from_file(YCBV / 'train_poses.npz')


@pytest.fixture(scope='session')
def estimator():
    """The bundled model on the CPU with the default EstimatorConfig (do not reconfigure it)."""
    from cloudaae_ros.inference.estimator import Estimator, EstimatorConfig
    with Estimator(EstimatorConfig(device='cpu')) as est:
        yield est


@pytest.fixture(scope='session')
def frame():
    """The first frame of the bundled demo scenes (a BopFrame)."""
    from cloudaae_ros.data.bop_dataset import BopDataset
    from cloudaae_ros.resources import data_path
    return next(iter(BopDataset(data_path('demo_scenes'), 'test').frames()))


@pytest.fixture
def rng():
    """A fresh, seeded numpy Generator."""
    return np.random.default_rng(1234)


@pytest.fixture
def make_node():
    """Build in-process pose_estimator nodes on a fresh context, workers stopped.

    ``make(factory=None, **params)``: the node with ``device`` cpu, ``min_segment_points``
    20 and ``params``; ``factory`` replaces the estimator class. The test calls ``process``.
    """
    import random
    import rclpy
    from rclpy.parameter import Parameter
    from cloudaae_ros.ros.pose_estimator_node import PoseEstimatorNode
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=random.randint(201, 230))
    nodes = []

    def make(factory=None, **params):
        kwargs = {} if factory is None else {'estimator_factory': factory}
        values = {'device': 'cpu', 'min_segment_points': 20, **params}
        node = PoseEstimatorNode(context=ctx, parameter_overrides=[
            Parameter(k, value=v) for k, v in values.items()], **kwargs)
        with node._cv:
            node._stop = True
            node._cv.notify()
        node._worker.join(timeout=5)
        nodes.append(node)
        return node
    yield make
    for node in nodes:
        node.destroy_node()
    rclpy.try_shutdown(context=ctx)
