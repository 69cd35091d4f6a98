# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Tests for cloudaae_ros.data.pose_sources: pose-file draws, the KDE and its frustum."""

import numpy as np
import pytest

from cloudaae_ros.data.pose_sources import FilePoseSource, Frustum, KdePoseSource
from cloudaae_ros.geometry.rotations import axis_angle_to_matrix, geodesic_angle


def _few_poses(rng, classes=(0, 3), per_class=20):
    """A LineMOD-like small pose set: per class, poses around a common translation."""
    cid = np.repeat(np.asarray(classes), per_class)
    aa = rng.normal(0.0, 1.0, (len(cid), 3))
    centre = np.array([[0.0, 0.0, 0.8], [0.05, -0.05, 1.0]])[np.arange(len(cid)) % 2]
    t = centre + rng.normal(0.0, [0.05, 0.04, 0.06], (len(cid), 3))
    return cid, aa, t


def test_file_source_draw_shapes(ycbv_pose_source, rng):
    cid, R, t = ycbv_pose_source.draw(64, rng)
    assert cid.shape == (64,) and cid.dtype == np.int64
    assert R.shape == (64, 3, 3) and R.dtype == np.float64
    assert t.shape == (64, 3) and t.dtype == np.float64
    assert cid.min() >= 0 and cid.max() <= 20
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-5)
    assert np.all(t[:, 2] > 0.3)
    # Drawn poses are rows of the file.
    rows = [np.flatnonzero(np.all(ycbv_pose_source.translation == x, axis=1)) for x in t[:4]]
    assert all(len(r) >= 1 for r in rows)


def test_file_source_class_filter_and_determinism(ycbv_pose_source):
    wanted = np.array([12, 12, 0, 20, 5, 12])
    cid, R, t = ycbv_pose_source.draw(6, np.random.default_rng(7), class_ids=wanted)
    np.testing.assert_array_equal(cid, wanted)
    again = ycbv_pose_source.draw(6, np.random.default_rng(7), class_ids=wanted)
    np.testing.assert_array_equal(again[1], R)
    np.testing.assert_array_equal(again[2], t)
    # The rotation matches the stored axis-angle of a row of that class.
    src = ycbv_pose_source
    row = np.flatnonzero(np.all(src.translation == t[0], axis=1) & (src.class_id == 12))
    assert len(row) >= 1
    np.testing.assert_allclose(axis_angle_to_matrix(src.axis_angle[row[0]]), R[0], atol=1e-12)


def test_file_source_errors(tmp_path, rng):
    source = FilePoseSource([0, 0], np.zeros((2, 3)), np.ones((2, 3)))
    with pytest.raises(ValueError, match='pose source has no pose of class 3'):
        source.draw(2, rng, class_ids=[0, 3])
    with pytest.raises(TypeError, match='numpy.random.Generator'):
        source.draw(2, 0)
    with pytest.raises(ValueError, match='pose set is empty'):
        FilePoseSource([], np.zeros((0, 3)), np.zeros((0, 3)))
    with pytest.raises(ValueError, match=r'axis_angle and translation must be \(2, 3\)'):
        FilePoseSource([0, 1], np.zeros((2, 3)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match='poses must be finite'):
        FilePoseSource([0], [[np.nan, 0, 0]], [[0, 0, 1]])
    with pytest.raises(FileNotFoundError, match='pose file not found: .*none.npz'):
        FilePoseSource.from_file(tmp_path / 'none.npz')
    np.savez(tmp_path / 'bad.npz', class_id=np.zeros(2), axis_angle=np.zeros((2, 3)))
    with pytest.raises(ValueError, match="pose file .*bad.npz lacks array translation$"):
        FilePoseSource.from_file(tmp_path / 'bad.npz')


def test_frustum_contains():
    f = Frustum(fov_x_deg=90.0, fov_y_deg=60.0, z_min=0.5, z_max=2.0)
    t = np.array([[0, 0, 1.0], [0.99, 0, 1.0], [1.01, 0, 1.0], [0, 0.57, 1.0],
                  [0, 0.58, 1.0], [0, 0, 0.4], [0, 0, 2.1]])
    np.testing.assert_array_equal(f.contains(t), [1, 1, 0, 1, 0, 0, 0])


def test_kde_draws_stay_in_the_frustum(rng):
    cid, aa, t = _few_poses(rng)
    frustum = Frustum(fov_x_deg=20.0, fov_y_deg=15.0, z_min=0.7, z_max=1.1)
    kde = KdePoseSource(cid, aa, t, frustum=frustum)
    out_cid, R, t_new = kde.draw(2000, rng)
    assert set(np.unique(out_cid)) == {0, 3}
    assert np.all(frustum.contains(t_new))
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-9)
    # Some fitted poses lie outside this tight frustum, so rejection did real work.
    assert not np.all(frustum.contains(t))


def test_kde_translation_spread_matches_the_fitted_set(rng):
    cid, aa, t = _few_poses(rng, classes=(2,), per_class=200)
    t = np.array([0.0, 0.0, 1.0]) + rng.normal(0.0, [0.05, 0.03, 0.08], (200, 3))
    kde = KdePoseSource(cid, aa, t, frustum=Frustum(z_min=0.1, z_max=5.0),
                        rotation_bandwidth=0.1)
    _, R, t_new = kde.draw(20000, rng, class_ids=np.full(20000, 2))
    np.testing.assert_allclose(t_new.mean(0), t.mean(0), atol=0.005)
    # KDE spread: data std inflated by the kernel, sqrt(1 + scott^2) ~ 1.10 for n = 200.
    ratio = t_new.std(0) / t.std(0)
    assert np.all(ratio > 0.97) and np.all(ratio < 1.15), ratio
    # Rotations are fitted rotations perturbed by ~rotation_bandwidth.
    base = axis_angle_to_matrix(aa)
    angle = np.array([geodesic_angle(base, r).min() for r in R[:200]])
    assert np.median(angle) < 0.4 and np.median(angle) > 0.05


def test_kde_zero_rotation_bandwidth_keeps_fitted_rotations(rng):
    cid, aa, t = _few_poses(rng)
    kde = KdePoseSource(cid, aa, t, rotation_bandwidth=0.0)
    _, R, _ = kde.draw(50, rng)
    base = axis_angle_to_matrix(aa)
    angle = np.array([geodesic_angle(base, r).min() for r in R])
    assert angle.max() < 1e-6


def test_kde_errors(rng):
    cid, aa, t = _few_poses(rng)
    with pytest.raises(ValueError, match='rotation_bandwidth must be >= 0'):
        KdePoseSource(cid, aa, t, rotation_bandwidth=-0.1)
    with pytest.raises(ValueError, match='pose set is empty'):
        KdePoseSource([], np.zeros((0, 3)), np.zeros((0, 3)))
    behind = KdePoseSource(cid, aa, t - [0, 0, 5.0])  # every fitted pose behind the camera
    with pytest.raises(ValueError, match='could not draw .* poses inside the frustum'):
        behind.draw(5, rng, max_tries=3)
    with pytest.raises(TypeError, match='numpy.random.Generator'):
        behind.draw(5, 1)
    with pytest.raises(ValueError, match='pose source has no pose of class 1'):
        KdePoseSource(cid, aa, t).draw(2, rng, class_ids=[1, 1])
