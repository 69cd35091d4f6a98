# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Tests for rendered sequences: a smooth hand-held camera path around a static table."""

from dataclasses import replace
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from cloudaae_ros.data.bop_dataset import BopDataset
from cloudaae_ros.data.bop_rendering import render_bop_dataset
from cloudaae_ros.data.camera_trajectories import sample_trajectory, TrajectoryConfig
from cloudaae_ros.data.scene_rendering import load_meshes, RenderConfig, sample_table_layout
from cloudaae_ros.evaluation.temporal import rotation_angle_deg
from cloudaae_ros.geometry.rotations import geodesic_angle
from cloudaae_ros.resources import data_path

ROOT = Path(__file__).resolve().parents[1]
SMALL = replace(RenderConfig().scaled(0.25), objects_per_scene=(5, 5))  # 160 x 120
COMPACT = replace(SMALL, layout_radius=0.18)  # a layout a 30-frame arc keeps whole in view
MAX_BUNDLE_BYTES = 3_000_000  # each bundled data folder stays this small


@pytest.fixture(scope='module')
def meshes():
    return load_meshes()


def _steps(world_to_cam):
    """Camera-centre step (F-1,) metres and rotation step (F-1,) degrees of (F, 4, 4) poses."""
    R, t = world_to_cam[:, :3, :3], world_to_cam[:, :3, 3]
    centre = -np.einsum('fji,fj->fi', R, t)  # (F, 3) world, metres
    return (np.linalg.norm(np.diff(centre, axis=0), axis=1),
            np.degrees(geodesic_angle(R[1:], R[:-1])))


def _folder_bytes(path):
    return sum(p.stat().st_size for p in Path(path).rglob('*') if p.is_file())


def _static_world(data, scene_id, cams):
    """Check every object's model-to-world pose is the same in every frame; return obj ids."""
    world = {}
    for im_id in data.image_ids(scene_id):
        for g in data.load_frame(scene_id, im_id).gts:
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = g.R, g.t
            m2w = np.linalg.inv(cams[im_id]) @ T  # the object in the world
            world.setdefault(g.obj_id, m2w)
            np.testing.assert_allclose(m2w, world[g.obj_id], atol=1e-5)
    return sorted(world)


def _scene_cameras(path):
    cams = json.loads(Path(path).read_text())
    ids = sorted(int(k) for k in cams)
    T = np.repeat(np.eye(4)[None], len(ids), axis=0)
    T[:, :3, :3] = [np.reshape(cams[str(i)]['cam_R_w2c'], (3, 3)) for i in ids]
    T[:, :3, 3] = [np.asarray(cams[str(i)]['cam_t_w2c']) / 1000.0 for i in ids]
    return T


@pytest.mark.parametrize('motion', [TrajectoryConfig(),
                                    TrajectoryConfig(speed=0.2, rate_hz=10.0),
                                    TrajectoryConfig(angular_speed_deg=90.0, rate_hz=15.0)])
def test_trajectory_within_speed_limits_and_in_view(meshes, motion):
    rng = np.random.default_rng(0)
    layout = sample_table_layout(meshes, COMPACT, rng)
    path = sample_trajectory(layout, meshes, COMPACT, motion, 30, rng)
    assert path.shape == (30, 4, 4)
    np.testing.assert_allclose(path[:, :3, :3] @ np.swapaxes(path[:, :3, :3], 1, 2),
                               np.broadcast_to(np.eye(3), (30, 3, 3)), atol=1e-9)
    step_m, step_deg = _steps(path)
    v_max, w_max = motion.speed / motion.rate_hz, motion.angular_speed_deg / motion.rate_hz
    assert step_m.max() <= 1.001 * v_max and step_deg.max() <= 1.001 * w_max
    # Moving at the tighter limit in every frame: not static, no stalls.
    assert np.all(np.maximum(step_m / v_max, step_deg / w_max) > 0.98)
    K = SMALL.camera_matrix()
    for T in path:
        for cid, T_m2w in layout:
            verts = meshes[cid][0] @ (T @ T_m2w)[:3, :3].T + (T @ T_m2w)[:3, 3]
            uv = verts[:, :2] / verts[:, 2:] * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]
            assert np.all(verts[:, 2] > 0) and np.all((uv >= 0) & (uv <= [159, 119]))


def test_long_trajectory_keeps_object_origins_in_view(meshes):
    rng = np.random.default_rng(2)
    layout = sample_table_layout(meshes, SMALL, rng)
    path = sample_trajectory(layout, meshes, SMALL, TrajectoryConfig(whole_in_view=False),
                             300, rng)  # 10 s, 300 degrees of orbit
    step_m, step_deg = _steps(path)
    assert step_m.max() <= 1.001 * 0.5 / 30 and step_deg.max() <= 1.001 * 1.0
    K = SMALL.camera_matrix()
    centres = np.array([T[:3, 3] for _, T in layout])  # (N, 3) world
    cam = np.einsum('fij,nj->fni', path[:, :3, :3], centres) + path[:, None, :3, 3]
    uv = cam[..., :2] / cam[..., 2:] * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]
    assert np.all((uv >= 0) & (uv <= [159, 119]))
    assert np.all((cam[..., 2] >= 0.5) & (cam[..., 2] <= 1.3))


def test_trajectory_is_smooth_not_a_random_walk(meshes):
    """Per-frame motion changes direction slowly (second differences << first)."""
    rng = np.random.default_rng(1)
    layout = sample_table_layout(meshes, COMPACT, rng)
    path = sample_trajectory(layout, meshes, COMPACT, TrajectoryConfig(), 30, rng)
    centre = -np.einsum('fji,fj->fi', path[:, :3, :3], path[:, :3, 3])  # (F, 3)
    first, second = np.diff(centre, axis=0), np.diff(centre, 2, axis=0)
    assert np.linalg.norm(second, axis=1).max() < 0.25 * np.linalg.norm(first, axis=1).min()


def test_sequence_dataset_static_layout_and_loads(tmp_path, meshes):
    motion = TrajectoryConfig(rate_hz=15.0)
    summary = render_bop_dataset(tmp_path, 2, 6, SMALL, meshes=meshes, motion=motion)
    assert summary['frames'] == 12
    data = BopDataset(tmp_path, 'test')
    assert data.scene_ids() == [0, 1]
    for scene_id in (0, 1):
        cams = _scene_cameras(tmp_path / f'test/{scene_id:06d}/scene_camera.json')
        step_m, step_deg = _steps(cams)
        assert step_m.max() <= 1.001 * 0.5 / 15 and step_deg.max() <= 1.001 * 30 / 15
        assert data.load_frame(scene_id, 0).depth.shape == (120, 160)
        assert len(_static_world(data, scene_id, cams)) == 5
    again = tmp_path / 'again'
    render_bop_dataset(again, 2, 6, SMALL, meshes=meshes, motion=motion)
    for name in ('scene_camera.json', 'scene_gt.json'):
        assert ((again / 'test/000001' / name).read_bytes()
                == (tmp_path / 'test/000001' / name).read_bytes())


def test_bad_trajectory_arguments(meshes):
    with pytest.raises(ValueError, match='speed must be > 0'):
        TrajectoryConfig(speed=0.0)
    with pytest.raises(ValueError, match='rate_hz must be > 0'):
        TrajectoryConfig(rate_hz=-30.0)
    with pytest.raises(ValueError, match='look_jitter must be >= 0'):
        TrajectoryConfig(look_jitter=-0.01)
    rng = np.random.default_rng(0)
    layout = sample_table_layout(meshes, SMALL, rng)
    with pytest.raises(ValueError, match='frames must be a positive int'):
        sample_trajectory(layout, meshes, SMALL, TrajectoryConfig(), 0, rng)
    with pytest.raises(TypeError, match='motion must be a TrajectoryConfig'):
        sample_trajectory(layout, meshes, SMALL, None, 3, rng)
    with pytest.raises(TypeError, match='Generator'):
        sample_trajectory(layout, meshes, SMALL, TrajectoryConfig(), 3, 0)
    with pytest.raises(TypeError, match='motion must be None or a TrajectoryConfig'):
        render_bop_dataset('/nonexistent', 1, 1, SMALL, meshes=meshes, motion={'speed': 1})
    tight = replace(SMALL, z_range=(0.5, 0.55))
    with pytest.raises(RuntimeError, match='no camera path'):
        sample_trajectory(layout, meshes, tight, TrajectoryConfig(), 3, rng, max_tries=5)


def test_script_sequence_cli(tmp_path, capsys):
    spec = importlib.util.spec_from_file_location('render_ycbv_bop',
                                                  ROOT / 'scripts' / 'render_ycbv_bop.py')
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    args = ['--output', str(tmp_path), '--scenes', '1', '--frames-per-scene', '4',
            '--scale', '0.2', '--objects', '3', '3', '--sequence', '--rate', '10']
    assert script.main(args) == 0
    assert '4 frames' in capsys.readouterr().out
    step_m, step_deg = _steps(_scene_cameras(tmp_path / 'test/000000/scene_camera.json'))
    assert step_deg.max() <= 3.003 and np.all(np.maximum(step_m / 0.05, step_deg / 3) > 0.98)
    assert script.main(args[:-2] + ['--rate', '0']) == 2


def test_bundled_demo_sequence():
    """data/demo_sequence: 30 consecutive frames, 5 objects in each, at the speed limits."""
    root = data_path('demo_sequence')
    data = BopDataset(root)
    assert data.scene_ids() == [0] and data.image_ids(0) == list(range(30))
    cams = _scene_cameras(root / 'test/000000/scene_camera.json')
    step_m, step_deg = _steps(cams)
    assert step_m.max() <= 1.001 * 0.5 / 30 and step_deg.max() <= 1.001
    assert np.all(np.maximum(step_m / (0.5 / 30), step_deg) > 0.9)
    assert _static_world(data, 0, cams) == [1, 2, 5, 13, 15]
    assert all(len(data.load_frame(0, i).gts) == 5 for i in (0, 29))
    assert (root / 'README.md').is_file() and _folder_bytes(root) < MAX_BUNDLE_BYTES


def test_bundled_real_video_frames_are_consecutive():
    """data/real_video: 10 real frames in time order; the true motion per frame is small."""
    root = data_path('real_video')
    data = BopDataset(root)
    assert data.scene_ids() == [1] and data.image_ids(1) == list(range(1, 11))
    frames = [data.load_frame(1, i) for i in data.image_ids(1)]
    assert all(sorted(g.obj_id for g in f.gts) == [1, 2, 3, 5] for f in frames)
    assert frames[0].depth.shape == (480, 640) and 0.5 < np.median(
        frames[0].depth[frames[0].depth > 0]) < 1.5  # metres, via depth_scale 0.1
    for a, b in zip(frames, frames[1:]):
        for ga, gb in zip(a.gts, b.gts):
            assert ga.obj_id == gb.obj_id and ga.mask_visib.any()
            assert rotation_angle_deg(gb.R @ ga.R.T) < 1.0  # degrees: a 30 Hz sweep
            assert np.linalg.norm(gb.t - ga.t) < 0.01  # metres
    assert set(data.models_info) == {1, 2, 3, 5}
    assert (root / 'README.md').is_file() and _folder_bytes(root) < MAX_BUNDLE_BYTES
