# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Benchmark: synthesise 128 training segments from the real YCB-V models.

Baseline in the same process: a per-sample loop calling Open3D's
``hidden_point_removal`` for the two HPR passes, with the same other steps.
Last line: ``ms_per_128=... speedup_vs_naive=...``.
"""

import sys

import numpy as np

from benchmarks.common import machine, parser, result_line, timed
from cloudaae_ros.geometry.hpr import hpr_open3d
from cloudaae_ros.data.object_models import default_class_table, load_object_models, \
    stack_model_points
from cloudaae_ros.data.pose_sources import FilePoseSource
from cloudaae_ros.resources import data_path
from cloudaae_ros.data.synthesis import draw_occluders, sample_indices, Synthesizer


def naive_synthesize(synth, class_ids, R, t, rng):
    """Per-sample loop with Open3D HPR; returns (inputs, target) like the fast path."""
    cfg = synth.config
    out = []
    for i in range(len(class_ids)):
        posed = synth.model_points[class_ids[i]] @ R[i].T + t[i]
        occ = draw_occluders(t[i:i + 1], cfg, rng)[0]
        vis_clean = hpr_open3d(posed, cfg.hpr_gamma)
        vis_all = hpr_open3d(np.vstack([posed, occ]), cfg.hpr_gamma)[:len(posed)]
        if vis_all.sum() < cfg.min_visible:
            vis_all = vis_clean
        idx = sample_indices(vis_all[None], cfg.n_points, rng)[0]
        obs = posed[idx] + rng.normal(0, cfg.noise_sigma, (cfg.n_points, 3))
        mu = obs.mean(0)
        tgt = posed[sample_indices(vis_clean[None], cfg.n_target, rng)[0]] - mu
        out.append((obs - mu, tgt))
    return out


def main(argv=None):
    """Run the benchmark and print the result line."""
    args = parser(__doc__).parse_args(argv)
    batch = 128
    synth = Synthesizer(stack_model_points(load_object_models(default_class_table())))
    source = FilePoseSource.from_file(data_path('ycbv', 'train_poses.npz'))
    rng = np.random.default_rng(0)
    ids, R, t = source.draw(batch, rng)
    fast = timed(lambda: synth.synthesize(ids, R, t, rng), args.repeats)
    naive = timed(lambda: naive_synthesize(synth, ids, R, t, rng), 1, warmup=0)
    print(f'machine: {machine()}')
    print(f'fast batched synthesis (exact HPR, thread pool): {fast * 1e3:.1f} ms / {batch}')
    print(f'naive per-sample loop (Open3D hidden_point_removal): {naive * 1e3:.1f} ms / {batch}')
    print(result_line(ms_per_128=fast * 1e3, speedup_vs_naive=naive / fast))
    return 0


if __name__ == '__main__':
    sys.exit(main())
