# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Pose distributions for synthesis: a pose file, or a KDE fitted to a few poses."""

from dataclasses import dataclass
import math
from pathlib import Path

import numpy as np

from cloudaae_ros.geometry.rotations import axis_angle_to_matrix


@dataclass(frozen=True)
class Frustum:
    """Camera view volume used to keep drawn poses in view.

    Attributes:
        fov_x_deg: horizontal field of view, degrees.
        fov_y_deg: vertical field of view, degrees.
        z_min: nearest translation depth, metres.
        z_max: farthest translation depth, metres.

    """

    fov_x_deg: float = 58.0
    fov_y_deg: float = 45.0
    z_min: float = 0.25
    z_max: float = 2.0

    def contains(self, t):
        """Return (B,) bool: which translations ``t`` (B, 3, metres) lie in the frustum."""
        t = np.asarray(t, dtype=np.float64)
        z = t[:, 2]
        ok = (z >= self.z_min) & (z <= self.z_max)
        ok &= np.abs(t[:, 0]) <= z * math.tan(math.radians(self.fov_x_deg / 2))
        ok &= np.abs(t[:, 1]) <= z * math.tan(math.radians(self.fov_y_deg / 2))
        return ok


def _check_poses(class_id, axis_angle, translation):
    class_id = np.asarray(class_id, dtype=np.int64).reshape(-1)
    axis_angle = np.asarray(axis_angle, dtype=np.float64)
    translation = np.asarray(translation, dtype=np.float64)
    n = len(class_id)
    if n == 0:
        raise ValueError('pose set is empty')
    if axis_angle.shape != (n, 3) or translation.shape != (n, 3):
        raise ValueError(f'axis_angle and translation must be ({n}, 3), got '
                         f'{axis_angle.shape} and {translation.shape}')
    if not (np.all(np.isfinite(axis_angle)) and np.all(np.isfinite(translation))):
        raise ValueError('poses must be finite')
    return class_id, axis_angle, translation


class FilePoseSource:
    """Draw poses uniformly from a pose file such as ``train_poses.npz``."""

    def __init__(self, class_id, axis_angle, translation):
        """Store poses.

        Args:
            class_id: (P,) int class of each pose.
            axis_angle: (P, 3) rotation vectors, radians, object to camera.
            translation: (P, 3) metres.

        """
        self.class_id, self.axis_angle, self.translation = _check_poses(
            class_id, axis_angle, translation)

    @classmethod
    def from_file(cls, path):
        """Load an ``.npz`` with ``class_id``, ``axis_angle`` and ``translation`` arrays."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f'pose file not found: {path}')
        with np.load(path) as data:
            missing = [k for k in ('class_id', 'axis_angle', 'translation') if k not in data]
            if missing:
                raise ValueError(f'pose file {path} lacks array {", ".join(missing)}')
            return cls(data['class_id'], data['axis_angle'], data['translation'])

    def draw(self, count, rng, class_ids=None):
        """Draw ``count`` poses.

        Args:
            count: number of poses.
            rng: numpy.random.Generator.
            class_ids: optional (count,) int: draw a pose of each given class.

        Returns:
            class_ids (count,) int64, R (count, 3, 3) float64, t (count, 3) float64 metres.

        """
        if not isinstance(rng, np.random.Generator):
            raise TypeError('rng must be a numpy.random.Generator')
        if class_ids is None:
            rows = rng.integers(0, len(self.class_id), int(count))
        else:
            rows = self._rows_of(np.asarray(class_ids, dtype=np.int64), rng)
        return (self.class_id[rows], axis_angle_to_matrix(self.axis_angle[rows]),
                self.translation[rows].copy())

    def _rows_of(self, class_ids, rng):
        rows = np.empty(len(class_ids), dtype=np.int64)
        for c in np.unique(class_ids):
            pool = np.flatnonzero(self.class_id == c)
            if len(pool) == 0:
                raise ValueError(f'pose source has no pose of class {c}')
            sel = class_ids == c
            rows[sel] = pool[rng.integers(0, len(pool), sel.sum())]
        return rows


class KdePoseSource:
    """Kernel density estimate over a few poses per class (the paper's LineMOD scheme).

    Translations: Gaussian kernel with Scott's-rule bandwidth per class. Rotations: a
    training rotation composed with a random rotation whose axis-angle is Gaussian with
    ``rotation_bandwidth`` radians. Draws outside the frustum are rejected and redrawn.
    """

    def __init__(self, class_id, axis_angle, translation, frustum=Frustum(),
                 rotation_bandwidth=0.15):
        """Fit the estimate.

        Args:
            class_id: (P,) int.
            axis_angle: (P, 3) radians.
            translation: (P, 3) metres.
            frustum: Frustum that every draw must lie in.
            rotation_bandwidth: std of the rotation kernel, radians.

        """
        self.class_id, self.axis_angle, self.translation = _check_poses(
            class_id, axis_angle, translation)
        if not rotation_bandwidth >= 0:
            raise ValueError('rotation_bandwidth must be >= 0')
        self.frustum = frustum
        self.rotation_bandwidth = float(rotation_bandwidth)
        self._base = FilePoseSource(self.class_id, self.axis_angle, self.translation)
        self.bandwidth = {}
        for c in np.unique(self.class_id):
            t = self.translation[self.class_id == c]
            scott = len(t) ** (-1.0 / 7.0)  # Scott's rule, d = 3
            std = t.std(0) if len(t) > 1 else np.full(3, 0.02)
            self.bandwidth[int(c)] = np.maximum(std * scott, 1e-4)  # (3,) metres

    def draw(self, count, rng, class_ids=None, max_tries=100):
        """Draw poses; same contract as :meth:`FilePoseSource.draw`."""
        if not isinstance(rng, np.random.Generator):
            raise TypeError('rng must be a numpy.random.Generator')
        base = self._base
        cls_out, r_out, t_out = base.draw(count, rng, class_ids)  # classes; poses redrawn
        todo = np.ones(len(cls_out), dtype=bool)
        for _ in range(max_tries):
            idx = np.flatnonzero(todo)
            if len(idx) == 0:
                break
            _, r0, t0 = base.draw(len(idx), rng, cls_out[idx])
            bw = np.stack([self.bandwidth[int(c)] for c in cls_out[idx]])
            t_new = t0 + rng.normal(size=t0.shape) * bw
            noise = axis_angle_to_matrix(rng.normal(0, self.rotation_bandwidth, (len(idx), 3)))
            r_out[idx] = noise @ r0
            t_out[idx] = t_new
            todo[idx] = ~self.frustum.contains(t_new)
        if todo.any():
            raise ValueError(f'could not draw {todo.sum()} poses inside the frustum; '
                             'are the fitted poses in view?')
        return cls_out, r_out, t_out
