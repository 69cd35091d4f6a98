# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Training losses (SPEC section 3): Chamfer, geodesic rotation, L2 translation."""

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree
import torch

from cloudaae_ros.geometry.rotations import axis_angle_to_matrix

_CLAMP = 1.0 - 1e-6


@dataclass(frozen=True)
class LossConfig:
    """Loss weights and variant.

    Attributes:
        w_chamfer: weight of the Chamfer term (paper 1000).
        w_translation: weight of the translation term (paper 10).
        w_rotation: weight of the rotation term (paper 1).
        squared_chamfer: use squared distances (reference) instead of Euclidean (paper).

    """

    w_chamfer: float = 1000.0
    w_translation: float = 10.0
    w_rotation: float = 1.0
    squared_chamfer: bool = False


def _check_clouds(a, b):
    if a.ndim != 3 or b.ndim != 3 or a.shape[2] != 3 or b.shape[2] != 3 \
            or a.shape[0] != b.shape[0]:
        raise ValueError(f'clouds must be (B, N, 3) and (B, M, 3), got {tuple(a.shape)} and '
                         f'{tuple(b.shape)}')


def nearest_indices(query, ref):
    """Index of the nearest ``ref`` point for every ``query`` point (no gradient).

    Exact on both paths: a k-d tree per sample on the CPU, a dense distance matrix on CUDA.

    Args:
        query: (B, N, 3) float, metres.
        ref: (B, M, 3) float, metres.

    Returns:
        (B, N) int64 indices into M, on the device of ``query``.

    """
    _check_clouds(query, ref)
    with torch.no_grad():
        if query.is_cuda:
            return torch.cdist(query, ref).argmin(2)
        q = query.detach().cpu().numpy()
        r = ref.detach().cpu().numpy()
        idx = np.empty(q.shape[:2], dtype=np.int64)
        for i in range(len(q)):
            idx[i] = cKDTree(r[i]).query(q[i], workers=-1)[1]
        return torch.from_numpy(idx)


def chamfer_distance(a, b, squared=False):
    """Symmetric Chamfer distance: mean nearest-neighbour distance both ways.

    Args:
        a: (B, N, 3) float, metres.
        b: (B, M, 3) float, metres.
        squared: average squared distances instead of distances.

    Returns:
        (B,) float: ``mean_i min_j d(a_i, b_j) + mean_j min_i d(a_i, b_j)``.

    """
    _check_clouds(a, b)
    nn_ab = nearest_indices(a, b)  # (B, N)
    nn_ba = nearest_indices(b, a)  # (B, M)
    ab = ((a - torch.gather(b, 1, nn_ab[..., None].expand_as(a))) ** 2).sum(-1)  # (B, N)
    ba = ((b - torch.gather(a, 1, nn_ba[..., None].expand_as(b))) ** 2).sum(-1)  # (B, M)
    if not squared:
        ab, ba = (ab + 1e-12).sqrt(), (ba + 1e-12).sqrt()
    return ab.mean(1) + ba.mean(1)  # (B,)


def geodesic_loss(R_pred, R_gt):
    """Rotation angle between predictions and targets, radians, clamped arccos.

    Args:
        R_pred: (B, 3, 3) rotation matrices.
        R_gt: (B, 3, 3) rotation matrices.

    Returns:
        (B,) angles in radians; gradients stay finite at 0 and pi.

    """
    if R_pred.shape != R_gt.shape or R_pred.shape[-2:] != (3, 3):
        raise ValueError(f'rotations must both be (B, 3, 3), got {tuple(R_pred.shape)} and '
                         f'{tuple(R_gt.shape)}')
    tr = (R_pred * R_gt).sum((-1, -2))  # trace(R_pred R_gt^T), (B,)
    return torch.arccos(((tr - 1.0) / 2.0).clamp(-_CLAMP, _CLAMP))


def translation_loss(t_pred, t_gt):
    """L2 norm of the translation error, metres: (B, 3), (B, 3) -> (B,)."""
    if t_pred.shape != t_gt.shape or t_pred.shape[-1] != 3:
        raise ValueError(f'translations must both be (B, 3), got {tuple(t_pred.shape)} and '
                         f'{tuple(t_gt.shape)}')
    return (t_pred - t_gt).norm(dim=-1)


def total_loss(outputs, target, R_gt, t_residual_gt, config=LossConfig()):
    """Weighted CloudAAE loss.

    Args:
        outputs: network output dict (``reconstruction``, ``axis_angle``, ``translation``).
        target: (B, n_target, 3) P_vis minus the segment mean, metres.
        R_gt: (B, 3, 3) ground-truth rotations.
        t_residual_gt: (B, 3) ground-truth translation minus the segment mean, metres.
        config: LossConfig.

    Returns:
        (loss scalar, dict of the batch-mean terms as floats: chamfer, rotation, translation).

    """
    cd = chamfer_distance(outputs['reconstruction'], target, config.squared_chamfer).mean()
    rot = geodesic_loss(axis_angle_to_matrix(outputs['axis_angle']), R_gt).mean()
    trans = translation_loss(outputs['translation'], t_residual_gt).mean()
    loss = config.w_chamfer * cd + config.w_translation * trans + config.w_rotation * rot
    terms = {'chamfer': cd.item(), 'rotation': rot.item(), 'translation': trans.item(),
             'total': loss.item()}
    return loss, terms
