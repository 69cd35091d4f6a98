# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Batched coarse ICP: every hypothesis of every segment of a frame in one tensor.

The coarse stage runs before the final ICP (``icp.refine_pose``) and pairs the same way:
from each observed point to its nearest model point, found in the object frame (the
segment is moved, the model stays), so one model structure serves all hypotheses (the
paper's ICP, ``icp.refine_pose_open3d``, pairs model-to-observed). Nearest neighbours
come from:

* :class:`NearestPointGrid` on the CPU: a voxel grid around the model, built once per
  model with a k-d tree, holding the index of the model point nearest to each voxel
  centre; a query is one gather, and the distance is computed exactly to the returned
  point. The returned point is exactly the model point nearest to the centre of the
  query's voxel (the query clamped into the grid), so its distance exceeds the true
  nearest distance by at most one voxel diagonal (``voxel * sqrt(3)``). The grid holds
  at most ``MAX_GRID_CELLS`` voxels: a large model gets a coarser voxel (and so a
  larger bound) instead of an unbounded build;
* dense distances (``torch.cdist``) on CUDA, or on the CPU when asked (exact).

Each step is a Kabsch fit of the pairs or, given the model's normals (:func:`point_normals`),
a point-to-plane step with a small point-to-point term (:func:`plane_step`): point-to-point
pairs pull little along a surface, so a turn that slides a body along itself (a pitcher's
spin, which only its handle reveals) takes many steps and stalls as the radius shrinks.

Shapes: S segments, H hypotheses, P observed points per segment (padded, with a validity
mask), M model points per segment (padded by repetition).
"""

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree
import torch

from cloudaae_ros.geometry.icp import RANK_TOLERANCE


MAX_GRID_CELLS = 2 ** 20
"""Voxels of one :class:`NearestPointGrid` at most (8 MiB of int64 table, about 1 s of
k-d tree queries on one core); a model whose box (plus margin) needs more at the asked
voxel gets the smallest coarser voxel that fits."""

_BUILD_CHUNK = 2 ** 17  # voxel centres queried at a time (bounds the build's memory)

POINT_WEIGHT = 0.1
"""Weight of the point-to-point term in a point-to-plane step (:func:`plane_step`)."""

PLANE_DAMPING = 1e-6
"""Damping of a point-to-plane step, as a fraction of its normal matrix's mean diagonal."""


def grid_voxel(extent, voxel, max_cells=MAX_GRID_CELLS):
    """Voxel edge and dims of a grid over a box: the asked voxel, coarsened to fit the cap.

    Args:
        extent: (3,) float, metres, box edges (>= 0).
        voxel: asked voxel edge, metres, > 0.
        max_cells: most voxels, >= 1.

    Returns:
        (voxel float metres >= the asked one, dims (3,) int64 >= 1 with prod(dims) <=
        max_cells).

    """
    extent = np.asarray(extent, dtype=np.float64)

    def dims_of(v):
        return np.maximum(np.ceil(extent / v).astype(np.int64), 1)

    if np.prod(dims_of(voxel), dtype=np.float64) > max_cells:
        voxel = max(voxel, float(np.prod(extent) / max_cells) ** (1 / 3))
        while np.prod(dims_of(voxel), dtype=np.float64) > max_cells:
            voxel *= 1.01  # ceil() rounding; a few steps at most
    return float(voxel), dims_of(voxel)


class NearestPointGrid:
    """Voxel lookup of the nearest model point, object frame.

    A query gets exactly the model point nearest to the centre of its voxel (queries
    outside the grid are clamped to its border voxels), so the returned point's distance
    exceeds the true nearest distance by at most ``voxel * sqrt(3)``.

    Attributes:
        origin: (3,) float32, metres, corner of voxel (0, 0, 0).
        voxel: float, voxel edge, metres: the asked one, or coarser where the box needs
            more than ``max_cells`` voxels.
        dims: (3,) int64, voxels per axis, prod(dims) <= max_cells.
        table: (dims[0] * dims[1] * dims[2],) int64 index of the model point nearest to
            each voxel centre (row-major x, y, z).

    """

    def __init__(self, points, voxel=0.004, margin=0.04, max_cells=MAX_GRID_CELLS):
        """Build the grid.

        Args:
            points: (M, 3) float, metres, object frame.
            voxel: voxel edge, metres, > 0 (coarsened to fit ``max_cells``).
            margin: metres the grid extends beyond the model's bounding box, >= 0;
                queries outside are clamped to the border (their distance is exact, so
                they simply fail any radius smaller than the margin).
            max_cells: most voxels, int >= 1 (memory 8 bytes per voxel).

        """
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
            raise ValueError(f'points must have shape (M, 3) with M > 0, got {pts.shape}')
        if not np.all(np.isfinite(pts)):
            raise ValueError('points must be finite')
        if not voxel > 0 or not margin >= 0:
            raise ValueError(f'voxel must be > 0 and margin >= 0, got {voxel}, {margin}')
        if isinstance(max_cells, bool) or not isinstance(max_cells, (int, np.integer)) \
                or max_cells < 1:
            raise ValueError(f'max_cells must be an int >= 1, got {max_cells!r}')
        lo, hi = pts.min(0) - margin, pts.max(0) + margin  # (3,)
        self.voxel, self.dims = grid_voxel(hi - lo, float(voxel), int(max_cells))
        self.origin = lo.astype(np.float32)
        self.table = _nearest_to_centres(cKDTree(pts), self.origin.astype(np.float64),
                                         self.voxel, self.dims)


def _nearest_to_centres(tree, origin, voxel, dims):
    """(prod(dims),) int64 nearest point of every voxel centre, row-major, in chunks."""
    table = np.empty(int(np.prod(dims)), dtype=np.int64)
    yz = int(dims[1] * dims[2])
    axes = [origin[k] + (np.arange(dims[k]) + 0.5) * voxel for k in (1, 2)]
    plane = np.stack(np.meshgrid(*axes, indexing='ij'), -1).reshape(-1, 2)  # (yz, 2)
    step = max(1, _BUILD_CHUNK // yz)
    for x0 in range(0, int(dims[0]), step):
        xs = origin[0] + (np.arange(x0, min(x0 + step, int(dims[0]))) + 0.5) * voxel
        centres = np.concatenate([np.repeat(xs, yz)[:, None], np.tile(plane, (len(xs), 1))],
                                 1)  # (len(xs) yz, 3)
        table[x0 * yz:x0 * yz + len(centres)] = tree.query(centres)[1]
    return table


def point_normals(points, neighbours=16):
    """Unit normals of a point set from its neighbourhoods (the least-variance direction).

    Args:
        points: (M, 3) float, metres, M >= 3.
        neighbours: points per neighbourhood (at most M), >= 3.

    Returns:
        (M, 3) float32 unit normals, sign free (point-to-plane distances do not need one).

    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 3:
        raise ValueError(f'points must have shape (M, 3) with M >= 3, got {pts.shape}')
    if not np.all(np.isfinite(pts)):
        raise ValueError('points must be finite')
    if isinstance(neighbours, bool) or not isinstance(neighbours, (int, np.integer)) \
            or neighbours < 3:
        raise ValueError(f'neighbours must be an int >= 3, got {neighbours!r}')
    _d, idx = cKDTree(pts).query(pts, min(int(neighbours), len(pts)))  # (M, k)
    near = pts[idx] - pts[idx].mean(1, keepdims=True)  # (M, k, 3)
    _w, vectors = np.linalg.eigh(np.einsum('mki,mkj->mij', near, near))  # ascending
    return vectors[:, :, 0].astype(np.float32)


@dataclass(frozen=True)
class GridStack:
    """Grids of several models, one per segment, for one batched lookup.

    The grids' tables are not copied: each distinct grid is gathered from in place, so
    stacking costs only the (S, 3) per-segment tensors.

    Attributes:
        tables: tuple of (T_g,) int64 tensors, one per distinct grid, model point index
            (within its own model) per voxel (shared with the grids' ``table`` arrays).
        segments: tuple of (S_g,) int64 tensors, the segments that use each table.
        origin: (S, 3) float32 tensor, metres, per segment.
        dims: (S, 3) int64 tensor, per segment.
        voxel: (S,) float64 tensor, metres, per segment.

    """

    tables: tuple
    segments: tuple
    origin: torch.Tensor
    dims: torch.Tensor
    voxel: torch.Tensor

    @staticmethod
    def of(grids):
        """Stack a list of :class:`NearestPointGrid` (one per segment, repeats allowed)."""
        if not grids or not all(isinstance(g, NearestPointGrid) for g in grids):
            raise ValueError('grids must be a non-empty list of NearestPointGrid')
        unique = {}
        for s, g in enumerate(grids):
            unique.setdefault(id(g), (g, []))[1].append(s)
        return GridStack(tuple(torch.from_numpy(g.table) for g, _s in unique.values()),
                         tuple(torch.tensor(s, dtype=torch.int64) for _g, s in unique.values()),
                         torch.from_numpy(np.stack([g.origin for g in grids])),
                         torch.from_numpy(np.stack([g.dims for g in grids])),
                         torch.tensor([g.voxel for g in grids], dtype=torch.float64))

    def lookup(self, local):
        """Model point indices for (S, H, P, 3) object-frame points -> (S, H, P) int64."""
        voxel = self.voxel.to(local.dtype)[:, None, None, None]  # (S, 1, 1, 1)
        cell = ((local - self.origin[:, None, None].to(local.dtype)) / voxel).floor_().long()
        cell = torch.minimum(cell.clamp_min_(0), (self.dims - 1)[:, None, None])
        strides = torch.stack([self.dims[:, 1] * self.dims[:, 2], self.dims[:, 2],
                               torch.ones_like(self.dims[:, 0])], 1)  # (S, 3) int64
        flat = (cell * strides[:, None, None]).sum(-1)  # (S, H, P) int64, exact
        out = torch.empty_like(flat)
        for table, segments in zip(self.tables, self.segments):
            out[segments] = table[flat[segments]]
        return out


def kabsch_batched(source, target, weights):
    """Weighted least-squares rigid transforms, batched.

    Args:
        source: (B, P, 3) float tensor, metres.
        target: (B, P, 3) float tensor, metres, paired row by row with ``source``.
        weights: (B, P) float tensor >= 0 (0 = unpaired).

    Returns:
        R (B, 3, 3), t (B, 3) metres with ``target ~ source @ R.T + t``; batches with a
        total weight below 3 get the identity; batches whose weighted cross-covariance is
        near rank 1 (second singular value at most ``icp.RANK_TOLERANCE`` times the first:
        collinear or coincident pairs) get a translation-only step (``R = I``, ``t`` = the
        difference of the weighted means), as :func:`icp.kabsch`.

    """
    w_sum = weights.sum(1, keepdim=True)  # (B, 1)
    w = weights / w_sum.clamp_min(1e-12)
    mu_s = torch.bmm(w[:, None], source)[:, 0]  # (B, 3)
    mu_t = torch.bmm(w[:, None], target)[:, 0]
    h = torch.bmm(((source - mu_s[:, None]) * w[..., None]).transpose(1, 2),
                  target - mu_t[:, None])  # (B, 3, 3)
    u, s, vt = torch.linalg.svd(h)  # s: (B, 3), descending
    d = torch.sign(torch.linalg.det(vt.transpose(1, 2) @ u.transpose(1, 2)))  # (B,)
    fix = torch.ones_like(h[:, 0])  # (B, 3)
    fix[:, 2] = torch.where(d == 0, torch.ones_like(d), d)
    R = vt.transpose(1, 2) @ (fix[..., None] * u.transpose(1, 2))
    ok = (w_sum[:, 0] >= 3)[:, None, None]  # (B, 1, 1)
    eye = torch.eye(3, dtype=R.dtype, device=R.device).expand_as(R)
    R = torch.where((s[:, 1] <= RANK_TOLERANCE * s[:, 0])[:, None, None], eye, R)
    R = torch.where(ok, R, eye)
    t = torch.where(ok[:, 0], mu_t - (R @ mu_s[..., None])[..., 0], torch.zeros_like(mu_t))
    return R, t


def nearest_model_indices(local, models, grids=None):
    """Index of the nearest model point of each object-frame point.

    Args:
        local: (S, H, P, 3) float tensor, metres, object frame.
        models: (S, M, 3) float tensor, metres, object frame, one model per segment.
        grids: :class:`GridStack` for the grid lookup, or None for dense distances.

    Returns:
        (S, H, P) int64 tensor, rows of ``models.reshape(-1, 3)`` (segment s's model
        points are rows ``s M .. s M + M - 1``).

    """
    S, H, P, _ = local.shape
    if grids is not None:
        idx = grids.lookup(local)  # (S, H, P)
    else:
        idx = torch.cat([torch.cdist(local[s].reshape(1, H * P, 3), models[s:s + 1]).argmin(-1)
                         for s in range(S)]).reshape(S, H, P)  # (H P, M) distances at a time
    return idx + (torch.arange(S, device=idx.device) * models.shape[1])[:, None, None]


def nearest_model_points(local, models, grids=None):
    """Nearest model point of each object-frame point.

    Args:
        local, models, grids: as :func:`nearest_model_indices`.

    Returns:
        (matched (S, H, P, 3) model points, dist (S, H, P) metres, exact to ``matched``).

    """
    matched = models.reshape(-1, 3)[nearest_model_indices(local, models, grids)]
    return matched, (local - matched).norm(dim=-1)


def rotation_vectors_to_matrices(w):
    """(B, 3) rotation vectors, radians -> (B, 3, 3) rotations (Rodrigues)."""
    theta = w.norm(dim=-1, keepdim=True)  # (B, 1)
    k = w / theta.clamp_min(1e-12)
    cross = torch.zeros(w.shape[0], 3, 3, dtype=w.dtype, device=w.device)
    cross[:, 0, 1], cross[:, 0, 2], cross[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    cross = cross - cross.transpose(1, 2)
    eye = torch.eye(3, dtype=w.dtype, device=w.device).expand_as(cross)
    return eye + theta.sin()[..., None] * cross + (1 - theta.cos())[..., None] * (cross @ cross)


def plane_step(source, target, normals, weights, point_weight=POINT_WEIGHT):
    """One Gauss-Newton step of weighted point-to-plane plus point-to-point distances, batched.

    Minimises ``sum_i w_i (((x_i - q_i) . n_i)^2 + point_weight |x_i - q_i|^2)`` over a
    small motion ``x_i = c + dR (p_i - c) + dt'`` of the source points about their weighted
    centroid ``c``, linearised in the rotation; the point term keeps the directions that the
    planes leave free (a cylinder's axis, a plane's drift) tied to the pairs. A tiny
    damping (``PLANE_DAMPING`` of the mean diagonal) keeps the solve regular.

    Args:
        source: (B, P, 3) float tensor, metres: the posed model points.
        target: (B, P, 3) float tensor, metres, paired row by row with ``source``.
        normals: (B, P, 3) float tensor, unit normals of the source points (sign free).
        weights: (B, P) float tensor >= 0 (0 = unpaired).
        point_weight: float >= 0, weight of the point-to-point term.

    Returns:
        R (B, 3, 3), t (B, 3) metres: the step, ``target ~ source @ R.T + t``; batches with
        a total weight below 3 get the identity.

    """
    w_sum = weights.sum(1)  # (B,)
    centre = (weights[..., None] * source).sum(1) / w_sum.clamp_min(1e-12)[:, None]  # (B, 3)
    p = source - centre[:, None]  # (B, P, 3)
    e = source - target  # (B, P, 3)
    a = torch.cat([torch.cross(p, normals, dim=-1), normals], -1)  # (B, P, 6)
    aw = a * weights[..., None]
    hess = aw.transpose(1, 2) @ a  # (B, 6, 6)
    grad = (aw * (e * normals).sum(-1, keepdim=True)).sum(1)  # (B, 6)
    if point_weight > 0:
        wp = weights[..., None] * point_weight  # (B, P, 1)
        spread = (wp * p).transpose(1, 2) @ p  # (B, 3, 3)
        eye3 = torch.eye(3, dtype=p.dtype, device=p.device)
        hess[:, :3, :3] += spread.diagonal(dim1=1, dim2=2).sum(-1)[:, None, None] * eye3 \
            - spread
        hess[:, 3:, 3:] += (w_sum * point_weight)[:, None, None] * eye3
        grad = grad + torch.cat([(wp * torch.cross(p, e, dim=-1)).sum(1), (wp * e).sum(1)], -1)
    scale = hess.diagonal(dim1=1, dim2=2).mean(-1).clamp_min(1e-12)  # (B,)
    hess = hess + (PLANE_DAMPING * scale)[:, None, None] * torch.eye(
        6, dtype=hess.dtype, device=hess.device)
    x = -torch.linalg.solve(hess, grad[..., None])[..., 0]  # (B, 6): rotation vector, shift
    ok = (w_sum >= 3)[:, None]  # (B, 1)
    x = torch.where(ok, x, torch.zeros_like(x))
    R = rotation_vectors_to_matrices(x[:, :3])
    return R, centre - (R @ centre[..., None])[..., 0] + x[:, 3:]


def coarse_icp(observed, valid, models, R, t, radii, grids=None, normals=None,
               point_weight=POINT_WEIGHT):
    """Observed-to-model ICP of all hypotheses at once.

    Each step is the Kabsch fit of the pairs (point-to-point) or, with ``normals``, a
    point-to-plane step (:func:`plane_step`): point-to-point pairs pull little along a
    surface, so a turn about a near-symmetry axis (a pitcher's spin about its body, with
    only the handle to tell) takes many steps, and the shrinking radius ends it first.

    Args:
        observed: (S, P, 3) float tensor, metres, camera frame, segments padded to P.
        valid: (S, P) bool tensor, True for real (not padding) points.
        models: (S, M, 3) float tensor, metres, object frame (padded by repetition).
        R: (S, H, 3, 3) float tensor, initial rotations, object to camera.
        t: (S, H, 3) float tensor, initial translations, metres.
        radii: sequence of correspondence radii, metres, one per iteration: floats, or
            (S,) arrays (one radius per segment).
        grids: :class:`GridStack` (CPU grid lookup) or None (dense distances).
        normals: (S, M, 3) float tensor, unit normals of ``models`` (object frame, sign
            free), or None (point-to-point steps).
        point_weight: float >= 0, the point-to-point term of a point-to-plane step.

    Returns:
        (R (S, H, 3, 3), t (S, H, 3), dist (S, H, P) metres): the refined poses and the
        distance of every observed point to its nearest model point at the final pose
        (``inf`` for padding). A hypothesis with fewer than three pairs keeps its pose.

    """
    S, H = R.shape[:2]
    obs = observed[:, None].expand(S, H, -1, -1)  # (S, H, P, 3)
    for radius in radii:
        local = (obs - t[:, :, None]) @ R  # R^T (x - t), (S, H, P, 3)
        flat = nearest_model_indices(local, models, grids)  # (S, H, P)
        matched = models.reshape(-1, 3)[flat]
        dist = (local - matched).norm(dim=-1)
        radius = torch.as_tensor(radius, dtype=dist.dtype, device=dist.device)
        radius = radius.reshape(-1, 1, 1) if radius.ndim else radius
        w = ((dist < radius) & valid[:, None]).to(observed.dtype)  # (S, H, P)
        posed = matched @ R.transpose(-1, -2) + t[:, :, None]  # (S, H, P, 3) camera frame
        if normals is None:
            dR, dt = kabsch_batched(posed.reshape(S * H, -1, 3), obs.reshape(S * H, -1, 3),
                                    w.reshape(S * H, -1))  # step; degenerate pairs: R = I
        else:
            turned = normals.reshape(-1, 3)[flat] @ R.transpose(-1, -2)  # camera frame
            dR, dt = plane_step(posed.reshape(S * H, -1, 3), obs.reshape(S * H, -1, 3),
                                turned.reshape(S * H, -1, 3), w.reshape(S * H, -1),
                                point_weight)
        R_flat, t_flat = R.reshape(S * H, 3, 3), t.reshape(S * H, 3)
        R_new, t_new = dR @ R_flat, (dR @ t_flat[..., None])[..., 0] + dt
        keep = (w.sum(-1) < 3).reshape(S * H)
        R = torch.where(keep[:, None, None], R_flat, R_new).reshape(S, H, 3, 3)
        t = torch.where(keep[:, None], t_flat, t_new).reshape(S, H, 3)
    local = (obs - t[:, :, None]) @ R
    _m, dist = nearest_model_points(local, models, grids)
    return R, t, torch.where(valid[:, None], dist, torch.full_like(dist, float('inf')))
