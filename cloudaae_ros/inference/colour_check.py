# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Colour settles what depth cannot: a pose's symmetry twins and near ties, by the image.

Depth cannot tell a box from its half turn or a can from its turns about its axis; their
print can. Given a colour image registered to the depth image (same size and intrinsics),
:func:`rerank_pose` takes the pose that depth chose, its symmetry twins
(``inference.symmetry.SymmetryTwins``; a continuous axis sampled every ``turn_step``
degrees) and the search's near ties (and their twins), and keeps the one whose model
colour matches the image best, or the depth choice when the evidence is weak.

The comparison (:func:`colour_scores`), batched over the candidates: the segment's
measured points (inside its mask, on valid depth: only what the camera sees of this
object, so occlusion needs no model) are taken into each candidate's object frame; those
within ``tolerance`` of the posed model surface (the visible model points that agree with
the measured depth, as ``inference.verification`` counts them) get the colour of the
nearest model point (smoothed over its ``neighbours``). The score is the mean of two
normalised cross-correlations between the image's colours at those pixels (blurred by
``image_sigma``) and the model's: per RGB channel (blind to each channel's gain and offset:
exposure and white balance) and of the chromaticity r / (r + g + b), g / (r + g + b)
(blind to shading as well). Both are in [-1, 1].

The decision (:func:`choose_pose`): the best-scoring candidate replaces the depth choice
only when it scores at least ``margin`` more, both are scored on ``min_points`` points or
more, and their predicted colours differ by ``min_difference`` on average where both are
scored: a flat model (one colour all over, e.g. the foam brick) or a twin that looks the
same leaves the depth choice alone. See ``models/ycbv_default/README.md`` for what it
settles per object on the real frames.
"""

from dataclasses import dataclass
import numpy as np
from scipy.spatial import cKDTree

from cloudaae_ros.geometry.rotations import axis_angle_to_matrix

CHROMA_EPS = 0.03  # added to r + g + b: dark pixels' chromaticity is noise
REASONS = ('colour', 'kept', 'flat', 'few_points', 'single', 'separable')


@dataclass(frozen=True)
class ColourConfig:
    """Colour comparison knobs.

    Attributes:
        image_sigma: Gaussian blur of the colour image, pixels (0 = none).
        points: segment points compared (evenly subsampled; 0 = all).
        tolerance: metres; a segment point within this of the posed model is scored.
        turn_step: degrees between the sampled turns about a continuous symmetry axis
            (every 10 degrees: 5 at most from the right turn, 4.4 mm on the master chef
            can's label; sampled every 30, then 10 about the best, it chose the can's
            false twin 150 degrees away in 8 of 20 real frames).
        neighbours: each model point's colour is the mean of its this many nearest.
        margin: score a candidate must gain over the depth choice to replace it.
        min_difference: mean absolute difference (0..1 RGB) of the two candidates'
            predicted colours below which they look the same (a flat model).
        min_points: fewest scored points of either candidate.
        depth_margin: a pose colour chose must verify (by depth, after its ICP) within
            this of the depth choice (``class_colours.keep_depth_choice``).

    """

    image_sigma: float = 1.5
    points: int = 1500
    tolerance: float = 0.01
    turn_step: float = 10.0
    neighbours: int = 16
    margin: float = 0.03
    min_difference: float = 0.04
    min_points: int = 50
    depth_margin: float = 0.1

    def __post_init__(self):
        """Validate ranges."""
        for name in ('points', 'neighbours', 'min_points'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
                raise ValueError(f'{name} must be an int >= 0, got {value!r}')
        if self.neighbours < 1:
            raise ValueError(f'neighbours must be >= 1, got {self.neighbours}')
        if not (self.tolerance > 0 and 0 < self.turn_step <= 180):
            raise ValueError(f'tolerance must be > 0 m and turn_step in (0, 180] degrees, got '
                             f'{self.tolerance}, {self.turn_step}')
        if not (self.image_sigma >= 0 and self.margin >= 0 and self.min_difference >= 0 and
                self.depth_margin >= 0):
            raise ValueError('image_sigma, margin, min_difference and depth_margin must be >= 0')


class ColourImage:
    """A colour image registered to the depth image, blurred once for the comparisons.

    Attributes:
        rgb: (H, W, 3) uint8 RGB, blurred by ``sigma`` pixels.
        K: (3, 3) float64 intrinsics, pixels (the depth image's).

    """

    def __init__(self, image, K, shape=None, sigma=ColourConfig.image_sigma):
        """Check and blur the image.

        Args:
            image: (H, W, 3) uint8 RGB.
            K: (3, 3) float intrinsics, pixels.
            shape: (H, W) of the depth image it must match, or None.
            sigma: Gaussian blur, pixels (0 = none).

        Raises:
            TypeError: not a uint8 array. ValueError: not (H, W, 3), or another size than
                the depth image, or bad K.

        """
        import cv2
        from cloudaae_ros.geometry.backprojection import check_intrinsics
        image = np.asarray(image)
        if image.dtype != np.uint8:
            raise TypeError(f'colour image must be uint8 RGB, got dtype {image.dtype}')
        if image.ndim != 3 or image.shape[2] != 3:
            raise ValueError(f'colour image must be (H, W, 3) RGB, got shape {image.shape}')
        if shape is not None and tuple(image.shape[:2]) != tuple(shape)[:2]:
            raise ValueError(f'colour image is {image.shape[1]}x{image.shape[0]}, the depth '
                             f'image {shape[1]}x{shape[0]}: they must be registered (same '
                             'size and intrinsics)')
        self.K = check_intrinsics(K)
        self.rgb = cv2.GaussianBlur(image, (0, 0), float(sigma)) if sigma > 0 else image

    def colours_at(self, points):
        """Image colours where camera-frame points project.

        Args:
            points: (P, 3) float, metres, camera frame, z > 0.

        Returns:
            (P, 3) float32 RGB in [0, 1] (the nearest pixel; clamped to the image).

        """
        p = np.asarray(points, np.float64)
        z = np.maximum(p[:, 2], 1e-6)
        u = self.K[0, 0] * p[:, 0] / z + self.K[0, 1] * p[:, 1] / z + self.K[0, 2]
        v = self.K[1, 1] * p[:, 1] / z + self.K[1, 2]
        h, w = self.rgb.shape[:2]
        ui = np.clip(np.round(u).astype(np.int64), 0, w - 1)
        vi = np.clip(np.round(v).astype(np.int64), 0, h - 1)
        return self.rgb[vi, ui].astype(np.float32) / np.float32(255.0)


class ColourModel:
    """An object's coloured surface points with a nearest-point lookup.

    The lookup is a voxel grid (``geometry.batched_icp.NearestPointGrid``, ``voxel``
    metres, built once): a query gets the model point nearest its voxel's centre, whose
    distance exceeds the true nearest one by at most ``voxel * sqrt(3)``; the distance
    tested against the tolerance is the exact one to that point.

    Attributes:
        points: (N, 3) float32, metres, object frame.
        colours: (N, 3) float32 RGB in [0, 1], each the mean of its ``neighbours`` nearest
            points' colours (the blur of the model, as the image's).
        grid: the NearestPointGrid of the lookup.

    """

    def __init__(self, points, colours, neighbours=ColourConfig.neighbours, voxel=0.003,
                 margin=ColourConfig.tolerance):
        """Keep the points, smooth their colours, build the grid.

        Args:
            points: (N, 3) float, metres, object frame, N >= 1.
            colours: (N, 3) float RGB in [0, 1].
            neighbours: int >= 1, points each colour is averaged over.
            voxel: metres, the lookup grid's voxel edge (> 0).
            margin: metres the grid reaches beyond the model's box (queries farther out
                are clamped to its border, so they fail any tolerance below the margin).

        """
        from cloudaae_ros.geometry.batched_icp import NearestPointGrid
        points = np.asarray(points, np.float32)
        colours = np.asarray(colours, np.float32)
        if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0 \
                or colours.shape != points.shape:
            raise ValueError(f'points and colours must both be (N, 3) with N > 0, got '
                             f'{points.shape} and {colours.shape}')
        if not (np.all(np.isfinite(points)) and np.all(np.isfinite(colours))):
            raise ValueError('points and colours must be finite')
        self.points = points
        k = min(int(neighbours), len(points))
        near = cKDTree(points).query(points, k=k)[1].reshape(len(points), k)  # (N, k)
        self.colours = colours[near].mean(1).astype(np.float32)
        self.grid = grid = NearestPointGrid(points, voxel, margin)
        self._origin, self._voxel = grid.origin.astype(np.float32), np.float32(grid.voxel)
        self._strides = np.array([grid.dims[1] * grid.dims[2], grid.dims[2], 1], np.int64)
        self._top = (grid.dims - 1).astype(np.float32)

    def lookup(self, local, tolerance):
        """Colours of the model points nearest to object-frame points.

        Args:
            local: (..., 3) float, metres, object frame.
            tolerance: metres; farther points get no colour.

        Returns:
            (colours (..., 3) float32, zero where invalid; valid (...,) bool).

        """
        flat = np.asarray(local, np.float32).reshape(-1, 3)
        cell = np.floor((flat - self._origin) / self._voxel)  # (Q, 3) float32
        np.clip(cell, 0, self._top, out=cell)
        cell = cell.astype(np.int64)
        index = self.grid.table[cell[:, 0] * self._strides[0] + cell[:, 1] * self._strides[1]
                                + cell[:, 2]]  # (Q,)
        gap = flat - self.points[index]
        valid = np.einsum('qi,qi->q', gap, gap) <= np.float32(tolerance) ** 2
        colours = np.where(valid[:, None], self.colours[index], np.float32(0.0))
        shape = np.shape(local)[:-1]
        return colours.reshape(*shape, 3), valid.reshape(shape)


@dataclass(frozen=True)
class ColourChoice:
    """What the colour decided for one segment.

    Attributes:
        index: the chosen candidate (0: the depth choice kept).
        reason: 'colour' (replaced), 'kept' (the depth choice scores best or within the
            margin), 'flat' (the two look the same), 'few_points', 'single' (one candidate),
            'separable' (replaced, then undone: depth tells the two apart, see
            ``class_colours.keep_depth_choice``).
        scores: (C,) float64 colour scores in [-1, 1] (-inf: too few points).
        counts: (C,) int64 scored points per candidate.
        difference: mean absolute difference (0..1) of the best's and the depth choice's
            predicted colours where both are scored (0 when not compared).

    """

    index: int
    reason: str
    scores: np.ndarray
    counts: np.ndarray
    difference: float = 0.0


def twin_poses(twins, R, t, turn_step=ColourConfig.turn_step):
    """Every symmetry twin of a pose (a continuous axis sampled), the pose itself first.

    Args:
        twins: inference.symmetry.SymmetryTwins of the class.
        R: (3, 3) float rotation, object to camera; t: (3,) float metres.
        turn_step: degrees between sampled turns about a continuous axis.

    Returns:
        R (T, 3, 3) float64 and t (T, 3) float64 metres: the same surface as (R, t);
        T = discrete twins x (turns per full circle, 1 without an axis).

    """
    R, t = np.asarray(R, np.float64).reshape(3, 3), np.asarray(t, np.float64).reshape(3)
    R_k = R @ twins.rotations  # (D, 3, 3)
    t_k = t + twins.offsets @ R.T  # (D, 3)
    if twins.axis is None:
        return R_k, t_k
    return turned_poses(twins, R_k, t_k, np.arange(0.0, 360.0 - 1e-9, float(turn_step)))


def turned_poses(twins, R, t, angles):
    """Poses turned about the class's continuous symmetry axis.

    Args:
        twins: SymmetryTwins with an ``axis``.
        R: (D, 3, 3) float rotations; t: (D, 3) float metres.
        angles: (A,) float, degrees.

    Returns:
        R (D A, 3, 3) float64 and t (D A, 3) float64 metres, pose-major.

    """
    angles = np.radians(np.asarray(angles, np.float64).reshape(-1))  # (A,)
    turns = np.stack([axis_angle_to_matrix(a * twins.axis) for a in angles])  # (A, 3, 3)
    shifts = twins.axis_offset - turns @ twins.axis_offset  # (A, 3) object frame
    R_out = np.einsum('dij,ajk->daik', R, turns).reshape(-1, 3, 3)
    t_out = (t[:, None] + np.einsum('dij,aj->dai', R, shifts)).reshape(-1, 3)
    return R_out, t_out


def candidate_poses(twins, R, t, alternatives=(), turn_step=ColourConfig.turn_step):
    """The poses depth cannot separate: a pose, its twins, near ties and their twins.

    Args:
        twins: SymmetryTwins of the class.
        R: (3, 3) the depth choice; t: (3,) metres.
        alternatives: sequence of (R (3, 3), t (3,) metres): the search's near ties.
        turn_step: degrees, see :func:`twin_poses`.

    Returns:
        R (C, 3, 3) float64, t (C, 3) float64 metres (row 0: the depth choice), and
        origin (C,) int64: 0 for the depth choice's twins, j for alternative j - 1's.

    """
    rows = [twin_poses(twins, R, t, turn_step)]
    rows += [twin_poses(twins, Ra, ta, turn_step) for Ra, ta in alternatives]
    origin = np.concatenate([np.full(len(r[0]), j, np.int64) for j, r in enumerate(rows)])
    return np.concatenate([r[0] for r in rows]), np.concatenate([r[1] for r in rows]), origin


def _chroma(rgb):
    """(..., 2) chromaticity r / s, g / s of (..., 3) RGB, s = r + g + b + CHROMA_EPS."""
    return rgb[..., :2] / (rgb.sum(-1, keepdims=True) + CHROMA_EPS)


def _masked_ncc(a, b, w):
    """NCC per feature over each candidate's valid points, by sums (one pass each).

    Args:
        a: (P, F) float32, the image's features (the same for every candidate).
        b: (C, P, F) float32, the model's features, zero where ``w`` is 0.
        w: (C, P) float32, 1 for a valid point, else 0.

    Returns:
        (C, F) float64 in [-1, 1] (0 where either side has no variance).

    """
    n = np.maximum(w.sum(1), 1.0).astype(np.float64)[:, None]  # (C, 1)
    sa, saa = (w @ a).astype(np.float64), (w @ (a * a)).astype(np.float64)  # (C, F)
    sb = b.sum(1, dtype=np.float64)
    sbb = np.einsum('cpf,cpf->cf', b, b).astype(np.float64)
    sab = np.einsum('cpf,pf->cf', b, a).astype(np.float64)
    cov = sab - sa * sb / n
    var = np.maximum(saa - sa * sa / n, 0.0) * np.maximum(sbb - sb * sb / n, 0.0)
    return cov / np.sqrt(var + 1e-12)


def colour_scores(points, colours, model, R, t, tolerance=ColourConfig.tolerance):
    """Colour score of each candidate pose (see the module docstring), batched.

    Args:
        points: (P, 3) float, metres, camera frame: measured points of the segment.
        colours: (P, 3) float RGB in [0, 1]: the image's colours at those points.
        model: ColourModel of the class.
        R: (C, 3, 3) float candidate rotations, object to camera; t: (C, 3) metres.
        tolerance: metres; a point farther from the posed model is not scored.

    Returns:
        (scores (C,) float64 in [-1, 1], counts (C,) int64 scored points, predicted
        (C, P, 3) float32 model colours, valid (C, P) bool).

    """
    points = np.asarray(points, np.float32)
    colours = np.asarray(colours, np.float32)
    R, t = np.asarray(R, np.float32), np.asarray(t, np.float32)
    if points.ndim != 2 or points.shape[1] != 3 or colours.shape != points.shape:
        raise ValueError(f'points and colours must both be (P, 3), got {points.shape} and '
                         f'{colours.shape}')
    if R.ndim != 3 or R.shape[1:] != (3, 3) or t.shape != (len(R), 3):
        raise ValueError(f'R must be (C, 3, 3) and t (C, 3), got {R.shape} and {t.shape}')
    local = (points[None] - t[:, None]) @ R  # (C, P, 3): R^T (x - t) per candidate
    predicted, valid = model.lookup(local, tolerance)
    w = valid.astype(np.float32)
    image = colours.astype(np.float32)
    rgb = _masked_ncc(image, predicted, w).mean(1)  # (C,)
    chroma = _masked_ncc(_chroma(image), _chroma(predicted) * w[..., None], w).mean(1)
    return 0.5 * (rgb + chroma), valid.sum(1), predicted, valid


def choose_pose(points, colours, model, R, t, config=ColourConfig()):
    """Pick among candidate poses by colour; row 0 (the depth choice) unless clearly beaten.

    Args:
        points, colours, model, R, t: as :func:`colour_scores` (row 0: the depth choice).
        config: ColourConfig (tolerance, margin, min_difference, min_points).

    Returns:
        ColourChoice.

    """
    return decide(*colour_scores(points, colours, model, R, t, config.tolerance), config)


def decide(scores, counts, predicted, valid, config=ColourConfig()):
    """The decision of :func:`choose_pose` from :func:`colour_scores`' four results.

    Returns:
        ColourChoice (row 0: the depth choice).

    """
    scores = np.where(counts >= max(config.min_points, 1), scores, -np.inf)
    if len(scores) < 2:
        return ColourChoice(0, 'single', scores, counts)
    best = int(np.argmax(scores))
    if not np.isfinite(scores[0]) or not np.isfinite(scores[best]):
        return ColourChoice(0, 'few_points', scores, counts)
    if best == 0 or scores[best] - scores[0] < config.margin:
        return ColourChoice(0, 'kept', scores, counts)
    both = valid[0] & valid[best]
    if both.sum() < max(config.min_points, 1):
        return ColourChoice(0, 'few_points', scores, counts)
    difference = float(np.abs(predicted[best][both] - predicted[0][both]).mean())
    if difference < config.min_difference:
        return ColourChoice(0, 'flat', scores, counts, difference)
    return ColourChoice(best, 'colour', scores, counts, difference)


def segment_colours(image, observed, count=ColourConfig.points):
    """A segment's measured points and the image's colours at them.

    Args:
        image: ColourImage.
        observed: (M, 3) float, metres, camera frame (the cleaned segment).
        count: points kept (evenly subsampled; 0 = all).

    Returns:
        (points (P, 3) float64 metres, colours (P, 3) float32 RGB in [0, 1]).

    """
    from cloudaae_ros.data.object_models import subsample_evenly
    observed = np.asarray(observed, np.float64)
    if observed.ndim != 2 or observed.shape[1] != 3:
        raise ValueError(f'observed must be (M, 3), got {observed.shape}')
    points = subsample_evenly(observed, int(count))
    return points, image.colours_at(points)


def rerank_pose(image, observed, model, twins, R, t, alternatives=(), config=ColourConfig()):
    """The pose among a depth choice, its twins and near ties that the colour image shows.

    A pure function (no state): the estimator calls it after the search, a tracker may at
    a birth or a re-search.

    Args:
        image: ColourImage (registered to the depth image the segment came from).
        observed: (M, 3) float, metres, camera frame: the segment's measured points.
        model: ColourModel of the class.
        twins: inference.symmetry.SymmetryTwins of the class.
        R: (3, 3) float, the depth choice; t: (3,) float metres.
        alternatives: sequence of (R (3, 3), t (3,) metres): poses depth could not
            separate from it (the search's near ties), or ().
        config: ColourConfig.

    Returns:
        (R (3, 3) float64, t (3,) float64 metres, ColourChoice whose index is into
        :func:`candidate_poses` of the same arguments).

    """
    if not isinstance(image, ColourImage) or not isinstance(model, ColourModel):
        raise TypeError('image must be a ColourImage and model a ColourModel')
    Rc, tc, _origin = candidate_poses(twins, R, t, alternatives, config.turn_step)
    points, colours = segment_colours(image, observed, config.points)
    choice = choose_pose(points, colours, model, Rc, tc, config)
    if choice.index == 0:
        return np.asarray(R, np.float64), np.asarray(t, np.float64), choice
    return Rc[choice.index], tc[choice.index], choice
