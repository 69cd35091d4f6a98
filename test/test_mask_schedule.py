# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Mask schedules of the evaluation: masks on some images, dropped, spoilt as a network's."""

import cv2
import numpy as np
import pytest

from cloudaae_ros.data.bop_dataset import BopDataset
from cloudaae_ros.evaluation.dataset_evaluation import evaluate_dataset
from cloudaae_ros.evaluation.mask_schedule import MaskNoise, MaskSchedule, perturb_mask
from cloudaae_ros.inference.tracker import TrackerConfig
from cloudaae_ros.resources import data_path


def _disk_mask(radius=30, shape=(120, 160)):
    mask = np.zeros(shape, np.uint8)
    cv2.circle(mask, (80, 60), radius, 1, -1)
    return mask.astype(bool)


def test_validation():
    with pytest.raises(ValueError, match='every must be an int >= 1'):
        MaskSchedule(every=0)
    with pytest.raises(ValueError, match=r'drop must be in \[0, 1\)'):
        MaskSchedule(drop=1.0)
    with pytest.raises(TypeError, match='noise must be a MaskNoise or None'):
        MaskSchedule(noise='yes')
    with pytest.raises(ValueError, match='boundary_px must be an int >= 0'):
        MaskNoise(boundary_px=-1)
    with pytest.raises(ValueError, match=r'missing must be in \[0, 1\]'):
        MaskNoise(missing=2.0)
    with pytest.raises(TypeError, match='rng must be a numpy.random.Generator'):
        perturb_mask(_disk_mask(), 0)
    with pytest.raises(ValueError, match=r'mask must be \(H, W\)'):
        perturb_mask(np.zeros(5, bool), np.random.default_rng(0))


def test_every_nth_image_gets_its_masks():
    masks = [(0, _disk_mask()), (3, _disk_mask(10))]
    schedule = MaskSchedule(every=3)
    rng = np.random.default_rng(0)
    got = [schedule.segments(masks, k, rng) for k in range(7)]
    assert [g[0] is not None for g in got] == [True, False, False, True, False, False, True]
    assert got[0][1] == [0, 1] and got[1] == (None, [])
    assert MaskSchedule().trivial and not schedule.trivial


def test_drops_follow_the_seed_and_the_rate():
    masks = [(k, _disk_mask()) for k in range(10)]
    schedule = MaskSchedule(drop=0.3)
    rows = [schedule.segments(masks, 0, np.random.default_rng(1))[1] for _ in range(2)]
    assert rows[0] == rows[1]  # the same draws for the same seed
    kept = sum(len(schedule.segments(masks, 0, np.random.default_rng(s))[1])
               for s in range(200))
    assert 0.65 < kept / 2000 < 0.75


def test_noise_stays_near_the_boundary():
    mask = _disk_mask()
    noise = MaskNoise(bleed_fraction=0.0, missing=0.0)
    reach = noise.boundary_px + noise.ragged_px + 1
    outer = cv2.dilate(mask.astype(np.uint8), np.ones((2 * reach + 1,) * 2, np.uint8)) > 0
    inner = cv2.erode(mask.astype(np.uint8), np.ones((2 * reach + 1,) * 2, np.uint8)) > 0
    changed = 0
    for seed in range(20):
        out = perturb_mask(mask, np.random.default_rng(seed), noise)
        assert out.shape == mask.shape and out.dtype == bool
        assert not (out & ~outer).any() and not (inner & ~out).any()
        changed += int((out != mask).sum() > 0)
    assert changed >= 15  # most draws do change the mask
    assert perturb_mask(mask, np.random.default_rng(0), MaskNoise(missing=1.0)) is None
    bled = perturb_mask(mask, np.random.default_rng(0), MaskNoise(bleed_fraction=1.0,
                                                                  bleed_area=0.5, missing=0.0))
    assert (bled & ~mask).sum() > 0.05 * mask.sum()


def test_depth_only_images_are_scored_and_answered(estimator):
    dataset = BopDataset(data_path('real_video'), 'test')
    result = evaluate_dataset(dataset, estimator, max_frames=5, tracking=TrackerConfig(),
                              masks=MaskSchedule(every=5))
    assert len(result.records) == 20  # every instance of every image
    assert all(r.estimated for r in result.records)  # the tracks answer images 2..5
    assert max(r.adds for r in result.records) < 0.02
    alone = evaluate_dataset(dataset, estimator, max_frames=5, masks=MaskSchedule(every=5))
    assert sum(r.estimated for r in alone.records) == 4  # frame by frame: the masked image
