# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""The tracker's cheap updates of live tracks: masked, depth-only, and their colour step.

A mixin of :class:`~cloudaae_ros.inference.tracker.Tracker` (it uses the tracker's
``estimator``, ``config``, ``_holds`` and ``_commit``): the cheap path of a matched track
(:meth:`TrackedUpdates._track_poses`: the search's ICP stages from the predicted and the
last pose), the depth-only update of a track without a segment (:meth:`_depth_only`: two
cuts from the depth image around its pose, ``inference.predicted_segments``), and the
final ICP of both, before which a colour image weighs the track's symmetry twins
(:meth:`_finish`, ``inference.twin_evidence``). See the tracker's module docstring, steps
3, 5 and its colour paragraph.
"""

import copy
from dataclasses import replace

import numpy as np

from cloudaae_ros.geometry.backprojection import backproject, depth_to_metres
from cloudaae_ros.inference.class_colours import class_colour_model, depth_separates
from cloudaae_ros.inference.colour_check import ColourConfig
from cloudaae_ros.inference.predicted_segments import predicted_segments
from cloudaae_ros.inference.results import PreparedFrame
from cloudaae_ros.inference.twin_evidence import twin_leads, TwinEvidence

_QUICK_POINTS = 1024  # points of a depth-only track's first (wide) cut


class TrackedUpdates:
    """Cheap updates of live tracks (a mixin of Tracker)."""

    def _depth_only(self, depth, K, depth_scale, tracks, claimed, stamp, rng, image=None):
        """Depth-only updates of ``tracks``; return the verified estimates (index -1).

        Two cuts: the wide one around the predicted pose takes the search's ICP stages
        from the predicted and the last pose; the tight one around that pose
        (``segment.tight()``) takes the paper's ICP and is verified.
        """
        if not self.config.depth_only or not tracks:
            return []
        est, seg = self.estimator, self.config.segment
        metres = depth_to_metres(depth, depth_scale)  # (H, W)
        near, far = est.config.segment.depth_range
        metres[(metres < near) | (metres > far)] = 0.0
        poses = [tr.predict(stamp, self.config.velocity) for tr in tracks]
        prepared, owners = self._cut(metres, K, tracks, poses, claimed, seg, rng, quick=True)
        if not owners:
            return []
        rows = sorted(owners)
        R_s = np.stack([np.stack([poses[tracks.index(owners[j])][0], owners[j].R]) for j in rows])
        t_s = np.stack([np.stack([poses[tracks.index(owners[j])][1], owners[j].t]) for j in rows])
        R_s, t_s, _score = est.search.refine_starts(  # (S, 2, 3, 3), (S, 2, 3), best first
            [(c, o) for c, _s, o in prepared.segments], R_s, t_s, prepared.tensors)
        moved = {id(owners[j]): (R_s[i, 0], t_s[i, 0]) for i, j in enumerate(rows)
                 if np.all(np.isfinite(R_s[i, 0])) and np.all(np.isfinite(t_s[i, 0]))}
        tracks = [tr for tr in tracks if id(tr) in moved]
        prepared, owners = self._cut(metres, K, tracks, [moved[id(tr)] for tr in tracks],
                                     claimed, seg.tight(), rng)
        if not owners:
            return []
        rows = sorted(owners)
        observed = [(c, o) for c, _s, o in prepared.segments]
        R0 = np.stack([moved[id(owners[j])][0] for j in rows])  # (S, 3, 3)
        t0 = np.stack([moved[id(owners[j])][1] for j in rows])  # (S, 3)
        final = self._finish(observed, R0, t0, prepared.tensors, rows, image,
                             [owners[j] for j in rows])
        return [replace(self._commit(e.segment_index, e, owners[e.segment_index], prepared,
                                     stamp, False), segment_index=-1)
                for e in final if self._holds(owners[e.segment_index], e)]

    def _cut(self, metres, K, tracks, poses, claimed, config, rng, quick=False):
        """Cut and prepare the tracks' segments at ``poses``; return (prepared, owners).

        ``quick``: the cut's points are back-projected and subsampled without the cleaning
        of :meth:`Estimator.prepare_frame` (the cut is already depth-consistent; the tight
        cut that is verified is cleaned).
        """
        est = self.estimator
        masks = predicted_segments(metres, K, [(est.model_points(tr.class_id), R, t)
                                               for tr, (R, t) in zip(tracks, poses)],
                                   claimed, config)
        rows = [k for k, m in enumerate(masks) if m is not None]
        if not rows:
            return None, {}
        if not quick:
            prepared = est.prepare_frame(metres, K, [(tracks[k].class_id, masks[k])
                                                     for k in rows], None, rng, erode=False)
            return prepared, {j: tracks[rows[i]] for j, i in enumerate(prepared.index)}
        rng = np.random.default_rng(0) if rng is None else rng
        segments, kept = [], []
        for k in rows:
            points = backproject(metres, K, masks[k])  # (M, 3) metres
            if len(points) < est.config.segment.min_points:
                continue
            if len(points) > _QUICK_POINTS:
                points = points[rng.choice(len(points), _QUICK_POINTS, replace=False)]
            segments.append((tracks[k].class_id, points, points))
            kept.append(k)
        if not kept:
            return None, {}
        tensors = est._frame_tensors(metres, K, [masks[k] for k in kept], None)
        prepared = PreparedFrame(segments, kept, [masks[k] for k in kept], [], tensors, 0.0)
        return prepared, {j: tracks[k] for j, k in enumerate(kept)}

    def _finish(self, observed, R, t, frame, rows, image, tracks):
        """Tracked poses' final ICP and score, their twins weighed by colour first.

        A twin that colour moves a track to must verify as well as the pose it replaces
        (within ``ColourConfig.depth_margin``): one that depth can tell apart is not a twin
        (an object only nearly symmetric), and the track stays.

        Args:
            observed: list of (class_id, (M, 3) metres) per segment; R: (S, 3, 3) and
                t: (S, 3) metres, one start per segment (changed in place by the colour).
            frame: FrameTensors of the segments or None; rows: positions to finish.
            image: ColourImage or None.
            tracks: the Track of each row (its colour evidence).

        Returns:
            list of PoseEstimate (``colour``: 'colour' when the track moved to a twin,
            'kept' when colour was weighed, '' without).

        """
        rows, owner = list(rows), dict(zip(rows, tracks))
        R_depth, t_depth, said, before = R.copy(), t.copy(), {}, {}
        for i in rows if image is not None else ():
            before[i] = copy.deepcopy(owner[i].evidence)
            said[i] = self._weigh_twins(image, observed[i], R, t, i, owner[i])
        icp = replace(self.estimator.config.icp, iterations=self.config.track_icp_iterations)
        out, _failed = self.estimator.finish_poses(observed, R, t, frame, rows, icp)
        out = {e.segment_index: e for e in out}
        moved = [i for i in rows if said.get(i) == 'colour']
        back = depth_separates(self.estimator, observed, R_depth, t_depth, frame,
                               [out[i] for i in moved if i in out], ColourConfig.depth_margin,
                               icp)
        lost = [i for i in moved if i not in out]
        if lost:  # colour's pose failed its ICP: the depth choice
            found, _failed = self.estimator.finish_poses(observed, R_depth, t_depth, frame,
                                                         lost, icp)
            back.update({e.segment_index: e for e in found})
        for i, e in back.items():
            out[i], said[i], owner[i].evidence = e, 'kept', before[i]
        return [replace(out[i], colour=said.get(i, '')) for i in rows if i in out]

    def _weigh_twins(self, image, observed, R, t, i, track):
        """Add a frame's colour leads to the track's evidence; move R[i], t[i] if it wins."""
        class_id, points = observed
        model = class_colour_model(self.estimator, class_id)
        twins = self.estimator.twins(class_id)
        if model is None or twins.trivial:
            return ''
        R_c, t_c, lead = twin_leads(image, points, model, twins, R[i], t[i])
        if track.evidence is None:
            track.evidence = TwinEvidence(self.config.evidence)
        move = track.evidence.update(R_c, lead)
        if move:
            R[i], t[i] = R_c[move], t_c[move]
        return 'colour' if move else 'kept'

    def _track_poses(self, observed, frame, rows, pairs, stamp, image=None):
        """Cheap path: the search's ICP stages from predicted and last poses, then ICP."""
        est = self.estimator
        R0 = np.stack([np.stack([pairs[k].predict(stamp, self.config.velocity)[0], pairs[k].R])
                       for k in rows])  # (S, 2, 3, 3)
        t0 = np.stack([np.stack([pairs[k].predict(stamp, self.config.velocity)[1], pairs[k].t])
                       for k in rows])  # (S, 2, 3)
        sub = [observed[k] for k in rows]
        frame_sub = frame_subset(frame, rows)
        R, t, _score = est.search.refine_starts(sub, R0, t0, frame_sub)
        out = self._finish(sub, R[:, 0], t[:, 0], frame_sub, range(len(rows)), image,
                           [pairs[k] for k in rows])
        return {rows[e.segment_index]: replace(e, segment_index=rows[e.segment_index])
                for e in out}


def frame_subset(frame, rows):
    """Return the frame tensors restricted to the masks of ``rows``, or None."""
    return None if frame is None else frame.subset(rows)
