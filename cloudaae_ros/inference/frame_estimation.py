# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""A whole depth frame through the estimator: its segments back-projected, then estimated.

:class:`FrameEstimation` is the frame-level part of
:class:`~cloudaae_ros.inference.estimator.Estimator` (a mix-in it inherits):
:meth:`~FrameEstimation.prepare_frame` back-projects and cleans each segment of a depth
image (one random stream per segment, so the result does not depend on their order) and
builds the frame's verification tensors; :meth:`~FrameEstimation.estimate_frame` then
estimates every usable segment in one batched pass. The tracker calls the two steps
apart (``prepare_frame`` first, then its own updates).
"""

from dataclasses import replace
import time

import numpy as np
import torch

from cloudaae_ros.geometry.backprojection import COMPONENT_AUTO, depth_to_metres, ERODE_AUTO, \
    prepare_segment, SegmentRejected
from cloudaae_ros.inference.class_colours import colour_image
from cloudaae_ros.inference.results import FrameResult, PreparedFrame
from cloudaae_ros.inference.verification import FrameTensors


class FrameEstimation:
    """Frame-level estimation, a mix-in of the Estimator.

    It uses the Estimator's ``config``, ``device``, ``num_points``, ``estimate_segments``,
    ``_check_class`` and ``_map``.
    """

    def estimate_frame(self, depth, K, segments, depth_scale=None, rng=None, color=None):
        """Back-project every segment of a frame and estimate all poses in one pass.

        Args:
            depth: (H, W) uint16 (with ``depth_scale`` metres per unit) or float32 metres.
            K: (3, 3) camera intrinsics.
            segments: list of (class_id, mask (H, W) bool).
            depth_scale: metres per unit for integer depth (0.001 for millimetres).
            rng: numpy.random.Generator for resampling (default: seeded with 0).
            color: (H, W, 3) uint8 RGB image registered to ``depth`` (same size and K), or
                None (depth alone); see :meth:`estimate_segments`.

        Returns:
            FrameResult; segments that cannot be used are listed in ``rejected`` as
            (segment index, SegmentRejected).

        """
        prepared = self.prepare_frame(depth, K, segments, depth_scale, rng)
        t1 = time.perf_counter()
        result = self.estimate_segments(prepared.segments, prepared.tensors,
                                        color=colour_image(color, K, np.shape(depth)))
        estimates = [_with_index(e, prepared.index[e.segment_index]) for e in result.estimates]
        rejected = prepared.rejected + [(prepared.index[k], exc) for k, exc in result.rejected]
        timings = {'backprojection': prepared.seconds, **result.timings,
                   'total': prepared.seconds + time.perf_counter() - t1}
        return FrameResult(estimates, sorted(rejected, key=lambda r: r[0]), timings)

    def prepare_frame(self, depth, K, segments, depth_scale=None, rng=None, erode=True):
        """Back-project and clean every segment of a frame (the first step of estimation).

        Args:
            depth, K, segments, depth_scale, rng: as :meth:`estimate_frame`.
            erode: leave out each mask's border (:func:`erode_px`); False for masks cut
                from the depth frame itself (a track's predicted segment), whose border
                pixels already agree with the depth.

        Returns:
            PreparedFrame of the usable segments (in input order) and the rejected ones.

        """
        rng = np.random.default_rng(0) if rng is None else rng
        t0 = time.perf_counter()
        cfg = replace(self.config.segment, n=self.num_points,
                      erode_px=erode_px(self.config.segment, self.config.refinement)
                      if erode else 0,
                      min_component=min_component(self.config.segment,
                                                  self.config.refinement))
        for class_id, _mask in segments:
            self._check_class(class_id)
        rngs = rng.spawn(len(segments))  # one stream per segment: order-independent

        def prepare(i):
            try:
                return prepare_segment(depth, K, segments[i][1], cfg, rngs[i],
                                       depth_scale=depth_scale)
            except SegmentRejected as exc:
                return exc
        accepted, rejected, index, masks = [], [], [], []
        for i, seg in enumerate(self._map(prepare, range(len(segments)))):
            if isinstance(seg, SegmentRejected):
                rejected.append((i, seg))
                continue
            accepted.append((int(segments[i][0]), seg.points, seg.cleaned))
            index.append(i)
            masks.append(np.asarray(segments[i][1]).astype(bool, copy=False))
        tensors = self._frame_tensors(depth, K, masks, depth_scale) if masks else None
        return PreparedFrame(accepted, index, masks, rejected, tensors,
                             time.perf_counter() - t0)

    def _frame_tensors(self, depth, K, masks, depth_scale):
        """Return the FrameTensors of a frame (depth metres, 0 outside depth_range; masks; K)."""
        metres = depth_to_metres(depth, depth_scale)  # (H, W)
        near, far = self.config.segment.depth_range
        metres[(metres < near) | (metres > far)] = 0.0
        return FrameTensors(torch.from_numpy(metres).to(self.device),
                            torch.from_numpy(np.stack(masks)).to(self.device),
                            torch.as_tensor(np.asarray(K, np.float32), device=self.device))


#: ``SegmentConfig.erode_px`` ERODE_AUTO by refinement, pixels. Measured on 2026-12-22
#: (model card, "The real frames against their rendered twins"): 1 px raised the network's
#: pose and the paper's ICP on the real frames (89.3 -> 90.8, 91.9 -> 93.0 AUC ADD-S) and the
#: rendered test set (88.4 -> 88.9, 90.4 -> 91.0); with the hypotheses search it moved the
#: real frames' tracking 97.9 -> 97.5 (box twins) and the demo's ADD(-S) 24/24 -> 22/24.
ERODE_BY_REFINEMENT = {'none': 1, 'icp': 1, 'hypotheses': 0}


def _by_refinement(value, auto, table, refinement):
    """``value``, or when it is ``auto`` the ``table`` entry (dict) of ``refinement``."""
    if value != auto:
        return value
    if refinement not in table:
        raise ValueError(f'unknown refinement {refinement!r}: one of {sorted(table)}')
    return table[refinement]


def erode_px(segment, refinement):
    """The mask erosion of a SegmentConfig for a refinement (ERODE_AUTO resolved), pixels."""
    return _by_refinement(segment.erode_px, ERODE_AUTO, ERODE_BY_REFINEMENT, refinement)


#: ``SegmentConfig.min_component`` COMPONENT_AUTO by refinement. Chosen on 2026-12-22 on
#: the rendered test set, whole and with masks spoilt as a segmentation network's (model
#: card, "The segments' small components"); the hypotheses search, which scores every
#: segment point, keeps them all (its tables were measured without the filter). Resolved
#: by the estimator's refinement, like the erosion: with ``none`` or ``icp``, mesh-only
#: objects, which are always searched, get the filtered (and eroded) segments too.
COMPONENT_BY_REFINEMENT = {'none': 0.1, 'icp': 0.1, 'hypotheses': 0.0}


def min_component(segment, refinement):
    """The small-component fraction of a SegmentConfig for a refinement (auto resolved)."""
    return _by_refinement(segment.min_component, COMPONENT_AUTO, COMPONENT_BY_REFINEMENT,
                          refinement)


def _with_index(estimate, index):
    return replace(estimate, segment_index=index)
