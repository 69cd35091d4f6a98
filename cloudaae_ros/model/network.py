# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""The CloudAAE network (SPEC section 2): adapted DGCNN encoder, decoder, pose heads.

EdgeConv applies a shared 1x1 layer to the edge feature ``[q_i, q_j - q_i]``. Since the
layer is linear before batch norm, ``W [q_i; q_j - q_i] = (W_a - W_b) q_i + W_b q_j``: the
fast path multiplies the C_in-channel points once and gathers C_out-channel results, which
is the same function (``edge_conv_naive`` keeps the gather-then-multiply reference).
"""

from dataclasses import asdict, dataclass
import warnings

import torch
from torch import nn

from cloudaae_ros.geometry.rotations import axis_angle_to_matrix


@dataclass(frozen=True)
class NetworkConfig:
    """Architecture knobs; the defaults are the paper's network.

    Attributes:
        num_classes: C, the one-hot size.
        n_points: input points n.
        n_target: reconstructed points (reference 4n).
        k: neighbours per EdgeConv, recomputed in feature space per layer.
        edge_channels: output channels of the EdgeConv layers.
        latent_size: latent code size.
        decoder_hidden: hidden sizes of the decoder.
        head_hidden: hidden sizes of the rotation and translation heads.
        bn_momentum: batch-norm momentum (PyTorch convention).

    """

    num_classes: int = 21
    n_points: int = 256
    n_target: int = 1024
    k: int = 10
    edge_channels: tuple = (64, 64, 64, 128)
    latent_size: int = 1024
    decoder_hidden: tuple = (1024, 1024)
    head_hidden: tuple = (512, 256)
    bn_momentum: float = 0.1

    def __post_init__(self):
        """Validate sizes and normalise list fields to tuples."""
        for name in ('edge_channels', 'decoder_hidden', 'head_hidden'):
            object.__setattr__(self, name, tuple(int(v) for v in getattr(self, name)))
        for name in ('num_classes', 'n_points', 'n_target', 'k', 'latent_size'):
            if int(getattr(self, name)) < 1:
                raise ValueError(f'{name} must be >= 1, got {getattr(self, name)}')
        if self.k > self.n_points:
            raise ValueError(f'k={self.k} exceeds n_points={self.n_points}')
        if not self.edge_channels or min(self.edge_channels) < 1:
            raise ValueError('edge_channels must be non-empty positive sizes')

    def to_dict(self):
        """Return a JSON-serialisable dict."""
        d = asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}

    @classmethod
    def from_dict(cls, data):
        """Build from :meth:`to_dict` output; unknown keys raise ``ValueError``."""
        known = set(cls.__dataclass_fields__)
        extra = set(data) - known
        if extra:
            raise ValueError(f'unknown network config keys: {sorted(extra)}')
        return cls(**data)


def knn_indices(features, k):
    """Indices of the k nearest neighbours in feature space (each point included).

    Args:
        features: (B, N, C) float.
        k: neighbours.

    Returns:
        (B, N, k) int64 indices into N.

    """
    sq = (features * features).sum(-1)  # (B, N)
    d2 = sq[:, :, None] - 2.0 * features @ features.transpose(1, 2) + sq[:, None, :]
    return d2.topk(k, dim=-1, largest=False).indices


class _GatherRows(torch.autograd.Function):
    """``values[idx]`` whose backward is a CSR sparse product instead of a scatter-add.

    The scatter-add (``index_put`` with accumulation) that autograd uses for a gather is
    serial on the CPU; summing the edge gradients into their source rows as ``A @ grad``
    with a sparse (rows x edges) matrix ``A`` gives the same sums several times faster.
    """

    @staticmethod
    def forward(ctx, values, idx):
        ctx.save_for_backward(idx)
        ctx.rows = values.shape[0]
        return values.index_select(0, idx)

    @staticmethod
    def backward(ctx, grad):
        (idx,) = ctx.saved_tensors
        order = torch.argsort(idx, stable=True)
        crow = torch.zeros(ctx.rows + 1, dtype=torch.int64, device=idx.device)
        crow[1:] = torch.cumsum(torch.bincount(idx, minlength=ctx.rows), 0)
        with warnings.catch_warnings():  # CSR support is flagged beta; the product is exact
            warnings.simplefilter('ignore', UserWarning)
            a = torch.sparse_csr_tensor(crow, order, torch.ones_like(order, dtype=grad.dtype),
                                        (ctx.rows, idx.shape[0]))
            return a @ grad.contiguous(), None


def _gather(values, idx):
    """Gather neighbours: values (B, N, C), idx (B, N, k) -> (B, N, k, C)."""
    b, n, k = idx.shape
    flat = (idx + torch.arange(b, device=idx.device)[:, None, None] * values.shape[1])
    rows = values.reshape(b * values.shape[1], -1)
    if rows.requires_grad and not rows.is_cuda:
        out = _GatherRows.apply(rows, flat.reshape(-1))
    else:
        out = rows[flat.reshape(-1)]
    return out.reshape(b, n, k, -1)


class EdgeConv(nn.Module):
    """EdgeConv with a mean over neighbours: linear + batch norm + ReLU per edge."""

    def __init__(self, c_in, c_out, k, bn_momentum=0.1):
        """Create the shared edge layer ``2 c_in -> c_out``."""
        super().__init__()
        self.k = k
        self.linear = nn.Linear(2 * c_in, c_out, bias=False)
        self.bn = nn.BatchNorm1d(c_out, momentum=bn_momentum)

    def forward(self, x):
        """Apply the layer.

        Args:
            x: (B, N, C_in) point features.

        Returns:
            (B, N, C_out) features, mean over the k feature-space neighbours.

        """
        b, n, c_in = x.shape
        idx = knn_indices(x.detach(), self.k)  # (B, N, k)
        w_a, w_b = self.linear.weight[:, :c_in], self.linear.weight[:, c_in:]
        centre = x @ (w_a - w_b).t()  # (B, N, C_out)
        neigh = _gather(x @ w_b.t(), idx)  # (B, N, k, C_out)
        edge = neigh + centre[:, :, None, :]
        edge = self.bn(edge.reshape(-1, edge.shape[-1])).reshape(edge.shape)
        return torch.relu(edge).sum(2) * (1.0 / self.k)  # mean over neighbours, (B, N, C_out)


def _mlp(sizes, last_plain, momentum):
    """FC stack; batch norm + ReLU after every layer except a plain output layer."""
    layers = []
    for i in range(len(sizes) - 1):
        plain = last_plain and i == len(sizes) - 2
        layers.append(nn.Linear(sizes[i], sizes[i + 1], bias=plain))
        if not plain:
            layers += [nn.BatchNorm1d(sizes[i + 1], momentum=momentum), nn.ReLU()]
    return nn.Sequential(*layers)


class CloudAAE(nn.Module):
    """Encoder (EdgeConv x4 -> 1024 shared MLP -> mean pool), decoder, pose heads."""

    def __init__(self, config=NetworkConfig()):
        """Build the network from a NetworkConfig."""
        super().__init__()
        if not isinstance(config, NetworkConfig):
            raise TypeError('config must be a NetworkConfig')
        self.config = config
        c_in = 3 + config.num_classes
        chans = (c_in,) + config.edge_channels
        self.edges = nn.ModuleList(
            EdgeConv(chans[i], chans[i + 1], config.k, config.bn_momentum)
            for i in range(len(config.edge_channels)))
        self.point_mlp = nn.Linear(sum(config.edge_channels), config.latent_size, bias=False)
        self.point_bn = nn.BatchNorm1d(config.latent_size, momentum=config.bn_momentum)
        m = config.bn_momentum
        self.decoder = _mlp((config.latent_size,) + config.decoder_hidden
                            + (config.n_target * 3,), True, m)
        self.rotation_head = _mlp((config.latent_size,) + config.head_hidden + (3,), True, m)
        self.translation_head = _mlp((config.latent_size,) + config.head_hidden + (3,),
                                     True, m)

    def encode(self, x):
        """Latent code of a batch of segments.

        Args:
            x: (B, n, 3 + C) float32: centred points (metres) and one-hot class.

        Returns:
            (B, latent_size) float32.

        """
        if x.ndim != 3 or x.shape[2] != 3 + self.config.num_classes:
            raise ValueError(f'input must have shape (B, n, {3 + self.config.num_classes}), '
                             f'got {tuple(x.shape)}')
        if x.shape[1] < self.config.k:
            raise ValueError(f'need at least k={self.config.k} points, got {x.shape[1]}')
        feats = []
        h = x
        for layer in self.edges:
            h = layer(h)
            feats.append(h)
        h = self.point_mlp(torch.cat(feats, -1))  # (B, n, latent)
        h = self.point_bn(h.reshape(-1, h.shape[-1])).reshape(h.shape)
        return torch.relu(h).mean(1)  # (B, latent)

    def forward(self, x):
        """Run encoder, decoder and heads.

        Args:
            x: (B, n, 3 + C) float32 network input.

        Returns:
            dict with ``latent`` (B, L), ``reconstruction`` (B, n_target, 3) metres
            relative to the segment mean, ``axis_angle`` (B, 3) radians and
            ``translation`` (B, 3) metres relative to the segment mean.

        """
        z = self.encode(x)
        recon = self.decoder(z).reshape(-1, self.config.n_target, 3)
        return {'latent': z, 'reconstruction': recon,
                'axis_angle': self.rotation_head(z), 'translation': self.translation_head(z)}

    def predict_pose(self, x):
        """Pose heads only (no decoder): what inference needs.

        Args:
            x: (B, n, 3 + C) float32 network input.

        Returns:
            (axis_angle (B, 3) radians, translation (B, 3) metres relative to the mean).

        """
        z = self.encode(x)
        return self.rotation_head(z), self.translation_head(z)

    def predict_pose_matrix(self, x):
        """Pose heads only, the rotation as a matrix: what the estimator calls.

        Args:
            x: (B, n, 3 + C) float32 network input.

        Returns:
            (R (B, 3, 3) float64 rotation, translation (B, 3) metres relative to the mean).

        """
        axis_angle, translation = self.predict_pose(x)
        return axis_angle_to_matrix(axis_angle.double()), translation
