# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""``python -m cloudaae_ros visualize``: one overlay PNG per frame of a results CSV (ROS-free)."""

import cv2
import numpy as np
import pytest

from cloudaae_ros import cli
from cloudaae_ros.data.bop_dataset import BopDataset
from cloudaae_ros.evaluation.overlay import class_bgr
from cloudaae_ros.resources import data_path

DEMO = data_path('demo_scenes')


def _write_csv(path, rows):
    lines = ['scene_id,im_id,obj_id,score,R,t,time']
    for scene_id, im_id, obj_id, R, t_m in rows:
        lines.append(f"{scene_id},{im_id},{obj_id},0.75,{' '.join(map(str, R.reshape(-1)))},"
                     f"{' '.join(map(str, np.asarray(t_m) * 1000.0))},0.2")
    path.write_text('\n'.join(lines) + '\n')
    return path


@pytest.fixture(scope='module')
def truth_rows():
    """Ground-truth poses of every demo frame as results rows."""
    return [(f.scene_id, f.im_id, g.obj_id, g.R, g.t) for f in BopDataset(DEMO).frames()
            for g in f.gts]


def test_one_png_per_frame(tmp_path, truth_rows, capsys):
    csv = _write_csv(tmp_path / 'results.csv', truth_rows)
    assert cli.main(['visualize', '--dataset', str(DEMO), '--results', str(csv),
                     '--output', str(tmp_path / 'all')]) == 0
    names = sorted(p.name for p in (tmp_path / 'all').iterdir())
    assert names == [f'{s:06d}_{i:06d}.png' for s in (0, 1) for i in (0, 1, 2)]
    assert 'wrote 6 overlays' in capsys.readouterr().err
    # an estimate's colour appears where its model projects
    frame = BopDataset(DEMO).load_frame(1, 0)
    image = cv2.imread(str(tmp_path / 'all' / '000001_000000.png'))
    assert image.shape == (480, 640, 3)
    gt = frame.gts[0]
    centre = frame.K @ gt.t
    u, v = (centre[:2] / centre[2]).round().astype(int)
    patch = image[v - 15:v + 16, u - 15:u + 16].reshape(-1, 3)
    assert np.any(np.all(patch == class_bgr(gt.obj_id - 1), axis=1))
    assert cli.main(['visualize', '--dataset', str(DEMO), '--results', str(csv),
                     '--output', str(tmp_path / 'two'), '--limit', '2']) == 0
    assert len(list((tmp_path / 'two').iterdir())) == 2


@pytest.mark.parametrize('edit, problem', [
    (lambda r: (7,) + r[1:], 'scene 7 image 0 is not in'),
    (lambda r: r[:1] + (99,) + r[2:], 'scene 0 image 99 is not in'),
    (lambda r: r[:2] + (42,) + r[3:], 'obj_id 42 (scene 0 image 0) is not in'),
])
def test_csv_of_another_dataset_is_refused_in_one_line(tmp_path, truth_rows, capsys, edit,
                                                       problem):
    csv = _write_csv(tmp_path / 'other.csv', [edit(truth_rows[0])] + truth_rows[1:])
    assert cli.main(['visualize', '--dataset', str(DEMO), '--results', str(csv),
                     '--output', str(tmp_path / 'out')]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith(f'error: {csv}: does not match the '
                                                         'dataset: ')
    assert problem in err
    assert not (tmp_path / 'out').exists() or not list((tmp_path / 'out').iterdir())
    assert cli.main(['visualize', '--dataset', str(DEMO), '--results', str(csv),
                     '--output', str(tmp_path / 'out'), '--limit', '0']) == 2
    assert '--limit must be >= 1' in capsys.readouterr().err
