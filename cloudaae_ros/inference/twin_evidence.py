# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""A track's colour evidence about its symmetry twins, summed over the frames it is seen.

On one frame the colour of a near-plain side (the mustard bottle's back, a box's end) can
favour a false twin by more than the frame-by-frame margin of ``inference.colour_check``;
a track sees the same object on many frames. Each frame (:meth:`TwinEvidence.update`) the
twins of the track's pose (``colour_check.twin_poses``) are scored against the image, and
each twin's lead over the current pose (score difference, counted only where both are
scored on ``min_points`` points and their predicted colours differ by ``min_difference``:
flat twins give no evidence) is added to a running sum that decays by ``decay`` per frame.
The track moves to a twin only when its summed lead reaches ``threshold`` and it leads on
this frame too; the sums are then re-expressed from the new pose (the twin set is a group,
so every twin of the new pose is a twin of the old one), the way back starting at minus the
lead that won. A track's own history thus outvotes one misleading frame, and small leads
that agree frame after frame add up.
"""

from dataclasses import dataclass

import numpy as np

from cloudaae_ros.inference.colour_check import ColourConfig, colour_scores, \
    segment_colours, twin_poses


@dataclass(frozen=True)
class EvidenceConfig:
    """How a track sums colour evidence.

    Attributes:
        decay: in [0, 1), weight of the past sum on each new frame (0.7: a lead seen on
            every frame sums to 3.3 times itself).
        threshold: summed lead (colour score units, see ``colour_check``) that moves the
            track to a twin (> 0; twice the frame-by-frame margin).

    """

    decay: float = 0.7
    threshold: float = 0.06

    def __post_init__(self):
        """Validate ranges."""
        if not (0.0 <= self.decay < 1.0 and self.threshold > 0.0):
            raise ValueError(f'decay must be in [0, 1) and threshold > 0, got {self.decay}, '
                             f'{self.threshold}')


def twin_leads(image, observed, model, twins, R, t, config=ColourConfig()):
    """Each twin's colour lead over a pose on one frame.

    Args:
        image: colour_check.ColourImage of the frame.
        observed: (M, 3) float, metres, camera frame: the segment's measured points.
        model: colour_check.ColourModel of the class.
        twins: inference.symmetry.SymmetryTwins of the class.
        R: (3, 3) float rotation, object to camera; t: (3,) float metres.
        config: ColourConfig (points, tolerance, turn_step, min_difference, min_points).

    Returns:
        (R (C, 3, 3) float64 and t (C, 3) float64 metres: the twins, row 0 the pose;
        lead (C,) float64: score minus row 0's, 0 where not counted (row 0 always 0)).

    """
    Rc, tc = twin_poses(twins, R, t, config.turn_step)
    points, colours = segment_colours(image, observed, config.points)
    scores, counts, predicted, valid = colour_scores(points, colours, model, Rc, tc,
                                                     config.tolerance)  # (C,) each
    both = valid & valid[:1]  # (C, P)
    n = both.sum(1)  # (C,)
    gap = np.abs(predicted - predicted[:1]).mean(-1)  # (C, P)
    difference = (gap * both).sum(1) / np.maximum(n, 1)  # (C,)
    enough = max(config.min_points, 1)
    counted = (counts >= enough) & (counts[0] >= enough) & (n >= enough) & \
        (difference >= config.min_difference)
    lead = np.where(counted, scores - scores[0], 0.0)
    lead[0] = 0.0
    return Rc, tc, lead


class TwinEvidence:
    """The summed colour leads of a track's twins (see the module docstring)."""

    def __init__(self, config=EvidenceConfig()):
        """Start with no evidence."""
        if not isinstance(config, EvidenceConfig):
            raise TypeError(f'config must be an EvidenceConfig, got {type(config).__name__}')
        self.config = config
        self.lead = None  # (C,) float64, summed leads over the current pose's twins

    def update(self, R_twins, lead):
        """Add one frame's leads; return the twin to move to (0: stay).

        Args:
            R_twins: (C, 3, 3) float, the twins of the current pose (row 0 the pose), in
                the order :func:`twin_leads` gives them.
            lead: (C,) float, this frame's leads (row 0: 0).

        Returns:
            int, the row of ``R_twins`` the track moves to (0: it stays). After a move
            the sums are over the new pose's twins.

        """
        R_twins = np.asarray(R_twins, np.float64)
        lead = np.asarray(lead, np.float64)
        if R_twins.ndim != 3 or R_twins.shape[1:] != (3, 3) or lead.shape != (len(R_twins),):
            raise ValueError(f'R_twins must be (C, 3, 3) and lead (C,), got {R_twins.shape} '
                             f'and {lead.shape}')
        if self.lead is None or len(self.lead) != len(lead):
            self.lead = np.zeros(len(lead))
        self.lead = self.config.decay * self.lead + lead
        best = int(np.argmax(self.lead))
        if best == 0 or self.lead[best] < self.config.threshold or lead[best] <= 0.0:
            return 0
        self.lead = self.lead[_rekey(R_twins, best)] - self.lead[best]
        return best


def _rekey(R_twins, j):
    """Row k of the old twins that is row m of twin ``j``'s twins, for every m: (C,) int.

    The twins of twin j are R_j R_0^T R_m; the nearest old twin (largest trace of
    R_k^T R) is the same pose up to the turn sampling.
    """
    rel = np.einsum('ji,cjk->cik', R_twins[0], R_twins)  # (C, 3, 3): R_0^T R_c
    moved = np.einsum('ij,cjk->cik', rel[j], rel)  # (C, 3, 3): rel_j rel_m
    return np.argmax(np.einsum('kij,mij->mk', rel, moved), axis=1)  # (C,)
