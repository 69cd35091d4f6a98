# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""The CloudAAE network (SPEC section 2): adapted DGCNN encoder, decoder, pose heads.

EdgeConv applies a shared 1x1 layer to the edge feature ``[q_i, q_j - q_i]``. Since the
layer is linear before batch norm, ``W [q_i; q_j - q_i] = (W_a - W_b) q_i + W_b q_j``: the
fast path multiplies the C_in-channel points once and gathers C_out-channel results, which
is the same function (``edge_conv_naive`` keeps the gather-then-multiply reference). On
the CPU the batch norm, ReLU and neighbour mean of the edges run as one operation
(``model/fused_ops.py``) that keeps no edge tensor for the backward pass.
"""

from dataclasses import asdict, dataclass

import torch
from torch import nn

from cloudaae_ros.geometry.rotations import axis_angle_to_matrix, matrix_to_axis_angle
from cloudaae_ros.model.kernels import k_nearest
from cloudaae_ros.model.fused_ops import edge_bn_relu_mean, pool_bn_relu_mean

ROTATIONS = ('axis_angle', '6d')
_ROTATION_SIZE = {'axis_angle': 3, '6d': 6}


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
        rotation: rotation output, ``axis_angle`` (paper, 3 values) or ``6d`` (Zhou et
            al. 2019: two columns, Gram-Schmidt).
        class_heads: one output layer per class of the rotation and translation heads,
            selected by the class id of the input's one-hot (the hidden layers are shared);
            False: the paper's one shared output.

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
    rotation: str = 'axis_angle'
    class_heads: bool = False

    def __post_init__(self):
        """Validate sizes and normalise list fields to tuples."""
        if self.rotation not in ROTATIONS:
            raise ValueError(f'network rotation must be one of {", ".join(ROTATIONS)}, got '
                             f'{self.rotation!r}')
        if not isinstance(self.class_heads, bool):
            raise ValueError(f'network class_heads must be true or false, got '
                             f'{self.class_heads!r}')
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
    return k_nearest(features, k).to(features.device)


def _gather(values, idx):
    """Gather neighbours: values (B, N, C), idx (B, N, k) -> (B, N, k, C)."""
    b, n, k = idx.shape
    flat = (idx + torch.arange(b, device=idx.device)[:, None, None] * values.shape[1])
    rows = values.reshape(b * values.shape[1], -1)
    return rows[flat.reshape(-1)].reshape(b, n, k, -1)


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
        if x.device.type == 'cpu':  # the fused CPU path: no (B, N, k, C_out) tensor kept
            flat = idx + torch.arange(b, device=idx.device)[:, None, None] * n
            rows = b * n
            out = edge_bn_relu_mean((x @ w_b.t()).reshape(rows, -1),
                                    centre.reshape(rows, -1), flat.reshape(rows, -1), self.bn)
            return out.reshape(b, n, -1)
        neigh = _gather(x @ w_b.t(), idx)  # (B, N, k, C_out)
        edge = neigh + centre[:, :, None, :]
        edge = self.bn(edge.reshape(-1, edge.shape[-1])).reshape(edge.shape)
        return torch.relu(edge).sum(2) * (1.0 / self.k)  # mean over neighbours, (B, N, C_out)


def six_d_to_matrix(six):
    """Continuous 6D rotation representation to matrices (Zhou et al. 2019).

    Gram-Schmidt on the two predicted columns; the third is their cross product.

    Args:
        six: (B, 6) float: first column (0:3) and second column (3:6), unnormalised.

    Returns:
        (B, 3, 3) rotation matrices, same dtype, columns ``b1, b2, b1 x b2``.

    """
    if six.ndim != 2 or six.shape[1] != 6:
        raise ValueError(f'6D rotations must be (B, 6), got {tuple(six.shape)}')
    a1, a2 = six[:, :3], six[:, 3:]
    b1 = a1 / a1.norm(dim=1, keepdim=True).clamp_min(1e-8)
    a2 = a2 - (b1 * a2).sum(1, keepdim=True) * b1
    b2 = a2 / a2.norm(dim=1, keepdim=True).clamp_min(1e-8)
    return torch.stack((b1, b2, torch.cross(b1, b2, dim=1)), dim=2)


class ClassOutput(nn.Module):
    """One linear output per class, selected by class id: (B, F), (B,) -> (B, D)."""

    def __init__(self, c_in, c_out, num_classes):
        """Create ``num_classes`` stacked ``c_in -> c_out`` layers with biases."""
        super().__init__()
        self.c_out = c_out
        self.linear = nn.Linear(c_in, c_out * num_classes)

    def forward(self, h, class_ids):
        """Apply the layer of each sample's class.

        Args:
            h: (B, F) features.
            class_ids: (B,) int64 class indices.

        Returns:
            (B, c_out): rows ``class_id * c_out .. (class_id + 1) * c_out`` of the layer.

        """
        w = self.linear.weight.view(-1, self.c_out, h.shape[1])[class_ids]  # (B, D, F)
        b = self.linear.bias.view(-1, self.c_out)[class_ids]  # (B, D)
        return torch.einsum('bdf,bf->bd', w, h) + b


class PoseHead(nn.Module):
    """Hidden FC layers shared by all classes, then a shared or a per-class output."""

    def __init__(self, sizes, c_out, num_classes, class_heads, momentum):
        """Build ``sizes`` hidden layers (batch norm + ReLU) and the output layer."""
        super().__init__()
        self.hidden = _mlp(sizes, False, momentum)
        self.class_heads = class_heads
        self.out = ClassOutput(sizes[-1], c_out, num_classes) if class_heads \
            else nn.Linear(sizes[-1], c_out)

    def forward(self, z, class_ids):
        """Head output: (B, L) latent, (B,) class ids -> (B, c_out)."""
        h = self.hidden(z)
        return self.out(h, class_ids) if self.class_heads else self.out(h)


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
        # bfloat16 for the shared point layer (fp32 accumulation; the trainer's precision
        # setting turns it on): a run-time choice, not part of the architecture.
        self.bf16_point_mlp = False
        m = config.bn_momentum
        self.decoder = _mlp((config.latent_size,) + config.decoder_hidden
                            + (config.n_target * 3,), True, m)
        hidden = (config.latent_size,) + config.head_hidden
        if config.class_heads:
            self.rotation_head = PoseHead(hidden, _ROTATION_SIZE[config.rotation],
                                          config.num_classes, True, m)
            self.translation_head = PoseHead(hidden, 3, config.num_classes, True, m)
        else:  # the paper's layout (and parameter names of old checkpoints)
            self.rotation_head = _mlp(hidden + (_ROTATION_SIZE[config.rotation],), True, m)
            self.translation_head = _mlp(hidden + (3,), True, m)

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
        h = torch.cat(feats, -1)  # (B, n, sum of edge channels)
        if self.bf16_point_mlp and h.device.type == 'cpu':  # the dominant product, in bfloat16
            h = (h.bfloat16() @ self.point_mlp.weight.bfloat16().t()).float()
        else:
            h = self.point_mlp(h)  # (B, n, latent)
        if h.device.type == 'cpu':  # batch norm, ReLU and the mean over points as one CPU pass
            return pool_bn_relu_mean(h, self.point_bn)  # (B, latent)
        h = self.point_bn(h.reshape(-1, h.shape[-1])).reshape(h.shape)
        return torch.relu(h).mean(1)  # (B, latent)

    def _heads(self, z, x):
        """Raw rotation output (B, 3 or 6) and translation (B, 3) from the latent."""
        if not self.config.class_heads:
            return self.rotation_head(z), self.translation_head(z)
        class_ids = x[:, 0, 3:].argmax(1)  # (B,): the one-hot is the same on every point
        return self.rotation_head(z, class_ids), self.translation_head(z, class_ids)

    def _to_matrix(self, raw):
        """Rotation output (B, 3 or 6) to (B, 3, 3) matrices of the same dtype."""
        if self.config.rotation == '6d':
            return six_d_to_matrix(raw)
        return axis_angle_to_matrix(raw)

    def forward(self, x):
        """Run encoder, decoder and heads.

        Args:
            x: (B, n, 3 + C) float32 network input.

        Returns:
            dict with ``latent`` (B, L), ``reconstruction`` (B, n_target, 3) metres
            relative to the segment mean, ``rotation`` (B, 3, 3) matrices, the raw
            ``rotation_output`` (B, 3) axis-angle radians or (B, 6) 6D (also as
            ``axis_angle`` for the axis-angle network), and ``translation`` (B, 3) metres
            relative to the segment mean.

        """
        z = self.encode(x)
        recon = self.decoder(z).reshape(-1, self.config.n_target, 3)
        raw, translation = self._heads(z, x)
        out = {'latent': z, 'reconstruction': recon, 'rotation_output': raw,
               'rotation': self._to_matrix(raw), 'translation': translation}
        if self.config.rotation == 'axis_angle':
            out['axis_angle'] = raw
        return out

    def predict_pose(self, x):
        """Pose heads only (no decoder), the rotation as axis-angle.

        Args:
            x: (B, n, 3 + C) float32 network input.

        Returns:
            (axis_angle (B, 3) radians, translation (B, 3) metres relative to the mean).

        """
        raw, translation = self._heads(self.encode(x), x)
        if self.config.rotation == 'axis_angle':
            return raw, translation
        R = self._to_matrix(raw.detach().double()).cpu().numpy()
        return torch.from_numpy(matrix_to_axis_angle(R)).to(raw), translation

    def warm_up(self):
        """Run the pose heads once on a small input on the network's device (no gradient).

        On a GPU the first call of every kernel loads it and the first product creates the
        BLAS handle; the estimator calls this at start-up so that no frame waits for them.
        The batch-norm statistics are not changed (eval mode for the call).
        """
        device = next(self.parameters()).device
        n = self.config.n_points
        x = torch.zeros((1, n, 3 + self.config.num_classes), device=device)
        ramp = torch.linspace(-0.05, 0.05, n, device=device)
        x[0, :, 0], x[0, :, 1], x[0, :, 2] = ramp, ramp.flip(0) ** 2, ramp ** 3
        x[0, :, 3] = 1.0  # one-hot of class 0
        training = self.training
        self.eval()
        try:
            with torch.no_grad():
                self.predict_pose_matrix(x)
        finally:
            self.train(training)

    def predict_pose_matrix(self, x):
        """Pose heads only, the rotation as a matrix: what the estimator calls.

        Args:
            x: (B, n, 3 + C) float32 network input.

        Returns:
            (R (B, 3, 3) float64 rotation, translation (B, 3) metres relative to the mean).

        """
        raw, translation = self._heads(self.encode(x), x)
        return self._to_matrix(raw.double()), translation
