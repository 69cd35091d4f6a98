# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Pose verification against the depth frame, batched over hypotheses.

For a posed model the score combines two fractions, both in [0, 1]:

* **explained**: the fraction of the segment's points within ``inlier_distance`` of the
  posed model (computed by the coarse ICP, ``batched_icp.coarse_icp``);
* **consistent**: of the posed model's *visible* surface points (a z-buffer at that pose
  over a grid of cells sized to the object, so the back side does not count) that land
  on valid measured depth, the fraction that agree with the frame: within
  ``depth_tolerance`` of the measured depth and inside the segment's mask. The others
  lie in front of the measured depth (free space that the camera sees through), behind
  the measured surface of the object itself, or on another surface outside the mask.
  Points hidden behind another object's measured surface (outside the mask, behind the
  measured depth) are occlusion, not evidence, and do not count.

``score = explained * consistent``: 1 when the model explains the whole segment and
everything the model shows is seen where it should be; near 0 for a wrong pose.
"""

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F


@dataclass(frozen=True)
class FrameTensors:
    """One frame prepared for verification.

    Attributes:
        depth: (H, W) float32 tensor, metres, 0 where invalid.
        masks: (S, H, W) bool tensor, each segment's mask.
        K: (3, 3) float32 tensor, intrinsics, pixels.

    """

    depth: torch.Tensor
    masks: torch.Tensor
    K: torch.Tensor

    def subset(self, rows):
        """Return the FrameTensors of the segments ``rows`` (list of int), in that order."""
        rows = [int(r) for r in rows]
        if rows == list(range(len(self.masks))):
            return self
        return FrameTensors(self.depth, self.masks[rows], self.K)


def _project(points, K):
    """(..., 3) camera-frame metres -> u, v pixels (...,) and z (...,) metres."""
    z = points[..., 2].clamp_min(1e-6)
    u = K[0, 0] * points[..., 0] / z + K[0, 1] * points[..., 1] / z + K[0, 2]
    v = K[1, 1] * points[..., 1] / z + K[1, 2]
    return u, v, points[..., 2]


def visible_surface(posed, K, extent, cells=24, tolerance=0.01):
    """Which posed model points are on the surface facing the camera (z-buffer).

    Each pose gets its own ``cells`` x ``cells`` grid centred on the middle of its points'
    projection (so a model whose origin is far from its centre, e.g. a CAD model with the
    origin at its base, is still covered), one cell ``extent / cells`` metres wide at the
    points' mean depth, so a point set of a few hundred points fills it; the buffer keeps
    the nearest depth per cell and a 3x3 minimum closes the gaps between points.

    Args:
        posed: (B, M, 3) float tensor, metres, camera frame, posed model points (z > 0).
        K: (3, 3) float tensor, intrinsics, pixels.
        extent: (B,) float tensor, metres, the width the grid spans (about the diameter).
        cells: grid cells per side.
        tolerance: metres behind the nearest depth of its cell a point still counts.

    Returns:
        (B, M) bool tensor, True for visible points.

    """
    B, M, _ = posed.shape
    u, v, z = _project(posed, K)  # (B, M)
    uc = (u.amax(1) + u.amin(1)) / 2  # (B,) pixels: the middle of the projection
    vc = (v.amax(1) + v.amin(1)) / 2  # (B,)
    zc = z.mean(1)  # (B,) metres
    cell_px = (K[0, 0] * extent / (cells * zc.clamp_min(1e-3)))[:, None]  # (B, 1)
    cu = ((u - uc[:, None]) / cell_px + cells / 2).floor().long().clamp(0, cells - 1)
    cv = ((v - vc[:, None]) / cell_px + cells / 2).floor().long().clamp(0, cells - 1)
    flat = cv * cells + cu  # (B, M)
    buf = torch.full((B, cells * cells), float('inf'), dtype=posed.dtype, device=posed.device)
    buf.scatter_reduce_(1, flat, z, reduce='amin')
    buf = -F.max_pool2d(-buf.reshape(B, 1, cells, cells), 3, 1, 1).reshape(B, -1)
    return z <= torch.gather(buf, 1, flat) + tolerance


def consistency(posed, visible, segment_index, frame, depth_tolerance):
    """Fraction of visible posed model points that agree with the measured frame.

    Args:
        posed: (B, M, 3) float tensor, metres, camera frame.
        visible: (B, M) bool tensor from :func:`visible_surface`.
        segment_index: (B,) int64 tensor, the segment (row of ``frame.masks``) of each pose.
        frame: :class:`FrameTensors`.
        depth_tolerance: metres.

    Returns:
        (B,) float tensor in [0, 1] (1 when no visible point lands on valid depth).

    """
    height, width = frame.depth.shape
    u, v, z = _project(posed, frame.K)
    ui, vi = u.round().long(), v.round().long()
    inside = (ui >= 0) & (ui < width) & (vi >= 0) & (vi < height) & visible & (z > 0)
    ui, vi = ui.clamp(0, width - 1), vi.clamp(0, height - 1)
    measured = frame.depth[vi, ui]  # (B, M)
    in_mask = frame.masks[segment_index[:, None], vi, ui]  # (B, M)
    known = inside & (measured > 0)
    dz = z - measured  # > 0: the model point is behind the measured surface
    near = dz.abs() <= depth_tolerance
    agree = known & near & in_mask
    disagree = known & ((dz < -depth_tolerance) | (near & ~in_mask) |
                        (in_mask & (dz > depth_tolerance)))
    n_agree, n_bad = agree.sum(1).to(posed.dtype), disagree.sum(1).to(posed.dtype)  # (B,)
    return torch.where(n_agree + n_bad > 0, n_agree / (n_agree + n_bad).clamp_min(1.0),
                       torch.ones_like(n_agree))


def verify(models, R, t, segment_index, extent, frame, depth_tolerance, cells=24):
    """Consistency of B poses with the frame (see the module docstring).

    Args:
        models: (B, M, 3) float tensor, metres, object frame, model points per pose.
        R: (B, 3, 3) float tensor, rotations, object to camera.
        t: (B, 3) float tensor, metres.
        segment_index: (B,) int64 tensor, row of ``frame.masks`` per pose.
        extent: (B,) float tensor, metres, the z-buffer grid's width (about the diameter).
        frame: :class:`FrameTensors`.
        depth_tolerance: metres, agreement with the measured depth and z-buffer depth.
        cells: z-buffer grid cells per side.

    Returns:
        (B,) float tensor in [0, 1].

    """
    posed = models @ R.transpose(1, 2) + t[:, None]  # (B, M, 3)
    visible = visible_surface(posed, frame.K, extent, cells, depth_tolerance)
    return consistency(posed, visible, segment_index, frame, depth_tolerance)


def explained_fractions(segments, trees, R, t, inlier_distance):
    """Fraction of each segment's points within ``inlier_distance`` of each posed model.

    Exact (k-d tree) over every point, as ``Estimator.score`` computes the final score's.

    Args:
        segments: list of S (M_s, 3) float arrays, metres, camera frame.
        trees: list of S scipy cKDTree of the model points, metres, object frame.
        R: (S, K, 3, 3) float rotations; t: (S, K, 3) float translations, metres.
        inlier_distance: metres.

    Returns:
        (S, K) float64 fractions in [0, 1].

    """
    R, t = np.asarray(R, np.float64), np.asarray(t, np.float64)
    out = np.zeros(R.shape[:2])
    bound = np.nextafter(inlier_distance, np.inf)  # the query's bound is strict
    for s, (points, tree) in enumerate(zip(segments, trees)):
        points = np.asarray(points, np.float64)
        if not len(points):
            continue
        local = np.einsum('kpj,kji->kpi', points[None] - t[s][:, None], R[s])  # R^T (x - t)
        dist, _ = tree.query(local.reshape(-1, 3), distance_upper_bound=bound)
        out[s] = (dist.reshape(len(local), -1) <= inlier_distance).mean(1)
    return out
