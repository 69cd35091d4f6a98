# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Training losses (SPEC section 3): Chamfer, geodesic rotation, L2 translation.

The symmetry-aware rotation loss takes the minimum over an object's symmetries: for a
continuous axis it compares only the axis, for discrete symmetries it takes the smallest
geodesic angle to the listed equivalent rotations. A discrete symmetry ``x -> S x + s``
also moves the origin, so the translation is scored against the matched twin's.
"""

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree
import torch

from cloudaae_ros.geometry.rotations import axis_angle_to_matrix

_CLAMP = 1.0 - 1e-6
ROTATION_LOSSES = ('geodesic', 'symmetric')


@dataclass(frozen=True)
class LossConfig:
    """Loss weights and variant.

    Attributes:
        w_chamfer: weight of the Chamfer term (paper 1000).
        w_translation: weight of the translation term (paper 10).
        w_rotation: weight of the rotation term (paper 1).
        squared_chamfer: use squared distances (reference) instead of Euclidean (paper).
        rotation_loss: ``geodesic`` (paper) or ``symmetric`` (minimum over the class's
            symmetries, see :func:`symmetric_rotation_loss`).

    """

    w_chamfer: float = 1000.0
    w_translation: float = 10.0
    w_rotation: float = 1.0
    squared_chamfer: bool = False
    rotation_loss: str = 'geodesic'

    def __post_init__(self):
        """Validate weights and the variant names."""
        for name in ('w_chamfer', 'w_translation', 'w_rotation'):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not value >= 0:
                raise ValueError(f'loss {name} must be a number >= 0, got {value!r}')
        if not isinstance(self.squared_chamfer, bool):
            raise ValueError(f'loss squared_chamfer must be true or false, got '
                             f'{self.squared_chamfer!r}')
        if self.rotation_loss not in ROTATION_LOSSES:
            raise ValueError(f'loss rotation_loss must be one of {", ".join(ROTATION_LOSSES)}'
                             f', got {self.rotation_loss!r}')


@dataclass(frozen=True)
class SymmetryTensors:
    """Per-class symmetries as tensors for the loss and the rotation error.

    Attributes:
        rotations: (C, K, 3, 3) float: the identity, then the discrete symmetry rotations,
            padded with identities to the largest K.
        axes: (C, 3) float unit continuous-symmetry axes (zeros where none).
        has_axis: (C,) bool, whether the class has a continuous axis.
        offsets: (C, K, 3) float, metres: the translations of the discrete symmetries
            (zeros for the identity and the padding). A continuous axis is taken through
            the model origin (the BOP offset of the YCB-V axes is zero).

    """

    rotations: torch.Tensor
    axes: torch.Tensor
    has_axis: torch.Tensor
    offsets: torch.Tensor

    @classmethod
    def from_table(cls, table, dtype=torch.float32, device='cpu'):
        """Build from a ClassTable (its ``symmetries_*`` columns)."""
        rots = [info.symmetry_rotations() for info in table.classes]
        k = max(len(r) for r in rots)
        stacked = np.tile(np.eye(3), (len(rots), k, 1, 1))  # (C, K, 3, 3)
        offsets = np.zeros((len(rots), k, 3))
        axes = np.zeros((len(rots), 3))
        for i, (info, r) in enumerate(zip(table.classes, rots)):
            stacked[i, :len(r)] = r
            offsets[i, :len(r)] = info.symmetry_offsets()
            axis = info.symmetry_axis()
            if axis is not None:
                axes[i] = axis
        return cls(torch.as_tensor(stacked, dtype=dtype, device=device),
                   torch.as_tensor(axes, dtype=dtype, device=device),
                   torch.as_tensor(np.linalg.norm(axes, axis=1) > 0, device=device),
                   torch.as_tensor(offsets, dtype=dtype, device=device))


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
        workers = torch.get_num_threads()  # the threads PyTorch was given, no more
        for i in range(len(q)):
            idx[i] = cKDTree(r[i]).query(q[i], workers=workers)[1]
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


def symmetric_rotation_loss(R_pred, R_gt, class_ids, symmetries):
    """Rotation error up to the object's symmetries, radians.

    Discrete symmetries: ``min_k angle(R_pred, R_gt S_k)`` over the identity and the listed
    rotations. A continuous axis ``a``: ``min_k angle(R_pred a, R_gt S_k a)``, the axis only.
    A class without symmetries gets the plain geodesic angle.

    Args:
        R_pred: (B, 3, 3) rotation matrices.
        R_gt: (B, 3, 3) rotation matrices (object to camera).
        class_ids: (B,) int64 class indices.
        symmetries: SymmetryTensors of the class table.

    Returns:
        (B,) angles in radians.

    """
    return symmetry_match(R_pred, R_gt, class_ids, symmetries)[0]


def symmetric_translation_target(R_gt, t_gt, class_ids, index, symmetries):
    """Translation of the symmetry twin ``(R_gt S_k, t_gt + R_gt s_k)`` picked by ``index``.

    The twin shows the same surface as the ground truth, so a prediction matched to it
    (:func:`symmetry_match`) is scored against the twin's translation, not ``t_gt``.

    Args:
        R_gt: (B, 3, 3) rotation matrices (object to camera).
        t_gt: (B, 3) translations, metres (any origin: the offset is added).
        class_ids: (B,) int64 class indices.
        index: (B,) int64 symmetry indices, 0 = identity (from :func:`symmetry_match`).
        symmetries: SymmetryTensors of the class table.

    Returns:
        (B, 3) translations, metres.

    """
    if t_gt.shape != R_gt.shape[:1] + (3,) or index.shape != class_ids.shape:
        raise ValueError(f't_gt must be (B, 3) and index (B,) for B = {R_gt.shape[0]}, got '
                         f'{tuple(t_gt.shape)} and {tuple(index.shape)}')
    offset = symmetries.offsets.to(R_gt)[class_ids, index]  # (B, 3)
    return t_gt + (R_gt @ offset[:, :, None])[:, :, 0]


def symmetry_match(R_pred, R_gt, class_ids, symmetries):
    """Closest symmetry-equivalent ground truth: its angle and which symmetry it is.

    Args and the angle as :func:`symmetric_rotation_loss`.

    Returns:
        (angle (B,) radians, index (B,) int64 into the class's symmetries, 0 = identity).

    """
    if R_pred.shape != R_gt.shape or R_pred.shape[-2:] != (3, 3) or R_pred.ndim != 3:
        raise ValueError(f'rotations must both be (B, 3, 3), got {tuple(R_pred.shape)} and '
                         f'{tuple(R_gt.shape)}')
    if class_ids.shape != R_pred.shape[:1]:
        raise ValueError(f'class_ids must be (B,) = {tuple(R_pred.shape[:1])}, got '
                         f'{tuple(class_ids.shape)}')
    if len(class_ids) and (class_ids.min() < 0 or
                           class_ids.max() >= len(symmetries.rotations)):
        raise ValueError(f'class ids must lie in 0..{len(symmetries.rotations) - 1}')
    sym = symmetries.rotations.to(R_gt)[class_ids]  # (B, K, 3, 3)
    equivalent = R_gt[:, None] @ sym  # (B, K, 3, 3)
    tr = (R_pred[:, None] * equivalent).sum((-1, -2))  # (B, K)
    geodesic = torch.arccos(((tr - 1.0) / 2.0).clamp(-_CLAMP, _CLAMP))  # (B, K)
    axis = symmetries.axes.to(R_gt)[class_ids]  # (B, 3)
    pred_axis = (R_pred @ axis[:, :, None])[:, None, :, 0]  # (B, 1, 3)
    gt_axis = (equivalent @ axis[:, None, :, None])[..., 0]  # (B, K, 3)
    axis_angle = torch.arccos((pred_axis * gt_axis).sum(-1).clamp(-_CLAMP, _CLAMP))  # (B, K)
    use_axis = symmetries.has_axis.to(R_gt.device)[class_ids][:, None]  # (B, 1)
    best = torch.where(use_axis, axis_angle, geodesic).min(1)  # (B,)
    return best.values, best.indices


def translation_loss(t_pred, t_gt):
    """L2 norm of the translation error, metres: (B, 3), (B, 3) -> (B,)."""
    if t_pred.shape != t_gt.shape or t_pred.shape[-1] != 3:
        raise ValueError(f'translations must both be (B, 3), got {tuple(t_pred.shape)} and '
                         f'{tuple(t_gt.shape)}')
    return (t_pred - t_gt).norm(dim=-1)


def total_loss(outputs, target, R_gt, t_residual_gt, config=LossConfig(), class_ids=None,
               symmetries=None):
    """Weighted CloudAAE loss.

    Args:
        outputs: network output dict (``reconstruction``, ``translation`` and ``rotation``
            (B, 3, 3) matrices, or only ``axis_angle`` (B, 3) radians).
        target: (B, n_target, 3) P_vis minus the segment mean, metres.
        R_gt: (B, 3, 3) ground-truth rotations.
        t_residual_gt: (B, 3) ground-truth translation minus the segment mean, metres.
        config: LossConfig.
        class_ids: (B,) int64, needed by ``rotation_loss: symmetric``.
        symmetries: SymmetryTensors, needed by ``rotation_loss: symmetric`` (which also
            scores the translation against the matched symmetry twin's,
            :func:`symmetric_translation_target`).

    Returns:
        (loss scalar, dict of the batch-mean terms as floats: chamfer, rotation, translation).

    """
    cd = chamfer_distance(outputs['reconstruction'], target, config.squared_chamfer).mean()
    R_pred = outputs['rotation'] if 'rotation' in outputs \
        else axis_angle_to_matrix(outputs['axis_angle'])
    if config.rotation_loss == 'symmetric':
        if class_ids is None or symmetries is None:
            raise ValueError('rotation_loss symmetric needs class_ids and symmetries')
        rot, index = symmetry_match(R_pred, R_gt, class_ids, symmetries)
        rot = rot.mean()
        t_residual_gt = symmetric_translation_target(R_gt, t_residual_gt, class_ids,
                                                     index, symmetries)
    else:
        rot = geodesic_loss(R_pred, R_gt).mean()
    trans = translation_loss(outputs['translation'], t_residual_gt).mean()
    loss = config.w_chamfer * cd + config.w_translation * trans + config.w_rotation * rot
    terms = {'chamfer': cd.item(), 'rotation': rot.item(), 'translation': trans.item(),
             'total': loss.item()}
    return loss, terms
