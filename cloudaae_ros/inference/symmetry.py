# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Symmetry twins of a pose: the poses that show the same surface, and the one nearest another.

A class's discrete symmetries ``x -> S_k x + s_k`` and its continuous one (a turn by any
angle about an axis through a point, BOP ``models_info.json`` form) map the model onto
itself, so the pose ``(R S_k, t + R s_k)`` (and its turns about the axis) shows the same
surface as ``(R, t)``. A tracker reports the twin nearest the previous estimate, so the
reported object frame does not jump between twins that depth cannot tell apart.
"""

import numpy as np

from cloudaae_ros.geometry.rotations import axis_angle_to_matrix, geodesic_angle


class SymmetryTwins:
    """The symmetry group of one class (discrete transforms times the continuous axis)."""

    def __init__(self, rotations, offsets, axis=None, axis_offset=None):
        """Keep the symmetry transforms.

        Args:
            rotations: (K, 3, 3) float, discrete symmetry rotations, the identity first.
            offsets: (K, 3) float, metres, their translations (zeros first).
            axis: (3,) float unit axis of the continuous symmetry (object frame) or None.
            axis_offset: (3,) float, metres, a point on that axis (object frame) or None.

        """
        self.rotations = np.asarray(rotations, dtype=np.float64).reshape(-1, 3, 3)
        self.offsets = np.asarray(offsets, dtype=np.float64).reshape(-1, 3)
        if len(self.rotations) != len(self.offsets) or len(self.rotations) < 1:
            raise ValueError(f'rotations {self.rotations.shape} and offsets '
                             f'{self.offsets.shape} must have the same K >= 1 rows')
        self.axis = None if axis is None else np.asarray(axis, np.float64) / np.linalg.norm(axis)
        self.axis_offset = np.zeros(3) if axis_offset is None else \
            np.asarray(axis_offset, np.float64)

    @staticmethod
    def of_class(info):
        """Return the twins of a data.object_models.ClassInfo (offsets in metres)."""
        cont = info.symmetries_continuous
        return SymmetryTwins(info.symmetry_rotations(), info.symmetry_offsets(),
                             info.symmetry_axis(),
                             np.asarray(cont[0]['offset'], np.float64) / 1e3 if cont else None)

    @property
    def trivial(self):
        """True when the class has no symmetry (the identity alone)."""
        return len(self.rotations) == 1 and self.axis is None

    def nearest(self, R, t, R_ref):
        """The twin of ``(R, t)`` whose rotation is nearest ``R_ref``.

        Args:
            R: (3, 3) float rotation, object to camera.
            t: (3,) float translation, metres.
            R_ref: (3, 3) float reference rotation (e.g. the previous estimate).

        Returns:
            (R_twin (3, 3) float64, t_twin (3,) float64 metres): the same surface as
            ``(R, t)``, with the smallest rotation angle to ``R_ref``.

        """
        R, t, R_ref = (np.asarray(a, np.float64) for a in (R, t, R_ref))
        best, best_angle = (R, t), np.inf
        for S, s in zip(self.rotations, self.offsets):
            R_k, t_k = R @ S, t + R @ s
            if self.axis is not None:
                turn = _best_turn(R_k, R_ref, self.axis)  # (3, 3)
                t_k = t_k + R_k @ (self.axis_offset - turn @ self.axis_offset)
                R_k = R_k @ turn
            angle = geodesic_angle(R_k, R_ref)
            if angle < best_angle:
                best, best_angle = (R_k, t_k), angle
        return best


def _best_turn(R, R_ref, axis):
    """The turn about ``axis`` (object frame) taking ``R`` nearest ``R_ref``: (3, 3) float64."""
    Q = R.T @ R_ref  # (3, 3): R_ref in the object frame of R
    cross = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]],
                      [-axis[1], axis[0], 0.0]])
    a_q_a = axis @ Q @ axis
    theta = np.arctan2(np.sum(cross * Q), np.trace(Q) - a_q_a)  # maximises tr(Rot^T Q)
    return axis_angle_to_matrix(theta * axis)
