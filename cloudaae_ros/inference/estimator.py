# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Pose estimation from depth segments: batched network pass, refinement (SPEC section 5).

Refinement (``EstimatorConfig.refinement``):

* ``none``: the network's pose;
* ``icp``: the paper's ICP (``geometry.icp.refine_pose``) from the network's pose;
* ``hypotheses`` (default): the coarse search of ``inference.hypotheses`` (rotation
  hypotheses, batched coarse ICP, verification against the depth frame), then the
  paper's ICP from the best hypothesis.

The confidence ``score`` of an estimate, in [0, 1], is the verification score of the
final pose (``inference.verification``): the fraction of the segment's points within
``hypotheses.inlier_distance`` (5 mm) of the posed model, times the fraction of the posed
model's visible surface points on valid depth that agree with the frame (within
``hypotheses.depth_tolerance`` of the measured depth and inside the mask). Without a
depth frame (``estimate_segments`` without ``frame``) it is the first factor alone. On the
rendered test set of the README's model card, right poses (ADD-S < 10 % of the diameter)
score 0.63 / 0.91 / 0.99 (5th percentile / median / 95th); wrong ones mostly lower.
"""

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
import os
import time

import numpy as np
from scipy.spatial import cKDTree
import torch

from cloudaae_ros.model import checkpoint as ckpt
from cloudaae_ros.model.device import resolve_device, synchronize
from cloudaae_ros.geometry.backprojection import SegmentConfig, SegmentRejected
from cloudaae_ros.geometry.icp import IcpConfig, refine_pose
from cloudaae_ros.inference.class_colours import keep_depth_choice, rerank_by_colour
from cloudaae_ros.inference.covariance import pose_covariance
from cloudaae_ros.inference.frame_estimation import FrameEstimation
from cloudaae_ros.inference.symmetry import SymmetryTwins
from cloudaae_ros.inference.hypotheses import HypothesisConfig, HypothesisSearch
from cloudaae_ros.inference.segment_search import alternative_poses, attempt as _attempt, \
    ErrorLog, raise_if_all_failed, search_isolated
from cloudaae_ros.inference.starting_poses import segment_start
from cloudaae_ros.inference.results import FrameResult, PoseEstimate, PreparedFrame  # noqa: F401
from cloudaae_ros.model.kernels import warm_up as warm_up_kernels
from cloudaae_ros.model.network import CloudAAE, NetworkConfig
from cloudaae_ros.data.object_models import ClassTable, load_object_models, subsample_evenly
from cloudaae_ros.resources import default_checkpoint
from cloudaae_ros.data.synthesis import encode_segments

REFINEMENTS = ('none', 'icp', 'hypotheses')
ALTERNATIVE_MARGIN = 0.05  # a searched pose this near the best score is an alternative
SAME_POSE = float(np.radians(15.0))  # ... unless this near the best (or a listed twin of it)


@dataclass(frozen=True)
class EstimatorConfig:
    """Estimator knobs.

    Attributes:
        checkpoint: checkpoint directory or run directory ('' = the bundled model).
        device: auto, cpu, cuda or cuda:N (CPU when CUDA is absent).
        refinement: 'none', 'icp' or 'hypotheses' (see the module docstring).
        icp: IcpConfig of the paper's ICP (iterations 0 = no ICP).
        hypotheses: HypothesisConfig of the coarse search and of the score.
        icp_model_points: model points ICP aligns (evenly subsampled; 0 = all of them).
        threads: worker threads for per-segment work (0 = one per CPU core, 1 = none).
        segment: SegmentConfig for back-projection and cleaning.
        network_off: names of network classes posed without the network (as mesh-only
            objects are: rotations from the search's fixed set and principal axes, the
            translation from the segment).
        covariance: give each estimate its 6x6 pose covariance
            (``inference.covariance``: the final ICP's fit, the class's symmetries, and the
            search's poses within ``ALTERNATIVE_MARGIN`` of the best score).

    """

    checkpoint: str = ''
    device: str = 'auto'
    refinement: str = 'hypotheses'
    icp: IcpConfig = field(default_factory=IcpConfig)
    hypotheses: HypothesisConfig = field(default_factory=HypothesisConfig)
    icp_model_points: int = 0
    threads: int = 0
    segment: SegmentConfig = field(default_factory=SegmentConfig)
    network_off: tuple = ()
    covariance: bool = True

    def __post_init__(self):
        """Validate ranges."""
        resolve_device(self.device, check_only=True)
        if isinstance(self.network_off, str) or not all(
                isinstance(n, str) for n in self.network_off):
            raise TypeError(f'network_off must be a tuple of class names, got '
                            f'{self.network_off!r}')
        object.__setattr__(self, 'network_off', tuple(self.network_off))
        if self.refinement not in REFINEMENTS:
            raise ValueError(f'refinement must be one of {", ".join(REFINEMENTS)}, got '
                             f'{self.refinement!r}')
        for name, kind in (('icp', IcpConfig), ('hypotheses', HypothesisConfig),
                           ('segment', SegmentConfig)):
            if not isinstance(getattr(self, name), kind):
                raise TypeError(f'{name} must be a {kind.__name__}, got '
                                f'{type(getattr(self, name)).__name__}')
        if self.icp_model_points < 0:
            raise ValueError(f'icp_model_points must be >= 0, got {self.icp_model_points}')
        if self.threads < 0:
            raise ValueError(f'threads must be >= 0, got {self.threads}')


class Estimator(FrameEstimation):
    """Load a checkpoint and estimate poses of segmented objects."""

    def __init__(self, config=EstimatorConfig()):
        """Load the checkpoint onto the configured device.

        Raises:
            FileNotFoundError: the checkpoint is missing.
            CheckpointError: the checkpoint is corrupt or does not match its config.
            RuntimeError (or TypeError): on a GPU, the warm-up failed: the device cannot
                run the network or the search (the real error, at start-up).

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
        if self.device.type == 'cpu':
            warm_up_kernels()  # the network's CPU kernels compile now, not on a frame
        self.errors = ErrorLog()  # search errors (not the segments' fault), one log per type
        self.checkpoint_dir = directory
        self.meta = meta
        self.network_classes = len(self.class_table)  # classes the network was trained on
        self.mesh_objects = ()
        try:
            self._models = [m.points for m in load_object_models(self.class_table)]
        except (FileNotFoundError, ValueError) as exc:
            raise ckpt.CheckpointError(f'object models of checkpoint {directory}: {exc}') \
                from exc
        self._grids = {}  # nearest-point grids, kept across reconfigurations
        self._twins = {}
        self._index_models()
        threads = config.threads or os.cpu_count() or 1
        self._pool = ThreadPoolExecutor(threads, thread_name_prefix='estimator') \
            if threads > 1 else None
        if self.device.type != 'cpu':  # a GPU loads kernels on first use: now, not on a frame
            self.net.warm_up()
            self.search.warm_up()
            synchronize(self.device)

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
        for name in config.network_off:
            self.class_table.id_of(name)  # KeyError naming the known classes
        if config.hypotheses != self.config.hypotheses:
            self.search = HypothesisSearch(self._models, config.hypotheses, self.device,
                                           self._grids)
        if config.refinement == 'hypotheses':
            self.search.prepare()  # builds only grids this configuration has not seen
        self.config = config
        return self

    def _index_models(self):
        """(Re)build the per-class trees, ICP models and search after the models change."""
        self._trees = [cKDTree(p) for p in self._models]
        self._icp_models = [subsample_evenly(p, self.config.icp_model_points)
                            for p in self._models]
        self.search = HypothesisSearch(self._models, self.config.hypotheses, self.device,
                                       self._grids)
        self.search.prepare()  # grids at start-up (or when an object is added)

    def set_objects(self, objects):
        """Pose these mesh-only objects (no training) beside the network's classes.

        Replaces the mesh-only objects of an earlier call; every mesh is checked before
        anything changes, so a bad one leaves the current objects in place.

        Args:
            objects: sequence of data.mesh_objects.MeshObject; their class ids follow the
                network's (``network_classes``, ``network_classes + 1``, ...) in order.

        Returns:
            list of int, the class ids of ``objects``.

        Raises:
            FileNotFoundError / ValueError: a missing or bad mesh, or a duplicate name.

        """
        from cloudaae_ros.data.mesh_objects import load_mesh_object
        objects = tuple(objects)
        points = [load_mesh_object(o) for o in objects]
        base = self.network_classes
        rows = self.class_table.classes[:base] + tuple(
            o.class_info(base + k) for k, o in enumerate(objects))
        table = ClassTable(rows, self.class_table.points_file)  # unique, valid names
        for cache in (self._grids, self._twins):
            for key in [k for k in cache if k[0] >= base]:
                del cache[key]  # grids and symmetries of replaced objects
        self.class_table, self.mesh_objects = table, objects
        self._models = self._models[:base] + points
        self._index_models()
        return list(range(base, base + len(objects)))

    def uses_network(self, class_id):
        """True if the network poses class ``class_id`` (trained on it and not turned off)."""
        return int(class_id) < self.network_classes and \
            self.class_table.names[int(class_id)] not in self.config.network_off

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
            if c >= self.network_classes:
                raise ValueError(f'class {c} ({self.class_table.names[c]}) is a mesh-only '
                                 f'object: the network poses classes 0..'
                                 f'{self.network_classes - 1}')
        inputs, mean = encode_segments(points, class_ids, self.network_classes)
        x = torch.from_numpy(inputs).to(self.device)
        rotation, translation = self.net.predict_pose_matrix(x)
        R = rotation.double().cpu().numpy()
        t = translation.double().cpu().numpy() + mean
        return R, t

    def score(self, class_id, observed, R, t):
        """Fraction of ``observed`` (M, 3, metres) within ``inlier_distance`` of the model."""
        local = (np.asarray(observed, dtype=np.float64) - t) @ R  # into the object frame
        dist, _ = self._trees[int(class_id)].query(local, distance_upper_bound=1.0)
        return float(np.mean(dist <= self.config.hypotheses.inlier_distance))

    def estimate_segments(self, segments, frame=None, search=None, color=None):
        """Estimate poses of already back-projected segments, each segment on its own.

        A segment whose network pose, search or ICP fails (an exception, or a pose that is
        not finite) is rejected alone; the other segments' estimates are unaffected.

        Args:
            segments: list of (class_id, sampled (n, 3), observed (M, 3)) arrays in metres:
                the network input and the full cleaned segment used by ICP and score.
            frame: verification.FrameTensors with one mask per segment (the score then
                includes the consistency with the depth frame), or None.
            search: HypothesisSearch to use instead of the configured one (e.g. a wider
                one from :meth:`make_search`), or None.
            color: colour_check.ColourImage of the frame, or None: each pose, its twins
                and near ties are re-ranked by colour after the search (colour_check).

        Returns:
            FrameResult: estimates (``segment_index`` = position in ``segments``),
            rejected as (position, SegmentRejected with reason 'non_finite',
            'estimation_failed' or 'search_error': a failure not of the segment, see
            ``inference.segment_search``), timings with ``network``, ``hypotheses`` and
            ``icp`` seconds.

        Raises:
            SearchError: every segment failed with the same search error (e.g. CUDA out of
                memory); its ``__cause__`` is the error.

        """
        if not segments:
            return FrameResult([], [], {'network': 0.0, 'hypotheses': 0.0, 'icp': 0.0})
        clock = [time.perf_counter()]
        R, t = self._starts(segments)
        clock.append(time.perf_counter())
        observed = [(int(s[0]), s[2]) for s in segments]
        failed = {i: SegmentRejected('non_finite', len(segments[i][2]),
                                     'the network pose is not finite')
                  for i in range(len(segments))
                  if not (np.all(np.isfinite(R[i])) and np.all(np.isfinite(t[i])))}
        R_start, t_start = R.copy(), t.copy()
        searched = [i for i in range(len(segments)) if i not in failed and (
            self.config.refinement == 'hypotheses' or not self.uses_network(segments[i][0]))]
        alternatives = {}
        if searched:  # mesh-only objects always: their start is only a guess
            alternatives = self._search_isolated(search or self.search, observed, R, t, frame,
                                                 R_start, t_start, failed, searched)
        depth_choice = (R_start.copy(), t_start.copy()) if color is not None else None
        choices = rerank_by_colour(self, color, observed, R_start, t_start, alternatives,
                                   [i for i in range(len(segments)) if i not in failed])
        clock.append(time.perf_counter())
        out, late = self.finish_poses(observed, R_start, t_start, frame,
                                      [i for i in range(len(segments)) if i not in failed],
                                      alternatives=alternatives)
        out = keep_depth_choice(self, observed, depth_choice, frame, choices, out)
        failed.update(late)
        raise_if_all_failed(failed, len(segments))
        out = [replace(e, R_network=R[e.segment_index], t_network=t[e.segment_index],
                       colour=choices[e.segment_index].reason
                       if e.segment_index in choices else '') for e in out]
        return FrameResult(out, sorted(failed.items()),
                           {'network': clock[1] - clock[0], 'hypotheses': clock[2] - clock[1],
                            'icp': time.perf_counter() - clock[2]})

    def finish_poses(self, observed, R0, t0, frame, rows, icp=None, alternatives=None):
        """The paper's ICP from given poses, then the final verification score.

        Args:
            observed: list of (class_id, cleaned (M, 3) float metres) per segment.
            R0: (S, 3, 3) starting rotations; t0: (S, 3) starting translations, metres.
            frame: verification.FrameTensors with one mask per segment, or None.
            rows: positions in ``observed`` to refine.
            icp: IcpConfig instead of the configured one (e.g. fewer iterations), or None.
            alternatives: dict position -> list of (R (3, 3), t (3,) metres) poses the
                verification could not separate from the best (for the covariance).

        Returns:
            (list of PoseEstimate with ``segment_index`` = position, dict position ->
            SegmentRejected for the rows whose ICP failed).

        """
        refined = self._map(lambda i: _attempt(
            lambda: self.refine(observed[i][0], observed[i][1], R0[i], t0[i], i, icp), 'ICP',
            self.errors, len(observed[i][1])), rows)
        out, failed = [], {}
        for i, est in zip(rows, refined):
            if isinstance(est, SegmentRejected):
                failed[i] = est
            else:
                out.append(est)
        out = self._final_scores(observed, out, frame)
        if self.config.covariance:
            icp = self.config.icp if icp is None else icp
            out = self._map(lambda e: self._with_covariance(
                e, observed[e.segment_index][1], icp, (alternatives or {}).get(
                    e.segment_index, ())), out)
        return out, failed

    def _with_covariance(self, estimate, observed, icp, alternatives):
        """Return the estimate with its (6, 6) covariance (unchanged if it cannot be had)."""
        radius = icp.max_distance * icp.decay ** max(icp.iterations - 1, 0)
        try:
            cov = pose_covariance(self._icp_models[estimate.class_id], observed, estimate.R,
                                  estimate.t, radius, self.twins(estimate.class_id),
                                  alternatives)
        except ValueError:
            return estimate
        return replace(estimate, covariance=cov)

    def twins(self, class_id):
        """Return the class's SymmetryTwins (cached per class table)."""
        key = (int(class_id), self.class_table.names[int(class_id)])
        if key not in self._twins:
            self._twins[key] = SymmetryTwins.of_class(self.class_table.classes[int(class_id)])
        return self._twins[key]

    def _starts(self, segments):
        """Network poses where the network poses the class, else a start from the segment.

        Returns:
            R (S, 3, 3) float64 and t (S, 3) float64 metres.

        """
        net = [i for i, s in enumerate(segments) if self.uses_network(s[0])]
        R = np.zeros((len(segments), 3, 3))
        t = np.zeros((len(segments), 3))
        if net:
            R[net], t[net] = self.predict(np.stack([segments[i][1] for i in net]),
                                          [segments[i][0] for i in net])
        for i in sorted(set(range(len(segments))) - set(net)):
            R[i], t[i] = segment_start(self.search.class_model(segments[i][0]), segments[i][2])
        return R, t

    def make_search(self, config):
        """Return a HypothesisSearch with another HypothesisConfig over this model's classes.

        It shares the nearest-point grids of this estimator (built once per voxel).
        """
        return HypothesisSearch(self._models, config, self.device, self._grids)

    def _search_isolated(self, search, observed, R, t, frame, R_out, t_out, failed, rows):
        """See :func:`inference.segment_search.search_isolated` (alternatives per row)."""
        return search_isolated(search, observed, R, t, frame, R_out, t_out, failed, rows,
                               lambda c, Rc, tc, sc: alternative_poses(
                                   self.twins(c), Rc, tc, sc, ALTERNATIVE_MARGIN, SAME_POSE),
                               self.errors)

    def _final_scores(self, observed, estimates, frame):
        """Rescore the final poses against the frame."""
        if not estimates:
            return []
        rows = [e.segment_index for e in estimates]
        scores = self.search.score_poses([observed[i] for i in rows],
                                         np.stack([e.R for e in estimates]),
                                         np.stack([e.t for e in estimates]),
                                         _subset(frame, rows), [e.score for e in estimates])
        return [replace(e, score=float(sc)) for e, sc in zip(estimates, scores)]

    def _map(self, fn, items):
        """Ordered map over a thread pool (k-d trees and BLAS release the GIL)."""
        items = list(items)
        if self._pool is None or len(items) < 2:
            return [fn(x) for x in items]
        return list(self._pool.map(fn, items))

    def refine(self, class_id, observed, R0, t0, index=0, icp=None):
        """Refine a pose with the paper's ICP (unless refinement is 'none') and score it.

        Args:
            class_id: class index.
            observed: (M, 3) float, metres, camera frame: the cleaned segment.
            R0: (3, 3) initial rotation.
            t0: (3,) initial translation, metres.
            index: segment index stored in the estimate.
            icp: IcpConfig instead of the configured one, or None.

        Returns:
            PoseEstimate; its score is the explained fraction (see :meth:`score`).

        """
        self._check_class(class_id)
        icp = self.config.icp if icp is None else icp
        R, t, fitness, rmse = R0, t0, 0.0, 0.0
        if self.config.refinement != 'none' and icp.iterations > 0:
            res = refine_pose(self._icp_models[class_id], observed, R0, t0, icp)
            R, t, fitness, rmse = res.R, res.t, res.fitness, res.inlier_rmse
        return PoseEstimate(class_id, self.class_table.names[class_id], R, t,
                            self.score(class_id, observed, R, t), fitness, rmse, R0, t0,
                            index)


def _subset(frame, rows):
    """Return the frame tensors restricted to the masks of ``rows`` (list of int), or None."""
    return None if frame is None else frame.subset(rows)
