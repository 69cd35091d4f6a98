# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""On-line training data synthesis on point clouds (CloudAAE, SPEC section 1), batched.

One call turns B (class, pose) pairs into network inputs and learning targets:
transform the model, add spherical occluder blobs between camera and object, remove
hidden points (exact HPR), add sensor noise, resample to n points and normalise.
"""

from dataclasses import dataclass
import math

import numpy as np

from cloudaae_ros.geometry.hpr import hpr_with_occluders, REFERENCE_GAMMA


@dataclass(frozen=True)
class SynthesisConfig:
    """Every knob of the synthesis pipeline (defaults: the reference code for YCB-V).

    Attributes:
        n_points: points per network input segment (n).
        n_target: points of the reconstruction target P_vis (reference 4n).
        num_occluders: spherical occluder blobs per sample.
        occluder_points: points per blob.
        occluder_sigma: blob standard deviation, metres.
        z_near: near plane used to place occluders, metres (LineMOD 0.4, YCB-V 0.5).
        fov_deg: vertical field of view of the occluder camera model, degrees.
        aspect: width / height of the near plane (LineMOD 57.5/45, YCB-V 58/45).
        hpr_gamma: HPR flip exponent, R = max|p| * 10**gamma.
        noise_sigma: Gaussian sensor noise, metres.
        min_visible: if occluders leave fewer object points than this, the sample is
            synthesised without occluders (its clean visible set is used).
        parallel: run HPR on a thread pool.

    """

    n_points: int = 256
    n_target: int = 1024
    num_occluders: int = 2
    occluder_points: int = 200
    occluder_sigma: float = 0.01
    z_near: float = 0.5
    fov_deg: float = 45.0
    aspect: float = 58.0 / 45.0
    hpr_gamma: float = REFERENCE_GAMMA
    noise_sigma: float = 0.0013
    min_visible: int = 32
    parallel: bool = True

    def __post_init__(self):
        """Validate ranges."""
        for name in ('n_points', 'n_target'):
            if getattr(self, name) < 1:
                raise ValueError(f'{name} must be >= 1, got {getattr(self, name)}')
        for name in ('num_occluders', 'occluder_points', 'min_visible'):
            if getattr(self, name) < 0:
                raise ValueError(f'{name} must be >= 0, got {getattr(self, name)}')
        for name in ('occluder_sigma', 'noise_sigma'):
            if not getattr(self, name) >= 0:
                raise ValueError(f'{name} must be >= 0, got {getattr(self, name)}')
        if not self.z_near > 0:
            raise ValueError(f'z_near must be > 0, got {self.z_near}')
        if not 0 < self.fov_deg < 180:
            raise ValueError(f'fov_deg must be in (0, 180), got {self.fov_deg}')
        if not self.aspect > 0:
            raise ValueError(f'aspect must be > 0, got {self.aspect}')


LINEMOD_SYNTHESIS = SynthesisConfig(z_near=0.4, aspect=57.5 / 45.0)
YCBV_SYNTHESIS = SynthesisConfig()


@dataclass(frozen=True)
class SyntheticBatch:
    """A synthesised training batch.

    Attributes:
        inputs: (B, n, 3 + C) float32: centred points (metres) and one-hot class.
        mean: (B, 3) float32, metres: centroid mu of the observed segment.
        target: (B, n_target, 3) float32, metres: P_vis minus mu.
        class_ids: (B,) int64.
        R: (B, 3, 3) float32 rotation (object to camera).
        t: (B, 3) float32 translation, metres.
        observed: (B, n, 3) float32, metres: the segment before centring.
        visible_count: (B,) int64 object points the input was sampled from: those left
            after occluded HPR, or the clean visible set where occluders left too few.

    """

    inputs: np.ndarray
    mean: np.ndarray
    target: np.ndarray
    class_ids: np.ndarray
    R: np.ndarray
    t: np.ndarray
    observed: np.ndarray
    visible_count: np.ndarray


def draw_occluders(t, config, rng):
    """Place occluder blobs between the camera and each object (reference scheme).

    Args:
        t: (B, 3) float, metres: object translations.
        config: SynthesisConfig.
        rng: numpy.random.Generator.

    Returns:
        (B, num_occluders * occluder_points, 3) float64, metres, camera frame.

    """
    t = np.asarray(t, dtype=np.float64)
    b = len(t)
    k, m = config.num_occluders, config.occluder_points
    if k * m == 0:
        return np.zeros((b, 0, 3))
    h_near = 2.0 * math.tan(math.radians(config.fov_deg / 2.0)) * config.z_near
    w_near = h_near * config.aspect
    tz = t[:, 2:3]  # (B, 1)
    centre = np.stack([
        rng.normal(0.0, w_near / 10.0, (b, k)),
        rng.normal(0.0, h_near / 10.0, (b, k)),
        rng.normal((config.z_near + tz) / 2.0, np.abs(tz - config.z_near) / 6.0 + 1e-9,
                   (b, k)),
    ], axis=-1)  # (B, k, 3)
    blobs = centre[:, :, None, :] + rng.normal(0.0, config.occluder_sigma, (b, k, m, 3))
    blobs[..., 2] = np.maximum(blobs[..., 2], 1e-3)  # keep blobs in front of the camera
    return blobs.reshape(b, k * m, 3)


def sample_indices(mask, count, rng):
    """Pick ``count`` indices of True entries per row; with replacement when too few.

    Args:
        mask: (B, N) bool, each row with at least one True.
        count: indices per row.
        rng: numpy.random.Generator.

    Returns:
        (B, count) int64 column indices.

    """
    mask = np.asarray(mask, dtype=bool)
    n_true = mask.sum(1)  # (B,)
    if np.any(n_true == 0):
        raise ValueError('every row of mask needs at least one True entry')
    # Random keys, True entries first: the first `count` columns of the sort are a
    # uniform sample without replacement where a row has enough points.
    keys = np.where(mask, rng.random(mask.shape), 2.0)
    order = np.argsort(keys, axis=1)  # (B, N), True entries first in random order
    fill = rng.integers(0, np.iinfo(np.int64).max, size=(len(mask), count)) % n_true[:, None]
    picked = np.take_along_axis(order, fill, 1)  # uniform with replacement
    if mask.shape[1] >= count:
        cols = np.arange(count)[None, :]
        picked = np.where(cols < n_true[:, None], order[:, :count], picked)
    idx = picked
    return idx.astype(np.int64)


class Synthesizer:
    """Batched on-line synthesis from a fixed set of object models."""

    def __init__(self, model_points, config=SynthesisConfig()):
        """Store the models.

        Args:
            model_points: (C, N, 3) float, metres, object frame, one row per class.
            config: SynthesisConfig.

        """
        model_points = np.asarray(model_points, dtype=np.float64)
        if model_points.ndim != 3 or model_points.shape[2] != 3:
            raise ValueError(f'model_points must have shape (C, N, 3), got '
                             f'{model_points.shape}')
        if not isinstance(config, SynthesisConfig):
            raise TypeError('config must be a SynthesisConfig')
        self.model_points = model_points
        self.config = config

    @property
    def num_classes(self):
        """Number of classes C."""
        return self.model_points.shape[0]

    def _check(self, class_ids, R, t):
        class_ids = np.asarray(class_ids, dtype=np.int64)
        R = np.asarray(R, dtype=np.float64)
        t = np.asarray(t, dtype=np.float64)
        b = len(class_ids)
        if class_ids.ndim != 1 or b == 0:
            raise ValueError(f'class_ids must have shape (B,) with B > 0, got {class_ids.shape}')
        if class_ids.min() < 0 or class_ids.max() >= self.num_classes:
            raise ValueError(f'class ids must be in 0..{self.num_classes - 1}')
        if R.shape != (b, 3, 3):
            raise ValueError(f'R must have shape ({b}, 3, 3), got {R.shape}')
        if t.shape != (b, 3):
            raise ValueError(f't must have shape ({b}, 3), got {t.shape}')
        if np.any(t[:, 2] <= 0):
            raise ValueError('every object must be in front of the camera (t_z > 0)')
        return class_ids, R, t

    def synthesize(self, class_ids, R, t, rng):
        """Synthesise one training batch.

        Args:
            class_ids: (B,) int class indices.
            R: (B, 3, 3) float rotations, object to camera.
            t: (B, 3) float translations, metres.
            rng: numpy.random.Generator.

        Returns:
            SyntheticBatch.

        """
        if not isinstance(rng, np.random.Generator):
            raise TypeError('rng must be a numpy.random.Generator')
        class_ids, R, t = self._check(class_ids, R, t)
        cfg = self.config
        posed = np.einsum('bij,bnj->bni', R, self.model_points[class_ids]) + t[:, None, :]
        occluders = draw_occluders(t, cfg, rng)
        vis_clean, vis_occ, _ = hpr_with_occluders(posed, occluders, cfg.hpr_gamma,
                                                   cfg.parallel)
        too_few = vis_occ.sum(1) < max(cfg.min_visible, 1)  # (B,)
        vis_occ[too_few] = vis_clean[too_few]
        b = len(class_ids)
        rows = np.arange(b)[:, None]
        idx = sample_indices(vis_occ, cfg.n_points, rng)
        observed = posed[rows, idx] + rng.normal(0.0, cfg.noise_sigma, (b, cfg.n_points, 3))
        inputs, mean = encode_segments(observed, class_ids, self.num_classes)
        target = posed[rows, sample_indices(vis_clean, cfg.n_target, rng)] - mean[:, None]
        return SyntheticBatch(inputs, mean.astype(np.float32), target.astype(np.float32),
                              class_ids, R.astype(np.float32), t.astype(np.float32),
                              observed.astype(np.float32), vis_occ.sum(1).astype(np.int64))


def encode_segments(points, class_ids, num_classes):
    """Build network inputs from observed segments (training and inference alike).

    Args:
        points: (B, n, 3) float, metres, camera frame (already resampled to n).
        class_ids: (B,) int class indices.
        num_classes: C.

    Returns:
        inputs: (B, n, 3 + C) float32, points minus their mean and the one-hot class.
        mean: (B, 3) float64, metres: the segment means mu.

    """
    points = np.asarray(points, dtype=np.float64)
    class_ids = np.asarray(class_ids, dtype=np.int64).reshape(-1)
    if points.ndim != 3 or points.shape[2] != 3 or points.shape[1] == 0:
        raise ValueError(f'points must have shape (B, n, 3) with n > 0, got {points.shape}')
    if len(class_ids) != len(points):
        raise ValueError(f'{len(class_ids)} class ids for {len(points)} segments')
    if len(class_ids) and (class_ids.min() < 0 or class_ids.max() >= num_classes):
        raise ValueError(f'class ids must be in 0..{num_classes - 1}, got {class_ids}')
    mean = points.mean(1)  # (B, 3)
    onehot = np.zeros(points.shape[:2] + (num_classes,), dtype=np.float32)
    onehot[np.arange(len(points)), :, class_ids] = 1.0
    centred = (points - mean[:, None, :]).astype(np.float32)
    return np.concatenate([centred, onehot], -1), mean
