# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Tests for the recipe switches: 6D rotation, per-class heads, symmetric loss, schedule.

Also the class table's symmetries (checked against the model points), recipe validation,
and that checkpoints of every variant record their recipe and load in the estimator.
"""

from dataclasses import replace
import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation
import torch
import yaml

from cloudaae_ros.data.object_models import (ClassInfo, ClassTable, default_class_table,
                                             load_object_models)
from cloudaae_ros.model.checkpoint import read_config, save_checkpoint
from cloudaae_ros.model.losses import (geodesic_loss, LossConfig, symmetric_rotation_loss,
                                       symmetric_translation_target, symmetry_match,
                                       SymmetryTensors, total_loss)
from cloudaae_ros.model.network import CloudAAE, NetworkConfig, six_d_to_matrix
from cloudaae_ros.training.config import (checkpoint_config, learning_rate_at, load_train_spec,
                                          TrainConfig)
from reference_ops import symmetric_rotation_loss_naive

REPO = Path(__file__).resolve().parents[1]
SMALL = NetworkConfig(n_points=32, n_target=32, k=4, edge_channels=(16, 16), latent_size=32,
                      decoder_hidden=(32,), head_hidden=(32,))
VARIANTS = [dict(rotation='axis_angle', class_heads=False), dict(rotation='6d'),
            dict(class_heads=True), dict(rotation='6d', class_heads=True)]


def _inputs(class_ids, n=32, num_classes=21, seed=0):
    g = torch.Generator().manual_seed(seed)
    pts = torch.randn(len(class_ids), n, 3, generator=g) * 0.05
    onehot = torch.nn.functional.one_hot(torch.as_tensor(class_ids), num_classes).float()
    return torch.cat([pts, onehot[:, None, :].expand(-1, n, -1)], -1)


def _random_rotations(count, seed, dtype=np.float64):
    return Rotation.random(count, random_state=seed).as_matrix().astype(dtype)


@pytest.mark.parametrize('dtype', [torch.float32, torch.float64])
def test_6d_outputs_are_rotations(dtype):
    g = torch.Generator().manual_seed(1)
    scale = torch.logspace(-2, 2, 500, dtype=dtype)[:, None]
    six = torch.randn(500, 6, generator=g, dtype=dtype) * scale
    R = six_d_to_matrix(six)
    eye = torch.eye(3, dtype=dtype).expand(500, 3, 3)
    tol = 1e-5 if dtype == torch.float32 else 1e-12
    assert R.dtype == dtype
    torch.testing.assert_close(R.transpose(1, 2) @ R, eye, atol=tol, rtol=0)
    torch.testing.assert_close(torch.linalg.det(R), torch.ones(500, dtype=dtype), atol=tol,
                               rtol=0)
    # The first column is the normalised first input column (Gram-Schmidt).
    torch.testing.assert_close(R[:, :, 0], six[:, :3] / six[:, :3].norm(dim=1, keepdim=True))
    with pytest.raises(ValueError, match=r'6D rotations must be \(B, 6\)'):
        six_d_to_matrix(torch.zeros(2, 3))


def test_6d_network_predicts_rotation_matrices():
    torch.manual_seed(0)
    net = CloudAAE(replace(SMALL, rotation='6d')).eval()
    R, t = net.predict_pose_matrix(_inputs([0, 5, 20]))
    assert R.shape == (3, 3, 3) and R.dtype == torch.float64 and t.shape == (3, 3)
    torch.testing.assert_close(R.transpose(1, 2) @ R, torch.eye(3, dtype=torch.float64)
                               .expand(3, 3, 3), atol=1e-9, rtol=0)
    axis_angle, _ = net.predict_pose(_inputs([0, 5, 20]))
    assert axis_angle.shape == (3, 3)


def test_class_head_uses_its_class_rows():
    torch.manual_seed(0)
    net = CloudAAE(replace(SMALL, class_heads=True, rotation='6d')).eval()
    x = _inputs([2, 7, 7, 13])
    R0, t0 = net.predict_pose_matrix(x)
    with torch.no_grad():  # change only class 7's rows of both output layers
        for head, size in ((net.rotation_head, 6), (net.translation_head, 3)):
            head.out.linear.weight[7 * size:8 * size] += 1.0
            head.out.linear.bias[7 * size:8 * size] += 1.0
    R1, t1 = net.predict_pose_matrix(x)
    changed = [1, 2]
    same = [0, 3]
    torch.testing.assert_close(R1[same], R0[same])
    torch.testing.assert_close(t1[same], t0[same])
    assert (R1[changed] - R0[changed]).abs().amax() > 1e-3
    assert (t1[changed] - t0[changed]).abs().amax() > 1e-3


def test_class_head_matches_a_per_class_linear_layer():
    torch.manual_seed(0)
    net = CloudAAE(replace(SMALL, class_heads=True))
    out = net.translation_head.out
    h = torch.randn(5, 32)
    ids = torch.tensor([0, 3, 3, 20, 9])
    w = out.linear.weight.view(21, 3, 32)
    b = out.linear.bias.view(21, 3)
    expected = torch.stack([w[c] @ h[i] + b[c] for i, c in enumerate(ids.tolist())])
    torch.testing.assert_close(out(h, ids), expected)


def _symmetric_classes(table):
    return [c for c in table.classes if c.symmetries_continuous or c.symmetries_discrete]


def test_symmetric_loss_is_zero_for_a_symmetry_equivalent_rotation():
    table = default_class_table()
    sym = SymmetryTensors.from_table(table, dtype=torch.float64)
    rng = np.random.default_rng(0)
    for info in _symmetric_classes(table):
        R_gt = _random_rotations(6, int(rng.integers(1 << 30)))
        S = info.symmetry_rotations()[rng.integers(0, len(info.symmetry_rotations()), 6)]
        R_eq = R_gt @ S
        axis = info.symmetry_axis()
        if axis is not None:  # any turn about the axis is equivalent too
            R_eq = R_eq @ Rotation.from_rotvec(rng.uniform(-np.pi, np.pi, (6, 1))
                                               * axis).as_matrix()
        ids = torch.full((6,), info.class_id)
        loss = symmetric_rotation_loss(torch.from_numpy(R_eq), torch.from_numpy(R_gt), ids, sym)
        exact = geodesic_loss(torch.from_numpy(R_gt), torch.from_numpy(R_gt))  # clamp floor
        torch.testing.assert_close(loss, exact, atol=1e-6, rtol=0, msg=info.name)
        plain = geodesic_loss(torch.from_numpy(R_eq), torch.from_numpy(R_gt))
        assert plain.max() > 0.1, info.name  # the plain loss does see a difference


def test_symmetric_loss_equals_geodesic_for_a_plain_class():
    table = default_class_table()
    sym = SymmetryTensors.from_table(table, dtype=torch.float64)
    plain_ids = [c.class_id for c in table.classes
                 if not (c.symmetries_continuous or c.symmetries_discrete)]
    assert {9, 13, 14, 16}.issubset(plain_ids)  # banana, mug, drill, scissors
    R_a = torch.from_numpy(_random_rotations(40, 1))
    R_b = torch.from_numpy(_random_rotations(40, 2))
    ids = torch.tensor(plain_ids * 5)[:40]
    torch.testing.assert_close(symmetric_rotation_loss(R_a, R_b, ids, sym),
                               geodesic_loss(R_a, R_b))


def test_symmetric_loss_matches_naive_reference_and_has_gradients():
    table = default_class_table()
    sym = SymmetryTensors.from_table(table, dtype=torch.float64)
    ids = np.arange(63) % 21
    R_a = torch.from_numpy(_random_rotations(63, 3)).requires_grad_()
    R_b = _random_rotations(63, 4)
    fast = symmetric_rotation_loss(R_a, torch.from_numpy(R_b), torch.from_numpy(ids), sym)
    naive = symmetric_rotation_loss_naive(R_a.detach().numpy(), R_b, ids, table)
    np.testing.assert_allclose(fast.detach().numpy(), naive, atol=1e-6)
    fast.sum().backward()
    assert torch.isfinite(R_a.grad).all() and R_a.grad.abs().sum() > 0
    with pytest.raises(ValueError, match='class ids must lie in 0..20'):
        symmetric_rotation_loss(R_a, torch.from_numpy(R_b), torch.full((63,), 21), sym)


def test_symmetric_loss_scores_translation_against_the_matched_twin():
    table = default_class_table()
    sym = SymmetryTensors.from_table(table, dtype=torch.float64)
    info = table.classes[1]  # cracker_box: three half-turns, each with a 6-10 mm offset
    S, s = info.symmetry_rotations()[1:], info.symmetry_offsets()[1:]  # (3, 3, 3), (3, 3)
    R_gt = _random_rotations(3, 5)
    t_gt = np.random.default_rng(5).normal(0.0, 0.02, (3, 3))
    R_eq, t_eq = R_gt @ S, t_gt + np.einsum('kij,kj->ki', R_gt, s)  # the twin poses
    pts = load_object_models(table)[1].points.astype(np.float64)
    tree = cKDTree(pts @ R_gt[0].T + t_gt[0])
    spacing = cKDTree(pts).query(pts, k=2)[0][:, 1].mean()
    assert tree.query(pts @ R_eq[0].T + t_eq[0])[0].mean() < spacing  # same surface
    ids = torch.full((3,), 1)
    R_gt_t, R_eq_t, t_gt_t = (torch.from_numpy(a) for a in (R_gt, R_eq, t_gt))
    angle, index = symmetry_match(R_eq_t, R_gt_t, ids, sym)
    assert index.tolist() == [1, 2, 3] and float(angle.max()) < 1e-2
    twin = symmetric_translation_target(R_gt_t, t_gt_t, ids, index, sym)
    np.testing.assert_allclose(twin.numpy(), t_eq, atol=1e-12)
    outputs = {'reconstruction': torch.zeros(3, 8, 3), 'rotation': R_eq_t,
               'translation': torch.from_numpy(t_eq)}
    args = (outputs, torch.zeros(3, 8, 3), R_gt_t, t_gt_t)
    _, terms = total_loss(*args, LossConfig(rotation_loss='symmetric'), ids, sym)
    _, plain = total_loss(*args, LossConfig(rotation_loss='geodesic'))
    assert terms['translation'] < 1e-9 and plain['translation'] > 0.005
    banana = torch.full((3,), 9)  # no symmetry: the target stays the ground truth
    index = symmetry_match(R_eq_t, R_gt_t, banana, sym)[1]
    assert index.tolist() == [0, 0, 0]
    assert torch.equal(symmetric_translation_target(R_gt_t, t_gt_t, banana, index, sym),
                       t_gt_t)
    with pytest.raises(ValueError, match=r't_gt must be \(B, 3\) and index \(B,\)'):
        symmetric_translation_target(R_gt_t, t_gt_t[:2], ids, index, sym)


def test_listed_symmetries_map_the_model_onto_itself():
    """Every listed symmetry of the YCB-V table holds on the model points."""
    table = default_class_table()
    models = load_object_models(table)
    for info, model in zip(table.classes, models):
        pts = model.points.astype(np.float64)
        tree = cKDTree(pts)
        spacing = tree.query(pts, k=2)[0][:, 1].mean()
        moves = [(np.asarray(s).reshape(4, 4)[:3, :3], np.asarray(s).reshape(4, 4)[:3, 3] / 1e3)
                 for s in info.symmetries_discrete]
        axis = info.symmetry_axis()
        if axis is not None:
            moves += [(Rotation.from_rotvec(a * axis).as_matrix(), np.zeros(3))
                      for a in (0.7, 2.0, 3.5)]
        for R, t in moves:
            assert tree.query(pts @ R.T + t)[0].mean() < spacing, info.name


def test_class_table_symmetries_round_trip_and_validate():
    table = default_class_table()
    again = ClassTable.from_dict(json.loads(json.dumps(table.to_dict())))
    assert again == table
    assert table.classes[12].symmetry_axis().tolist() == [0.0, 0.0, 1.0]  # bowl
    assert len(table.classes[20].symmetries_discrete) == 7  # foam brick: 8-element group
    with pytest.raises(ValueError, match='16 finite numbers'):
        ClassInfo(0, 'a', '', True, (), ([1, 0, 0],))
    with pytest.raises(ValueError, match='not a rigid transform'):
        ClassInfo(0, 'a', '', True, (), (tuple(np.diag([1, 1, -1, 1.0]).ravel()),))
    with pytest.raises(ValueError, match='needs an "axis"'):
        ClassInfo(0, 'a', '', True, ({'offset': [0, 0, 0]},))


def _write_recipe(tmp_path, section, key, value):
    data = yaml.safe_load((REPO / 'config' / 'train_ycbv.yaml').read_text())
    data[section][key] = value
    path = tmp_path / 'recipe.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize('section, key, value, match', [
    ('network', 'rotation', 'quaternion', 'network rotation must be one of axis_angle, 6d'),
    ('network', 'class_heads', 3, 'network class_heads must be true or false'),
    ('network', 'rotaton', '6d', "unknown keys in section 'network': rotaton"),
    ('loss', 'rotation_loss', 'chordal', 'loss rotation_loss must be one of geodesic, sym'),
    ('loss', 'w_rotation', -1.0, 'loss w_rotation must be a number >= 0'),
    ('training', 'lr_schedule', 'linear', 'training lr_schedule must be one of constant'),
    ('training', 'lr_final', 2.0, r'training lr_final must lie in \[0, 1\]'),
    ('training', 'warmup_steps', -5, 'training warmup_steps must be >= 0'),
])
def test_bad_recipe_keys_get_one_clear_error(tmp_path, section, key, value, match):
    path = _write_recipe(tmp_path, section, key, value)
    with pytest.raises(ValueError, match=match):
        load_train_spec(path)


def test_shipped_recipes():
    default = load_train_spec(REPO / 'config' / 'train_ycbv.yaml')
    paper = load_train_spec(REPO / 'config' / 'train_ycbv_paper.yaml')
    assert (paper.network.rotation, paper.network.class_heads) == ('axis_angle', False)
    assert (paper.loss.squared_chamfer, paper.loss.rotation_loss) == (False, 'geodesic')
    assert (paper.train.batch_size, paper.train.learning_rate) == (128, 8e-4)
    assert paper.train.lr_schedule == 'constant'
    assert (default.network.rotation, default.network.class_heads) == ('6d', True)
    assert (default.loss.squared_chamfer, default.loss.rotation_loss) == (True, 'symmetric')


def test_learning_rate_schedule():
    cfg = TrainConfig(learning_rate=1e-3, max_steps=100, lr_schedule='cosine', lr_final=0.1,
                      warmup_steps=10)
    lrs = [learning_rate_at(cfg, s) for s in range(101)]
    assert lrs[0] == pytest.approx(1e-4 * (0.1 + 0.9 * 0.5 * (1 + np.cos(0.0))))
    assert lrs[9] == pytest.approx(1e-3 * (0.1 + 0.9 * 0.5 * (1 + np.cos(np.pi * 0.09))))
    assert lrs[100] == pytest.approx(1e-4)
    assert all(a >= b for a, b in zip(lrs[10:], lrs[11:]))
    assert learning_rate_at(TrainConfig(learning_rate=5e-4), 77) == 5e-4
    with pytest.raises(ValueError, match='step and warmup_from must be >= 0'):
        learning_rate_at(cfg, -1)
    # After a warm start at step 60 (fresh Adam moments) the warm-up restarts there, while
    # the cosine keeps following the carried-over counter.
    cosine = [learning_rate_at(replace(cfg, warmup_steps=0), s) for s in (60, 64, 70)]
    assert learning_rate_at(cfg, 60, warmup_from=60) == pytest.approx(cosine[0] / 10)
    assert learning_rate_at(cfg, 64, warmup_from=60) == pytest.approx(cosine[1] / 2)
    assert learning_rate_at(cfg, 70, warmup_from=60) == pytest.approx(cosine[2])


@pytest.mark.parametrize('variant', VARIANTS, ids=lambda v: '-'.join(map(str, v.values())))
def test_checkpoint_records_recipe_and_estimator_loads_it(tmp_path, variant):
    from cloudaae_ros.inference.estimator import Estimator, EstimatorConfig
    spec = load_train_spec(REPO / 'config' / 'train_ycbv.yaml')
    network = replace(SMALL, **variant)
    spec = replace(spec, network=network, loss=LossConfig(squared_chamfer=True))
    torch.manual_seed(0)
    net = CloudAAE(network)
    save_checkpoint(tmp_path / 'ck', net, checkpoint_config(spec, 5, 160))
    meta = read_config(tmp_path / 'ck')
    assert NetworkConfig.from_dict(meta['network']) == network
    assert meta['loss']['squared_chamfer'] is True and meta['train']['batch_size'] == 32
    with Estimator(EstimatorConfig(checkpoint=str(tmp_path / 'ck'), device='cpu')) as est:
        assert est.net.config == network
        x = _inputs([4, 11])
        R, t = est.net.predict_pose_matrix(x)
        R_ref, t_ref = net.eval().predict_pose_matrix(x)
        torch.testing.assert_close(R, R_ref)
        torch.testing.assert_close(t, t_ref)


def test_bundled_checkpoint_loads_as_the_paper_variant():
    meta = read_config(REPO / 'models' / 'ycbv_default')
    config = NetworkConfig.from_dict(meta['network'])
    if 'rotation' not in meta['network']:  # a checkpoint from before the switches
        assert (config.rotation, config.class_heads) == ('axis_angle', False)
    old = {k: v for k, v in meta['network'].items() if k not in ('rotation', 'class_heads')}
    assert NetworkConfig.from_dict(old).rotation == 'axis_angle'
