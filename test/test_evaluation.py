# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Tests for cloudaae_ros.evaluation.dataset_evaluation and ``python -m cloudaae_ros evaluate``.

A tiny BOP set (1 scene x 2 images, 160 x 120) is rendered once into a tmp dir; scoring is
checked with an oracle estimator that returns (perturbed) ground-truth poses.
"""

from dataclasses import replace
import json

import numpy as np
import pytest

from cloudaae_ros import cli
from cloudaae_ros import evaluation as ev
from cloudaae_ros.data.bop_dataset import BopDataset
from cloudaae_ros.inference.estimator import FrameResult
from cloudaae_ros.data.object_models import default_class_table
from cloudaae_ros.data.bop_rendering import render_bop_dataset
from cloudaae_ros.data.scene_rendering import RenderConfig

SMALL = replace(RenderConfig().scaled(0.25), objects_per_scene=(3, 4),
                class_ids=(1, 2, 3, 5, 6, 12), seed=3)  # 160 x 120, bowl (12) symmetric


@pytest.fixture(scope='module')
def bop_root(tmp_path_factory):
    root = tmp_path_factory.mktemp('bop')
    info = render_bop_dataset(root, 1, 2, SMALL)
    assert info['frames'] == 2 and info['instances'] >= 6
    return root


@pytest.fixture(scope='module')
def checkpoint(tmp_path_factory):
    import torch
    from cloudaae_ros.model.checkpoint import save_checkpoint
    from cloudaae_ros.model.network import CloudAAE, NetworkConfig
    from cloudaae_ros.training.config import portable_table
    torch.manual_seed(0)
    cfg = NetworkConfig(num_classes=21, n_points=64, n_target=64, k=4, edge_channels=(16, 16),
                        latent_size=64, decoder_hidden=(64,), head_hidden=(32,))
    path = tmp_path_factory.mktemp('ck') / 'ck'
    save_checkpoint(path, CloudAAE(cfg), {'network': cfg.to_dict(),
                                          'classes': portable_table(default_class_table())})
    return path


class _Estimate:
    def __init__(self, index, R, t):
        self.segment_index, self.R, self.t, self.score = index, R, t, 0.75


class OracleEstimator:
    """Returns the ground truth of each image in turn, shifted by ``offset`` metres."""

    def __init__(self, dataset, offset=(0.0, 0.0, 0.0), drop=()):
        self.class_table = default_class_table()
        self.frames = list(dataset.frames())
        self.offset, self.drop, self.calls = np.asarray(offset), set(drop), 0

    def estimate_frame(self, depth, K, segments, depth_scale=None):
        frame = self.frames[self.calls]
        self.calls += 1
        assert [c for c, _ in segments] == [g.obj_id - 1 for g in frame.gts]
        assert all(np.array_equal(m, g.mask_visib) for (_, m), g in zip(segments, frame.gts))
        assert depth.shape == frame.depth_raw.shape and depth_scale == frame.depth_scale
        keep = [i for i in range(len(segments)) if (frame.scene_id, frame.im_id, i)
                not in self.drop]
        est = [_Estimate(i, frame.gts[i].R, frame.gts[i].t + self.offset) for i in keep]
        rejected = [(i, 'dropped') for i in range(len(segments)) if i not in keep]
        return FrameResult(est, rejected, {'total': 0.0})


def _evaluate(bop_root, **kw):
    dataset = BopDataset(bop_root)
    return ev.evaluate_dataset(dataset, OracleEstimator(dataset, **kw))


def test_perfect_poses_score_100(bop_root):
    result = _evaluate(bop_root)
    assert result.frames == 2 and all(r.estimated for r in result.records)
    assert all(r.add == 0.0 and r.adds == 0.0 for r in result.records)
    table = result.table()
    assert {row['name'] for row in table['objects']} >= {'bowl', 'sugar_box'}
    assert [row['symmetric'] for row in table['objects'] if row['name'] == 'bowl'] == [True]
    for row in table['objects'] + [table['mean'], table['all']]:
        assert row['accuracy'] == 100.0 and row['accuracy_adds'] == 100.0
        assert row['auc_adds'] == pytest.approx(100.0) and row['auc_add'] == pytest.approx(100)
    assert table['all']['instances'] == len(result.records)


def test_perturbed_and_missing_poses_score_less(bop_root):
    result = _evaluate(bop_root, offset=(0.02, 0.0, 0.0))
    assert all(r.add == pytest.approx(0.02) for r in result.records)
    assert all(0 < r.adds <= r.add + 1e-9 for r in result.records)
    table = result.table()
    assert table['mean']['auc_add'] == pytest.approx(80.0)
    assert 0 < table['mean']['accuracy'] < 100.0
    for row in table['objects']:  # ADD = 2 cm against 10% of the diameter
        if not row['symmetric']:
            assert row['accuracy'] == (100.0 if row['diameter'] > 0.2 else 0.0), row
        errors = [r.adds for r in result.records if r.obj_id == row['obj_id']]
        expected = 100.0 * np.mean([e < 0.1 * row['diameter'] for e in errors])
        assert row['accuracy_adds'] == pytest.approx(expected), row
        assert row['accuracy_adds'] >= row['accuracy'] or row['symmetric'], row
    missing = _evaluate(bop_root, drop={(0, 0, 0)})
    lost = [r for r in missing.records if not r.estimated]
    assert len(lost) == 1 and lost[0].add == np.inf and lost[0].score == 0.0
    mt = missing.table()
    assert mt['all']['estimated'] == mt['all']['instances'] - 1
    assert mt['all']['accuracy'] == pytest.approx(100.0 * (1 - 1 / len(missing.records)))
    assert mt['all']['accuracy_adds'] == pytest.approx(100.0 * (1 - 1 / len(missing.records)))


def test_score_and_evaluate_errors(bop_root):
    with pytest.raises(ValueError, match='no records'):
        ev.score_records([], {})
    result = _evaluate(bop_root)
    with pytest.raises(ValueError, match='no diameter for obj_id'):
        ev.score_records(result.records, {})
    dataset = BopDataset(bop_root)
    with pytest.raises(ValueError, match='max_frames'):
        ev.evaluate_dataset(dataset, OracleEstimator(dataset), max_frames=0)
    one = ev.evaluate_dataset(dataset, OracleEstimator(dataset), max_frames=1)
    assert one.frames == 1 and {r.im_id for r in one.records} == {0}


def test_bop_csv_round_trip(bop_root, tmp_path):
    result = _evaluate(bop_root, offset=(0.001, -0.002, 0.003), drop={(0, 1, 0)})
    records = [replace(r, time=0.125 + r.im_id) for r in result.records]
    path = tmp_path / 'r.csv'
    assert ev.write_bop_csv(path, records) == len(records) - 1
    lines = path.read_text().splitlines()
    assert lines[0] == 'scene_id,im_id,obj_id,score,R,t,time'
    fields = lines[1].split(',')
    assert len(fields) == 7 and len(fields[4].split()) == 9 and len(fields[5].split()) == 3
    rows = ev.read_bop_csv(path)
    kept = [r for r in records if r.estimated]
    assert len(rows) == len(kept)
    for row, rec in zip(rows, kept):
        assert (row.scene_id, row.im_id, row.obj_id) == (rec.scene_id, rec.im_id, rec.obj_id)
        assert all(isinstance(v, int) for v in row[:3])
        assert 0.0 <= row.score <= 1.0 and row.score == pytest.approx(0.75)
        np.testing.assert_allclose(row.R, rec.R_est, atol=1e-8)
        np.testing.assert_allclose(row.t_mm, 1000.0 * rec.t_est, atol=1e-5)
        assert row.time == pytest.approx(0.125 + rec.im_id)
    bad = tmp_path / 'bad.csv'
    bad.write_text('scene_id,im_id,obj_id,score,R,t\n')
    with pytest.raises(ValueError, match='header'):
        ev.read_bop_csv(bad)
    bad.write_text(lines[0] + '\n0,0,1,0.5,1 0 0 0 1 0 0 0,0 0 1,0.1\n')
    with pytest.raises(ValueError, match='line 2: R needs 9'):
        ev.read_bop_csv(bad)


def test_cli_end_to_end(bop_root, checkpoint, tmp_path, capsys):
    out = tmp_path / 'eval' / 'results.csv'
    argv = ['evaluate', '--dataset', str(bop_root), '--checkpoint', str(checkpoint),
            '--device', 'cpu', '--output', str(out)]
    assert cli.main(argv) == 0
    printed = capsys.readouterr().out
    assert 'AUC ADD-S' in printed and 'mean' in printed and 'bowl*' in printed
    for path in (out, out.with_suffix('.png'), out.with_suffix('.json')):
        assert path.is_file() and path.stat().st_size > 0
    assert out.with_suffix('.png').read_bytes()[:4] == b'\x89PNG'
    summary = json.loads(out.with_suffix('.json').read_text())
    assert summary['frames'] == 2 and summary['refine'] == 'hypotheses'
    assert {'objects', 'mean', 'all'} <= set(summary)
    rows = ev.read_bop_csv(out)
    assert 0 < len(rows) <= summary['all']['instances']
    assert len({r.time for r in rows if r.im_id == 0}) == 1  # one time per image
    plot = tmp_path / 'curve.png'
    assert cli.main(argv[:-1] + [str(tmp_path / 'b.csv'), '--refine', 'none',
                                 '--max-frames', '1', '--plot', str(plot), '--quiet',
                                 '--overlays', '3']) == 0
    assert plot.is_file() and json.loads((tmp_path / 'b.json').read_text())['frames'] == 1
    overlays = list((tmp_path / 'b_overlays').iterdir())  # one per evaluated image
    assert [p.name for p in overlays] == ['000000_000000.png']


@pytest.mark.parametrize('extra, message', [
    (['--dataset', '/nonexistent/bop'], 'not found'),
    (['--max-frames', '0'], '--max-frames must be >= 1'),
    (['--split', 'val'], 'split not found'),
])
def test_cli_errors(bop_root, checkpoint, tmp_path, capsys, extra, message):
    argv = ['evaluate', '--dataset', str(bop_root), '--checkpoint', str(checkpoint),
            '--output', str(tmp_path / 'r.csv')] + extra
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith('error:') and message in err and 'Traceback' not in err
    assert not (tmp_path / 'r.csv').exists()


def test_cli_bad_output_suffix(bop_root, tmp_path, capsys):
    argv = ['evaluate', '--dataset', str(bop_root), '--output', str(tmp_path / 'r.txt')]
    assert cli.main(argv) == 2
    assert 'must end in .csv' in capsys.readouterr().err
