#!/usr/bin/env python3
# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Render a BOP-layout depth test set of composite asymmetric shapes no network was trained on.

The shapes are those of ``cloudaae_ros.data.composite_shapes`` (unions of boxes, cylinders
and wedges, 14-20 cm). They get BOP obj_ids ``--first-obj-id`` (default 101) upwards, in the
order of ``composite_shapes.SHAPES``, so that ``python -m cloudaae_ros evaluate --objects
D/models`` poses them as mesh-only objects (obj_ids 1..21 are the network's YCB-V classes).
``models_info.json`` lists no symmetries (the shapes have none). The scenes are ray cast
as by ``render_ycbv_bop.py`` (same camera, table, depth noise); the renderer's own mask
jitter is off and every ``mask_visib`` PNG instead gets a seeded random erosion or dilation
of 1..``--mask-noise-px`` px (``composite_shapes.perturb_mask``; generator
``default_rng([seed, 1])``, instances in scene, image, gt order). ``--keep-exact-masks``
also writes the exact visible masks to ``mask_visib_exact/``.

Example: ``render_shapes_bop.py --output /tmp/shapes32 --scenes 25 --seed 32``.
"""

import argparse
from pathlib import Path
import shutil
import sys

import cv2
import numpy as np

try:
    from cloudaae_ros.data.bop_rendering import render_bop_dataset
    from cloudaae_ros.data.composite_shapes import perturb_mask, shape_meshes, SHAPES
    from cloudaae_ros.data.scene_rendering import RenderConfig
except ImportError:  # run from the source tree without installing
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from cloudaae_ros.data.bop_rendering import render_bop_dataset
    from cloudaae_ros.data.composite_shapes import perturb_mask, shape_meshes, SHAPES
    from cloudaae_ros.data.scene_rendering import RenderConfig

NETWORK_OBJ_IDS = 21  # obj_ids 1..21 are the bundled network's YCB-V classes


def parse_args(argv=None):
    """Parse the command line.

    Args:
        argv: argument list (default: ``sys.argv[1:]``).

    Returns:
        argparse.Namespace.

    """
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--output', required=True, help='dataset root folder')
    p.add_argument('--scenes', type=int, default=2, help='number of scenes')
    p.add_argument('--frames-per-scene', type=int, default=1, help='camera views per scene')
    p.add_argument('--seed', type=int, default=0, help='seed of the random generators')
    p.add_argument('--split', default='test', help='split folder name')
    p.add_argument('--objects', type=int, nargs=2, default=(4, 6), metavar=('MIN', 'MAX'),
                   help=f'shapes per scene, inclusive range (at most {len(SHAPES)})')
    p.add_argument('--first-obj-id', type=int, default=101,
                   help=f'obj_id of the first shape (> {NETWORK_OBJ_IDS})')
    p.add_argument('--scale', type=float, default=1.0,
                   help='scale image size and intrinsics (e.g. 0.25 for a quick preview)')
    p.add_argument('--min-visib-fract', type=float, default=0.1,
                   help='instances less visible than this are not written')
    p.add_argument('--mask-noise-px', type=int, default=2,
                   help='largest mask_visib error, px (0 = exact masks)')
    p.add_argument('--keep-exact-masks', action='store_true',
                   help='also write the exact visible masks to mask_visib_exact/')
    return p.parse_args(argv)


def perturb_masks(root, split, max_px, rng, keep_exact=False):
    """Give every ``mask_visib`` PNG of a dataset a 1..max_px px error, in place.

    Args:
        root: dataset root.
        split: split folder name.
        max_px: largest error, px.
        rng: numpy.random.Generator.
        keep_exact: copy the exact masks to ``mask_visib_exact/`` first.

    Returns:
        int, the number of masks changed.

    """
    count = 0
    for scene in sorted(p for p in (Path(root) / split).iterdir() if p.is_dir()):
        if keep_exact:
            shutil.copytree(scene / 'mask_visib', scene / 'mask_visib_exact',
                            dirs_exist_ok=True)
        for path in sorted((scene / 'mask_visib').glob('*.png')):
            mask = cv2.imread(str(path), cv2.IMREAD_UNCHANGED) > 0
            noisy = perturb_mask(mask, rng, max_px)
            cv2.imwrite(str(path), noisy.astype(np.uint8) * 255,
                        [cv2.IMWRITE_PNG_COMPRESSION, 9])
            count += 1
    return count


def render_shapes(args):
    """Render the dataset of ``args``; return render_bop_dataset's summary."""
    if args.first_obj_id <= NETWORK_OBJ_IDS:
        raise ValueError(f'--first-obj-id must be > {NETWORK_OBJ_IDS} (obj_ids 1..'
                         f'{NETWORK_OBJ_IDS} are network classes), got {args.first_obj_id}')
    if args.mask_noise_px < 0:
        raise ValueError(f'--mask-noise-px must be >= 0, got {args.mask_noise_px}')
    base = args.first_obj_id - 1  # class id of the first shape: obj_id = class id + 1
    shapes = shape_meshes()
    config = RenderConfig(objects_per_scene=tuple(args.objects), seed=args.seed,
                          min_visib_fract=args.min_visib_fract, mask_jitter_px=0,
                          mask_boundary_noise=0.0,
                          class_ids=tuple(range(base, base + len(shapes))))
    config = config.scaled(args.scale) if args.scale != 1.0 else config
    # Class ids below ``base`` are never drawn (class_ids), so they need no mesh.
    summary = render_bop_dataset(args.output, args.scenes, args.frames_per_scene, config,
                                 split=args.split, meshes=[None] * base + shapes)
    if args.mask_noise_px:
        summary['masks_perturbed'] = perturb_masks(
            args.output, args.split, args.mask_noise_px,
            np.random.default_rng([args.seed, 1]), args.keep_exact_masks)
    return summary


def main(argv=None):
    """Render the dataset and print its counts; return the process exit status."""
    args = parse_args(argv)
    try:
        summary = render_shapes(args)
    except (ValueError, RuntimeError) as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    names = dict(zip(range(args.first_obj_id, args.first_obj_id + len(SHAPES)), SHAPES))
    print(f'wrote {summary["scenes"]} scenes, {summary["frames"]} frames, '
          f'{summary["instances"]} instances ({summary["skipped_instances"]} below '
          f'min visib_fract skipped), objects '
          f'{", ".join(f"{i} {names[i]}" for i in summary["obj_ids"])} to {args.output} in '
          f'{summary["seconds"]:.1f} s ({summary["seconds_per_frame"]:.2f} s/frame)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
