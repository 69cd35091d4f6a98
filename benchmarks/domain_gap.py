# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""The real frames against their rendered twins: how much of the real-data gap is the data.

Every real frame (``--real``, default ``../shared/data/ycbv_real_video``) is rendered again
at its ground-truth poses with the renderer of the synthetic test sets
(``data.scene_rendering``: the same camera, mutual occlusion of the annotated objects, its
depth-noise model). The twin keeps the real depth wherever no annotated object is rendered
(table, clutter), so scene, poses and occlusions are the real frame's and only the object
pixels differ. Scored with the same checkpoint (``--checkpoint``, default the bundled one),
network only and with the paper's ICP:

- ``real``: the real depth and ground-truth label masks (the campaign's real set);
- ``twin``: rendered object depth and the renderer's imperfect masks (as the rendered set);
- ``twin, real masks``: rendered object depth, the real label masks;
- ``real, oracle masks``: the real depth, each label mask cut to the pixels within 2 cm of
  the true surface (a diagnostic that uses the truth: the bound of a perfect cleaning).

Per object it also prints how the real depth sits on the ground-truth pose, over the pixels
of the real mask where both the real depth and the rendered surface exist: the median of
real minus rendered depth (a systematic offset of pose or sensor, mm), the median absolute
deviation around it (noise, mm) and the fraction of pixels more than 1 cm off (depth that
does not line up with the labels, e.g. the background seen at their border; pixels outside
the rendered silhouette are not counted), with the same numbers for the twin, and how the off
pixels lie by pixel ring from the mask's border.
"""

from collections import defaultdict
import dataclasses
import sys

import numpy as np

from benchmarks.campaign import real_frames
from benchmarks.common import machine, parser, result_line
from cloudaae_ros.data.bop_dataset import BopDataset, obj_id_to_class_id
from cloudaae_ros.data.scene_rendering import load_meshes, render_frame, RenderConfig
from cloudaae_ros.geometry.backprojection import erode_mask, SegmentConfig
from cloudaae_ros.resources import default_checkpoint

#: real minus rendered depth beyond this is a pixel off the object's surface, metres
OFF_SURFACE_M = 0.01
#: pixel rings from a mask's border the off-surface pixels are counted in
RINGS = 6


def frame_poses(frame):
    """(4, 4) model-to-camera transforms (metres) of the frame's ground-truth instances."""
    poses = []
    for g in frame.gts:
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = g.R, g.t
        poses.append(T)
    return poses


def render_twin(frame, meshes, config, rng):
    """Render a frame's ground truth; composite it into the real depth.

    Args:
        frame: :class:`BopFrame` (depth (H, W) float32 metres, K, gts).
        meshes: list by class id of (vertices (V, 3) metres, triangles (T, 3)) pairs.
        config: :class:`RenderConfig` of the twin's noise and masks (size set from frame).
        rng: numpy.random.Generator.

    Returns:
        (depth (H, W) float32 metres, 0 = invalid, rendered): the real depth with every
        annotated object's pixels replaced by the render's noisy depth, and the
        :func:`render_frame` dict.

    """
    h, w = frame.depth.shape
    config = dataclasses.replace(config, width=w, height=h,
                                 K=tuple(float(v) for v in frame.K.reshape(-1)))
    objects = [meshes[obj_id_to_class_id(g.obj_id)] for g in frame.gts]
    rendered = render_frame(objects, frame_poses(frame), frame.K, config, rng)
    on_object = rendered['depth_clean_m'] > 0  # (H, W): only the annotated objects render
    depth = np.where(on_object, rendered['depth_m'], frame.depth).astype(np.float32)
    return depth, rendered


class Twins:
    """The rendered twins of one split's frames, each rendered once (seeded per frame)."""

    def __init__(self, meshes, config, seed):
        """Keep the meshes, the RenderConfig and the seed; nothing is rendered yet."""
        self._meshes, self._config, self._seed = meshes, config, int(seed)
        self._cache = {}

    def of(self, frame):
        """(depth (H, W) float32 metres, render dict) of :func:`render_twin` for ``frame``.

        The dict keeps ``depth_clean_m``, ``masks_exact`` and ``masks`` only.
        """
        key = (int(frame.scene_id), int(frame.im_id))
        if key not in self._cache:
            rng = np.random.default_rng([self._seed, *key])
            depth, rendered = render_twin(frame, self._meshes, self._config, rng)
            self._cache[key] = depth, {k: rendered[k] for k in
                                       ('depth_clean_m', 'masks_exact', 'masks')}
        return self._cache[key]


class TwinDataset(BopDataset):
    """A BOP split whose frames are replaced by their rendered twins (see the module)."""

    def __init__(self, root, twins, real_masks):
        """Open ``root`` like BopDataset; ``twins`` (:class:`Twins`) renders the frames."""
        super().__init__(root, 'test')
        self._twins, self._real_masks = twins, bool(real_masks)

    def load_frame(self, scene_id, im_id):
        """The twin of one real frame."""
        frame = super().load_frame(scene_id, im_id)
        depth, rendered = self._twins.of(frame)
        gts = frame.gts if self._real_masks else tuple(
            dataclasses.replace(g, mask_visib=m) for g, m in zip(frame.gts, rendered['masks']))
        raw = np.rint(depth / frame.depth_scale).astype(np.uint16)
        return dataclasses.replace(frame, depth=depth, depth_raw=raw, gts=gts)


def surface_residuals(frame, twins):
    """Real minus rendered depth on each instance's real mask, for the real frame and twin.

    Returns:
        list, one per ground-truth instance, of (obj_id, real (P,) float64 metres,
        twin (P',) float64 metres, rings (P,) int): the depth differences over the mask
        pixels where the depth and the clean rendered surface of that instance are both
        valid, and each real one's pixel ring counted from the mask's border (0 = outermost).

    """
    twin, rendered = twins.of(frame)
    clean = rendered['depth_clean_m']
    out = []
    for g, exact in zip(frame.gts, rendered['masks_exact']):
        pixels = g.mask_visib & exact
        diffs = [depth[pixels & (depth > 0)] - clean[pixels & (depth > 0)]
                 for depth in (frame.depth, twin)]
        ring = mask_rings(g.mask_visib, RINGS)[pixels & (frame.depth > 0)]  # (P,)
        out.append((g.obj_id, *[d.astype(np.float64) for d in diffs], ring))
    return out


def mask_rings(mask, rings):
    """(H, W) int: the pixel ring r that ``erode_mask(mask, r + 1)`` leaves out first.

    Ring 0 is what a 1 px erosion removes, ring r what ``erode_px`` r + 1 adds to it;
    pixels ``rings - 1`` deep and more are ring ``rings - 1``; -1 outside the mask.
    """
    out = np.where(mask, rings - 1, -1)
    for r in range(rings - 1):
        out[mask & ~erode_mask(mask, r + 1) & (out == rings - 1)] = r
    return out


def residual_stats(diffs):
    """(median mm, MAD mm, % off the surface, % of it behind) of (P,) depth differences (m).

    Behind: the measured depth is farther than the surface (a background seen at the pixel).
    """
    if len(diffs) == 0:
        return float('nan'), float('nan'), float('nan'), float('nan')
    med = float(np.median(diffs))
    mad = float(np.median(np.abs(diffs - med)))
    off = float(np.mean(np.abs(diffs) > OFF_SURFACE_M))
    behind = float(np.mean(diffs > OFF_SURFACE_M))
    return med * 1e3, mad * 1e3, off * 100.0, behind * 100.0


def print_residuals(root, twins, rings=None):
    """Print the per-object residual table; return the pooled (real, twin) stats."""
    rings = RINGS if rings is None else rings
    data = BopDataset(root, 'test')
    per_obj = defaultdict(lambda: ([], []))
    ring_all, ring_off = np.zeros(rings), np.zeros(rings)
    for frame in data.frames():
        for obj_id, real, twin, ring in surface_residuals(frame, twins):
            per_obj[obj_id][0].append(real)
            per_obj[obj_id][1].append(twin)
            ring = np.minimum(ring, rings - 1)
            ring_all += np.bincount(ring, minlength=rings)
            ring_off += np.bincount(ring[np.abs(real) > OFF_SURFACE_M], minlength=rings)
    print('| obj | pixels | real: median / MAD mm, off % (behind %) | twin: the same |')
    print('|---|---|---|---|')
    pooled = ([], [])
    for obj_id in sorted(per_obj):
        cells = []
        for k in (0, 1):
            d = np.concatenate(per_obj[obj_id][k])
            pooled[k].append(d)
            cells.append('%.1f / %.1f, %.1f %% (%.1f %%)' % residual_stats(d))
        print(f'| {obj_id} | {len(np.concatenate(per_obj[obj_id][0])):,} | '
              + ' | '.join(cells) + ' |')
    print('real pixels off the surface, by pixel ring from the mask border (ring r: what '
          f'erode_px r + 1 leaves out first; ring {rings - 1} and inwards last): % of the ring '
          + ' '.join('%.1f' % v for v in 100 * ring_off / np.maximum(ring_all, 1))
          + '; cumulative share of the off pixels '
          + ' '.join('%.2f' % v for v in np.cumsum(ring_off) / max(ring_off.sum(), 1)))
    return [residual_stats(np.concatenate(p)) for p in pooled]


class OracleDataset(BopDataset):
    """The real frames with each mask cut to the pixels on the true surface (a diagnostic).

    A mask keeps the pixels whose depth is within ``tolerance`` of the instance's own clean
    render at its ground-truth pose, and those without depth: what a perfect cleaning could
    do. It uses the truth, so it bounds a cleaning step; it is not one.
    """

    def __init__(self, root, twins, tolerance=0.02):
        """Open ``root`` like BopDataset; ``twins`` (:class:`Twins`) gives the renders."""
        super().__init__(root, 'test')
        self._twins, self._tolerance = twins, float(tolerance)

    def load_frame(self, scene_id, im_id):
        """The real frame with each mask cut to the true surface."""
        frame = super().load_frame(scene_id, im_id)
        _depth, rendered = self._twins.of(frame)  # the clean surface: noise plays no part
        clean, valid = rendered['depth_clean_m'], frame.depth > 0
        gts = []
        for g, own in zip(frame.gts, rendered['masks_exact']):
            on = own & (np.abs(frame.depth - clean) <= self._tolerance)
            # pixels without depth stay, as in the label masks (an erosion sees no new holes)
            gts.append(dataclasses.replace(g, mask_visib=g.mask_visib & (on | ~valid)))
        return dataclasses.replace(frame, gts=tuple(gts))


def set_scores(estimator, dataset):
    """{obj_id or 'all': (AUC ADD-S, ADD(-S) < 10 %)} of ``estimator`` on ``dataset``."""
    from cloudaae_ros.evaluation.dataset_evaluation import evaluate_dataset
    table = evaluate_dataset(dataset, estimator).table()
    scores = {row['name']: (row['auc_adds'], row['accuracy']) for row in table['objects']}
    scores['all'] = (table['all']['auc_adds'], table['all']['accuracy'])
    return scores


def main(argv=None):
    """Score the real frames and their twins; print the tables and a result line."""
    from cloudaae_ros.inference.estimator import Estimator, EstimatorConfig
    from cloudaae_ros.model import checkpoint as ckpt
    p = parser(__doc__)
    p.add_argument('--real', default=None, help='real BOP frames (default: see above)')
    p.add_argument('--checkpoint', default=str(default_checkpoint()))
    p.add_argument('--seed', type=int, default=2026, help='seed of the twins\' noise')
    p.add_argument('--erode-px', type=int, default=SegmentConfig.erode_px,
                   help="each mask's outer ring of this many pixels is left out of its "
                   'segment (default -1: as the estimator does for none and icp, 1 px)')
    p.add_argument('--min-component', type=float, default=SegmentConfig.min_component,
                   help="a segment's connected components smaller than this fraction of its "
                   'largest are dropped (default -1: as the estimator does, 0.1 with none '
                   'and icp; 0: none, as before 2026-12-22)')
    args = p.parse_args(argv)
    root = real_frames(args.real)
    twins = Twins(load_meshes(), RenderConfig(table=False), args.seed)
    (real_res, twin_res) = print_residuals(root, twins)
    print('pooled residuals: real %.1f / %.1f mm, %.1f %% (behind %.1f %%); twin %.1f / %.1f '
          'mm, %.1f %% (behind %.1f %%)' % (*real_res, *twin_res))
    sets = {'real': BopDataset(root, 'test'),
            'twin': TwinDataset(root, twins, real_masks=False),
            'twin, real masks': TwinDataset(root, twins, real_masks=True),
            'real, oracle masks': OracleDataset(root, twins)}
    econf = EstimatorConfig(checkpoint=str(ckpt.resolve_checkpoint(args.checkpoint)),
                            device='cpu', refinement='none',
                            segment=SegmentConfig(erode_px=args.erode_px,
                                                  min_component=args.min_component))
    scores = {}
    with Estimator(econf) as estimator:
        for refine in ('none', 'icp'):
            estimator = estimator.reconfigure(dataclasses.replace(econf, refinement=refine))
            for name, dataset in sets.items():
                scores[name, refine] = set_scores(estimator, dataset)
    keys = [(n, r) for r in ('none', 'icp') for n in sets]
    print('| obj | ' + ' | '.join(f'{n} {r}' for n, r in keys) + ' |')
    print('|---' * (len(keys) + 1) + '|')
    for obj in scores['real', 'none']:
        print(f'| {obj} | ' + ' | '.join('%.1f / %.1f %%' % scores[k][obj] for k in keys)
              + ' |')
    print(f'machine: {machine()}; real frames: {root}; checkpoint: {args.checkpoint}; '
          f'erode_px {args.erode_px}, min_component {args.min_component:g}')
    print(result_line(**{f'{n.replace(", ", "_").replace(" ", "_")}_{r}_auc':
                         scores[n, r]['all'][0] for n, r in keys}))
    return 0


if __name__ == '__main__':
    sys.exit(main())
