# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Calibration of the pose covariance (inference.covariance) on a rendered BOP set.

Runs the bundled estimator (default EstimatorConfig) on every instance, computes each
estimate's covariance and its true error (translation error vector, camera frame; the
rotation error ``log(R_gt R^T)`` for classes without symmetry; for symmetric classes the
ground-truth twin nearest the estimate), and reports the share of errors inside the 95 %
region (Mahalanobis distance^2 <= chi2 95 %: 7.815 for 3 dof). ``--calibrate`` finds the
``scale`` that puts 95 % of the translation errors inside (with the given floors); report
the share on another seed with ``--scale``. Example::

    python scripts/render_ycbv_bop.py --output /tmp/cov_set --scenes 10 \\
        --frames-per-scene 5 --seed 21
    python -m benchmarks.covariance --dataset /tmp/cov_set --calibrate
"""

from dataclasses import replace
import os
import pickle

import numpy as np
from scipy.spatial.transform import Rotation

from benchmarks.common import machine, parser, result_line

CHI2_3_95 = 7.815


def collect(dataset, estimator, max_frames=None):
    """Run the estimator; return per-instance inputs of the covariance and true errors."""
    from cloudaae_ros.data.bop_dataset import obj_id_to_class_id
    from cloudaae_ros.inference.symmetry import SymmetryTwins
    icp = estimator.config.icp
    radius = icp.max_distance * icp.decay ** max(icp.iterations - 1, 0)
    rows, frames = [], 0
    for frame in dataset.frames():
        segments = [(obj_id_to_class_id(g.obj_id), g.mask_visib) for g in frame.gts]
        prepared = estimator.prepare_frame(frame.depth_raw, frame.K, segments,
                                           depth_scale=frame.depth_scale)
        result = estimator.estimate_segments(prepared.segments, prepared.tensors)
        for e in result.estimates:
            gt = frame.gts[prepared.index[e.segment_index]]
            sym = SymmetryTwins.of_class(estimator.class_table.classes[e.class_id])
            R_gt, t_gt = sym.nearest(gt.R, np.asarray(gt.t).reshape(3), e.R)
            rows.append(dict(
                model=estimator.model_points(e.class_id),
                observed=prepared.segments[e.segment_index][2], R=e.R, t=e.t, sym=sym,
                radius=radius, name=e.name, e_t=t_gt - e.t, cov=e.covariance,
                e_w=Rotation.from_matrix(R_gt @ e.R.T).as_rotvec()))
        frames += 1
        if max_frames and frames >= max_frames:
            break
    return rows, frames


def mahalanobis(rows, config):
    """Return (translation d^2 (N,), rotation d^2 of classes without symmetry (N',))."""
    from cloudaae_ros.inference.covariance import pose_covariance
    d_t, d_w = [], []
    for r in rows:
        cov = pose_covariance(r['model'], r['observed'], r['R'], r['t'], r['radius'],
                              r['sym'], config=config)
        d_t.append(r['e_t'] @ np.linalg.solve(cov[:3, :3], r['e_t']))
        if r['sym'].trivial:
            d_w.append(r['e_w'] @ np.linalg.solve(cov[3:, 3:], r['e_w']))
    return np.array(d_t), np.array(d_w)


def estimator_shares(rows):
    """Shares inside the 95 % regions of the estimator's own covariance (with alternatives)."""
    d_t = [r['e_t'] @ np.linalg.solve(r['cov'][:3, :3], r['e_t']) for r in rows]
    d_w = [r['e_w'] @ np.linalg.solve(r['cov'][3:, 3:], r['e_w']) for r in rows
           if r['sym'].trivial]
    return float(np.mean(np.array(d_t) <= CHI2_3_95)), \
        float(np.mean(np.array(d_w) <= CHI2_3_95)) if d_w else 0.0


def calibrate(rows, config, target=0.95):
    """The scale (bisection in log space) that puts ``target`` of translation errors inside."""
    lo, hi = 1e-2, 1e8
    for _ in range(40):
        mid = np.sqrt(lo * hi)
        share = np.mean(mahalanobis(rows, replace(config, scale=mid))[0] <= CHI2_3_95)
        lo, hi = (mid, hi) if share < target else (lo, mid)
    return hi


def main():
    """Collect, optionally calibrate, report the shares inside the 95 % regions."""
    from cloudaae_ros.data.bop_dataset import BopDataset
    from cloudaae_ros.inference import Estimator, EstimatorConfig
    from cloudaae_ros.inference.covariance import CovarianceConfig
    p = parser(__doc__.splitlines()[0])
    p.add_argument('--dataset', default='data/demo_scenes', help='BOP dataset root')
    p.add_argument('--max-frames', type=int, default=0, help='0 = all')
    p.add_argument('--calibrate', action='store_true', help='fit scale on this set')
    p.add_argument('--cache', default='', help='pickle of the estimates (reused if present)')
    defaults = CovarianceConfig()
    p.add_argument('--scale', type=float, default=defaults.scale)
    p.add_argument('--min-translation-std', type=float, default=defaults.min_translation_std)
    p.add_argument('--min-rotation-std', type=float, default=defaults.min_rotation_std)
    args = p.parse_args()
    config = CovarianceConfig(scale=args.scale, min_translation_std=args.min_translation_std,
                              min_rotation_std=args.min_rotation_std)
    if args.cache and os.path.exists(args.cache):
        with open(args.cache, 'rb') as f:
            rows, frames = pickle.load(f)
    else:
        with Estimator(EstimatorConfig(device=args.device)) as estimator:
            rows, frames = collect(BopDataset(args.dataset), estimator, args.max_frames or None)
        if args.cache:
            with open(args.cache, 'wb') as f:
                pickle.dump((rows, frames), f)
    if args.calibrate:
        config = replace(config, scale=calibrate(rows, config))
    d_t, d_w = mahalanobis(rows, config)
    err = np.array([np.linalg.norm(r['e_t']) for r in rows])
    print(f'machine: {machine(args.device)}')
    print(f'{len(rows)} estimates on {frames} frames of {args.dataset}; translation error '
          f'median {1e3 * np.median(err):.2f} mm, 90th {1e3 * np.quantile(err, 0.9):.2f} mm')
    print(result_line(instances=len(rows), scale=config.scale,
                      min_translation_std=config.min_translation_std,
                      min_rotation_std=config.min_rotation_std,
                      translation_inside_95=float(np.mean(d_t <= CHI2_3_95)),
                      rotation_inside_95=float(np.mean(d_w <= CHI2_3_95)) if len(d_w) else 0.0,
                      rotation_instances=len(d_w),
                      **dict(zip(('estimator_translation_inside_95',
                                  'estimator_rotation_inside_95'), estimator_shares(rows)))))


if __name__ == '__main__':
    main()
