# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Rotation hypotheses, batched coarse ICP and verification: the ``hypotheses`` refinement.

For every segment of a frame the search poses the model at

* the network's rotation (and translation);
* its three half turns about the model's principal axes (for objects scored with ADD-S
  these are symmetry equivalents; for boxes they are the poses depth can barely tell
  apart);
* the four rotations aligning the model's principal axes with the segment's;
* a fixed near-uniform set of ``num_hypotheses`` rotations (super-Fibonacci);

each rotation starting twice (``translation_start`` 'both'): with the model's centroid
where the network puts it (or, when that is more than a diameter from the segment, behind
the segment's centroid along the viewing ray), and with the model's near side on the
segment (:func:`~cloudaae_ros.inference.starting_poses.surface_translations`). All
hypotheses of all segments then go through observed-to-model ICP from a wide radius at
once (``geometry.batched_icp``; point-to-plane steps, ``icp_metric``) in three stages: half
the coarse iterations on all of them, ranked by the explained fraction; the other half on
the ``survivors``, scored against the depth frame (``inference.verification``); a fine
stage on the ``top_k``, scored again, its explained fraction over up to ``EXACT_POINTS``
segment points with exact distances, as the final score. The best of each segment is
returned for the paper's ICP.

Measured on the demo's pitcher (issue 28 item 5: lying on its side, the handle toward the
camera; its body fits any spin about its axis): with point-to-point steps no start within
30 degrees of the true spin converged (from 20 degrees the steps stall 10-17 degrees off),
and the subsampled score of the last stage ranked its mirror image (handle hidden, ADD 44-76
% of the diameter) above the true pose, whose final score is higher (0.84-0.89 against
0.77-0.82).
"""

from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree
import torch

from cloudaae_ros.data.object_models import model_diameter, subsample_evenly
from cloudaae_ros.geometry.batched_icp import (
    coarse_icp, GridStack, NearestPointGrid, point_normals)
from cloudaae_ros.geometry.rotation_sets import (
    align_principal_axes, half_turns, principal_axes, super_fibonacci_rotations)
from cloudaae_ros.inference.starting_poses import centre_estimate, surface_translations
from cloudaae_ros.inference.verification import explained_fractions, verify

EXACT_POINTS = 1024  # segment points the last stage's exact explained fraction counts
EXTRA_HYPOTHESES = 8  # the network's rotation, its 3 half turns, 4 principal-axes ones


@dataclass(frozen=True)
class HypothesisConfig:
    """Coarse search and verification knobs.

    Attributes:
        num_hypotheses: rotations of the fixed near-uniform set (besides the network's
            rotation, its half turns and the principal-axes rotations).
        coarse_iterations: coarse ICP iterations.
        coarse_max_distance: first coarse correspondence radius, metres, at least.
        coarse_radius_fraction: first coarse radius as a fraction of the object's
            diameter, when that is larger (large objects converge from farther).
        coarse_decay: radius factor per coarse iteration.
        coarse_points: segment points used by the coarse stage (evenly subsampled).
        inlier_distance: a segment point is explained within this distance of the posed
            model, metres.
        depth_tolerance: a visible model point agrees with the measured depth within
            this distance, metres.
        verify_points: model points z-buffered per hypothesis.
        voxel: edge of the nearest-point grid (CPU), metres.
        survivors: hypotheses per segment kept after the first half of the coarse
            iterations (ranked by the explained fraction alone; 0 = keep all).
        top_k: hypotheses per segment kept for the fine stage (more iterations from a
            smaller radius on ``fine_points`` points, then scored again); 0 = no fine stage.
        fine_iterations: fine-stage ICP iterations.
        fine_max_distance: first fine-stage correspondence radius, metres (decay as the
            coarse stage).
        fine_points: segment points used by the fine stage.
        translation_start: 'network' (every hypothesis puts the model's centroid where
            the network puts it) or 'surface' (each puts the model's near side on the
            segment, see
            :func:`~cloudaae_ros.inference.starting_poses.surface_translations`) or 'both'
            (every rotation twice).
        icp_metric: 'plane' (point-to-plane steps with a point-to-point term,
            ``batched_icp.plane_step``) or 'point' (point-to-point, Kabsch): a turn
            about a near-symmetry axis, which only a small part (a handle) reveals,
            converges from about 30 degrees with 'plane' and from about 5 with 'point'.

    """

    num_hypotheses: int = 64
    coarse_iterations: int = 8
    coarse_max_distance: float = 0.03
    coarse_radius_fraction: float = 0.15
    coarse_decay: float = 0.75
    coarse_points: int = 64
    inlier_distance: float = 0.005
    depth_tolerance: float = 0.01
    verify_points: int = 512
    voxel: float = 0.004
    survivors: int = 32
    top_k: int = 4
    fine_iterations: int = 4
    fine_max_distance: float = 0.01
    fine_points: int = 256
    translation_start: str = 'both'
    icp_metric: str = 'plane'

    def __post_init__(self):
        """Validate ranges."""
        for name in ('num_hypotheses', 'coarse_iterations', 'coarse_points',
                     'verify_points', 'survivors', 'top_k', 'fine_iterations',
                     'fine_points'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise TypeError(f'{name} must be an int, got {value!r}')
        if self.icp_metric not in ('plane', 'point'):
            raise ValueError(f"icp_metric must be 'plane' or 'point', got {self.icp_metric!r}")
        if self.translation_start not in ('network', 'surface', 'both'):
            raise ValueError("translation_start must be 'network', 'surface' or 'both', got "
                             f'{self.translation_start!r}')
        for name in ('num_hypotheses', 'survivors', 'top_k', 'fine_iterations'):
            if getattr(self, name) < 0:
                raise ValueError(f'{name} must be >= 0, got {getattr(self, name)}')
        if self.coarse_iterations < 1:
            raise ValueError(f'coarse_iterations must be >= 1, got {self.coarse_iterations}')
        for name in ('coarse_points', 'verify_points', 'fine_points'):
            if getattr(self, name) < 3:
                raise ValueError(f'{name} must be >= 3, got {getattr(self, name)}')
        for name in ('coarse_max_distance', 'inlier_distance', 'depth_tolerance', 'voxel',
                     'fine_max_distance'):
            if not getattr(self, name) > 0:
                raise ValueError(f'{name} must be > 0 metres, got {getattr(self, name)}')
        if not 0 <= self.coarse_radius_fraction <= 1:
            raise ValueError('coarse_radius_fraction must be in [0, 1], got '
                             f'{self.coarse_radius_fraction}')
        if not 0 < self.coarse_decay <= 1:
            raise ValueError(f'coarse_decay must be in (0, 1], got {self.coarse_decay}')

    def first_radius(self, diameter):
        """First coarse correspondence radius of an object, metres."""
        return max(self.coarse_max_distance, self.coarse_radius_fraction * diameter)

    def radii(self, diameters=None):
        """Correspondence radii, metres, one per iteration.

        Args:
            diameters: None for the fine stage, or (S,) object diameters, metres, for
                the coarse stage.

        Returns:
            list of floats (fine stage; empty without one) or of (S,) float64 arrays
            (coarse stage).

        """
        if diameters is None:
            return [self.fine_max_distance * self.coarse_decay ** k
                    for k in range(self.fine_iterations if self.top_k else 0)]
        first = np.array([self.first_radius(d) for d in diameters])  # (S,)
        return [first * self.coarse_decay ** k for k in range(self.coarse_iterations)]


class _ClassModel:
    """Per-class constants of the search; the grid comes from a cache shared across configs."""

    def __init__(self, class_id, points, config, grids):
        self.points = np.asarray(points, dtype=np.float32)  # (M, 3) metres
        self.centroid, self.axes = principal_axes(self.points)
        self.turns = half_turns(self.axes)  # (3, 3, 3)
        self.diameter = model_diameter(self.points)
        self.visible = subsample_evenly(self.points, config.verify_points)
        self.normals = point_normals(self.points)  # (M, 3)
        self._key = (class_id, config.voxel, config.first_radius(self.diameter) + 2 * config.voxel)
        self._grids = grids
        self._tree = None

    @property
    def tree(self):
        """Return the k-d tree of the model points (built on first use)."""
        if self._tree is None:
            self._tree = cKDTree(self.points)
        return self._tree

    @property
    def grid(self):
        """Return the model's NearestPointGrid (built once per voxel and margin, then cached)."""
        grid = self._grids.get(self._key)
        if grid is None:
            _c, voxel, margin = self._key
            grid = self._grids[self._key] = NearestPointGrid(self.points, voxel, margin)
        return grid


class HypothesisSearch:
    """The coarse search over all segments of a frame (models cached per class)."""

    def __init__(self, models, config=HypothesisConfig(), device='cpu', grids=None):
        """Keep the class models; per-class constants and grids are built on first use.

        Args:
            models: list of (M_c, 3) float arrays, metres, object frame, per class.
            config: HypothesisConfig.
            device: torch device of the search (grid lookups on CPU, dense on CUDA).
            grids: dict cache of nearest-point grids keyed by (class, voxel, margin), shared
                with other searches over the same models (e.g. after a reconfiguration
                that keeps ``voxel`` and the coarse radius); None = a private cache.

        """
        if not isinstance(config, HypothesisConfig):
            raise TypeError('config must be a HypothesisConfig')
        self.models, self.config, self.device = list(models), config, torch.device(device)
        self._classes = {}
        self._grids = {} if grids is None else grids
        self._fixed = super_fibonacci_rotations(config.num_hypotheses) \
            if config.num_hypotheses else np.zeros((0, 3, 3))

    def class_model(self, class_id):
        """Return the cached per-class constants (centroid, axes, grid, ...)."""
        if class_id not in self._classes:
            self._classes[class_id] = _ClassModel(class_id, self.models[class_id], self.config,
                                                  self._grids)
        return self._classes[class_id]

    def prepare(self):
        """Build every class's constants now (and its grid on the CPU), not on a first frame."""
        for class_id in range(len(self.models)):
            cm = self.class_model(class_id)
            if self.device.type == 'cpu':
                cm.grid

    def warm_up(self):
        """Search once for class 0's model seen at 0.8 m (on a GPU: every kernel loads now).

        Returns:
            (R (1, K, 3, 3), t (1, K, 3) metres, score (1, K)) of :meth:`search_candidates`.

        """
        cm = self.class_model(0)
        t = np.array([[0.0, 0.0, 0.8]])
        segment = subsample_evenly(cm.points, self.config.fine_points) + t.astype(np.float32)
        return self.search_candidates([(0, segment)], np.eye(3)[None], t, None)

    def hypotheses(self, class_id, segment, R_net, t_net):
        """All starting poses of one segment.

        Args:
            class_id: class index.
            segment: (P, 3) float, metres, camera frame, P >= 3.
            R_net: (3, 3) network rotation.
            t_net: (3,) network translation, metres.

        Returns:
            R (H, 3, 3) float64 and t (H, 3) float64 metres, H = num_hypotheses + 8
            (2 num_hypotheses + 15 with translation_start 'both': rows 1.. again with
            the surface translations); row 0 is the network's pose, rows 1-3 its half
            turns about the principal axes.

        """
        cm = self.class_model(class_id)
        centre = centre_estimate(R_net, t_net, cm.centroid, segment, cm.diameter)
        _c, seg_axes = principal_axes(segment)
        R = np.concatenate([np.asarray(R_net, np.float64)[None], R_net @ cm.turns,
                            align_principal_axes(cm.axes, seg_axes), self._fixed])
        t = centre - R @ cm.centroid  # (H, 3): the centroid lands on ``centre``
        t[0] = t_net
        start = self.config.translation_start
        if start == 'network':
            return R, t
        surface = surface_translations(R[1:], cm.visible, segment)
        if start == 'surface':
            return R, np.concatenate([t[:1], surface])
        return np.concatenate([R, R[1:]]), np.concatenate([t, surface])

    def search(self, segments, R_net, t_net, frame):
        """Coarse-align and verify every hypothesis; return the best of each segment.

        On the CPU the search runs on one torch thread: its tensors are small (a few
        thousand points per op), and intra-op threads cost more than they save (on the
        2-core development machine 53 ms per 6-object frame on one thread against 150 ms
        or more on two).

        Args:
            segments: list of (class_id, observed (M, 3) float metres camera frame).
            R_net: (S, 3, 3) network rotations.
            t_net: (S, 3) network translations, metres.
            frame: verification.FrameTensors with one mask per segment, or None (then
                only the explained fraction scores).

        Returns:
            (R (S, 3, 3) float64, t (S, 3) float64 metres, score (S,) float64 in [0, 1]).

        """
        R, t, score = self.search_candidates(segments, R_net, t_net, frame)
        return R[:, 0], t[:, 0], score[:, 0]

    def search_candidates(self, segments, R_net, t_net, frame):
        """Like :meth:`search`, but return every pose of the last stage, best first.

        Returns:
            R (S, K, 3, 3) float64, t (S, K, 3) float64 metres, score (S, K) float64,
            sorted by descending score; K = ``top_k`` (or the survivors without a fine
            stage).

        """
        starts = [self.hypotheses(c, np.asarray(o, np.float64), R_net[i], t_net[i])
                  for i, (c, o) in enumerate(segments)]
        return self.refine_starts(segments, np.stack([s[0] for s in starts]),
                                  np.stack([s[1] for s in starts]), frame, select=True)

    def refine_starts(self, segments, R, t, frame, select=False):
        """Run the search's ICP stages from given starting poses (e.g. a track's).

        Args:
            segments: list of S (class_id, observed (M, 3) float metres camera frame).
            R: (S, H, 3, 3) float starting rotations.
            t: (S, H, 3) float starting translations, metres.
            frame: verification.FrameTensors (one mask per segment) or None.
            select: keep ``survivors`` and then ``top_k`` poses between stages (the full
                search); False refines all H starts through every stage.

        Returns:
            R (S, K, 3, 3) float64, t (S, K, 3) float64 metres, score (S, K) float64,
            best first (K = H without ``select``).

        """
        with _one_cpu_thread(self.device), torch.no_grad():
            R, t, score = self._stages(segments, R, t, frame, select)
        order = score.argsort(dim=1, descending=True)  # (S, K)
        R = torch.gather(R, 1, order[..., None, None].expand(-1, -1, 3, 3))
        t = torch.gather(t, 1, order[..., None].expand(-1, -1, 3))
        return (R.double().cpu().numpy(), t.double().cpu().numpy(),
                torch.gather(score, 1, order).double().cpu().numpy())

    def _stages(self, segments, R, t, frame, select):
        cfg, dev = self.config, self.device
        cms = [self.class_model(c) for c, _o in segments]
        models = _padded([cm.points for cm in cms], dev, repeat=True)[0]
        normals = _padded([cm.normals for cm in cms], dev, repeat=True)[0] \
            if cfg.icp_metric == 'plane' else None
        grids = GridStack.of([cm.grid for cm in cms]) if dev.type == 'cpu' else None
        R = torch.from_numpy(np.asarray(R, np.float32)).to(dev)
        t = torch.from_numpy(np.asarray(t, np.float32)).to(dev)
        radii = cfg.radii([cm.diameter for cm in cms])
        split = cfg.coarse_iterations // 2 if cfg.survivors else 0
        stage = [(cfg.coarse_points, radii[:split], None, cfg.survivors if select else 0),
                 (cfg.coarse_points, radii[split:], frame, cfg.top_k if select else 0),
                 (cfg.fine_points, cfg.radii(), frame, 0)]
        stage = [s for s in stage if s[1]]
        score = None
        for k, (points, stage_radii, stage_frame, survivors) in enumerate(stage):
            R, t, score = self._stage(segments, cms, (models, normals), grids, R, t,
                                      stage_frame, points, stage_radii, k == len(stage) - 1)
            if 0 < survivors < score.shape[1]:
                keep = score.topk(survivors, dim=1).indices  # (S, K)
                R = torch.gather(R, 1, keep[..., None, None].expand(-1, -1, 3, 3))
                t = torch.gather(t, 1, keep[..., None].expand(-1, -1, 3))
                score = torch.gather(score, 1, keep)
        return R, t, score

    def _stage(self, segments, cms, models, grids, R, t, frame, points, radii, last=False):
        """ICP iterations over (S, H) poses on ``points`` segment points; (S, H) scores.

        ``models`` is ((S, M, 3) model points, their (S, M, 3) normals or None). The
        ``last`` stage's explained fraction counts up to ``EXACT_POINTS`` segment points
        with exact distances (``verification.explained_fractions``), as the final score
        does: on ``points`` points and the grid's nearest points its noise exceeds the
        margin of near ties (a pitcher's handle, 10 % of its points, against its mirror).
        """
        observed, valid = _padded([subsample_evenly(np.asarray(o, np.float32), points)
                                   for _c, o in segments], self.device)
        R, t, dist = coarse_icp(observed, valid, models[0], R, t, radii, grids, models[1])
        if last:
            explained = torch.from_numpy(explained_fractions(
                [subsample_evenly(np.asarray(o), EXACT_POINTS) for _c, o in segments],
                [cm.tree for cm in cms], R.double().cpu().numpy(),
                t.double().cpu().numpy(), self.config.inlier_distance)).to(R)
        else:
            inliers = (dist < self.config.inlier_distance).sum(-1)  # (S, H)
            explained = inliers / valid.sum(-1, keepdim=True)
        return R, t, explained * self._consistency(cms, R, t, frame)  # (S, H)

    def _consistency(self, cms, R, t, frame):
        """(S, H) consistency of the coarse poses with the frame (1 without a frame)."""
        S, H = R.shape[:2]
        if frame is None:
            return torch.ones((S, H), dtype=R.dtype, device=R.device)
        vis = _padded([cm.visible for cm in cms], R.device, repeat=True)[0]  # (S, V, 3)
        extent = torch.tensor([cm.diameter for cm in cms], dtype=R.dtype, device=R.device)
        index = torch.arange(S, device=R.device)
        out = verify(vis.repeat_interleave(H, 0), R.reshape(S * H, 3, 3), t.reshape(S * H, 3),
                     index.repeat_interleave(H), extent.repeat_interleave(H), frame,
                     self.config.depth_tolerance)
        return out.reshape(S, H)

    def score_poses(self, segments, R, t, frame, explained):
        """Verification score of one pose per segment (e.g. after the final ICP).

        Args:
            segments: list of (class_id, observed) as in :meth:`search`.
            R: (S, 3, 3) rotations; t: (S, 3) translations, metres.
            frame: verification.FrameTensors or None.
            explained: (S,) float, explained fraction of each segment at its pose.

        Returns:
            (S,) float64 scores in [0, 1].

        """
        if frame is None or not segments:
            return np.asarray(explained, np.float64)
        cms = [self.class_model(c) for c, _o in segments]
        Rt = torch.from_numpy(np.asarray(R, np.float32)).to(self.device)[:, None]
        tt = torch.from_numpy(np.asarray(t, np.float32)).to(self.device)[:, None]
        with _one_cpu_thread(self.device):
            cons = self._consistency(cms, Rt, tt, frame)[:, 0].double().cpu().numpy()
        return np.asarray(explained, np.float64) * cons


@contextmanager
def _one_cpu_thread(device):
    """Run torch on one intra-op thread on the CPU (see :meth:`HypothesisSearch.search`)."""
    if device.type != 'cpu':
        yield
        return
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def _padded(arrays, device, repeat=False):
    """Stack (P_i, 3) arrays to (S, P, 3) plus (S, P) validity (padding repeats rows)."""
    size = max(len(a) for a in arrays)
    out = np.zeros((len(arrays), size, 3), np.float32)
    valid = np.zeros((len(arrays), size), bool)
    for i, a in enumerate(arrays):
        out[i] = a[np.arange(size) % len(a)]
        valid[i, :len(a)] = True
    if repeat:
        valid[:] = True
    return torch.from_numpy(out).to(device), torch.from_numpy(valid).to(device)
