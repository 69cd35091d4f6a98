# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Slow, plainly written references of the library's fast vectorised ops.

Tests prove each fast op equals its reference here; the benchmarks time the pair.
They live with the tests, not in the library.
"""

import numpy as np
import torch

from cloudaae_ros.evaluation.metrics import _as_points, _as_pose, _transform
from cloudaae_ros.geometry.backprojection import (_check_mask, _check_points, _check_range,
                                                  check_intrinsics, DEPTH_RANGE,
                                                  depth_to_metres)
from cloudaae_ros.geometry.hpr import _check_points as _check_cloud
from cloudaae_ros.geometry.hpr import (_hull_vertex_mask, flip_radius, REFERENCE_GAMMA,
                                       spherical_flip)
from cloudaae_ros.model.losses import _check_clouds
from cloudaae_ros.model.network import _gather, knn_indices


def backproject_naive(depth, K, mask, depth_scale=None, depth_range=DEPTH_RANGE):
    """Slow per-pixel reference of ``backprojection.backproject`` (same arguments, result)."""
    z = depth_to_metres(depth, depth_scale)
    K_inv = np.linalg.inv(check_intrinsics(K))
    mask = _check_mask(mask, z.shape)
    near, far = _check_range(depth_range)
    out = []
    for v in range(z.shape[0]):
        for u in range(z.shape[1]):
            d = float(z[v, u])
            if mask[v, u] and d > 0 and near <= d <= far:
                out.append(K_inv @ np.array([u, v, 1.0]) * d)
    return np.array(out, dtype=np.float32).reshape(-1, 3)


def statistical_outlier_mask_naive(points, k, std_ratio):
    """O(M^2) reference of ``statistical_outlier_mask`` (same arguments and result)."""
    pts = _check_points(points).astype(np.float64)
    k = min(int(k), len(pts) - 1)
    if k < 1:
        return np.ones(len(pts), dtype=bool)
    mean_d = np.empty(len(pts))
    for i, p in enumerate(pts):
        d = np.sort([np.linalg.norm(p - q) for j, q in enumerate(pts) if j != i])
        mean_d[i] = d[:k].mean()
    return mean_d <= mean_d.mean() + std_ratio * mean_d.std()


def hpr_naive(points, gamma=REFERENCE_GAMMA):
    """Visible points of one cloud seen from the origin; the plain reference.

    Args:
        points: (N, 3) float, metres, camera frame.
        gamma: flip exponent.

    Returns:
        (N,) bool visibility mask.

    """
    points = _check_cloud(points)
    return _hull_vertex_mask(spherical_flip(points, flip_radius(points, gamma)))


def chamfer_distance_naive(a, b, squared=False):
    """Loop reference of ``losses.chamfer_distance`` (same arguments and result)."""
    _check_clouds(a, b)
    out = []
    for x, y in zip(a, b):
        d = torch.stack([((y - p) ** 2).sum(-1) for p in x])  # (N, M)
        ab, ba = d.min(1).values, d.min(0).values
        if not squared:
            ab, ba = ab.sqrt(), ba.sqrt()
        out.append(ab.mean() + ba.mean())
    return torch.stack(out)


def adds_naive(R_est, t_est, R_gt, t_gt, pts):
    """O(N^2) reference implementation of ``metrics.adds`` (small N only).

    Same arguments and result as ``metrics.adds``.
    """
    R_est, t_est = _as_pose(R_est, t_est, 'est')
    R_gt, t_gt = _as_pose(R_gt, t_gt, 'gt')
    pts = _as_points(pts)
    est = _transform(R_est, t_est, pts)
    total = 0.0
    for p in _transform(R_gt, t_gt, pts):
        total += min(float(np.sqrt(((q - p) ** 2).sum())) for q in est)
    return total / len(pts)


def edge_conv_naive(layer, x):
    """Reference EdgeConv: gather ``[q_i, q_j - q_i]`` first, then the shared layer.

    Args:
        layer: EdgeConv whose weights are used.
        x: (B, N, C_in) point features.

    Returns:
        (B, N, C_out) features; equals ``layer(x)``.

    """
    idx = knn_indices(x.detach(), layer.k)
    neigh = _gather(x, idx)  # (B, N, k, C_in)
    centre = x[:, :, None, :].expand_as(neigh)
    edge = layer.linear(torch.cat([centre, neigh - centre], -1))  # (B, N, k, C_out)
    edge = layer.bn(edge.reshape(-1, edge.shape[-1])).reshape(edge.shape)
    return torch.relu(edge).mean(2)


def any_depth_in_range_naive(depth, depth_scale, depth_min, depth_max):
    """Reference of ``any_depth_in_range``: convert every pixel to metres, then compare."""
    metres = np.asarray(depth).astype(np.float64)
    if depth_scale is not None:
        metres = metres * depth_scale
    found = False
    for value in metres.reshape(-1):
        if np.isfinite(value) and depth_min <= value <= depth_max:
            found = True
    return found


def coarse_icp_naive(observed, models, R, t, radii):
    """One hypothesis at a time: the loop that ``batched_icp.coarse_icp`` batches.

    Args:
        observed: list of S (P_s, 3) float64 arrays, metres, camera frame.
        models: list of S (M_s, 3) float64 arrays, metres, object frame.
        R: (S, H, 3, 3) float64 initial rotations.
        t: (S, H, 3) float64 initial translations, metres.
        radii: correspondence radius per iteration, metres.

    Returns:
        R (S, H, 3, 3), t (S, H, 3) and a list of S (H, P_s) final distances, metres.

    """
    from scipy.spatial import cKDTree
    from cloudaae_ros.geometry.icp import kabsch
    R, t = np.array(R, dtype=np.float64), np.array(t, dtype=np.float64)
    dists = []
    for s, (obs, model) in enumerate(zip(observed, models)):
        tree = cKDTree(model)
        dist_s = []
        for h in range(R.shape[1]):
            Rh, th = R[s, h], t[s, h]
            for radius in radii:
                dist, idx = tree.query((obs - th) @ Rh)  # nearest model point, object frame
                pair = dist < radius
                if pair.sum() >= 3:
                    Rh, th = kabsch(model[idx[pair]], obs[pair])
            R[s, h], t[s, h] = Rh, th
            dist_s.append(tree.query((obs - th) @ Rh)[0])
        dists.append(np.stack(dist_s))
    return R, t, dists


def symmetric_rotation_loss_naive(R_pred, R_gt, class_ids, table):
    """Loop reference of ``losses.symmetric_rotation_loss``: one sample, one symmetry at a time.

    Args:
        R_pred: (B, 3, 3) float64 rotations.
        R_gt: (B, 3, 3) float64 rotations.
        class_ids: (B,) int.
        table: ClassTable with the symmetries.

    Returns:
        (B,) float64 radians.

    """
    out = np.empty(len(R_pred))
    for b in range(len(R_pred)):
        info = table.classes[int(class_ids[b])]
        axis = info.symmetry_axis()
        best = np.inf
        for S in info.symmetry_rotations():
            R_eq = R_gt[b] @ S
            if axis is None:
                cos = (np.trace(R_pred[b].T @ R_eq) - 1.0) / 2.0
            else:
                cos = float(np.dot(R_pred[b] @ axis, R_eq @ axis))
            best = min(best, float(np.arccos(np.clip(cos, -1.0, 1.0))))
        out[b] = best
    return out


def motion_compensated_changes_naive(R_est, t_est, R_gt, t_gt, valid):
    """Loop reference of ``temporal.motion_compensated_changes`` with 4x4 matrices.

    Args:
        R_est: (T, 3, 3) float rotations; t_est: (T, 3) float metres.
        R_gt: (T, 3, 3) float rotations; t_gt: (T, 3) float metres.
        valid: (T,) bool.

    Returns:
        (first (P,) int, rotation (P,) degrees, translation (P,) metres) of the pairs
        (k, k+1) with both frames valid.

    """
    def pose(R, t):
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, t
        return T

    first, rot, trans = [], [], []
    for k in range(len(R_gt) - 1):
        if not (valid[k] and valid[k + 1]):
            continue
        motion = pose(R_gt[k + 1], t_gt[k + 1]) @ np.linalg.inv(pose(R_gt[k], t_gt[k]))
        predicted = motion @ pose(R_est[k], t_est[k])
        delta = pose(R_est[k + 1], t_est[k + 1]) @ np.linalg.inv(predicted)
        cos = (np.trace(delta[:3, :3]) - 1.0) / 2.0
        first.append(k)
        rot.append(float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))))
        trans.append(float(np.linalg.norm(t_est[k + 1] - predicted[:3, 3])))
    return np.array(first, dtype=np.int64), np.array(rot), np.array(trans)


def grid_nearest_naive(points, origin, voxel, dims, queries):
    """Loop reference of ``NearestPointGrid`` lookups: the model point nearest each voxel centre.

    Args:
        points: (M, 3) float model points, metres, object frame.
        origin: (3,) float, metres, corner of voxel (0, 0, 0).
        voxel: voxel edge, metres.
        dims: (3,) int voxels per axis.
        queries: (Q, 3) float32 or float64 points, metres, object frame; the voxel is
            found in their dtype, as the lookup does.

    Returns:
        (Q,) int64 index of the model point nearest to the centre of each query's voxel
        (the query clamped into the grid), by brute force.

    """
    points = np.asarray(points, dtype=np.float64)
    dtype = np.asarray(queries).dtype
    origin, step = np.asarray(origin).astype(dtype), dtype.type(voxel)
    out = np.empty(len(queries), dtype=np.int64)
    for i, q in enumerate(queries):
        cell = [min(max(int(np.floor((q[k] - origin[k]) / step)), 0), int(dims[k]) - 1)
                for k in range(3)]
        centre = origin.astype(np.float64) + (np.array(cell) + 0.5) * voxel
        out[i] = int(np.argmin(((points - centre) ** 2).sum(1)))
    return out


def refine_pose_naive(model_points, observed, R, t, config):
    """Loop reference of ``icp.refine_pose``: brute-force observed-to-model pairs.

    Args:
        model_points: (N, 3) float, metres, object frame.
        observed: (M, 3) float, metres, camera frame.
        R: (3, 3) initial rotation.
        t: (3,) initial translation, metres.
        config: IcpConfig.

    Returns:
        (R (3, 3), t (3,) metres, fitness, inlier_rmse metres), as ``refine_pose``.

    """
    from cloudaae_ros.geometry.icp import kabsch
    model = np.asarray(model_points, dtype=np.float64)
    obs = np.asarray(observed, dtype=np.float64)
    R, t = np.array(R, dtype=np.float64), np.array(t, dtype=np.float64).reshape(3)
    radius = config.max_distance

    def nearest(R, t):
        dist, idx = np.empty(len(obs)), np.empty(len(obs), dtype=np.int64)
        for i, x in enumerate(obs):
            d = np.linalg.norm(model @ R.T + t - x, axis=1)
            idx[i] = int(np.argmin(d))
            dist[i] = d[idx[i]]
        return dist, idx

    for _ in range(config.iterations):
        dist, idx = nearest(R, t)
        pair = dist < radius
        if pair.sum() >= 3:
            dR, dt = kabsch(model[idx[pair]] @ R.T + t, obs[pair])
            R, t = dR @ R, dR @ t + dt
        radius *= config.decay
    last = radius / config.decay if config.iterations else radius
    dist, _ = nearest(R, t)
    inl = dist < last
    rmse = float(np.sqrt(np.mean(dist[inl] ** 2))) if inl.any() else 0.0
    return R, t, float(inl.mean()), rmse


def nearest_distances_naive(points, reference):
    """Point-by-point reference of ``class_matching.nearest_distances`` ((N,) metres)."""
    pts = np.asarray(points, dtype=np.float64)
    ref = np.asarray(reference, dtype=np.float64)
    out = np.empty(len(pts))
    for i, p in enumerate(pts):
        best = np.inf
        for r in ref:
            best = min(best, float(np.sqrt(((p - r) ** 2).sum())))
        out[i] = best
    return out


def surface_gap_naive(a, b, percentile=95.0):
    """Reference of ``class_matching.surface_gap``: the larger directed percentile gap."""
    return max(float(np.percentile(nearest_distances_naive(a, b), percentile)),
               float(np.percentile(nearest_distances_naive(b, a), percentile)))


def colour_scores_naive(points, colours, model, R, t, tolerance):
    """Loop reference of ``colour_check.colour_scores``: per candidate, per point.

    Args:
        points: (P, 3) float camera-frame points, metres; colours: (P, 3) float RGB 0..1.
        model: colour_check.ColourModel (its points, smoothed colours and grid geometry).
        R: (C, 3, 3) float rotations; t: (C, 3) float metres.
        tolerance: metres.

    Returns:
        (scores (C,) float64, counts (C,) int64), as ``colour_scores``' first two.

    """
    def ncc(a, b):
        if len(a) < 2:
            return 0.0
        da, db = a - a.mean(), b - b.mean()
        den = np.sqrt((da * da).sum() * (db * db).sum())
        return float((da * db).sum() / den) if den > 1e-6 else 0.0

    def chroma(c):
        return c[:2] / (c.sum() + 0.03)

    grid = model.grid
    pts = np.asarray(points, np.float32)
    scores, counts = [], []
    for Rc, tc in zip(np.asarray(R, np.float32), np.asarray(t, np.float32)):
        local = ((pts - tc) @ Rc).astype(np.float32)  # R^T (x - t), the object frame
        index = grid_nearest_naive(model.points, grid.origin, grid.voxel, grid.dims, local)
        image, pred = [], []
        for q, k, c in zip(local, index, colours):
            if np.linalg.norm(q.astype(np.float64) - model.points[k]) <= tolerance:
                image.append(np.asarray(c, np.float64))
                pred.append(model.colours[k].astype(np.float64))
        image, pred = np.array(image).reshape(-1, 3), np.array(pred).reshape(-1, 3)
        rgb = np.mean([ncc(image[:, f], pred[:, f]) for f in range(3)])
        ci = np.array([chroma(c) for c in image]).reshape(-1, 2)
        cp = np.array([chroma(c) for c in pred]).reshape(-1, 2)
        chrom = np.mean([ncc(ci[:, f], cp[:, f]) for f in range(2)])
        scores.append(0.5 * (rgb + chrom))
        counts.append(len(image))
    return np.array(scores), np.array(counts, dtype=np.int64)
