# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Pose estimation from depth segments: batched network pass plus ICP (SPEC section 5).

The confidence ``score`` of an estimate is the fraction of the observed segment's points
that lie within ``score_radius`` (default 1 cm) of the object model at the estimated pose:
1 when the model explains the whole segment, near 0 when it is far off.
"""

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
import os
import time

import numpy as np
from scipy.spatial import cKDTree
import torch

from cloudaae_ros.model import checkpoint as ckpt
from cloudaae_ros.model.device import resolve_device
from cloudaae_ros.geometry.backprojection import prepare_segment, SegmentConfig, SegmentRejected
from cloudaae_ros.geometry.icp import IcpConfig, refine_pose
from cloudaae_ros.model.network import CloudAAE, NetworkConfig
from cloudaae_ros.data.object_models import ClassTable, load_object_models, subsample_evenly
from cloudaae_ros.resources import default_checkpoint
from cloudaae_ros.data.synthesis import encode_segments


@dataclass(frozen=True)
class EstimatorConfig:
    """Estimator knobs.

    Attributes:
        checkpoint: checkpoint directory or run directory ('' = the bundled model).
        device: auto, cpu, cuda or cuda:N (CPU when CUDA is absent).
        icp: refine with ICP.
        icp_iterations: ICP iterations.
        icp_max_distance: first ICP correspondence distance, metres.
        icp_decay: radius factor per ICP iteration.
        score_radius: inlier distance of the confidence score, metres.
        icp_model_points: model points ICP aligns (evenly subsampled; 0 = all of them).
        threads: worker threads for per-segment work (0 = one per CPU core, 1 = none).
        segment: SegmentConfig for back-projection and cleaning.

    """

    checkpoint: str = ''
    device: str = 'auto'
    icp: bool = True
    icp_iterations: int = 10
    icp_max_distance: float = 0.01
    icp_decay: float = 0.9
    score_radius: float = 0.01
    icp_model_points: int = 0
    threads: int = 0
    segment: SegmentConfig = field(default_factory=SegmentConfig)

    def __post_init__(self):
        """Validate ranges."""
        resolve_device(self.device, check_only=True)
        IcpConfig(self.icp_iterations, self.icp_max_distance, self.icp_decay)
        if self.icp_model_points < 0:
            raise ValueError(f'icp_model_points must be >= 0, got {self.icp_model_points}')
        if self.threads < 0:
            raise ValueError(f'threads must be >= 0, got {self.threads}')
        if not self.score_radius > 0:
            raise ValueError(f'score_radius must be > 0, got {self.score_radius}')
        if not isinstance(self.segment, SegmentConfig):
            raise TypeError('segment must be a SegmentConfig')


@dataclass(frozen=True)
class PoseEstimate:
    """One object's pose.

    Attributes:
        class_id: class index.
        name: class name.
        R: (3, 3) float64 rotation, object to camera.
        t: (3,) float64 translation, metres, camera frame.
        score: confidence in [0, 1] (see module docstring).
        fitness: ICP fitness (fraction of observed points matched), 0 without ICP.
        inlier_rmse: ICP inlier RMSE, metres, 0 without ICP.
        R_network: (3, 3) rotation before ICP.
        t_network: (3,) translation before ICP, metres.
        segment_index: index of the input segment this estimate answers.

    """

    class_id: int
    name: str
    R: np.ndarray
    t: np.ndarray
    score: float
    fitness: float
    inlier_rmse: float
    R_network: np.ndarray
    t_network: np.ndarray
    segment_index: int = 0


@dataclass(frozen=True)
class FrameResult:
    """Estimates of one frame, rejected segments and per-stage timings (seconds)."""

    estimates: list
    rejected: list
    timings: dict


class Estimator:
    """Load a checkpoint and estimate poses of segmented objects."""

    def __init__(self, config=EstimatorConfig()):
        """Load the checkpoint onto the configured device.

        Raises:
            FileNotFoundError: the checkpoint is missing.
            CheckpointError: the checkpoint is corrupt or does not match its config.

        """
        if not isinstance(config, EstimatorConfig):
            raise TypeError('config must be an EstimatorConfig')
        self.config = config
        self.device = resolve_device(config.device)
        directory = ckpt.resolve_checkpoint(config.checkpoint or default_checkpoint())
        meta = ckpt.read_config(directory)
        try:
            self.class_table = ClassTable.from_dict(meta['classes'])
            net_config = NetworkConfig.from_dict(meta['network'])
        except (KeyError, TypeError, ValueError) as exc:
            raise ckpt.CheckpointError(f'bad config in checkpoint {directory}: {exc}') from exc
        self.net = CloudAAE(net_config)
        ckpt.apply_weights(self.net, ckpt.load_weights(directory), directory)
        self.net.to(self.device).eval()
        self.checkpoint_dir = directory
        self.meta = meta
        try:
            self._models = [m.points for m in load_object_models(self.class_table)]
        except (FileNotFoundError, ValueError) as exc:
            raise ckpt.CheckpointError(f'object models of checkpoint {directory}: {exc}') \
                from exc
        self._trees = [cKDTree(p) for p in self._models]
        self._icp_models = [subsample_evenly(p, config.icp_model_points) for p in self._models]
        self.icp_config = IcpConfig(config.icp_iterations, config.icp_max_distance,
                                    config.icp_decay)
        threads = config.threads or os.cpu_count() or 1
        self._pool = ThreadPoolExecutor(threads, thread_name_prefix='estimator') \
            if threads > 1 else None

    def reconfigure(self, config):
        """Apply a new EstimatorConfig without reloading when checkpoint and device agree.

        Args:
            config: EstimatorConfig.

        Returns:
            this estimator (changed in place), or a new one if checkpoint or device differ.

        """
        if not isinstance(config, EstimatorConfig):
            raise TypeError('config must be an EstimatorConfig')
        if (config.checkpoint, config.device, config.icp_model_points, config.threads) != (
                self.config.checkpoint, self.config.device, self.config.icp_model_points,
                self.config.threads):
            self.close()
            return Estimator(config)
        self.icp_config = IcpConfig(config.icp_iterations, config.icp_max_distance,
                                    config.icp_decay)
        self.config = config
        return self

    def close(self):
        """Stop the worker threads (the estimator still works, single-threaded)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    def __enter__(self):
        """Enter a with block."""
        return self

    def __exit__(self, *exc):
        """Close on leaving a with block."""
        self.close()

    @property
    def num_points(self):
        """Network input size n."""
        return self.net.config.n_points

    def model_points(self, class_id):
        """Return (N, 3) float32 model points of a class, metres, object frame."""
        return self._models[int(class_id)]

    def _check_class(self, class_id):
        if not 0 <= int(class_id) < len(self.class_table):
            raise ValueError(f'class id {class_id} out of range 0..{len(self.class_table) - 1}')

    @torch.no_grad()
    def predict(self, points, class_ids):
        """Batched network pass.

        Args:
            points: (B, n, 3) float, metres, camera frame: resampled segments.
            class_ids: (B,) int.

        Returns:
            R (B, 3, 3) float64 and t (B, 3) float64 metres.

        """
        points = np.asarray(points, dtype=np.float32)
        class_ids = np.asarray(class_ids, dtype=np.int64)
        if points.ndim != 3 or points.shape[2] != 3 or len(points) != len(class_ids):
            raise ValueError(f'points must be (B, n, 3) matching class_ids, got '
                             f'{points.shape} and {class_ids.shape}')
        for c in class_ids:
            self._check_class(c)
        inputs, mean = encode_segments(points, class_ids, len(self.class_table))
        x = torch.from_numpy(inputs).to(self.device)
        rotation, translation = self.net.predict_pose_matrix(x)
        R = rotation.double().cpu().numpy()
        t = translation.double().cpu().numpy() + mean
        return R, t

    def score(self, class_id, observed, R, t):
        """Fraction of ``observed`` (M, 3, metres) within ``score_radius`` of the posed model."""
        local = (np.asarray(observed, dtype=np.float64) - t) @ R  # into the object frame
        dist, _ = self._trees[int(class_id)].query(local, distance_upper_bound=1.0)
        return float(np.mean(dist <= self.config.score_radius))

    def estimate_segments(self, segments):
        """Estimate poses of already back-projected segments.

        Args:
            segments: list of (class_id, sampled (n, 3), observed (M, 3)) arrays in metres:
                the network input and the full cleaned segment used by ICP and score.

        Returns:
            (list of PoseEstimate, timings dict with ``network`` and ``icp`` seconds).

        """
        if not segments:
            return [], {'network': 0.0, 'icp': 0.0}
        t0 = time.perf_counter()
        R, t = self.predict(np.stack([s[1] for s in segments]), [s[0] for s in segments])
        t1 = time.perf_counter()
        out = list(self._map(lambda i: self.refine(int(segments[i][0]), segments[i][2], R[i],
                                                   t[i], i), range(len(segments))))
        return out, {'network': t1 - t0, 'icp': time.perf_counter() - t1}

    def _map(self, fn, items):
        """Ordered map over a thread pool (k-d trees and BLAS release the GIL)."""
        items = list(items)
        if self._pool is None or len(items) < 2:
            return [fn(x) for x in items]
        return list(self._pool.map(fn, items))

    def refine(self, class_id, observed, R0, t0, index=0):
        """Refine a pose with ICP (if enabled) and score it.

        Args:
            class_id: class index.
            observed: (M, 3) float, metres, camera frame: the cleaned segment.
            R0: (3, 3) initial rotation.
            t0: (3,) initial translation, metres.
            index: segment index stored in the estimate.

        Returns:
            PoseEstimate.

        """
        self._check_class(class_id)
        R, t, fitness, rmse = R0, t0, 0.0, 0.0
        if self.config.icp and self.config.icp_iterations > 0:
            res = refine_pose(self._icp_models[class_id], observed, R0, t0, self.icp_config)
            R, t, fitness, rmse = res.R, res.t, res.fitness, res.inlier_rmse
        return PoseEstimate(class_id, self.class_table.names[class_id], R, t,
                            self.score(class_id, observed, R, t), fitness, rmse, R0, t0,
                            index)

    def estimate_frame(self, depth, K, segments, depth_scale=None, rng=None):
        """Back-project every segment of a frame and estimate all poses in one pass.

        Args:
            depth: (H, W) uint16 (with ``depth_scale`` metres per unit) or float32 metres.
            K: (3, 3) camera intrinsics.
            segments: list of (class_id, mask (H, W) bool).
            depth_scale: metres per unit for integer depth (0.001 for millimetres).
            rng: numpy.random.Generator for resampling (default: seeded with 0).

        Returns:
            FrameResult; segments that cannot be used are listed in ``rejected`` as
            (segment index, SegmentRejected).

        """
        rng = np.random.default_rng(0) if rng is None else rng
        t0 = time.perf_counter()
        cfg = replace(self.config.segment, n=self.num_points)
        for class_id, _mask in segments:
            self._check_class(class_id)
        rngs = rng.spawn(len(segments))  # one stream per segment: order-independent

        def prepare(i):
            try:
                return prepare_segment(depth, K, segments[i][1], cfg, rngs[i],
                                       depth_scale=depth_scale)
            except SegmentRejected as exc:
                return exc
        accepted, rejected, index = [], [], []
        for i, seg in enumerate(self._map(prepare, range(len(segments)))):
            if isinstance(seg, SegmentRejected):
                rejected.append((i, seg))
                continue
            accepted.append((int(segments[i][0]), seg.points, seg.cleaned))
            index.append(i)
        t1 = time.perf_counter()
        estimates, timings = self.estimate_segments(accepted)
        estimates = [_with_index(e, index[k]) for k, e in enumerate(estimates)]
        timings = {'backprojection': t1 - t0, **timings, 'total': time.perf_counter() - t0}
        return FrameResult(estimates, rejected, timings)


def _with_index(estimate, index):
    return replace(estimate, segment_index=index)
